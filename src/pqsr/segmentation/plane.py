"""The support plane and the table frame: the first step of :func:`pqsr.segmentation.segment_cloud`.

See :mod:`pqsr.segmentation.objects` for the whole flow. Up (:func:`estimate_up`) is the
dominant plane orientation of the cloud facing the sensor; the support plane
(:func:`find_support_plane`) is the highest well-supported horizontal plane; the table frame
(:func:`table_frame`) puts x and y along its minimum-area rectangle.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import cast

import numpy as np

from ..core.geometry import (
    extreme_octagon,
    minimum_area_rectangle,
    polygon_area,
    quaternion_matrix,
)
from ..errors import ParameterError, PqsrError
from ..io.clouds import PointCloud
from .compiled_plane import PLANE_CELLS
from .masks import square_erosion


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
    min_patch: int = 50
    attach_fraction: float = 0.25
    attach_colour: float | None = 40.0
    step_noise: float | None = 3.5
    step_angle: float = np.deg2rad(40.0)
    noise_scale: float | None = None

    def __post_init__(self) -> None:
        if self.up is not None:  # None: found from the cloud (:func:`estimate_up`)
            up = np.asarray(self.up, dtype=float)
            if up.shape != (3,) or not np.isfinite(up).all() or np.linalg.norm(up) == 0:
                raise ParameterError("up", f"must be a non-zero 3-vector; got {self.up!r}")
        for name in ("plane_threshold", "voxel", "tolerance", "max_height"):
            if not 0 < getattr(self, name) < np.inf:
                raise ParameterError(name, f"must be positive; got {getattr(self, name)!r}")
        if self.ransac_iterations < 1 or self.min_points < 1:
            raise ValueError("ransac_iterations and min_points must be at least 1")
        if self.colour_tolerance is not None and not 0 < self.colour_tolerance <= 1000:
            raise ParameterError(  # RGB distances are at most 442; 'none' leaves colour out
                "colour_tolerance", f"must be in (0, 1000] or none; got {self.colour_tolerance!r}"
            )
        if self.step_noise is not None and not 0 < self.step_noise <= 100:
            raise ParameterError(
                "step_noise",
                f"must be in (0, 100] standard deviations or none; got {self.step_noise!r}",
            )
        if self.noise_scale is not None and not 0 < self.noise_scale <= 100:
            raise ParameterError(
                "noise_scale",
                f"must be in (0, 100] times the Kinect model's noise or none (measured on "
                f"the table); got {self.noise_scale!r}",
            )
        if not 0 < self.step_angle < np.pi / 2:
            raise ParameterError(
                "step_angle", f"must be between 0 and 90 degrees; got {self.step_angle!r}"
            )
        if not 0 < self.min_table_area < 1e4:
            raise ParameterError(
                "min_table_area",
                f"must be a positive area below 1e4 m²; got {self.min_table_area!r}",
            )

    @classmethod
    def from_options(
        cls, up: str = "auto", colour_tolerance: str = "60", min_table_area: float = 0.1
    ) -> SegmentationParams:
        """Parameters from the command line's text: ``up`` is ``"auto"`` (found from the
        cloud) or ``"x,y,z"``; ``colour_tolerance`` a number or ``"none"`` (geometry alone).

        Examples
        --------
        >>> SegmentationParams.from_options("0,0,1", "none").up
        (0.0, 0.0, 1.0)
        """
        colour: float | None = None
        if colour_tolerance.strip().lower() != "none":
            try:
                colour = float(colour_tolerance)
            except ValueError:
                raise ParameterError(
                    "colour_tolerance", f"must be a number or 'none'; got {colour_tolerance!r}"
                ) from None
        vector: tuple[float, float, float] | None = None
        if up.strip().lower() != "auto":
            try:
                values = tuple(float(v) for v in up.split(","))
            except ValueError:
                values = ()
            if len(values) != 3:
                raise ParameterError(
                    "up", f"must be 'auto' or three comma-separated numbers; got {up!r}"
                )
            vector = (values[0], values[1], values[2])
        return cls(up=vector, colour_tolerance=colour, min_table_area=float(min_table_area))


@dataclass(frozen=True, eq=False)
class Plane:
    """A plane ``normal . p + offset = 0`` with unit ``normal`` and its inliers (point rows).

    ``outline``, when known, holds the rows of the inliers that may be vertices of their convex
    hull (those in the border cells of their patch, :func:`_largest_patch`): the table's
    rectangle needs only them, a small part of a table's points."""

    normal: np.ndarray
    offset: float
    inliers: np.ndarray
    outline: np.ndarray | None = None

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of points above the plane: ndarray of shape (n,)."""
        return cast("np.ndarray", points @ self.normal + self.offset)

    @property
    def model(self) -> tuple[float, float, float, float]:
        """``(a, b, c, d)`` with ``a x + b y + c z + d = 0``."""
        a, b, c = (float(v) for v in self.normal)
        return a, b, c, float(self.offset)


def _fit_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane: the scatter matrix's least eigenvector (as an SVD of the points
    would give, in a fraction of its time). The scatter's six sums are dot products of the
    centred coordinates as contiguous rows, several times quicker than a matrix product of
    the (n, 3) array with itself."""
    x, y, z = np.ascontiguousarray(points.T)
    centroid = np.array([x.sum(), y.sum(), z.sum()]) / len(points)
    x, y, z = x - centroid[0], y - centroid[1], z - centroid[2]
    xy, xz, yz = x @ y, x @ z, y @ z
    scatter = np.array([[x @ x, xy, xz], [xy, y @ y, yz], [xz, yz, z @ z]])
    normal = np.linalg.eigh(scatter)[1][:, 0]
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
    # np.take: gathering rows by index is several times quicker than fancy indexing.
    sample = np.take(points, rng.choice(n, min(n, params.ransac_sample), replace=False), axis=0)
    triples = np.take(
        sample, rng.integers(0, len(sample), size=(params.ransac_iterations, 3)), axis=0
    )
    normals = _cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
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
    best = _best_hypothesis(sample, normals, offsets, params.plane_threshold)
    normal, offset = normals[best], offsets[best]
    for _ in range(2):  # refine by least squares on the inliers of the whole cloud
        inliers = np.flatnonzero(np.abs(points @ normal + offset) < params.plane_threshold)
        if len(inliers) < 3:
            return None
        normal, offset = _fit_plane(np.take(points, inliers, axis=0))
        facing = (
            normal @ up
            if up is not None
            else normal @ (WORLD_UP if sensor is None else sensor - points[inliers[0]])
        )
        if facing < 0:
            normal, offset = -normal, -offset
    inliers = np.flatnonzero(np.abs(points @ normal + offset) < params.plane_threshold)
    if not patch:
        return Plane(normal, offset, inliers)
    return Plane(normal, offset, *_largest_patch(points, normal, inliers, params.tolerance))


