"""The geometry of (target, reference) pairs that every relation is computed from.

A relation (:mod:`pqsr.relations.qualitative`) is a function of a :class:`PairGeometry`: every
target of a block with every reference, each intermediate an array of shape ``(k_t, k_s)``
computed once, on first use, in the boxes' float type, and written to a :class:`Scratch` when
the caller walks many tiles of pairs. :class:`Bounds` summarises a group of boxes, so that a
relation can tell that it is 0 between two groups without computing a pair
(:attr:`pqsr.relations.qualitative.Relation.vanishes`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import cached_property
from typing import TYPE_CHECKING, NamedTuple, cast

import numpy as np

from ..core.scene import Scene

if TYPE_CHECKING:
    from .qualitative import RelationParams


class Boxes(NamedTuple):
    """The arrays every relation is computed from: k oriented boxes.

    Attributes
    ----------
    centres : ndarray of shape (k, 3)
    rotations : ndarray of shape (k, 3, 3)
        ``R_world_object`` of each box.
    extents : ndarray of shape (k, 3)
        ``(w, h, d)`` of each box.
    """

    centres: np.ndarray
    rotations: np.ndarray
    extents: np.ndarray

    @classmethod
    def of(cls, scene: Scene) -> Boxes:
        """The boxes of a scene's objects, in scene order."""
        return cls(scene.centres, scene.rotations, scene.extents)

    def take(self, indices: Sequence[int] | np.ndarray | slice) -> Boxes:
        """A subset of the boxes (a slice is a view, without a copy)."""
        if isinstance(indices, slice):
            return Boxes(self.centres[indices], self.rotations[indices], self.extents[indices])
        # np.take gathers rows several times faster than fancy indexing does
        return Boxes(*(np.take(a, indices, axis=0) for a in self))

    def astype(self, dtype: type) -> Boxes:
        """The boxes in another float type (no copy when they already are)."""
        return Boxes(*(np.asarray(a, dtype=dtype) for a in self))


def normalise(
    v: np.ndarray,
    holds: np.ndarray | None = None,
    out: np.ndarray | None = None,
    nonnegative: bool = False,
) -> np.ndarray:
    """Eq. 8: ``1 - v`` where the condition holds and ``0 <= v <= 1``, else 0.

    Every relation turns its raw measure into a degree through this function.

    Parameters
    ----------
    v : ndarray of shape (k_t, k_s)
        Raw measure of the relation for each (target, reference) pair.
    holds : ndarray of bool, same shape, optional
        Where the relation's condition is met; everywhere by default.
    out : ndarray, same shape, optional
        Where to write the result (``v`` itself, to save memory on large scenes).
    nonnegative : bool, default False
        ``v`` is known to be ``>= 0`` (a distance, an absolute separation), so the test for
        ``v < 0`` is skipped: the same result, one pass less.

    Returns
    -------
    ndarray of the shape of ``v``
        Degrees in [0, 1], of ``v``'s float type.

    Examples
    --------
    >>> normalise(np.array([[0.0, 0.25], [1.5, 0.5]]), np.array([[1, 1], [1, 0]], bool)).tolist()
    [[1.0, 0.75], [0.0, 0.0]]
    """
    # Branch-free where it matters: 1 - v is in [0, 1] exactly when v is; below 0 (v > 1, the
    # common case far from the reference) it is clipped, above 1 (v < 0, rare) it is zeroed.
    degree = np.subtract(1.0, v, out=out)
    np.maximum(degree, 0.0, out=degree)
    if nonnegative:
        keep = holds
    else:  # one product by the mask and the condition together: a masked write is slower
        keep = np.less_equal(degree, 1.0)
        if holds is not None:
            keep &= holds
    if keep is not None:
        degree *= keep
    return cast("np.ndarray", degree)


def outer(
    a: np.ndarray, b: np.ndarray, sign: float = 1.0, out: np.ndarray | None = None
) -> np.ndarray:
    """``a[i] + sign * b[j]`` for every pair (``sign`` is 1 or -1), in ``out`` or a new array.

    The same numbers as ``np.add.outer`` or ``np.subtract.outer``, bit for bit: it is the
    product of ``(a, 1)`` with ``(1, sign * b)``, whose only rounding is the one addition.
    A matrix product writes a tile of pairs faster than the ufunc's outer loop, which
    broadcasts one row at a time (``docs/results.md``, "Re-ranking speed").

    Parameters
    ----------
    a : ndarray of shape (m,)
    b : ndarray of shape (n,)
    sign : {1.0, -1.0}
    out : ndarray of shape (m, n), optional
        Of the type of ``a`` and ``b``.

    Returns
    -------
    ndarray of shape (m, n)

    Examples
    --------
    >>> outer(np.array([1.0, 2.0]), np.array([0.5, 3.0]), sign=-1.0).tolist()
    [[0.5, -2.0], [1.5, -1.0]]
    """
    dtype = np.result_type(a, b)
    left = np.empty((len(a), 2), dtype=dtype)
    left[:, 0] = a
    left[:, 1] = 1.0
    right = np.empty((2, len(b)), dtype=dtype)
    right[0] = 1.0
    np.multiply(b, sign, out=right[1])
    return np.matmul(left, right, out=out)


