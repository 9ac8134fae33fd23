"""Plane geometry of boxes on a table: rotations about z, footprints, minimum-area rectangles.

The one place where a box's footprint corners are computed; scenes, the simulator, the table
estimate and the pictures all take them from here.
"""

from __future__ import annotations

from typing import cast

import numpy as np

_UNIT_SQUARE = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]]) / 2.0
"""Corners of the unit square around the origin, counter-clockwise."""


def yaw_rotation(yaw: float) -> np.ndarray:
    """Rotation about the world z axis.

    Parameters
    ----------
    yaw : float
        Angle in radians, counter-clockwise seen from above.

    Returns
    -------
    ndarray of shape (3, 3)
        ``R_world_object`` for an object turned by ``yaw``.

    Examples
    --------
    >>> (yaw_rotation(np.pi / 2) @ [1.0, 0.0, 0.0]).round(6).tolist()  # x turns into y
    [0.0, 1.0, 0.0]
    """
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def footprint_corners(
    centres: np.ndarray, rotations: np.ndarray, extents: np.ndarray
) -> np.ndarray:
    """The four corners of each box's footprint, seen from above, counter-clockwise.

    Parameters
    ----------
    centres : ndarray of shape (k, 2) or (k, 3)
        Box centres (only x and y are used).
    rotations : ndarray of shape (k, 3, 3) or (k, 2, 2)
        ``R_world_object`` of each box (its top-left 2 x 2 block is used).
    extents : ndarray of shape (k, 2) or (k, 3)
        Box sizes along the box's own axes (only the first two are used).

    Returns
    -------
    ndarray of shape (k, 4, 2)

    Examples
    --------
    >>> footprint_corners(np.zeros((1, 2)), np.eye(3)[None], np.array([[2.0, 1.0]]))[0].tolist()
    [[1.0, 0.5], [-1.0, 0.5], [-1.0, -0.5], [1.0, -0.5]]
    """
    centres = np.asarray(centres, dtype=float)[:, None, :2]
    rotations = np.asarray(rotations, dtype=float)[:, :2, :2]
    local = _UNIT_SQUARE[None] * np.asarray(extents, dtype=float)[:, None, :2]  # (k, 4, 2)
    return cast("np.ndarray", centres + local @ rotations.transpose(0, 2, 1))


def extreme_octagon(points_2d: np.ndarray) -> np.ndarray:
    """The convex polygon of the extreme points along x, y and the two diagonals: its
    vertices counter-clockwise, repeats removed (1 to 8 of them). It lies inside the points'
    convex hull, each vertex being a point.

    Parameters
    ----------
    points_2d : ndarray of shape (n, 2), n >= 1

    Returns
    -------
    ndarray of shape (k, 2)

    Examples
    --------
    >>> extreme_octagon(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0], [1.0, 0.5]]))
    array([[0., 0.],
           [2., 0.],
           [2., 1.],
           [0., 1.]])
    """
    x, y = np.ascontiguousarray(points_2d.T)  # strided columns make every pass slower
    extremes = [
        np.argmin(x),
        np.argmin(x + y),
        np.argmin(y),
        np.argmax(x - y),
        np.argmax(x),
        np.argmax(x + y),
        np.argmax(y),
        np.argmin(x - y),
    ]
    polygon = points_2d[extremes]  # counter-clockwise, possibly with repeats
    distinct = np.linalg.norm(np.roll(polygon, -1, axis=0) - polygon, axis=1) > 0
    return polygon[distinct] if distinct.any() else polygon[:1]  # one point: all eight


def polygon_area(polygon: np.ndarray) -> float:
    """Area of a simple polygon (the shoelace formula), vertices in order: shape (k, 2).

    Examples
    --------
    >>> polygon_area(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]]))
    2.0
    """
    x, y = polygon[:, 0], polygon[:, 1]
    return float(abs(x @ np.roll(y, -1) - y @ np.roll(x, -1)) / 2)


