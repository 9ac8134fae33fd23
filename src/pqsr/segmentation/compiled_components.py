"""Connected components of an edge list as one compiled loop (union-find).

The grid segmentation joins each pixel to its neighbours on the same surface and takes the
connected components of that graph as the patches (:mod:`pqsr.segmentation.surfaces`, step
3): some hundred thousand edges a frame. scipy finds them after building a sparse matrix of
the edges and converting it (``coo_matrix``, then ``connected_components`` on its CSR form),
which is most of the cost. :func:`components` finds the same components, numbered the same
way, in one pass over the edges: each node points towards a root, the smallest node of its
component (the larger of two roots is hung under the smaller, paths are halved as they are
walked), and the roots are numbered in node order, as scipy numbers its components (by their
smallest node). numba compiles it where installed (the ``fast`` extra), and
:data:`COMPONENTS` takes it once a process has joined about four times numba's load's worth of
edges in scipy (:mod:`pqsr.core.compiled`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..core.compiled import CompiledLoop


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


ComponentsLoop = Callable[[np.ndarray, np.ndarray, int, np.ndarray], None]

BREAK_EVEN_EDGES = 2**27
"""Edges joined by scipy before the compiled loop is taken: about four times numba's import
and the cached loop's load in scipy's time an edge (docs/results.md, "Segmentation on labelled
Kinect clouds"), a thousand frames or so."""

COMPONENTS: CompiledLoop[ComponentsLoop] = CompiledLoop(components, BREAK_EVEN_EDGES)
""":func:`components` and the rule that takes it (:class:`pqsr.core.compiled.CompiledLoop`)."""
