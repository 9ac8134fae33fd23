"""Section 3, first step: the support plane, the table frame, and the objects above it.

Steps (:func:`segment_cloud`), with documented defaults:

0. Up (:func:`estimate_up`, when ``up`` is None, the default): the dominant plane orientation
   of the cloud, facing the sensor, at any camera tilt; the nearest to the frame's rough up
   (:func:`rough_up`) among the well-supported ones; the side the objects stand on when the
   sensor is not known. A given ``up`` is a hint: planes within ``max_tilt`` of it count.
1. Support plane (:func:`find_support_plane`): seeded RANSAC (hypotheses scored on
   ``ransac_sample`` points of a ``PLANE_SAMPLE``-point sample) for planes whose normal is
   within ``max_tilt`` (15 degrees) of up, inlier distance ``plane_threshold`` (1 cm),
   refined by least squares and cut to the plane's largest connected patch (cells of
   ``tolerance``), so a strip of wall at table height is not part of it. It is repeated on
   the remaining points to find up to three horizontal planes; the support is the *highest*
   of those holding at least ``min_plane_fraction`` (20 %) of the largest one's inliers,
   spanning at least ``min_table_area`` (0.1 m², by their minimum-area rectangle: less than a
   small table's visible top, more than a laptop's base) and not within ``min_plane_gap``
   (15 cm) above a larger plane. So a floor in view, larger but lower, is not taken for the
   table; nor is what lies on the table (a laptop's base, or the leftover points of the
   table's own noise, which RANSAC finds as a "plane" 2-3 cm above it). The chosen plane is
   refitted to every point of the cloud.
2. Table frame (:func:`table_frame`): z along the plane normal pointing up, x and y along the
   edges of the minimum-area rectangle of the plane's inliers (x the longer edge, pointing the
   way the cloud's own x points), origin at the rectangle's corner with the smallest x and y,
   as in the KTH annotations.
3. Objects: the points over the table (its rectangle grown by ``margin``, 5 cm), from
   ``min_height`` (None: three standard deviations of the depth noise at each point's range,
   at least ``MIN_HEIGHT``; 1 cm when the sensor is not known) to ``max_height`` (1.2 m)
   above it (:func:`over_table`).

   * An organised cloud (an image) is parted on its pixel grid (:func:`grid_objects`,
     :mod:`pqsr.segmentation.surfaces`): at inward folds (``concave_angle``, 40 degrees, the normals
     ``fold_step`` pixels to either side, from windows of ``normal_radius``) and rims
     (``sharp_angle``, 120 degrees) into parts; parts meeting at a rim are one object, and a
     part of less than ``attach_fraction`` (25 %) of a neighbour, of a colour within
     ``attach_colour`` (RGB distance 40) of it, is attached to it.
   * An unorganised cloud (:func:`cluster_objects`) is put on a voxel grid of ``voxel``
     (1 cm) and Euclidean-clustered: voxels closer than ``tolerance`` (2 cm) are neighbours
     (a k-d tree finds them). Without colour, clusters are the connected components. With
     colour, regions grow as in PCL's colour region growing: a neighbour joins a region when
     its colour is within ``colour_tolerance`` (RGB distance 60) of the *region's* mean
     colour, which parts objects that touch (a pencil case against a book) without chaining
     through the blended colours at their boundary; regions of fewer than ``min_points``
     points are then merged into the neighbouring region they touch most.

   Segments with fewer than ``min_points`` (100) points are noise.

Everything is plain data: per-point labels (-1 for the plane and noise) and parts, the plane
model, and ``T_table_cloud``, the transform taking cloud points into the table frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..core.geometry import minimum_area_rectangle, quaternion_matrix
from ..errors import PqsrError
from ..io.clouds import PointCloud


class SegmentationError(PqsrError, ValueError):
    """The cloud cannot be segmented: empty, no support plane, nothing on it."""


@dataclass(frozen=True)
class SegmentationParams:
    """Starting parameters of the segmentation (see the module docstring)."""

    up: tuple[float, float, float] | None = None
    plane_threshold: float = 0.01
    max_tilt: float = np.deg2rad(15.0)
    ransac_iterations: int = 300
    ransac_sample: int = 4000
    min_plane_fraction: float = 0.2
    min_plane_points: int = 500
    min_table_area: float = 0.1
    min_plane_gap: float = 0.15
    min_height: float | None = None
    max_height: float = 1.2
    margin: float = 0.05
    voxel: float = 0.01
    tolerance: float = 0.02
    colour_tolerance: float | None = 60.0
    min_points: int = 100
    grid: bool | None = None
    normal_radius: int = 3
    fold_step: int = 5
    concave_angle: float = np.deg2rad(40.0)
    sharp_angle: float = np.deg2rad(120.0)
    min_patch: int = 100
    attach_fraction: float = 0.25
    attach_colour: float | None = 40.0

    def __post_init__(self) -> None:
        if self.up is not None:  # None: found from the cloud (:func:`estimate_up`)
            up = np.asarray(self.up, dtype=float)
            if up.shape != (3,) or not np.isfinite(up).all() or np.linalg.norm(up) == 0:
                raise ValueError(f"up must be a non-zero 3-vector; got {self.up!r}")
        for name in ("plane_threshold", "voxel", "tolerance", "max_height"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive; got {getattr(self, name)!r}")
        if self.ransac_iterations < 1 or self.min_points < 1:
            raise ValueError("ransac_iterations and min_points must be at least 1")


@dataclass(frozen=True, eq=False)
class Plane:
    """A plane ``normal . p + offset = 0`` with unit ``normal`` and its inliers (point rows)."""

    normal: np.ndarray
    offset: float
    inliers: np.ndarray

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of points above the plane: ndarray of shape (n,)."""
        return points @ self.normal + self.offset

    @property
    def model(self) -> tuple[float, float, float, float]:
        """``(a, b, c, d)`` with ``a x + b y + c z + d = 0``."""
        a, b, c = (float(v) for v in self.normal)
        return a, b, c, float(self.offset)


