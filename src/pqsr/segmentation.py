"""Section 3, first step: the support plane, the table frame, and object clusters above it.

Steps (:func:`segment_cloud`), with the paper's "starting parameters" as documented defaults:

1. Support plane (:func:`find_support_plane`): seeded RANSAC for planes whose normal is within
   ``max_tilt`` (15 degrees) of ``up``, inlier distance ``plane_threshold`` (1 cm), refined by a
   least-squares fit to its inliers, which are then cut to the plane's largest connected
   patch (cells of ``tolerance``), so a strip of wall at table height is not part of it. It is
   repeated on the remaining points to find up to three
   horizontal planes; the support is the *highest* of those holding at least
   ``min_plane_fraction`` (20 %) of the largest one's inliers, spanning at least
   ``min_table_area`` (0.25 m², by their minimum-area rectangle), and not within
   ``min_plane_gap`` (15 cm) above a larger plane. So a floor in view, larger but lower, is not
   taken for the table; nor is what lies on the table (a laptop's base, or the leftover
   points of the table's own noise, which RANSAC finds as a "plane" 2-3 cm above it); walls,
   not horizontal, never are.
2. Table frame (:func:`table_frame`): z along the plane normal pointing up, x and y along the
   edges of the minimum-area rectangle of the plane's inliers (x the longer edge, pointing the
   way the cloud's own x points), origin at the rectangle's corner with the smallest x and y,
   as in the KTH annotations.
3. Objects (:func:`cluster_objects`): points between ``min_height`` (1 cm) and ``max_height``
   (1.2 m) above the plane and over the table (its rectangle grown by ``margin``, 5 cm) are put
   on a voxel grid of ``voxel`` (1 cm) and Euclidean-clustered: voxels closer than
   ``tolerance`` (2 cm) are neighbours (a k-d tree finds them). Without colour, clusters are the
   connected components. With colour, regions grow as in PCL's colour region growing: a
   neighbour joins a region when its colour is within ``colour_tolerance`` (RGB distance 60) of
   the *region's* mean colour, which parts objects that touch (a pencil case against a book)
   without chaining through the blended colours at their boundary; regions of fewer than
   ``min_points`` points are then merged into the neighbouring region they touch most.
   Clusters with fewer than ``min_points`` (100) points are noise.

Everything is plain data: per-point labels (-1 for the plane and noise), the plane model, and
``T_table_cloud``, the transform taking cloud points into the table frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .errors import PqsrError
from .geometry import minimum_area_rectangle
from .io.clouds import PointCloud


class SegmentationError(PqsrError, ValueError):
    """The cloud cannot be segmented: empty, no support plane, nothing on it."""


@dataclass(frozen=True)
class SegmentationParams:
    """Starting parameters of the segmentation (see the module docstring)."""

    up: tuple[float, float, float] | None = (0.0, 0.0, 1.0)
    plane_threshold: float = 0.01
    max_tilt: float = np.deg2rad(15.0)
    ransac_iterations: int = 300
    ransac_sample: int = 20000
    min_plane_fraction: float = 0.2
    min_plane_points: int = 500
    min_table_area: float = 0.25
    min_plane_gap: float = 0.15
    min_height: float = 0.01
    max_height: float = 1.2
    margin: float = 0.05
    voxel: float = 0.01
    tolerance: float = 0.02
    colour_tolerance: float | None = 60.0
    min_points: int = 100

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
    """

    labels: np.ndarray
    plane: Plane
    T_table_cloud: np.ndarray
    table_size: np.ndarray
    n_segments: int
    params: SegmentationParams = field(default_factory=SegmentationParams)

    def to_table(self, points: np.ndarray) -> np.ndarray:
        """Cloud points (n, 3) in the table frame."""
        return points @ self.T_table_cloud[:3, :3].T + self.T_table_cloud[:3, 3]


