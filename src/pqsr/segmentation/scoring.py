"""How well a segmentation matches a cloud's per-point labels (``pqsr score-segments``).

For clouds labelled as the Object Segmentation Database labels them (a ``label`` field: 0 no
point, 1-9 the table, each label of 20 or more one part of an object, ``label // 10`` the
object), the score of a segmentation is:

* per labelled part (of at least ``min_points`` points): the best intersection over union of
  its points with one segment, and whether that reaches 0.5 (the part is *found*);
* per object: how many segments have most of their points in it (1 is right; more is
  over-segmentation; an object with a segment shared with another is merged);
* the table: the median distance of the labelled table points to the plane found.

Point sets are compared by their positions in the file, so the score needs the segment
indices that ``pqsr segment`` writes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataFileError

FIRST_OBJECT_LABEL = 20


def read_point_labels(path: str | Path) -> np.ndarray:
    """The ``label`` field of a PCD file, one per point of the file: shape (n,), int64.

    Raises
    ------
    DataFileError
        When the file cannot be read or has no ``label`` field.
    """
    import io

    from pypcd4 import pypcd4

    from ..io.clouds import check_pcd_header
    from ..io.files import read_bytes

    path = Path(path)
    raw = read_bytes(path)
    check_pcd_header(raw, path)
    try:
        cloud = pypcd4.PointCloud.from_fileobj(io.BytesIO(raw))  # type: ignore[arg-type]
    except Exception as error:  # pypcd4 raises many kinds on bad input
        raise DataFileError(path, f"not a readable PCD file ({error})") from None
    if "label" not in cloud.fields:
        raise DataFileError(path, f"no 'label' field to score against (has {list(cloud.fields)})")
    return np.asarray(cloud.pc_data["label"]).astype(np.int64).reshape(-1)


@dataclass(frozen=True)
class PartScore:
    """One labelled part: its label, its object (``label // 10``), its points, the best IoU
    with one segment and that segment's number (-1 when no segment touches it)."""

    label: int
    object: int
    n_points: int
    best_iou: float
    best_segment: int

    @property
    def found(self) -> bool:
        return self.best_iou >= 0.5


@dataclass(frozen=True)
class SegmentationScore:
    """The score of one segmentation of one labelled cloud (see the module docstring).

    Attributes
    ----------
    parts : list of PartScore
    segments_per_object : dict of int to int
        For each object, the segments with most of their points in it.
    table_distance : float
        Median distance (m) of the labelled table points to the plane found; NaN without
        labelled table points or plane.
    n_segments : int
    """

    parts: list[PartScore]
    segments_per_object: dict[int, int]
    table_distance: float
    n_segments: int

    @property
    def found_fraction(self) -> float:
        return float(np.mean([p.found for p in self.parts])) if self.parts else float("nan")

    def to_dict(self) -> dict[str, Any]:
        return {
            "n_segments": self.n_segments,
            "n_parts": len(self.parts),
            "found": sum(p.found for p in self.parts),
            "found_fraction": self.found_fraction,
            "table_distance": self.table_distance,
            "segments_per_object": {str(k): v for k, v in self.segments_per_object.items()},
            "parts": [
                {
                    "label": p.label,
                    "object": p.object,
                    "n_points": p.n_points,
                    "best_iou": p.best_iou,
                    "best_segment": p.best_segment,
                    "found": p.found,
                }
                for p in self.parts
            ],
        }


def score_segmentation(
    labels: np.ndarray,
    segment_indices: list[np.ndarray],
    points: np.ndarray | None = None,
    plane: np.ndarray | None = None,
    min_points: int = 100,
) -> SegmentationScore:
    """Score segments against per-point labels.

    Parameters
    ----------
    labels : ndarray of shape (n,)
        The label of every point of the file.
    segment_indices : list of ndarray of int
        Each segment's points, as positions in the file.
    points : ndarray of shape (n, 3), optional
        The file's points (NaN allowed), in the frame of ``plane``.
    plane : ndarray of shape (4,), optional
        ``(a, b, c, d)`` with ``a x + b y + c z + d = 0`` and ``(a, b, c)`` of unit length.
    min_points : int, default 100
        Parts with fewer points are not scored.

    Examples
    --------
    >>> labels = np.array([1, 1, 20, 20, 20, 30, 30, 0])
    >>> score = score_segmentation(labels, [np.array([2, 3]), np.array([4, 5, 6])], min_points=1)
    >>> [(p.label, round(p.best_iou, 2)) for p in score.parts]
    [(20, 0.67), (30, 0.67)]
    >>> score.segments_per_object
    {2: 1, 3: 1}
    """
    labels = np.asarray(labels, dtype=np.int64)
    n = len(labels)
    owner = np.full(n, -1, dtype=np.int64)
    sizes = np.zeros(len(segment_indices), dtype=np.int64)
    for s, indices in enumerate(segment_indices):
        indices = np.asarray(indices, dtype=np.int64)
        if len(indices) and (indices.min() < 0 or indices.max() >= n):
            raise ValueError(f"segment {s} has point indices outside the {n} labelled points")
        owner[indices] = s
        sizes[s] = len(indices)
    part_labels, part_sizes = np.unique(labels[labels >= FIRST_OBJECT_LABEL], return_counts=True)
    parts = []
    for label, size in zip(part_labels.tolist(), part_sizes.tolist(), strict=True):
        if size < min_points:
            continue
        hit = owner[labels == label]
        hit = hit[hit >= 0]
        if len(hit) == 0:
            parts.append(PartScore(label, label // 10, size, 0.0, -1))
            continue
        segments, inter = np.unique(hit, return_counts=True)
        iou = inter / (size + sizes[segments] - inter)
        best = int(np.argmax(iou))
        parts.append(PartScore(label, label // 10, size, float(iou[best]), int(segments[best])))
    objects = np.where(labels >= FIRST_OBJECT_LABEL, labels // 10, 0)
    per_object: dict[int, int] = {}
    for indices in segment_indices:
        if len(indices) == 0:
            continue
        kinds, counts = np.unique(objects[np.asarray(indices)], return_counts=True)
        majority = int(kinds[np.argmax(counts)])
        if majority > 0:
            per_object[majority] = per_object.get(majority, 0) + 1
    for part in parts:
        per_object.setdefault(part.object, 0)
    distance = float("nan")
    table = (labels >= 1) & (labels <= 9)
    if points is not None and plane is not None and table.any():
        on = np.asarray(points, dtype=float)[table]
        on = on[np.all(np.isfinite(on), axis=1)]
        if len(on):
            distance = float(np.median(np.abs(on @ np.asarray(plane[:3]) + plane[3])))
    return SegmentationScore(
        parts, dict(sorted(per_object.items())), distance, len(segment_indices)
    )


def whole_objects(labels: np.ndarray) -> np.ndarray:
    """Labels with every part of an object given the object's first label (``31 -> 30``),
    so that :func:`score_segmentation` scores whole objects: shape (n,)."""
    labels = np.asarray(labels, dtype=np.int64)
    return np.where(labels >= FIRST_OBJECT_LABEL, labels // 10 * 10, labels)


def _point_indices(values: object, path: str | Path, segment: int) -> np.ndarray:
    """A segment's point indices: a list of whole numbers (1.5 or true is not an index that
    ``pqsr segment`` writes, and would be cut to one silently).

    Raises
    ------
    DataFileError
    """
    wrong = [v for v in values if type(v) is not int] if isinstance(values, list) else [values]
    if wrong:
        raise DataFileError(
            path, f"segment {segment}: point indices must be whole numbers; got {wrong[0]!r}"
        )
    return np.asarray(values, dtype=np.int64)


def annotation_labels(path: str | Path, n_points: int) -> np.ndarray:
    """Per-point labels from a KTH annotation XML's ``<indices>``: the points of its k-th
    annotated object (in file order) get label ``20 + 10 k``, as one part of an object of
    the Object Segmentation Database, every other point 0 (not scored). A cloud the KTH
    annotation tool labelled is then scored as an mOSD cloud is; the XML gives no table
    points, so no table distance. Shape (n_points,), int64.

    Raises
    ------
    DataFileError
        Naming ``path``: unreadable, no object with point indices, or indices beyond the
        cloud's ``n_points`` points.
    """
    from ..io.annotations import load_scenes

    path = Path(path)
    scenes = load_scenes([path])
    labels = np.zeros(n_points, dtype=np.int64)
    annotated = [o for s in scenes for o in s.objects if o.indices is not None and len(o.indices)]
    if not annotated:
        raise DataFileError(path, "holds no object with point <indices> to score against")
    for k, obj in enumerate(annotated):
        indices = np.asarray(obj.indices, dtype=np.int64)
        if indices.max() >= n_points:
            raise DataFileError(
                path,
                f"object {obj.id}: point index {int(indices.max())} beyond the cloud's "
                f"{n_points} points (the indices of another cloud?)",
            )
        labels[indices] = FIRST_OBJECT_LABEL + 10 * k
    return labels


def score_file(
    cloud: str | Path,
    segments: str | Path,
    min_points: int = 100,
    labels_from: str | Path | None = None,
) -> tuple[SegmentationScore, SegmentationScore]:
    """Score ``pqsr segment``'s JSON of a labelled cloud against the cloud's labels (or,
    with ``labels_from``, a KTH annotation XML's point indices: :func:`annotation_labels`):
    its parts against the labelled parts, its segments against the whole objects
    (:func:`whole_objects`). A segment the file gives no ``parts`` of is one part.

    Raises
    ------
    DataFileError
        Naming the cloud (unreadable, no ``label`` field), the annotation, or the segments
        file (not one ``pqsr segment`` wrote, or of another cloud).
    """
    from ..io.clouds import read_cloud
    from ..io.files import read_json

    points = read_cloud(cloud).file_points()
    if labels_from is None:
        labels = read_point_labels(cloud)
    else:
        labels = annotation_labels(labels_from, len(points))
    document = read_json(segments)
    try:
        entries = document["segments"]  # type: ignore[index]
        indices = [_point_indices(s["indices"], segments, n) for n, s in enumerate(entries)]
        parts = [
            p if isinstance(p, np.ndarray) else _point_indices(p, segments, n)
            for n, (s, whole) in enumerate(zip(entries, indices, strict=True))
            for p in (s["parts"] if "parts" in s else [whole])
        ]
        plane = np.array(document["table"]["plane"], dtype=np.float64)  # type: ignore[index]
        if any(i.ndim != 1 for i in [*indices, *parts]) or plane.shape != (4,):
            raise ValueError
    except DataFileError:
        raise
    except (KeyError, TypeError, ValueError, OverflowError):
        raise DataFileError(segments, "not a segments file from `pqsr segment`") from None
    try:
        return (
            score_segmentation(labels, parts, points, plane, min_points),
            score_segmentation(whole_objects(labels), indices, points, plane, min_points),
        )
    except ValueError as error:
        raise DataFileError(segments, str(error)) from None