@dataclass(frozen=True, eq=False)
class Segmentation:
    """The result of :func:`segment_cloud`, as plain arrays.

    Attributes
    ----------
    labels : ndarray of int, shape (n,)
        Segment of each cloud point (rows of ``cloud.points``), -1 for plane and noise.
    plane : Plane
    T_table_cloud : ndarray of shape (4, 4)
        Maps cloud points into the table frame.
    table_size : ndarray of shape (2,)
        The table rectangle's extents along table x and y; it spans ``[0, size]``.
    n_segments : int
    params : SegmentationParams
        The parameters, with the ``up`` found when it was not given.
    parts : ndarray of int, shape (n,), or None
        Part of each cloud point, -1 for none: the surfaces each segment is made of (the
        image-grid segmentation, :mod:`pqsr.segmentation.surfaces`; a handle, a bowl's inside), each in
        one segment; the segments themselves when the cloud was clustered.
    """

    labels: np.ndarray
    plane: Plane
    T_table_cloud: np.ndarray
    table_size: np.ndarray
    n_segments: int
    params: SegmentationParams = field(default_factory=SegmentationParams)
    parts: np.ndarray | None = None

    def to_table(self, points: np.ndarray) -> np.ndarray:
        """Cloud points (n, 3) in the table frame."""
        return points @ self.T_table_cloud[:3, :3].T + self.T_table_cloud[:3, 3]