def _outside_octagon(points_2d: np.ndarray) -> np.ndarray:
    """The points that may be vertices of the convex hull: those not strictly inside
    :func:`extreme_octagon` (the Akl-Toussaint heuristic; exact, and it leaves a few hundred
    of a plane's 10^5 points)."""
    if len(points_2d) < 64:
        return points_2d
    polygon = extreme_octagon(points_2d)
    if len(polygon) < 3:
        return points_2d
    x, y = np.ascontiguousarray(points_2d.T)
    edges = np.roll(polygon, -1, axis=0) - polygon
    inside = np.ones(len(points_2d), dtype=bool)
    for corner, edge in zip(polygon, edges, strict=True):
        inside &= edge[0] * (y - corner[1]) - edge[1] * (x - corner[0]) > 0
    return points_2d[~inside]


def minimum_area_rectangle(points_2d: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Smallest-area rectangle holding 2-D points (rotating calipers on the convex hull).

    Parameters
    ----------
    points_2d : ndarray of shape (n, 2)

    Returns
    -------
    centre : ndarray of shape (2,)
    size : ndarray of shape (2,)
        Extents along the rectangle's first and second axes; the first is the longer.
    angle : float
        Direction of the first axis, radians in (-pi, pi].
    """
    from scipy.spatial import ConvexHull, QhullError

    points_2d = _outside_octagon(np.asarray(points_2d, dtype=float))
    try:
        hull = points_2d[ConvexHull(points_2d).vertices]
    except (QhullError, ValueError):
        hull = points_2d  # collinear or too few points: every point is on the "hull"
    edges = np.diff(np.vstack([hull, hull[:1]]), axis=0)
    angles = np.unique(np.mod(np.arctan2(edges[:, 1], edges[:, 0]), np.pi / 2))
    if len(angles) == 0:
        angles = np.zeros(1)
    c, s = np.cos(angles), np.sin(angles)
    u = hull @ np.stack([c, s])  # (h, a): coordinates along each candidate axis
    v = hull @ np.stack([-s, c])
    widths = u.max(axis=0) - u.min(axis=0)
    heights = v.max(axis=0) - v.min(axis=0)
    best = int(np.argmin(widths * heights))
    axis_u, axis_v = np.array([c[best], s[best]]), np.array([-s[best], c[best]])
    centre_uv = np.array(
        [(u[:, best].max() + u[:, best].min()) / 2, (v[:, best].max() + v[:, best].min()) / 2]
    )
    centre = centre_uv[0] * axis_u + centre_uv[1] * axis_v
    size = np.array([widths[best], heights[best]])
    angle = float(np.arctan2(axis_u[1], axis_u[0]))
    if size[1] > size[0]:
        size, angle = size[::-1], angle + np.pi / 2
    return centre, size, float(np.arctan2(np.sin(angle), np.cos(angle)))


def matrix_quaternion(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """The unit quaternion ``(w, x, y, z)`` of a rotation matrix, :func:`quaternion_matrix`'s
    inverse (Shepperd's method: accurate at every angle, a half-turn too).

    Examples
    --------
    >>> np.round(matrix_quaternion(quaternion_matrix((0.5, 0.5, 0.5, 0.5))), 6) + 0.0
    array([0.5, 0.5, 0.5, 0.5])
    """
    m = np.asarray(rotation, dtype=float)
    trace = float(np.trace(m))
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        return (
            0.25 * s,
            float((m[2, 1] - m[1, 2]) / s),
            float((m[0, 2] - m[2, 0]) / s),
            float((m[1, 0] - m[0, 1]) / s),
        )
    i = int(np.argmax(np.diag(m)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
    q = np.zeros(3)
    q[i] = 0.25 * s
    q[j] = (m[j, i] + m[i, j]) / s
    q[k] = (m[k, i] + m[i, k]) / s
    return float((m[k, j] - m[j, k]) / s), float(q[0]), float(q[1]), float(q[2])


def quaternion_matrix(quaternion: tuple[float, float, float, float] | np.ndarray) -> np.ndarray:
    """The rotation matrix of a unit quaternion ``(w, x, y, z)``: shape (3, 3).

    Examples
    --------
    >>> np.round(quaternion_matrix((np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4))), 6) + 0.0
    array([[ 0., -1.,  0.],
           [ 1.,  0.,  0.],
           [ 0.,  0.,  1.]])
    """
    w, x, y, z = np.asarray(quaternion, dtype=float) / np.linalg.norm(quaternion)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
