"""Where an object stands: on its table, and among the objects around it (metric features).

The qualitative relations (:mod:`pqsr.relations.qualitative`) say *whether* a thing is left of or
near another; these features say *where*, in metres, for a learner that can cut them anywhere
(:mod:`pqsr.context.trees`). All are judged in the viewer's horizontal frame (x forward, y left;
:class:`pqsr.core.scene.Viewpoint`), so they do not depend on how a desk's world frame was chosen:
a user's desk is seen from the user's side, and "at the back" means far from the viewer.

:func:`table_placement` (k, 6), per object:

``front``, ``back``
    Distance of its centre from the table's near and far edge along the viewing direction.
``side``
    How far its centre is left of the table's centre line, across the view (negative: to
    the right). Signed: which hand a thing is on is part of where it stands (a mouse right of
    the keyboard); a left-handed desk is learned as it is.
``edge``
    Distance from the nearest edge of the table's footprint (negative outside it).
``alignment``
    ``|sin 2 (yaw - table yaw)|``: 0 for a box square to the table's edges, 1 at 45°.
``elevation``
    Height of its bottom above the table top (0 on the table, more on a stack).

The table is the scene's first object labelled ``Table`` (the segmentation's plane, or the
annotated table); without one, the rectangle spanned by the objects' centres stands in for it.

:func:`neighbour_masses` (k, 4 C): how much of each class stands around an object, each
neighbour weighted by its distribution: the Gaussian-kernel sums ``sum_s K(d_ts) P[s, c]`` at
:data:`NEAR_SCALES` (10 and 30 cm), and the kernel-weighted mean offset of class ``c`` from
the object (forward and left, at 20 cm), which says *which side* its neighbours are on.
"""

from __future__ import annotations

from typing import cast

import numpy as np

from ..core.scene import TABLE_CLASS, Scene, table_height
from .qualitative import BLOCK_ELEMENTS

PLACEMENT_NAMES: tuple[str, ...] = ("front", "back", "side", "edge", "alignment", "elevation")

NEAR_SCALES: tuple[float, ...] = (0.1, 0.3)
"""Standard deviations (m) of the kernels of the class masses around an object."""

OFFSET_SCALE = 0.2
"""Standard deviation (m) of the kernel weighing neighbours' offsets."""

OFFSET_PRIOR = 1e-3
"""Kernel mass added to the mean offset's denominator: with nothing of a class near, its mean
offset tends to 0 rather than to a far neighbour's."""


def table_placement(scene: Scene) -> np.ndarray:
    """Each object's place on its table (:data:`PLACEMENT_NAMES`): ndarray of shape (k, 6).

    Examples
    --------
    >>> from pqsr.core.scene import SceneObject, default_viewpoint, plane_patch
    >>> table = plane_patch("t", [0.0, 0.0], [1.6, 0.8])
    >>> mug = SceneObject.from_yaw("m", "Mug", [0.5, 0.3, 0.05], 0.0, [0.08, 0.08, 0.1])
    >>> scene = Scene("s", (table, mug), default_viewpoint(table))
    >>> table_placement(scene)[1].round(2).tolist()  # 0.7 m behind the near edge, 0.5 m right
    [0.7, 0.1, -0.5, 0.1, 0.0, 0.0]
    """
    k = len(scene)
    if k == 0:
        return np.zeros((0, len(PLACEMENT_NAMES)))
    rotation = scene.viewpoint.rotation
    centres = scene.centres
    table = next((o for o in scene.objects if o.label == TABLE_CLASS), None)
    if table is not None:
        corners = table.footprint[:, :2]
        centre = table.centre
        top = table_height(scene)
        table_yaw = table.yaw
    else:
        low, high = centres[:, :2].min(axis=0), centres[:, :2].max(axis=0)
        corners = np.array(
            [[low[0], low[1]], [high[0], low[1]], [high[0], high[1]], [low[0], high[1]]]
        )
        centre = np.array([*(low + high) / 2, 0.0])
        top, table_yaw = float((centres[:, 2] - scene.extents[:, 2] / 2).min()), 0.0
    plane = rotation[:2, :2]  # world xy -> viewer (forward, left)
    seen = (corners - centre[:2]) @ plane.T
    at = (centres[:, :2] - centre[:2]) @ plane.T
    front = at[:, 0] - seen[:, 0].min()
    back = seen[:, 0].max() - at[:, 0]
    side = at[:, 1]
    edge = _distance_inside(centres[:, :2], corners)
    yaws = np.array([o.yaw for o in scene.objects])
    alignment = np.abs(np.sin(2.0 * (yaws - table_yaw)))
    elevation = centres[:, 2] - scene.extents[:, 2] / 2 - top
    return np.column_stack([front, back, side, edge, alignment, elevation])


