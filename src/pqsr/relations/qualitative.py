"""The seven probabilistic qualitative spatial relations of the paper (Eq. 8-14).

Each relation is a pure, vectorised function of a :class:`PairGeometry` (targets' and
references' boxes, the viewer's rotation and the parameters, with the intermediates the
relations share computed once) that returns a ``(k_t, k_s)`` array whose entry ``[t, s]`` is the
degree in [0, 1] to which target ``t`` stands in the relation to reference ``s``. All of them
are listed once, in :data:`RELATIONS`. :func:`compute_relations` stacks them for a scene (an
object is not related to itself: the diagonal is 0), :func:`weighted_relations` gives
``sum_s r(t, s) W[s]`` for large scenes without the ``(R, k, k)`` tensor, and
:func:`relation_values` is the entry point for a :class:`pqsr.core.scene.Scene`.

Reading of the formulas (``docs/method.md``):

* Eq. 8 turns a raw measure ``v`` into a degree ``1 - v`` when ``0 <= v <= 1`` and 0 otherwise;
  where a relation's condition fails the degree is 0.
* ``near``: ``A = s_w s_h + t_w t_h``. The default ("scaled") is the dimensionless
  ``v = |t_p - s_p| / (k_near sqrt(A / 2))``; the paper's printed formula
  ``v = (|t_p - s_p| / A) / sqrt(A / 2)`` is the "literal" variant.
* ``above``: the vertical line through ``t_p`` meets the reference face of ``s`` within
  ``|x| <= s_w/2, |y| <= s_h/2`` and ``t_p`` lies higher than that meeting point (for a
  horizontal face, higher than ``s_p``); then ``v = v_near``.
* ``on``: ``z`` is the height of ``t_p`` over the top face of ``s`` in ``s``'s frame (the top is
  ``s_p`` moved up by ``s_d / 2``; for a plane patch with ``d = 0`` it is ``s_p``). It holds when
  ``0 <= z <= lambda`` and ``t_p`` lies over the face; then ``v = z / lambda``.
* ``leftOf`` / ``rightOf``: in the viewer frame, ``t`` has the larger / smaller y;
  ``v = |dy| / (scale * xi)``. ``behind`` / ``inFrontOf``: the same on the viewer x axis,
  ``t`` farther / nearer than ``s``.

The one choice of ours beyond ``docs/method.md`` is ``scale`` for the projective relations. The
paper divides by the reference's width ``s_w`` ("reference"), so ``leftOf(t, s)`` and
``rightOf(s, t)`` get different degrees for the same two objects, and a mouse can be clearly
right of a keyboard while the keyboard is not at all left of the mouse. The default ("pair")
uses the mean width ``(s_w + t_w) / 2``, which makes every mirror pair exact:
``leftOf[t, s] == rightOf[s, t]`` and ``behind[t, s] == inFrontOf[s, t]``.
:meth:`RelationParams.paper` gives the paper's reading.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, fields
from functools import cached_property
from typing import Literal, NamedTuple, cast

import numpy as np

from ..core.scene import Scene, Viewpoint

NearVariant = Literal["scaled", "literal"]
ProjectiveScale = Literal["pair", "reference"]


@dataclass(frozen=True)
class RelationParams:
    """Parameters of the relations, with their defaults.

    Parameters
    ----------
    k_near : float, default 3.0
        Scale of the "scaled" near: two objects are near to a degree while their centres are
        less than ``k_near * sqrt(A / 2)`` apart (for a keyboard and a mouse about 0.6 m).
    near_variant : {"scaled", "literal"}, default "scaled"
        Which reading of Eq. 9 ``near`` and ``above`` use (see the module docstring).
    lam : float, default 0.3
        ``lambda`` of Eq. 12-13, metres: the largest height of the target's centre over the
        reference's top for ``on`` to hold. 0.3 m keeps a desk monitor's centre on the table.
    xi : float, default 2.0
        ``xi`` of Eq. 14: projective relations fade out at ``xi`` widths of separation.
    projective_scale : {"pair", "reference"}, default "pair"
        The width that projective separations are divided by: the mean of both objects'
        widths (symmetric) or the reference's width (the paper's).

    Examples
    --------
    >>> RelationParams(xi=3.0).xi
    3.0
    """

    k_near: float = 3.0
    near_variant: NearVariant = "scaled"
    lam: float = 0.3
    xi: float = 2.0
    projective_scale: ProjectiveScale = "pair"

    def __post_init__(self) -> None:
        for name in ("k_near", "lam", "xi"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"relation parameter {name} must be a number; got {value!r}")
            if not 1e-6 <= value <= 1e12:  # scale factors near 1; far beyond, measures overflow
                raise ValueError(
                    f"relation parameter {name} must be in [1e-6, 1e12]; got {value!r}"
                )
            object.__setattr__(self, name, float(value))
        if self.near_variant not in ("scaled", "literal"):
            raise ValueError(
                f"near_variant must be 'scaled' or 'literal'; got {self.near_variant!r}"
            )
        if self.projective_scale not in ("pair", "reference"):
            raise ValueError(
                f"projective_scale must be 'pair' or 'reference'; got {self.projective_scale!r}"
            )

    @classmethod
    def paper(cls, **overrides: object) -> RelationParams:
        """The paper's reading as ``docs/method.md`` fixes it: projective scale by ``s_w``."""
        return cls(**{"projective_scale": "reference", **overrides})  # type: ignore[arg-type]

    @classmethod
    def from_dict(cls, values: dict[str, object]) -> RelationParams:
        """Build from a mapping, rejecting unknown names with a message that lists the known."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown relation parameter(s) {unknown}; known: {sorted(known)}")
        return cls(**values)  # type: ignore[arg-type]

    def to_dict(self) -> dict[str, object]:
        """The parameters as a JSON-ready mapping."""
        return asdict(self)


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

    def take(self, indices: Sequence[int] | np.ndarray) -> Boxes:
        """A subset of the boxes."""
        return Boxes(self.centres[indices], self.rotations[indices], self.extents[indices])


def normalise(
    v: np.ndarray, holds: np.ndarray | None = None, out: np.ndarray | None = None
) -> np.ndarray:
    """Eq. 8: ``1 - v`` where the condition holds and ``0 <= v <= 1``, else 0.

    Every relation turns its raw measure into a degree through this function.

    Parameters
    ----------
    v : ndarray of shape (k_t, k_s)
        Raw measure of the relation for each (target, reference) pair.
    holds : ndarray of bool, shape (k_t, k_s), optional
        Where the relation's condition is met; everywhere by default.
    out : ndarray of shape (k_t, k_s), optional
        Where to write the result (``v`` itself, to save memory on large scenes).

    Returns
    -------
    ndarray of shape (k_t, k_s)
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
    np.copyto(degree, 0.0, where=degree > 1.0)
    if holds is not None:
        degree *= holds
    return cast("np.ndarray", degree)


