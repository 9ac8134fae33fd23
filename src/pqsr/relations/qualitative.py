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

import math
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Literal, cast

import numpy as np

from ..core.scene import Scene, Viewpoint
from .compiled import (
    BINARY,
    COMPILED_RELATIONS,
    RELATION_TILE,
    Kernel,
    constants,
    reference_columns,
    target_columns,
)
from .pairs import Bounds, Scratch, gap
from .pairs import Boxes as Boxes
from .pairs import PairGeometry as PairGeometry
from .pairs import normalise as normalise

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


def near(pairs: PairGeometry) -> np.ndarray:
    """Degree to which each target is near each reference (Eq. 9 through Eq. 8); symmetric."""
    return pairs.near_degree


def above(pairs: PairGeometry) -> np.ndarray:
    """Degree to which each target is above each reference (Eq. 10-11, over its face)."""
    return cast(
        "np.ndarray", np.multiply(pairs.near_degree, pairs.over_face, out=pairs.array("above"))
    )


def on(pairs: PairGeometry) -> np.ndarray:
    """Degree to which each target is on each reference (Eq. 12-13, over its top face).

    ``v = z / lambda`` with ``z`` the height of ``t_p`` over the top face of ``s``; the
    condition is that ``t_p`` lies over the face, at most ``lambda`` above it.
    """
    top = pairs.references.extents[:, 2] / 2.0
    height = np.subtract(pairs.local[2], top, out=pairs.array("on"))  # over the top face
    height *= 1.0 / pairs.params.lam  # v = z / lambda (as a product: the same bits in float32)
    return normalise(height, pairs.footprint, out=height)


RelationFunction = Callable[[PairGeometry], np.ndarray]


def _projective(axis: int, sign: float) -> RelationFunction:
    def relation(pairs: PairGeometry) -> np.ndarray:
        degree, side = pairs.projective_degree(axis), pairs.side(axis, sign)
        return cast("np.ndarray", np.multiply(degree, side, out=pairs.array(f"side{axis}{sign}")))

    return relation


left_of = _projective(axis=1, sign=+1.0)
left_of.__doc__ = "Degree to which each target is left of each reference, as the viewer sees it."
right_of = _projective(axis=1, sign=-1.0)
right_of.__doc__ = "Degree to which each target is right of each reference, as the viewer sees it."
behind = _projective(axis=0, sign=+1.0)
behind.__doc__ = "Degree to which each target is behind each reference: farther from the viewer."
in_front_of = _projective(axis=0, sign=-1.0)
in_front_of.__doc__ = "Degree to which each target is in front of each reference: nearer."


VanishTest = Callable[[Bounds, Bounds, RelationParams, float], bool]
"""``vanishes(targets, references, params, slack)``: True when the relation is 0 between
every target of one group and every reference of another, judged from their :class:`Bounds`
alone; ``slack`` (metres) widens every bound by the rounding of the pairs' arithmetic."""


def _beyond_near(targets: Bounds, references: Bounds, params: RelationParams, slack: float) -> bool:
    """``near`` (and ``above``, which is ``near`` over a face) is 0 where ``v_near >= 1``: the
    centres' least distance at least ``sqrt`` of the largest combined area's scale."""
    distance = math.hypot(*gap(*targets[:2], *references[:2]))
    area = targets.area + references.area
    combined = area**3 / 2.0 if params.near_variant == "literal" else params.k_near**2 * area / 2.0
    return distance - slack >= math.sqrt(combined) * (1.0 + 1e-9)


def _beyond_face(targets: Bounds, references: Bounds, params: RelationParams, slack: float) -> bool:
    """``on`` is 0 farther than the reference's footprint reach, horizontally."""
    horizontal = gap(targets.low[:2], targets.high[:2], references.low[:2], references.high[:2])
    return math.hypot(*horizontal) - slack > references.reach * (1.0 + 1e-9)


def _beyond_near_or_face(
    targets: Bounds, references: Bounds, params: RelationParams, slack: float
) -> bool:
    """``above`` is ``near`` where the vertical through the target meets the reference's
    face, which lies within the footprint reach: 0 beyond either."""
    return _beyond_face(targets, references, params, slack) or _beyond_near(
        targets, references, params, slack
    )


