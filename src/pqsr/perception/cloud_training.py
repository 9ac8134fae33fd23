"""Perception trained on labelled clouds: each cloud segmented, its segments matched to the
annotated objects, and the classifier fitted on the matched segments' features.

Each annotation XML's cloud is found beside it (:func:`cloud_of`), segmented
(:func:`pqsr.perception.segmented_cloud.segment_file`), and its segments matched to the
annotated objects (:func:`match_segments`), by point indices where the annotation has them.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..core.scene import TABLE_CLASS, Scene, SceneObject
from ..errors import DataFileError
from ..segmentation.plane import SegmentationParams
from .segmented_cloud import SegmentedCloud, segment_file

if TYPE_CHECKING:  # scikit-learn is imported only when perception is used
    from .classifier import FeatureClassifier


def check_indices(annotated: Scene, segmented: SegmentedCloud, cloud_path: str | Path) -> None:
    """Refuse an annotation whose point indices go beyond its cloud's points.

    Raises
    ------
    DataFileError
        Naming the annotation file, the object and the cloud.
    """
    n_points = segmented.cloud.n_input
    for obj in annotated.objects:
        if obj.indices is not None and len(obj.indices) and int(obj.indices.max()) >= n_points:
            raise DataFileError(
                annotated.source or annotated.id,
                f"object {obj.id!r}: point index {int(obj.indices.max())} is beyond the "
                f"{n_points} points of {cloud_path} (another cloud's annotation?)",
            )


def match_segments(
    segment_indices: Sequence[np.ndarray],
    annotated: Scene,
    segment_boxes: Sequence[SceneObject] | None = None,
    min_iou: float = 0.5,
) -> list[str | None]:
    """The annotated class of each segment, or None.

    By point indices where the annotation has them (intersection over union of the point sets,
    at least ``min_iou``, each annotated object matched once, best first); otherwise by boxes:
    a segment takes the class of the annotated object whose footprint holds its centre.
    """
    labels: list[str | None] = [None] * len(segment_indices)
    objects = [o for o in annotated.objects if o.label is not None and o.label != TABLE_CLASS]
    with_indices = [o for o in objects if o.indices is not None and len(o.indices)]
    if with_indices:
        scores = []
        for s, points in enumerate(segment_indices):
            for a, obj in enumerate(with_indices):
                assert obj.indices is not None
                common = np.intersect1d(points, obj.indices, assume_unique=False).size
                union = len(np.union1d(points, obj.indices))
                if union and common / union >= min_iou:
                    scores.append((common / union, s, a))
        used_segments, used_objects = set(), set()
        for _, s, a in sorted(scores, reverse=True):
            if s not in used_segments and a not in used_objects:
                labels[s] = with_indices[a].label
                used_segments.add(s)
                used_objects.add(a)
        return labels
    if segment_boxes is None:
        return labels
    for s, box in enumerate(segment_boxes):
        for obj in objects:
            local = obj.rotation.T @ (box.centre - obj.centre)
            if np.all(np.abs(local[:2]) <= obj.extents[:2] / 2):
                labels[s] = obj.label
                break
    return labels


def cloud_of(annotation: str | Path) -> Path:
    """The cloud an annotation file describes: ``<annotatedFrom>``'s file name, or its stem.

    Raises
    ------
    DataFileError
        If no such cloud lies beside the annotation.
    """
    annotation = Path(annotation)
    candidates = []
    try:
        source = ET.parse(annotation).getroot().findtext("annotatedFrom")
    except (OSError, ET.ParseError):
        source = None
    if source and source.strip():
        candidates.append(annotation.parent / Path(source.strip()).name)
    candidates += [annotation.with_suffix(".pcd"), annotation.with_suffix(".ply")]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise DataFileError(
        annotation, f"no cloud found for it (looked for {', '.join(c.name for c in candidates)})"
    )


@dataclass(frozen=True)
class TrainingCloud:
    """What one labelled cloud gave the perception training set."""

    cloud: Path
    n_segments: int
    matched: tuple[str, ...]


def train_perception(
    annotations: Sequence[str | Path],
    combination: str = "mean",
    params: SegmentationParams | None = None,
    seed: int = 0,
    class_map: Mapping[str, str] | None = None,
) -> tuple[FeatureClassifier, list[TrainingCloud]]:
    """Fit the perception classifier on labelled clouds (segments matched to annotations).

    Parameters
    ----------
    annotations : sequence of path
        KTH annotation XML files; each one's cloud is found beside it (:func:`cloud_of`).
    combination : {"mean", "product", "multivariate"}
    params, seed
        Segmentation parameters and RANSAC seed.
    class_map : mapping, optional

    Returns
    -------
    model : FeatureClassifier
        Fitted on :data:`CLOUD_FEATURES`.
    clouds : list of TrainingCloud
    """
    from ..io.annotations import load_scenes
    from .classifier import FeatureClassifier

    rows, labels, clouds = [], [], []
    for annotation in annotations:
        (annotated,) = load_scenes([annotation], class_map=class_map)
        cloud_path = cloud_of(annotation)
        segmented = segment_file(cloud_path, params, seed)
        check_indices(annotated, segmented, cloud_path)
        matched = match_segments(segmented.indices, annotated, segmented.scene.objects[1:])
        for features, label in zip(segmented.features, matched, strict=True):
            if label is not None:
                rows.append(features)
                labels.append(label)
        found = tuple(sorted(m for m in matched if m is not None))
        clouds.append(TrainingCloud(cloud_path, len(matched), found))
    if len(set(labels)) < 2:
        raise ValueError(
            f"training needs matched segments of at least two classes; got {sorted(set(labels))}"
        )
    return FeatureClassifier(combination=combination).fit(np.array(rows), labels), clouds
