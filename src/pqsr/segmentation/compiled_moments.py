"""The window sums of :func:`pqsr.segmentation.surfaces.window_sums` as one compiled loop.

Each masked pixel's normal is fitted to the moments of its square window of pixels (the
count, the centred coordinates and their six products, summed over the masked pixels in
it): ten box sums of a region's image. numpy scatters each moment into a padded image and
makes ``2 (2 radius + 1)`` whole-image passes of it; :func:`window_sums` makes the same
additions in the same order for each pixel, so the same sums bit for bit, a row at a time,
where each pass of numpy reads and writes a whole image. numba compiles it
where installed (the ``fast`` extra), and :data:`WINDOW_SUMS` takes it once a process has
summed about four times numba's load's worth of pixels in numpy (:mod:`pqsr.core.compiled`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..core.compiled import CompiledLoop


def window_sums(
    centred: np.ndarray,
    flat: np.ndarray,
    at: np.ndarray,
    radius: int,
    padded: np.ndarray,
    horizontal: np.ndarray,
    vertical: np.ndarray,
    sums: np.ndarray,
) -> None:
    """Write the ten window sums of each masked pixel.

    Parameters
    ----------
    centred : ndarray of shape (3, n)
        The masked pixels' centred coordinates.
    flat, at : ndarray of int, shape (n,)
        Their pixels' flat positions in the image and in the padded image.
    radius : int
        The window is ``2 radius + 1`` pixels square.
    padded : ndarray of shape (h + 2 radius, w + 2 radius)
        Zeros, written: the image of one moment, padded by ``radius``.
    horizontal : ndarray of shape (h + 2 radius, w)
        Written: the padded image's sums along rows.
    vertical : ndarray of shape (h, w)
        Written: those sums' sums down the columns, the window sums of every pixel.
    sums : ndarray of shape (10, n)
        Written: the count, the coordinates' and their products' sums, a row each (in
        :data:`pqsr.segmentation.surfaces.PRODUCTS`' order).
    """
    size = 2 * radius + 1
    first = (0, 0, 0, 0, 0, 0, 0, 1, 1, 2)  # the products' coordinates, by moment
    second = (0, 0, 0, 0, 0, 1, 2, 1, 2, 2)
    image, written = padded.reshape(-1), vertical.reshape(-1)  # flat views
    for k in range(10):
        if k == 0:
            for m in range(at.shape[0]):
                image[at[m]] = 1.0
        elif k < 4:
            for m in range(at.shape[0]):
                image[at[m]] = centred[k - 1, m]
        else:
            i, j = first[k], second[k]
            for m in range(at.shape[0]):
                image[at[m]] = centred[i, m] * centred[j, m]
        # ((v_0 + v_1) + v_2) + ... along each row, then so down the columns, as numpy's
        # passes add them; each pass runs along a row, whose pixels are independent sums
        # (a pixel's own additions one after another would wait on each other).
        for r in range(horizontal.shape[0]):
            for c in range(horizontal.shape[1]):
                horizontal[r, c] = padded[r, c]
            for t in range(1, size):
                for c in range(horizontal.shape[1]):
                    horizontal[r, c] += padded[r, c + t]
        for r in range(vertical.shape[0]):
            for c in range(vertical.shape[1]):
                vertical[r, c] = horizontal[r, c]
            for t in range(1, size):
                for c in range(vertical.shape[1]):
                    vertical[r, c] += horizontal[r + t, c]
        for m in range(flat.shape[0]):
            sums[k, m] = written[flat[m]]


SumsLoop = Callable[
    [np.ndarray, np.ndarray, np.ndarray, int, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    None,
]

BREAK_EVEN_PIXELS = 2**26
"""Pixels of regions' padded images numpy sums the ten moments of before the compiled loop is
taken: about four times numba's import and the cached loop's load in numpy's time a pixel
(ten scatters, some 140 passes of the images and ten gathers, about 40 ns), a thousand Kinect
frames or so."""

WINDOW_SUMS: CompiledLoop[SumsLoop] = CompiledLoop(window_sums, BREAK_EVEN_PIXELS)
""":func:`window_sums` and the rule that takes it (:class:`pqsr.core.compiled.CompiledLoop`)."""