def _beyond_side(axis: int, sign: float) -> VanishTest:
    def vanishes(targets: Bounds, references: Bounds, params: RelationParams, slack: float) -> bool:
        least = targets.view_low[axis] - references.view_high[axis]  # of t_p - s_p on the axis
        most = targets.view_high[axis] - references.view_low[axis]
        if sign < 0:
            least, most = -most, -least
        if most < -slack:  # every target on the other side
            return True
        if params.projective_scale == "reference":
            scale = params.xi * references.width
        else:
            scale = params.xi * (targets.width + references.width) / 2.0
        return bool(least - slack >= scale * (1.0 + 1e-9))  # every separation fades out

    return vanishes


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
        ``compute(pairs: PairGeometry) -> ndarray (k_t, k_s)``, degrees in [0, 1]; it may
        return an array of ``pairs``' scratch (``pairs.array(name)``), valid until the next
        tile.
    mirror : str or None
        The relation that holds with target and reference swapped (``rightOf`` for
        ``leftOf``): with the symmetric "pair" scale ``mirror(s, t) == self(t, s)`` exactly.
    symmetric : bool
        ``self(s, t) == self(t, s)`` exactly, whatever the parameters (``near``).
    vanishes : callable or None
        A :data:`VanishTest`: lets :func:`weighted_relations` skip the tiles of a large scene
        where the relation is 0 throughout. None: never skipped.
    """

    name: str
    kind: Literal["binary", "projective"]
    compute: RelationFunction
    mirror: str | None = None
    symmetric: bool = False
    vanishes: VanishTest | None = None

    def transpose(self, params: RelationParams) -> str | None:
        """The relation whose value on ``(s, t)`` is exactly this one's on ``(t, s)``: itself
        when symmetric, the mirror under the "pair" scale, else None."""
        if self.symmetric:
            return self.name
        if self.mirror is not None and params.projective_scale == "pair":
            return self.mirror
        return None


RELATIONS: dict[str, Relation] = {
    r.name: r
    for r in (
        Relation("near", "binary", near, symmetric=True, vanishes=_beyond_near),
        Relation("above", "binary", above, vanishes=_beyond_near_or_face),
        Relation("on", "binary", on, vanishes=_beyond_face),
        Relation("leftOf", "projective", left_of, "rightOf", vanishes=_beyond_side(1, +1.0)),
        Relation("rightOf", "projective", right_of, "leftOf", vanishes=_beyond_side(1, -1.0)),
        Relation("behind", "projective", behind, "inFrontOf", vanishes=_beyond_side(0, +1.0)),
        Relation("inFrontOf", "projective", in_front_of, "behind", vanishes=_beyond_side(0, -1.0)),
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


TILE = 192
"""Objects per side of a tile in :func:`weighted_relations`: a tile's pair arrays (192^2
float64, 288 kB) stay in the processor's cache while every relation of the tile is computed
from them (benchmarks/bench_relations.py)."""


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
    ``(R, k, k)`` tensor. Objects related to each other are taken a square tile of
    :data:`TILE` targets and as many references at a time, and three facts of the relations
    keep the work near its floor:

    * a relation whose transpose is exact (:meth:`Relation.transpose`: ``near`` itself,
      ``rightOf`` of ``leftOf`` under the "pair" scale) is computed on the tiles above the
      diagonal alone, each tile giving the sums of both its targets and its references; the
      others (``above``, ``on``) on the tile across the diagonal too, which takes the
      symmetric intermediates (distances, ``near``) of this one transposed;
    * in a scene of more than one tile the objects are ordered in patches of the floor
      (:func:`spatial_order`) and a relation is skipped on a tile where its
      :attr:`Relation.vanishes` test says it is 0 throughout;
    * every relation of a tile reads the same cached geometry (:class:`PairGeometry`), written
      into scratch arrays that the next tile reuses (:func:`_thread_scratch`).

    Parameters
    ----------
    targets : Boxes of k boxes
    viewer_rotation : ndarray of shape (3, 3)
    weights : ndarray of shape (k, C)
    params : RelationParams, optional
    relations : sequence of str, optional
    dtype : numpy float type, default float64
        Precision of the computation; float32 is faster on large scenes and changes the sums
        by about 1e-5 (for 1000 objects).
    references : Boxes of k_s boxes, optional
        Relate the targets to these (``W`` then has one row per reference) instead of to
        each other.

    Returns
    -------
    ndarray of shape (R, k, C), float64

    Notes
    -----
    Memory is bounded by a tile's pairs (a few dozen arrays of ``TILE ** 2``), whatever ``k``;
    time grows with ``k * k_s`` where the objects crowd together, more slowly where tiles
    are skipped.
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
        view_rotation: np.ndarray = np.asarray(viewer_rotation, dtype=dtype)
        blocks = relation_blocks(
            targets.astype(dtype), view_rotation, params, names, references.astype(dtype)
        )
        for start, stop, values in blocks:
            out[:, start:stop] = values @ weights
        return out
    k = len(targets.centres)
    if weights.shape[0] != k:
        raise ValueError(f"weights must have one row per object ({k}); got {weights.shape}")
    out = np.zeros((len(names), k, weights.shape[1]))
    _TiledSums(targets.astype(dtype), np.asarray(viewer_rotation, dtype=dtype), weights, params)(
        names, out
    )
    return out


_SCRATCH = threading.local()


def _thread_scratch() -> tuple[Scratch, Scratch]:
    """This thread's scratch for a tile and the one across it, kept from call to call: a
    scene of a few hundred objects has few tiles, and fresh pages for each call's would cost
    it more than its arithmetic. It holds at most a few dozen arrays of :data:`TILE` squared
    numbers (about 15 MB in float64)."""
    if not hasattr(_SCRATCH, "pair"):
        _SCRATCH.pair = (Scratch(), Scratch())
    return cast("tuple[Scratch, Scratch]", _SCRATCH.pair)


def spatial_order(centres: np.ndarray, group: int) -> np.ndarray:
    """An order of the objects in which each run of ``group`` lies close together.

    Strips along the world's x axis, each of about ``sqrt(k * group)`` objects, walked along y
    back and forth: a run of ``group`` objects is then a patch of the table, and two patches
    far apart can be skipped by the relations that fade out with distance.

    Returns
    -------
    ndarray of int, shape (k,)
    """
    k = len(centres)
    strips = max(1, round(float(np.sqrt(k / max(group, 1)))))
    strip = np.empty(k, dtype=int)
    strip[np.argsort(centres[:, 0], kind="stable")] = np.arange(k) * strips // max(k, 1)
    along = np.where(strip % 2 == 0, centres[:, 1], -centres[:, 1])
    return cast("np.ndarray", np.lexsort((along, strip)))


class _TiledSums:
    """The tiles of :func:`weighted_relations` for objects related to each other."""

    def __init__(
        self, boxes: Boxes, view: np.ndarray, weights: np.ndarray, params: RelationParams
    ) -> None:
        self.view, self.params = view, params
        self.k = len(boxes.centres)
        self.order: np.ndarray | None = None
        if self.k > TILE:  # tiles of near objects, so that far ones can be skipped
            self.order = spatial_order(np.asarray(boxes.centres, dtype=float), TILE)
            boxes, weights = boxes.take(self.order), weights[self.order]
        self.boxes, self.weights = boxes, weights
        self.groups = [slice(i, min(i + TILE, self.k)) for i in range(0, self.k, TILE)]
        self.bounds: list[Bounds] = []
        self.slack = 0.0
        if len(self.groups) > 1:  # one tile has nothing to skip
            self.bounds = [Bounds.of(boxes.take(g), view, params) for g in self.groups]
            eps = float(np.finfo(np.asarray(boxes.centres).dtype).eps)
            largest = float(np.max(np.abs(boxes.centres), initial=0.0))
            self.slack = 64.0 * eps * (1.0 + largest)
        self._compiled: _CompiledGroups | None = None

    def __call__(self, names: tuple[str, ...], out: np.ndarray) -> None:
        if self.order is None:
            self._sums(names, out)
            return
        ordered = np.zeros_like(out)
        self._sums(names, ordered)
        out[:, self.order] = ordered

    def _held(self, name: str, i: int, j: int) -> bool:
        """Whether relation ``name`` may be non-zero from group ``i``'s targets to ``j``'s."""
        test = RELATIONS[name].vanishes
        if test is None or not self.bounds:
            return True
        return not test(self.bounds[i], self.bounds[j], self.params, self.slack)

    def _sums(self, names: tuple[str, ...], out: np.ndarray) -> None:
        # a tile and the one across the diagonal; one tile alone is as quick in fresh arrays
        scratch: tuple[Scratch | None, Scratch | None] = (None, None)
        if len(self.groups) > 1:
            scratch = _thread_scratch()
        transposes = [RELATIONS[n].transpose(self.params) for n in names]
        compilable = len(self.groups) > 1 and set(names) <= set(COMPILED_RELATIONS)
        W = self.weights
        for i, rows in enumerate(self.groups):
            for j in range(i, len(self.groups)):
                columns = self.groups[j]
                tile = _Tile(self, names, transposes, i, j, scratch, compilable)
                for r, transpose in enumerate(transposes):
                    if self._held(names[r], i, j):
                        v = tile.value(names[r])
                        out[r, rows] += v @ W[columns]
                        if i == j:  # an object is not related to itself: take its term out
                            out[r, rows] -= np.diagonal(v)[:, None] * W[rows]
                    if i == j:
                        continue
                    if transpose is not None:  # the tile across the diagonal, from this one
                        if self._held(transpose, i, j):
                            out[r, columns] += tile.value(transpose).T @ W[rows]
                    elif self._held(names[r], j, i):
                        out[r, columns] += tile.across(names[r]) @ W[rows]

    def compiled(
        self, kernel: Kernel, names: tuple[str, ...], transposes: list[str | None]
    ) -> _CompiledGroups:
        """What the compiled kernel reads of each group, and the relations it must give;
        made on the first tile that the kernel computes, kept for the others."""
        if self._compiled is None:
            dtype = np.asarray(self.boxes.centres).dtype
            wanted = {*names, *(t for t in transposes if t is not None)}
            across = {n for n, t in zip(names, transposes, strict=True) if t is None}
            groups = [self.boxes.take(g) for g in self.groups]
            binary = set(COMPILED_RELATIONS[:BINARY])
            self._compiled = _CompiledGroups(
                kernel,
                [target_columns(g, self.view) for g in groups],
                [reference_columns(g, self.view) for g in groups],
                constants(self.params, dtype),
                self.params.near_variant == "literal",
                self.params.projective_scale == "pair",
                len(COMPILED_RELATIONS) if wanted - binary else BINARY,
                len(COMPILED_RELATIONS) if across - binary else BINARY,
            )
        return self._compiled


class _Tile:
    """One tile of :class:`_TiledSums`: on its first relation, numpy's (:class:`_NumpyTile`)
    or the compiled kernel's (:class:`_CompiledTile`), as
    :data:`pqsr.relations.compiled.RELATION_TILE` decides; a tile whose relations are all
    skipped costs nothing and counts for nothing."""

    def __init__(
        self,
        sums: _TiledSums,
        names: tuple[str, ...],
        transposes: list[str | None],
        i: int,
        j: int,
        scratch: tuple[Scratch | None, Scratch | None],
        compilable: bool,
    ) -> None:
        self.sums, self.names, self.transposes = sums, names, transposes
        self.i, self.j, self.scratch, self.compilable = i, j, scratch, compilable
        self._tile: _NumpyTile | _CompiledTile | None = None

    def _chosen(self) -> _NumpyTile | _CompiledTile:
        if self._tile is None:
            rows, columns = self.sums.groups[self.i], self.sums.groups[self.j]
            kernel = RELATION_TILE.chosen() if self.compilable else None
            if kernel is None:
                self._tile = _NumpyTile(self.sums, rows, columns, self.scratch)
            else:
                groups = self.sums.compiled(kernel, self.names, self.transposes)
                self._tile = _CompiledTile(groups, self.i, self.j, self.scratch)
        return self._tile

    def value(self, name: str) -> np.ndarray:
        """Relation ``name`` from this tile's targets to its references, (m, n)."""
        return self._chosen().value(name)

    def across(self, name: str) -> np.ndarray:
        """Relation ``name`` from this tile's references to its targets, (n, m)."""
        return self._chosen().across(name)


