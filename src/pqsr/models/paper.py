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
from typing import Any, ClassVar, cast

import numpy as np
from sklearn.base import clone

from ..core.params import Constraint, InstanceOf
from ..core.scene import TABLE_CLASS, Scene
from ..perception.classifier import FeatureClassifier
from ..perception.front_ends import Observation
from ..relations.fields import FieldGrid, check_probabilities
from ..relations.knowledge import SpatialKnowledge
from ..relations.qualitative import RelationParams
from .base import FieldView, Recognition, SceneModel
from .fitting import scored_scene, training_set

FLAT_KNOWLEDGE_PARAMS = ("relation_params", "denominator", "smoothing", "reference", "fi_floor")
"""The knowledge's hyper-parameters, which model files of before held as the model's own."""


def _eq1(items: Sequence[Observation]) -> FeatureClassifier:
    return FeatureClassifier(combination="mean").fit(*training_set(items))


class PaperModel(SceneModel):
    """Eq. 1 perception and the paper's field-intensity re-ranking (``--model paper``).

    Parameters
    ----------
    knowledge : SpatialKnowledge, optional
        The knowledge to fit (unfitted; its hyper-parameters are the model's context's). By
        default ``SpatialKnowledge(relation_params=RelationParams.paper())``. Its ``classes``
        are set to the model's class set when fitted.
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
        "knowledge": [InstanceOf(SpatialKnowledge, optional=True)],
    }

    def __init__(
        self,
        knowledge: SpatialKnowledge | None = None,
        unknown_quantile: float = 0.01,
        joint: str = "none",
    ) -> None:
        self.knowledge = knowledge
        self.unknown_quantile = unknown_quantile
        self.joint = joint

    def _knowledge(self) -> SpatialKnowledge:
        """The knowledge to fit: the one given, or the paper's."""
        if self.knowledge is None:
            return SpatialKnowledge(relation_params=RelationParams.paper())
        return cast("SpatialKnowledge", clone(self.knowledge))

    def describe(self) -> dict[str, Any]:
        """What the model is, for the results."""
        knowledge = self.knowledge_ if hasattr(self, "knowledge_") else self._knowledge()
        relation_params = knowledge.relation_params
        return {
            "name": self.name,
            "perception": "Eq. 1 (mean of per-feature posteriors)",
            "context": "the paper's field intensity: perception times how well the "
            "layout fits each class",
            "relation_params": (relation_params or RelationParams()).to_dict(),
            "denominator": knowledge.denominator,
            "smoothing": knowledge.smoothing,
            "reference": knowledge.reference,
            "fi_floor": knowledge.fi_floor,
            "joint": self.joint,
        }

    def fit(self, items: Sequence[Observation]) -> PaperModel:
        """Fit Eq. 1 perception, Eq. 15 knowledge and the Unknown threshold."""
        classes = self._fit_common(items)
        perception = _eq1(items)
        knowledge = self._knowledge()
        knowledge.classes = classes
        self.knowledge_: SpatialKnowledge = knowledge.fit(scored_scene(o) for o in items)
        self._fit_unknown(items, perception, self._inner_perceptions(items, _eq1))
        self.perception_ = perception
        return self

    def perceive(self, item: Observation) -> np.ndarray:
        return self._perceive_own(item)

    def _new_perception(self, items: Sequence[Observation]) -> FeatureClassifier:
        return _eq1(items)

    def context_log_ratio(self, scene: Scene, probabilities: np.ndarray) -> np.ndarray:
        """``log FI`` with the floor of the re-ranking; 0 for an object without context."""
        self._check_fitted()
        P = check_probabilities(probabilities, len(scene), len(self.classes_))
        intensity = self.knowledge_.field_intensity(scene, P)
        top = intensity.max(axis=1, keepdims=True)
        floored = np.maximum(intensity, self.knowledge_.fi_floor * top)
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
        # P * FI, as the paper; calibrated to the perception when it was fitted apart
        after = (
            self.rerank(item.scene, P)
            if self.perception_is_separate()
            else self.knowledge_.rerank(item.scene, P)
        )
        return Recognition(
            P,
            after,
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

    def report_text(self) -> str:
        """How to read :meth:`report_fields`."""
        return (
            "The colour at each point is how strongly an object placed there stands in the "
            "relation to the reference, weighted by how often the training scenes had such a "
            "pair: bright where that class is expected. These are the paper's Fig. 2 fields and "
            "two that tell mice from mugs."
        )

    context_table_title: ClassVar[str] = "Re-ranked: mean P * FI (Table 3)"

    def report_fields(self) -> list[FieldView]:
        """The paper's Fig. 2 fields (summed over targets) and two that separate mice from
        mugs, of the classes the model was trained on."""
        self._check_fitted()
        chosen = [
            ("Monitor", None, "behind"),
            ("Keyboard", None, "near"),
            (TABLE_CLASS, None, "leftOf"),
            ("Keyboard", None, "on"),
            ("Keyboard", "Mouse", "rightOf"),
            ("Keyboard", "Mug", "leftOf"),
        ]
        return [
            FieldView(
                reference,
                target,
                relation,
                f"SPF {relation}({target or 'any class'}, {reference})",
                "f(r, target, reference) * r(t, s)",
                diverging=False,
                half_width=1.3 if reference == TABLE_CLASS else 0.8,
            )
            for reference, target, relation in chosen
            if self._trained_on(reference, target)
        ]

    def _params_to_dict(self) -> dict[str, Any]:
        """The knowledge's hyper-parameters stand in for the knowledge."""
        knowledge = None if self.knowledge is None else self.knowledge.params_to_dict()
        return {
            "knowledge": knowledge,
            "unknown_quantile": self.unknown_quantile,
            "joint": self.joint,
        }

    @classmethod
    def _params_from_dict(cls, params: dict[str, Any]) -> dict[str, Any]:
        """As :meth:`_params_to_dict` wrote them; a file written before the model took a
        knowledge (its relation parameters, denominator, smoothing, reference and floor as the
        model's own) gives them to the knowledge."""
        params = dict(params)
        flat = {k: params.pop(k) for k in FLAT_KNOWLEDGE_PARAMS if k in params}
        if flat:
            flat.setdefault("relation_params", None)
            if flat["relation_params"] is None:
                flat["relation_params"] = RelationParams.paper().to_dict()
            params["knowledge"] = flat
        knowledge = params.get("knowledge")
        if knowledge is not None:
            if not isinstance(knowledge, dict):
                raise ValueError("'params.knowledge' must be a mapping of hyper-parameters")
            params["knowledge"] = SpatialKnowledge.params_from_dict(knowledge)
        return params

    def _fitted_to_dict(self) -> dict[str, Any]:
        return {"knowledge": self.knowledge_.to_dict()}

    def _fitted_from_dict(self, data: dict[str, Any], path: Path) -> None:
        knowledge = SpatialKnowledge.from_dict(data["knowledge"], path)
        if knowledge.classes_ != self.classes_:
            raise ValueError("the knowledge's classes are not the model's")
        self.knowledge_ = knowledge
