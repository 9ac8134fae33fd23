"""The grid segmentation's passes over its pixel graph as compiled loops: its edges (the
neighbouring pixels on one surface), connected components (union-find) and regrowing (a
breadth-first search ring by ring).

The grid segmentation joins each pixel to its neighbours on the same surface and takes the
connected components of that graph as the patches, then regrows the pixels left out along
the same edges (:mod:`pqsr.segmentation.surfaces`, steps 3 and 4): some hundred thousand
edges a frame. scipy finds the components after building a sparse matrix of the edges and
converting it, which is most of the cost; numpy regrows by sorting each ring's candidates.
:func:`components` finds the same components, numbered the same way, in one pass over the
edges: each node points towards a root, the smallest node of its component (the larger of
two roots is hung under the smaller, paths are halved as they are walked), and the roots are
numbered in node order, as scipy numbers its components (by their smallest node).
:func:`regrow` follows the rule of ``surfaces._regrow`` edge by edge, and
:func:`neighbour_edges` tests each pair of neighbouring pixels in one pass where numpy makes
a dozen passes of each offset's images. numba compiles them where installed (the ``fast``
extra), and :data:`EDGES`, :data:`COMPONENTS` and :data:`REGROWING` take them once a process
has done about four times numba's load's worth of such work in scipy and numpy
(:mod:`pqsr.core.compiled`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..core.compiled import CompiledLoop
from .compiled_folds import NEIGHBOUR_COLUMNS, NEIGHBOUR_ROWS


def components(first: np.ndarray, second: np.ndarray, count: int, out: np.ndarray) -> None:
    """Write the connected component of each of ``count`` nodes joined by edges
    ``(first[e], second[e])`` into ``out``: ``0 .. m - 1``, numbered by each component's
    smallest node (as ``scipy.sparse.csgraph.connected_components`` numbers them).

    Parameters
    ----------
    first, second : ndarray of int64, shape (e,)
        The edges' ends, nodes ``0 .. count - 1``.
    count : int
    out : ndarray of int64, shape (count,)
    """
    parent = np.arange(count)
    for e in range(len(first)):
        a = first[e]
        while parent[a] != a:  # to its root, halving the path
            parent[a] = parent[parent[a]]
            a = parent[a]
        b = second[e]
        while parent[b] != b:
            parent[b] = parent[parent[b]]
            b = parent[b]
        if a < b:  # the smaller root stays a root: every root is its component's least node
            parent[b] = a
        elif b < a:
            parent[a] = b
    number = 0
    for v in range(count):
        root = v
        while parent[root] != root:
            root = parent[root]
        if root == v:
            out[v] = number
            number += 1
        else:
            out[v] = out[root]  # root < v: numbered already


def regrow(
    patch: np.ndarray, first: np.ndarray, second: np.ndarray, rings: int, grown: np.ndarray
) -> None:
    """Write ``patch`` into ``grown`` with each unlabelled node (-1) given the label of the
    nearest labelled node, in hops along the edges ``(first[e], second[e])``, within
    ``rings`` hops: ring by ring, every unlabelled node with a neighbour labelled in an
    earlier ring takes the smallest of those neighbours' labels.

    Parameters
    ----------
    patch : ndarray of int64, shape (n,)
        A label ``>= 0`` or -1 for each node.
    first, second : ndarray of int64, shape (e,)
    rings : int
    grown : ndarray of int64, shape (n,)
    """
    n = len(patch)
    for v in range(n):
        grown[v] = patch[v]
    # Each edge into an unlabelled node, tail -> head, kept while its head is unlabelled.
    heads = np.empty(2 * len(first), dtype=np.int64)
    tails = np.empty(2 * len(first), dtype=np.int64)
    m = 0
    for e in range(len(first)):
        a, b = first[e], second[e]
        if patch[a] < 0:
            heads[m], tails[m] = a, b
            m += 1
        if patch[b] < 0:
            heads[m], tails[m] = b, a
            m += 1
    best = np.full(n, -1, dtype=np.int64)  # this ring's smallest label reaching each head
    for _ in range(rings):
        reached = False
        for e in range(m):  # labels as the ring before left them: grown is not written here
            label = grown[tails[e]]
            if label >= 0:
                head = heads[e]
                if best[head] < 0 or label < best[head]:
                    best[head] = label
                reached = True
        if not reached:
            break
        kept = 0
        for e in range(m):
            head = heads[e]
            if best[head] >= 0:
                grown[head] = best[head]
            else:
                heads[kept], tails[kept] = head, tails[e]
                kept += 1
        m = kept


def neighbour_edges(
    channels: np.ndarray,
    squared_limit: np.ndarray,
    node: np.ndarray,
    first: np.ndarray,
    second: np.ndarray,
    count: np.ndarray,
) -> None:
    """Write the graph's edges: each pair of 8-neighbouring pixels whose points lie closer
    than the step limit of the first, the offsets of :data:`NEIGHBOUR_ROWS` and
    :data:`NEIGHBOUR_COLUMNS` in turn, each in row-major order of its first pixel (as
    ``surfaces._neighbour_edges`` finds them with numpy).

    Parameters
    ----------
    channels : ndarray of shape (3, h, w)
        The points, C-contiguous, NaN where there is none (no edge then: NaN compares false).
    squared_limit : ndarray of shape (h, w)
        The squared step limit of each pixel.
    node : ndarray of int64, shape (h, w)
        The graph's node of each pixel.
    first, second : ndarray of int64, shape (4 h w,)
        Filled from the start with the edges' nodes.
    count : ndarray of int64, shape (1,)
        Set to the number of edges written.
    """
    h, w = squared_limit.shape
    edges = 0
    for d in range(4):
        rows, cols = NEIGHBOUR_ROWS[d], NEIGHBOUR_COLUMNS[d]
        c0, c1 = (0, w - cols) if cols >= 0 else (1, w)
        for r in range(h - rows):
            rb = r + rows
            for c in range(c0, c1):
                cb = c + cols
                g0 = channels[0, r, c] - channels[0, rb, cb]
                g1 = channels[1, r, c] - channels[1, rb, cb]
                g2 = channels[2, r, c] - channels[2, rb, cb]
                if g0 * g0 + g1 * g1 + g2 * g2 < squared_limit[r, c]:
                    first[edges] = node[r, c]
                    second[edges] = node[rb, cb]
                    edges += 1
    count[0] = edges


ComponentsLoop = Callable[[np.ndarray, np.ndarray, int, np.ndarray], None]
RegrowLoop = Callable[[np.ndarray, np.ndarray, np.ndarray, int, np.ndarray], None]

BREAK_EVEN_EDGES = 2**27
"""Edges joined by scipy (or regrown along by numpy) before each compiled loop is taken:
about four times numba's import and the cached loop's load in their time an edge
(docs/results.md, "Segmentation on labelled Kinect clouds"), a thousand frames or so."""

COMPONENTS: CompiledLoop[ComponentsLoop] = CompiledLoop(components, BREAK_EVEN_EDGES)
""":func:`components` and the rule that takes it (:class:`pqsr.core.compiled.CompiledLoop`)."""

REGROWING: CompiledLoop[RegrowLoop] = CompiledLoop(regrow, BREAK_EVEN_EDGES)
""":func:`regrow` and the rule that takes it."""

EdgesLoop = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray], None]

BREAK_EVEN_PAIRS = 2**29
"""Neighbouring pixel pairs (four for each pixel of a region's box) numpy tests for an edge
before the compiled loop is taken: about four times numba's import and the cached loop's load
in numpy's time a pair (a dozen passes, some 4 ns), a couple of thousand Kinect frames."""

EDGES: CompiledLoop[EdgesLoop] = CompiledLoop(neighbour_edges, BREAK_EVEN_PAIRS)
""":func:`neighbour_edges` and the rule that takes it."""
