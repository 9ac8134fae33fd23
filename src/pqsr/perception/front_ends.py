"""Front ends: how a labelled scene is perceived before any model sees it.

A front end (an *observer*) turns an annotated :class:`pqsr.core.scene.Scene` into an
:class:`Observation`: the objects as the recogniser sees them, their measured features, and,
for learning and scoring, their true classes. Every model takes observations, so a model is
trained and evaluated the same way whatever produced them. Two front ends exist:

:class:`BoxObserver` (``front_end = "box"``)
    The annotated boxes measured with Gaussian sensor noise
    (:func:`pqsr.perception.features.box_features`, seeded per scene), for data sets that hold
    annotations only (the KTH desks).
:class:`CloudObserver` (``front_end = "cloud"``)
    Each scene's point cloud through the whole point-cloud pipeline (support plane,
    segmentation, boxes, :data:`pqsr.perception.features.CLOUD_FEATURES`); segments take the class
    of the annotated object they match by point indices, and annotated objects no segment matched
    are counted in :attr:`CloudObserver.missed`.

Both record their features and parameters (:meth:`describe`), which go into every result.
A new front end is a class with ``__call__(scene) -> Observation``, ``features`` and
``describe()``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np

from ..core.classes import PAPER_CLASSES
from ..core.scene import Scene, scene_group
from ..defaults import DEFAULT_GROUP, DEFAULT_NOISE, MAX_NOISE
from ..errors import ParameterError
from ..segmentation.plane import SegmentationParams
from .cloud_training import check_indices, match_with_reasons
from .features import BOX_FEATURES, CLOUD_FEATURES, box_features, scene_seed
from .segmented_cloud import TopView, segment_file

Others = Literal["drop", "reference"]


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
        Class index of each object in the observer's class set, -1 for objects outside it.
    group : str
        The scene's desk (:func:`pqsr.core.scene.scene_group`).
    classes : tuple of str
        The class set ``labels`` index.
    feature_names : tuple of str
        The names of the columns of ``features``.
    """

    scene: Scene
    scored: np.ndarray
    features: np.ndarray
    labels: np.ndarray
    group: str
    classes: tuple[str, ...]
    feature_names: tuple[str, ...]


class Observer(Protocol):
    """What every front end offers."""

    classes: tuple[str, ...]
    features: tuple[str, ...]

    def __call__(self, scene: Scene, /) -> Observation: ...

    def describe(self) -> dict[str, Any]: ...


def restrict(scene: Scene, classes: Sequence[str], others: Others) -> tuple[Scene, np.ndarray]:
    """The scene as evaluated: objects of the class set, plus the others when kept.

    Parameters
    ----------
    scene : Scene
    classes : sequence of str
    others : {"drop", "reference"}
        Objects of other classes (and unlabelled ones) are left out, or kept as unlabelled
        neighbours whose perceived distribution makes them references for context.

    Returns
    -------
    scene : Scene
    scored : ndarray of bool, shape (k,)
        Which objects of the returned scene are evaluated (those of the class set).
    """
    check_others(others)
    known = set(classes)
    objects = (
        [o for o in scene.objects if o.label in known] if others == "drop" else list(scene.objects)
    )
    scored = np.array([o.label in known for o in objects], dtype=bool)
    return scene.replace(objects=objects), scored


def check_others(others: str) -> None:
    """``others`` must be "drop" or "reference"."""
    if others not in ("drop", "reference"):
        raise ParameterError("others", f"must be 'drop' or 'reference'; got {others!r}")


def observation(
    scene: Scene,
    features: np.ndarray,
    classes: Sequence[str],
    others: Others,
    group_pattern: str,
    feature_names: Sequence[str],
    group_of: str | None = None,
) -> Observation:
    """An observation of a labelled ``scene`` whose objects' features are ``features`` (k, F).

    ``group_of`` is the id the group is read from (the annotated scene's, by default this
    scene's).
    """
    evaluated, scored = restrict(scene, classes, others)
    position = {object_id: i for i, object_id in enumerate(scene.ids)}
    keep = [position[i] for i in evaluated.ids]
    index = {c: i for i, c in enumerate(classes)}
    labels = np.array(
        [index.get(o.label, -1) if o.label else -1 for o in evaluated.objects], dtype=int
    )
    group = scene_group(scene.id if group_of is None else group_of, group_pattern)
    return Observation(
        evaluated,
        scored,
        np.asarray(features)[keep],
        labels,
        group,
        tuple(classes),
        tuple(feature_names),
    )


