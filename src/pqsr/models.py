"""Complete recognition models: perception plus context, fitted on observations of scenes.

``paper`` (:class:`PaperModel`)
    The paper exactly as ``METHOD.md`` reads it: the Eq. 1 classifier (weighted mean of
    per-feature posteriors) and the field intensity re-ranking ``P * FI`` with Eq. 15 knowledge
    and the relations of :meth:`pqsr.relations.RelationParams.paper`.
``learned`` (:class:`LearnedModel`, the default)
    A multivariate Gaussian per class over the log-features (correlated features are not
    double-counted, so perception alone is already stronger), mixed with 1 % of a uniform
    distribution so that a class missing from the training scenes is unlikely rather than
    impossible; then the learned context model of :mod:`pqsr.context`, trained on perceived
    distributions from inner cross-validation over the training desks, with its regularisation
    and its weight against perception chosen there.

    Context learned on one owner's desk does not transfer to another's, and with fewer than
    ``min_desks`` (3) training desks there is no held-out desk to find that out on: the
    inner cross-validation would run within a desk and trust context far too much (measured:
    6 scenes of one desk, accuracy 0.88 falls to 0.78). Then the model uses no context: the
    paper's field intensity was measured as the alternative and, over this perception, gains
    2 objects in 1038 while raising log-loss from 0.64 to 0.85 (at any floor from 0.01 to 0.5).

Both follow scikit-learn's estimator contract where it fits data that are scenes rather than
one feature matrix: hyper-parameters are set in ``__init__`` and nothing else happens there
(``get_params``, ``set_params`` and ``sklearn.base.clone`` work), ``fit`` takes a sequence of
:class:`pqsr.observers.Observation` and returns the model, fitted attributes end in ``_``, a
model used before ``fit`` raises :class:`pqsr.errors.NotFittedError`, and per scene
``predict_proba(observation)`` gives a ``(k, C)`` distribution whose columns are ``classes_``
and ``predict(observation)`` the ``k`` labels. ``recognise`` gives what an evaluation needs:
perception's distribution, the re-ranked one and the unnormalised score that Table 3 averages;
``rerank(scene, P)`` re-ranks any detector's distributions.

A new model is a class with these methods and a line in :data:`MODELS`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator

from .context import (
    DEFAULT_ALPHA_GRID,
    DEFAULT_C_GRID,
    ContextClassifier,
    blend,
    choose_blend_weight,
    context_features,
    feature_names,
    normalised_probabilities,
    spread_columns,
)
from .errors import NotFittedError
from .fields import VIEWER, FieldGrid, grid_targets, reference_at_origin
from .knowledge import SpatialKnowledge
from .observers import Observation
from .perception import FeatureClassifier
from .relations import RELATION_NAMES, Boxes, RelationParams, compute_relations, weighted_relations
from .scene import Scene


@dataclass(frozen=True)
class Recognition:
    """A model's output for one scene: arrays of shape (k, C) over all its objects.

    Attributes
    ----------
    before : ndarray
        Perception's distributions.
    after : ndarray
        Re-ranked distributions (rows sum to 1).
    scores : ndarray
        Unnormalised re-ranked scores, as Table 3 averages them (``P * FI`` for the paper's
        model, the re-ranked probability for the learned one).
    """

    before: np.ndarray
    after: np.ndarray
    scores: np.ndarray


def class_set(items: Sequence[Observation]) -> tuple[str, ...]:
    """The class set of observations, which must all share it."""
    if not items:
        raise ValueError("no training scenes")
    classes = items[0].classes
    if any(o.classes != classes for o in items):
        raise ValueError("the training observations have different class sets")
    return classes


def _training_set(items: Sequence[Observation]) -> tuple[np.ndarray, np.ndarray]:
    X = [o.features[o.scored] for o in items]
    y = [o.labels[o.scored] for o in items]
    if not X or sum(len(v) for v in y) == 0:
        raise ValueError("no training objects of the class set")
    return np.concatenate(X), np.concatenate(y)


def _perceive(
    model: FeatureClassifier, features: np.ndarray, n_classes: int, uniform: float = 0.0
) -> np.ndarray:
    P = np.zeros((len(features), n_classes))
    if len(features):
        P[:, model.classes_] = model.predict_proba(features)
    # An object unlike every class gets a uniform distribution rather than none.
    P = np.where(P.sum(axis=1, keepdims=True) > 0, P, 1.0 / n_classes)
    return (1.0 - uniform) * P + uniform / n_classes


def _scored_scene(item: Observation) -> Scene:
    return item.scene.replace(objects=[item.scene.objects[i] for i in np.flatnonzero(item.scored)])


class _SceneModel(BaseEstimator):
    """What both models share: checks, labels from distributions, and the contract."""

    name = ""

    def _check_fitted(self) -> None:
        if not hasattr(self, "perception_"):
            raise NotFittedError(
                f"this {type(self).__name__} is not fitted; call fit() with observations first"
            )

    def perceive(self, item: Observation) -> np.ndarray:
        """Perception's distribution of every object: ndarray of shape (k, C)."""
        raise NotImplementedError

    def rerank(self, scene: Scene, probabilities: np.ndarray) -> np.ndarray:
        """Re-rank distributions ``(k, C)`` (columns ``classes_``) with the scene's context."""
        raise NotImplementedError

    def recognise(self, item: Observation) -> Recognition:
        """Perception, re-ranked distribution and Table 3's score for every object."""
        raise NotImplementedError

    def predict_proba(self, item: Observation) -> np.ndarray:
        """The re-ranked distribution of every object: ndarray of shape (k, C), rows sum to 1."""
        return self.recognise(item).after

    def predict(self, item: Observation) -> np.ndarray:
        """The re-ranked label of every object: ndarray of str, shape (k,)."""
        after = self.predict_proba(item)
        return np.array(self.classes_, dtype=object)[np.argmax(after, axis=1)]


