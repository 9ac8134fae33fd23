"""Per-object spatial features for the feature-based perception system (Section 3).

This module is the one place where feature names are fixed. The *box front end* measures the
features from each object's oriented box, as a stand-in for a sensor when only annotations
are available: the box extents are perturbed by Gaussian sensor noise (default 1 cm standard
deviation) under a seed, and every feature is computed from the noisy box.

Box features (:data:`BOX_FEATURES`):

``extent_major``, ``extent_minor``
    The two footprint extents, sorted (longer first), metres.
``height``
    Box extent along the object's z axis, metres.
``area``
    Footprint area ``major * minor``, square metres.
``volume``
    ``area * height``, cubic metres.
``top_height``
    Height of the box's top above the table top, metres.
"""

from __future__ import annotations

import zlib

import numpy as np

from ..core.geometry import minimum_area_rectangle
from ..core.scene import Scene, table_height
from ..defaults import DEFAULT_NOISE, MAX_NOISE
from ..errors import ParameterError

BOX_FEATURES: tuple[str, ...] = (
    "extent_major",
    "extent_minor",
    "height",
    "area",
    "volume",
    "top_height",
)


MIN_EXTENT = 1e-3
"""Noisy extents are kept at least this large (metres): a sensor never measures a negative size."""


def scene_seed(seed: int, scene: Scene) -> np.random.Generator:
    """A random generator for one scene, fixed by ``seed`` and the scene's id.

    The same scene gets the same noise whichever fold or model it is evaluated in, so models
    compared on the same folds see the same measurements.
    """
    return np.random.default_rng([seed, zlib.crc32(scene.id.encode("utf-8"))])


def box_features(
    scene: Scene,
    noise: float = DEFAULT_NOISE,
    rng: np.random.Generator | int | None = 0,
) -> np.ndarray:
    """Measure :data:`BOX_FEATURES` of every object of a scene from its noisy box.

    Parameters
    ----------
    scene : Scene
    noise : float, default 0.01
        Standard deviation (metres) of the Gaussian noise added to each box extent and to the
        height of each box's bottom; 0 measures the boxes exactly.
    rng : numpy Generator or int or None, default 0
        Source of the noise; an int seeds :func:`scene_seed` so the noise depends on the scene.

    Returns
    -------
    ndarray of shape (k, 6)
        One row per object, columns in :data:`BOX_FEATURES` order.

    Examples
    --------
    >>> from pqsr.core.scene import SceneObject, default_viewpoint
    >>> mug = SceneObject.from_yaw("m", "Mug", [0, 0, 0.05], 0.3, [0.08, 0.1, 0.1])
    >>> box_features(Scene("s", (mug,), default_viewpoint()), noise=0.0).round(4).tolist()
    [[0.1, 0.08, 0.1, 0.008, 0.0008, 0.1]]
    """
    if not (np.isfinite(noise) and 0 <= noise <= MAX_NOISE):
        raise ParameterError("noise", f"must be a standard deviation of 0 to 1 m; got {noise!r}")
    if not isinstance(rng, np.random.Generator):
        rng = scene_seed(0 if rng is None else int(rng), scene)
    k = len(scene)
    extents = np.array(scene.extents, dtype=float)
    bottoms = scene.centres[:, 2] - extents[:, 2] / 2.0
    if noise > 0 and k:
        extents = extents + rng.normal(0.0, noise, size=(k, 3))
        bottoms = bottoms + rng.normal(0.0, noise, size=k)
    extents = np.maximum(extents, MIN_EXTENT)
    return box_feature_rows(extents, bottoms + extents[:, 2] - table_height(scene))


def box_feature_rows(extents: np.ndarray, tops: np.ndarray) -> np.ndarray:
    """:data:`BOX_FEATURES` of boxes of the given extents whose tops are ``tops`` above the table.

    The one place the box features are computed, for the box front end and for segments.

    Parameters
    ----------
    extents : ndarray of shape (k, 3)
        ``(w, h, d)`` of each box, in any footprint order.
    tops : ndarray of shape (k,)

    Returns
    -------
    ndarray of shape (k, 6)

    Examples
    --------
    >>> box_feature_rows(np.array([[0.1, 0.2, 0.5]]), np.array([0.5])).round(4).tolist()
    [[0.2, 0.1, 0.5, 0.02, 0.01, 0.5]]
    """
    extents = np.asarray(extents, dtype=float)
    footprint = np.sort(extents[:, :2], axis=1)[:, ::-1]
    area = footprint[:, 0] * footprint[:, 1]
    return np.column_stack(
        [footprint[:, 0], footprint[:, 1], extents[:, 2], area, area * extents[:, 2], tops]
    )


CLOUD_FEATURES: tuple[str, ...] = (
    *BOX_FEATURES,
    "point_count",
    "linearity",
    "planarity",
    "colour_r",
    "colour_g",
    "colour_b",
)
"""Features of a segmented cloud cluster: the box features measured from its upright box, then
the number of points, linearity ``(l1 - l2) / l1`` and planarity ``(l2 - l3) / l1`` from the
eigenvalues ``l1 >= l2 >= l3`` of its points' covariance, and its mean colour in [0, 1]."""