class BoxObserver:
    """The box front end: annotated boxes measured with sensor noise (``front_end = "box"``).

    Parameters
    ----------
    classes : sequence of str, default the paper's six
        The class set.
    others : {"drop", "reference"}, default "drop"
        What happens to objects of other classes (see :func:`restrict`). They are never scored.
    noise : float, default 0.01
        Standard deviation of the noise on box extents and heights (metres).
    seed : int, default 0
        Seeds the noise, per scene (:func:`pqsr.perception.features.scene_seed`): every model and
        fold sees the same measurements of a scene.
    group_pattern : str
        Regex naming a scene's desk.

    Examples
    --------
    >>> from pqsr.core.scene import SceneObject, default_viewpoint
    >>> mug = SceneObject.from_yaw("m", "Mug", [0, 0, 0.05], 0.0, [0.08, 0.08, 0.1])
    >>> seen = BoxObserver(noise=0.0)(Scene("Anna_1", (mug,), default_viewpoint()))
    >>> seen.labels.tolist(), seen.group, seen.features.shape
    ([4], 'Anna', (1, 6))
    """

    front_end = "box"
    features = BOX_FEATURES

    def __init__(
        self,
        classes: Sequence[str] = PAPER_CLASSES,
        others: Others = "drop",
        noise: float = DEFAULT_NOISE,
        seed: int = 0,
        group_pattern: str = DEFAULT_GROUP,
    ) -> None:
        check_others(others)
        if not (np.isfinite(noise) and 0 <= noise <= MAX_NOISE):
            raise ParameterError(
                "noise", f"must be a standard deviation of 0 to 1 m; got {noise!r}"
            )
        self.classes = tuple(classes)
        self.others: Others = others
        self.noise = float(noise)
        self.seed = int(seed)
        self.group_pattern = group_pattern

    def __call__(self, scene: Scene) -> Observation:
        features = box_features(scene, self.noise, scene_seed(self.seed, scene))
        return observation(
            scene, features, self.classes, self.others, self.group_pattern, self.features
        )

    def describe(self) -> dict[str, Any]:
        """The front end's settings, as written into results."""
        return {
            "front_end": self.front_end,
            "classes": list(self.classes),
            "others": self.others,
            "features": list(self.features),
            "noise": self.noise,
            "seed": self.seed,
        }


@dataclass(frozen=True)
class MissedObject:
    """An annotated object no segment matched: its id, its class, and why it was missed."""

    id: str
    label: str
    reason: str


class CloudObserver:
    """The cloud front end: each scene's cloud segmented and measured (``front_end = "cloud"``).

    The observed scene holds the table (class ``Table``, its features measured from the
    plane's points) and every segment, labelled with the annotated class it matches by point
    indices (unlabelled otherwise). Each scene is perceived once; asking again returns what
    was seen.

    Parameters
    ----------
    clouds : mapping of scene id to path
        The cloud file of every scene it will be asked about.
    classes, others, group_pattern
        As :class:`BoxObserver`.
    seed : int, default 0
        Seed of the plane RANSAC.
    params : pqsr.segmentation.plane.SegmentationParams, optional
    progress : callable, optional
        Called with the number of scenes perceived so far.

    Attributes
    ----------
    missed : dict of scene id to list of MissedObject
        The annotated objects of the class set that no segment matched, and why
        (:func:`pqsr.perception.cloud_training.match_with_reasons`).
    views : dict of scene id to TopView
        For pictures.
    """

    front_end = "cloud"
    features = CLOUD_FEATURES

    def __init__(
        self,
        clouds: Mapping[str, str | Path],
        classes: Sequence[str] = PAPER_CLASSES,
        others: Others = "reference",
        seed: int = 0,
        params: SegmentationParams | None = None,
        group_pattern: str = DEFAULT_GROUP,
        progress: Callable[[int], None] | None = None,
    ) -> None:
        check_others(others)
        self.clouds = {k: Path(v) for k, v in clouds.items()}
        self.classes = tuple(classes)
        self.others: Others = others
        self.seed = int(seed)
        self.params = SegmentationParams() if params is None else params
        self.group_pattern = group_pattern
        self.progress = progress
        self.missed: dict[str, list[MissedObject]] = {}
        self.views: dict[str, TopView] = {}
        self._seen: dict[str, Observation] = {}

    def __call__(self, annotated: Scene) -> Observation:
        if annotated.id not in self._seen:
            self._seen[annotated.id] = self._perceive(annotated)
            if self.progress is not None:
                self.progress(len(self._seen))
        return self._seen[annotated.id]

    def _perceive(self, annotated: Scene) -> Observation:
        if annotated.id not in self.clouds:
            raise ValueError(f"no cloud was given for scene {annotated.id!r}")
        cloud = self.clouds[annotated.id]
        segmented = segment_file(cloud, self.params, self.seed, annotated.id)
        check_indices(annotated, segmented, cloud)
        matched, reasons = match_with_reasons(segmented.indices, annotated)
        objects = [segmented.scene.objects[0]] + [
            obj.with_label(label)
            for obj, label in zip(segmented.scene.objects[1:], matched, strict=True)
        ]
        scene = segmented.scene.replace(objects=objects)
        features = np.vstack([segmented.table_features, segmented.features])
        self.missed[annotated.id] = [
            MissedObject(o.id, str(o.label), reasons[o.id])
            for o in annotated.objects[1:]
            if o.label in self.classes and o.id in reasons
        ]
        self.views[annotated.id] = segmented.top_view()
        return observation(
            scene,
            features,
            self.classes,
            self.others,
            self.group_pattern,
            self.features,
            annotated.id,
        )

    def describe(self) -> dict[str, Any]:
        """The front end's settings, as written into results."""
        params = {k: list(v) if isinstance(v, tuple) else v for k, v in vars(self.params).items()}
        return {
            "front_end": self.front_end,
            "classes": list(self.classes),
            "others": self.others,
            "features": list(self.features),
            "seed": self.seed,
            "segmentation": params,
        }