class PaperModel(_SceneModel):
    """Eq. 1 perception and the paper's field-intensity re-ranking (``--model paper``).

    Parameters
    ----------
    relation_params : RelationParams, optional
        By default the paper's (:meth:`RelationParams.paper`).
    denominator, smoothing, reference, fi_floor
        As :class:`pqsr.knowledge.SpatialKnowledge`.

    Attributes
    ----------
    classes_ : tuple of str
    perception_ : FeatureClassifier
        Eq. 1, fitted on the class indices.
    knowledge_ : SpatialKnowledge
        Eq. 15, fitted on the training scenes' objects of the class set.
    """

    name = "paper"

    def __init__(
        self,
        relation_params: RelationParams | None = None,
        denominator: str = "targets",
        smoothing: float = 1e-3,
        reference: str = "soft",
        fi_floor: float = 0.01,
    ) -> None:
        self.relation_params = relation_params
        self.denominator = denominator
        self.smoothing = smoothing
        self.reference = reference
        self.fi_floor = fi_floor

    def _relation_params(self) -> RelationParams:
        return RelationParams.paper() if self.relation_params is None else self.relation_params

    def describe(self) -> dict:
        """What the model is, for the results."""
        return {"name": self.name, "perception": "Eq. 1 (mean of per-feature posteriors)",
                "context": "field intensity P * FI (Def. 9)",
                "relation_params": self._relation_params().to_dict(),
                "denominator": self.denominator, "smoothing": self.smoothing,
                "reference": self.reference, "fi_floor": self.fi_floor}  # fmt: skip

    def fit(self, items: Sequence[Observation]) -> PaperModel:
        """Fit Eq. 1 perception and Eq. 15 knowledge on training observations."""
        self.classes_ = class_set(items)
        X, y = _training_set(items)
        perception = FeatureClassifier(combination="mean").fit(X, y)
        self.knowledge_ = SpatialKnowledge(
            classes=self.classes_, relation_params=self._relation_params(),
            denominator=self.denominator, smoothing=self.smoothing,  # type: ignore[arg-type]
            reference=self.reference, fi_floor=self.fi_floor,  # type: ignore[arg-type]
        ).fit(_scored_scene(o) for o in items)  # fmt: skip
        self.perception_ = perception
        return self

    def perceive(self, item: Observation) -> np.ndarray:
        self._check_fitted()
        return _perceive(self.perception_, item.features, len(self.classes_))

    def rerank(self, scene: Scene, probabilities: np.ndarray) -> np.ndarray:
        self._check_fitted()
        return self.knowledge_.rerank(scene, probabilities)

    def recognise(self, item: Observation) -> Recognition:
        P = self.perceive(item)
        return Recognition(
            P, self.knowledge_.rerank(item.scene, P), self.knowledge_.scores(item.scene, P)
        )

    def field_grid(
        self,
        relation: str,
        reference: str,
        target: str | None = None,
        half_width: float = 1.0,
        resolution: int = 161,
    ) -> FieldGrid:
        """The field ``f(r, target, reference) * r(t, s)`` the model uses, on a top-down grid
        (:meth:`pqsr.knowledge.SpatialKnowledge.field_grid`)."""
        self._check_fitted()
        return self.knowledge_.field_grid(relation, reference, target, half_width, resolution)


