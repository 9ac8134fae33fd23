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

``a=A,p=P[,errors=E][,others=O][,spread=K]`` (:class:`SimulatedDetector`)
    The family a robot's own detector belongs to: right on a share ``A`` of the objects, and
    as confident when wrong as when right. Its answer gets probability ``P`` and the other
    classes share the rest evenly; with ``spread=K`` each object's distribution is instead
    drawn from a Dirichlet around that one with concentration ``K`` (large: close to it), so
    confidence varies from object to object. A wrong answer is drawn uniformly from the other
    classes (``errors=uniform``, the default), from the row of the true class in the
    perception's out-of-desk confusion counts (``errors=confusion``), or from a confusion
    table of the user's (``errors=FILE.csv``, :func:`pqsr.io.probabilities.read_confusion`).
    An object of a class outside the set gets a random class (``others=random``, the default)
    or the class whose training objects its features are closest to (``others=similar``), at
    the same confidence. ``true:P`` is ``a=1,p=P`` with the outsiders uniform.

Objects outside the class set (kept as references) get the uniform distribution from
``true:P`` and a draw from the predicted-class marginal from ``confusion``. Draws are seeded
per scene, so every model sees the same detector outputs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..models.fitting import perceive_with, training_set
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


@dataclass(frozen=True, eq=False)
class SimulatedDetector:
    """Right on a share ``accuracy`` of the objects, confidence ``p`` whether right or wrong.

    Attributes
    ----------
    accuracy : float
        In (0, 1].
    p : float
        The probability of its answer, in (0, 1); above ``1 / C`` for the answer to be its
        most likely class.
    errors : str
        ``"uniform"``, ``"confusion"`` or the CSV file of ``confusion``.
    others : {"random", "similar"}
    spread : float or None
        The Dirichlet concentration of each object's distribution; None: exactly the mean.
    confusion : ndarray of shape (C, C) or None
        ``[true, predicted]`` counts the wrong answers are drawn from (``errors`` not
        uniform).
    class_means : ndarray of shape (C, F) or None
        Standardised mean features of each class (``others="similar"``).
    scale : ndarray of shape (2, F) or None
        The features' mean and standard deviation the means are standardised by.
    """

    accuracy: float
    p: float
    errors: str = "uniform"
    others: str = "random"
    spread: float | None = None
    confusion: np.ndarray | None = field(default=None, repr=False)
    class_means: np.ndarray | None = field(default=None, repr=False)
    scale: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not 0 < self.accuracy <= 1:
            raise ValueError(f"the detector's accuracy a must be in (0, 1]; got {self.accuracy}")
        if not 0 < self.p < 1:
            raise ValueError(f"the detector's p must be in (0, 1); got {self.p}")
        if self.others not in ("random", "similar"):
            raise ValueError(f"the detector's others must be random or similar; got {self.others}")
        if self.spread is not None and not 0 < self.spread < 1e6:
            raise ValueError(f"the detector's spread must be in (0, 1e6); got {self.spread}")

    @property
    def spec(self) -> str:
        """The detector's ``--detector`` string."""
        parts = [f"a={self.accuracy:g}", f"p={self.p:g}"]
        if self.errors != "uniform":
            parts.append(f"errors={self.errors}")
        if self.others != "random":
            parts.append(f"others={self.others}")
        if self.spread is not None:
            parts.append(f"spread={self.spread:g}")
        return ",".join(parts)

    def _answers(self, item: Observation, rng: np.random.Generator) -> np.ndarray:
        """Each object's answer, a class index: shape (k,)."""
        n = len(item.classes)
        labels = item.labels
        answers = np.empty(len(labels), dtype=int)
        right = rng.random(len(labels)) < self.accuracy
        wrong_draw = rng.random(len(labels))
        outside = rng.integers(0, n, len(labels))
        if self.others == "similar" and len(labels):
            assert self.class_means is not None and self.scale is not None
            z = (item.features - self.scale[0]) / self.scale[1]
            distance = ((z[:, None, :] - self.class_means[None]) ** 2).sum(axis=2)
            outside = np.argmin(distance, axis=1)
        for i, label in enumerate(labels):
            if label < 0:
                answers[i] = outside[i]
                continue
            if right[i]:
                answers[i] = label
                continue
            weights = np.ones(n)
            if self.confusion is not None:
                weights = np.asarray(self.confusion[label], dtype=float).copy()
            weights[label] = 0.0
            if weights.sum() <= 0:
                weights = np.ones(n)
                weights[label] = 0.0
            cumulative = np.cumsum(weights / weights.sum())
            answers[i] = min(
                int(np.searchsorted(cumulative, wrong_draw[i] * cumulative[-1])), n - 1
            )
        return answers

    def __call__(self, item: Observation, seed: int = 0) -> np.ndarray:
        """The detector's distributions for every object: shape (k, C)."""
        n = len(item.classes)
        if not self.p > 1.0 / n:
            raise ValueError(f"the detector's p ({self.p:g}) must exceed 1/{n} for {n} classes")
        if self.errors != "uniform" and self.confusion is None:
            raise ValueError(f"{self.spec}: errors drawn from a confusion table need the table")
        if self.others == "similar" and (self.class_means is None or self.scale is None):
            raise ValueError(f"{self.spec}: others=similar needs the classes' mean features")
        rng = scene_seed(seed, item.scene)
        answers = self._answers(item, rng)
        P = np.full((len(answers), n), (1.0 - self.p) / (n - 1))
        P[np.arange(len(answers)), answers] = self.p
        if self.spread is not None and len(P):
            drawn = rng.gamma(self.spread * P)  # a Dirichlet draw per row, normalised below
            P = np.maximum(drawn, 1e-300 * self.spread)
            P = P / P.sum(axis=1, keepdims=True)
        return P


