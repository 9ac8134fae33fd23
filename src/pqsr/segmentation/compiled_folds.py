"""The fold tests of :func:`pqsr.segmentation.surfaces.fold_pixels` as one compiled loop.

``fold_pixels`` compares the normals and points ``2 step`` pixels apart along four directions
of the image, a dozen whole-image passes for each direction. :func:`fold_tests` is the same
tests pixel by pixel, in the same arithmetic and order, so the same folds bit for bit; numba
compiles it where installed (the ``fast`` extra), and :data:`FOLD_TESTS` takes it once a
process has done about four times numba's load's worth of them in numpy
(:mod:`pqsr.core.compiled`): a robot segmenting frame after frame takes it within a few
seconds, a command on one cloud never does.

Each image row is taken in two loops (points and normals, then the tests), each reading a
few rows: loops the compiler can turn into vector instructions.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..core.compiled import CompiledLoop

NEIGHBOUR_ROWS = (0, 1, 1, 1)
NEIGHBOUR_COLUMNS = (1, 0, 1, -1)
"""The offsets of :data:`pqsr.segmentation.surfaces.NEIGHBOURS`, as two tuples."""


def fold_tests(
    points: np.ndarray,
    normals: np.ndarray,
    centroids: np.ndarray,
    limit: np.ndarray,
    squared_height: np.ndarray,
    step: int,
    cos_concave: float,
    cos_sharp: float,
    cos_step: float,
    with_steps: bool,
    fold: np.ndarray,
    sharp: np.ndarray,
) -> None:
    """Mark the pixels midway between two pixels ``2 step`` apart that fold, step or turn.

    Parameters
    ----------
    points, normals, centroids : ndarray of shape (3, h, w)
        Channels first, C-contiguous; NaN where there is none (``centroids`` is read only
        with ``with_steps``).
    limit : ndarray of shape (h, w)
        :func:`pqsr.segmentation.surfaces.step_limit` of each pixel.
    squared_height : ndarray of shape (h, w)
        The squared step offset of each pixel (read only with ``with_steps``).
    step : int
    cos_concave, cos_sharp, cos_step : float
        Cosines of the angles of :func:`pqsr.segmentation.surfaces.fold_pixels`.
    with_steps : bool
        Test for steps too.
    fold, sharp : ndarray of bool, shape (h, w)
        False on entry; set where a pair of pixels on one surface folds inwards (or steps),
        and where it turns sharply.
    """
    h, w = limit.shape
    reach = 2 * step
    span = 2.0 * step
    distance = np.empty(w)
    cosine = np.empty(w)
    inward = np.empty(w)
    apart = np.empty(w)
    for d in range(4):
        rows, cols = NEIGHBOUR_ROWS[d], NEIGHBOUR_COLUMNS[d]
        c0, c1 = (0, w - reach * cols) if cols >= 0 else (reach, w)
        if h - reach * rows <= 0 or c1 <= c0:
            continue
        db, dm, n = reach * cols, step * cols, c1 - c0
        for r in range(h - reach * rows):
            rb, rm = r + reach * rows, r + step * rows
            a0, a1, a2 = points[0, r, c0:c1], points[1, r, c0:c1], points[2, r, c0:c1]
            b0 = points[0, rb, c0 + db : c1 + db]
            b1 = points[1, rb, c0 + db : c1 + db]
            b2 = points[2, rb, c0 + db : c1 + db]
            m0, m1, m2 = normals[0, r, c0:c1], normals[1, r, c0:c1], normals[2, r, c0:c1]
            k0 = normals[0, rb, c0 + db : c1 + db]
            k1 = normals[1, rb, c0 + db : c1 + db]
            k2 = normals[2, rb, c0 + db : c1 + db]
            for c in range(n):
                x, y, z = a0[c] - b0[c], a1[c] - b1[c], a2[c] - b2[c]
                distance[c] = np.sqrt(x * x + y * y + z * z)
                inward[c] = (m0[c] - k0[c]) * x + (m1[c] - k1[c]) * y + (m2[c] - k2[c]) * z
                cosine[c] = m0[c] * k0[c] + m1[c] * k1[c] + m2[c] * k2[c]
            limits = limit[rm, c0 + dm : c1 + dm]
            folds, turns = fold[rm, c0 + dm : c1 + dm], sharp[rm, c0 + dm : c1 + dm]
            for c in range(n):
                same = distance[c] < span * limits[c]
                folds[c] |= same & (inward[c] < -0.02 * distance[c]) & (cosine[c] < cos_concave)
                turns[c] |= same & (cosine[c] < cos_sharp)
            if not with_steps:
                continue
            g0, g1, g2 = centroids[0, r, c0:c1], centroids[1, r, c0:c1], centroids[2, r, c0:c1]
            e0 = centroids[0, rb, c0 + db : c1 + db]
            e1 = centroids[1, rb, c0 + db : c1 + db]
            e2 = centroids[2, rb, c0 + db : c1 + db]
            for c in range(n):
                apart[c] = (
                    (m0[c] + k0[c]) * (g0[c] - e0[c])
                    + (m1[c] + k1[c]) * (g1[c] - e1[c])
                    + (m2[c] + k2[c]) * (g2[c] - e2[c])
                )
            heights = squared_height[rm, c0 + dm : c1 + dm]
            for c in range(n):
                same = distance[c] < span * limits[c]
                far = apart[c] * apart[c] > heights[c] * (2.0 + 2.0 * cosine[c])
                folds[c] |= same & far & (cosine[c] > cos_step)


FoldLoop = Callable[
    [
        np.ndarray,
        np.ndarray,
        np.ndarray,
        np.ndarray,
        np.ndarray,
        int,
        float,
        float,
        float,
        bool,
        np.ndarray,
        np.ndarray,
    ],
    None,
]

BREAK_EVEN_TESTS = 2**27
"""Pixel pairs (four for each pixel of the crop) tested by numpy before the compiled loop is
taken: chosen as about four times numba's import and the cached loop's load in numpy's time
a pair, a few hundred Kinect frames (docs/results.md, "Segmentation on labelled Kinect
clouds")."""

FOLD_TESTS: CompiledLoop[FoldLoop] = CompiledLoop(fold_tests, BREAK_EVEN_TESTS)
""":func:`fold_tests` and the rule that takes it (:class:`pqsr.core.compiled.CompiledLoop`)."""
