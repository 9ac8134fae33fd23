"""A learned context model: the qualitative relations as features of a classifier.

The paper's field intensity (:mod:`pqsr.relations.fields`) averages seven relations over every
neighbour and multiplies the result into perception, so the ratio between the best and worst class
rarely exceeds two and seldom flips a decision. This model learns instead how much each piece of
context is worth. For each object ``t`` of a scene, given every object's perceived distribution
``P`` (k, C), its features are:

* ``log P[t]`` (C values): what perception says;
* ``sum_s r(t, s) P[s, k']`` for every relation r and reference class k' (R * C values): how
  strongly t stands in relation r to objects that look like a k' (the soft SPF of
  ``docs/method.md`` without the class-pair table, which the classifier learns in its place);
* ``sum_{s != t} P[s, k']`` (C values): how many k' the scene seems to hold (co-occurrence).

A multinomial logistic regression on the standardised features (:class:`ContextClassifier`)
gives a context distribution ``Q``. It is trained on *perceived* distributions from perception
models that did not see the training object (inner cross-validation,
:class:`pqsr.models.learned.LearnedModel`), so that its inputs at training time look like those at
test time. The result is a geometric blend with perception (:func:`blend`),
``P_after ∝ P^(1 - alpha) Q^alpha``: with few training scenes the regression can overfit, and
alpha then moves toward perception alone.

Both the inverse regularisation strength ``C`` (from ``C_grid``) and the blend weight ``alpha``
(from ``alpha_grid``, :func:`choose_blend_weight` on the classifier's out-of-fold
probabilities) are chosen by grouped cross-validation on the training data, by log-loss, never
on evaluation data.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import GroupKFold
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

from ..core.inputs import fitted_features
from ..relations.qualitative import RELATION_NAMES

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
        ``relation_values @ P`` already computed
        (:func:`pqsr.relations.qualitative.weighted_relations` does so without the ``(R, k, k)``
        tensor, for large scenes); ``P`` as normalised here.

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
    return cast("np.ndarray", P / P.sum(axis=1, keepdims=True))


def feature_names(classes: Sequence[str], relations: Sequence[str] = RELATION_NAMES) -> list[str]:
    """Names of the columns of :func:`context_features`."""
    return (
        [f"log P({c})" for c in classes]
        + [f"{r}(t, {c})" for r in relations for c in classes]
        + [f"count({c})" for c in classes]
    )


class ContextClassifier(ClassifierMixin, BaseEstimator):  # type: ignore[misc]  # sklearn is untyped
    """Multinomial logistic regression on standardised features, ``C`` chosen by grouped CV.

    Parameters
    ----------
    C : float or "auto", default "auto"
        Inverse regularisation strength; "auto" picks from ``C_grid`` by the log-loss of
        grouped cross-validation (the ``groups`` given to :meth:`fit`).
    C_grid : sequence of float
    n_splits : int, default 3
        Folds of the grouped CV (fewer when there are fewer groups).

    Attributes
    ----------
    classes_ : ndarray of shape (L,)
        The labels seen in training; the columns of :meth:`predict_proba`.
    n_features_in_ : int
    C_ : float
        The chosen value.
    cv_log_loss_ : dict of float to float
        Grouped-CV log-loss of each C candidate (empty when too few groups to split).
    cv_proba_ : ndarray of shape (n, L) or None
        Out-of-fold probabilities of the training rows at ``C_`` (floored at 1e-6), None when
        there were too few groups to split: what a blend weight is chosen on.
    mean_, scale_ : ndarray of shape (n_features,)
        Standardisation.
    coef_ : ndarray of shape (L, n_features), intercept_ : ndarray of shape (L,)
        In standardised units, one row per class (also for two classes).

    Examples
    --------
    >>> X = np.array([[0.0], [0.1], [1.0], [1.1], [0.05], [1.05]])
    >>> ContextClassifier(C=1.0).fit(X, ["a", "a", "b", "b", "a", "b"]).predict([[0.9]]).tolist()
    ['b']
    """

    def __init__(
        self,
        C: float | str = "auto",
        C_grid: Sequence[float] = DEFAULT_C_GRID,
        n_splits: int = 3,
    ) -> None:
        self.C = C
        self.C_grid = C_grid
        self.n_splits = n_splits

    def _standardise(self, X: np.ndarray) -> np.ndarray:
        return cast("np.ndarray", (X - self.mean_) / self.scale_)

    def _check_parameters(self) -> None:
        if self.C != "auto" and not (
            isinstance(self.C, int | float) and not isinstance(self.C, bool) and self.C > 0
        ):
            raise ValueError(f"C must be positive or 'auto'; got {self.C!r}")
        if not len(self.C_grid) or min(self.C_grid) <= 0:
            raise ValueError(f"C_grid must hold positive numbers; got {self.C_grid!r}")
        if not (isinstance(self.n_splits, int) and self.n_splits >= 2):
            raise ValueError(f"n_splits must be an integer >= 2; got {self.n_splits!r}")

    def _cross_validate(
        self, Z: np.ndarray, y: np.ndarray, groups: np.ndarray, candidates: Sequence[float]
    ) -> dict[float, np.ndarray]:
        """Out-of-fold probabilities (n, L) for each C, warm-started along C; {} if no split."""
        n_labels = int(y.max()) + 1
        splits = min(self.n_splits, len(np.unique(groups)))
        if splits < 2:
            return {}
        out = {c: np.full((len(y), n_labels), 1.0 / n_labels) for c in candidates}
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
        self, X: np.ndarray, y: np.ndarray, groups: np.ndarray | None = None
    ) -> ContextClassifier:
        """Fit on features ``X`` (n, F) and labels ``y`` (n,), with CV groups (n,).

        Without ``groups`` every row is its own group.

        Returns
        -------
        self
        """
        self._check_parameters()
        X, y = validate_data(self, X, y, dtype=float)
        check_classification_targets(y)
        self.classes_, codes = np.unique(y, return_inverse=True)
        self.mean_ = X.mean(axis=0)
        std = X.std(axis=0)
        self.scale_ = np.where(std > 1e-12, std, 1.0)
        Z = self._standardise(X)
        groups = np.arange(len(codes)) if groups is None else np.asarray(groups)
        if len(groups) != len(codes):
            raise ValueError(
                f"groups must have one entry per row ({len(codes)}); got {len(groups)}"
            )
        candidates = [float(c) for c in self.C_grid] if self.C == "auto" else [float(self.C)]
        held_out = self._cross_validate(Z, codes, groups, candidates)
        rows = np.arange(len(codes))
        self.cv_log_loss_ = {
            c: float(-np.mean(np.log(p[rows, codes]))) for c, p in held_out.items()
        }
        if self.C != "auto":
            self.C_ = float(self.C)
        elif self.cv_log_loss_:
            self.C_ = min(self.cv_log_loss_, key=self.cv_log_loss_.__getitem__)
        else:
            self.C_ = float(np.median(self.C_grid))
        self.cv_proba_ = held_out.get(self.C_)
        if len(self.classes_) < 2:
            self.coef_ = np.zeros((1, X.shape[1]))
            self.intercept_ = np.zeros(1)
            return self
        model = LogisticRegression(C=self.C_, max_iter=1000, tol=1e-4).fit(Z, codes)
        self.coef_, self.intercept_ = model.coef_, model.intercept_
        if len(self.classes_) == 2:  # sklearn stores one row for two classes
            self.coef_ = np.vstack([-self.coef_[0] / 2, self.coef_[0] / 2])
            self.intercept_ = np.array([-self.intercept_[0] / 2, self.intercept_[0] / 2])
        return self

    def decision_function(self, X: np.ndarray) -> np.ndarray:
        """Logits, one column per class of ``classes_``: ndarray of shape (n, L).

        For two classes, the log-odds of the second (scikit-learn's convention): shape (n,).
        """
        check_is_fitted(self, "coef_")
        X = fitted_features(self, X)
        logits = self._standardise(X) @ self.coef_.T + self.intercept_
        return np.asarray(logits[:, 1] - logits[:, 0] if len(self.classes_) == 2 else logits)

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """The context distribution ``Q``: ndarray of shape (n, L), rows sum to 1."""
        check_is_fitted(self, "coef_")
        X = fitted_features(self, X)
        logits = self._standardise(X) @ self.coef_.T + self.intercept_
        logits -= logits.max(axis=1, keepdims=True)
        odds = np.exp(logits)
        return cast("np.ndarray", odds / odds.sum(axis=1, keepdims=True))

    def predict(self, X: np.ndarray) -> np.ndarray:
        """The most probable class of each row: ndarray of shape (n,)."""
        best = np.argmax(self.predict_proba(X), axis=1)
        return cast("np.ndarray", self.classes_[best])

    # -- files ----------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The fitted regression as a JSON-ready mapping (what prediction needs)."""
        check_is_fitted(self, "coef_")
        if not np.issubdtype(self.classes_.dtype, np.integer):
            raise ValueError("only a classifier of integer class indices can be saved")
        return {
            "C": self.C_,
            "classes": self.classes_.tolist(),
            "mean": self.mean_.tolist(),
            "scale": self.scale_.tolist(),
            "coef": self.coef_.tolist(),
            "intercept": self.intercept_.tolist(),
        }

    @classmethod
    def from_dict(cls, data: object) -> ContextClassifier:
        """Rebuild from :meth:`to_dict` output.

        Raises
        ------
        ValueError
            Saying which field is missing or has the wrong shape.
        """
        if not isinstance(data, dict):
            raise ValueError("the context model must be a mapping")
        try:
            classes = np.array(data["classes"], dtype=np.int64)
            arrays = {
                k: np.array(data[k], dtype=float) for k in ("mean", "scale", "coef", "intercept")
            }
            C = float(data["C"])
        except (KeyError, TypeError, ValueError, OverflowError) as error:
            raise ValueError(f"incomplete context model ({error})") from None
        n_features = arrays["mean"].shape[0] if arrays["mean"].ndim == 1 else -1
        n_rows = len(classes) if len(classes) > 1 else 1
        shapes = {
            "mean": (n_features,),
            "scale": (n_features,),
            "coef": (n_rows, n_features),
            "intercept": (n_rows,),
        }
        for name, shape in shapes.items():
            if arrays[name].shape != shape or not np.all(np.isfinite(arrays[name])):
                raise ValueError(f"context '{name}' must be finite with shape {shape}")
        if classes.ndim != 1 or np.any(classes < 0) or not (np.isfinite(C) and C > 0):
            raise ValueError("context 'classes' must be class indices and 'C' positive")
        # Bounds far outside what a fit writes (scale >= 1e-12 by construction), inside which
        # the standardised features and logits cannot overflow.
        if np.any(arrays["scale"] < 1e-12) or np.any(arrays["scale"] > 1e6):
            raise ValueError("context 'scale' must be in [1e-12, 1e6]")
        for name in ("mean", "coef", "intercept"):
            if np.any(np.abs(arrays[name]) > 1e6):
                raise ValueError(f"context '{name}' must be within +-1e6")
        if C > 1e6:
            raise ValueError("context 'C' must be at most 1e6")
        model = cls(C=C)
        model.classes_, model.C_, model.n_features_in_ = classes, C, n_features
        model.mean_, model.scale_ = arrays["mean"], arrays["scale"]
        # Fortran order, as scikit-learn leaves a fitted coef_: the same matrix product, to the bit.
        model.coef_, model.intercept_ = np.asfortranarray(arrays["coef"]), arrays["intercept"]
        model.cv_log_loss_, model.cv_proba_ = {}, None
        return model


def spread_columns(proba: np.ndarray, columns: np.ndarray, n_classes: int) -> np.ndarray:
    """Probabilities over some classes spread over the whole class set, the rest floored.

    Parameters
    ----------
    proba : ndarray of shape (n, L)
    columns : ndarray of int, shape (L,)
        The class-set index of each column of ``proba``.
    n_classes : int

    Returns
    -------
    ndarray of shape (n, n_classes)
        Floored at 1e-6 and normalised.

    Examples
    --------
    >>> spread_columns(np.array([[0.5, 0.5]]), np.array([0, 2]), 3).round(4).tolist()
    [[0.5, 0.0, 0.5]]
    """
    out = np.full((len(proba), n_classes), PROBABILITY_FLOOR)
    out[:, columns] = np.maximum(proba, PROBABILITY_FLOOR)
    return cast("np.ndarray", out / out.sum(axis=1, keepdims=True))


def blend(log_p: np.ndarray, log_q: np.ndarray, alpha: float) -> np.ndarray:
    """The geometric blend ``P^(1 - alpha) Q^alpha``, normalised.

    Parameters
    ----------
    log_p, log_q : ndarray of shape (n, C)
        Log-probabilities of perception and of context over the same classes.
    alpha : float in [0, 1]

    Returns
    -------
    ndarray of shape (n, C)
        Rows sum to 1.

    Examples
    --------
    >>> blend(np.log([[0.5, 0.5]]), np.log([[0.9, 0.1]]), 1.0).round(3).tolist()
    [[0.9, 0.1]]
    """
    blended = (1 - alpha) * log_p + alpha * log_q
    blended -= blended.max(axis=1, keepdims=True)
    out = np.exp(blended)
    return cast("np.ndarray", out / out.sum(axis=1, keepdims=True))


def blend_log_loss(log_p: np.ndarray, log_q: np.ndarray, y: np.ndarray, alpha: float) -> float:
    """Mean negative log-probability of the true classes ``y`` (n,) under :func:`blend`."""
    blended = (1 - alpha) * log_p + alpha * log_q
    blended -= blended.max(axis=1, keepdims=True)
    log_norm = np.log(np.exp(blended).sum(axis=1))
    return float(-np.mean(blended[np.arange(len(y)), y] - log_norm))


def choose_blend_weight(
    log_p: np.ndarray,
    log_q: np.ndarray,
    y: np.ndarray,
    grid: Sequence[float] = DEFAULT_ALPHA_GRID,
) -> tuple[float, dict[float, float]]:
    """The ``alpha`` of ``grid`` with the smallest :func:`blend_log_loss` (the first on ties).

    ``log_q`` must come from a context model that did not see the rows (out of fold).

    Returns
    -------
    alpha : float
    losses : dict of float to float
        The log-loss of every candidate.
    """
    if not len(grid) or not all(0 <= a <= 1 for a in grid):
        raise ValueError(f"alpha_grid must hold numbers in [0, 1]; got {list(grid)!r}")
    losses = {float(a): blend_log_loss(log_p, log_q, y, float(a)) for a in grid}
    return min(losses, key=losses.__getitem__), losses
