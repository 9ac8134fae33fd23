"""Generated clouds with known geometry: a table top, a floor below, a wall, and boxes on it."""

from __future__ import annotations

import numpy as np

from pqsr.io.clouds import PointCloud

TABLE_HEIGHT = 0.75
TABLE_SIZE = (1.2, 0.8)
# (centre x, centre y, yaw, (w, h, d), colour): boxes standing on the table, table frame.
BOXES = (
    (0.35, 0.30, 0.3, (0.30, 0.14, 0.05), (200, 40, 40)),
    (0.80, 0.55, -0.5, (0.10, 0.08, 0.12), (40, 200, 40)),
    (0.90, 0.20, 1.2, (0.20, 0.12, 0.08), (40, 40, 200)),
)


def _grid(a: float, b: float, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    u, v = np.meshgrid(np.arange(0, a, spacing), np.arange(0, b, spacing))
    return u.ravel(), v.ravel()


def box_surface(centre_xy, yaw, size, spacing: float, base: float) -> np.ndarray:
    """Points on the top and the four sides of an upright box standing at height ``base``."""
    w, h, d = size
    faces = []
    u, v = _grid(w, h, spacing)
    faces.append(np.column_stack([u - w / 2, v - h / 2, np.full(u.size, d)]))
    for length, fixed_axis, sign in ((w, 1, 1), (w, 1, -1), (h, 0, 1), (h, 0, -1)):
        u, z = _grid(length, d, spacing)
        along = u - length / 2
        side = np.zeros((u.size, 3))
        side[:, 1 - fixed_axis] = along
        side[:, fixed_axis] = sign * (h if fixed_axis == 1 else w) / 2
        side[:, 2] = z
        faces.append(side)
    local = np.concatenate(faces)
    c, s = np.cos(yaw), np.sin(yaw)
    rotation = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    return local @ rotation.T + [centre_xy[0], centre_xy[1], base]


def desk_cloud(seed: int = 0, spacing: float = 0.005, noise: float = 0.002, nan_fraction=0.05):
    """A desk in a room, in a frame with z up: returns (cloud, truth labels per file point).

    Truth label -1 is background (table, floor, wall), i for ``BOXES[i]``.
    """
    rng = np.random.default_rng(seed)
    parts, labels, colours = [], [], []
    u, v = _grid(*TABLE_SIZE, spacing)
    parts.append(np.column_stack([u, v, np.full(u.size, TABLE_HEIGHT)]))
    labels.append(np.full(u.size, -1))
    colours.append(np.tile([150, 120, 90], (u.size, 1)))
    u, v = _grid(3.0, 2.5, spacing * 3)  # a floor, larger than the table but lower
    floor = np.column_stack([u - 0.9, v - 0.8, np.zeros(u.size)])
    keep = ~(
        (floor[:, 0] > -0.05) & (floor[:, 0] < 1.25) & (floor[:, 1] > -0.05) & (floor[:, 1] < 0.85)
    )
    parts.append(floor[keep])
    labels.append(np.full(keep.sum(), -1))
    colours.append(np.tile([90, 90, 90], (keep.sum(), 1)))
    u, z = _grid(3.0, 2.0, spacing * 2)  # a wall behind the desk
    parts.append(np.column_stack([u - 0.9, np.full(u.size, 1.1), z]))
    labels.append(np.full(u.size, -1))
    colours.append(np.tile([230, 230, 230], (u.size, 1)))
    for i, (x, y, yaw, size, colour) in enumerate(BOXES):
        surface = box_surface((x, y), yaw, size, spacing, TABLE_HEIGHT)
        parts.append(surface)
        labels.append(np.full(len(surface), i))
        colours.append(np.tile(colour, (len(surface), 1)))
    points = np.concatenate(parts)
    points += rng.normal(0, noise, points.shape)
    truth = np.concatenate(labels)
    rgb = np.concatenate(colours).astype(np.uint8)
    order = rng.permutation(len(points))
    points, truth, rgb = points[order], truth[order], rgb[order]
    points[rng.random(len(points)) < nan_fraction] = np.nan
    return PointCloud.from_points(points, rgb), truth
