"""The seven relations of a tile of pairs in one compiled pass (the optional ``fast`` extra).

:func:`pqsr.relations.qualitative.weighted_relations` sums the relations of a large scene a
tile of ``TILE x TILE`` pairs at a time. In numpy each relation is a chain of whole-tile
passes (an outer difference, a square, a division, a square root, a clip, a mask), a few dozen
in all, each reading and writing the tile; :func:`relation_tile` computes every relation of a
pair while its numbers are in registers. It is plain Python, the same arithmetic in the same
order as the numpy relations of :mod:`pqsr.relations.pairs` and
:mod:`pqsr.relations.qualitative`, so its values are theirs (bit for bit on upright boxes; a
tilted reference's local coordinates may round in the last place otherwise, where numpy takes
them from a matrix product); numba, where installed, compiles it
(:mod:`pqsr.core.compiled`).

It is used only for scenes of more than one tile, and only once a process has spent in numpy's
tiles a few times what numba's import and the cached code's load cost (on a fresh install the
first compilation too, once), which is many single re-rankings of a thousand objects in numpy
(docs/results.md, "Re-ranking speed", has the figures and the command). ``PQSR_COMPILED=1``
takes it at once, ``0`` never.

Each inner loop below walks one row of the tile over the references for one or two
relations: a loop that writes fewer arrays is one the compiler turns into vector
instructions, which it does not for one loop writing all seven.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from ..core.compiled import CompiledLoop
from .pairs import Boxes

if TYPE_CHECKING:
    from .qualitative import RelationParams

COMPILED_RELATIONS = ("near", "above", "on", "leftOf", "rightOf", "behind", "inFrontOf")
"""The relations :func:`relation_tile` computes, in the order of its output."""

BINARY = 3
"""``near``, ``above`` and ``on`` are the first three: what a tile across the diagonal needs
(the other four are the transposes of this tile's)."""


def relation_tile(
    T: np.ndarray,
    S: np.ndarray,
    consts: np.ndarray,
    literal: bool,
    pair_scale: bool,
    out: np.ndarray,
) -> None:
    """Every relation of every (target, reference) pair of a tile, written into ``out``.

    Parameters
    ----------
    T : ndarray of shape (7, m)
        The targets' columns (:func:`target_columns`).
    S : ndarray of shape (22, n)
        The references' columns (:func:`reference_columns`).
    consts : ndarray of shape (5,)
        ``near``'s area factor (``k_near^2 / 2``, or ``1 / 2`` for the literal variant),
        ``1 / lambda``, the projective scale's factor (``xi / 2`` for the pair scale, ``xi``
        for the reference's), 1 and 0, in the tiles' float type so that float32 stays
        float32.
    literal : bool
        ``near``'s literal variant (``v^2 = d^2 / (A^3 / 2)``).
    pair_scale : bool
        Projective separations over the pair's mean width (else the reference's width).
    out : ndarray of shape (3, m, n) or (7, m, n)
        The relations in :data:`COMPILED_RELATIONS` order; with three planes only the binary
        ones are computed.
    """
    m, n = T.shape[1], S.shape[1]
    factor, inverse_lam, scale_factor = consts[0], consts[1], consts[2]
    one, zero = consts[3], consts[4]
    sx, sy, sz, sw, sa, half_w, half_h, half_d = S[0], S[1], S[2], S[3], S[4], S[5], S[6], S[7]
    a00, a10, a20, a01, a11, a21, a02, a12, a22 = (
        S[8],
        S[9],
        S[10],
        S[11],
        S[12],
        S[13],
        S[14],
        S[15],
        S[16],
    )
    own0, own1, own2, seen0, seen1 = S[17], S[18], S[19], S[20], S[21]
    projective = out.shape[0] > BINARY
    for t in range(m):
        tx, ty, tz, tw, ta, t0, t1 = T[0, t], T[1, t], T[2, t], T[3, t], T[4, t], T[5, t], T[6, t]
        near, above, on = out[0, t], out[1, t], out[2, t]
        for s in range(n):  # Eq. 9 through Eq. 8 (PairGeometry.near_degree)
            dx, dy, rise = tx - sx[s], ty - sy[s], tz - sz[s]
            squared = rise * rise + (dx * dx + dy * dy)
            combined = ta + sa[s]
            # literal: numpy's `** 3` calls pow, which would keep this loop from vector
            # instructions; the product differs from it in the last place at most
            combined = combined * combined * combined * factor if literal else combined * factor
            near[s] = max(one - np.sqrt(squared / combined), zero)
        for s in range(n):  # Eq. 10-13 (PairGeometry.local, footprint, over_face; on)
            x = tx * a00[s] + ty * a10[s] + tz * a20[s] - own0[s]
            y = tx * a01[s] + ty * a11[s] + tz * a21[s] - own1[s]
            normal_z = a22[s]
            upright = normal_z == one
            z = tz - sz[s] if upright else tx * a02[s] + ty * a12[s] + tz * normal_z - own2[s]
            hw, hh = half_w[s], half_h[s]
            footprint = (abs(x) <= hw) & (abs(y) <= hh)
            crossable = abs(normal_z) > 1e-9
            gamma = z / -(normal_z if crossable else one)
            meets = (
                (abs(x + gamma * a20[s]) <= hw)
                & (abs(y + gamma * a21[s]) <= hh)
                & (gamma < zero)
                & crossable
            )
            over = ((z > zero) & footprint) if upright else meets
            above[s] = near[s] if over else zero
            degree = max(one - (z - half_d[s]) * inverse_lam, zero)
            on[s] = degree if (degree <= one) & footprint else zero
        if not projective:
            continue
        left, right, behind, front = out[3, t], out[4, t], out[5, t], out[6, t]
        for s in range(n):  # Eq. 14 across the viewer (leftOf, rightOf)
            scale = (tw + sw[s]) * scale_factor if pair_scale else sw[s] * scale_factor
            separation = t1 - seen1[s]
            degree = max(one - abs(separation) / scale, zero)
            left[s] = degree if separation > zero else zero
            right[s] = degree if separation < zero else zero
        for s in range(n):  # Eq. 14 along the viewer (behind, inFrontOf)
            scale = (tw + sw[s]) * scale_factor if pair_scale else sw[s] * scale_factor
            separation = t0 - seen0[s]
            degree = max(one - abs(separation) / scale, zero)
            behind[s] = degree if separation > zero else zero
            front[s] = degree if separation < zero else zero


def target_columns(boxes: Boxes, view: np.ndarray) -> np.ndarray:
    """What :func:`relation_tile` reads of its targets: ``x, y, z, w, w h`` and the centres'
    projections on the viewer's forward and left axes, as the numpy relations compute them.

    Returns
    -------
    ndarray of shape (7, m)
    """
    c, e = boxes.centres, boxes.extents
    return np.stack(
        [c[:, 0], c[:, 1], c[:, 2], e[:, 0], e[:, 0] * e[:, 1], c @ view[0], c @ view[1]]
    )


def reference_columns(boxes: Boxes, view: np.ndarray) -> np.ndarray:
    """What :func:`relation_tile` reads of its references: centre, ``w``, ``w h``, half
    extents, the rotation's nine entries by column, ``s_p . s_axis_i`` and the projections.

    Returns
    -------
    ndarray of shape (22, n)
    """
    c, e, rotations = boxes.centres, boxes.extents, boxes.rotations
    own = (c[:, :, None] * rotations).sum(axis=1)  # as PairGeometry.local computes it
    axes = [rotations[:, row, column] for column in range(3) for row in range(3)]
    return np.stack(
        [
            c[:, 0],
            c[:, 1],
            c[:, 2],
            e[:, 0],
            e[:, 0] * e[:, 1],
            e[:, 0] / 2.0,
            e[:, 1] / 2.0,
            e[:, 2] / 2.0,
            *axes,
            own[:, 0],
            own[:, 1],
            own[:, 2],
            c @ view[0],
            c @ view[1],
        ]
    )


def constants(params: RelationParams, dtype: np.dtype[np.floating]) -> np.ndarray:
    """The ``consts`` of :func:`relation_tile` for these parameters, in ``dtype``."""
    literal = params.near_variant == "literal"
    factor = 0.5 if literal else params.k_near**2 / 2.0
    scale = params.xi / 2.0 if params.projective_scale == "pair" else params.xi
    return np.array([factor, 1.0 / params.lam, scale, 1.0, 0.0], dtype=dtype)


Kernel = Callable[[np.ndarray, np.ndarray, np.ndarray, bool, bool, np.ndarray], None]

BREAK_EVEN_VALUES = 2**29
"""Relation values (a tile's pairs for each relation computed) that numpy's tiles compute
before the kernel is taken: chosen as about four times numba's import and the cached kernel's
load, in numpy's time a value (``benchmarks/bench_relations.py`` and docs/results.md)."""

RELATION_TILE: CompiledLoop[Kernel] = CompiledLoop(relation_tile, BREAK_EVEN_VALUES)
""":func:`relation_tile` and the rule that takes it (:class:`pqsr.core.compiled.CompiledLoop`):
a command that re-ranks one desk, or one scene of ten thousand objects, never pays numba's
load near its end; a process that keeps re-ranking a robot's map takes the
kernel within a few seconds and keeps it (sooner where a compiled loop, the segmentation's,
has already run: its ``own_share``)."""
