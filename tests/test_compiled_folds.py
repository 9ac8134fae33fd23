"""The fold tests as one loop (pqsr.segmentation.compiled_folds): the folds, steps and sharp
turns of numpy's fold_pixels, bit for bit, in plain Python and compiled, and the rule that
takes the compiled loop."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import fresh_rule

from pqsr.core.compiled import _jit
from pqsr.segmentation import compiled_folds
from pqsr.segmentation.compiled_folds import FOLD_TESTS, fold_tests
from pqsr.segmentation.surfaces import NEIGHBOURS, fold_pixels, grid_surface


def rough_surface(seed: int, h: int = 30, w: int = 44) -> dict[str, np.ndarray]:
    """A 2 mm grid seen from 1 m above with a valley, a ridge, a 1 cm step, a thin wall's
    flipped normals, noise, and holes (NaN): every test of fold_pixels fires somewhere."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid((np.arange(w) - w // 2) * 0.002, (np.arange(h) - h // 2) * 0.002)
    z = np.abs(x - 0.01) - np.abs(y) + np.where(y > 0.01, 0.01, 0.0)
    points = np.stack([x, y, z + rng.normal(0, 0.0005, z.shape)], axis=-1)
    holes = rng.random((h, w)) < 0.05
    points[holes] = np.nan
    mask = ~holes
    normals, centroids = grid_surface(points, mask, np.array([0.0, 0.0, 1.0]), 2)
    normals = np.moveaxis(normals, 0, -1).copy()
    normals[:, -8:] *= -1  # a rim
    limit = rng.uniform(0.004, 0.012, (h, w))
    return {
        "points": points,
        "normals": normals,
        "limit": limit,
        "centroids": np.moveaxis(centroids, 0, -1),
        "offset": rng.uniform(0.002, 0.006, (h, w)),
    }


def folds_by(surface: dict[str, np.ndarray], step: int, with_steps: bool):
    return fold_pixels(
        surface["points"],
        surface["normals"],
        surface["limit"],
        step,
        np.deg2rad(30.0),
        np.deg2rad(100.0),
        surface["centroids"] if with_steps else None,
        surface["offset"] if with_steps else None,
        np.deg2rad(40.0),
    )


def with_loop(monkeypatch: pytest.MonkeyPatch, loop) -> None:
    """fold_pixels takes ``loop`` (None: numpy's passes)."""
    monkeypatch.delenv("PQSR_COMPILED", raising=False)
    if loop is None:
        monkeypatch.setenv("PQSR_COMPILED", "0")
    monkeypatch.setattr(FOLD_TESTS, "_compiled", [loop])


@pytest.mark.parametrize("with_steps", [False, True])
@pytest.mark.parametrize("step", [1, 3])
def test_the_plain_loop_gives_numpys_folds_bit_for_bit(monkeypatch, with_steps, step):
    surface = rough_surface(step)
    with_loop(monkeypatch, None)
    concave, sharp = folds_by(surface, step, with_steps)
    assert concave.any() and sharp.any()  # the surface has folds (steps) and rims
    with_loop(monkeypatch, fold_tests)
    plain = folds_by(surface, step, with_steps)
    np.testing.assert_array_equal(plain[0], concave)
    np.testing.assert_array_equal(plain[1], sharp)
    if with_steps:  # the steps add folds the turns alone do not make
        with_loop(monkeypatch, None)
        assert (concave & ~folds_by(surface, step, False)[0]).any()


def test_a_grid_narrower_than_the_reach_has_no_folds(monkeypatch):
    surface = {key: value[:, :5] for key, value in rough_surface(0).items()}
    with_loop(monkeypatch, fold_tests)
    concave, sharp = folds_by(surface, 3, True)
    assert not concave.any() and not sharp.any()


numba_loop = pytest.mark.skipif(
    _jit(fold_tests) is None, reason="numba is not installed (the fast extra)"
)


@numba_loop
@pytest.mark.parametrize("with_steps", [False, True])
def test_the_compiled_loop_gives_numpys_folds_bit_for_bit(monkeypatch, with_steps):
    for seed, step in ((4, 1), (5, 2), (6, 5)):
        surface = rough_surface(seed, 47, 61)
        with_loop(monkeypatch, None)
        expected = folds_by(surface, step, with_steps)
        with_loop(monkeypatch, _jit(fold_tests))
        compiled = folds_by(surface, step, with_steps)
        np.testing.assert_array_equal(compiled[0], expected[0])
        np.testing.assert_array_equal(compiled[1], expected[1])


def test_the_loop_is_taken_once_numpy_has_tested_its_break_even(monkeypatch):
    """Automatic: numpy's passes count four pixel pairs a pixel until the break-even, then
    the compiled loop for good (where numba is installed); PQSR_COMPILED=0: never."""
    surface = rough_surface(1)
    h, w = surface["limit"].shape
    fresh_rule(monkeypatch, FOLD_TESTS, 2 * len(NEIGHBOURS) * h * w)
    first = folds_by(surface, 2, True)
    assert FOLD_TESTS._numpy_work == len(NEIGHBOURS) * h * w
    assert FOLD_TESTS.chosen() is None
    folds_by(surface, 2, True)
    installed = _jit(fold_tests) is not None
    assert (FOLD_TESTS.chosen() is not None) == installed
    again = folds_by(surface, 2, True)  # by whichever loop: the same folds
    np.testing.assert_array_equal(again[0], first[0])
    np.testing.assert_array_equal(again[1], first[1])
    monkeypatch.setenv("PQSR_COMPILED", "0")
    assert FOLD_TESTS.chosen() is None and FOLD_TESTS.compiled() is None
    assert compiled_folds.BREAK_EVEN_TESTS > 0


@pytest.mark.parametrize(
    ("value", "expected"),
    [(None, "auto"), ("", "auto"), ("0", "0"), ("1", "1"), (" AUTO ", "auto")],
)
def test_the_switch_reads_its_three_values(monkeypatch, value, expected):
    from pqsr.core.compiled import mode

    if value is None:
        monkeypatch.delenv("PQSR_COMPILED", raising=False)
    else:
        monkeypatch.setenv("PQSR_COMPILED", value)
    assert mode() == expected


def test_another_value_of_the_switch_is_warned_of_once_and_automatic(monkeypatch):
    from pqsr.core import compiled
    from pqsr.errors import PqsrWarning

    monkeypatch.setattr(compiled, "_warned", set())
    monkeypatch.setenv("PQSR_COMPILED", "yes")
    with pytest.warns(PqsrWarning, match="PQSR_COMPILED='yes' is none of 0, 1 or auto"):
        assert compiled.mode() == "auto"
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert compiled.mode() == "auto"  # once a value per process
