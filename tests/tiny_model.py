"""A model added the way a user adds one: this file and one line in ``MODELS``.

Perception is the learned model's mixture; context is how often each class stands on a desk
with the others' classes (a co-occurrence log-ratio), nothing spatial. It is small on purpose:
the test is of the interface, not of the model.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from pqsr.core.params import Constraint, Interval
from pqsr.core.scene import Scene
from pqsr.models.base import Recognition, SceneModel
from pqsr.models.fitting import fit_perception, normalised_log, perceive_with, softmax
from pqsr.perception.front_ends import Observation
from pqsr.relations.fields import FieldGrid


class CooccurrenceModel(SceneModel):
    """Mixture perception re-ranked by class co-occurrence on a desk."""

    name = "cooccurrence"
    _parameter_constraints: ClassVar[dict[str, list[Constraint]]] = {
        "weight": [Interval(0, 10)],
    }

    def __init__(self, weight: float = 1.0, unknown_quantile: float = 0.01, joint: str = "none"):
        self.weight = weight
        self.unknown_quantile = unknown_quantile
        self.joint = joint

    def fit(self, items: Sequence[Observation]) -> CooccurrenceModel:
        classes = self._fit_common(items)
        n = len(classes)
        present = np.array([np.bincount(o.labels[o.scored], minlength=n) > 0 for o in items])
        single = (present.sum(axis=0) + 1.0) / (len(items) + 2.0)
        both = (present.T.astype(float) @ present + 1.0) / (len(items) + 2.0)
        self.pmi_ = np.log(both) - np.log(np.outer(single, single))
        perception = fit_perception(items, "mixture", 10.0)
        self._fit_unknown(items, perception, {})
        self.perception_ = perception
        return self

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "perception": "mixture", "context": "co-occurrence"}

    def perceive(self, item: Observation) -> np.ndarray:
        self.check_features(item)
        return perceive_with(self.perception_, item.features, len(self.classes_), 0.01)

    def context_log_ratio(self, scene: Scene, probabilities: np.ndarray) -> np.ndarray:
        P = np.asarray(probabilities, dtype=float)
        others = P.sum(axis=0, keepdims=True) - P  # every other object's classes
        return others @ self.pmi_ / max(len(scene) - 1, 1)

    def _context_weight(self) -> float:
        return float(self.weight)

    def recognise(self, item: Observation, perceived: np.ndarray | None = None) -> Recognition:
        P = self.perceive(item) if perceived is None else np.asarray(perceived, dtype=float)
        logits = normalised_log(P) + self.weight * self.context_log_ratio(item.scene, P)
        after = softmax(logits)
        return Recognition(P, after, after, self.unknown(item))

    def field_grid(
        self,
        reference: str,
        target: str | None = None,
        relation: str | None = None,
        half_width: float = 1.0,
        resolution: int = 161,
    ) -> FieldGrid:
        raise ValueError("co-occurrence has no place: this model draws no field")

    def _fitted_to_dict(self) -> dict[str, Any]:
        return {"pmi": self.pmi_.tolist()}

    def _fitted_from_dict(self, data: dict[str, Any], path: Path) -> None:
        pmi = np.asarray(data["pmi"], dtype=float)
        if pmi.shape != (len(self.classes_),) * 2 or not np.isfinite(pmi).all():
            raise ValueError("'pmi' must be a finite (C, C) table")
        self.pmi_ = pmi
