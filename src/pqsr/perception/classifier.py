"""The feature-based perception system's classifier (Section 3, Eq. 1), as an estimator.

For each class K and feature i a one-dimensional likelihood ``p(x_i | K)`` is learned from
labelled training objects: a Gaussian on the logarithm of the feature (sizes, areas and volumes
are positive and spread over orders of magnitude; a log-normal fits them far better than a
normal), with a variance floor. Bayes' rule with the class priors gives the per-feature
posterior ``P(K | x_i)``, and the object's distribution combines them:

``combination="mean"`` (Eq. 1, the paper's)
    ``P(K | Phi) = sum_i f_i P(K | x_i) / sum_i f_i``, a weighted mean of posteriors.
``combination="product"`` (naive Bayes)
    ``P(K | Phi) ∝ P(K) prod_i p(x_i | K)^{f_i}``, a weighted product of likelihoods, which keeps
    what each feature knows instead of averaging it away.
``combination="multivariate"``
    ``P(K | Phi) ∝ P(K) N(z; mu_K, Sigma_K)``: one full-covariance Gaussian per class over all
    (log-)features, so that correlated features (area and volume follow from the extents) are
    not counted twice. Each class covariance is shrunk toward the pooled one,
    ``Sigma_K = (n_K S_K + tau S_pooled) / (n_K + tau)`` with ``tau = shrinkage`` (default 10
    objects' worth), so a rare class still gets a well-conditioned ellipsoid. Feature weights
    do not apply.
``combination="mixture"``
    ``P(K | Phi) ∝ P(K) sum_m w_Km N(z; mu_Km, Sigma_Km)``: a Gaussian mixture per class over
    all (log-)features, 1 to ``max_components`` full-covariance components chosen by BIC
    (scikit-learn's EM, seeded, two starts), each at least :data:`MIN_PER_COMPONENT` objects,
    fitted on features standardised over all classes with :data:`MIXTURE_REG` added to each
    covariance's diagonal (so a component is never thinner than a tenth of a feature's overall
    spread). A class with fewer than ``2 * MIN_PER_COMPONENT`` objects has one component, its
    covariance shrunk toward the pooled covariance of all classes' components,
    ``(n S + tau S_pooled) / (n + tau)`` with ``tau = shrinkage``: a handful of objects cannot
    give a full covariance of their own, and a component's typical shape is tighter than a
    whole class's, whose spread holds every shape of the class (docs/results.md measures
    both targets of the shrinkage). One class
    can then have two shapes (the KTH "phones" are mobiles and desk phones; lamps stand or hang
    over the desk) that one ellipsoid would blur into the others.
    Feature weights do not apply; ``shrinkage`` applies to the small classes.

Feature weights ``f_i``: given as an array, ``"uniform"``, or ``"fit"`` (default): each
feature's training accuracy when used alone, minus the majority-class rate, floored at 0.01,
so features that tell classes apart count more and useless ones barely at all.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import logsumexp
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.mixture import GaussianMixture
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

from .._version import __version__
from ..core.inputs import fitted_features
from ..core.params import is_number as _number
from ..errors import KnowledgeFileError, some_of
from ..io.atomic import write_text_atomic
from ..io.files import check_header, read_json

LOG_FLOOR = 1e-4
MIN_VARIANCE = 1e-20
"""The smallest variance of a class's (log-)feature that a fit makes or a file may hold."""
MAX_MAGNITUDE = 1e6
"""The largest mean or variance of a (log-)feature a file may hold (metres, their squares
and logs lie far inside it); beyond it the Gaussians overflow."""
"""Features are clipped at this value before their logarithm is taken."""

MIXTURE_REG = 1e-2
"""Added to the diagonal of each mixture component's covariance, in units of each feature's
overall variance."""

MIN_PER_COMPONENT = 15
"""Fewest training objects per mixture component (a class with fewer than 30 has one)."""