def _fit_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane: the scatter matrix's least eigenvector (as an SVD of the points
    would give, in a fraction of its time)."""
    centroid = points.mean(axis=0)
    centred = points - centroid
    normal = np.linalg.eigh(centred.T @ centred)[1][:, 0]
    return normal, float(-normal @ centroid)


def _ransac_plane(
    points: np.ndarray,
    up: np.ndarray | None,
    params: SegmentationParams,
    rng: np.random.Generator,
    sensor: np.ndarray | None = None,
    patch: bool = True,
) -> Plane | None:
    """The plane with most inliers among normals within ``max_tilt`` of ``up``; with ``up``
    None, of any orientation, each normal turned towards ``sensor`` (along ``WORLD_UP`` when
    it is None). ``patch``: keep only the
    inliers of its largest connected patch (not for a sparse sample of a cloud)."""
    n = len(points)
    if n < 3:
        return None
    sample = points[rng.choice(n, min(n, params.ransac_sample), replace=False)]
    triples = sample[rng.integers(0, len(sample), size=(params.ransac_iterations, 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    lengths = np.linalg.norm(normals, axis=1)
    usable = lengths > 1e-12
    normals = normals[usable] / lengths[usable, None]
    if up is None:
        anchors = triples[usable][:, 0]
        towards = np.broadcast_to(WORLD_UP, anchors.shape) if sensor is None else sensor - anchors
        normals *= np.where(np.einsum("ij,ij->i", normals, towards) < 0, -1.0, 1.0)[:, None]
        level = np.ones(len(normals), dtype=bool)
    else:
        normals *= np.sign(normals @ up)[:, None]
        level = normals @ up >= np.cos(params.max_tilt)
    if not level.any():
        return None
    normals, anchors = normals[level], triples[usable][level][:, 0]
    offsets = -np.einsum("ij,ij->i", normals, anchors)
    counts = (np.abs(sample @ normals.T + offsets) < params.plane_threshold).sum(axis=0)
    best = int(np.argmax(counts))
    normal, offset = normals[best], offsets[best]
    for _ in range(2):  # refine by least squares on the inliers of the whole cloud
        inliers = np.flatnonzero(np.abs(points @ normal + offset) < params.plane_threshold)
        if len(inliers) < 3:
            return None
        normal, offset = _fit_plane(points[inliers])
        facing = (
            normal @ up if up is not None
            else normal @ (WORLD_UP if sensor is None else sensor - points[inliers[0]])
        )  # fmt: skip
        if facing < 0:
            normal, offset = -normal, -offset
    inliers = np.flatnonzero(np.abs(points @ normal + offset) < params.plane_threshold)
    if not patch:
        return Plane(normal, offset, inliers)
    return Plane(normal, offset, _largest_patch(points, normal, inliers, params.tolerance))


def _largest_patch(
    points: np.ndarray, normal: np.ndarray, inliers: np.ndarray, cell: float
) -> np.ndarray:
    """The inliers of the largest connected patch of a plane (other things at the same height,
    such as a strip of wall or another desk, are not the table)."""
    from scipy import ndimage

    if len(inliers) == 0:
        return inliers
    e1, e2 = _plane_axes(normal)
    flat = np.column_stack([points[inliers] @ e1, points[inliers] @ e2])
    cells = np.floor((flat - flat.min(axis=0)) / cell).astype(np.int64)
    shape = cells.max(axis=0) + 1
    if np.prod(shape) > 50_000_000:  # absurdly spread: skip the patch test
        return inliers
    grid = np.zeros(shape, dtype=bool)
    grid[cells[:, 0], cells[:, 1]] = True
    patches, count = ndimage.label(grid, structure=np.ones((3, 3)))
    if count <= 1:
        return inliers
    patch_of = patches[cells[:, 0], cells[:, 1]]
    largest = np.bincount(patch_of)[1:].argmax() + 1
    return inliers[patch_of == largest]


def find_support_plane(
    points: np.ndarray, params: SegmentationParams | None = None, seed: int = 0
) -> Plane:
    """The table's plane: the highest sizeable horizontal plane (see the module docstring).

    Parameters
    ----------
    points : ndarray of shape (n, 3)
    params : SegmentationParams, optional
    seed : int
        Seeds RANSAC; the same seed gives the same plane.

    Raises
    ------
    SegmentationError
        When no horizontal plane with ``min_plane_points`` inliers exists.
    """
    params = SegmentationParams() if params is None else params
    if params.up is None:  # bare points: where they were seen from is not known
        params = replace(params, up=estimate_up(points, None, params, seed))
    up = np.asarray(params.up, dtype=float)
    up = up / np.linalg.norm(up)
    rng = np.random.default_rng(seed)
    every = points
    if len(points) > PLANE_SAMPLE:  # candidates on a sample; the chosen plane on every point
        points = points[np.sort(rng.choice(len(points), PLANE_SAMPLE, replace=False))]
    least = params.min_plane_points * len(points) / len(every)
    remaining = np.arange(len(points))
    planes: list[Plane] = []
    for _ in range(3):
        plane = _ransac_plane(points[remaining], up, params, rng)
        if plane is None or len(plane.inliers) < least:
            break
        planes.append(Plane(plane.normal, plane.offset, remaining[plane.inliers]))
        remaining = np.delete(remaining, plane.inliers)
    if not planes:
        raise SegmentationError(
            f"no horizontal support plane with at least {params.min_plane_points} points "
            f"(normal within {np.rad2deg(params.max_tilt):.0f} degrees of up = {params.up})"
        )
    largest = max(len(p.inliers) for p in planes)
    heights = {id(p): float(np.median(points[p.inliers] @ up)) for p in planes}

    def on_a_larger_plane(plane: Plane) -> bool:
        return any(
            len(other.inliers) > len(plane.inliers)
            and 0.0 < heights[id(plane)] - heights[id(other)] < params.min_plane_gap
            for other in planes
        )

    sizeable = [
        p
        for p in planes
        if len(p.inliers) >= params.min_plane_fraction * largest
        and not on_a_larger_plane(p)
        and np.prod(_plane_rectangle(points, p)[1]) >= params.min_table_area
    ]
    if not sizeable:
        raise SegmentationError(
            f"no horizontal plane spans a table (at least {params.min_table_area} m²)"
        )
    chosen = max(sizeable, key=lambda p: heights[id(p)])
    if every is points:
        return chosen
    inliers = np.flatnonzero(np.abs(every @ chosen.normal + chosen.offset) < params.plane_threshold)
    normal, offset = _fit_plane(every[inliers])
    if normal @ up < 0:
        normal, offset = -normal, -offset
    inliers = np.flatnonzero(np.abs(every @ normal + offset) < params.plane_threshold)
    return Plane(normal, offset, _largest_patch(every, normal, inliers, params.tolerance))


def _plane_axes(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = helper - (helper @ normal) * normal
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(normal, e1)


def _plane_rectangle(points: np.ndarray, plane: Plane) -> tuple[np.ndarray, np.ndarray, float]:
    e1, e2 = _plane_axes(plane.normal)
    on_plane = points[plane.inliers]
    return minimum_area_rectangle(np.column_stack([on_plane @ e1, on_plane @ e2]))


def table_frame(points: np.ndarray, plane: Plane) -> tuple[np.ndarray, np.ndarray]:
    """``T_table_cloud`` and the table's size from the plane and its inliers.

    Returns
    -------
    T_table_cloud : ndarray of shape (4, 4)
    size : ndarray of shape (2,)
    """
    z = plane.normal
    e1, e2 = _plane_axes(z)
    centre, size, angle = _plane_rectangle(points, plane)
    x = np.cos(angle) * e1 + np.sin(angle) * e2
    if x @ np.array([1.0, 0.0, 0.0]) < 0:  # point the way the cloud's own x points
        x = -x
    y = np.cross(z, x)
    rotation = np.stack([x, y, z])  # rows: table axes in cloud coordinates
    # The rectangle's centre on the plane, in table axes; the corner is half its size back
    # (the rectangle's sides are the extents of the inliers along x and y).
    middle = rotation @ (centre[0] * e1 + centre[1] * e2 - plane.offset * z)
    corner = np.array([middle[0] - size[0] / 2, middle[1] - size[1] / 2, -plane.offset])
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = -corner
    return transform, np.array(size, dtype=float)


def over_table(
    points_table: np.ndarray,
    table_size: np.ndarray,
    params: SegmentationParams,
    distance: np.ndarray | None = None,
) -> np.ndarray:
    """The points that may belong to objects: over the table (its rectangle grown by
    ``margin``), higher than the table's noise and lower than ``max_height``.

    Parameters
    ----------
    points_table : ndarray of shape (n, 3)
        Points in the table frame.
    table_size : ndarray of shape (2,)
    params : SegmentationParams
    distance : ndarray of shape (n,), optional
        Each point's distance from the sensor. With ``min_height`` None the least height
        is three standard deviations of a depth camera's noise at that distance
        (:func:`pqsr.segmentation.surfaces.depth_noise`), at least ``MIN_HEIGHT``; without distances,
        ``UNSEEN_MIN_HEIGHT``.

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    from .surfaces import depth_noise

    if params.min_height is not None:
        least: np.ndarray | float = params.min_height
    elif distance is None:
        least = UNSEEN_MIN_HEIGHT
    else:
        least = np.maximum(MIN_HEIGHT, 3.0 * depth_noise(distance))
    z = points_table[:, 2]
    return (
        (z > least)
        & (z < params.max_height)
        & (points_table[:, 0] > -params.margin)
        & (points_table[:, 0] < table_size[0] + params.margin)
        & (points_table[:, 1] > -params.margin)
        & (points_table[:, 1] < table_size[1] + params.margin)
    )


