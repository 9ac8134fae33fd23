"""The cells of a plane's inliers as one loop (pqsr.segmentation.compiled_plane): numpy's cells
by hand and on tilted planes, in plain Python and compiled, and the rule that takes the loop."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import fresh_rule

from pqsr.core.compiled import _jit
from pqsr.segmentation import compiled_plane
from pqsr.segmentation.compiled_plane import PLANE_CELLS, plane_cells
from pqsr.segmentation.plane import _cells, _plane_axes


def with_loop(monkeypatch: pytest.MonkeyPatch, loop) -> None:
    """_cells takes ``loop`` (None: numpy's passes)."""
    monkeypatch.delenv("PQSR_COMPILED", raising=False)
    if loop is None:
        monkeypatch.setenv("PQSR_COMPILED", "0")
    monkeypatch.setattr(PLANE_CELLS, "_compiled", [loop])


def tilted(seed: int, n: int = 4000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points of a tilted, noisy plane, more points than inliers, and the plane's normal."""
    rng = np.random.default_rng(seed)
    tilt = rng.uniform(-0.4, 0.4, size=2)
    normal = np.array([tilt[0], tilt[1], 1.0]) / np.linalg.norm([tilt[0], tilt[1], 1.0])
    e1, e2 = _plane_axes(normal)
    local = rng.uniform([-0.3, 0.1], [0.9, 0.7], size=(n, 2))
    points = local[:, :1] * e1 + local[:, 1:] * e2 + (0.8 + rng.normal(0, 0.003, (n, 1))) * normal
    inliers = np.sort(rng.choice(n, n // 2, replace=False))
    return np.ascontiguousarray(points), inliers, normal


def test_cells_by_hand(monkeypatch):
    """A level plane, whose axes are x and y: points at (0.01, 0.0), (0.055, 0.03) and
    (0.035, 0.07) on 2 cm cells from the least coordinates (0.01, 0.0) are 2.25 and 1.5, and
    1.25 and 3.5 cells along, so in cells (0, 0), (2, 1) and (1, 3) of a 3 x 4 grid, flat 0,
    9 and 7; the row left out is not counted."""
    points = np.array([[0.01, 0.0, 0.7], [9.0, 9.0, 9.0], [0.055, 0.03, 0.7], [0.035, 0.07, 0.7]])
    normal = np.array([0.0, 0.0, 1.0])
    e1, e2 = _plane_axes(normal)
    np.testing.assert_array_equal([e1, e2], [[1, 0, 0], [0, 1, 0]])
    for loop in (None, plane_cells):
        with_loop(monkeypatch, loop)
        linear, shape = _cells(points, np.array([0, 2, 3]), normal, 0.02)
        assert shape == (3, 4)
        assert linear.tolist() == [0, 9, 7]


@pytest.mark.parametrize("seed", range(4))
def test_the_plain_loop_gives_numpys_cells(monkeypatch, seed):
    points, inliers, normal = tilted(seed)
    with_loop(monkeypatch, None)
    linear, shape = _cells(points, inliers, normal, 0.02)
    assert shape[0] > 10 and shape[1] > 10 and linear.max() < shape[0] * shape[1]
    with_loop(monkeypatch, plane_cells)
    plain, plain_shape = _cells(points, inliers, normal, 0.02)
    np.testing.assert_array_equal(plain, linear)
    assert plain_shape == shape


@pytest.mark.skipif(_jit(plane_cells) is None, reason="numba is not installed (the fast extra)")
def test_the_compiled_loop_gives_numpys_cells(monkeypatch):
    for seed in range(4, 8):
        points, inliers, normal = tilted(seed, 30000)
        with_loop(monkeypatch, None)
        linear, shape = _cells(points, inliers, normal, 0.02)
        with_loop(monkeypatch, _jit(plane_cells))
        compiled, compiled_shape = _cells(points, inliers, normal, 0.02)
        np.testing.assert_array_equal(compiled, linear)
        assert compiled_shape == shape


def test_the_loop_is_taken_once_numpy_has_placed_its_break_even(monkeypatch):
    points, inliers, normal = tilted(9)
    fresh_rule(monkeypatch, PLANE_CELLS, 2 * len(inliers))
    first = _cells(points, inliers, normal, 0.02)
    assert PLANE_CELLS._numpy_work == len(inliers) and PLANE_CELLS.chosen() is None
    _cells(points, inliers, normal, 0.02)
    assert (PLANE_CELLS.chosen() is not None) == (_jit(plane_cells) is not None)
    again = _cells(points, inliers, normal, 0.02)
    np.testing.assert_array_equal(again[0], first[0])
    assert again[1] == first[1]
    assert compiled_plane.BREAK_EVEN_POINTS > 0


# The voxel clustering of such a cloud casts its 1e25 m coordinates to voxels, which numpy
# warns of: what it finds there is as absurd as the cloud, but it is not an error.
@pytest.mark.filterwarnings("ignore:invalid value encountered in cast:RuntimeWarning")
@pytest.mark.parametrize("loop", [None, plane_cells])
def test_an_absurdly_spread_plane_makes_no_grid(monkeypatch, loop):
    """Inliers 1e25 m apart (a hostile file's) would need 10^27 cells: no cell is cast, the
    patch test is left out, and the cloud still segments, without an error (before, the
    cast cells wrapped and indexing the grid raised an IndexError)."""
    from pqsr.io.clouds import PointCloud
    from pqsr.segmentation.objects import segment_cloud
    from pqsr.segmentation.plane import MAX_CELLS, SegmentationParams

    rng = np.random.default_rng(0)
    table = np.c_[rng.uniform(0, 1, (6000, 2)), np.zeros(6000)]
    box = np.c_[rng.uniform(0.4, 0.5, (800, 2)), rng.uniform(0.01, 0.1, 800)]
    far = np.array([[1e25, 0.0, 0.0], [-1e25, 5.0, 0.0], [3e18, 1.0, 0.0]])
    points = np.vstack([table, box, far])
    with_loop(monkeypatch, loop)
    linear, shape = _cells(points, np.r_[np.arange(6000), 6800, 6801, 6802], np.eye(3)[2], 0.02)
    assert linear is None and shape == (0, 0) and MAX_CELLS > 0
    cloud = PointCloud(points, None, np.arange(len(points)), len(points), len(points))
    segmentation = segment_cloud(cloud, SegmentationParams(up=(0.0, 0.0, 1.0)))
    assert segmentation.n_segments >= 1
