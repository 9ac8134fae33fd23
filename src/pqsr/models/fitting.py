"""What the models fit on and compute with: training sets of observations, perception over
the whole class set, the shared hyper-parameter constraints, and log-space helpers."""

from __future__ import annotations

from collections.abc import Sequence
from typing import cast

import numpy as np

from ..core.params import Constraint, Interval, Options
from ..core.scene import Scene
from ..perception.classifier import PERCEPTIONS, FeatureClassifier
from ..perception.front_ends import Observation

LOG_FLOOR = 1e-12
"""The floor of :func:`normalised_log`."""


def class_set(items: Sequence[Observation]) -> tuple[str, ...]:
    """The class set of observations, which must all share it."""
    if not items:
        raise ValueError("no training scenes")
    classes = items[0].classes
    if any(o.classes != classes for o in items):
        raise ValueError("the training observations have different class sets")
    return classes


def training_set(items: Sequence[Observation]) -> tuple[np.ndarray, np.ndarray]:
    """Features (n, F) and class indices (n,) of every scored object."""
    X = [o.features[o.scored] for o in items]
    y = [o.labels[o.scored] for o in items]
    if not X or sum(len(v) for v in y) == 0:
        raise ValueError("no training objects of the class set")
    return np.concatenate(X), np.concatenate(y)


def perceive_with(
    model: FeatureClassifier,
    features: np.ndarray,
    n_classes: int,
    uniform: float = 0.0,
    temperature: float = 1.0,
) -> np.ndarray:
    """A perception model's distributions over the whole class set: shape (k, C).

    ``temperature`` divides the model's log-probabilities before they are normalised (1:
    its own distributions); ``uniform`` is the share of a uniform distribution mixed in
    after.
    """
    P = np.zeros((len(features), n_classes))
    if len(features):
        if temperature == 1.0:
            P[:, model.classes_] = model.predict_proba(features)
        else:
            P[:, model.classes_] = softmax(model.predict_log_proba(features) / temperature)
    # An object unlike every class gets a uniform distribution rather than none.
    P = np.where(P.sum(axis=1, keepdims=True) > 0, P, 1.0 / n_classes)
    return (1.0 - uniform) * P + uniform / n_classes


def fit_perception(
    items: Sequence[Observation], combination: str, shrinkage: float
) -> FeatureClassifier:
    """The learned and metric models' perception (``combination`` of
    :data:`pqsr.perception.classifier.PERCEPTIONS`), fitted on the scored objects of ``items``."""
    X, y = training_set(items)
    return FeatureClassifier(combination=combination, shrinkage=shrinkage).fit(X, y)


PERCEPTION_CONSTRAINTS: dict[str, list[Constraint]] = {
    "perception": [Options(tuple(PERCEPTIONS))],
    "shrinkage": [Interval(0, 1e6)],
    "uniform": [Interval(0, 1, closed="left")],
}
"""The learned and metric models' perception parameters (:func:`fit_perception`)."""

SEED: list[Constraint] = [Interval(0, 2**32 - 1, whole=True)]
"""A random seed: what numpy's generators take."""


def scored_scene(item: Observation) -> Scene:
    """The observation's scene with only its scored objects (those of the class set)."""
    return item.scene.replace(objects=[item.scene.objects[i] for i in np.flatnonzero(item.scored)])


def normalised_log(P: np.ndarray) -> np.ndarray:
    """``log`` of rows normalised to 1, floored at 1e-12."""
    P = np.asarray(P, dtype=float)
    return cast("np.ndarray", np.log(np.maximum(P / P.sum(axis=1, keepdims=True), LOG_FLOOR)))


def softmax(logits: np.ndarray) -> np.ndarray:
    """Rows of ``exp(logits)`` normalised to 1."""
    logits = logits - logits.max(axis=1, keepdims=True)
    out = np.exp(logits)
    return cast("np.ndarray", out / out.sum(axis=1, keepdims=True))