def cluster_objects(
    points_table: np.ndarray,
    table_size: np.ndarray,
    params: SegmentationParams | None = None,
    colours: np.ndarray | None = None,
    distance: np.ndarray | None = None,
) -> np.ndarray:
    """Euclidean clusters of the points over the table, in the table frame.

    Parameters
    ----------
    points_table : ndarray of shape (n, 3)
        Points in the table frame (z = height above the top).
    table_size : ndarray of shape (2,)
    params : SegmentationParams, optional
    colours : ndarray of shape (n, 3), optional
        RGB of each point; voxels of different colour are then not connected.
    distance : ndarray of shape (n,), optional
        Distance of each point from the sensor (see :func:`over_table`).

    Returns
    -------
    ndarray of int, shape (n,)
        Cluster of each point, ``0 .. m - 1`` ordered by size (largest first), -1 otherwise.
    """
    params = SegmentationParams() if params is None else params
    inside = over_table(points_table, table_size, params, distance)
    labels = np.full(len(points_table), -1, dtype=np.int64)
    candidates = np.flatnonzero(inside)
    if len(candidates) == 0:
        return labels
    keys = np.floor(points_table[candidates] / params.voxel).astype(np.int64)
    _, voxel_of, voxel_count = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    voxel_of = voxel_of.ravel()
    n_voxels = len(voxel_count)
    centres = np.zeros((n_voxels, 3))
    np.add.at(centres, voxel_of, points_table[candidates])
    centres /= voxel_count[:, None]
    pairs = cKDTree(centres).query_pairs(params.tolerance, output_type="ndarray")
    graph = coo_matrix(
        (np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n_voxels, n_voxels)
    ).tocsr()
    graph = graph + graph.T
    if colours is not None and params.colour_tolerance is not None:
        mean_colour = np.zeros((n_voxels, 3))
        np.add.at(mean_colour, voxel_of, colours[candidates].astype(float))
        mean_colour /= voxel_count[:, None]
        component = _grow_regions(graph, mean_colour, voxel_count, params)
    else:
        _, component = connected_components(graph, directed=False)
    point_component = component[voxel_of]
    sizes = np.bincount(point_component)
    order = np.argsort(-sizes, kind="stable")
    rank = np.full(len(sizes), -1)
    kept = order[sizes[order] >= params.min_points]
    rank[kept] = np.arange(len(kept))
    labels[candidates] = rank[point_component]
    return labels


