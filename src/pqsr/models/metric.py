"""A metric context model (``--model metric``): where objects stand relative to each other, as
Gaussian mixtures, and the whole scene labelled at once, after Kunze et al., "Combining
top-down spatial reasoning and bottom-up object class recognition for scene understanding"
(IROS 2014), from the KTH/STRANDS group that recorded the KTH desks.

* Perception: the learned model's (a Gaussian mixture per class over the log-features,
  1 % uniform mixed in), so that the two compare context alone.
* Pairs: for every ordered pair of classes ``(a, b)``, a Gaussian mixture over the offset of a
  ``b`` from an ``a`` (centre to centre, in the table frame: x to the user's right, y away,
  z up), its number of components (1 to ``max_components``) chosen by BIC on the training
  scenes; a pair seen fewer than ``min_pairs`` times has none. *Choice:* the table frame, not
  the landmark's: the KTH table frames all face the user, while a landmark's own yaw is only
  known up to a half turn (a keyboard's box has no front).
* Background: one mixture over the offsets of all pairs (up to ``BACKGROUND_COMPONENTS``);
  each pair's density is mixed with it (``background`` share), so that an offset never seen
  for a pair costs at most ``log background``, and the pair score is the log-ratio
  ``log p(x | a, b) - log p_bg(x)``.
* Co-occurrence: the pointwise mutual information of two classes being on one desk,
  ``log P(a, b) - log P(a) P(b)`` over the training scenes (add-one smoothed).
* Scene score (:mod:`pqsr.context.joint`): ``sum_i log P_i(L_i) + weight / (k - 1) * sum_{i<j}
  [s(x_ij | L_i, L_j) + s(x_ji | L_j, L_i) + PMI(L_i, L_j)]``. *Choice:* the pair terms are
  averaged over an object's neighbours (``weight / (k - 1)``), not summed as in a plain product
  of densities, so a desk of 30 objects does not drown perception; ``weight`` is chosen from
  ``weight_grid`` (0 included: no context) by the log-loss of labelling each object alone on
  the training desks, in three groups of desks, each perceived by a perception fitted
  without its desk and scored by pair mixtures fitted without its group. With one training
  desk there is nothing to validate on, and the weight is 0. (Mixtures fitted on every
  training desk, the held-out ones included, would score their own desks and trust context
  far too much.)
* Labelling (``joint``): ``anneal`` (the paper's simulated annealing, seeded by ``seed``),
  ``icm``, ``exact`` (small scenes), or ``none``: each object alone, its neighbours weighed by
  their perceived distributions (one mean-field step).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar, cast

import numpy as np

from ..context.joint import conditionals, label_scene, symmetric
from ..core.params import Constraint, Grid, Interval, Options
from ..core.params import is_number as _number
from ..core.scene import Scene
from ..errors import some_of
from ..perception.classifier import PERCEPTIONS, FeatureClassifier
from ..perception.front_ends import Observation
from ..relations.fields import FieldGrid, grid_targets
from ..search.maps import TableGrid
from .base import SEARCH_BLOCK, Recognition, SceneModel
from .fitting import (
    PERCEPTION_CONSTRAINTS,
    SEED,
    fit_perception,
    normalised_log,
    perceive_with,
    scored_scene,
    softmax,
)

BACKGROUND_COMPONENTS = 5
"""Most components of the background mixture over every pair's offset."""

REG_COVAR = 1e-4
"""Added to each mixture covariance's diagonal (m², a centimetre's spread)."""

WEIGHT_GRID = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)

INNER_FOLDS = 3
"""Groups of training desks the weight is validated on (pair mixtures refitted without each)."""

MAX_ABS = 1e6
"""Bound on every number read from a model file (offsets, log-weights, scores)."""