FORMAT_NAME = "pqsr-perception"
FORMAT_VERSION = 1
_FITTED_ARRAYS = ("class_prior_", "theta_", "var_", "weights_")
COMBINATIONS = ("mean", "product", "multivariate", "mixture")
PERCEPTIONS = {
    "mixture": "a Gaussian mixture per class on log-features (components by BIC)",
    "multivariate": "one full-covariance Gaussian per class on log-features",
}
"""The combinations a model's perception may take (``perception=``), and what they are."""


def _mixture(
    weights: np.ndarray, means: np.ndarray, covariances: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One class's mixture as kept: weights (m,), means (m, d), covariances made exactly
    symmetric (m, d, d) and their Cholesky factors (m, d, d)."""
    covariances = (covariances + covariances.transpose(0, 2, 1)) / 2
    return (
        np.asarray(weights, float),
        np.asarray(means, float),
        covariances,
        np.linalg.cholesky(covariances),
    )


def _mixture_from(
    data: object, n_features: int, most: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One class's mixture from a file, every field checked (a ValueError says which)."""
    if not isinstance(data, dict):
        raise ValueError("each of 'mixtures' must be a mapping")
    weights = np.array(data["weights"], dtype=float)
    means = np.array(data["means"], dtype=float)
    covariances = np.array(data["covariances"], dtype=float)
    m = len(weights) if weights.ndim == 1 else -1
    if (
        not 1 <= m <= most
        or means.shape != (m, n_features)
        or covariances.shape != (m, n_features, n_features)
    ):
        raise ValueError(
            f"a mixture must have 1 to {most} components, means (m, {n_features}) and "
            f"covariances (m, {n_features}, {n_features})"
        )
    arrays = (weights, means, covariances)
    if not all(np.all(np.isfinite(a)) and np.all(np.abs(a) <= MAX_MAGNITUDE) for a in arrays):
        raise ValueError(f"a mixture's numbers must be finite and within +-{MAX_MAGNITUDE:g}")
    if np.any(weights <= 1e-12) or abs(weights.sum() - 1) > 1e-6:
        raise ValueError("a mixture's weights must be positive and sum to 1")
    if not (
        np.allclose(covariances, covariances.transpose(0, 2, 1))
        and np.all(np.diagonal(covariances, axis1=1, axis2=2) >= MIN_VARIANCE)
    ):
        raise ValueError(f"a mixture's covariances must be symmetric, diagonal >= {MIN_VARIANCE:g}")
    return _mixture(weights, means, covariances)


class FeatureClassifier(ClassifierMixin, BaseEstimator):  # type: ignore[misc]  # sklearn is untyped
    """Per-feature likelihoods combined by Eq. 1 (or as naive Bayes).

    Parameters
    ----------
    combination : {"mean", "product", "multivariate", "mixture"}, default "mean"
        Eq. 1's weighted mean of per-feature posteriors, a weighted product of likelihoods, a
        full-covariance Gaussian per class, or a Gaussian mixture per class.
    weights : {"fit", "uniform"} or array_like of shape (n_features,), default "fit"
        Feature weights ``f_i``.
    priors : {"empirical", "uniform"}, default "empirical"
        Class priors in Bayes' rule: training frequencies, or equal.
    log_features : bool, default True
        Model ``log(max(x, 1e-4))`` rather than ``x``.
    var_floor : float, default 1e-3
        Smallest variance of a class's (log-)feature, relative to the feature's overall
        variance, so that a class seen with one value does not get a zero-width likelihood.
    shrinkage : float, default 10.0
        ``tau`` of the multivariate combination.
    max_components : int, default 3
        Most components per class of the mixture combination.

    Attributes
    ----------
    classes_ : ndarray of shape (C,)
    class_prior_ : ndarray of shape (C,)
    theta_ : ndarray of shape (C, n_features)
        Mean of each class's (log-)feature.
    var_ : ndarray of shape (C, n_features)
    weights_ : ndarray of shape (n_features,)
        Normalised to sum to 1.

    Examples
    --------
    >>> X = np.array([[0.1, 1.0], [0.12, 1.1], [0.5, 1.0], [0.55, 0.9]])
    >>> model = FeatureClassifier().fit(X, ["Mug", "Mug", "Monitor", "Monitor"])
    >>> model.predict(np.array([[0.11, 1.0]])).tolist()
    ['Mug']
    """

    def __init__(
        self,
        combination: str = "mean",
        weights: str | Sequence[float] = "fit",
        priors: str = "empirical",
        log_features: bool = True,
        var_floor: float = 1e-3,
        shrinkage: float = 10.0,
        max_components: int = 3,
    ) -> None:
        self.combination = combination
        self.weights = weights
        self.priors = priors
        self.log_features = log_features
        self.var_floor = var_floor
        self.shrinkage = shrinkage
        self.max_components = max_components

    def _check_params(self) -> None:
        """Refuse hyper-parameters no fit or file may have (a ValueError naming the one)."""
        if self.combination not in COMBINATIONS:
            raise ValueError(
                f"combination must be one of {', '.join(COMBINATIONS)}; got {self.combination!r}"
            )
        if type(self.max_components) is not int or not 1 <= self.max_components <= 10:
            raise ValueError(
                f"max_components must be a whole number in [1, 10]; got {self.max_components!r}"
            )
        if not (_number(self.shrinkage) and 0 <= self.shrinkage < math.inf):
            raise ValueError(f"shrinkage must be a finite number >= 0; got {self.shrinkage!r}")
        if self.priors not in ("empirical", "uniform"):
            raise ValueError(f"priors must be 'empirical' or 'uniform'; got {self.priors!r}")
        if not (_number(self.var_floor) and 0 < self.var_floor < math.inf):
            raise ValueError(f"var_floor must be a finite positive number; got {self.var_floor!r}")
        if not isinstance(self.log_features, bool):
            raise ValueError(f"log_features must be true or false; got {self.log_features!r}")
        if isinstance(self.weights, str):
            if self.weights not in ("fit", "uniform"):
                raise ValueError(
                    f"weights must be 'fit', 'uniform' or numbers; got {self.weights!r}"
                )
        elif not (
            all(_number(w) and 0 <= w < math.inf for w in self.weights) and sum(self.weights) > 0
        ):
            raise ValueError("weights must be finite numbers >= 0, not all 0")

    def _transform(self, X: np.ndarray) -> np.ndarray:
        """Validated ``log(max(X, 1e-4))`` (or ``X``) of a fitted model's input."""
        check_is_fitted(self, "theta_")
        Z = fitted_features(self, X)
        return self._log(Z)

    def _log(self, Z: np.ndarray) -> np.ndarray:
        return np.log(np.maximum(Z, LOG_FLOOR)) if self.log_features else Z

    def fit(self, X: ArrayLike, y: ArrayLike) -> FeatureClassifier:
        """Learn the per-class, per-feature likelihoods and the feature weights.

        Parameters
        ----------
        X : array_like of shape (n, n_features)
        y : sequence of n class labels

        Returns
        -------
        self
        """
        self._check_params()
        X, y = validate_data(self, X, y, dtype=float)
        check_classification_targets(y)
        Z = self._log(np.asarray(X))
        self.classes_, codes = np.unique(y, return_inverse=True)
        n_classes = len(self.classes_)
        counts = np.bincount(codes, minlength=n_classes).astype(float)
        self.class_prior_ = (
            counts / counts.sum()
            if self.priors == "empirical"
            else np.full(n_classes, 1 / n_classes)
        )
        self.theta_ = np.stack([Z[codes == c].mean(axis=0) for c in range(n_classes)])
        overall = Z.var(axis=0) if len(Z) > 1 else np.ones(Z.shape[1])
        floor = np.maximum(self.var_floor * np.maximum(overall, 1e-12), MIN_VARIANCE)
        self.var_ = np.stack(
            [np.maximum(Z[codes == c].var(axis=0), floor) for c in range(n_classes)]
        )
        self.weights_ = self._fit_weights(Z, codes, counts)
        if self.combination == "multivariate":
            self._fit_covariances(Z, codes, counts)
        if self.combination == "mixture":
            self._fit_mixtures(Z, codes)
        return self

    def _fit_mixtures(self, Z: np.ndarray, codes: np.ndarray) -> None:
        """Each class's mixture (components by BIC), kept in the (log-)feature space.

        The one component of a class with fewer than ``2 * MIN_PER_COMPONENT`` objects is shrunk
        toward the components' pooled covariance, ``(n S + tau S_pooled) / (n + tau)``, ``tau =
        shrinkage``, ``S_pooled`` every class's components' covariances weighted by the objects
        they explain: a handful of objects takes its shape mostly from the others.
        """
        centre = Z.mean(axis=0)
        spread = np.maximum(Z.std(axis=0), 1e-6)
        standard = (Z - centre) / spread
        fits = [self._class_mixture(standard[codes == c]) for c in range(len(self.classes_))]
        sizes = [fitted.weights_ * np.sum(codes == c) for c, fitted in enumerate(fits)]
        pooled = sum(
            np.einsum("m,mij->ij", n, fitted.covariances_)
            for n, fitted in zip(sizes, fits, strict=True)
        ) / len(Z)
        self.mixtures_ = []
        for n, fitted in zip(sizes, fits, strict=True):
            tau = self.shrinkage if n.sum() < 2 * MIN_PER_COMPONENT else 0.0
            total = (n + tau)[:, None, None]
            shrunk = (n[:, None, None] * fitted.covariances_ + tau * pooled) / total
            self.mixtures_.append(
                _mixture(
                    fitted.weights_,
                    centre + fitted.means_ * spread,
                    shrunk * np.outer(spread, spread)[None, :, :],
                )
            )
        self._packed_mixtures()  # made here, so that predicting leaves the estimator as it is

    def _class_mixture(self, own: np.ndarray) -> GaussianMixture:
        """The mixture of 1 to ``max_components`` components with the lowest BIC on one
        class's standardised features ``own`` (n, d), each of at least
        :data:`MIN_PER_COMPONENT` objects."""
        best: tuple[float, GaussianMixture] | None = None
        for m in range(1, self.max_components + 1):
            if m > 1 and len(own) < m * MIN_PER_COMPONENT:
                break
            fitted = GaussianMixture(
                m, covariance_type="full", reg_covar=MIXTURE_REG, n_init=2, random_state=0
            ).fit(own if len(own) > 1 else np.vstack([own, own]))
            score = fitted.bic(own)
            if best is None or score < best[0]:
                best = (score, fitted)
        assert best is not None
        return best[1]

    def _fit_covariances(self, Z: np.ndarray, codes: np.ndarray, counts: np.ndarray) -> None:
        d = Z.shape[1]
        centred = Z - self.theta_[codes]
        pooled = centred.T @ centred / max(len(Z) - 1, 1)
        pooled += np.diag(self.var_floor * np.maximum(np.diag(pooled), 1e-12) + 1e-9)
        self.covariance_ = np.empty((len(counts), d, d))
        for c, n in enumerate(counts):
            own = centred[codes == c]
            scatter = own.T @ own
            self.covariance_[c] = (scatter + self.shrinkage * pooled) / (n + self.shrinkage)
        self._cholesky = np.linalg.cholesky(self.covariance_)

    def _joint_log_likelihood(self, Z: np.ndarray) -> np.ndarray:
        """``log N(z; mu_K, Sigma_K)`` of shape (n, C)."""
        out = np.empty((len(Z), len(self.classes_)))
        for c in range(len(self.classes_)):
            solved = np.linalg.solve(self._cholesky[c], (Z - self.theta_[c]).T)
            log_det = 2.0 * np.log(np.diag(self._cholesky[c])).sum()
            out[:, c] = -0.5 * (
                np.sum(solved**2, axis=0) + log_det + Z.shape[1] * np.log(2 * np.pi)
            )
        return out

    def _mixture_log_likelihood(self, Z: np.ndarray) -> np.ndarray:
        """``log sum_m w_Km N(z; mu_Km, Sigma_Km)`` of shape (n, C).

        Every component of every class at once (:meth:`_packed_mixtures`): the Mahalanobis
        terms through each component's inverse Cholesky factor in one product, then a
        log-sum-exp over each class's run of components.
        """
        inverse, means, constant, starts = self._packed_mixtures()
        solved = np.einsum("mij,nmj->nmi", inverse, Z[:, None, :] - means[None])
        parts = constant - 0.5 * np.einsum("nmi,nmi->nm", solved, solved)  # (n, components)
        top = np.maximum.reduceat(parts, starts, axis=1)  # (n, C)
        counts = np.diff(np.append(starts, parts.shape[1]))
        shifted = np.exp(parts - np.repeat(top, counts, axis=1))
        return top + np.log(np.add.reduceat(shifted, starts, axis=1))

    def _packed_mixtures(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The components of all classes' mixtures, class after class: inverse Cholesky
        factors (M, d, d), means (M, d), ``log w - log det(Sigma) / 2 - d log(2 pi) / 2`` (M,)
        and where each class's run starts (C,); made once for the mixtures at hand."""
        cached = getattr(self, "_packed", None)
        if cached is not None and cached[0] is self.mixtures_:
            return cast("tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]", cached[1])
        inverse: list[np.ndarray] = []
        means: list[np.ndarray] = []
        constant: list[float] = []
        starts: list[int] = []
        for weights, centres, _, cholesky in self.mixtures_:
            starts.append(len(constant))
            d = centres.shape[1]
            for m in range(len(weights)):
                factor = np.asarray(cholesky[m])
                inverse.append(np.linalg.inv(factor))
                means.append(centres[m])
                log_det = 2.0 * np.log(np.diag(factor)).sum()
                constant.append(np.log(weights[m]) - 0.5 * (log_det + d * np.log(2 * np.pi)))
        packed = (np.array(inverse), np.array(means), np.array(constant), np.array(starts))
        self._packed = (self.mixtures_, packed)
        return packed

    def _fit_weights(self, Z: np.ndarray, codes: np.ndarray, counts: np.ndarray) -> np.ndarray:
        if isinstance(self.weights, str):
            if self.weights == "uniform":
                weights = np.ones(Z.shape[1])
            elif self.weights == "fit":
                posteriors = self._feature_posteriors(Z)  # (n, features, C)
                alone = (np.argmax(posteriors, axis=2) == codes[:, None]).mean(axis=0)
                weights = np.maximum(alone - counts.max() / counts.sum(), 0.0) + 0.01
            else:
                raise ValueError(
                    f"weights must be 'fit', 'uniform' or an array; got {self.weights!r}"
                )
        else:
            weights = np.asarray(self.weights, dtype=float)
            if weights.shape != (Z.shape[1],) or np.any(weights < 0) or weights.sum() <= 0:
                expected = f"{Z.shape[1]} non-negative numbers, not all 0"
                raise ValueError(f"weights must be {expected}; got {self.weights!r}")
        return cast("np.ndarray", weights / weights.sum())

    def _log_likelihoods(self, Z: np.ndarray) -> np.ndarray:
        """``log p(z_i | K)`` of shape (n, features, C)."""
        diff = Z[:, :, None] - self.theta_.T[None, :, :]
        var = self.var_.T[None, :, :]
        return cast("np.ndarray", -0.5 * (np.log(2 * np.pi * var) + diff**2 / var))

    def _feature_posteriors(self, Z: np.ndarray) -> np.ndarray:
        """``P(K | z_i)`` of shape (n, features, C)."""
        joint = self._log_likelihoods(Z) + np.log(self.class_prior_)[None, None, :]
        return cast("np.ndarray", np.exp(joint - logsumexp(joint, axis=2, keepdims=True)))

    def log_likelihood(self, X: np.ndarray) -> np.ndarray:
        """Class-conditional log-density of each object's (log-)features: shape (n, C).

        The joint Gaussian for ``combination="multivariate"``; otherwise the features taken
        as independent (the sum of the per-feature log-likelihoods), whatever the weights. An
        object unlike every class has a low value in every column, which is what
        :meth:`pqsr.models.paper.PaperModel.unknown` thresholds.
        """
        Z = self._transform(X)
        if self.combination == "multivariate":
            return self._joint_log_likelihood(Z)
        if self.combination == "mixture":
            return self._mixture_log_likelihood(Z)
        return cast("np.ndarray", self._log_likelihoods(Z).sum(axis=1))

    def predict_log_proba(self, X: np.ndarray) -> np.ndarray:
        """Log of :meth:`predict_proba`."""
        return cast("np.ndarray", np.log(np.maximum(self.predict_proba(X), 1e-300)))

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """Class distribution of each object.

        Parameters
        ----------
        X : array_like of shape (n, n_features)

        Returns
        -------
        ndarray of shape (n, C)
            Rows sum to 1; columns in ``classes_`` order.
        """
        Z = self._transform(X)
        if self.combination in ("multivariate", "mixture"):
            joint = self.log_likelihood(X) + np.log(self.class_prior_)[None, :]
            return cast("np.ndarray", np.exp(joint - logsumexp(joint, axis=1, keepdims=True)))
        if self.combination == "mean":
            posteriors = self._feature_posteriors(Z)
            P = np.einsum("nfc,f->nc", posteriors, self.weights_)
            return cast("np.ndarray", P / P.sum(axis=1, keepdims=True))
        joint = np.einsum("nfc,f->nc", self._log_likelihoods(Z), self.weights_ * Z.shape[1])
        joint += np.log(self.class_prior_)[None, :]
        return cast("np.ndarray", np.exp(joint - logsumexp(joint, axis=1, keepdims=True)))

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Most probable class of each object: ndarray of shape (n,)."""
        best = np.argmax(self.predict_proba(X), axis=1)
        return cast("np.ndarray", self.classes_[best])

    def probabilities_for(self, X: np.ndarray, classes: Sequence[str]) -> np.ndarray:
        """:meth:`predict_proba` with columns in the order of ``classes``.

        Classes the model never saw get probability 0; a model class missing from ``classes``
        is an error, since its mass would be lost silently.

        Returns
        -------
        ndarray of shape (n, len(classes))
        """
        known = [str(c) for c in self.classes_]
        missing = [c for c in known if c not in classes]
        if missing:
            raise ValueError(
                f"classes {some_of(missing)} of the perception model are not among "
                f"{', '.join(map(str, classes))}"
            )
        P = self.predict_proba(X)
        out = np.zeros((len(P), len(classes)))
        for j, name in enumerate(classes):
            if name in known:
                out[:, j] = P[:, known.index(name)]
        return out

    # -- files ----------------------------------------------------------------------------

    def to_dict(self, features: Sequence[str]) -> dict[str, Any]:
        """The fitted classifier and the names of its features as a JSON-ready mapping.

        Parameters
        ----------
        features : sequence of str
            One name per column of ``X`` (for example
            :data:`pqsr.perception.features.CLOUD_FEATURES`).
        """
        check_is_fitted(self, "theta_")
        if len(features) != self.n_features_in_:
            raise ValueError(f"{len(features)} feature names for {self.n_features_in_} features")
        params = self.get_params()
        if not isinstance(self.weights, str):
            params["weights"] = [float(w) for w in self.weights]
        document = {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "pqsr_version": __version__,
            "features": [str(f) for f in features],
            "params": params,
            "classes": [c if isinstance(c, int) else str(c) for c in self.classes_.tolist()],
            **{name.rstrip("_"): getattr(self, name).tolist() for name in _FITTED_ARRAYS},
        }
        if self.combination == "multivariate":
            document["covariance"] = self.covariance_.tolist()
        if self.combination == "mixture":
            document["mixtures"] = [
                {"weights": w.tolist(), "means": mu.tolist(), "covariances": cov.tolist()}
                for w, mu, cov, _ in self.mixtures_
            ]
        return document

    @classmethod
    def from_dict(
        cls, data: object, path: str | Path = "<perception>"
    ) -> tuple[FeatureClassifier, list[str]]:
        """Rebuild a classifier from :meth:`to_dict` output, checking every field.

        Returns
        -------
        model : FeatureClassifier
        features : list of str

        Raises
        ------
        KnowledgeFileError
            Naming ``path``, if the mapping is of another format or version, or inconsistent.
        """
        data = check_header(
            data,
            path,
            FORMAT_NAME,
            FORMAT_VERSION,
            "perception",
            "train it again with `pqsr train-perception`",
        )
        try:
            model = cls(**data["params"])
            features = data["features"]
            if not isinstance(features, list) or not all(isinstance(f, str) for f in features):
                raise ValueError("'features' must be a list of names")
            classes = data["classes"]
            names = all(isinstance(c, str) for c in classes)
            indices = all(type(c) is int and c >= 0 for c in classes)
            if not isinstance(classes, list) or not (names or indices) or not classes:
                raise ValueError("'classes' must be a list of names or of class indices")
            n_c, n_f = len(classes), len(features)
            shapes = {
                "class_prior_": (n_c,),
                "theta_": (n_c, n_f),
                "var_": (n_c, n_f),
                "weights_": (n_f,),
            }
            for name, shape in shapes.items():
                value = np.array(data[name.rstrip("_")], dtype=float)
                if value.shape != shape or not np.all(np.isfinite(value)):
                    raise ValueError(f"'{name.rstrip('_')}' must be finite with shape {shape}")
                setattr(model, name, value)
            model._check_params()
            # Bounds beyond which no feature (metres, square metres, their logs) lies and the
            # Gaussians overflow; a fit never writes values outside them.
            if np.any(model.var_ < MIN_VARIANCE) or np.any(model.var_ > MAX_MAGNITUDE):
                raise ValueError(f"'var' must be in [{MIN_VARIANCE:g}, {MAX_MAGNITUDE:g}]")
            if np.any(np.abs(model.theta_) > MAX_MAGNITUDE):
                raise ValueError(f"'theta' must be within +-{MAX_MAGNITUDE:g}")
            for name in ("class_prior_", "weights_"):
                value = getattr(model, name)
                if np.any(value < 0) or abs(value.sum() - 1) > 1e-6:
                    raise ValueError(f"'{name.rstrip('_')}' must be >= 0 and sum to 1")
            if np.any(model.class_prior_ <= 0):
                raise ValueError("'class_prior' must be positive")
            model.classes_ = np.array(classes, dtype=np.int64 if indices and not names else None)
            model.n_features_in_ = n_f
            if model.combination == "multivariate":
                covariance = np.array(data["covariance"], dtype=float)
                if covariance.shape != (n_c, n_f, n_f):
                    raise ValueError(f"'covariance' must have shape {(n_c, n_f, n_f)}")
                if not (
                    np.all(np.isfinite(covariance))
                    and np.all(np.abs(covariance) <= MAX_MAGNITUDE)
                    and np.allclose(covariance, covariance.transpose(0, 2, 1))
                    and np.all(np.diagonal(covariance, axis1=1, axis2=2) >= MIN_VARIANCE)
                ):
                    raise ValueError(
                        "'covariance' must be finite and symmetric, its diagonal >= "
                        f"{MIN_VARIANCE:g}"
                    )
                model.covariance_ = covariance
                model._cholesky = np.linalg.cholesky(covariance)
            if model.combination == "mixture":
                mixtures = data["mixtures"]
                if not isinstance(mixtures, list) or len(mixtures) != n_c:
                    raise ValueError(f"'mixtures' must hold one mixture for each of {n_c} classes")
                model.mixtures_ = [_mixture_from(m, n_f, model.max_components) for m in mixtures]
                model._packed_mixtures()
        except (KeyError, TypeError, ValueError, np.linalg.LinAlgError) as error:
            raise KnowledgeFileError(path, f"inconsistent perception file ({error})") from None
        return model, list(features)

    def save(self, path: str | Path, features: Sequence[str]) -> None:
        """Write the classifier and its feature names to a JSON file, atomically."""
        write_text_atomic(path, json.dumps(self.to_dict(features), indent=1) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> tuple[FeatureClassifier, list[str]]:
        """Read a file written by :meth:`save`; errors name the file (see :meth:`from_dict`)."""
        return cls.from_dict(read_json(path, KnowledgeFileError), path)