def _grow_regions(
    graph, colour: np.ndarray, weight: np.ndarray, params: SegmentationParams
) -> np.ndarray:
    """Colour region growing over the voxel graph (CSR adjacency); returns a region per voxel."""
    n = len(colour)
    region = [-1] * n
    indptr, neighbours = graph.indptr.tolist(), graph.indices.tolist()
    rgb = colour.tolist()  # plain floats: this loop touches every voxel once
    mass_of = weight.astype(float).tolist()
    limit = float(params.colour_tolerance or 0.0) ** 2
    count = 0
    for seed in np.argsort(-weight, kind="stable").tolist():  # dense voxels first: surfaces
        if region[seed] >= 0:
            continue
        region[seed] = count
        m = mass_of[seed]
        r, g, b = (c * m for c in rgb[seed])
        frontier = [seed]
        while frontier:
            voxel = frontier.pop()
            for other in neighbours[indptr[voxel] : indptr[voxel + 1]]:
                if region[other] >= 0:
                    continue
                cr, cg, cb = rgb[other]
                dr, dg, db = cr - r / m, cg - g / m, cb - b / m
                if dr * dr + dg * dg + db * db < limit:
                    region[other] = count
                    w = mass_of[other]
                    r, g, b, m = r + cr * w, g + cg * w, b + cb * w, m + w
                    frontier.append(other)
        count += 1
    labels = np.array(region, dtype=np.int64)
    # Merge regions too small to be objects into the large neighbour they touch most (one pass).
    sizes = np.bincount(labels, weights=weight, minlength=count)
    rows, cols = graph.nonzero()
    across = labels[rows] != labels[cols]
    contact = coo_matrix(
        (np.ones(int(across.sum())), (labels[rows[across]], labels[cols[across]])),
        shape=(count, count),
    ).tocsr()
    large = sizes >= params.min_points
    contact = contact @ coo_matrix(np.diag(large.astype(float))).tocsr()
    best = np.asarray(contact.argmax(axis=1)).ravel()
    touches = np.asarray(contact.max(axis=1).todense()).ravel() > 0
    target = np.arange(count)
    merge = ~large & touches
    target[merge] = best[merge]
    return np.unique(target[region], return_inverse=True)[1].ravel()


