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
    at least ``min_iou``, each annotated object matched once, best first:
    :func:`match_with_reasons`); otherwise by boxes: a segment takes the class of the
    annotated object whose footprint holds its centre.
    """
    objects = _annotated_objects(annotated)
    if any(o.indices is not None and len(o.indices) for o in objects):
        return match_with_reasons(segment_indices, annotated, min_iou)[0]
    labels: list[str | None] = [None] * len(segment_indices)
    for s, box in enumerate(segment_boxes or []):
        for obj in objects:
            local = obj.rotation.T @ (box.centre - obj.centre)
            if np.all(np.abs(local[:2]) <= obj.extents[:2] / 2):
                labels[s] = obj.label
                break
    return labels


def _annotated_objects(annotated: Scene) -> list[SceneObject]:
    return [o for o in annotated.objects if o.label is not None and o.label != TABLE_CLASS]


def _common_points(
    segment_indices: Sequence[np.ndarray], owned: Sequence[np.ndarray]
) -> np.ndarray:
    """(segments, objects) counts of the points each segment shares with each object's
    (unique) points ``owned``.

    With disjoint objects (as annotations are) every point is given its object once and each
    segment's points are counted by object in one pass; objects that share points are
    intersected pair by pair.
    """
    common = np.zeros((len(segment_indices), len(owned)), dtype=np.int64)
    if not len(segment_indices) or not len(owned):
        return common
    every = np.concatenate(owned)
    if len(np.unique(every)) < len(every):  # objects that share points
        for s, points in enumerate(segment_indices):
            for a, mine in enumerate(owned):
                common[s, a] = np.intersect1d(points, mine).size
        return common
    top = max(int(every.max(initial=-1)), *(int(p.max(initial=-1)) for p in segment_indices))
    owner = np.full(top + 2, len(owned), dtype=np.int64)  # len(owned): nobody's
    for a, mine in enumerate(owned):
        owner[mine] = a
    for s, points in enumerate(segment_indices):
        common[s] = np.bincount(owner[points], minlength=len(owned) + 1)[: len(owned)]
    return common


def _assignment(
    common: np.ndarray, segment_sizes: np.ndarray, object_sizes: np.ndarray, min_iou: float
) -> dict[int, int]:
    """Segment index to object index: point-set IoU at least ``min_iou``, best pairs first,
    each segment and each object once; ``common`` as :func:`_common_points` gives it."""
    union = segment_sizes[:, None] + object_sizes[None, :] - common
    good = (union > 0) & (common >= min_iou * np.maximum(union, 1))
    scores = sorted(
        (
            (float(common[s, a] / union[s, a]), int(s), int(a))
            for s, a in zip(*np.nonzero(good), strict=True)
        ),
        reverse=True,
    )
    chosen: dict[int, int] = {}
    for _, segment, obj in scores:
        if segment not in chosen and obj not in chosen.values():
            chosen[segment] = obj
    return chosen


def match_with_reasons(
    segment_indices: Sequence[np.ndarray], annotated: Scene, min_iou: float = 0.5
) -> tuple[list[str | None], dict[str, str]]:
    """Segments matched to annotated objects by point indices, and why each object (not the
    table) that no segment took was missed.

    Parameters
    ----------
    segment_indices : sequence of ndarray of int
        Each segment's point indices.
    annotated : Scene
    min_iou : float
        Least intersection over union of a segment's and an object's points.

    Returns
    -------
    labels : list of str or None
        The annotated class of each segment (as :func:`match_segments`).
    reasons : dict of object id to reason
        One sentence per missed object: not seen (no points), in no segment (its points were
        taken for the table or left out), only a small part in one, split over several
        segments, merged with other objects into one, or in a segment mostly of other points.
    """
    segments = [np.unique(np.asarray(p, dtype=np.int64)) for p in segment_indices]
    objects = _annotated_objects(annotated)
    with_indices = [o for o in objects if o.indices is not None and len(o.indices)]
    owned = [np.unique(np.asarray(o.indices, dtype=np.int64)) for o in with_indices]
    overlap = _common_points(segments, owned)
    segment_sizes = np.array([len(p) for p in segments], dtype=np.int64)
    chosen = _assignment(
        overlap, segment_sizes, np.array([len(p) for p in owned], dtype=np.int64), min_iou
    )
    labels: list[str | None] = [None] * len(segments)
    for s, a in chosen.items():
        labels[s] = with_indices[a].label
    found = {with_indices[a].id for a in chosen.values()}
    column = {o.id: k for k, o in enumerate(with_indices)}
    reasons = {}
    for obj in objects:
        if obj.id in found:
            continue
        if obj.id not in column:
            reasons[obj.id] = "not seen: no points of it in the cloud"
            continue
        mine = len(owned[column[obj.id]])
        common = overlap[:, column[obj.id]]
        if not common.size or common.max() == 0:
            reasons[obj.id] = (
                f"its {mine} points are in no segment (taken for the table or left out as "
                "too small)"
            )
            continue
        best = int(np.argmax(common))
        share = common[best] / mine
        pieces = int(np.sum(common > 0))
        if share < 0.5 and pieces == 1:
            reasons[obj.id] = (
                f"only {share:.0%} of its points are in a segment (the rest were taken for "
                "the table or left out)"
            )
        elif share < 0.5:
            reasons[obj.id] = (
                f"split: the largest of {pieces} segments holds {share:.0%} of its points"
            )
        else:
            others = [
                o.id
                for k, o in enumerate(with_indices)
                if o.id != obj.id and overlap[best, k] > 0.2 * segment_sizes[best]
            ]
            reasons[obj.id] = (
                f"merged with {', '.join(others)} into one segment"
                if others
                else f"its segment holds {segment_sizes[best] - common[best]} points of other "
                "things"
            )
    return labels, reasons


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
