"""The paper's model (``--model paper``): Eq. 1 perception and field-intensity re-ranking.

The paper exactly as ``docs/method.md`` reads it: the Eq. 1 classifier (weighted mean of
per-feature posteriors) and the field intensity re-ranking ``P * FI`` (Definition 9) with
Eq. 15 knowledge and the relations of :meth:`pqsr.relations.qualitative.RelationParams.paper`. For
another detector's distributions the context term is ``log FI`` (floored as the re-ranking floors
it), so uncalibrated re-ranking is the paper's ``P * FI``; a calibration (:mod:`pqsr.models.base`)
weighs the two.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from ..core.params import Constraint
from ..core.scene import TABLE_CLASS, Scene
from ..perception.classifier import FeatureClassifier
from ..perception.front_ends import Observation
from ..relations.fields import FieldGrid, check_probabilities
from ..relations.knowledge import SpatialKnowledge
from ..relations.qualitative import RelationParams
from .base import Recognition, SceneModel, perceive_with, scored_scene, training_set


def _eq1(items: Sequence[Observation]) -> FeatureClassifier:
    return FeatureClassifier(combination="mean").fit(*training_set(items))


class PaperModel(SceneModel):
    """Eq. 1 perception and the paper's field-intensity re-ranking (``--model paper``).

    Parameters
    ----------
    relation_params : RelationParams, optional
        By default the paper's (:meth:`RelationParams.paper`).
    denominator, smoothing, reference, fi_floor
        As :class:`pqsr.relations.knowledge.SpatialKnowledge`.
    unknown_quantile : float, default 0.01
        Share of training objects (scored out of their desk) below the Unknown threshold; 0
        disables Unknown.
    joint : {"none", "icm", "anneal", "exact"}, default "none"
        "none": each object re-ranked alone, as the paper does; otherwise the scene is
        labelled at once (:meth:`pqsr.models.base.SceneModel.label_jointly`).

    Attributes
    ----------
    classes_ : tuple of str
    features_ : tuple of str
    perception_ : FeatureClassifier
        Eq. 1, fitted on the class indices.
    knowledge_ : SpatialKnowledge
        Eq. 15, fitted on the training scenes' objects of the class set.
    unknown_threshold_ : float
    calibration_ : dict or None
    training_ : dict
        What it was trained on.
    """

    name = "paper"

    _parameter_constraints: ClassVar[dict[str, list[Constraint]]] = {
        name: SpatialKnowledge._parameter_constraints[name]
        for name in ("denominator", "smoothing", "reference", "fi_floor")
    }
    """The knowledge's own constraints on the parameters the model hands it."""

    def __init__(
        self,
        relation_params: RelationParams | None = None,
        denominator: str = "targets",
        smoothing: float = 1e-3,
        reference: str = "soft",
        fi_floor: float = 0.01,
        unknown_quantile: float = 0.01,
        joint: str = "none",
    ) -> None:
        self.joint = joint
        self.relation_params = relation_params
        self.denominator = denominator
        self.smoothing = smoothing
        self.reference = reference
        self.fi_floor = fi_floor
        self.unknown_quantile = unknown_quantile

    def _relation_params(self) -> RelationParams:
        return RelationParams.paper() if self.relation_params is None else self.relation_params

    def describe(self) -> dict[str, Any]:
        """What the model is, for the results."""
        return {
            "name": self.name,
            "perception": "Eq. 1 (mean of per-feature posteriors)",
            "context": "the paper's field intensity: perception times how well the "
            "layout fits each class",
            "relation_params": self._relation_params().to_dict(),
            "denominator": self.denominator,
            "smoothing": self.smoothing,
            "reference": self.reference,
            "fi_floor": self.fi_floor,
            "joint": self.joint,
        }

    def fit(self, items: Sequence[Observation]) -> PaperModel:
        """Fit Eq. 1 perception, Eq. 15 knowledge and the Unknown threshold."""
        classes = self._fit_common(items)
        perception = _eq1(items)
        self.knowledge_ = SpatialKnowledge(
            classes=classes,
            relation_params=self._relation_params(),
            denominator=self.denominator,  # type: ignore[arg-type]
            smoothing=self.smoothing,
            reference=self.reference,  # type: ignore[arg-type]
            fi_floor=self.fi_floor,
        ).fit(scored_scene(o) for o in items)
        self._fit_unknown(items, perception, self._inner_perceptions(items, _eq1))
        self.perception_ = perception
        return self

    def perceive(self, item: Observation) -> np.ndarray:
        self.check_features(item)
        return perceive_with(self.perception_, item.features, len(self.classes_))

    def context_log_ratio(self, scene: Scene, probabilities: np.ndarray) -> np.ndarray:
        """``log FI`` with the floor of the re-ranking; 0 for an object without context."""
        self._check_fitted()
        P = check_probabilities(probabilities, len(scene), len(self.classes_))
        intensity = self.knowledge_.field_intensity(scene, P)
        top = intensity.max(axis=1, keepdims=True)
        floored = np.maximum(intensity, self.fi_floor * top)
        return np.where(top > 0, np.log(np.where(top > 0, floored, 1.0)), 0.0)

    def _context_weight(self) -> float:
        return 1.0

    def rerank(self, scene: Scene, probabilities: np.ndarray) -> np.ndarray:
        """``P * FI`` as the paper re-ranks, or the calibrated ``P^tau FI^beta``."""
        self._check_fitted()
        if self.calibration_ is None:
            return self.knowledge_.rerank(scene, probabilities)
        return super().rerank(scene, probabilities)

    def recognise(self, item: Observation, perceived: np.ndarray | None = None) -> Recognition:
        P = self.perceive(item) if perceived is None else np.asarray(perceived, dtype=float)
        if self.joint != "none":
            after = self.label_jointly(item.scene, P)[1]
            return Recognition(P, after, self.knowledge_.scores(item.scene, P), self.unknown(item))
        return Recognition(
            P,
            self.knowledge_.rerank(item.scene, P),
            self.knowledge_.scores(item.scene, P),
            self.unknown(item),
        )

    def field_grid(
        self,
        reference: str,
        target: str | None = None,
        relation: str | None = None,
        half_width: float = 1.0,
        resolution: int = 161,
    ) -> FieldGrid:
        """The field ``f(r, target, reference) * r(t, s)`` the model uses, on a top-down grid
        (:meth:`pqsr.relations.knowledge.SpatialKnowledge.field_grid`): of one relation, or
        (``relation=None``) the mean over the relations, as the field intensity takes it; of
        one target class, or (``target=None``) summed over every class seen."""
        self._check_fitted()
        knowledge = self.knowledge_
        names = [relation] if relation is not None else list(knowledge.relation_names_)
        grids = [
            knowledge.field_grid(name, reference, target, half_width, resolution) for name in names
        ]
        if len(grids) == 1:
            return grids[0]
        mean = np.mean([g.values for g in grids], axis=0)
        return FieldGrid(grids[0].x, grids[0].y, mean, grids[0].reference_extents)

    def report_fields(self) -> list[tuple[str, str | None, str | None]]:
        """The paper's Fig. 2 fields (summed over targets) and two that separate mice from
        mugs."""
        return [
            ("Monitor", None, "behind"),
            ("Keyboard", None, "near"),
            (TABLE_CLASS, None, "leftOf"),
            ("Keyboard", None, "on"),
            ("Keyboard", "Mouse", "rightOf"),
            ("Keyboard", "Mug", "leftOf"),
        ]

    def _fitted_to_dict(self) -> dict[str, Any]:
        return {"knowledge": self.knowledge_.to_dict()}

    def _fitted_from_dict(self, data: dict[str, Any], path: Path) -> None:
        knowledge = SpatialKnowledge.from_dict(data["knowledge"], path)
        if knowledge.classes_ != self.classes_:
            raise ValueError("the knowledge's classes are not the model's")
        self.knowledge_ = knowledge