def _fit_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    centroid = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centroid, full_matrices=False)
    normal = vt[2]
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
    None, of any orientation, each normal turned towards ``sensor``. ``patch``: keep only the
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
        towards = sensor - triples[usable][:, 0]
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
        facing = normal @ up if up is not None else normal @ (sensor - points[inliers[0]])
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
    if params.up is None:  # a cloud in its sensor's frame: the sensor at the origin
        params = replace(params, up=estimate_up(points, np.zeros(3), params, seed))
    up = np.asarray(params.up, dtype=float)
    up = up / np.linalg.norm(up)
    rng = np.random.default_rng(seed)
    remaining = np.arange(len(points))
    planes: list[Plane] = []
    for _ in range(3):
        plane = _ransac_plane(points[remaining], up, params, rng)
        if plane is None or len(plane.inliers) < params.min_plane_points:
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
    return max(sizeable, key=lambda p: heights[id(p)])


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
    on_plane = points[plane.inliers]
    angle = _plane_rectangle(points, plane)[2]
    x = np.cos(angle) * e1 + np.sin(angle) * e2
    if x @ np.array([1.0, 0.0, 0.0]) < 0:  # point the way the cloud's own x points
        x = -x
    y = np.cross(z, x)
    rotation = np.stack([x, y, z])  # rows: table axes in cloud coordinates
    local = on_plane @ rotation.T
    corner = np.array([local[:, 0].min(), local[:, 1].min(), -plane.offset])
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = -corner
    extent = local[:, :2].max(axis=0) - local[:, :2].min(axis=0)
    return transform, extent


def cluster_objects(
    points_table: np.ndarray,
    table_size: np.ndarray,
    params: SegmentationParams | None = None,
    colours: np.ndarray | None = None,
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

    Returns
    -------
    ndarray of int, shape (n,)
        Cluster of each point, ``0 .. m - 1`` ordered by size (largest first), -1 otherwise.
    """
    params = SegmentationParams() if params is None else params
    z = points_table[:, 2]
    inside = (
        (z > params.min_height)
        & (z < params.max_height)
        & (points_table[:, 0] > -params.margin)
        & (points_table[:, 0] < table_size[0] + params.margin)
        & (points_table[:, 1] > -params.margin)
        & (points_table[:, 1] < table_size[1] + params.margin)
    )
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


UP_SAMPLE = 5000
"""Points of the cloud :func:`estimate_up` looks at: a plane's direction needs few."""


def estimate_up(
    points: np.ndarray, sensor: np.ndarray, params: SegmentationParams, seed: int = 0
) -> tuple[float, float, float]:
    """The table's up direction, not given: the normal of the dominant plane orientation,
    facing the sensor.

    Up to four planes of any orientation are found by seeded RANSAC, one after another on the
    points the others leave; each is oriented towards ``sensor`` (the PCD's VIEWPOINT, the
    origin of a camera-frame cloud). A normal's support is the inliers of every plane parallel
    to it (within ``max_tilt``): a floor adds to the table's, while a wall, however large,
    stands alone. The best-supported normal is up; :func:`find_support_plane` then finds the
    table with it as it would with a given ``up``, at any camera tilt.

    Raises
    ------
    SegmentationError
        When the cloud holds no plane of ``min_plane_points`` points.
    """
    rng = np.random.default_rng([seed, 7])
    n, size = len(points), min(params.ransac_sample, UP_SAMPLE)
    least = params.min_plane_points * min(1.0, size / max(n, 1))
    if n > size:  # a direction needs no more than a sample of the cloud
        points = points[rng.choice(n, size, replace=False)]
    remaining = np.arange(len(points))
    found: list[tuple[np.ndarray, int]] = []
    for _ in range(4):
        plane = _ransac_plane(points[remaining], None, params, rng, sensor, patch=False)
        if plane is None or len(plane.inliers) < least:
            break
        found.append((plane.normal, len(plane.inliers)))
        remaining = np.delete(remaining, plane.inliers)
    if not found:
        raise SegmentationError(
            f"no plane with at least {params.min_plane_points} points to find up from"
        )
    cos = np.cos(params.max_tilt)
    support = [sum(n for m, n in found if abs(float(normal @ m)) >= cos) for normal, _ in found]
    best = found[int(np.argmax(support))][0]
    return tuple(float(v) for v in best)  # type: ignore[return-value]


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
    try:
        if params.up is None:
            sensor = np.zeros(3) if cloud.sensor is None else np.asarray(cloud.sensor, float)
            params = replace(params, up=estimate_up(cloud.points, sensor, params, seed))
        plane = find_support_plane(cloud.points, params, seed)
    except SegmentationError as error:
        raise SegmentationError(f"{source}: {error}") from None
    transform, size = table_frame(cloud.points, plane)
    points_table = cloud.points @ transform[:3, :3].T + transform[:3, 3]
    labels = cluster_objects(points_table, size, params, cloud.colours)
    return Segmentation(labels, plane, transform, size, int(labels.max() + 1), params)