RESTING = 0.03
"""A cluster whose lowest points are within this height (m) of the table rests on it: its box
starts at the table top (the sensor cannot see the part where it touches)."""


def percentiles(values: np.ndarray, q: tuple[float, float]) -> tuple[float, float]:
    """``np.percentile(values, q)`` (its default, linear interpolation), the same numbers
    from one partition of the values, without the general function's set-up, which costs
    more than the partition on a small segment.

    Parameters
    ----------
    values : ndarray of shape (n,)
        Finite, n >= 1.
    q : pair of float
        Percentiles in [0, 100].

    Returns
    -------
    pair of float

    Examples
    --------
    >>> percentiles(np.array([3.0, 1.0, 2.0, 10.0]), (50.0, 100.0))
    (2.5, 10.0)
    """
    n = len(values)
    virtual = (n - 1) * np.true_divide(q, 100)  # as numpy's "linear" method computes it
    previous = np.floor(virtual)
    following = previous + 1
    previous[virtual >= n - 1], following[virtual >= n - 1] = -1, -1
    lower, upper = previous.astype(np.intp), following.astype(np.intp)
    ordered = np.partition(values, np.unique(np.concatenate([lower % n, upper % n])))
    a, b = ordered[lower], ordered[upper]
    gamma = virtual - lower
    difference = b - a
    result = a + difference * gamma  # numpy's _lerp: from the nearer end
    result = np.where(gamma >= 0.5, b - difference * (1 - gamma), result)
    return float(result[0]), float(result[1])


def segment_box(points_table: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """The upright oriented box of a cluster, in the table frame.

    The footprint takes its orientation from the minimum-area rectangle of the points' (x, y)
    and its extents from the 0.5th to 99.5th percentiles of the points along the rectangle's
    axes (sensor noise would otherwise widen it by about three standard deviations a side);
    the box spans from the table top (or the cluster's 2nd-percentile height, if it does not
    rest on the table) to its 98th-percentile height, so a few stray points do not make it
    taller.

    Parameters
    ----------
    points_table : ndarray of shape (n, 3)

    Returns
    -------
    centre : ndarray of shape (3,)
    yaw : float
        Direction of the box's x axis (its longer footprint side).
    extents : ndarray of shape (3,)
        ``(w, h, d)`` with ``w >= h``.
    """
    _, _, yaw = minimum_area_rectangle(points_table[:, :2])
    axes = np.array([[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]])
    along = axes @ points_table[:, :2].T  # (2, n): each coordinate a contiguous row
    (low_u, high_u), (low_v, high_v) = (
        percentiles(along[0], (0.5, 99.5)),
        percentiles(along[1], (0.5, 99.5)),
    )
    low, high = np.array([low_u, low_v]), np.array([high_u, high_v])
    size = high - low
    centre_xy = ((low + high) / 2.0) @ axes
    bottom, top = percentiles(np.ascontiguousarray(points_table[:, 2]), (2.0, 98.0))
    bottom = 0.0 if bottom < RESTING else float(bottom)
    top = max(float(top), bottom + MIN_EXTENT)
    size = np.maximum(size, MIN_EXTENT)
    if size[1] > size[0]:  # the percentile extents can order the sides otherwise than the hull
        size = size[::-1]
        yaw = float(np.arctan2(np.cos(yaw), -np.sin(yaw)))  # yaw + 90 degrees, in (-pi, pi]
    centre = np.array([centre_xy[0], centre_xy[1], (bottom + top) / 2.0])
    return centre, yaw, np.array([size[0], size[1], top - bottom])


def cloud_features(
    points_table: np.ndarray, colours: np.ndarray | None, extents: np.ndarray, top: float
) -> np.ndarray:
    """:data:`CLOUD_FEATURES` of one cluster.

    Parameters
    ----------
    points_table : ndarray of shape (n, 3)
    colours : ndarray of shape (n, 3) or None
        Without colour the colour features are 0.5.
    extents : ndarray of shape (3,)
        Its box (:func:`segment_box`), ``w >= h``.
    top : float
        Height of the box top above the table.

    Returns
    -------
    ndarray of shape (12,)
    """
    if len(points_table) > 3:
        eigen = np.maximum(np.sort(np.linalg.eigvalsh(np.cov(points_table.T)))[::-1], 0.0)
    else:
        eigen = np.array([1.0, 0.0, 0.0])
    first = max(float(eigen[0]), 1e-12)
    if colours is not None and len(colours):
        # the exact sums (whole numbers), so the mean's same bits, a product faster than
        # a mean down the columns of an (n, 3) array of bytes
        colour = (np.ones(len(colours)) @ colours) / len(colours) / 255.0
    else:
        colour = np.full(3, 0.5)
    box = box_feature_rows(np.asarray(extents, dtype=float)[None], np.array([top]))[0]
    return np.array(
        [
            *box,
            float(len(points_table)),
            (eigen[0] - eigen[1]) / first,
            (eigen[1] - eigen[2]) / first,
            *colour,
        ]
    )