PREVIEW_POINTS = 400
"""Sample points on which every RANSAC hypothesis is first scored (:func:`_best_hypothesis`)."""
PREVIEW_KEPT = 24
"""Hypotheses of the preview's best scores that are then scored on the whole sample."""


def _inlier_counts(
    points: np.ndarray, normals: np.ndarray, offsets: np.ndarray, threshold: float
) -> np.ndarray:
    """Points within ``threshold`` of each plane: shape (m,) for ``m`` planes."""
    distances = normals @ points.T  # (m, n): each plane's row contiguous for its count
    distances += offsets[:, None]
    np.abs(distances, out=distances)
    # Counted as bytes summed along each row: count_nonzero along an axis converts the
    # booleans to a fresh array of integers first.
    inside = distances < threshold
    return cast("np.ndarray", inside.view(np.uint8).sum(axis=1, dtype=np.intp))


def _best_hypothesis(
    sample: np.ndarray, normals: np.ndarray, offsets: np.ndarray, threshold: float
) -> int:
    """The hypothesis with most inliers in ``sample``, scored preemptively (Nistér's
    preemptive RANSAC): every hypothesis on the sample's first :data:`PREVIEW_POINTS` points
    (the sample is a random draw, so they are one too), then the :data:`PREVIEW_KEPT` best of
    those on the whole sample. A plane holding a fifth of the points is seen on 80 of the
    400, where a wrong one is not; the cost is about a fifth of scoring all on the sample."""
    if len(normals) <= PREVIEW_KEPT or len(sample) <= PREVIEW_POINTS:
        return int(np.argmax(_inlier_counts(sample, normals, offsets, threshold)))
    preview = _inlier_counts(sample[:PREVIEW_POINTS], normals, offsets, threshold)
    kept = np.sort(np.argsort(-preview, kind="stable")[:PREVIEW_KEPT])
    counts = _inlier_counts(sample, normals[kept], offsets[kept], threshold)
    return int(kept[int(np.argmax(counts))])


MAX_CELLS = 50_000_000
"""Cells of the grid on which a plane's largest patch is found, at most (a grid of 400 MB of
labels): inliers spread wider are taken whole, without the patch test."""


