"""The tests that pick the table's points and the points over it, as one compiled loop.

Once the table frame is known, :func:`pqsr.segmentation.objects.segment_cloud` needs two sets
of a cloud's points: those in a thin band around the table top, over its rectangle, whose
heights measure the sensor's noise (:func:`pqsr.segmentation.objects.table_noise_scale`), and
those that may belong to objects, over the rectangle grown by a margin and between a floor
and a ceiling of height (:func:`pqsr.segmentation.objects.over_table`). In numpy that is a
score of whole-cloud comparisons and ``&`` passes; :func:`table_rows` makes the same tests
point by point, in one pass over the table-frame coordinates, and writes the rows that pass.
numba compiles it where installed (the ``fast`` extra), and :data:`TABLE_ROWS` takes it once
a process has tested about four times numba's load's worth of points in numpy
(:mod:`pqsr.core.compiled`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..core.compiled import CompiledLoop


def table_rows(
    table: np.ndarray,
    size_x: float,
    size_y: float,
    band: float,
    floor: float,
    ceiling: float,
    margin: float,
    band_rows: np.ndarray,
    over_rows: np.ndarray,
    counts: np.ndarray,
) -> None:
    """Write the rows of the points in the table's band and of those over the table.

    A point ``(x, y, z)`` is in the band when ``|z| < band``, ``0 < x < size_x`` and
    ``0 < y < size_y``; over the table when ``floor < z < ceiling``, ``-margin < x < size_x +
    margin`` and ``-margin < y < size_y + margin`` (every bound strict, as numpy's tests).

    Parameters
    ----------
    table : ndarray of shape (3, n)
        The points in the table frame, one coordinate a C-contiguous row.
    size_x, size_y : float
        The table rectangle's extents.
    band, floor, ceiling, margin : float
        Metres.
    band_rows, over_rows : ndarray of int64, shape (n,)
        Filled from the start with the rows of each set, in increasing order.
    counts : ndarray of int64, shape (2,)
        Set to the number of rows written to ``band_rows`` and to ``over_rows``.
    """
    x, y, z = table[0], table[1], table[2]
    wide_x, wide_y = size_x + margin, size_y + margin
    in_band = 0
    over = 0
    for k in range(x.shape[0]):
        px, py, pz = x[k], y[k], z[k]
        if abs(pz) < band and px > 0.0 and px < size_x and py > 0.0 and py < size_y:
            band_rows[in_band] = k
            in_band += 1
        if pz > floor and pz < ceiling and px > -margin and px < wide_x:
            if py > -margin and py < wide_y:
                over_rows[over] = k
                over += 1
    counts[0] = in_band
    counts[1] = over


TableLoop = Callable[
    [
        np.ndarray,
        float,
        float,
        float,
        float,
        float,
        float,
        np.ndarray,
        np.ndarray,
        np.ndarray,
    ],
    None,
]

BREAK_EVEN_POINTS = 2**30
"""Points tested by numpy before the compiled loop is taken: about four times numba's import
and the cached loop's load in numpy's time a point (a score of passes, a few nanoseconds), a
few thousand Kinect frames (docs/results.md, "Segmentation on labelled Kinect clouds")."""

TABLE_ROWS: CompiledLoop[TableLoop] = CompiledLoop(table_rows, BREAK_EVEN_POINTS)
""":func:`table_rows` and the rule that takes it (:class:`pqsr.core.compiled.CompiledLoop`)."""