class LearnedModel(_SceneModel):
    """Multivariate perception and a learned, stacked context model (``--model learned``).

    Parameters
    ----------
    relation_params : RelationParams, optional
        Relations of the context features; the symmetric default by default.
    shrinkage : float, default 10.0
        ``tau`` of the multivariate perception.
    C : float or "auto", default "auto"
        Inverse regularisation of the context regression ("auto": chosen from ``C_grid`` by
        cross-validation over the training desks).
    alpha : float or "auto", default "auto"
        Weight of context against perception (:func:`pqsr.context.blend`); "auto" chooses it
        from ``alpha_grid`` on the out-of-fold context of the training desks.
    uniform : float, default 0.01
        Share of a uniform distribution mixed into perception.
    min_desks : int, default 3
        Fewest training desks on which context is learned at all.
    C_grid, alpha_grid : sequence of float

    Attributes
    ----------
    classes_ : tuple of str
    perception_ : FeatureClassifier
        Multivariate, fitted on the class indices.
    context_ : ContextClassifier or None
        None with fewer than ``min_desks`` training desks.
    context_columns_ : ndarray of int
        Class-set index of each of ``context_.classes_``.
    alpha_ : float
        The weight of context in the blend (0 without context).
    cv_blend_log_loss_ : dict of float to float
        Out-of-fold log-loss of each alpha candidate.
    knowledge_ : SpatialKnowledge
        Statistics of the training scenes (typical sizes, Eq. 15), for drawing its fields.
    """

    name = "learned"

    def __init__(
        self,
        relation_params: RelationParams | None = None,
        shrinkage: float = 10.0,
        C: float | str = "auto",
        alpha: float | str = "auto",
        uniform: float = 0.01,
        min_desks: int = 3,
        C_grid: Sequence[float] = DEFAULT_C_GRID,
        alpha_grid: Sequence[float] = DEFAULT_ALPHA_GRID,
    ) -> None:
        self.relation_params = relation_params
        self.shrinkage = shrinkage
        self.C = C
        self.alpha = alpha
        self.uniform = uniform
        self.min_desks = min_desks
        self.C_grid = C_grid
        self.alpha_grid = alpha_grid

    def _relation_params(self) -> RelationParams:
        return RelationParams() if self.relation_params is None else self.relation_params

    def describe(self) -> dict:
        """What the model is and what it chose, for the results."""
        stacked = getattr(self, "context_", None) is not None
        context = getattr(self, "context_", None)
        chosen = {"C": context.C_, "alpha": self.alpha_} if context is not None else {}
        return {"name": self.name, "perception": "multivariate Gaussian on log-features",
                "context": "logistic regression on relation features (pqsr.context)" if stacked
                else "none: fewer than min_desks training desks to validate it on",
                "relation_params": self._relation_params().to_dict(),
                "shrinkage": self.shrinkage, "uniform": self.uniform,
                "min_desks": self.min_desks, **chosen}  # fmt: skip

    def _perception(self, items: Sequence[Observation]) -> FeatureClassifier:
        X, y = _training_set(items)
        return FeatureClassifier(combination="multivariate", shrinkage=self.shrinkage).fit(X, y)

    def _features(self, scene: Scene, P: np.ndarray) -> np.ndarray:
        weighted = weighted_relations(
            Boxes.of(scene), scene.viewpoint.rotation, normalised_probabilities(P),
            self._relation_params(), dtype=np.float32,
        )  # fmt: skip
        return context_features(None, P, weighted)

    def fit(self, items: Sequence[Observation]) -> LearnedModel:
        """Fit perception, then context on inner cross-validated perception by desk.

        Perception fitted without a desk perceives that desk; the context regression learns
        from those distributions, so it corrects the mistakes perception really makes.
        """
        if self.alpha != "auto" and not (
            isinstance(self.alpha, int | float) and 0 <= self.alpha <= 1
        ):
            raise ValueError(f"alpha must be in [0, 1] or 'auto'; got {self.alpha!r}")
        classes = class_set(items)
        groups = [o.group for o in items]
        perception = self._perception(items)
        self.knowledge_ = SpatialKnowledge(
            classes=classes, relation_params=self._relation_params()
        ).fit(_scored_scene(o) for o in items)
        self.classes_ = classes
        self.context_: ContextClassifier | None = None
        self.context_columns_ = np.zeros(0, dtype=int)
        self.alpha_ = 0.0
        self.cv_blend_log_loss_: dict[float, float] = {}
        if len(set(groups)) < self.min_desks:
            self.perception_ = perception
            return self
        X, y, g = [], [], []
        for held_out in sorted(set(groups)):
            inner = [o for o, name in zip(items, groups, strict=True) if name != held_out]
            if not any(o.scored.any() for o in inner):
                continue
            inner_perception = self._perception(inner)
            for item, name in zip(items, groups, strict=True):
                if name != held_out or not item.scored.any():
                    continue
                P = _perceive(inner_perception, item.features, len(classes), self.uniform)
                features = self._features(item.scene, P)
                X.append(features[item.scored])
                y.append(item.labels[item.scored])
                g.extend([held_out] * int(item.scored.sum()))
        features, labels = np.concatenate(X), np.concatenate(y)
        context = ContextClassifier(C=self.C, C_grid=self.C_grid).fit(features, labels, np.array(g))
        columns = context.classes_.astype(int)
        if self.alpha != "auto":
            self.alpha_ = float(self.alpha)
        elif context.cv_proba_ is not None:
            log_q = np.log(spread_columns(context.cv_proba_, columns, len(classes)))
            self.alpha_, self.cv_blend_log_loss_ = choose_blend_weight(
                features[:, : len(classes)], log_q, labels, self.alpha_grid
            )
        self.context_, self.context_columns_ = context, columns
        self.perception_ = perception
        return self

    def perceive(self, item: Observation) -> np.ndarray:
        self._check_fitted()
        return _perceive(self.perception_, item.features, len(self.classes_), self.uniform)

    def rerank(self, scene: Scene, probabilities: np.ndarray) -> np.ndarray:
        """Re-rank distributions ``(k, C)`` for ``scene``.

        Without learned context (fewer than ``min_desks`` training desks) they come back
        normalised and otherwise unchanged.
        """
        self._check_fitted()
        P = np.asarray(probabilities, dtype=float)
        if self.context_ is None:
            return P / P.sum(axis=1, keepdims=True)
        features = self._features(scene, P)
        Q = np.zeros((len(P), len(self.classes_)))
        Q[:, self.context_columns_] = self.context_.predict_proba(features)
        log_q = np.log(np.maximum(Q, 1e-6))
        return blend(features[:, : len(self.classes_)], log_q, self.alpha_)

    def recognise(self, item: Observation) -> Recognition:
        P = self.perceive(item)
        after = self.rerank(item.scene, P)
        return Recognition(P, after, after)

    def field_grid(
        self,
        reference: str,
        target: str,
        relation: str | None = None,
        half_width: float = 1.0,
        resolution: int = 161,
    ) -> FieldGrid:
        """The field the learned context uses, on a top-down grid.

        At each grid point: how much a reference of class ``reference`` (typical size, at the
        origin) raises the logit of ``target`` above the mean logit of all classes, through one
        relation or (``relation=None``) all of them. Positive: the placement speaks for
        ``target``.

        Raises
        ------
        ValueError
            If the model learned no context, or never saw a ``target``.
        """
        self._check_fitted()
        context = self.context_
        if context is None:
            raise ValueError("this model learned no context (fewer than min_desks training desks)")
        classes = list(self.classes_)
        names = feature_names(classes)
        coef = context.coef_ / context.scale_[None, :]
        rows = {int(c): i for i, c in enumerate(self.context_columns_)}
        if target not in classes or classes.index(target) not in rows:
            raise ValueError(f"the model never saw a {target}")
        if reference not in classes:
            raise ValueError(f"unknown class {reference!r}; known: {', '.join(classes)}")
        relative = coef[rows[classes.index(target)]] - coef.mean(axis=0)
        relations = [relation] if relation is not None else list(RELATION_NAMES)
        extents, elevation = self.knowledge_.typical_box(reference)
        references = reference_at_origin(extents, elevation)
        xs, boxes = grid_targets(*self.knowledge_.typical_box(target), half_width, resolution)
        values = compute_relations(
            boxes, VIEWER.rotation, self._relation_params(), relations, references
        )
        field = np.zeros(len(xs) ** 2)
        for r, name in enumerate(relations):
            field += relative[names.index(f"{name}(t, {reference})")] * values[r, :, 0]
        return FieldGrid(xs, xs, field.reshape(len(xs), len(xs)), extents)


MODELS: dict[str, type[PaperModel] | type[LearnedModel]] = {
    "paper": PaperModel,
    "learned": LearnedModel,
}
"""Every model by the name ``--model`` takes."""

DEFAULT_MODEL = "learned"


def make_model(name: str, **params: Any) -> PaperModel | LearnedModel:
    """A model by name, with its hyper-parameters.

    Examples
    --------
    >>> make_model("learned", min_desks=2).min_desks
    2
    """
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; known: {', '.join(MODELS)}")
    return MODELS[name](**params)