class _NumpyTile:
    """The relations of one tile of :class:`_TiledSums`, each computed on first use from one
    :class:`PairGeometry`; those of the tile across the diagonal from a second one."""

    def __init__(
        self,
        sums: _TiledSums,
        rows: slice,
        columns: slice,
        scratch: tuple[Scratch | None, Scratch | None],
    ) -> None:
        self.sums, self.rows, self.columns, self.scratch = sums, rows, columns, scratch
        boxes = sums.boxes
        self.pairs = PairGeometry(
            boxes.take(rows), boxes.take(columns), sums.view, sums.params, scratch[0]
        )
        self.values: dict[str, np.ndarray] = {}
        self.swapped: PairGeometry | None = None

    def value(self, name: str) -> np.ndarray:
        """Relation ``name`` from this tile's targets to its references, (m, n)."""
        v = self.values.get(name)
        if v is None:
            v = self.values[name] = RELATIONS[name].compute(self.pairs)
            RELATION_TILE.count(v.size)
        return v

    def across(self, name: str) -> np.ndarray:
        """Relation ``name`` from this tile's references to its targets, (n, m)."""
        if self.swapped is None:
            self.swapped = self._swapped()
        v = RELATIONS[name].compute(self.swapped)
        RELATION_TILE.count(v.size)
        return v

    def _swapped(self) -> PairGeometry:
        """The geometry of the tile across the diagonal: what is symmetric is taken over
        from this tile's transposed instead of computed again."""
        pairs, boxes = self.pairs, self.sums.boxes
        swapped = PairGeometry(
            boxes.take(self.columns),
            boxes.take(self.rows),
            self.sums.view,
            self.sums.params,
            self.scratch[1],
        )
        for name in ("horizontal_squared", "distance_squared", "near_degree"):
            if name in pairs.__dict__:
                swapped.__dict__[name] = pairs.__dict__[name].T
        if self.sums.params.projective_scale == "pair" and "projective_scale" in pairs.__dict__:
            swapped.__dict__["projective_scale"] = pairs.__dict__["projective_scale"].T
        return swapped


