"""Complete recognition models: perception plus context, fitted on labelled training scenes.

``paper``
    The paper exactly as ``METHOD.md`` reads it: the Eq. 1 classifier (weighted mean of
    per-feature posteriors) and the field intensity re-ranking ``P * FI`` with Eq. 15 knowledge
    and the relations of :meth:`pqsr.relations.RelationParams.paper`.
``learned`` (the default)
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

Every model takes :class:`Observation` items (a scene as evaluated, which of its objects are
scored, their features and labels) and returns, per scene, perception's distribution, the
re-ranked distribution and the unnormalised score that Table 3 averages.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .context import ContextClassifier, context_features, normalised_probabilities
from .knowledge import SpatialKnowledge
from .perception import FeatureClassifier
from .relations import Boxes, RelationParams, weighted_relations
from .scene import Scene


@dataclass(frozen=True)
class Observation:
    """A scene as the recogniser sees it.

    Attributes
    ----------
    scene : Scene
        The objects taking part (those of the class set, and others if kept as references).
    scored : ndarray of bool, shape (k,)
        Objects of the class set, which are learned from and evaluated.
    features : ndarray of shape (k, F)
        Perceived features of every object.
    labels : ndarray of int, shape (k,)
        Class index of each object, -1 for objects outside the class set.
    group : str
        The scene's desk.
    """

    scene: Scene
    scored: np.ndarray
    features: np.ndarray
    labels: np.ndarray
    group: str


@dataclass(frozen=True)
class Recognition:
    """A model's output for one scene: arrays of shape (k, C) over all its objects."""

    before: np.ndarray
    after: np.ndarray
    scores: np.ndarray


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
    P[:, model.classes_] = model.predict_proba(features)
    # An object unlike every class gets a uniform distribution rather than none.
    P = np.where(P.sum(axis=1, keepdims=True) > 0, P, 1.0 / n_classes)
    return (1.0 - uniform) * P + uniform / n_classes


class PaperModel:
    """Eq. 1 perception and the paper's field-intensity re-ranking (``--model paper``)."""

    name = "paper"

    def __init__(
        self,
        classes: Sequence[str],
        relation_params: RelationParams | None = None,
        denominator: str = "targets",
        smoothing: float = 1e-3,
        reference: str = "soft",
        fi_floor: float = 0.01,
    ) -> None:
        self.classes = tuple(classes)
        self.relation_params = (
            RelationParams.paper() if relation_params is None else relation_params
        )
        self.options = {"denominator": denominator, "smoothing": smoothing,
                        "reference": reference, "fi_floor": fi_floor}  # fmt: skip

    def describe(self) -> dict:
        return {"name": self.name, "perception": "Eq. 1 (mean of per-feature posteriors)",
                "context": "field intensity P * FI (Def. 9)",
                "relation_params": self.relation_params.to_dict(), **self.options}  # fmt: skip

    def fit(self, items: Sequence[Observation]) -> PaperModel:
        X, y = _training_set(items)
        self.perception_ = FeatureClassifier(combination="mean").fit(X, y)
        self.knowledge_ = SpatialKnowledge(
            classes=self.classes, relation_params=self.relation_params, **self.options  # type: ignore[arg-type]
        ).fit(o.scene.replace(objects=[o.scene.objects[i] for i in np.flatnonzero(o.scored)])
              for o in items)  # fmt: skip
        return self

    def rerank(self, scene: Scene, probabilities: np.ndarray) -> np.ndarray:
        """Re-rank any detector's distributions ``(k, C)`` (class-set order) for ``scene``."""
        return self.knowledge_.rerank(scene, probabilities)

    def predict(self, item: Observation) -> Recognition:
        P = _perceive(self.perception_, item.features, len(self.classes))
        return Recognition(
            P, self.knowledge_.rerank(item.scene, P), self.knowledge_.scores(item.scene, P)
        )


class LearnedModel:
    """Multivariate perception and a learned, stacked context model (``--model learned``)."""

    name = "learned"

    def __init__(
        self,
        classes: Sequence[str],
        relation_params: RelationParams | None = None,
        shrinkage: float = 10.0,
        C: float | str = "auto",
        uniform: float = 0.01,
        min_desks: int = 3,
    ) -> None:
        self.classes = tuple(classes)
        self.relation_params = RelationParams() if relation_params is None else relation_params
        self.shrinkage = shrinkage
        self.C = C
        self.uniform = uniform
        self.min_desks = min_desks

    def describe(self) -> dict:
        stacked = getattr(self, "context_", None) is not None
        chosen = {"C": self.context_.C_, "alpha": self.context_.alpha_} if stacked else {}
        return {"name": self.name, "perception": "multivariate Gaussian on log-features",
                "context": "logistic regression on relation features (pqsr.context)" if stacked
                else "none: fewer than min_desks training desks to validate it on",
                "relation_params": self.relation_params.to_dict(), "shrinkage": self.shrinkage,
                "uniform": self.uniform, "min_desks": self.min_desks, **chosen}  # fmt: skip

    def _perception(self, items: Sequence[Observation]) -> FeatureClassifier:
        X, y = _training_set(items)
        return FeatureClassifier(combination="multivariate", shrinkage=self.shrinkage).fit(X, y)

    def _features(self, scene: Scene, P: np.ndarray) -> np.ndarray:
        weighted = weighted_relations(
            Boxes.of(scene), scene.viewpoint.rotation, normalised_probabilities(P),
            self.relation_params, dtype=np.float32,
        )  # fmt: skip
        return context_features(None, P, weighted)

    def fit(self, items: Sequence[Observation]) -> LearnedModel:
        """Inner cross-validation: perception fitted without a group perceives that group.

        Groups are the training desks when there are at least three, else the scenes.
        """
        groups = [o.group for o in items]
        self.perception_ = self._perception(items)
        if len(set(groups)) < self.min_desks:
            self.context_ = None
            return self
        X, y, g = [], [], []
        for held_out in sorted(set(groups)):
            inner = [o for o, name in zip(items, groups, strict=True) if name != held_out]
            if not any(o.scored.any() for o in inner):
                continue
            perception = self._perception(inner)
            for item, name in zip(items, groups, strict=True):
                if name != held_out or not item.scored.any():
                    continue
                P = _perceive(perception, item.features, len(self.classes), self.uniform)
                features = self._features(item.scene, P)
                X.append(features[item.scored])
                y.append(item.labels[item.scored])
                g.extend([held_out] * int(item.scored.sum()))
        self.context_ = ContextClassifier(C=self.C).fit(
            np.concatenate(X), np.concatenate(y), np.array(g)
        )
        return self

    def rerank(self, scene: Scene, probabilities: np.ndarray) -> np.ndarray:
        """Re-rank any detector's distributions ``(k, C)`` (class-set order) for ``scene``.

        Without learned context (fewer than ``min_desks`` training desks) they come back
        unchanged.
        """
        P = np.asarray(probabilities, dtype=float)
        if self.context_ is None:
            return P / P.sum(axis=1, keepdims=True)
        return self.context_.predict_proba(self._features(scene, P))

    def predict(self, item: Observation) -> Recognition:
        P = _perceive(self.perception_, item.features, len(self.classes), self.uniform)
        after = self.rerank(item.scene, P)
        return Recognition(P, after, after)


MODELS = {"paper": PaperModel, "learned": LearnedModel}
"""Model names for ``pqsr evaluate --model``."""
DEFAULT_MODEL = "learned"


def make_model(name: str, classes: Sequence[str]) -> PaperModel | LearnedModel:
    """A model by name, for the given class set."""
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; known: {list(MODELS)}")
    return MODELS[name](classes)
