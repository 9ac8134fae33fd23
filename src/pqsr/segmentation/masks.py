"""Square dilation and erosion of boolean images, by shifted ORs.

A pixel of a dilation by a ``(2 half + 1)``-pixel square is set when any pixel of the square
around it is; the square is the product of two runs, one along each axis, so the dilation is
two passes of runs. Each pass ORs the image with itself shifted by 1, 2, 4, ... pixels
(after ``k`` of them each pixel holds the OR of the ``2^k`` pixels from it on), then ORs two
of those runs that together cover the ``2 half + 1`` pixels: a handful of whole-image
operations on bytes, where scipy's maximum filter (the same result) walks every line of the
image through a buffer, several times slower on the segmentation's image crops. Pixels beyond
the image's edge count as unset, as ``scipy.ndimage.maximum_filter(mode="constant")`` and
``binary_erosion(border_value=0)`` take them.
"""

from __future__ import annotations

import numpy as np


def _runs(mask: np.ndarray, half: int, axis: int, outside: bool) -> np.ndarray:
    """Each pixel's OR over the ``2 half + 1`` pixels centred on it along ``axis`` of a
    2-D boolean image, pixels beyond the edge taken as ``outside``."""
    n, width = mask.shape[axis], 2 * half + 1
    shape = (n + 2 * half, mask.shape[1]) if axis == 0 else (mask.shape[0], n + 2 * half)
    padded = np.full(shape, outside, dtype=bool)

    def along(start: int, stop: int) -> tuple[slice, ...]:
        return (slice(start, stop), slice(None)) if axis == 0 else (slice(None), slice(start, stop))

    padded[along(half, half + n)] = mask
    total, span = shape[axis], 1
    while 2 * span <= width:  # padded[j]: the OR of the run j .. j + 2 span - 1 from here on
        padded[along(0, total - span)] |= padded[along(span, total)]
        span *= 2
    # The run centred on pixel i is the padded run i .. i + width - 1: two runs of ``span``
    # (span <= width < 2 span) from its two ends.
    return padded[along(0, n)] | padded[along(width - span, width - span + n)]


def square_dilation(mask: np.ndarray, half: int) -> np.ndarray:
    """Pixels with a set pixel within ``half`` pixels along both axes (a Chebyshev distance):
    ``scipy.ndimage.maximum_filter(mask, size=2 * half + 1, mode="constant")``.

    Parameters
    ----------
    mask : ndarray of bool, shape (h, w)
    half : int
        Non-negative.

    Returns
    -------
    ndarray of bool, shape (h, w)

    Examples
    --------
    >>> square_dilation(np.array([[0, 0, 0, 0], [0, 1, 0, 0]], dtype=bool), 1).astype(int)
    array([[1, 1, 1, 0],
           [1, 1, 1, 0]])
    """
    return _square(np.asarray(mask, dtype=bool), half, False)


def square_erosion(mask: np.ndarray, half: int) -> np.ndarray:
    """Pixels whose square of ``half`` pixels about them is wholly set and wholly inside the
    image: ``scipy.ndimage.binary_erosion(mask, np.ones((2 half + 1,) * 2), border_value=0)``,
    as :func:`square_dilation` takes and gives images.

    Examples
    --------
    >>> square_erosion(np.ones((3, 4), dtype=bool), 1).astype(int)
    array([[0, 0, 0, 0],
           [0, 1, 1, 0],
           [0, 0, 0, 0]])
    """
    return ~_square(~np.asarray(mask, dtype=bool), half, True)


def _square(mask: np.ndarray, half: int, outside: bool) -> np.ndarray:
    """The OR over each pixel's square: runs down the columns, then along the rows."""
    if half < 0:
        raise ValueError(f"half must be non-negative, not {half}")
    return _runs(_runs(mask, half, 0, outside), half, 1, outside)
