"""The pixel graph's loops (pqsr.segmentation.compiled_graph): scipy's connected components
and numbering, numpy's regrowing, in plain Python and compiled, and the rule that takes
them."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import fresh_rule
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from pqsr.core.compiled import _jit
from pqsr.segmentation import compiled_graph
from pqsr.segmentation.compiled_graph import (
    COMPONENTS,
    EDGES,
    REGROWING,
    components,
    neighbour_edges,
    regrow,
)
from pqsr.segmentation.surfaces import NEIGHBOURS, _components, _neighbour_edges, _regrow


def scipys(first: np.ndarray, second: np.ndarray, count: int) -> np.ndarray:
    graph = coo_matrix((np.ones(len(first)), (first, second)), shape=(count, count))
    return connected_components(graph, directed=False)[1]


def graphs(seed: int) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """Random graphs of every kind: none or many edges, self-loops, repeated edges, chains
    whose ends are joined last (long paths for the roots), a pixel grid's neighbours."""
    rng = np.random.default_rng(seed)
    out = [(np.zeros(0, np.int64), np.zeros(0, np.int64), 5)]
    for _ in range(30):
        count = int(rng.integers(1, 300))
        edges = int(rng.integers(0, 2 * count))
        out.append((rng.integers(0, count, edges), rng.integers(0, count, edges), count))
    chain = rng.permutation(500)
    out.append((chain[1:], chain[:-1], 500))
    h, w = 20, 30
    node = np.arange(h * w).reshape(h, w)
    right, down = (node[:, :-1], node[:, 1:]), (node[:-1], node[1:])
    first = np.concatenate([right[0].ravel(), down[0].ravel()])
    second = np.concatenate([right[1].ravel(), down[1].ravel()])
    cut = rng.random(len(first)) < 0.45
    out.append((first[~cut], second[~cut], h * w))
    return out


def by(loop, first: np.ndarray, second: np.ndarray, count: int) -> np.ndarray:
    out = np.empty(count, dtype=np.int64)
    loop(first.astype(np.int64), second.astype(np.int64), count, out)
    return out


def test_components_by_hand():
    # 0-3, 3-1 and 5-4: components {0, 1, 3}, {2}, {4, 5}, numbered by their least nodes.
    first, second = np.array([0, 3, 5]), np.array([3, 1, 4])
    assert by(components, first, second, 6).tolist() == [0, 0, 1, 0, 2, 2]
    assert by(components, second, first, 6).tolist() == [0, 0, 1, 0, 2, 2]


@pytest.mark.parametrize("seed", range(3))
def test_the_plain_loop_gives_scipys_components(seed):
    for first, second, count in graphs(seed):
        np.testing.assert_array_equal(
            by(components, first, second, count), scipys(first, second, count)
        )


@pytest.mark.skipif(_jit(components) is None, reason="numba is not installed (the fast extra)")
def test_the_compiled_loop_gives_scipys_components():
    compiled = _jit(components)
    for first, second, count in graphs(7):
        np.testing.assert_array_equal(
            by(compiled, first, second, count), scipys(first, second, count)
        )


def test_the_loop_is_taken_once_scipy_has_joined_its_break_even(monkeypatch):
    """Automatic: scipy's components count their edges until the break-even, then the loop
    (where numba is installed) for good, the same components either way; PQSR_COMPILED=0:
    never."""
    first, second, count = graphs(2)[-1]
    fresh_rule(monkeypatch, COMPONENTS, 2 * len(first))
    expected = _components(first, second, count)
    assert COMPONENTS._numpy_work == len(first) and COMPONENTS.chosen() is None
    _components(first, second, count)
    assert (COMPONENTS.chosen() is not None) == (_jit(components) is not None)
    np.testing.assert_array_equal(_components(first, second, count), expected)
    monkeypatch.setenv("PQSR_COMPILED", "0")
    assert COMPONENTS.chosen() is None
    assert compiled_graph.BREAK_EVEN_EDGES > 0


def regrown_by(loop, patch: np.ndarray, first: np.ndarray, second: np.ndarray, rings: int):
    grown = np.empty(len(patch), dtype=np.int64)
    loop(patch.astype(np.int64), first.astype(np.int64), second.astype(np.int64), rings, grown)
    return grown


def labelled(seed: int, count: int) -> np.ndarray:
    """Labels 0-5 on a fifth of ``count`` nodes, -1 on the rest."""
    rng = np.random.default_rng(seed)
    return np.where(rng.random(count) < 0.2, rng.integers(0, 6, count), -1)


@pytest.mark.parametrize("rings", [1, 3, 20])
def test_the_plain_regrowing_loop_is_numpys(monkeypatch, rings):
    monkeypatch.setenv("PQSR_COMPILED", "0")
    for k, (first, second, count) in enumerate(graphs(4)):
        patch = labelled(k, count)
        expected = _regrow(patch, first, second, rings)
        np.testing.assert_array_equal(regrown_by(regrow, patch, first, second, rings), expected)
    patch = np.array([7, -1, -1, -1, -1, -1, 3, -1, -1, -1, -1, -1])  # test_surfaces' by hand
    first = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 10])
    second = np.array([1, 2, 3, 4, 5, 6, 7, 8, 9, 11])
    grown = regrown_by(regrow, patch, first, second, 2)
    assert grown.tolist() == [7, 7, 7, -1, 3, 3, 3, 3, 3, -1, -1, -1]