class PairGeometry:
    """Intermediate quantities of every (target, reference) pair, each computed once.

    The relations share most of their work: ``near`` and ``above`` the same measure, ``above``
    and ``on`` the target's coordinates in the reference's frame and the footprint test, the
    four projective relations one width scale. Each is a lazily cached array of shape
    ``(k_t, k_s)``.

    ``s_o^T (t_p - s_p)`` separates into a per-target and a per-reference term,
    ``t_p . s_axis - s_p . s_axis``, so the reference-frame coordinates of all pairs take three
    small matrix products instead of a ``(k_t, k_s, 3)`` array.

    Parameters
    ----------
    targets, references : Boxes
    view : ndarray of shape (3, 3)
        ``R_viewer_world``.
    params : RelationParams
    """

    def __init__(
        self, targets: Boxes, references: Boxes, view: np.ndarray, params: RelationParams
    ) -> None:
        self.targets, self.references, self.view, self.params = targets, references, view, params

    @cached_property
    def local(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Coordinates of each target centre in each reference's frame: three (k_t, k_s)."""
        axes = self.references.rotations  # axes[s, :, i] is the reference's axis i in the world
        own = np.einsum("sj,sji->si", self.references.centres, axes)  # s_p . s_axis_i
        coordinates = []
        for i in range(3):
            values = self.targets.centres @ axes[:, :, i].T
            values -= own[:, i]
            coordinates.append(values)
        return tuple(coordinates)

    @cached_property
    def upright(self) -> bool:
        """Every reference's z axis is the world's (things standing on a table)."""
        return bool(np.all(self.references.rotations[:, 2, 2] == 1.0))

    @cached_property
    def near_measure(self) -> np.ndarray:
        """``v_near`` of Eq. 9 in the chosen variant."""
        x, y, z = self.local
        squared = x * x
        scratch = y * y
        squared += scratch
        np.multiply(z, z, out=scratch)
        squared += scratch  # |t_p - s_p|^2: a rotation keeps lengths
        area_t = self.targets.extents[:, 0] * self.targets.extents[:, 1]
        area_s = self.references.extents[:, 0] * self.references.extents[:, 1]
        combined = np.add.outer(area_t, area_s)
        if self.params.near_variant == "literal":
            combined **= 3  # v^2 = d^2 / (A^2 * A / 2)
            combined *= 0.5
        else:
            combined *= self.params.k_near**2 / 2.0  # v^2 = d^2 / (k^2 A / 2)
        np.divide(squared, combined, out=squared)
        return cast("np.ndarray", np.sqrt(squared, out=squared))

    @cached_property
    def near_degree(self) -> np.ndarray:
        """Eq. 8 of ``v_near``: shared by ``near`` and ``above``."""
        return normalise(self.near_measure)

    @cached_property
    def footprint(self) -> np.ndarray:
        """``t_p`` lies over the face of ``s``: ``|x| <= s_w / 2`` and ``|y| <= s_h / 2``."""
        x, y, _ = self.local
        half = self.references.extents[:, :2] / 2.0
        inside = np.abs(x) <= half[:, 0]
        inside &= np.abs(y) <= half[:, 1]
        return cast("np.ndarray", inside)

    @cached_property
    def over_face(self) -> np.ndarray:
        """The vertical line through ``t_p`` meets the face of ``s`` above ``s`` (Eq. 11)."""
        x, y, z = self.local
        if self.upright:  # the vertical meets the face at (x, y); t is above when z > 0
            return self.footprint & (z > 0.0)
        axes = self.references.rotations
        normal_z = axes[:, 2, 2]
        crossable = np.abs(normal_z) > 1e-9  # a vertical line never meets a vertical face
        safe = np.where(crossable, normal_z, 1.0)
        # Meeting point of t_p + gamma e_z with the face plane: gamma = -z / n_z; in the face's
        # axes it lies at (x + gamma e_z . s_x, y + gamma e_z . s_y).
        gamma = z / -safe
        alpha = x + gamma * axes[:, 2, 0]
        eta = y + gamma * axes[:, 2, 1]
        half = self.references.extents[:, :2] / 2.0
        return cast(
            "np.ndarray",
            (np.abs(alpha) <= half[:, 0]) & (np.abs(eta) <= half[:, 1]) & (gamma < 0.0) & crossable,
        )

    @cached_property
    def projective_scale(self) -> np.ndarray:
        """``scale * xi``: the separation at which projective relations fade out."""
        width_s = self.references.extents[:, 0]
        if self.params.projective_scale == "reference":
            return np.broadcast_to(
                width_s * self.params.xi, (len(self.targets.centres), len(width_s))
            )
        scale = np.add.outer(self.targets.extents[:, 0], width_s)
        scale *= self.params.xi / 2.0
        return cast("np.ndarray", scale)

    def separation(self, axis: int) -> np.ndarray:
        """``(c_o t_p) - (c_o s_p)`` along a viewer axis (0 forward, 1 left)."""
        cache = self.__dict__.setdefault("_separation", {})
        if axis not in cache:
            direction = self.view[axis]
            cache[axis] = np.subtract.outer(
                self.targets.centres @ direction, self.references.centres @ direction
            )
        return cast("np.ndarray", cache[axis])

    def projective_degree(self, axis: int) -> np.ndarray:
        """Eq. 14's degree for the separation along ``axis``, before its side is chosen."""
        cache = self.__dict__.setdefault("_projective", {})
        if axis not in cache:
            v = np.abs(self.separation(axis))
            v /= self.projective_scale
            cache[axis] = normalise(v, out=v)
        return cast("np.ndarray", cache[axis])


def near(pairs: PairGeometry) -> np.ndarray:
    """Degree to which each target is near each reference (Eq. 9 through Eq. 8); symmetric."""
    return pairs.near_degree


def above(pairs: PairGeometry) -> np.ndarray:
    """Degree to which each target is above each reference (Eq. 10-11, over its face)."""
    return cast("np.ndarray", pairs.near_degree * pairs.over_face)


def on(pairs: PairGeometry) -> np.ndarray:
    """Degree to which each target is on each reference (Eq. 12-13, over its top face).

    ``v = z / lambda`` with ``z`` the height of ``t_p`` over the top face of ``s``; the
    condition is that ``t_p`` lies over the face, at most ``lambda`` above it.
    """
    height = pairs.local[2] - pairs.references.extents[:, 2] / 2.0  # over the top face
    height *= 1.0 / pairs.params.lam  # v = z / lambda (as a product: the same bits in float32)
    return normalise(height, pairs.footprint, out=height)


RelationFunction = Callable[[PairGeometry], np.ndarray]


def _projective(axis: int, sign: float) -> RelationFunction:
    def relation(pairs: PairGeometry) -> np.ndarray:
        side = pairs.separation(axis) > 0.0 if sign > 0 else pairs.separation(axis) < 0.0
        return pairs.projective_degree(axis) * side

    return relation


left_of = _projective(axis=1, sign=+1.0)
left_of.__doc__ = "Degree to which each target is left of each reference, as the viewer sees it."
right_of = _projective(axis=1, sign=-1.0)
right_of.__doc__ = "Degree to which each target is right of each reference, as the viewer sees it."
behind = _projective(axis=0, sign=+1.0)
behind.__doc__ = "Degree to which each target is behind each reference: farther from the viewer."
in_front_of = _projective(axis=0, sign=-1.0)
in_front_of.__doc__ = "Degree to which each target is in front of each reference: nearer."


@dataclass(frozen=True)
class Relation:
    """A named relation, as the rest of the package knows it.

    Attributes
    ----------
    name : str
        Its name in files, tables and options (``"leftOf"``).
    kind : {"binary", "projective"}
        R_beta (depends on the two boxes only: unchanged by any rigid motion of the world) or
        R_tau (judged from the viewer: unchanged when world and viewer move together).
    compute : callable
        ``compute(pairs: PairGeometry) -> ndarray (k_t, k_s)``, degrees in [0, 1].
    mirror : str or None
        The relation that holds with target and reference swapped (``rightOf`` for
        ``leftOf``): with the symmetric "pair" scale ``mirror(s, t) == self(t, s)`` exactly.
    """

    name: str
    kind: Literal["binary", "projective"]
    compute: RelationFunction
    mirror: str | None = None


RELATIONS: dict[str, Relation] = {
    r.name: r
    for r in (
        Relation("near", "binary", near),
        Relation("above", "binary", above),
        Relation("on", "binary", on),
        Relation("leftOf", "projective", left_of, mirror="rightOf"),
        Relation("rightOf", "projective", right_of, mirror="leftOf"),
        Relation("behind", "projective", behind, mirror="inFrontOf"),
        Relation("inFrontOf", "projective", in_front_of, mirror="behind"),
    )
}
"""Every relation by name, in the paper's order: R_beta first, then R_tau. The one registry: a
new relation is a function of :class:`PairGeometry` and a line here."""

RELATION_NAMES: tuple[str, ...] = tuple(RELATIONS)


def relations_of_kind(kind: Literal["binary", "projective"]) -> tuple[str, ...]:
    """Names of the relations of one kind, in registry order.

    Examples
    --------
    >>> relations_of_kind("binary")
    ('near', 'above', 'on')
    """
    return tuple(name for name, relation in RELATIONS.items() if relation.kind == kind)


BLOCK = 128
"""Most targets per block (benchmarks/bench_context.py): a block of targets at once."""

BLOCK_ELEMENTS = 2**19
"""Most (target, reference) pairs per block: with many references a block holds fewer
targets, so that each temporary array stays within 4 MB (2^19 float64) and the memory of a
relation computation is bounded (about 100 MB) whatever the number of objects
(benchmarks/bench_scale.py)."""


def block_rows(n_references: int) -> int:
    """Targets per block against ``n_references`` references: :data:`BLOCK`, fewer when the
    block would exceed :data:`BLOCK_ELEMENTS` pairs, at least 1."""
    return max(1, min(BLOCK, BLOCK_ELEMENTS // max(n_references, 1)))


def relation_blocks(
    targets: Boxes,
    viewer_rotation: np.ndarray,
    params: RelationParams | None = None,
    relations: Sequence[str] | None = None,
    references: Boxes | None = None,
) -> Iterator[tuple[int, int, np.ndarray]]:
    """The relations between targets and references, a block of targets at a time.

    Yields
    ------
    start, stop : int
        The block's targets, ``targets[start:stop]``.
    values : ndarray of shape (R, stop - start, k_s)
        As :func:`compute_relations` returns them for those rows (an object with itself 0
        when ``references`` is None); its memory is bounded by :data:`BLOCK_ELEMENTS`.
    """
    params = RelationParams() if params is None else params
    names = check_relation_names(relations)
    same = references is None
    references = targets if references is None else references
    k_t, k_s = len(targets.centres), len(references.centres)
    functions = [RELATIONS[n].compute for n in names]
    rows = block_rows(k_s)
    for start in range(0, k_t, rows):
        stop = min(start + rows, k_t)
        block = Boxes(
            targets.centres[start:stop], targets.rotations[start:stop], targets.extents[start:stop]
        )
        pairs = PairGeometry(block, references, viewer_rotation, params)
        values = np.stack([function(pairs) for function in functions])
        if same:
            index = np.arange(stop - start)
            values[:, index, start + index] = 0.0
        yield start, stop, values


def check_relation_names(names: Sequence[str] | None) -> tuple[str, ...]:
    """Validate a selection of relation names; None means all of them, in registry order."""
    if names is None:
        return RELATION_NAMES
    names = tuple(names)
    unknown = [n for n in names if n not in RELATIONS]
    if unknown:
        raise ValueError(f"unknown relation(s) {unknown}; known: {list(RELATION_NAMES)}")
    if not names or len(set(names)) != len(names):
        raise ValueError(f"relations must be a non-empty list without repeats; got {list(names)}")
    return names


def _mirrored(names: Sequence[str]) -> dict[str, str]:
    """Of each mirror pair in ``names``, the later one (registry order) mapped to the earlier:
    it is taken as the transpose of its partner instead of computed again."""
    out: dict[str, str] = {}
    for name in names:
        partner = RELATIONS[name].mirror
        earlier = partner is not None and RELATION_NAMES.index(partner) < RELATION_NAMES.index(name)
        if earlier and partner in names:
            out[name] = str(partner)
    return out


def weighted_relations(
    targets: Boxes,
    viewer_rotation: np.ndarray,
    weights: np.ndarray,
    params: RelationParams | None = None,
    relations: Sequence[str] | None = None,
    dtype: type = np.float64,
    references: Boxes | None = None,
) -> np.ndarray:
    """``sum_s r(t, s) W[s, :]`` for every relation and target, objects related to each other
    (or, given ``references``, targets related to those).

    The same as ``compute_relations(targets, ...) @ weights`` without holding the
    ``(R, k, k)`` tensor: blocks of targets are related to all objects and multiplied at once,
    which is what field intensity and context features need (``W`` = perceived distributions).
    With the "pair" scale a relation whose mirror (:attr:`Relation.mirror`) is also asked for
    is the transpose of it (``rightOf`` of ``leftOf``), so its sums are taken from the
    mirror's blocks instead of computed again.

    Parameters
    ----------
    targets : Boxes of k boxes
    viewer_rotation : ndarray of shape (3, 3)
    weights : ndarray of shape (k, C)
    params : RelationParams, optional
    relations : sequence of str, optional
    dtype : numpy float type, default float64
        Precision of the computation; float32 is about 1.5 times faster on large scenes and
        changes the sums by about 1e-5 (for 1000 objects).
    references : Boxes of k_s boxes, optional
        Relate the targets to these (``W`` then has one row per reference) instead of to
        each other.

    Returns
    -------
    ndarray of shape (R, k, C), float64

    Notes
    -----
    Memory is bounded by :data:`BLOCK_ELEMENTS` pairs a block, whatever ``k``; time grows
    with ``k * k_s``.
    """
    params = RelationParams() if params is None else params
    names = check_relation_names(relations)
    weights = np.asarray(weights, dtype=dtype)
    if references is not None:
        if weights.shape[0] != len(references.centres):
            raise ValueError(
                f"weights must have one row per reference ({len(references.centres)}); got "
                f"{weights.shape}"
            )
        out = np.zeros((len(names), len(targets.centres), weights.shape[1]))
        cast = Boxes(*(np.asarray(a, dtype=dtype) for a in targets))
        others = Boxes(*(np.asarray(a, dtype=dtype) for a in references))
        view_rotation: np.ndarray = np.asarray(viewer_rotation, dtype=dtype)
        for start, stop, values in relation_blocks(cast, view_rotation, params, names, others):
            out[:, start:stop] = values @ weights
        return out
    k = len(targets.centres)
    if weights.shape[0] != k:
        raise ValueError(f"weights must have one row per object ({k}); got {weights.shape}")
    everything = Boxes(*(np.asarray(a, dtype=dtype) for a in targets))
    view: np.ndarray = np.asarray(viewer_rotation, dtype=dtype)
    mirrored = _mirrored(names) if params.projective_scale == "pair" else {}
    position = {name: r for r, name in enumerate(names)}
    out = np.zeros((len(names), k, weights.shape[1]))
    step = block_rows(k)
    for start in range(0, k, step):
        stop = min(start + step, k)
        block = Boxes(*(a[start:stop] for a in everything))
        pairs = PairGeometry(block, everything, view, params)
        rows = np.arange(stop - start)
        for name in names:
            if name in mirrored:
                continue
            values = RELATIONS[name].compute(pairs)
            # An object is not related to itself: take its own term back out of the sum.
            diagonal = values[rows, start + rows][:, None] * weights[start:stop]
            out[position[name], start:stop] += values @ weights - diagonal
            for mirror, partner in mirrored.items():
                if partner == name:  # mirror(s, t) = name(t, s): block rows are its columns
                    out[position[mirror]] += values.T @ weights[start:stop]
                    out[position[mirror], start:stop] -= diagonal
    return out


@dataclass(frozen=True)
class RelationValues:
    """The values of several relations between all objects of a scene.

    Attributes
    ----------
    names : tuple of str
        Relation names, one per slice of ``values``.
    values : ndarray of shape (R, k, k)
        ``values[r, t, s]``: relation ``r`` with object ``t`` as target and ``s`` as reference.
    object_ids : tuple of str
        Ids of the k objects, in scene order.
    """

    names: tuple[str, ...]
    values: np.ndarray
    object_ids: tuple[str, ...]

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return cast("np.ndarray", self.values[self.names.index(name)])
        except ValueError:
            raise KeyError(f"no relation {name!r}; have {list(self.names)}") from None


def compute_relations(
    targets: Boxes,
    viewer_rotation: np.ndarray,
    params: RelationParams | None = None,
    relations: Sequence[str] | None = None,
    references: Boxes | None = None,
) -> np.ndarray:
    """Stack the chosen relations between targets and references.

    Parameters
    ----------
    targets : Boxes of k_t boxes
    viewer_rotation : ndarray of shape (3, 3)
        ``R_viewer_world`` (:attr:`pqsr.core.scene.Viewpoint.rotation`).
    params : RelationParams, optional
    relations : sequence of str, optional
        Names from :data:`RELATIONS`; all by default.
    references : Boxes of k_s boxes, optional
        By default the targets themselves, and then the diagonal (an object with itself) is 0.

    Returns
    -------
    ndarray of shape (R, k_t, k_s)
    """
    names = check_relation_names(relations)
    k_s = len((targets if references is None else references).centres)
    values = np.zeros((len(names), len(targets.centres), k_s))
    for start, stop, block in relation_blocks(targets, viewer_rotation, params, names, references):
        values[:, start:stop] = block
    return values


def relation_values(
    scene: Scene,
    viewpoint: Viewpoint | None = None,
    relations: Sequence[str] | None = None,
    params: RelationParams | None = None,
    **param_values: object,
) -> RelationValues:
    """All relation values between the objects of a scene.

    Parameters
    ----------
    scene : Scene
    viewpoint : Viewpoint, optional
        Judge projective relations from here instead of the scene's own viewpoint.
    relations : sequence of str, optional
        Which relations; all seven by default.
    params : RelationParams, optional
        Relation parameters; individual values may also be given as keywords
        (``xi=3.0``), which override ``params``.

    Returns
    -------
    RelationValues

    Examples
    --------
    >>> from pqsr.core.scene import SceneObject, default_viewpoint
    >>> kb = SceneObject.from_yaw("kb", "Keyboard", [0.5, 0.3, 0.02], 0.0, [0.45, 0.15, 0.04])
    >>> mouse = SceneObject.from_yaw("m", "Mouse", [0.85, 0.3, 0.02], 0.0, [0.06, 0.1, 0.04])
    >>> rv = relation_values(Scene("s", (kb, mouse), default_viewpoint()))
    >>> round(float(rv["rightOf"][1, 0]), 3)  # the mouse is right of the keyboard
    0.314
    """
    base = RelationParams() if params is None else params
    if param_values:
        base = RelationParams.from_dict({**base.to_dict(), **param_values})
    names = check_relation_names(relations)
    view = scene.viewpoint if viewpoint is None else viewpoint
    values = compute_relations(Boxes.of(scene), view.rotation, base, names)
    return RelationValues(names, values, tuple(scene.ids))


def relation_rows(
    scene: Scene, params: RelationParams | None = None, every_pair: bool = False
) -> Iterator[tuple[str, str, np.ndarray]]:
    """Each (target, reference) pair of a scene with its relation values, target by target.

    Computed a block of targets at a time (:func:`relation_blocks`), so the first rows of a
    scene of any size come at once and memory stays bounded.

    Parameters
    ----------
    scene : Scene
    params : RelationParams, optional
    every_pair : bool, default False
        Also the pairs whose relations are all 0.

    Yields
    ------
    target_id, reference_id : str
    values : ndarray of shape (R,)
        In :data:`RELATION_NAMES` order.
    """
    ids = scene.ids
    for start, _, values in relation_blocks(Boxes.of(scene), scene.viewpoint.rotation, params):
        for row in range(values.shape[1]):
            t = start + row
            kept = np.arange(len(ids)) if every_pair else np.flatnonzero(values[:, row].max(0) > 0)
            for s in kept:
                if s != t:
                    yield ids[t], ids[s], values[:, row, s]