def _distance_inside(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Signed distance of points (n, 2) from the edges of a convex polygon (m, 2), counter-
    clockwise or clockwise: positive inside, negative outside (to the nearest edge's line)."""
    edges = np.roll(polygon, -1, axis=0) - polygon
    lengths = np.linalg.norm(edges, axis=1)
    keep = lengths > 1e-12
    if not keep.any():
        return cast("np.ndarray", -np.linalg.norm(points - polygon[0], axis=1))
    edges, starts, lengths = edges[keep], polygon[keep], lengths[keep]
    normals = np.column_stack([-edges[:, 1], edges[:, 0]]) / lengths[:, None]
    area = np.sum(
        polygon[:, 0] * np.roll(polygon[:, 1], -1) - np.roll(polygon[:, 0], -1) * polygon[:, 1]
    )
    if area < 0:  # clockwise: the left normals point out
        normals = -normals
    distances = np.einsum("nmd,md->nm", points[:, None, :] - starts[None, :, :], normals)
    return cast("np.ndarray", distances.min(axis=1))


def neighbour_masses(scene: Scene, probabilities: np.ndarray) -> np.ndarray:
    """Kernel-weighted class masses and mean offsets around each object.

    Parameters
    ----------
    scene : Scene of k objects
    probabilities : ndarray of shape (k, C)
        Each object's distribution (rows summing to 1).

    Returns
    -------
    ndarray of shape (k, 4 C)
        ``[mass at 10 cm, mass at 30 cm, mean forward offset, mean left offset]``, each C
        columns; an object is not its own neighbour.

    Examples
    --------
    >>> from pqsr.core.scene import SceneObject, default_viewpoint
    >>> a = SceneObject.from_yaw("a", None, [0.0, 0.0, 0.0], 0.0, [0.1, 0.1, 0.1])
    >>> b = SceneObject.from_yaw("b", None, [0.0, 0.1, 0.0], 0.0, [0.1, 0.1, 0.1])
    >>> scene = Scene("s", (a, b), default_viewpoint())
    >>> neighbour_masses(scene, np.array([[1.0, 0.0], [0.0, 1.0]]))[0].round(3).tolist()
    [0.0, 0.607, 0.0, 0.946, 0.0, 0.1, 0.0, 0.0]
    """
    P = np.asarray(probabilities, dtype=float)
    k = len(P)
    if k == 0:
        return np.zeros((0, 4 * P.shape[1]))
    at = scene.centres[:, :2] @ scene.viewpoint.rotation[:2, :2].T
    out = np.empty((k, 4 * P.shape[1]))
    step = max(1, BLOCK_ELEMENTS // k)  # memory bounded whatever the scene's size
    for start in range(0, k, step):
        block = slice(start, min(start + step, k))
        offsets = at[None, :, :] - at[block, None, :]  # [t, s]: where s stands from t
        squared = np.sum(offsets**2, axis=-1)
        squared[np.arange(squared.shape[0]), np.arange(block.start, block.stop)] = np.inf
        parts = [np.exp(-squared / (2.0 * s * s)) @ P for s in NEAR_SCALES]
        kernel = np.exp(-squared / (2.0 * OFFSET_SCALE**2))
        mass = kernel @ P + OFFSET_PRIOR
        parts += [(kernel * offsets[:, :, axis]) @ P / mass for axis in (0, 1)]
        out[block] = np.hstack(parts)
    return out