@pytest.mark.skipif(_jit(regrow) is None, reason="numba is not installed (the fast extra)")
def test_the_compiled_regrowing_loop_is_numpys(monkeypatch):
    monkeypatch.setenv("PQSR_COMPILED", "0")
    compiled = _jit(regrow)
    for k, (first, second, count) in enumerate(graphs(8)):
        patch = labelled(k, count)
        expected = _regrow(patch, first, second, 20)
        np.testing.assert_array_equal(regrown_by(compiled, patch, first, second, 20), expected)


def test_regrowing_is_taken_once_numpy_has_regrown_its_break_even(monkeypatch):
    first, second, count = graphs(2)[-1]
    patch = labelled(0, count)
    fresh_rule(monkeypatch, REGROWING, 2 * len(first))
    expected = _regrow(patch, first, second, 20)
    assert REGROWING._numpy_work == len(first) and REGROWING.chosen() is None
    _regrow(patch, first, second, 20)
    assert (REGROWING.chosen() is not None) == (_jit(regrow) is not None)
    np.testing.assert_array_equal(_regrow(patch, first, second, 20), expected)


def with_edges(monkeypatch: pytest.MonkeyPatch, loop) -> None:
    """_neighbour_edges takes ``loop`` (None: numpy's passes)."""
    monkeypatch.delenv("PQSR_COMPILED", raising=False)
    if loop is None:
        monkeypatch.setenv("PQSR_COMPILED", "0")
    monkeypatch.setattr(EDGES, "_compiled", [loop])


def rough_image(seed: int, h: int = 23, w: int = 31) -> tuple[np.ndarray, ...]:
    """Points of a rough surface with holes (NaN), step limits about its steps, nodes."""
    rng = np.random.default_rng(seed)
    channels = np.cumsum(rng.normal(0.0, 0.002, (3, h, w)), axis=2)
    channels[:, rng.random((h, w)) < 0.2] = np.nan
    squared_limit = rng.uniform(0.0, 0.004, (h, w)) ** 2
    node = rng.permutation(h * w).reshape(h, w)
    return channels, squared_limit, node


def test_edges_by_hand(monkeypatch):
    """Two rows of three pixels 1 cm apart, a limit of 1.2 cm everywhere: the right, down and
    down-right neighbours of each pixel are edges but the diagonals (1.41 cm) are not; a
    hole (NaN) makes none, and a pixel's own limit decides its edges."""
    x, y = np.meshgrid([0.0, 0.01, 0.02], [0.0, 0.01])
    channels = np.stack([x, y, np.ones_like(x)])
    squared_limit = np.full((2, 3), 0.012**2)
    node = np.arange(6).reshape(2, 3)
    for loop in (None, neighbour_edges):
        with_edges(monkeypatch, loop)
        first, second = _neighbour_edges(channels, squared_limit, node)
        assert list(zip(first.tolist(), second.tolist(), strict=True)) == [
            (0, 1),
            (1, 2),
            (3, 4),
            (4, 5),
            (0, 3),
            (1, 4),
            (2, 5),
        ]
        holed = channels.copy()
        holed[:, 0, 1] = np.nan
        tight = squared_limit.copy()
        tight[1, 1] = 0.009**2  # pixel 4 (the first of its right pair) reaches no one
        first, second = _neighbour_edges(holed, tight, node)
        assert list(zip(first.tolist(), second.tolist(), strict=True)) == [(3, 4), (0, 3), (2, 5)]


@pytest.mark.parametrize("seed", range(4))
def test_the_plain_edges_loop_gives_numpys_edges(monkeypatch, seed):
    image = rough_image(seed)
    with_edges(monkeypatch, None)
    expected = _neighbour_edges(*image)
    assert len(expected[0]) > 0
    with_edges(monkeypatch, neighbour_edges)
    for got, want in zip(_neighbour_edges(*image), expected, strict=True):
        np.testing.assert_array_equal(got, want)


@pytest.mark.skipif(_jit(neighbour_edges) is None, reason="numba is not installed")
def test_the_compiled_edges_loop_gives_numpys_edges(monkeypatch):
    for seed in range(4, 8):
        image = rough_image(seed, 61, 47)
        with_edges(monkeypatch, None)
        expected = _neighbour_edges(*image)
        with_edges(monkeypatch, _jit(neighbour_edges))
        for got, want in zip(_neighbour_edges(*image), expected, strict=True):
            np.testing.assert_array_equal(got, want)


def test_the_edges_loop_is_taken_once_numpy_has_tested_its_break_even(monkeypatch):
    image = rough_image(9)
    h, w = image[1].shape
    fresh_rule(monkeypatch, EDGES, 2 * len(NEIGHBOURS) * h * w)
    expected = _neighbour_edges(*image)
    assert EDGES._numpy_work == len(NEIGHBOURS) * h * w and EDGES.chosen() is None
    _neighbour_edges(*image)
    assert (EDGES.chosen() is not None) == (_jit(neighbour_edges) is not None)
    for got, want in zip(_neighbour_edges(*image), expected, strict=True):
        np.testing.assert_array_equal(got, want)
    assert compiled_graph.BREAK_EVEN_PAIRS > 0


@pytest.mark.skipif(_jit(components) is None, reason="numba is not installed (the fast extra)")
def test_a_cloud_is_segmented_the_same_with_the_compiled_loops_as_without(monkeypatch):
    from test_surfaces import _rendered_desk

    from pqsr.segmentation.objects import segment_cloud

    cloud, _, _ = _rendered_desk()
    monkeypatch.setenv("PQSR_COMPILED", "0")
    expected = segment_cloud(cloud)
    monkeypatch.setenv("PQSR_COMPILED", "1")
    compiled = segment_cloud(cloud)
    np.testing.assert_array_equal(compiled.labels, expected.labels)
    np.testing.assert_array_equal(compiled.parts, expected.parts)
    assert expected.n_segments == 4
