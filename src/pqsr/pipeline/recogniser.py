"""From a cloud file to labelled objects: the whole flow, top to bottom.

:meth:`Recogniser.detect` is the program::

    cloud file -> segments -> features -> distributions -> context -> labels
    read_cloud, segment_cloud, scene_from_segmentation   model.perceive   model.recognise

The model is any complete model (:mod:`pqsr.models.registry`): one trained by ``pqsr train`` on
annotated boxes (whose features a segment's box gives too) or on labelled clouds, or the paper
model made of the older ``train-perception`` and ``learn`` files (:func:`legacy_model`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.base import clone

from ..core.scene import TABLE_CLASS
from ..errors import DataFileError, ParameterError, some_of
from ..io.clouds import PointCloud, read_cloud
from ..models.base import UNKNOWN, Recognition, SceneModel
from ..models.files import load, load_model
from ..models.paper import PaperModel
from ..perception.classifier import FeatureClassifier
from ..perception.features import CLOUD_FEATURES
from ..perception.front_ends import Observation
from ..perception.segmented_cloud import SegmentedCloud, scene_from_segmentation
from ..relations.knowledge import SpatialKnowledge
from ..search.maps import SearchMap
from ..segmentation.objects import segment_cloud
from ..segmentation.plane import SegmentationParams


@dataclass(frozen=True, eq=False)
class Detection:
    """The labelled objects of one cloud.

    Attributes
    ----------
    segmented : SegmentedCloud
    classes : tuple of str
        Columns of the distributions.
    perception : ndarray of shape (k, C)
        Perception's distribution of every object of ``segmented.scene`` (the table first).
    reranked : ndarray of shape (k, C)
        After spatial context.
    unknown : ndarray of bool, shape (k,)
        Objects unlike every known class (never the table); all False with Unknown off.
    """

    segmented: SegmentedCloud
    classes: tuple[str, ...]
    perception: np.ndarray
    reranked: np.ndarray
    unknown: np.ndarray

    @property
    def labels_before(self) -> list[str]:
        """Perception's label of every segment (not the table)."""
        return [self.classes[int(i)] for i in np.argmax(self.perception[1:], axis=1)]

    @property
    def labels(self) -> list[str]:
        """The re-ranked label of every segment (not the table), or ``Unknown``."""
        best = np.argmax(self.reranked[1:], axis=1)
        return [
            UNKNOWN if unknown else self.classes[int(i)]
            for i, unknown in zip(best, self.unknown[1:], strict=True)
        ]

    def to_document(self) -> dict[str, Any]:
        """``pqsr detect``'s JSON: the segmentation, and per segment both distributions, the
        labels and whether it is Unknown."""
        document = self.segmented.to_document()
        for i, entry in enumerate(document["segments"], start=1):
            entry["perception"] = dict(zip(self.classes, self.perception[i].tolist(), strict=True))
            entry["reranked"] = dict(zip(self.classes, self.reranked[i].tolist(), strict=True))
            entry["label_before"] = self.labels_before[i - 1]
            entry["label"] = self.labels[i - 1]
            entry["unknown"] = bool(self.unknown[i])
        document["classes"] = list(self.classes)
        return document


def legacy_model(perception: FeatureClassifier, knowledge: SpatialKnowledge) -> SceneModel:
    """A paper model made of a ``train-perception`` file and a ``learn`` file.

    Its perception is the given classifier (trained on cloud features), its context the given
    knowledge; it has no Unknown threshold and no calibration.
    """
    unknown = [str(c) for c in perception.classes_ if c not in knowledge.classes_]
    if unknown:
        raise ValueError(
            f"the knowledge has no classes {some_of(unknown)} that the perception knows"
        )
    model = PaperModel(knowledge=clone(knowledge))
    # The model's perception numbers its classes by the model's class set; the file's names
    # them. The same fitted arrays, renumbered, through the file format's own checks.
    data = perception.to_dict(CLOUD_FEATURES)
    data["classes"] = [knowledge.classes_.index(str(c)) for c in perception.classes_]
    indexed, _ = FeatureClassifier.from_dict(data)
    model.perception_, model.knowledge_ = indexed, knowledge
    model.classes_, model.features_ = knowledge.classes_, CLOUD_FEATURES
    model.training_, model.calibration_, model.unknown_threshold_ = {}, None, -np.inf
    return model