class Mixture:
    """A Gaussian mixture's parameters and log-density (the fitted ones of scikit-learn's
    ``GaussianMixture``, kept as arrays so a model file holds them).

    Parameters
    ----------
    weights : ndarray of shape (m,)
    means : ndarray of shape (m, d)
    covariances : ndarray of shape (m, d, d)
        Symmetric positive definite.
    """

    def __init__(self, weights: np.ndarray, means: np.ndarray, covariances: np.ndarray) -> None:
        weights = np.asarray(weights, dtype=float)
        means = np.asarray(means, dtype=float)
        covariances = np.asarray(covariances, dtype=float)
        m = len(weights)
        if means.ndim != 2 or len(means) != m or covariances.shape != (m, *means.shape[1:] * 2):
            raise ValueError("a mixture needs weights (m,), means (m, d), covariances (m, d, d)")
        if m == 0 or not (np.isfinite(weights).all() and (weights > 0).all()):
            raise ValueError("a mixture's weights must be positive")
        if not (np.isfinite(means).all() and np.abs(means).max() <= MAX_ABS):
            raise ValueError("a mixture's means must be finite")
        if not np.allclose(covariances, covariances.transpose(0, 2, 1), atol=1e-12):
            raise ValueError("a mixture's covariances must be symmetric")
        try:
            cholesky = np.linalg.cholesky(covariances)
        except np.linalg.LinAlgError:
            raise ValueError("a mixture's covariances must be positive definite") from None
        diagonal = np.diagonal(cholesky, axis1=1, axis2=2)
        if not (np.isfinite(diagonal).all() and diagonal.min() > 1e-4):
            raise ValueError("a mixture's covariances must spread at least 0.1 mm")
        self.weights = weights / weights.sum()
        self.means = means
        self.covariances = covariances
        self._inverse_cholesky = np.linalg.inv(cholesky)
        self._log_norm = (
            np.log(self.weights)
            - np.log(diagonal).sum(axis=1)
            - 0.5 * means.shape[1] * np.log(2 * np.pi)
        )

    @classmethod
    def fit(cls, x: np.ndarray, max_components: int, min_per_component: int, seed: int) -> Mixture:
        """The mixture of 1 to ``max_components`` components (at least ``min_per_component``
        samples each) with the least BIC on ``x`` (n, d)."""
        from sklearn.mixture import GaussianMixture

        best, best_bic = None, np.inf
        for n in range(1, max_components + 1):
            if n > 1 and len(x) < n * min_per_component:
                break
            gmm = GaussianMixture(
                n, covariance_type="full", reg_covar=REG_COVAR, random_state=seed, max_iter=200
            ).fit(x)
            bic = gmm.bic(x)
            if bic < best_bic:
                best, best_bic = gmm, bic
        assert best is not None
        return cls(best.weights_, best.means_, best.covariances_)

    def log_density(self, x: np.ndarray) -> np.ndarray:
        """``log p(x)`` of each row of ``x`` (..., d): shape (...)."""
        centred = x[..., None, :] - self.means  # (..., m, d)
        z = np.einsum("mij,...mj->...mi", self._inverse_cholesky, centred)
        terms = self._log_norm - 0.5 * np.einsum("...mi,...mi->...m", z, z)
        top = terms.max(axis=-1, keepdims=True)
        return cast(
            "np.ndarray", (top + np.log(np.exp(terms - top).sum(axis=-1, keepdims=True)))[..., 0]
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "weights": self.weights.tolist(),
            "means": self.means.tolist(),
            "covariances": self.covariances.tolist(),
        }

    @classmethod
    def from_dict(cls, data: Any) -> Mixture:
        if not isinstance(data, dict) or set(data) != {"weights", "means", "covariances"}:
            raise ValueError("a mixture must hold weights, means and covariances")
        return cls(
            np.asarray(data["weights"], float),
            np.asarray(data["means"], float),
            np.asarray(data["covariances"], float),
        )


def pair_offsets(scene: Scene) -> np.ndarray:
    """``x[i, j]``: centre of object ``j`` minus centre of object ``i``, table frame: (k, k, 3)."""
    centres = np.array([o.centre for o in scene.objects], dtype=float).reshape(-1, 3)
    return cast("np.ndarray", centres[None, :, :] - centres[:, None, :])