PLANE_SAMPLE = 20_000
"""Points of a larger cloud on which :func:`find_support_plane` looks for candidate planes;
the chosen plane is then refitted to the inliers among every point."""

MIN_HEIGHT = 0.005
"""Least height of an object's point over the table, metres, however close the sensor."""

UNSEEN_MIN_HEIGHT = 0.01
"""Least height over the table, metres, when the sensor (so the noise) is not known."""

SENSOR_OFF_PLANE = 0.05
"""Metres: a sensor closer than this to the planes it sees is taken for no sensor at all."""

WORLD_UP = np.array([0.0, 0.0, 1.0])
"""Up of a world frame (z up, as ROS's REP 103 has it), for a cloud whose sensor is unknown."""

OPTICAL_UP = np.array([0.0, -1.0, 0.0])
"""Rough up of a camera's optical frame (x right, y down, z forward, REP 103): up to about
60 degrees off the table's up for a camera tilted down at a desk."""

UP_SUPPORT = 0.3
"""Share of the best-supported plane orientation's inliers another must hold to be up."""

UP_SAMPLE = 5000
"""Points of the cloud :func:`estimate_up` looks at: a plane's direction needs few."""


def estimate_up(
    points: np.ndarray,
    sensor: np.ndarray | None,
    params: SegmentationParams,
    seed: int = 0,
    prior: np.ndarray | None = None,
) -> tuple[float, float, float]:
    """The table's up direction, not given: the normal of the dominant plane orientation,
    facing the sensor.

    Up to four planes of any orientation are found by seeded RANSAC, one after another on the
    points the others leave; each is oriented towards ``sensor`` (the PCD's VIEWPOINT, the
    origin of a camera-frame cloud). A normal's support is the inliers of every plane parallel
    to it (within ``max_tilt``): a floor adds to the table's, while a wall stands alone. Of the
    orientations with at least ``UP_SUPPORT`` of the best one's support, up is the one nearest
    ``prior``, the frame's rough up when it is known (:func:`rough_up`), so a wall larger
    than the desk in view is not taken for its floor; without a prior, the best-supported.
    :func:`find_support_plane` then finds the
    table with it as it would with a given ``up``, at any camera tilt. When ``sensor`` is None
    (not known) or lies within ``SENSOR_OFF_PLANE`` of one of those planes, so cannot be where
    the cloud was seen from (a world frame's origin on the floor or at the table's corner), the
    sign is the side the objects stand on (:func:`_side_with_objects`).

    Raises
    ------
    SegmentationError
        When the cloud holds no plane of ``min_plane_points`` points.
    """
    rng = np.random.default_rng([seed, 7])
    every = points
    n, size = len(points), min(params.ransac_sample, UP_SAMPLE)
    least = params.min_plane_points * min(1.0, size / max(n, 1))
    if n > size:  # a direction needs no more than a sample of the cloud
        points = points[rng.choice(n, size, replace=False)]
    remaining = np.arange(len(points))
    found: list[Plane] = []
    for _ in range(4):
        plane = _ransac_plane(points[remaining], None, params, rng, sensor, patch=False)
        if plane is None or len(plane.inliers) < least:
            break
        found.append(plane)
        remaining = np.delete(remaining, plane.inliers)
    if not found:
        raise SegmentationError(
            f"no plane with at least {params.min_plane_points} points to find up from"
        )
    cos = np.cos(params.max_tilt)
    group = [[m for m in found if abs(float(p.normal @ m.normal)) >= cos] for p in found]
    support = np.array([sum(len(m.inliers) for m in g) for g in group], dtype=float)
    if prior is None:
        best = int(np.argmax(support))
    else:
        sizeable = support >= UP_SUPPORT * support.max()
        alignment = np.array([abs(float(p.normal @ prior)) for p in found])
        best = int(np.argmax(np.where(sizeable, alignment, -1.0)))
    up = found[best].normal
    if sensor is not None and all(
        abs(float(m.normal @ sensor) + m.offset) >= SENSOR_OFF_PLANE for m in group[best]
    ):
        return tuple(float(v) for v in up)  # type: ignore[return-value]
    # No sensor, or one lying in a plane it sees (no camera does: a world frame's origin on
    # the floor or at a table's corner): up is the side the objects stand on.
    return _side_with_objects(every, up, group[best], params)


