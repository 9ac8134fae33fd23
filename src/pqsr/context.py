"""A learned context model: the qualitative relations as features of a classifier.

The paper's field intensity (:mod:`pqsr.fields`) averages seven relations over every neighbour
and multiplies the result into perception, so the ratio between the best and worst class
rarely exceeds two and seldom flips a decision. This model learns instead how much each piece of
context is worth. For each object ``t`` of a scene, given every object's perceived distribution
``P`` (k, C), its features are:

* ``log P[t]`` (C values): what perception says;
* ``sum_s r(t, s) P[s, k']`` for every relation r and reference class k' (R * C values): how
  strongly t stands in relation r to objects that look like a k' (the soft SPF of
  ``METHOD.md`` without the class-pair table, which the classifier learns in its place);
* ``sum_{s != t} P[s, k']`` (C values): how many k' the scene seems to hold (co-occurrence).

A multinomial logistic regression on the standardised features gives a context distribution
``Q``. It is trained on *perceived* distributions from perception models that did not see the
training object (inner cross-validation, :class:`pqsr.models.LearnedModel`), so that its inputs
at training time look like those at test time. The result is a geometric blend with perception,
``P_after ∝ P^(1 - alpha) Q^alpha``: with few training scenes the regression can overfit, and
alpha then moves toward perception alone.

Both the inverse regularisation strength ``C`` (from ``C_grid``) and the blend weight ``alpha``
(from ``alpha_grid``) are chosen by grouped cross-validation on the training data, by log-loss,
never on evaluation data.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import GroupKFold

from .relations import RELATION_NAMES

PROBABILITY_FLOOR = 1e-6
DEFAULT_C_GRID = (0.003, 0.01, 0.03, 0.1, 0.3)
DEFAULT_ALPHA_GRID = (0.0, 0.25, 0.5, 0.75, 1.0)


def context_features(
    relation_values: np.ndarray | None,
    probabilities: np.ndarray,
    weighted: np.ndarray | None = None,
) -> np.ndarray:
    """Features of every object of a scene for :class:`ContextClassifier`.

    Parameters
    ----------
    relation_values : ndarray of shape (R, k, k), or None with ``weighted``
        ``[r, t, s]`` with a zero diagonal.
    probabilities : ndarray of shape (k, C)
        Perceived distributions.
    weighted : ndarray of shape (R, k, C), optional
        ``relation_values @ P`` already computed (:func:`pqsr.relations.weighted_relations`
        does so without the ``(R, k, k)`` tensor, for large scenes); ``P`` as normalised here.

    Returns
    -------
    ndarray of shape (k, C + R * C + C)
        ``[log P, relation-weighted class mass (relation-major), co-occurrence]``.

    Examples
    --------
    >>> rv = np.zeros((1, 2, 2)); rv[0, 0, 1] = 0.5
    >>> (context_features(rv, np.array([[1.0, 0.0], [0.2, 0.8]]))[0].round(2) + 0.0).tolist()
    [0.0, -13.82, 0.1, 0.4, 0.2, 0.8]
    """
    P = normalised_probabilities(probabilities)
    k = len(P)
    if weighted is None:
        if relation_values is None:
            raise ValueError("give relation_values or weighted")
        weighted = relation_values @ P
    weighted = weighted.transpose(1, 0, 2).reshape(k, -1)
    cooccurrence = P.sum(axis=0, keepdims=True) - P
    return np.hstack([np.log(P), weighted, cooccurrence])


def normalised_probabilities(probabilities: np.ndarray) -> np.ndarray:
    """Perceived distributions as the context features use them: floored and normalised."""
    P = np.clip(probabilities, PROBABILITY_FLOOR, None)
    return P / P.sum(axis=1, keepdims=True)


def feature_names(classes: Sequence[str], relations: Sequence[str] = RELATION_NAMES) -> list[str]:
    """Names of the columns of :func:`context_features`."""
    return (
        [f"log P({c})" for c in classes]
        + [f"{r}(t, {c})" for r in relations for c in classes]
        + [f"count({c})" for c in classes]
    )


class ContextClassifier(ClassifierMixin, BaseEstimator):
    """Multinomial logistic regression on standardised context features, blended with perception.

    The first ``n_classes`` columns of the features must be ``log P`` over every class (as
    :func:`context_features` makes them): the blend reads perception from there.

    Parameters
    ----------
    C : float or "auto", default "auto"
        Inverse regularisation strength; "auto" picks from ``C_grid`` by grouped CV.
    C_grid : sequence of float
    alpha : float or "auto", default "auto"
        Weight of the context distribution in the geometric blend with perception.
    alpha_grid : sequence of float in [0, 1]
    n_splits : int, default 3
        Folds of the grouped CV (fewer when there are fewer groups).

    Attributes
    ----------
    classes_ : ndarray of shape (C,)
        Integer class indices seen in training.
    C_, alpha_ : float
        The chosen values.
    cv_log_loss_ : dict of float to float
        Grouped-CV log-loss of each C candidate (context alone; empty when C is given).
    mean_, scale_ : ndarray of shape (n_features,)
        Standardisation.
    coef_ : ndarray of shape (C, n_features), intercept_ : ndarray of shape (C,)
        In standardised units.
    """

    def __init__(
        self,
        C: float | str = "auto",
        C_grid: Sequence[float] = DEFAULT_C_GRID,
        alpha: float | str = "auto",
        alpha_grid: Sequence[float] = DEFAULT_ALPHA_GRID,
        n_splits: int = 3,
    ) -> None:
        self.C = C
        self.C_grid = C_grid
        self.alpha = alpha
        self.alpha_grid = alpha_grid
        self.n_splits = n_splits

    def _standardise(self, X: np.ndarray) -> np.ndarray:
        return (X - self.mean_) / self.scale_

    def _check_parameters(self) -> None:
        if self.C != "auto" and not (isinstance(self.C, int | float) and self.C > 0):
            raise ValueError(f"C must be positive or 'auto'; got {self.C!r}")
        if self.alpha != "auto" and not (
            isinstance(self.alpha, int | float) and 0 <= self.alpha <= 1
        ):
            raise ValueError(f"alpha must be in [0, 1] or 'auto'; got {self.alpha!r}")
        if not self.C_grid or min(self.C_grid) <= 0:
            raise ValueError(f"C_grid must hold positive numbers; got {self.C_grid!r}")
        if not self.alpha_grid or not all(0 <= a <= 1 for a in self.alpha_grid):
            raise ValueError(f"alpha_grid must hold numbers in [0, 1]; got {self.alpha_grid!r}")

    def _cross_validate(
        self, Z: np.ndarray, y: np.ndarray, groups: np.ndarray, candidates: Sequence[float]
    ) -> dict[float, np.ndarray]:
        """Out-of-fold context probabilities (n, n_labels) for each C, warm-started along C."""
        n_labels = int(y.max()) + 1
        out = {c: np.full((len(y), n_labels), 1.0 / n_labels) for c in candidates}
        splits = min(self.n_splits, len(np.unique(groups)))
        if splits < 2:
            return {}
        for train, test in GroupKFold(splits).split(Z, y, groups):
            if len(np.unique(y[train])) < 2:
                continue
            model = LogisticRegression(max_iter=300, tol=1e-3, warm_start=True)
            for candidate in sorted(candidates):  # strongest regularisation first
                model.set_params(C=candidate).fit(Z[train], y[train])
                proba = np.full((len(test), n_labels), PROBABILITY_FLOOR)
                proba[:, model.classes_] = np.maximum(
                    model.predict_proba(Z[test]), PROBABILITY_FLOOR
                )
                out[candidate][test] = proba / proba.sum(axis=1, keepdims=True)
        return out

    def fit(
        self,
        X: np.ndarray,
        y: np.ndarray,
        groups: np.ndarray | None = None,
        n_classes: int | None = None,
    ) -> ContextClassifier:
        """Fit on features ``X`` (n, F), integer labels ``y`` (n,), CV groups (n,).

        ``n_classes`` is the size of the class set (the number of ``log P`` columns), which may
        exceed ``y.max() + 1`` when the last classes have no training object.

        Returns
        -------
        self
        """
        self._check_parameters()
        X, y = np.asarray(X, dtype=float), np.asarray(y)
        if len(X) != len(y) or len(X) == 0:
            raise ValueError(f"X and y need the same, non-zero length; got {len(X)} and {len(y)}")
        self.n_classes_ = int(y.max()) + 1 if n_classes is None else int(n_classes)
        if self.n_classes_ <= y.max() or X.shape[1] < self.n_classes_:
            raise ValueError("the first n_classes columns of X must be log P over every class")
        self.mean_ = X.mean(axis=0)
        std = X.std(axis=0)
        self.scale_ = np.where(std > 1e-12, std, 1.0)
        Z = self._standardise(X)
        groups = np.arange(len(y)) if groups is None else np.asarray(groups)
        candidates = list(self.C_grid) if self.C == "auto" else [float(self.C)]
        held_out = self._cross_validate(Z, y, groups, candidates)
        rows = np.arange(len(y))
        self.cv_log_loss_ = {
            float(c): float(-np.mean(np.log(p[rows, y]))) for c, p in held_out.items()
        }
        if self.C == "auto":
            self.C_ = (
                min(self.cv_log_loss_, key=self.cv_log_loss_.get)
                if self.cv_log_loss_
                else float(np.median(self.C_grid))
            )
        else:
            self.C_ = float(self.C)
        if self.alpha != "auto":
            self.alpha_ = float(self.alpha)
        elif self.C_ in held_out:
            log_p = X[:, : self.n_classes_]
            log_q = np.log(_spread(held_out[self.C_], self.n_classes_))
            losses = {a: _blend_loss(log_p, log_q, y, a) for a in self.alpha_grid}
            self.alpha_ = float(min(losses, key=losses.get))
            self.cv_blend_log_loss_ = losses
        else:  # too few groups to validate: trust perception
            self.alpha_ = 0.0
        self.classes_ = np.unique(y)
        if len(self.classes_) < 2:
            self.coef_ = np.zeros((1, X.shape[1]))
            self.intercept_ = np.zeros(1)
        else:
            model = LogisticRegression(C=self.C_, max_iter=1000, tol=1e-4).fit(Z, y)
            self.coef_, self.intercept_ = model.coef_, model.intercept_
            if len(self.classes_) == 2:  # sklearn stores one row for two classes
                self.coef_ = np.vstack([-self.coef_[0] / 2, self.coef_[0] / 2])
                self.intercept_ = np.array([-self.intercept_[0] / 2, self.intercept_[0] / 2])
        return self

    def decision_function(self, X: np.ndarray) -> np.ndarray:
        """Context logits: ndarray of shape (n, len(classes_))."""
        return self._standardise(np.asarray(X, dtype=float)) @ self.coef_.T + self.intercept_

    def context_proba(self, X: np.ndarray) -> np.ndarray:
        """The context distribution ``Q``: ndarray of shape (n, n_classes_); unseen classes 0."""
        if not hasattr(self, "coef_"):
            raise RuntimeError("this ContextClassifier is not fitted; call fit() first")
        logits = self.decision_function(X)
        logits -= logits.max(axis=1, keepdims=True)
        odds = np.exp(logits)
        out = np.zeros((len(X), self.n_classes_))
        out[:, self.classes_] = odds / odds.sum(axis=1, keepdims=True)
        return out

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """The blend ``P^(1 - alpha) Q^alpha``: ndarray of shape (n, n_classes_), rows sum to 1."""
        X = np.asarray(X, dtype=float)
        log_q = np.log(np.maximum(self.context_proba(X), PROBABILITY_FLOOR))
        blended = (1 - self.alpha_) * X[:, : self.n_classes_] + self.alpha_ * log_q
        blended -= blended.max(axis=1, keepdims=True)
        out = np.exp(blended)
        return out / out.sum(axis=1, keepdims=True)


def _spread(proba: np.ndarray, n_classes: int) -> np.ndarray:
    out = np.full((len(proba), n_classes), PROBABILITY_FLOOR)
    out[:, : proba.shape[1]] = proba
    return out / out.sum(axis=1, keepdims=True)


def _blend_loss(log_p: np.ndarray, log_q: np.ndarray, y: np.ndarray, alpha: float) -> float:
    blended = (1 - alpha) * log_p + alpha * log_q
    blended -= blended.max(axis=1, keepdims=True)
    log_norm = np.log(np.exp(blended).sum(axis=1))
    return float(-np.mean(blended[np.arange(len(y)), y] - log_norm))
