"""Segmented clouds: from a cloud file to a scene of segments with their features.

The first half of the flow that :meth:`pqsr.pipeline.recogniser.Recogniser.detect` runs::

    cloud file -> segments -> features -> distributions -> context -> labels
    read_cloud    segment_cloud   scene_from_segmentation   (a model, pqsr.pipeline.recogniser)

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

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core.geometry import yaw_rotation
from ..core.scene import Scene, SceneObject, default_viewpoint, plane_patch
from ..io.clouds import PointCloud, read_cloud
from ..segmentation.objects import Segmentation, segment_cloud
from ..segmentation.plane import SegmentationParams
from .features import CLOUD_FEATURES, cloud_features, segment_box

if TYPE_CHECKING:  # scikit-learn is imported only when perception is used
    pass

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
    heights : ndarray of shape (m,), optional
        Each point's height above the table, for a view in 3-D.
    """

    points: np.ndarray
    segments: np.ndarray
    heights: np.ndarray | None = None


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
        if "points_table" in self.__dict__:  # every point taken already (a picture drawn)
            points = np.take(self.points_table, inliers, axis=0)
        else:
            points = self.segmentation.to_table(np.take(self.cloud.points, inliers, axis=0))
        _, _, extents = segment_box(points)
        colours = (
            None if self.cloud.colours is None else np.take(self.cloud.colours, inliers, axis=0)
        )
        return cloud_features(points, colours, extents, 0.0)

    def top_view(self, max_points: int = 40000) -> TopView:
        """Every ``step``-th point from above, at most about ``max_points`` of them."""
        step = max(1, len(self.points_table) // max_points)
        return TopView(
            self.points_table[::step, :2].copy(),
            self.point_segments[::step].copy(),
            self.points_table[::step, 2].copy(),
        )

    def to_document(self) -> dict[str, Any]:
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
    # Each segment's rows once, in cloud order (a stable sort of the labelled points), so
    # that no segment scans the whole cloud; only those points are taken to the table frame.
    labelled = np.flatnonzero(segmentation.labels >= 0)
    rows_of = labelled[np.argsort(segmentation.labels[labelled], kind="stable")]
    ends = np.cumsum(np.bincount(segmentation.labels[labelled], minlength=segmentation.n_segments))
    segment_points = segmentation.to_table(np.take(cloud.points, rows_of, axis=0))
    segment_indices = cloud.indices[rows_of]
    segment_colours = None if cloud.colours is None else np.take(cloud.colours, rows_of, axis=0)
    for s in range(segmentation.n_segments):
        run = slice(ends[s - 1] if s else 0, ends[s])  # the segment's rows of the above
        points = segment_points[run]
        centre, yaw, extents = segment_box(points)
        file_indices = segment_indices[run].copy()
        objects.append(
            SceneObject(f"segment_{s}", None, centre, yaw_rotation(yaw), extents, file_indices)
        )
        colours = None if segment_colours is None else segment_colours[run]
        rows.append(cloud_features(points, colours, extents, float(centre[2] + extents[2] / 2)))
        indices.append(file_indices)
    features = np.array(rows) if rows else np.zeros((0, len(CLOUD_FEATURES)))
    scene = Scene(scene_id, tuple(objects), default_viewpoint(table), cloud.source)
    return SegmentedCloud(cloud, segmentation, scene, features, indices)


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
