"""The seven probabilistic qualitative spatial relations of the paper (Eq. 8-14).

Each relation is a pure, vectorised function of the objects' boxes (and, for the projective
ones, of the viewer's rotation) that returns a ``(k, k)`` array whose entry ``[t, s]`` is the
degree in [0, 1] to which target ``t`` stands in the relation to reference ``s``; the diagonal
is 0 (an object is not related to itself). All of them are listed once, in :data:`RELATIONS`.

Reading of the formulas (``METHOD.md``):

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

The one choice of ours beyond ``METHOD.md`` is ``scale`` for the projective relations. The
paper divides by the reference's width ``s_w`` ("reference"), so ``leftOf(t, s)`` and
``rightOf(s, t)`` get different degrees for the same two objects, and a mouse can be clearly
right of a keyboard while the keyboard is not at all left of the mouse. The default ("pair")
uses the mean width ``(s_w + t_w) / 2``, which makes every mirror pair exact:
``leftOf[t, s] == rightOf[s, t]`` and ``behind[t, s] == inFrontOf[s, t]``.
:meth:`RelationParams.paper` gives the paper's reading.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Literal, NamedTuple

import numpy as np

from .scene import Scene, Viewpoint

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
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"relation parameter {name} must be positive; got {value!r}")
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
        """The paper's reading as ``METHOD.md`` fixes it: projective scale by ``s_w``."""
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


class Geometry(NamedTuple):
    """The arrays every relation is computed from.

    Attributes
    ----------
    centres : ndarray of shape (k, 3)
    rotations : ndarray of shape (k, 3, 3)
        ``R_world_object`` of each object.
    extents : ndarray of shape (k, 3)
        ``(w, h, d)`` of each object.
    viewer_rotation : ndarray of shape (3, 3)
        ``R_viewer_world``: rows are the viewer's forward, left and up axes.
    """

    centres: np.ndarray
    rotations: np.ndarray
    extents: np.ndarray
    viewer_rotation: np.ndarray

    @classmethod
    def of(cls, scene: Scene, viewpoint: Viewpoint | None = None) -> Geometry:
        """The geometry of a scene, seen from its own viewpoint unless another is given."""
        view = scene.viewpoint if viewpoint is None else viewpoint
        return cls(scene.centres, scene.rotations, scene.extents, view.rotation)


def normalise(v: np.ndarray, holds: np.ndarray) -> np.ndarray:
    """Eq. 8: ``1 - v`` where the condition holds and ``0 <= v <= 1``, else 0; zero diagonal.

    Parameters
    ----------
    v : ndarray of shape (k, k)
        Raw measure of the relation for each (target, reference) pair.
    holds : ndarray of bool, shape (k, k)
        Where the relation's condition is met.

    Returns
    -------
    ndarray of shape (k, k)
        Degrees in [0, 1].

    Examples
    --------
    >>> normalise(np.array([[0.0, 0.25], [1.5, 0.0]]), np.ones((2, 2), bool)).tolist()
    [[0.0, 0.75], [0.0, 0.0]]
    """
    valid = holds & (v >= 0.0) & (v <= 1.0)
    degree = np.where(valid, 1.0 - np.where(valid, v, 0.0), 0.0)
    np.fill_diagonal(degree, 0.0)
    return degree


def near_measure(
    centres: np.ndarray,
    extents: np.ndarray,
    *,
    k_near: float = 3.0,
    variant: NearVariant = "scaled",
) -> np.ndarray:
    """Raw measure ``v_near`` of Eq. 9 for every ordered pair.

    Parameters
    ----------
    centres : ndarray of shape (k, 3)
    extents : ndarray of shape (k, 3)
    k_near : float
        Scale of the "scaled" variant.
    variant : {"scaled", "literal"}

    Returns
    -------
    ndarray of shape (k, k)
        ``v[t, s]``, symmetric.
    """
    area = extents[:, 0] * extents[:, 1]
    combined = area[:, None] + area[None, :]
    distance = np.linalg.norm(centres[:, None, :] - centres[None, :, :], axis=-1)
    if variant == "literal":
        return distance / combined / np.sqrt(combined / 2.0)
    return distance / (k_near * np.sqrt(combined / 2.0))


def near(geometry: Geometry, params: RelationParams) -> np.ndarray:
    """Degree to which ``t`` is near ``s`` (Eq. 9 through Eq. 8); symmetric."""
    v = near_measure(
        geometry.centres, geometry.extents, k_near=params.k_near, variant=params.near_variant
    )
    return normalise(v, np.ones(v.shape, dtype=bool))


def _in_reference_frame(geometry: Geometry) -> np.ndarray:
    """``s_o^T (t_p - s_p)`` for every pair: shape (k_t, k_s, 3)."""
    diff = geometry.centres[:, None, :] - geometry.centres[None, :, :]
    return np.einsum("sji,tsj->tsi", geometry.rotations, diff)