class Scratch:
    """Arrays reused from one tile of pairs to the next, by name.

    A tile's arrays are a few hundred kilobytes; fresh ones for every tile cost the operating
    system's fresh zeroed pages each time (more than the arithmetic on them, on a virtual
    machine twice as much), so a caller that walks many tiles hands each tile's geometry the
    same scratch. An array from here lives until the next tile asks for its name.
    """

    def __init__(self) -> None:
        self._arrays: dict[tuple[str, np.dtype[np.generic]], np.ndarray] = {}

    def __call__(
        self, name: str, shape: tuple[int, ...], dtype: np.dtype[np.generic]
    ) -> np.ndarray:
        """An uninitialised array of this shape and type, the same memory for the same name."""
        size = math.prod(shape)
        key = (name, dtype)
        backing = self._arrays.get(key)
        if backing is None or backing.size < size:
            backing = self._arrays[key] = np.empty(size, dtype=dtype)
        return backing[:size].reshape(shape)


class PairGeometry:
    """Intermediate quantities of every (target, reference) pair, each computed once.

    The relations share most of their work: ``near`` and ``above`` the same measure, ``above``
    and ``on`` the target's coordinates in the reference's frame and the footprint test, the
    four projective relations one width scale and, with ``near``, the separations along the
    viewer's axes. Each is a lazily cached array of shape ``(k_t, k_s)``.

    ``s_o^T (t_p - s_p)`` separates into a per-target and a per-reference term,
    ``t_p . s_axis - s_p . s_axis``, so the reference-frame coordinates of all pairs take three
    small matrix products instead of a ``(k_t, k_s, 3)`` array; likewise a separation along a
    viewer axis is the outer difference of the centres' projections on it.

    Parameters
    ----------
    targets, references : Boxes
    view : ndarray of shape (3, 3)
        ``R_viewer_world``.
    params : RelationParams
    scratch : Scratch, optional
        Where the arrays are written (they then live until the next geometry that shares it
        computes them); fresh arrays by default.
    """

    def __init__(
        self,
        targets: Boxes,
        references: Boxes,
        view: np.ndarray,
        params: RelationParams,
        scratch: Scratch | None = None,
    ) -> None:
        self.targets, self.references, self.view, self.params = targets, references, view, params
        self.scratch = scratch
        self.dtype = np.result_type(targets.centres, references.centres)
        self._boolean = np.dtype(bool)
        self.shape = (len(targets.centres), len(references.centres))
        self._separations: dict[int, np.ndarray] = {}
        self._projective: dict[int, np.ndarray] = {}

    def array(self, name: str, boolean: bool = False) -> np.ndarray | None:
        """Where to write the pair array ``name``: the scratch's, or None for a fresh one."""
        if self.scratch is None:
            return None
        return self.scratch(name, self.shape, self._boolean if boolean else self.dtype)

    @cached_property
    def local(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Coordinates of each target centre in each reference's frame: three (k_t, k_s).

        ``x_i = t_p . s_axis_i - s_p . s_axis_i`` is one matrix product of the targets'
        ``(t_p, 1)`` with the references' ``(s_axis_i, -s_p . s_axis_i)``. Where every
        reference is upright, ``z`` is the :attr:`rise` (the product with ``(0, 0, 1, -s_z)``
        would give the same bits).
        """
        axes = self.references.rotations  # axes[s, :, i] is the reference's axis i in the world
        own = (self.references.centres[:, :, None] * axes).sum(axis=1)  # s_p . s_axis_i
        k_t, k_s = len(self.targets.centres), len(self.references.centres)
        lifted = np.ones((k_t, 4), dtype=self.dtype)
        lifted[:, :3] = self.targets.centres
        coordinates = []
        for i in range(2 if self.upright else 3):
            reference = np.empty((4, k_s), dtype=self.dtype)
            reference[:3] = axes[:, :, i].T
            reference[3] = -own[:, i]
            coordinates.append(np.matmul(lifted, reference, out=self.array(f"local{i}")))
        if self.upright:
            coordinates.append(self.rise)
        return cast("tuple[np.ndarray, np.ndarray, np.ndarray]", tuple(coordinates))

    @cached_property
    def upright(self) -> bool:
        """Every reference's z axis is the world's (things standing on a table)."""
        return bool(np.all(self.references.rotations[:, 2, 2] == 1.0))

    @cached_property
    def horizontal_squared(self) -> np.ndarray:
        """Squared distance between the centres in the world's horizontal plane."""
        t, s = self.targets.centres, self.references.centres
        squared = outer(t[:, 0], s[:, 0], -1.0, out=self.array("horizontal"))
        squared *= squared
        dy = outer(t[:, 1], s[:, 1], -1.0, out=self.array("dy"))
        dy *= dy
        squared += dy
        return squared

    @cached_property
    def rise(self) -> np.ndarray:
        """``t_z - s_z``: how far each target's centre is above each reference's."""
        t, s = self.targets.centres, self.references.centres
        return outer(t[:, 2], s[:, 2], -1.0, out=self.array("rise"))

    @cached_property
    def distance_squared(self) -> np.ndarray:
        """``|t_p - s_p|^2``, the horizontal part and the vertical one."""
        squared = np.multiply(self.rise, self.rise, out=self.array("distance"))
        squared += self.horizontal_squared
        return cast("np.ndarray", squared)

    def near_measure(self, out: np.ndarray | None = None) -> np.ndarray:
        """``v_near`` of Eq. 9 in the chosen variant, in ``out`` or a new array."""
        area_t = self.targets.extents[:, 0] * self.targets.extents[:, 1]
        area_s = self.references.extents[:, 0] * self.references.extents[:, 1]
        combined = outer(area_t, area_s, out=self.array("combined"))
        if self.params.near_variant == "literal":
            combined **= 3  # v^2 = d^2 / (A^2 * A / 2)
            combined *= 0.5
        else:
            combined *= self.params.k_near**2 / 2.0  # v^2 = d^2 / (k^2 A / 2)
        # a new array or out: the distance stays cached for the other relations
        squared = np.divide(self.distance_squared, combined, out=out)
        return cast("np.ndarray", np.sqrt(squared, out=squared))

    @cached_property
    def near_degree(self) -> np.ndarray:
        """Eq. 8 of ``v_near``: shared by ``near`` and ``above``."""
        measure = self.near_measure(out=self.array("near"))
        return normalise(measure, out=measure, nonnegative=True)

    @cached_property
    def footprint(self) -> np.ndarray:
        """``t_p`` lies over the face of ``s``: ``|x| <= s_w / 2`` and ``|y| <= s_h / 2``."""
        x, y, _ = self.local
        extents = self.references.extents
        half_w, half_h = extents[:, 0] / 2.0, extents[:, 1] / 2.0  # columns: (m, 2) is slow
        magnitude = np.abs(x, out=self.array("magnitude"))
        inside = np.less_equal(magnitude, half_w, out=self.array("footprint", boolean=True))
        np.abs(y, out=magnitude)
        inside &= np.less_equal(magnitude, half_h, out=self.array("inside", boolean=True))
        return cast("np.ndarray", inside)

    @cached_property
    def over_face(self) -> np.ndarray:
        """The vertical line through ``t_p`` meets the face of ``s`` above ``s`` (Eq. 11)."""
        x, y, z = self.local
        if self.upright:  # the vertical meets the face at (x, y); t is above when z > 0
            over = np.greater(z, 0.0, out=self.array("over", boolean=True))
            over &= self.footprint
            return cast("np.ndarray", over)
        axes = self.references.rotations
        normal_z = axes[:, 2, 2]
        crossable = np.abs(normal_z) > 1e-9  # a vertical line never meets a vertical face
        safe = np.where(crossable, normal_z, 1.0)
        # Meeting point of t_p + gamma e_z with the face plane: gamma = -z / n_z; in the face's
        # axes it lies at (x + gamma e_z . s_x, y + gamma e_z . s_y).
        gamma = z / -safe
        alpha = x + gamma * axes[:, 2, 0]
        eta = y + gamma * axes[:, 2, 1]
        half_w = self.references.extents[:, 0] / 2.0
        half_h = self.references.extents[:, 1] / 2.0
        return cast(
            "np.ndarray",
            (np.abs(alpha) <= half_w) & (np.abs(eta) <= half_h) & (gamma < 0.0) & crossable,
        )

    @cached_property
    def projective_scale(self) -> np.ndarray:
        """``scale * xi``: the separation at which projective relations fade out."""
        width_s = self.references.extents[:, 0]
        if self.params.projective_scale == "reference":
            return cast("np.ndarray", width_s * self.params.xi)  # broadcasts over the targets
        scale = outer(self.targets.extents[:, 0], width_s, out=self.array("scale"))
        scale *= self.params.xi / 2.0
        return scale

    def separation(self, axis: int) -> np.ndarray:
        """``(c_o t_p) - (c_o s_p)`` along a viewer axis (0 forward, 1 left)."""
        if axis not in self._separations:
            direction = self.view[axis]
            self._separations[axis] = outer(
                self.targets.centres @ direction,
                self.references.centres @ direction,
                -1.0,
                out=self.array(f"separation{axis}"),
            )
        return self._separations[axis]

    def projective_degree(self, axis: int) -> np.ndarray:
        """Eq. 14's degree for the separation along ``axis``, before its side is chosen."""
        if axis not in self._projective:
            v = np.abs(self.separation(axis), out=self.array(f"projective{axis}"))
            v /= self.projective_scale
            self._projective[axis] = normalise(v, out=v, nonnegative=True)
        return self._projective[axis]

    def side(self, axis: int, sign: float) -> np.ndarray:
        """Where the separation along ``axis`` is positive (``sign > 0``) or negative."""
        test = np.greater if sign > 0 else np.less
        return cast(
            "np.ndarray",
            test(self.separation(axis), 0.0, out=self.array("side", boolean=True)),
        )


Point = tuple[float, float, float]
"""Three coordinates as Python floats: the bound tests run on each pair of groups, where a
numpy call on three numbers costs more than the arithmetic."""


class Bounds(NamedTuple):
    """What bounds the relations between a group of boxes and another.

    Attributes
    ----------
    low, high : tuple of 3 floats
        The smallest and largest centre coordinates in the world.
    view_low, view_high : tuple of 3 floats
        The same along the viewer's axes (``R_viewer_world @ centre``).
    area : float
        The largest footprint ``w * h``.
    width : float
        The largest ``w``.
    reach : float
        The largest :func:`footprint_reach`.
    """

    low: Point
    high: Point
    view_low: Point
    view_high: Point
    area: float
    width: float
    reach: float

    @classmethod
    def of(cls, boxes: Boxes, view: np.ndarray, params: RelationParams) -> Bounds:
        """The bounds of a non-empty group of boxes."""
        centres = np.asarray(boxes.centres, dtype=float)
        seen = centres @ np.asarray(view, dtype=float).T
        extents = np.asarray(boxes.extents, dtype=float)

        def point(values: np.ndarray) -> Point:
            x, y, z = values.tolist()
            return (x, y, z)

        return cls(
            point(centres.min(axis=0)),
            point(centres.max(axis=0)),
            point(seen.min(axis=0)),
            point(seen.max(axis=0)),
            float(np.max(extents[:, 0] * extents[:, 1])),
            float(np.max(extents[:, 0])),
            float(np.max(footprint_reach(boxes, params))),
        )


def gap(
    low_a: Sequence[float], high_a: Sequence[float], low_b: Sequence[float], high_b: Sequence[float]
) -> list[float]:
    """Per axis, the least distance between a point of one interval and one of the other.

    Examples
    --------
    >>> gap((0.0, 0.0), (1.0, 1.0), (3.0, 0.5), (4.0, 2.0))
    [2.0, 0.0]
    """
    axes = zip(low_a, high_a, low_b, high_b, strict=True)
    return [max(0.0, la - hb, lb - ha) for la, ha, lb, hb in axes]


def footprint_reach(references: Boxes, params: RelationParams) -> np.ndarray:
    """How far from each reference's centre, horizontally, a target over its face can be.

    ``on`` holds only where the target's centre lies over the reference's face. Over an
    upright face the vertical through ``t_p`` meets it within its half diagonal
    ``sqrt(w^2 + h^2) / 2``; over a tilted one the centre may also rise ``d / 2 + lambda``
    along the face's normal, which leans sideways, so the reach is the half diagonal of the
    face and that height together.

    Returns
    -------
    ndarray of shape (k_s,)
        Metres.
    """
    half = np.asarray(references.extents, dtype=float) / 2.0
    squared = half[:, 0] ** 2 + half[:, 1] ** 2
    tilted = np.asarray(references.rotations)[:, 2, 2] != 1.0
    squared = np.where(tilted, squared + (half[:, 2] + params.lam) ** 2, squared)
    return np.asarray(np.sqrt(squared))