class MetricModel(SceneModel):
    """Gaussian mixtures of relative positions and joint labelling (``--model metric``).

    Parameters
    ----------
    joint : {"anneal", "icm", "exact", "none"}, default "anneal"
        How a scene is labelled (:mod:`pqsr.context.joint`); "none": each object alone.
    weight : float or "auto", default "auto"
        Weight of the averaged pair terms; "auto" chooses it from ``weight_grid`` on the
        training desks.
    max_components : int, default 3
        Most mixture components per class pair (BIC chooses).
    min_pairs : int, default 8
        Fewest training pairs of two classes for a mixture, and per component.
    background : float, default 0.05
        Share of the background density in each pair's.
    shrinkage, perception, uniform
        Perception's, as :class:`pqsr.models.learned.LearnedModel`.
    weight_grid : sequence of float
    seed : int, default 0
        Seeds the mixtures' fits and the annealing.
    unknown_quantile : float, default 0.01

    Attributes
    ----------
    classes_, features_, training_, unknown_threshold_, calibration_, perception_
        As the other models.
    pairs_ : dict of (int, int) to Mixture
        The offset mixture of each class pair seen ``min_pairs`` times.
    background_ : Mixture
    pmi_ : ndarray of shape (C, C)
        Co-occurrence (pointwise mutual information, symmetric).
    heights_ : ndarray of shape (C,)
        Median height of each class's centre above the table, for :meth:`where`.
    weight_ : float
    cv_log_loss_ : dict of float to float
        Training-desk log-loss of each weight candidate.
    """

    name = "metric"

    _parameter_constraints: ClassVar[dict[str, list[Constraint]]] = {
        **PERCEPTION_CONSTRAINTS,
        "weight": [Options(("auto",)), Interval(0, 1e3)],
        "max_components": [Interval(1, 20, whole=True)],
        "min_pairs": [Interval(2, 10**6, whole=True)],
        "background": [Interval(1e-6, 1, closed="left")],
        "weight_grid": [Grid(Interval(0, 1e3))],
        "seed": SEED,
    }

    def __init__(
        self,
        joint: str = "anneal",
        weight: float | str = "auto",
        max_components: int = 3,
        min_pairs: int = 8,
        background: float = 0.05,
        shrinkage: float = 10.0,
        perception: str = "mixture",
        uniform: float = 0.01,
        weight_grid: Sequence[float] = WEIGHT_GRID,
        seed: int = 0,
        unknown_quantile: float = 0.01,
    ) -> None:
        self.joint = joint
        self.weight = weight
        self.max_components = max_components
        self.min_pairs = min_pairs
        self.background = background
        self.shrinkage = shrinkage
        self.perception = perception
        self.uniform = uniform
        self.weight_grid = weight_grid
        self.seed = seed
        self.unknown_quantile = unknown_quantile

    def describe(self) -> dict[str, Any]:
        """What the model is and what it chose, for the results."""
        return {
            "name": self.name,
            "perception": PERCEPTIONS[self.perception],
            "context": "Gaussian mixtures of relative positions (BIC) and co-occurrence, "
            f"labelled {'jointly by ' + self.joint if self.joint != 'none' else 'alone'}",
            "joint": self.joint,
            "weight": getattr(self, "weight_", self.weight),
            "max_components": self.max_components,
            "min_pairs": self.min_pairs,
            "background": self.background,
            "pairs_modelled": len(getattr(self, "pairs_", {})),
        }

    def _perception(self, items: Sequence[Observation]) -> FeatureClassifier:
        return fit_perception(items, self.perception, self.shrinkage)

    def _new_perception(self, items: Sequence[Observation]) -> FeatureClassifier:
        return self._perception(items)

    def _default_uniform(self) -> float:
        return float(self.uniform)

    def fit(self, items: Sequence[Observation]) -> MetricModel:
        """Fit perception, the pair mixtures, co-occurrence and the weight."""
        classes = self._fit_common(items)
        perception = self._perception(items)
        inner = self._inner_perceptions(items, self._perception)
        self._fit_unknown(items, perception, inner)
        self.background_, self.pairs_, self.pmi_ = self._fit_tables(items)
        heights: list[list[float]] = [[] for _ in classes]  # each class's centre, for `where`
        for item in items:
            for row in np.flatnonzero(item.scored).tolist():
                heights[int(item.labels[row])].append(float(item.scene.objects[row].centre[2]))
        self.heights_ = np.array([np.median(h) if h else 0.0 for h in heights])
        self.perception_ = perception
        self.cv_log_loss_: dict[float, float] = {}
        if self.weight != "auto":
            self.weight_ = float(self.weight)
        elif len({o.group for o in items}) < 2:
            self.weight_ = 0.0  # no held-out desk to validate context on: perception alone
        else:
            self.weight_, self.cv_log_loss_ = self._choose_weight(items, inner)
        return self

    def _fit_tables(
        self, items: Sequence[Observation]
    ) -> tuple[Mixture, dict[tuple[int, int], Mixture], np.ndarray]:
        """The background mixture, the pair mixtures and the co-occurrence of ``items``."""
        n_classes = len(self.classes_)
        offsets: dict[tuple[int, int], list[np.ndarray]] = {}
        present = np.zeros((len(items), n_classes), dtype=bool)
        for s, item in enumerate(items):
            scene = scored_scene(item)
            labels = item.labels[item.scored]
            present[s, labels] = True
            x = pair_offsets(scene)
            for i, a in enumerate(labels):
                for j, b in enumerate(labels):
                    if i != j:
                        offsets.setdefault((int(a), int(b)), []).append(x[i, j])
        every = np.array([v for rows in offsets.values() for v in rows]).reshape(-1, 3)
        if len(every) < 2:
            raise ValueError("the training scenes hold fewer than two pairs of objects")
        background = Mixture.fit(every, BACKGROUND_COMPONENTS, self.min_pairs, self.seed)
        pairs = {
            pair: Mixture.fit(np.array(rows), self.max_components, self.min_pairs, self.seed)
            for pair, rows in sorted(offsets.items())
            if len(rows) >= self.min_pairs
        }
        n = len(items)
        single = (present.sum(axis=0) + 1.0) / (n + 2.0)
        both = (present.T.astype(float) @ present + 1.0) / (n + 2.0)
        return background, pairs, np.log(both) - np.log(np.outer(single, single))

    def _choose_weight(
        self, items: Sequence[Observation], inner: Mapping[str, FeatureClassifier]
    ) -> tuple[float, dict[float, float]]:
        """The weight of least log-loss, each object labelled alone: the training desks in
        ``INNER_FOLDS`` groups, each group's scenes perceived by a perception fitted without
        their desk and scored by pair mixtures fitted without the group."""
        import copy

        desks = sorted({o.group for o in items})
        folds = min(INNER_FOLDS, len(desks))
        unary, pair_terms, truth = [], [], []
        for f in range(folds):
            held = set(desks[f::folds])
            rest = [o for o in items if o.group not in held]
            if not any(o.scored.sum() > 1 for o in rest):
                continue
            judge_tables = copy.copy(self)
            judge_tables.background_, judge_tables.pairs_, judge_tables.pmi_ = self._fit_tables(
                rest
            )
            for item in items:
                judge = inner.get(item.group)
                if item.group not in held or judge is None or not item.scored.any():
                    continue
                P = perceive_with(judge, item.features, len(self.classes_), self.uniform)
                unary.append(np.log(P)[item.scored])
                pair_terms.append(judge_tables._mean_field(item.scene, P, 1.0)[item.scored])
                truth.append(item.labels[item.scored])
        if not truth:
            return 0.0, {}
        u, c, y = np.concatenate(unary), np.concatenate(pair_terms), np.concatenate(truth)
        losses = {}
        for w in self.weight_grid:
            right = softmax(u + w * c)[np.arange(len(y)), y]
            losses[float(w)] = float(-np.log(np.maximum(right, 1e-300)).mean())
        return min(losses, key=lambda w: (losses[w], w)), losses

    # -- using -----------------------------------------------------------------------------

    def pair_scores(self, scene: Scene) -> np.ndarray:
        """``s[i, j, a, b]``: how much more likely object ``j`` stands where it does from
        ``i`` if they are ``a`` and ``b`` than any pair, plus half their co-occurrence;
        shape (k, k, C, C), zero on the diagonal."""
        self._check_fitted()
        k, n_classes = len(scene), len(self.classes_)
        out = np.zeros((k, k, n_classes, n_classes))
        if k < 2:
            return out
        if self.pairs_:
            pairs = np.array(list(self.pairs_))
            ratios = self._log_ratios(pair_offsets(scene).reshape(-1, 3))
            out[:, :, pairs[:, 0], pairs[:, 1]] = ratios.reshape(k, k, -1)
        out += 0.5 * self.pmi_[None, None]
        out[np.arange(k), np.arange(k)] = 0.0
        return out

    def _log_ratios(self, x: np.ndarray) -> np.ndarray:
        """Each pair's score of every offset (n, 3): ``log((1 - b) p(x | a, b) / p_bg(x) +
        b)`` with ``b`` the ``background`` share, in the order of ``pairs_``: shape (n, P)."""
        background = self.background_.log_density(x)
        ratio = np.exp(np.clip(self._pair_log_densities(x) - background[:, None], -50.0, 50.0))
        return cast("np.ndarray", np.log((1.0 - self.background) * ratio + self.background))

    def _components(self) -> tuple[np.ndarray, ...]:
        """Every pair mixture's components stacked, for :meth:`_pair_log_densities`: sizes,
        starts, ``L^-1`` as one (3, M * 3) projection, ``L^-1 mean`` (M * 3,) and the log
        normalisers (M,), in float32 (log-densities to 1e-6, twice as fast as float64).
        Kept until ``pairs_`` is another table."""
        cached = getattr(self, "_stacked_components", None)
        if cached is not None and cached[0] is self.pairs_:
            return cast("tuple[np.ndarray, ...]", cached[1])
        mixtures = list(self.pairs_.values())
        sizes = np.array([len(m.weights) for m in mixtures])
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        means = np.concatenate([m.means for m in mixtures])  # (M, 3)
        inverse = np.concatenate([m._inverse_cholesky for m in mixtures])  # (M, 3, 3)
        stack = (
            sizes,
            starts,
            inverse.transpose(2, 0, 1).reshape(3, -1).astype(np.float32),
            np.einsum("mij,mj->mi", inverse, means).reshape(-1).astype(np.float32),
            np.concatenate([m._log_norm for m in mixtures]).astype(np.float32),
        )
        self._stacked_components = (self.pairs_, stack)
        return stack

    def _pair_log_densities(self, x: np.ndarray) -> np.ndarray:
        """``log p(x | a, b)`` of every offset (n, 3) under every pair's mixture, in the
        order of ``pairs_``: shape (n, P). All components at once (z = L^-1 (x - mean) of
        every component as one product), in blocks of offsets."""
        sizes, starts, project, shift, log_norm = self._components()
        x = np.asarray(x, dtype=np.float32)
        n_components = len(log_norm)
        out = np.empty((len(x), len(sizes)))
        block = max(1, 2**20 // n_components)
        for start in range(0, len(x), block):
            z = (x[start : start + block] @ project - shift).reshape(-1, n_components, 3)
            terms = log_norm - 0.5 * np.einsum("bmi,bmi->bm", z, z)
            top = np.maximum.reduceat(terms, starts, axis=1)
            spread = np.exp(terms - np.repeat(top, sizes, axis=1))
            out[start : start + block] = top + np.log(np.add.reduceat(spread, starts, axis=1))
        return out

    def _pairwise(self, scene: Scene, weight: float) -> np.ndarray:
        """The joint score's pairwise term (:func:`pqsr.context.joint.symmetric`), weighted and
        averaged over the neighbours."""
        k = len(scene)
        return np.asarray(symmetric(self.pair_scores(scene)) * (weight / max(k - 1, 1)))

    def _mean_field(self, scene: Scene, P: np.ndarray, weight: float) -> np.ndarray:
        """Each object's pair terms, its neighbours weighed by ``P``: (k, C)."""
        return cast("np.ndarray", np.einsum("ijab,jb->ia", self._pairwise(scene, weight), P))

    def _map_scores(
        self, scene: Scene, class_name: str, grid: TableGrid, P: np.ndarray
    ) -> np.ndarray:
        """Scores of the free cells (n_free,): ``exp`` of the weighted mean pair terms a
        ``class_name`` at the cell (its centre at the class's median height) would have with
        the objects present, each weighed by ``P``."""
        c = self.classes_.index(class_name)
        n = len(grid.points)
        if not len(scene) or not n:
            return np.ones(n)
        cells = np.column_stack([grid.points, np.full(n, grid.top + self.heights_[c])])
        references = np.array([o.centre for o in scene.objects], dtype=float)
        pairs = np.array(list(self.pairs_)).reshape(-1, 2)
        landmarks = pairs[pairs[:, 1] == c, 0]  # the pairs (b, c): c seen from a b
        columns = np.flatnonzero(pairs[:, 1] == c)
        scores = np.zeros(n)
        for start in range(0, n, SEARCH_BLOCK):  # bounded memory on large grids and scenes
            x = cells[None, start : start + SEARCH_BLOCK] - references[:, None]  # (k, m, 3)
            total = 0.5 * (P @ self.pmi_[:, c])[:, None] * np.ones(x.shape[1])
            if len(columns):
                ratios = self._log_ratios(x.reshape(-1, 3))[:, columns].reshape(*x.shape[:2], -1)
                total += np.einsum("kmp,kp->km", ratios, P[:, landmarks])
            scores[start : start + SEARCH_BLOCK] = np.exp(self.weight_ * total.mean(axis=0))
        return scores

    def perceive(self, item: Observation) -> np.ndarray:
        return self._perceive_own(item)

    def context_log_ratio(self, scene: Scene, probabilities: np.ndarray) -> np.ndarray:
        """The pair terms of each object, its neighbours weighed by ``probabilities``."""
        from ..relations.fields import check_probabilities

        self._check_fitted()
        P = check_probabilities(probabilities, len(scene), len(self.classes_))
        return self._mean_field(scene, P, 1.0)

    def _context_weight(self) -> float:
        return self.weight_

    def label_jointly(
        self, scene: Scene, probabilities: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`pqsr.models.base.SceneModel.label_jointly`, searched on the pair table
        (:func:`pqsr.context.joint.label_scene`) rather than through the context function."""
        from ..relations.fields import check_probabilities

        self._check_fitted()
        P = check_probabilities(probabilities, len(scene), len(self.classes_))
        tau, beta = self.rerank_weights()
        unary = tau * normalised_log(P)
        pairwise = self._pairwise(scene, beta)
        labels, _ = label_scene(unary, pairwise, self.joint, self.seed)
        return labels, conditionals(labels, unary, pairwise)

    def recognise(self, item: Observation, perceived: np.ndarray | None = None) -> Recognition:
        """Labelled jointly (``joint``), or each object alone: :meth:`rerank`, its
        neighbours weighed by their perceived distributions."""
        P = self.perceive(item) if perceived is None else np.asarray(perceived, dtype=float)
        if self.joint == "none":
            after = self.rerank(item.scene, P)
        else:
            after = self.label_jointly(item.scene, P)[1]
        return Recognition(P, after, after, self.unknown(item))

    def field_grid(
        self,
        reference: str,
        target: str | None = None,
        relation: str | None = None,
        half_width: float = 1.0,
        resolution: int = 161,
    ) -> FieldGrid:
        """Where the model says a ``target`` stands around a ``reference`` at the origin: the
        pair term a target centred at each grid point (at its class's median height) would
        have, ``log((1 - b) p(x | reference, target) / p_bg(x) + b)``; positive where the
        placement speaks for ``target``. The metric model has no qualitative relations, so
        ``relation`` must be None; ``target`` is required.

        Raises
        ------
        ValueError
            For an unknown class, a relation, no target, or a pair the model has no mixture of.
        """
        self._check_fitted()
        if relation is not None:
            raise ValueError("the metric model has no qualitative relations; leave relation out")
        if target is None:
            raise ValueError("the metric model's fields are of one target class; give target")
        for name in (reference, target):
            if name not in self.classes_:
                raise ValueError(f"unknown class {name!r}; known: {some_of(self.classes_, 20)}")
        pair = (self.classes_.index(reference), self.classes_.index(target))
        if pair not in self.pairs_:
            raise ValueError(f"the model has no mixture of a {target} around a {reference}")
        xs, _ = grid_targets(np.ones(3), 0.0, half_width, resolution)
        gx, gy = np.meshgrid(xs, xs)
        dz = self.heights_[pair[1]] - self.heights_[pair[0]]
        offsets = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, dz)])
        column = list(self.pairs_).index(pair)
        values = self._log_ratios(offsets)[:, column].reshape(resolution, resolution)
        extents = np.full(3, 0.1)  # the metric model keeps no sizes: a marker at the origin
        return FieldGrid(xs, xs, values, extents)

    def _fitted_to_dict(self) -> dict[str, Any]:
        return {
            "weight": self.weight_,
            "background": self.background_.to_dict(),
            "pairs": [{"classes": [a, b], **m.to_dict()} for (a, b), m in self.pairs_.items()],
            "pmi": self.pmi_.tolist(),
            "heights": self.heights_.tolist(),
        }

    def _fitted_from_dict(self, data: dict[str, Any], path: Path) -> None:
        n_classes = len(self.classes_)
        weight = data["weight"]
        if not (_number(weight) and 0 <= weight <= 1e3):
            raise ValueError("'weight' must be a number in [0, 1000]")
        pmi = np.asarray(data["pmi"], dtype=float)
        if pmi.shape != (n_classes, n_classes) or not np.isfinite(pmi).all():
            raise ValueError(f"'pmi' must be a finite {n_classes} x {n_classes} table")
        if np.abs(pmi).max(initial=0.0) > 50:
            raise ValueError("'pmi' holds values no fit writes (beyond +-50)")
        pairs = {}
        if not isinstance(data["pairs"], list):
            raise ValueError("'pairs' must be a list")
        for entry in data["pairs"]:
            if not isinstance(entry, dict) or "classes" not in entry:
                raise ValueError("each pair must name its classes")
            a, b = entry["classes"]
            if not all(type(c) is int and 0 <= c < n_classes for c in (a, b)):
                raise ValueError("a pair's classes must be class indices")
            mixture = Mixture.from_dict({k: v for k, v in entry.items() if k != "classes"})
            if mixture.means.shape[1] != 3:
                raise ValueError("a pair's mixture must be over 3-D offsets")
            pairs[(a, b)] = mixture
        background = Mixture.from_dict(data["background"])
        if background.means.shape[1] != 3:
            raise ValueError("the background mixture must be over 3-D offsets")
        heights = np.asarray(data["heights"], dtype=float)
        if heights.shape != (n_classes,) or not (np.abs(heights) <= 100).all():
            raise ValueError(f"'heights' must be {n_classes} heights in [-100, 100] m")
        self.heights_ = heights
        self.weight_, self.pmi_ = float(weight), pmi
        self.pairs_, self.background_ = pairs, background
        self.cv_log_loss_ = {}
