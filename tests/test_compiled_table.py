"""The table's band and the points over the table as one loop (pqsr.segmentation.compiled_table):
the rows of numpy's tests, in plain Python and compiled, hand-computed cases on the bounds,
the segmentation's labels either way, and the rule that takes the compiled loop."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import fresh_rule

from pqsr.core.compiled import _jit
from pqsr.segmentation import compiled_table
from pqsr.segmentation.compiled_table import TABLE_ROWS, table_rows
from pqsr.segmentation.objects import TABLE_BAND
from pqsr.segmentation.objects import table_rows as rows_of
from pqsr.segmentation.plane import MIN_HEIGHT, SegmentationParams

SIZE = np.array([1.2, 0.8])


def with_loop(monkeypatch: pytest.MonkeyPatch, loop) -> None:
    """table_rows takes ``loop`` (None: numpy's passes)."""
    monkeypatch.delenv("PQSR_COMPILED", raising=False)
    if loop is None:
        monkeypatch.setenv("PQSR_COMPILED", "0")
    monkeypatch.setattr(TABLE_ROWS, "_compiled", [loop])


def scattered(seed: int, n: int = 5000) -> np.ndarray:
    """Table-frame points around a 1.2 x 0.8 m table: on its top, above it, beyond its edges
    and below it, with some exactly on the bounds: shape (3, n)."""
    rng = np.random.default_rng(seed)
    points = np.stack(
        [rng.uniform(-0.2, 1.4, n), rng.uniform(-0.2, 1.0, n), rng.normal(0.0, 0.3, n)]
    )
    exact = rng.choice(n, n // 5, replace=False)
    bounds = np.array([0.0, 1.2, 0.8, -0.05, 1.25, 0.85, 0.02, -0.02, MIN_HEIGHT, 1.2])
    points[rng.integers(0, 3, len(exact)), exact] = rng.choice(bounds, len(exact))
    return np.ascontiguousarray(points)


def test_rows_by_hand(monkeypatch):
    """Hand-computed: a point on the top in the band, one just over the floor, one on the
    rectangle's edge (in neither: every bound is strict), one in the margin, one too high."""
    table = np.array(
        [
            [0.5, 0.5, 0.0, -0.04, 0.5, 0.6],
            [0.4, 0.4, 0.4, 0.4, 0.4, 0.5],
            [0.001, 0.0051, 0.001, 0.3, 1.3, 0.019],
        ]
    )
    params = SegmentationParams()
    for loop in (None, table_rows):
        with_loop(monkeypatch, loop)
        band, over = rows_of(table, SIZE, params)
        assert band.tolist() == [0, 1, 5]
        assert over.tolist() == [1, 3, 5]
        assert band.dtype == over.dtype == np.int64


@pytest.mark.parametrize("min_height", [None, 0.03])
def test_the_plain_loop_gives_numpys_rows(monkeypatch, min_height):
    params = SegmentationParams(min_height=min_height)
    for seed in range(4):
        table = scattered(seed)
        with_loop(monkeypatch, None)
        band, over = rows_of(table, SIZE, params)
        assert len(band) > 0 and len(over) > 0
        with_loop(monkeypatch, table_rows)
        plain_band, plain_over = rows_of(table, SIZE, params)
        np.testing.assert_array_equal(plain_band, band)
        np.testing.assert_array_equal(plain_over, over)
        z = table[2]
        floor = MIN_HEIGHT if min_height is None else min_height
        assert np.all(np.abs(z[band]) < TABLE_BAND) and np.all(z[over] > floor)


numba_loop = pytest.mark.skipif(
    _jit(table_rows) is None, reason="numba is not installed (the fast extra)"
)


@numba_loop
def test_the_compiled_loop_gives_numpys_rows(monkeypatch):
    params = SegmentationParams()
    for seed in range(4, 8):
        table = scattered(seed, 20000)
        with_loop(monkeypatch, None)
        expected = rows_of(table, SIZE, params)
        with_loop(monkeypatch, _jit(table_rows))
        compiled = rows_of(table, SIZE, params)
        for got, want in zip(compiled, expected, strict=True):
            np.testing.assert_array_equal(got, want)


@numba_loop
def test_a_rendered_desk_segments_the_same_either_way(monkeypatch):
    from cloudgen import desk_cloud

    from pqsr.segmentation.objects import segment_cloud

    cloud, _ = desk_cloud()
    with_loop(monkeypatch, None)
    expected = segment_cloud(cloud)
    with_loop(monkeypatch, _jit(table_rows))
    compiled = segment_cloud(cloud)
    np.testing.assert_array_equal(compiled.labels, expected.labels)
    assert compiled.params.noise_scale == expected.params.noise_scale


def test_the_loop_is_taken_once_numpy_has_tested_its_break_even(monkeypatch):
    """Automatic: numpy's passes count each point until the break-even, then the compiled
    loop for good (where numba is installed); PQSR_COMPILED=0: never."""
    table = scattered(9)
    params = SegmentationParams()
    fresh_rule(monkeypatch, TABLE_ROWS, 2 * table.shape[1])
    first = rows_of(table, SIZE, params)
    assert TABLE_ROWS._numpy_work == table.shape[1]
    assert TABLE_ROWS.chosen() is None
    rows_of(table, SIZE, params)
    installed = _jit(table_rows) is not None
    assert (TABLE_ROWS.chosen() is not None) == installed
    again = rows_of(table, SIZE, params)  # by whichever loop: the same rows
    for got, want in zip(again, first, strict=True):
        np.testing.assert_array_equal(got, want)
    monkeypatch.setenv("PQSR_COMPILED", "0")
    assert TABLE_ROWS.chosen() is None and TABLE_ROWS.compiled() is None
    assert compiled_table.BREAK_EVEN_POINTS > 0
