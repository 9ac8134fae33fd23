"""Simulated external detectors: what another perception system would hand the re-ranker.

To measure whether re-ranking is safe behind *any* classifier, an evaluation can replace the
model's own perception by one of these (``pqsr evaluate --detector SPEC``):

``true:P`` (:class:`TrueClassDetector`)
    The true class at probability ``P``, the rest spread evenly over the other classes. It is
    always right, and says so with confidence ``P``: for ``P`` below 1 it under-states itself,
    the hardest case for context, which must not overrule it.
``confusion`` (:class:`ConfusionDetector`)
    As Kunze et al. (2014) simulate perception: for an object of class ``c`` a predicted class
    ``k`` is drawn from row ``c`` of a confusion matrix, and the detector reports the classes'
    posterior given ``k``, column ``k`` normalised (with half a count added). The matrix is
    that of the multivariate perception on the training desks, each desk predicted by a
    perception fitted without it (:func:`perception_confusion`). This detector is calibrated
    on the training desks by construction.

Objects outside the class set (kept as references) get the uniform distribution from
``true:P`` and a draw from the predicted-class marginal from ``confusion``. Draws are seeded
per scene, so every model sees the same detector outputs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..models.base import perceive_with, training_set
from ..perception.classifier import FeatureClassifier
from ..perception.features import scene_seed
from ..perception.front_ends import Observation


@dataclass(frozen=True)
class TrueClassDetector:
    """The true class at probability ``p``, the rest spread evenly (``true:p``)."""

    p: float

    def __post_init__(self) -> None:
        if not 0 < self.p < 1:
            raise ValueError(f"the detector's p must be in (0, 1); got {self.p!r}")

    @property
    def spec(self) -> str:
        return f"true:{self.p:g}"

    def __call__(self, item: Observation, seed: int = 0) -> np.ndarray:
        """The detector's distributions for every object: shape (k, C)."""
        n = len(item.classes)
        P = np.full((len(item.scene), n), (1.0 - self.p) / (n - 1))
        known = np.flatnonzero(item.labels >= 0)
        P[known, item.labels[known]] = self.p
        P[item.labels < 0] = 1.0 / n
        return P


@dataclass(frozen=True)
class ConfusionDetector:
    """Predicted classes drawn from a confusion matrix; its posterior reported (``confusion``).

    Attributes
    ----------
    confusion : ndarray of shape (C, C)
        Counts, ``[true, predicted]``.
    """

    confusion: np.ndarray

    @property
    def spec(self) -> str:
        return "confusion"

    def __call__(self, item: Observation, seed: int = 0) -> np.ndarray:
        """The detector's distributions for every object: shape (k, C)."""
        counts = np.asarray(self.confusion, dtype=float) + 0.5
        rows = counts / counts.sum(axis=1, keepdims=True)  # P(predicted | true)
        posterior = counts / counts.sum(axis=0, keepdims=True)  # P(true | predicted), columns
        marginal = counts.sum(axis=0) / counts.sum()
        rng = scene_seed(seed, item.scene)
        out = np.empty((len(item.scene), len(counts)))
        for i, label in enumerate(item.labels):
            chances = rows[label] if label >= 0 else marginal
            predicted = rng.choice(len(counts), p=chances)
            out[i] = posterior[:, predicted]
        return out


def perception_confusion(items: Sequence[Observation], shrinkage: float = 10.0) -> np.ndarray:
    """The multivariate perception's confusion counts ``[true, predicted]`` on ``items``.

    Each desk (group) is predicted by a perception fitted on the other desks; with one desk,
    in sample.
    """
    n = len(items[0].classes)
    counts = np.zeros((n, n))
    groups = sorted({o.group for o in items})

    def fit(chosen: Sequence[Observation]) -> FeatureClassifier:
        return FeatureClassifier(combination="multivariate", shrinkage=shrinkage).fit(
            *training_set(chosen)
        )

    for held_out in groups:
        inner = [o for o in items if o.group != held_out] if len(groups) > 1 else list(items)
        if not any(o.scored.any() for o in inner):
            continue
        model = fit(inner)
        for item in items:
            if item.group != held_out or not item.scored.any():
                continue
            P = perceive_with(model, item.features[item.scored], n)
            np.add.at(counts, (item.labels[item.scored], np.argmax(P, axis=1)), 1.0)
    return counts


def make_detector(
    spec: str, training: Sequence[Observation]
) -> TrueClassDetector | ConfusionDetector:
    """A detector from its ``--detector`` spec, measured on the training observations.

    Examples
    --------
    >>> make_detector("true:0.75", []).p
    0.75
    """
    if spec == "confusion":
        if not training:
            raise ValueError("the confusion detector needs training scenes")
        return ConfusionDetector(perception_confusion(training))
    if spec.startswith("true:"):
        try:
            return TrueClassDetector(float(spec.split(":", 1)[1]))
        except ValueError as error:
            raise ValueError(f"--detector {spec!r}: {error}") from None
    raise ValueError(f"--detector must be 'true:P' (0 < P < 1) or 'confusion'; got {spec!r}")