def _side_with_objects(
    points: np.ndarray, axis: np.ndarray, planes: list[Plane], params: SegmentationParams
) -> tuple[float, float, float]:
    """Of ``axis`` and ``-axis``, the up under which more points stand on the support: the
    points within ``min_height`` to ``max_height`` above the highest of ``planes`` (those
    parallel to ``axis`` holding at least ``min_plane_fraction`` of the largest's inliers),
    against those as far below the lowest: turned upside down, the "table" is the lowest
    plane, with nothing on it. A tie goes to the side along ``WORLD_UP``."""
    axis = axis * (1.0 if axis @ WORLD_UP >= 0 else -1.0)
    largest = max(len(p.inliers) for p in planes)
    levels = [
        -p.offset * float(np.sign(p.normal @ axis))
        for p in planes
        if len(p.inliers) >= params.min_plane_fraction * largest
    ]
    heights = points @ axis
    least = UNSEEN_MIN_HEIGHT
    above = heights - max(levels)
    below = min(levels) - heights
    standing_up = np.count_nonzero((above > least) & (above < params.max_height))
    standing_down = np.count_nonzero((below > least) & (below < params.max_height))
    chosen = axis if standing_up >= standing_down else -axis
    return tuple(float(v) for v in chosen)  # type: ignore[return-value]


def segment_cloud(
    cloud: PointCloud, params: SegmentationParams | None = None, seed: int = 0
) -> Segmentation:
    """Find the table and the object clusters on it (see the module docstring).

    Raises
    ------
    SegmentationError
        For an empty cloud, a cloud without a support plane, or one with nothing on it.
    """
    params = SegmentationParams() if params is None else params
    source = cloud.source or "cloud"
    if len(cloud) == 0:
        raise SegmentationError(
            f"{source}: the cloud has no finite points ({cloud.n_input} in the file)"
        )
    grid = use_grid(cloud, params)
    # Where the cloud was seen from: the origin of an image (a camera frame) or a VIEWPOINT
    # set in the file; not known for other points (a file's default VIEWPOINT is the origin
    # whatever the frame).
    known = grid or (cloud.sensor is not None and any(v != 0 for v in cloud.sensor))
    sensor = np.zeros(3) if cloud.sensor is None else np.asarray(cloud.sensor, float)
    try:
        if params.up is None:
            where = sensor if known else None
            prior = rough_up(cloud, grid)
            params = replace(params, up=estimate_up(cloud.points, where, params, seed, prior))
        plane = find_support_plane(cloud.points, params, seed)
    except SegmentationError as error:
        raise SegmentationError(f"{source}: {error}") from None
    transform, size = table_frame(cloud.points, plane)
    points_table = cloud.points @ transform[:3, :3].T + transform[:3, 3]
    # The noise, so the least height, grows with the distance from the sensor.
    distance = np.linalg.norm(cloud.points - sensor, axis=1) if known else None
    if grid:
        labels, parts = grid_objects(cloud, points_table, size, params, sensor, distance)
    else:
        labels = cluster_objects(points_table, size, params, cloud.colours, distance)
        parts = labels
    return Segmentation(labels, plane, transform, size, int(labels.max() + 1), params, parts)