def _cells(
    points: np.ndarray, inliers: np.ndarray, normal: np.ndarray, cell: float
) -> tuple[np.ndarray | None, tuple[int, int]]:
    """The cell of each inlier on a grid of ``cell`` in the plane (along :func:`_plane_axes`,
    from the inliers' least coordinates), as a flat position, and the grid's shape: by
    numpy's passes, or one compiled loop once that pays
    (:mod:`pqsr.segmentation.compiled_plane`), the same cells either way. A grid of more than
    :data:`MAX_CELLS` cells (inliers absurdly spread, as a hostile file's may be) is never
    made: its size is judged on the coordinates' extents before any is cast to a cell.

    Returns
    -------
    linear : ndarray of int64, shape (m,), or None
        None for a grid of more than :data:`MAX_CELLS`.
    shape : tuple of int
    """
    first, second = _plane_axes(normal)
    compiled = PLANE_CELLS.chosen_for(len(inliers))
    if compiled is not None:
        linear, extent = np.empty(len(inliers), dtype=np.int64), np.zeros(2, dtype=np.int64)
        compiled(
            np.ascontiguousarray(points, dtype=float),
            np.ascontiguousarray(inliers, dtype=np.int64),
            first,
            second,
            float(cell),
            float(MAX_CELLS),
            linear,
            extent,
        )
        shape = (int(extent[0]), int(extent[1]))
        return (None if shape == (0, 0) else linear), shape
    # The coordinates as contiguous rows (passes down the columns of an (m, 3) array, and
    # reductions along them, are many times slower), each product summed in the loop's
    # order; cells non-negative, so truncation floors.
    x, y, z = np.ascontiguousarray(np.take(points, inliers, axis=0).T)
    steps = []
    for axis in (first, second):
        along = axis[0] * x
        along += axis[1] * y
        along += axis[2] * z
        along -= along.min()
        along /= cell
        steps.append(along)
    spans = [np.floor(along.max()) for along in steps]  # the last cells' rows and columns
    if (spans[0] + 1) * (spans[1] + 1) > MAX_CELLS:
        return None, (0, 0)
    cu, cv = (along.astype(np.int64) for along in steps)
    shape = (int(cu.max()) + 1, int(cv.max()) + 1)
    cu *= shape[1]
    cu += cv
    return cu, shape


