"""The cells of a plane's inliers, for its largest patch and its outline, as one compiled loop.

:func:`pqsr.segmentation.plane.find_support_plane` cuts the chosen plane to the largest
connected patch of its inliers on a grid of cells in the plane, and keeps the points of the
patch's border cells for the table's rectangle (``plane._largest_patch``): every inlier of the
plane, a Kinect table's 10^5 points and more, is projected on the plane's two axes and given
its cell. numpy makes a dozen passes of them; :func:`plane_cells` makes the same arithmetic in
the same order point by point, so the same cells, in two passes. numba compiles it where
installed (the ``fast`` extra), and :data:`PLANE_CELLS` takes it once a process has placed
about four times numba's load's worth of points in numpy (:mod:`pqsr.core.compiled`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..core.compiled import CompiledLoop


def plane_cells(
    points: np.ndarray,
    inliers: np.ndarray,
    first: np.ndarray,
    second: np.ndarray,
    cell: float,
    most: float,
    linear: np.ndarray,
    shape: np.ndarray,
) -> None:
    """Write each inlier's cell on the plane's axes ``first`` and ``second``, counted from the
    inliers' least coordinate along each, as a flat position ``row * shape[1] + column`` —
    unless the grid would have more than ``most`` cells (judged on the coordinates' extents,
    before any is cast to a cell), when ``shape`` is set to (0, 0) and ``linear`` not written.

    Parameters
    ----------
    points : ndarray of shape (n, 3), C-contiguous
    inliers : ndarray of int64, shape (m,), m >= 1
        Rows of ``points``.
    first, second : ndarray of shape (3,)
        The plane's axes.
    cell : float
        The cells' side, metres.
    most : float
        The most cells the grid may have.
    linear : ndarray of int64, shape (m,)
        Written: each inlier's cell.
    shape : ndarray of int64, shape (2,)
        Written: the grid's rows and columns.
    """
    m = inliers.shape[0]
    u = np.empty(m)
    v = np.empty(m)
    f0, f1, f2, s0, s1, s2 = first[0], first[1], first[2], second[0], second[1], second[2]
    for k in range(m):
        row = inliers[k]
        x, y, z = points[row, 0], points[row, 1], points[row, 2]
        u[k] = f0 * x + f1 * y + f2 * z
        v[k] = s0 * x + s1 * y + s2 * z
    low_u, low_v = u.min(), v.min()
    span_u = np.floor((u.max() - low_u) / cell)  # the last cell's row, as a float
    span_v = np.floor((v.max() - low_v) / cell)
    if (span_u + 1.0) * (span_v + 1.0) > most:
        shape[0], shape[1] = 0, 0
        return
    column = np.empty(m, dtype=np.int64)
    rows, columns = np.int64(0), np.int64(0)
    for k in range(m):
        cu = np.int64((u[k] - low_u) / cell)  # non-negative: truncation floors
        cv = np.int64((v[k] - low_v) / cell)
        linear[k], column[k] = cu, cv
        if cu > rows:
            rows = cu
        if cv > columns:
            columns = cv
    shape[0], shape[1] = rows + 1, columns + 1
    for k in range(m):
        linear[k] = linear[k] * (columns + 1) + column[k]


CellsLoop = Callable[
    [np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, float, np.ndarray, np.ndarray], None
]

BREAK_EVEN_POINTS = 2**28
"""Inliers numpy places before the compiled loop is taken: about four times numba's import
and the cached loop's load in numpy's time a point (a dozen passes, about 10 ns), a thousand
Kinect frames or so."""

PLANE_CELLS: CompiledLoop[CellsLoop] = CompiledLoop(plane_cells, BREAK_EVEN_POINTS)
""":func:`plane_cells` and the rule that takes it (:class:`pqsr.core.compiled.CompiledLoop`)."""