def rough_up(cloud: PointCloud, grid: bool) -> np.ndarray | None:
    """The frame's rough up, from how the sensor was held: its camera's up (``OPTICAL_UP``,
    a camera being tilted but seldom rolled) turned by the VIEWPOINT's orientation, or as it
    is for an image in its own optical frame; None when the cloud does not tell (points with
    the default orientation, or none, that are not an image seen from the origin)."""
    position = cloud.sensor is not None and any(v != 0 for v in cloud.sensor)
    turn = cloud.sensor_orientation
    # The identity is every file's default orientation, so it says nothing.
    if turn is not None and not np.allclose(np.abs(turn), (1.0, 0.0, 0.0, 0.0)):
        return quaternion_matrix(turn) @ OPTICAL_UP
    if grid and not position:
        return OPTICAL_UP
    return None


def use_grid(cloud: PointCloud, params: SegmentationParams) -> bool:
    """Whether the cloud is segmented on its image grid (:mod:`pqsr.segmentation.surfaces`): when
    ``params.grid`` says so, or, with ``grid`` None, when the cloud is organised (a
    ``width x height`` image with every pixel in the file)."""
    organised = cloud.height > 1 and cloud.width * cloud.height == cloud.n_input
    if params.grid and not organised:
        raise SegmentationError(
            f"{cloud.source or 'cloud'}: grid segmentation needs an organised cloud "
            f"(this one is {cloud.width} x {cloud.height} for {cloud.n_input} points)"
        )
    return organised if params.grid is None else params.grid


def grid_objects(
    cloud: PointCloud,
    points_table: np.ndarray,
    table_size: np.ndarray,
    params: SegmentationParams,
    sensor: np.ndarray,
    distance: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Objects and their parts over the table of an organised cloud, found on its image
    grid (:func:`pqsr.segmentation.surfaces.grid_segments`).

    Returns
    -------
    objects, parts : ndarray of int, shape (n,)
        Object and part of each cloud point (rows of ``cloud.points``), each ``0 .. m - 1``
        by size (largest first), -1 for the plane, noise and segments under ``min_points``.
    """
    from .surfaces import grid_segments

    inside = over_table(points_table, table_size, params, distance)
    mask = np.zeros(cloud.n_input, dtype=bool)
    mask[cloud.indices[inside]] = True
    image = cloud.file_points().reshape(cloud.height, cloud.width, 3)
    parts, objects = grid_segments(
        image,
        mask.reshape(cloud.height, cloud.width),
        sensor,
        radius=params.normal_radius,
        step=params.fold_step,
        concave_angle=params.concave_angle,
        sharp_angle=params.sharp_angle,
        min_patch=params.min_patch,
        attach_fraction=params.attach_fraction,
        colours=None if cloud.colours is None else _image_colours(cloud),
        colour_tolerance=params.attach_colour,
    )
    return (
        _by_size(objects.ravel()[cloud.indices], params.min_points),
        _by_size(parts.ravel()[cloud.indices], params.min_points),
    )


def _image_colours(cloud: PointCloud) -> np.ndarray:
    """The cloud's colours as its image, shape (height, width, 3); black where no point."""
    image = np.zeros((cloud.n_input, 3), dtype=np.uint8)
    if cloud.colours is not None:
        image[cloud.indices] = cloud.colours
    return image.reshape(cloud.height, cloud.width, 3)


def _by_size(segments: np.ndarray, min_points: int) -> np.ndarray:
    """Segment numbers ``0 .. m - 1`` from the largest, -1 for segments of fewer than
    ``min_points`` points (and for -1)."""
    labels = np.full(len(segments), -1, dtype=np.int64)
    found = segments >= 0
    if not found.any():
        return labels
    sizes = np.bincount(segments[found])
    order = np.argsort(-sizes, kind="stable")
    rank = np.full(len(sizes), -1)
    kept = order[sizes[order] >= min_points]
    rank[kept] = np.arange(len(kept))
    labels[found] = rank[segments[found]]
    return labels
