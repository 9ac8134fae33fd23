"""Segmented clouds: from a cloud file to a scene of segments with their features.

The first half of the flow that :meth:`pqsr.pipeline.recognizer.Recognizer.detect` runs::

    cloud file -> segments -> features -> distributions -> context -> labels
    read_cloud    segment_cloud   scene_from_segmentation   (a model, pqsr.pipeline.recognizer)

* :func:`segment_file` reads a PCD or PLY cloud, finds the table and the objects on it
  (:func:`pqsr.segmentation.objects.segment_cloud`) and turns the segments into a
  :class:`SegmentedCloud`: a :class:`pqsr.core.scene.Scene` in the table frame (the table first,
  then one unlabelled object per segment) with the :data:`pqsr.perception.features.CLOUD_FEATURES`
  of each segment. The viewer is the default one for table-frame data (the user's side of the table,
  looking along table +y): a cloud file's own VIEWPOINT field is mostly left at the identity
  and cannot be trusted.
* :func:`train_perception` fits the perception classifier on labelled clouds: each annotation
  XML's cloud is found beside it (:func:`cloud_of`), segmented, and its segments matched to the
  annotated objects (:func:`match_segments`).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..core.geometry import yaw_rotation
from ..core.scene import TABLE_CLASS, Scene, SceneObject, default_viewpoint, plane_patch
from ..errors import DataFileError
from ..io.clouds import PointCloud, read_cloud
from ..segmentation.objects import Segmentation, segment_cloud
from ..segmentation.plane import SegmentationParams
from .features import CLOUD_FEATURES, cloud_features, segment_box

if TYPE_CHECKING:  # scikit-learn is imported only when perception is used
    from .classifier import FeatureClassifier

TABLE_ID = "table"


@dataclass(frozen=True)
class TopView:
    """What a picture of a segmented cloud needs: a subsample of its points from above.

    Attributes
    ----------
    points : ndarray of shape (m, 2)
        x, y of every ``step``-th finite point in the table frame.
    segments : ndarray of int, shape (m,)
        Segment of each point, -1 for the table and noise.
    """

    points: np.ndarray
    segments: np.ndarray


@dataclass(frozen=True, eq=False)
class SegmentedCloud:
    """A segmented cloud as a scene.

    Attributes
    ----------
    cloud : PointCloud
    segmentation : Segmentation
    scene : Scene
        The table (id ``table``, class ``Table``) and one unlabelled object per segment (ids
        ``segment_0`` ...), in the table frame.
    features : ndarray of shape (m, len(CLOUD_FEATURES))
        Features of each segment (not of the table).
    indices : list of ndarray
        For each segment, the 0-based positions of its points in the cloud file.
    """

    cloud: PointCloud
    segmentation: Segmentation
    scene: Scene
    features: np.ndarray
    indices: list[np.ndarray]

    @cached_property
    def points_table(self) -> np.ndarray:
        """Every finite point in the table frame: ndarray of shape (n, 3)."""
        return self.segmentation.to_table(self.cloud.points)

    @property
    def point_segments(self) -> np.ndarray:
        """Segment of each finite point, -1 for the table and noise: ndarray of shape (n,)."""
        return self.segmentation.labels

    @cached_property
    def part_indices(self) -> list[list[np.ndarray]]:
        """Each segment's parts (:attr:`pqsr.segmentation.objects.Segmentation.parts`), as file
        positions: one list per segment, one array per part, largest part first."""
        segmentation = self.segmentation
        parts = segmentation.labels if segmentation.parts is None else segmentation.parts
        out: list[list[np.ndarray]] = []
        for s in range(segmentation.n_segments):
            inside = segmentation.labels == s
            numbers, sizes = np.unique(parts[inside], return_counts=True)
            order = [int(n) for n in numbers[np.argsort(-sizes, kind="stable")] if n >= 0]
            out.append([self.cloud.indices[inside & (parts == n)] for n in order])
        return out

    @cached_property
    def table_features(self) -> np.ndarray:
        """:data:`CLOUD_FEATURES` of the table, measured from the plane's points: shape (F,)."""
        inliers = self.segmentation.plane.inliers
        points = self.points_table[inliers]
        _, _, extents = segment_box(points)
        colours = None if self.cloud.colours is None else self.cloud.colours[inliers]
        return cloud_features(points, colours, extents, 0.0)

    def top_view(self, max_points: int = 40000) -> TopView:
        """Every ``step``-th point from above, at most about ``max_points`` of them."""
        step = max(1, len(self.points_table) // max_points)
        return TopView(self.points_table[::step, :2].copy(), self.point_segments[::step].copy())

    def to_document(self) -> dict:
        """The segmentation as ``pqsr segment`` writes it (JSON-ready)."""
        segmentation = self.segmentation
        return {
            "source": str(self.cloud.source),
            "n_points_file": int(self.cloud.n_input),
            "n_points_finite": len(self.cloud),
            "table": {
                "plane": list(segmentation.plane.model),
                "T_table_cloud": segmentation.T_table_cloud.tolist(),
                "size": segmentation.table_size.tolist(),
                "n_plane_points": len(segmentation.plane.inliers),
            },
            "segments": [
                {
                    "id": obj.id,
                    "indices": self.indices[i].tolist(),
                    "box": {
                        "centre": obj.centre.tolist(),
                        "yaw": obj.yaw,
                        "extents": obj.extents.tolist(),
                    },
                    "features": dict(zip(CLOUD_FEATURES, self.features[i].tolist(), strict=True)),
                    **(
                        {"parts": [p.tolist() for p in self.part_indices[i]]}
                        if len(self.part_indices[i]) > 1
                        else {}
                    ),
                }
                for i, obj in enumerate(self.scene.objects[1:])
            ],
            "params": {
                k: (list(v) if isinstance(v, tuple) else v)
                for k, v in vars(segmentation.params).items()
            },
        }


def scene_from_segmentation(
    cloud: PointCloud, segmentation: Segmentation, scene_id: str = "cloud"
) -> SegmentedCloud:
    """Boxes, features and file indices of every segment, as a scene in the table frame."""
    length, width = (float(v) for v in segmentation.table_size)
    table = plane_patch(TABLE_ID, [length / 2, width / 2], [length, width])
    objects, rows, indices = [table], [], []
    points_table = segmentation.to_table(cloud.points)
    for s in range(segmentation.n_segments):
        mask = segmentation.labels == s
        points = points_table[mask]
        centre, yaw, extents = segment_box(points)
        objects.append(
            SceneObject(
                f"segment_{s}", None, centre, yaw_rotation(yaw), extents, cloud.indices[mask]
            )
        )
        colours = None if cloud.colours is None else cloud.colours[mask]
        rows.append(cloud_features(points, colours, extents, float(centre[2] + extents[2] / 2)))
        indices.append(cloud.indices[mask])
    features = np.array(rows) if rows else np.zeros((0, len(CLOUD_FEATURES)))
    scene = Scene(scene_id, tuple(objects), default_viewpoint(table), cloud.source)
    segmented = SegmentedCloud(cloud, segmentation, scene, features, indices)
    segmented.__dict__["points_table"] = points_table  # computed already
    return segmented


def segment_file(
    path: str | Path,
    params: SegmentationParams | None = None,
    seed: int = 0,
    scene_id: str | None = None,
) -> SegmentedCloud:
    """Read a cloud file and segment it (cloud -> segments -> features).

    Parameters
    ----------
    path : str or Path
        A PCD or PLY file.
    params : SegmentationParams, optional
    seed : int, default 0
        Seed of the plane RANSAC.
    scene_id : str, optional
        Id of the scene; the file's stem by default.

    Raises
    ------
    DataFileError
        If the file cannot be read (naming it).
    SegmentationError
        If it holds no table (naming the file).
    """
    path = Path(path)
    cloud = read_cloud(path)
    segmentation = segment_cloud(cloud, params, seed)  # its errors name the file already
    return scene_from_segmentation(cloud, segmentation, path.stem if scene_id is None else scene_id)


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
