"""Section 3, first step: the support plane, the table frame, and the objects above it.

Steps (:func:`segment_cloud`), with documented defaults:

0. Up (:func:`estimate_up`, when ``up`` is None, the default): the dominant plane orientation
   of the cloud, facing the sensor, at any camera tilt; the nearest to the frame's rough up
   (:func:`rough_up`) among the well-supported ones; the side the objects stand on when the
   sensor is not known. A given ``up`` is a hint: planes within ``max_tilt`` of it count.
1. Support plane (:func:`find_support_plane`): seeded RANSAC (hypotheses scored, preemptively,
   on ``ransac_sample`` points of a ``PLANE_SAMPLE``-point sample) for planes whose normal is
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
3. The sensor's noise: every threshold below that the depth noise sets is in standard
   deviations of a Kinect's noise model at each point's range
   (:func:`pqsr.segmentation.surfaces.expected_depth_noise`) times ``noise_scale``. None
   (the default) measures the scale on the table top, whose points lie at height 0 but for
   the noise (:func:`table_noise_scale`; an image's band and the points over its table are
   found in one pass, :func:`table_rows`): a Kinect V2 is quieter than the model, and its
   thin objects then stand out of the table's noise; a Kinect v1 is about as noisy as the
   model (the scale is kept at most 1; docs/results.md has what each measures).
4. Objects: the points over the table (its rectangle grown by ``margin``, 5 cm), from
   ``min_height`` (None: three standard deviations of the depth noise at each point's range,
   at least ``MIN_HEIGHT``; 1 cm when the sensor is not known) to ``max_height`` (1.2 m)
   above it (:func:`over_table`).

   * An organised cloud (an image) is parted on its pixel grid (:func:`grid_objects`,
     :mod:`pqsr.segmentation.surfaces`): at inward folds (``concave_angle``, 40 degrees, the normals
     ``fold_step`` pixels to either side, from windows of ``normal_radius``), steps of the
     surface that do not turn (higher than ``step_noise``, 3.5, standard deviations of the
     depth noise, the normals within ``step_angle``, 40 degrees) and rims (``sharp_angle``,
     120 degrees) into parts; parts meeting at a rim are one object, and a part of less
     than ``attach_fraction`` (25 %) of a neighbour, of a colour within ``attach_colour``
     (RGB distance 40) of it, is attached to it, and so on between the objects so made (a
     monitor's base, attached to its neck's monitor whatever its shade, since it borders no
     larger part).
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
from typing import Any, cast

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..io.clouds import PointCloud
from .compiled_table import TABLE_ROWS
from .plane import (
    MIN_HEIGHT,
    UNSEEN_MIN_HEIGHT,
    Plane,
    SegmentationError,
    SegmentationParams,
    estimate_up,
    find_support_plane,
    rough_up,
    table_frame,
)
from .surfaces import depth_noise_scale, expected_depth_noise, grid_segments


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
        image-grid segmentation, :mod:`pqsr.segmentation.surfaces`; a handle, a bowl's inside), each
        in one segment; the segments themselves when the cloud was clustered.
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
        return cast("np.ndarray", points @ self.T_table_cloud[:3, :3].T + self.T_table_cloud[:3, 3])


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
        (:func:`pqsr.segmentation.surfaces.expected_depth_noise` times
        ``params.noise_scale``, None as 1), at least ``MIN_HEIGHT``; without distances,
        ``UNSEEN_MIN_HEIGHT``.

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    if params.min_height is not None:
        least: np.ndarray | float = params.min_height
    elif distance is None:
        least = UNSEEN_MIN_HEIGHT
    else:
        least = _least_height(distance, params)
    x, y, z = points_table.T
    return _over(x, y, z, table_size, params, least)


def _over(
    x: np.ndarray,
    y: np.ndarray,
    z: np.ndarray,
    table_size: np.ndarray,
    params: SegmentationParams,
    least: np.ndarray | float,
) -> np.ndarray:
    """Table-frame points over the rectangle grown by ``margin``, higher than ``least`` and
    lower than ``max_height``: the tests of :func:`over_table` and :func:`table_rows`."""
    margin = params.margin
    over = (z > least) & (z < params.max_height) & (x > -margin) & (x < table_size[0] + margin)
    over &= (y > -margin) & (y < table_size[1] + margin)
    return cast("np.ndarray", over)


def _least_height(distance: np.ndarray, params: SegmentationParams) -> np.ndarray:
    """The least height over the table of an object's point at each ``distance`` from the
    sensor (``min_height`` None, see :func:`over_table`): shape of ``distance``."""
    noise = expected_depth_noise(distance)
    return cast("np.ndarray", np.maximum(MIN_HEIGHT, 3.0 * noise_scale(params) * noise))


def _distances(rows: np.ndarray, sensor: np.ndarray) -> np.ndarray:
    """The distances from ``sensor`` of points given as three coordinate rows (3, m): shape
    (m,)."""
    x, y, z = rows - sensor[:, None] if sensor.any() else rows  # a camera frame's: 0
    return cast("np.ndarray", np.sqrt(x * x + y * y + z * z))


def table_rows(
    table: np.ndarray, table_size: np.ndarray, params: SegmentationParams
) -> tuple[np.ndarray, np.ndarray]:
    """The rows of the points within :data:`TABLE_BAND` of the table's top over its
    rectangle (those :func:`table_noise_scale` measures), and of those that may be over it
    (:func:`over_table`'s tests with the least height's floor: ``min_height``, or
    ``MIN_HEIGHT`` when it grows with the noise), in one compiled pass where it pays
    (:mod:`pqsr.segmentation.compiled_table`).

    Parameters
    ----------
    table : ndarray of shape (3, n)
        The points in the table frame, one coordinate a contiguous row.
    table_size : ndarray of shape (2,)
    params : SegmentationParams

    Returns
    -------
    band, over : ndarray of int64, shape (k,) and (m,)
        Increasing rows.
    """
    floor = MIN_HEIGHT if params.min_height is None else float(params.min_height)
    size_x, size_y = float(table_size[0]), float(table_size[1])
    n = table.shape[1]
    compiled = TABLE_ROWS.chosen_for(n)
    if compiled is not None:
        band_rows, over_rows = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
        counts = np.zeros(2, dtype=np.int64)
        compiled(
            np.ascontiguousarray(table),
            size_x,
            size_y,
            TABLE_BAND,
            floor,
            float(params.max_height),
            float(params.margin),
            band_rows,
            over_rows,
            counts,
        )
        return band_rows[: counts[0]], over_rows[: counts[1]]
    x, y, z = table
    band, over = _in_band(x, y, z, table_size), _over(x, y, z, table_size, params, floor)
    return np.flatnonzero(band), np.flatnonzero(over)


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
    graph: Any, colour: np.ndarray, weight: np.ndarray, params: SegmentationParams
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
    # Coordinates as three contiguous rows: the products and the tests below are then passes
    # over contiguous vectors, several times quicker than down the columns of an (n, 3) array;
    # points_table is their transpose (a view, each column contiguous).
    rows = np.ascontiguousarray(cloud.points.T)
    table = transform[:3, :3] @ rows
    table += transform[:3, 3:]
    if grid:  # an image: its sensor is known, and distances are taken only where needed
        band, over = table_rows(table, size, params)
        if params.noise_scale is None:  # recorded, as up is
            comb = _noise_comb(band)
            scale = depth_noise_scale(
                table[2][comb], _distances(np.take(rows, comb, axis=1), sensor)
            )
            params = replace(params, noise_scale=scale)
        if params.min_height is None:  # the least height grows with the noise, so the range
            least = _least_height(_distances(np.take(rows, over, axis=1), sensor), params)
            over = over[table[2][over] > least]
        labels, parts = grid_objects(cloud, over, params, sensor)
        return Segmentation(labels, plane, transform, size, int(labels.max() + 1), params, parts)
    points_table = table.T
    distance = _distances(rows, sensor) if known else None
    if params.noise_scale is None and distance is not None:
        params = replace(params, noise_scale=table_noise_scale(points_table, size, distance))
    labels = cluster_objects(points_table, size, params, cloud.colours, distance)
    parts = labels
    return Segmentation(labels, plane, transform, size, int(labels.max() + 1), params, parts)


def noise_scale(params: SegmentationParams) -> float:
    """The sensor's depth noise over the Kinect model's that ``params`` hold
    (:func:`table_noise_scale` measures it); 1, the model itself, when they hold none."""
    return 1.0 if params.noise_scale is None else float(params.noise_scale)


TABLE_BAND = 0.02
"""Half the thickness of the slab around the table top whose points measure the sensor's
noise (:func:`table_noise_scale`), metres: nearly six deviations of a Kinect's noise at 1.5 m,
so the table's points are all in it, and a thin slab of the objects' feet."""


NOISE_SAMPLE = 50_000
"""Points of the band on which :func:`table_noise_scale` measures the noise: every ``k``-th
of a larger band, in the cloud's order (on an image, a comb across the whole table), as many
as fix the robust spread to about half a percent (its standard error is about ``1.17 /
sqrt(n)`` of it for normal noise): two medians of a Kinect table's 10^5 points and more
are a cost the measure does not need."""


def table_noise_scale(
    points_table: np.ndarray, table_size: np.ndarray, distance: np.ndarray
) -> float:
    """This sensor's depth noise over the Kinect model's, measured on the table's top
    (:func:`pqsr.segmentation.surfaces.depth_noise_scale` of the points within
    :data:`TABLE_BAND` of it, over its rectangle; at most about :data:`NOISE_SAMPLE` of
    them).

    Parameters
    ----------
    points_table : ndarray of shape (n, 3)
        Points in the table frame.
    table_size : ndarray of shape (2,)
    distance : ndarray of shape (n,)
        Each point's distance from the sensor, metres.

    Returns
    -------
    float
    """
    x, y, z = points_table.T
    rows = _noise_comb(np.flatnonzero(_in_band(x, y, z, table_size)))
    return depth_noise_scale(z[rows], distance[rows])


def _in_band(x: np.ndarray, y: np.ndarray, z: np.ndarray, table_size: np.ndarray) -> np.ndarray:
    """Table-frame points within :data:`TABLE_BAND` of the top, over its rectangle."""
    band = (np.abs(z) < TABLE_BAND) & (x > 0) & (x < table_size[0])
    band &= (y > 0) & (y < table_size[1])
    return cast("np.ndarray", band)


def _noise_comb(rows: np.ndarray) -> np.ndarray:
    """Every ``k``-th of the band's rows, at most about :data:`NOISE_SAMPLE` of them."""
    return rows[:: max(1, len(rows) // NOISE_SAMPLE)]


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
    cloud: PointCloud, inside: np.ndarray, params: SegmentationParams, sensor: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Objects and their parts over the table of an organised cloud, found on its image
    grid (:func:`pqsr.segmentation.surfaces.grid_segments`).

    Parameters
    ----------
    cloud : PointCloud
    inside : ndarray of int, shape (m,)
        The rows of ``cloud.points`` over the table (:func:`over_table`'s), increasing.
    params : SegmentationParams
    sensor : ndarray of shape (3,)

    Returns
    -------
    objects, parts : ndarray of int, shape (n,)
        Object and part of each cloud point (rows of ``cloud.points``), each ``0 .. m - 1``
        by size (largest first), -1 for the plane, noise and segments under ``min_points``.
    """
    objects = np.full(len(cloud), -1, dtype=np.int64)
    parts = objects.copy()
    if len(inside) == 0:
        return objects, parts
    # Only the crop of the image around the points over the table, as grid_segments would
    # crop it (the mask's bounding box and the windows' reach), is made: the rest of the
    # image is never looked at.
    rows, columns = np.divmod(cloud.indices[inside], cloud.width)
    pad = params.normal_radius + params.fold_step + 1
    r0, c0 = max(int(rows.min()) - pad, 0), max(int(columns.min()) - pad, 0)
    r1 = min(int(rows.max()) + pad + 1, cloud.height)
    c1 = min(int(columns.max()) + pad + 1, cloud.width)
    rows, columns = rows - r0, columns - c0
    pixel = rows * (c1 - c0) + columns  # flat positions in the crop: quick to index by
    mask = np.zeros((r1 - r0, c1 - c0), dtype=bool)
    mask.reshape(-1)[pixel] = True
    # Rows scattered one coordinate at a time, and colours as 3-byte items: assigning rows of
    # an (n, 3) array by fancy index is several times slower.
    image = np.full((r1 - r0, c1 - c0, 3), np.nan)
    chosen, entries = np.take(cloud.points, inside, axis=0), image.reshape(-1)
    for c in range(3):
        entries[3 * pixel + c] = chosen[:, c]
    colours = None
    if cloud.colours is not None:
        colours = np.zeros((r1 - r0, c1 - c0, 3), dtype=np.uint8)
        rgb = np.dtype((np.void, 3))
        triples = np.ascontiguousarray(np.take(cloud.colours, inside, axis=0)).view(rgb)
        colours.view(rgb).reshape(-1)[pixel] = triples.reshape(-1)
    crop_parts, crop_objects = grid_segments(
        image,
        mask,
        sensor,
        radius=params.normal_radius,
        step=params.fold_step,
        concave_angle=params.concave_angle,
        sharp_angle=params.sharp_angle,
        min_patch=params.min_patch,
        attach_fraction=params.attach_fraction,
        colours=colours,
        colour_tolerance=params.attach_colour,
        step_noise=params.step_noise,
        step_angle=params.step_angle,
        noise_scale=noise_scale(params),
    )
    # Numbered by size among the points over the table alone: the others are -1 anyway.
    objects[inside] = _by_size(crop_objects.reshape(-1)[pixel], params.min_points)
    parts[inside] = _by_size(crop_parts.reshape(-1)[pixel], params.min_points)
    return objects, parts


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
