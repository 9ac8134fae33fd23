"""The window sums as one loop (pqsr.segmentation.compiled_moments): numpy's sums bit for bit,
in plain Python and compiled, on images of every small shape and on a region of a real size,
and the rule that takes the loop."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import fresh_rule

from pqsr.core.compiled import _jit
from pqsr.segmentation import compiled_moments
from pqsr.segmentation.compiled_moments import WINDOW_SUMS, window_sums
from pqsr.segmentation.surfaces import window_sums as numpy_or_loop


def with_loop(monkeypatch: pytest.MonkeyPatch, loop) -> None:
    """surfaces.window_sums takes ``loop`` (None: numpy's passes)."""
    monkeypatch.delenv("PQSR_COMPILED", raising=False)
    if loop is None:
        monkeypatch.setenv("PQSR_COMPILED", "0")
    monkeypatch.setattr(WINDOW_SUMS, "_compiled", [loop])


def image(seed: int, h: int, w: int, density: float = 0.6):
    """A mask of an (h, w) image, its pixels' flat positions and centred coordinates."""
    rng = np.random.default_rng(seed)
    mask = rng.random((h, w)) < density
    flat = np.flatnonzero(mask)
    return flat, rng.normal(size=(3, len(flat))) * [[0.2], [0.2], [0.01]]


def test_the_plain_loop_gives_numpys_sums(monkeypatch):
    """Images from 1 x 1 to 13 x 17, radii 0 to 4 (windows wider than the image too)."""
    rng = np.random.default_rng(0)
    for seed in range(40):
        h, w = (int(v) for v in rng.integers(1, 18, size=2))
        radius = int(rng.integers(0, 5))
        flat, centred = image(seed, h, w, float(rng.uniform(0.05, 1.0)))
        if len(flat) == 0:
            continue
        with_loop(monkeypatch, None)
        expected = numpy_or_loop(centred, flat, (h, w), radius)
        with_loop(monkeypatch, window_sums)
        np.testing.assert_array_equal(numpy_or_loop(centred, flat, (h, w), radius), expected)


@pytest.mark.skipif(_jit(window_sums) is None, reason="numba is not installed (the fast extra)")
def test_the_compiled_loop_gives_numpys_sums(monkeypatch):
    """A region of a Kinect frame's size, and small ones, with the default radius and others."""
    for seed, (h, w, radius) in enumerate(((160, 240, 3), (30, 20, 1), (9, 5, 4), (50, 70, 0))):
        flat, centred = image(seed, h, w)
        with_loop(monkeypatch, None)
        expected = numpy_or_loop(centred, flat, (h, w), radius)
        with_loop(monkeypatch, _jit(window_sums))
        np.testing.assert_array_equal(numpy_or_loop(centred, flat, (h, w), radius), expected)


def test_the_loop_is_taken_once_numpy_has_summed_its_break_even(monkeypatch):
    h, w, radius = 20, 30, 3
    flat, centred = image(9, h, w)
    padded = (h + 2 * radius) * (w + 2 * radius)
    fresh_rule(monkeypatch, WINDOW_SUMS, 2 * padded)
    first = numpy_or_loop(centred, flat, (h, w), radius)
    assert WINDOW_SUMS._numpy_work == padded and WINDOW_SUMS.chosen() is None
    numpy_or_loop(centred, flat, (h, w), radius)
    assert (WINDOW_SUMS.chosen() is not None) == (_jit(window_sums) is not None)
    np.testing.assert_array_equal(numpy_or_loop(centred, flat, (h, w), radius), first)
    assert compiled_moments.BREAK_EVEN_PIXELS > 0