@dataclass(frozen=True)
class _CompiledGroups:
    """What the compiled kernel (:mod:`pqsr.relations.compiled`) reads of each group of
    :class:`_TiledSums`, and how many of its relations each direction of a tile needs."""

    kernel: Kernel
    targets: list[np.ndarray]
    references: list[np.ndarray]
    consts: np.ndarray
    literal: bool
    pair_scale: bool
    planes: int
    planes_across: int


class _CompiledTile:
    """The relations of one tile of :class:`_TiledSums`, all from one call of the compiled
    kernel on first use; those across the diagonal from a second call, roles swapped."""

    def __init__(
        self,
        groups: _CompiledGroups,
        i: int,
        j: int,
        scratch: tuple[Scratch | None, Scratch | None],
    ) -> None:
        self.groups, self.i, self.j, self.scratch = groups, i, j, scratch
        self.forward: np.ndarray | None = None
        self.backward: np.ndarray | None = None

    def _run(self, targets: int, references: int, planes: int, scratch: Scratch) -> np.ndarray:
        g = self.groups
        T, S = g.targets[targets], g.references[references]
        values = scratch("compiled", (planes, T.shape[1], S.shape[1]), g.consts.dtype)
        g.kernel(T, S, g.consts, g.literal, g.pair_scale, values)
        return values

    def value(self, name: str) -> np.ndarray:
        """Relation ``name`` from this tile's targets to its references, (m, n)."""
        if self.forward is None:
            assert self.scratch[0] is not None  # more than one tile: scratch is at hand
            self.forward = self._run(self.i, self.j, self.groups.planes, self.scratch[0])
        return cast("np.ndarray", self.forward[COMPILED_RELATIONS.index(name)])

    def across(self, name: str) -> np.ndarray:
        """Relation ``name`` from this tile's references to its targets, (n, m)."""
        if self.backward is None:
            assert self.scratch[1] is not None
            planes = self.groups.planes_across
            self.backward = self._run(self.j, self.i, planes, self.scratch[1])
        return cast("np.ndarray", self.backward[COMPILED_RELATIONS.index(name)])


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