def above(geometry: Geometry, params: RelationParams) -> np.ndarray:
    """Degree to which ``t`` is above ``s`` (Eq. 10-11, ``t`` over the face of ``s``)."""
    centres, rotations, extents = geometry.centres, geometry.rotations, geometry.extents
    diff = centres[:, None, :] - centres[None, :, :]  # t_p - s_p, (t, s, 3)
    normal = rotations[:, :, 2]  # face normal of each reference, world frame, (s, 3)
    normal_z = normal[:, 2]
    upright = np.abs(normal_z) > 1e-9
    safe_z = np.where(upright, normal_z, 1.0)
    # The vertical line t_p + gamma * e_z meets the face plane at gamma = -(diff . n) / n_z.
    gamma = -np.einsum("tsj,sj->ts", diff, normal) / safe_z[None, :]
    hit = diff.copy()
    hit[..., 2] += gamma  # meeting point minus s_p
    alpha = np.einsum("tsj,sj->ts", hit, rotations[:, :, 0])
    eta = np.einsum("tsj,sj->ts", hit, rotations[:, :, 1])
    holds = (
        upright[None, :]
        & (np.abs(alpha) <= extents[None, :, 0] / 2.0)
        & (np.abs(eta) <= extents[None, :, 1] / 2.0)
        & (gamma < 0.0)  # t_p lies higher than the point where its vertical meets the face
    )
    v = near_measure(centres, extents, k_near=params.k_near, variant=params.near_variant)
    return normalise(v, holds)


def on(geometry: Geometry, params: RelationParams) -> np.ndarray:
    """Degree to which ``t`` is on ``s`` (Eq. 12-13, height over the top face of ``s``)."""
    local = _in_reference_frame(geometry)
    extents = geometry.extents
    height = local[..., 2] - extents[None, :, 2] / 2.0
    holds = (
        (height >= 0.0)
        & (height <= params.lam)
        & (np.abs(local[..., 0]) <= extents[None, :, 0] / 2.0)
        & (np.abs(local[..., 1]) <= extents[None, :, 1] / 2.0)
    )
    return normalise(height / params.lam, holds)


def _projective(axis: int, sign: float) -> Callable[[Geometry, RelationParams], np.ndarray]:
    def relation(geometry: Geometry, params: RelationParams) -> np.ndarray:
        coordinate = geometry.centres @ geometry.viewer_rotation[axis]
        separation = coordinate[:, None] - coordinate[None, :]  # (c_o t_p) - (c_o s_p)
        widths = geometry.extents[:, 0]
        if params.projective_scale == "reference":
            scale = np.broadcast_to(widths[None, :], separation.shape)
        else:
            scale = (widths[:, None] + widths[None, :]) / 2.0
        v = np.abs(separation) / (scale * params.xi)
        return normalise(v, sign * separation > 0.0)

    return relation


left_of = _projective(axis=1, sign=+1.0)
left_of.__doc__ = "Degree to which ``t`` is left of ``s`` as the viewer sees it (Eq. 14)."
right_of = _projective(axis=1, sign=-1.0)
right_of.__doc__ = "Degree to which ``t`` is right of ``s`` as the viewer sees it."
behind = _projective(axis=0, sign=+1.0)
behind.__doc__ = "Degree to which ``t`` is behind ``s``: farther from the viewer."
in_front_of = _projective(axis=0, sign=-1.0)
in_front_of.__doc__ = "Degree to which ``t`` is in front of ``s``: nearer the viewer."


@dataclass(frozen=True)
class Relation:
    """A named relation: ``kind`` is "binary" (R_beta) or "projective" (R_tau)."""

    name: str
    kind: Literal["binary", "projective"]
    compute: Callable[[Geometry, RelationParams], np.ndarray]


RELATIONS: dict[str, Relation] = {
    r.name: r
    for r in (
        Relation("near", "binary", near),
        Relation("above", "binary", above),
        Relation("on", "binary", on),
        Relation("leftOf", "projective", left_of),
        Relation("rightOf", "projective", right_of),
        Relation("behind", "projective", behind),
        Relation("inFrontOf", "projective", in_front_of),
    )
}
"""Every relation by name, in the paper's order: R_beta first, then R_tau."""

RELATION_NAMES: tuple[str, ...] = tuple(RELATIONS)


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
            return self.values[self.names.index(name)]
        except ValueError:
            raise KeyError(f"no relation {name!r}; have {list(self.names)}") from None


def compute_relations(
    geometry: Geometry,
    params: RelationParams | None = None,
    relations: Sequence[str] | None = None,
) -> np.ndarray:
    """Stack the chosen relations for one geometry.

    Parameters
    ----------
    geometry : Geometry
    params : RelationParams, optional
    relations : sequence of str, optional
        Names from :data:`RELATIONS`; all by default.

    Returns
    -------
    ndarray of shape (R, k, k)
    """
    params = RelationParams() if params is None else params
    names = check_relation_names(relations)
    k = len(geometry.centres)
    if k == 0:
        return np.zeros((len(names), 0, 0))
    return np.stack([RELATIONS[name].compute(geometry, params) for name in names])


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
    >>> from pqsr.scene import SceneObject, default_viewpoint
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
    values = compute_relations(Geometry.of(scene, viewpoint), base, names)
    return RelationValues(names, values, tuple(scene.ids))
