"""From a cloud file to labelled objects: segment, measure, perceive, re-rank.

:func:`scene_from_segmentation` turns a :class:`pqsr.segmentation.Segmentation` into a
:class:`pqsr.scene.Scene` in the table frame (the table first, then one unlabelled object per
segment) and the :data:`pqsr.features.CLOUD_FEATURES` of each segment. The viewer is the
default one for table-frame data (the user's side of the table, looking along table +y): a
cloud file's own VIEWPOINT field is mostly left at the identity and cannot be trusted.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .features import cloud_features, segment_box
from .io.clouds import PointCloud
from .scene import TABLE_CLASS, Scene, SceneObject, default_viewpoint, yaw_rotation
from .segmentation import Segmentation

TABLE_ID = "table"


@dataclass(frozen=True, eq=False)
class SegmentedScene:
    """A segmented cloud as a scene.

    Attributes
    ----------
    scene : Scene
        The table (id ``table``) and one object per segment (ids ``segment_0`` ...), in the
        table frame.
    features : ndarray of shape (m, len(CLOUD_FEATURES))
        Features of each segment (not of the table).
    indices : list of ndarray
        For each segment, the 0-based positions of its points in the cloud file.
    """

    scene: Scene
    features: np.ndarray
    indices: list[np.ndarray]


def scene_from_segmentation(
    cloud: PointCloud, segmentation: Segmentation, scene_id: str = "cloud"
) -> SegmentedScene:
    """Boxes, features and file indices of every segment, as a scene in the table frame."""
    length, width = (float(v) for v in segmentation.table_size)
    table = SceneObject(
        TABLE_ID, TABLE_CLASS, [length / 2, width / 2, 0.0], np.eye(3), [length, width, 0.0]
    )
    objects, rows, indices = [table], [], []
    points_table = segmentation.to_table(cloud.points)
    for s in range(segmentation.n_segments):
        mask = segmentation.labels == s
        points = points_table[mask]
        centre, yaw, extents = segment_box(points)
        objects.append(
            SceneObject(f"segment_{s}", None, centre, yaw_rotation(yaw), extents,
                        cloud.indices[mask])
        )  # fmt: skip
        colours = None if cloud.colours is None else cloud.colours[mask]
        rows.append(cloud_features(points, colours, extents, float(centre[2] + extents[2] / 2)))
        indices.append(cloud.indices[mask])
    features = np.array(rows) if rows else np.zeros((0, 12))
    scene = Scene(scene_id, tuple(objects), default_viewpoint(table), cloud.source)
    return SegmentedScene(scene, features, indices)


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