def _largest_patch(
    points: np.ndarray, normal: np.ndarray, inliers: np.ndarray, cell: float
) -> tuple[np.ndarray, np.ndarray | None]:
    """The inliers of the largest connected patch of a plane (other things at the same height,
    such as a strip of wall or another desk, are not the table), and those of them in the
    patch's border cells, which hold every vertex of the patch's convex hull (None when the
    inliers are too spread for a grid of cells).

    Why the border holds the hull: a vertex ``p`` has a line through it with every other point
    of the patch strictly on one side, and its normal can be taken with both components
    non-zero; the cell diagonally next to ``p``'s along that normal lies wholly beyond the
    line, so holds no point of the patch, and ``p``'s cell has an empty neighbour.

    Returns
    -------
    patch : ndarray of int, shape (m,)
        Rows of ``points``, a subset of ``inliers``.
    outline : ndarray of int, shape (k,) or None
        The rows of ``patch`` in cells with an empty 8-neighbour (or at the grid's edge).
    """
    from scipy import ndimage

    if len(inliers) == 0:
        return inliers, None
    linear, shape = _cells(points, inliers, normal, cell)
    if linear is None:  # absurdly spread: skip the patch test
        return inliers, None
    grid = np.zeros(shape[0] * shape[1], dtype=bool)
    grid[linear] = True
    patches, count = ndimage.label(grid.reshape(shape), structure=np.ones((3, 3), dtype=bool))
    if count > 1:
        patch_of = patches.ravel()[linear]
        largest = np.bincount(patch_of)[1:].argmax() + 1
        kept = patch_of == largest
        inliers, linear = inliers[kept], linear[kept]
        grid = patches.ravel() == largest
    interior = square_erosion(grid.reshape(shape), 1)
    return inliers, inliers[~interior.ravel()[linear]]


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
    if len(points) > PLANE_SAMPLE:  # candidates on a sample; the chosen one's inliers among all
        points = np.take(
            points, np.sort(rng.choice(len(points), PLANE_SAMPLE, replace=False)), axis=0
        )
    least = params.min_plane_points * len(points) / len(every)
    remaining = np.arange(len(points))
    planes: list[Plane] = []
    for _ in range(3):
        plane = _ransac_plane(np.take(points, remaining, axis=0), up, params, rng)
        if plane is None or len(plane.inliers) < least:
            break
        outline = None if plane.outline is None else remaining[plane.outline]
        planes.append(Plane(plane.normal, plane.offset, remaining[plane.inliers], outline))
        remaining = np.delete(remaining, plane.inliers)
    if not planes:
        raise SegmentationError(
            f"no horizontal support plane with at least {params.min_plane_points} points "
            f"(normal within {np.rad2deg(params.max_tilt):.0f} degrees of up = {params.up})"
        )
    largest = max(len(p.inliers) for p in planes)
    heights = {id(p): float(np.median(np.take(points, p.inliers, axis=0) @ up)) for p in planes}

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
        and _spans(points, p, params.min_table_area)
    ]
    if not sizeable:
        raise SegmentationError(
            f"no horizontal plane spans a table (at least {params.min_table_area} m²)"
        )
    chosen = max(sizeable, key=lambda p: heights[id(p)])
    if every is points:
        return chosen
    inliers = np.flatnonzero(np.abs(every @ chosen.normal + chosen.offset) < params.plane_threshold)
    comb = inliers[:: max(1, len(inliers) // FIT_SAMPLE)]
    normal, offset = _fit_plane(np.take(every, comb, axis=0))
    if normal @ up < 0:
        normal, offset = -normal, -offset
    inliers = np.flatnonzero(np.abs(every @ normal + offset) < params.plane_threshold)
    return Plane(normal, offset, *_largest_patch(every, normal, inliers, params.tolerance))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products of 3-vectors along the last axis (np.cross's numbers, without its
    set-up, which costs more than the products of a few hundred vectors)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _plane_axes(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = helper - (helper @ normal) * normal
    e1 /= np.linalg.norm(e1)
    return e1, _cross(normal, e1)


def _hull_candidates(points: np.ndarray, plane: Plane) -> np.ndarray:
    """The plane's inliers that may be vertices of their hull (its outline's points, when it
    has one; else every inlier) on its axes: shape (k, 2), from (2, k) rows, so the hull's
    passes over each coordinate are contiguous."""
    axes = np.stack(_plane_axes(plane.normal))  # (2, 3)
    rows = plane.inliers if plane.outline is None else plane.outline
    return cast("np.ndarray", (axes @ np.take(points, rows, axis=0).T).T)


def _plane_rectangle(points: np.ndarray, plane: Plane) -> tuple[np.ndarray, np.ndarray, float]:
    """The minimum-area rectangle of the plane's inliers, on its axes."""
    return minimum_area_rectangle(_hull_candidates(points, plane))


def _spans(points: np.ndarray, plane: Plane, area: float) -> bool:
    """Whether the minimum-area rectangle of the plane's inliers (:func:`_plane_rectangle`)
    has at least ``area``, decided where it can be by :func:`extreme_octagon`'s area: the
    octagon lies in the inliers' hull, which lies in the rectangle, so an octagon that large
    settles it, and only a smaller one costs the hull."""
    candidates = _hull_candidates(points, plane)
    if len(candidates) == 0:
        return False
    if polygon_area(extreme_octagon(candidates)) >= area:
        return True
    return bool(np.prod(minimum_area_rectangle(candidates)[1]) >= area)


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
    y = _cross(z, x)
    rotation = np.stack([x, y, z])  # rows: table axes in cloud coordinates
    # The rectangle's centre on the plane, in table axes; the corner is half its size back
    # (the rectangle's sides are the extents of the inliers along x and y).
    middle = rotation @ (centre[0] * e1 + centre[1] * e2 - plane.offset * z)
    corner = np.array([middle[0] - size[0] / 2, middle[1] - size[1] / 2, -plane.offset])
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = -corner
    return transform, np.array(size, dtype=float)


PLANE_SAMPLE = 20_000
"""Points of a larger cloud on which :func:`find_support_plane` looks for candidate planes;
the chosen plane is then refitted to the inliers among every point (at most about
:data:`FIT_SAMPLE` of them)."""

FIT_SAMPLE = 50_000
"""Inliers the chosen plane is refitted to: every ``k``-th of more, in the cloud's order (on
an image, a comb across the whole table). The least-squares normal of 50,000 points with a
Kinect's few millimetres of noise over a table's tens of centimetres is within about 1e-4
radians; more points only cost time."""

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
        points = np.take(points, rng.choice(n, size, replace=False), axis=0)
    remaining = np.arange(len(points))
    found: list[Plane] = []
    for _ in range(4):
        plane = _ransac_plane(
            np.take(points, remaining, axis=0), None, params, rng, sensor, patch=False
        )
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


def rough_up(cloud: PointCloud, grid: bool) -> np.ndarray | None:
    """The frame's rough up, from how the sensor was held: its camera's up (``OPTICAL_UP``,
    a camera being tilted but seldom rolled) turned by the VIEWPOINT's orientation, or as it
    is for an image in its own optical frame; None when the cloud does not tell (points with
    the default orientation, or none, that are not an image seen from the origin)."""
    position = cloud.sensor is not None and any(v != 0 for v in cloud.sensor)
    turn = cloud.sensor_orientation
    # The identity is every file's default orientation, so it says nothing.
    if turn is not None and not np.allclose(np.abs(turn), (1.0, 0.0, 0.0, 0.0)):
        return cast("np.ndarray | None", quaternion_matrix(turn) @ OPTICAL_UP)
    if grid and not position:
        return OPTICAL_UP
    return None