@dataclass
class Recogniser:
    """A fitted model for clouds: ``detect(path)`` labels the objects of a cloud file.

    Parameters
    ----------
    model : SceneModel
        From ``pqsr train`` (:func:`pqsr.models.registry.load_model`), with the box front end's
        features (measured here from each segment's box) or the cloud front end's; or made of
        the older perception and knowledge files (:meth:`from_files`).
    params : SegmentationParams
    seed : int
        Seed of the plane RANSAC.
    unknown : bool, default True
        Label segments unlike every known class ``Unknown``.
    """

    model: SceneModel
    params: SegmentationParams = field(default_factory=SegmentationParams)
    seed: int = 0
    unknown: bool = True

    def __post_init__(self) -> None:
        missing = [f for f in self.model.features_ if f not in CLOUD_FEATURES]
        if missing:
            raise ValueError(
                f"the model takes features a cloud does not give: {', '.join(missing)}"
            )

    @classmethod
    def from_files(
        cls,
        perception: str | Path,
        knowledge: str | Path,
        params: SegmentationParams | None = None,
        seed: int = 0,
        unknown: bool = True,
    ) -> Recogniser:
        """Load a perception file and a knowledge file; errors name the file at fault."""
        model = load(perception)
        if not isinstance(model, FeatureClassifier):
            raise DataFileError(perception, "not a perception file (from `pqsr train-perception`)")
        if list(model.features_) != list(CLOUD_FEATURES):
            raise DataFileError(
                perception, f"its features {list(model.features_)} are not the cloud features"
            )
        kb = load_knowledge(knowledge)
        try:
            scene_model = legacy_model(model, kb)
        except ValueError as error:
            raise DataFileError(knowledge, str(error)) from None
        return cls(scene_model, SegmentationParams() if params is None else params, seed, unknown)

    @classmethod
    def open(
        cls,
        model: str | Path | None = None,
        perception: str | Path | None = None,
        knowledge: str | Path | None = None,
        params: SegmentationParams | None = None,
        seed: int = 0,
        unknown: bool = True,
    ) -> Recogniser:
        """A recogniser from a model file (``pqsr train``), or from a perception file with a
        knowledge file (the paper's workflow); exactly one of the two must be given."""
        params = SegmentationParams() if params is None else params
        if model is not None:
            if perception is not None or knowledge is not None:
                raise ParameterError("model", "goes alone, not with --perception or --knowledge")
            return cls(load_model(model), params, seed, unknown)
        if perception is None or knowledge is None:
            raise ParameterError(
                "model", "needed: a model file from `pqsr train` (or --perception with --knowledge)"
            )
        return cls.from_files(perception, knowledge, params, seed, unknown)

    def observe(self, segmented: SegmentedCloud) -> Observation:
        """The segments as an observation with the model's features (the table first)."""
        rows = np.vstack([segmented.table_features, segmented.features])
        columns = [CLOUD_FEATURES.index(f) for f in self.model.features_]
        scene = segmented.scene
        k = len(scene)
        return Observation(
            scene,
            np.ones(k, dtype=bool),
            rows[:, columns],
            np.full(k, -1, dtype=int),
            scene.id,
            self.model.classes_,
            self.model.features_,
        )

    def detect(self, path: str | Path) -> Detection:
        """Label the objects of a cloud file."""
        path = Path(path)
        return self.detect_cloud(read_cloud(path), path.stem)

    def where(self, detection: Detection, class_name: str) -> SearchMap:
        """Where an object of ``class_name`` is likely to be on the detected table, from the
        objects detected there, weighed by their re-ranked distributions."""
        scene = detection.segmented.scene
        return self.model.where(scene, class_name, probabilities=detection.reranked)

    def _context(self, observed: Observation, perceived: np.ndarray) -> Recognition:
        """The model's context on the segments' perception.

        A model trained on segmented clouds (``--front-end cloud``) re-ranks as it was
        fitted to (:meth:`SceneModel.recognise`). One trained on annotated boxes perceives
        segments, whose boxes its perception never saw; what its own-perception context
        learned of how sharp and how right that perception is does not hold for them, so the
        segments' perception is re-ranked as any detector's is, with the detector-independent
        context (:meth:`SceneModel.rerank`). Joint labelling is the model's own either way.
        """
        provenance = getattr(self.model, "provenance_", {}).get("front_end", {})
        trained_on_clouds = isinstance(provenance, dict) and provenance.get("front_end") == "cloud"
        if trained_on_clouds or self.model.joint != "none":
            return self.model.recognise(observed, perceived)
        after = self.model.rerank(observed.scene, perceived)
        return Recognition(perceived, after, after, self.model.unknown(observed))

    def detect_cloud(self, cloud: PointCloud, scene_id: str = "cloud") -> Detection:
        """Label the objects of a cloud (from a file, a ROS message or an array)."""
        segmentation = segment_cloud(cloud, self.params, self.seed)  # cloud -> segments
        segmented = scene_from_segmentation(cloud, segmentation, scene_id)  # -> features
        observed = self.observe(segmented)
        perceived = self.model.perceive(observed)  # -> distributions
        classes = self.model.classes_
        perceived[0] = 1.0 / len(classes)
        if TABLE_CLASS in classes:  # the segmentation found the table: it is one
            perceived[0] = np.eye(len(classes))[classes.index(TABLE_CLASS)]
        result = self._context(observed, perceived)  # -> context
        unknown = result.unknown.copy() if self.unknown else np.zeros(len(observed.scene), bool)
        unknown[0] = False
        return Detection(segmented, classes, result.before, result.after, unknown)  # -> labels


def load_knowledge(path: str | Path) -> SpatialKnowledge:
    """A knowledge file (``pqsr learn``); any other file is refused, naming it."""
    knowledge = load(path)
    if not isinstance(knowledge, SpatialKnowledge):
        raise DataFileError(path, "not a knowledge file (from `pqsr learn`)")
    return knowledge


def load_reranker(
    model: str | Path | None = None, knowledge: str | Path | None = None
) -> tuple[SceneModel | SpatialKnowledge, Path]:
    """What ``pqsr rerank`` re-ranks with, and its file: a model file (any model, from
    ``pqsr train``) or a knowledge file (``pqsr learn``, the paper's ``P * FI``); exactly one."""
    if model is not None and knowledge is None:
        return load_model(model), Path(model)
    if knowledge is not None and model is None:
        return load_knowledge(knowledge), Path(knowledge)
    raise ParameterError("model", "needed: a model file (or a knowledge file with --knowledge)")


Recognizer = Recogniser
"""The name of before (American spelling); the API spells it as ``recognise`` does."""
