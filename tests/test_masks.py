"""Square dilation and erosion of boolean images by shifted ORs (pqsr.segmentation.masks):
by hand, against scipy's filters on random images of every small shape and size, and on bad
arguments."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from pqsr.segmentation.masks import square_dilation, square_erosion


def test_dilation_by_hand():
    """One pixel at (2, 3) of a 5 x 6 image grows to the square of rows 1-3 and columns 2-4
    with half 1; with half 2 to rows 0-4 and columns 1-5, cut at the image's edge."""
    mask = np.zeros((5, 6), dtype=bool)
    mask[2, 3] = True
    one, two = np.zeros_like(mask), np.zeros_like(mask)
    one[1:4, 2:5] = True
    two[0:5, 1:6] = True
    assert np.array_equal(square_dilation(mask, 1), one)
    assert np.array_equal(square_dilation(mask, 2), two)
    assert np.array_equal(square_dilation(mask, 0), mask)


def test_erosion_by_hand():
    """A 4 x 5 block of set pixels at rows 1-4, columns 0-4 of a 6 x 6 image keeps, with half
    1, only the pixels whose 3 x 3 square is set and inside the image: rows 2-3, columns 1-3
    (column 0's squares reach beyond the edge, which counts as unset)."""
    mask = np.zeros((6, 6), dtype=bool)
    mask[1:5, 0:5] = True
    expected = np.zeros_like(mask)
    expected[2:4, 1:4] = True
    assert np.array_equal(square_erosion(mask, 1), expected)
    assert not square_erosion(np.ones((2, 9), dtype=bool), 1).any()  # every square leaves it


@pytest.mark.parametrize("seed", range(6))
def test_same_as_scipy(seed):
    """The same pixels as scipy's maximum filter and binary erosion, for images of 1 to 40
    pixels a side, densities from empty to full and squares wider than the image."""
    rng = np.random.default_rng(seed)
    for _ in range(150):
        h, w = (int(v) for v in rng.integers(1, 41, size=2))
        half = int(rng.integers(0, 12))
        mask = rng.random((h, w)) < rng.choice([0.0, 0.02, 0.3, 0.9, 1.0])
        square = np.ones((2 * half + 1, 2 * half + 1), dtype=bool)
        expected_dilation = ndimage.maximum_filter(mask, size=2 * half + 1, mode="constant")
        expected_erosion = ndimage.binary_erosion(mask, square, border_value=0)
        assert np.array_equal(square_dilation(mask, half), expected_dilation)
        assert np.array_equal(square_erosion(mask, half), expected_erosion)


def test_views_and_other_types():
    """A strided view and an integer image give the same as a fresh boolean copy, and the
    input is left as it was."""
    rng = np.random.default_rng(3)
    image = (rng.random((30, 40)) < 0.2).astype(np.uint8)
    view = image[::2, 1::3]
    before = view.copy()
    assert np.array_equal(square_dilation(view, 2), square_dilation(view.astype(bool).copy(), 2))
    assert np.array_equal(square_erosion(view, 1), square_erosion(view.astype(bool).copy(), 1))
    assert np.array_equal(view, before)


def test_negative_half_is_refused():
    with pytest.raises(ValueError, match="half must be non-negative"):
        square_dilation(np.ones((3, 3), dtype=bool), -1)
    with pytest.raises(ValueError, match="half must be non-negative"):
        square_erosion(np.ones((3, 3), dtype=bool), -1)