def parse_detector(spec: str) -> dict[str, str]:
    """The ``key=value`` parts of an ``a=...,p=...`` detector spec (checked in
    :func:`make_detector`)."""
    parts: dict[str, str] = {}
    for part in spec.split(","):
        key, sep, value = part.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not value or key not in ("a", "p", "errors", "others", "spread"):
            raise ParameterError(
                "detector", f"{spec!r}: {part!r} is not one of a=, p=, errors=, others=, spread="
            )
        if key in parts:
            raise ParameterError("detector", f"{spec!r}: {key}= given twice")
        parts[key] = value
    if "a" not in parts or "p" not in parts:
        raise ParameterError("detector", f"{spec!r}: needs a= (accuracy) and p= (confidence)")
    return parts


def _number(spec: str, key: str, value: str) -> float:
    try:
        number = float(value)
    except ValueError:
        raise ParameterError(
            "detector", f"{spec!r}: {key}= must be a number; got {value!r}"
        ) from None
    if not np.isfinite(number):
        raise ParameterError("detector", f"{spec!r}: {key}= must be finite")
    return number


def class_feature_means(items: Sequence[Observation]) -> tuple[np.ndarray, np.ndarray]:
    """Each class's mean standardised features on ``items``, and the scale: (C, F), (2, F)."""
    X, y = training_set(items)
    centre, width = X.mean(axis=0), X.std(axis=0)
    width = np.where(width > 0, width, 1.0)
    z = (X - centre) / width
    n = len(items[0].classes)
    means = np.array(
        [
            z[y == k].mean(axis=0) if np.any(y == k) else np.full(X.shape[1], np.inf)
            for k in range(n)
        ]
    )
    return means, np.stack([centre, width])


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


Detector = TrueClassDetector | ConfusionDetector | SimulatedDetector
"""Any simulated detector."""


def make_detector(spec: str, training: Sequence[Observation]) -> Detector:
    """A detector from its ``--detector`` spec, measured on the training observations.

    With no training observations only the spec is checked (what needs them, the perception's
    confusion and the classes' features, is then left out), so that a bad spec fails before any
    data is read.

    Examples
    --------
    >>> make_detector("true:0.75", []).p
    0.75
    >>> make_detector("a=0.8,p=0.6,spread=50", []).spec
    'a=0.8,p=0.6,spread=50'
    """
    if spec == "confusion":
        if not training:
            raise ValueError("the confusion detector needs training scenes")
        return ConfusionDetector(perception_confusion(training))
    if spec.startswith("true:"):
        try:
            return TrueClassDetector(float(spec.split(":", 1)[1]))
        except ValueError as error:
            raise ParameterError("detector", f"{spec!r}: {error}") from None
    if "=" not in spec:
        raise ParameterError(
            "detector",
            "must be 'true:P' (0 < P < 1), 'confusion' or "
            f"'a=A,p=P[,errors=uniform|confusion|FILE.csv][,others=random|similar][,spread=K]'; "
            f"got {spec!r}",
        )
    parts = parse_detector(spec)
    errors, others = parts.get("errors", "uniform"), parts.get("others", "random")
    spread = _number(spec, "spread", parts["spread"]) if "spread" in parts else None
    confusion = means = scale = None
    if training and errors == "confusion":
        confusion = perception_confusion(training)
    elif training and errors != "uniform":
        from ..io.probabilities import read_confusion

        confusion = read_confusion(errors, training[0].classes)
    if training and others == "similar":
        means, scale = class_feature_means(training)
    try:
        detector = SimulatedDetector(
            _number(spec, "a", parts["a"]),
            _number(spec, "p", parts["p"]),
            errors,
            others,
            spread,
            confusion,
            means,
            scale,
        )
    except ValueError as error:
        raise ParameterError("detector", f"{spec!r}: {error}") from None
    if not training and errors not in ("uniform", "confusion"):
        from pathlib import Path

        if not Path(errors).is_file():
            raise ParameterError("detector", f"{spec!r}: no confusion table {errors}")
    return detector
