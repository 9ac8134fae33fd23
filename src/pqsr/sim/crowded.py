"""Crowded tabletops to check a segmentation on: 10-20 objects of mixed shapes, touching,
stacked and hiding one another, seen as the labelled Kinect clouds of the Object
Segmentation Database are (a camera a metre or so away, tilted 35-45 degrees down), with
per-point labels in that database's convention.

The labelled learn clouds hold boxes, stacked boxes, occluded objects and cylinders, a few at
a time; a desk is more crowded than any of them. :func:`crowded_table` draws one such scene
under a seed: boxes of any proportion (a book, a carton, a flat pad), cylinders (a tin, a
bottle, a glass), mugs (a cylinder and its handle, two parts of one object), bowls seen as
domes, and thin objects (a pen, a remote), each placed against one already there (half of
them touching it, the others within a centimetre) or, one in five boxes, stacked on a box;
the camera sees them through the simulated Kinect V2 (:func:`pqsr.sim.desks.scan`: its depth
noise, flying pixels, missing returns and occlusion). What it cannot make: objects that lean,
and surfaces that are not boxes, vertical cylinders or ellipsoids.

Labels follow the database: 0 for points off the table and its objects, 1 for the table, and
``10 k + p`` for part ``p`` of object ``k = 2, 3, ...`` (so ``label // 10`` is the object),
which is what :mod:`pqsr.segmentation.scoring` and ``pqsr score-segments`` read.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np

from ..core.geometry import footprint_corners, yaw_rotation
from .desks import (
    GLASS_RETURNS,
    HEIGHT,
    WIDTH,
    Camera,
    Desk,
    Primitive,
    _local,
    look_at,
    scan,
)

TABLE_LABEL = 1
"""Label of the table's points."""
FIRST_OBJECT = 2
"""``label // 10`` of the first object."""
KINDS = ("box", "box", "flat", "cylinder", "mug", "bowl", "thin")
"""What an object is drawn as, each as likely (boxes twice)."""
STACKED = 0.2
"""Share of boxes put on top of a box already there."""
PALETTE = (
    (200, 60, 50),
    (240, 240, 235),
    (40, 60, 150),
    (30, 30, 30),
    (230, 200, 60),
    (60, 160, 80),
    (150, 150, 155),
    (160, 110, 60),
)
"""Object colours, one drawn for each: one neighbour in eight shares an object's colour, so
colour alone does not part every pair that touches."""
TABLE_AREA = (np.array([0.15, 0.15]), np.array([1.05, 0.65]))
"""Where on the 1.2 x 0.8 m table objects may stand (metres, table frame)."""
GAP = 0.01
"""Largest gap (metres) left between an object and the one it is placed against."""
TOUCHING = 0.5
"""Share of the objects placed against another that touch it (no gap but the bisection's
fraction of a millimetre); the others are up to :data:`GAP` apart."""


@dataclass(frozen=True, eq=False)
class CrowdedFrame:
    """A crowded tabletop seen by the simulated sensor, in its camera's optical frame.

    Attributes
    ----------
    points : ndarray of shape (HEIGHT * WIDTH, 3)
        Row-major organised frame (424 rows of 512), NaN where there is no return; x right,
        y down, z ahead of the camera, which is at the origin.
    colours : ndarray of shape (HEIGHT * WIDTH, 3), uint8
    labels : ndarray of shape (HEIGHT * WIDTH,), int64
        The database's convention (see the module docstring).
    n_objects : int
    kinds : tuple of str
        What each object is (:data:`KINDS`), object ``k`` labelled ``10 (k + 2) + p``.
    stacked : int
        Objects standing on another.
    touching : int
        Objects placed against another (within a centimetre).
    """

    points: np.ndarray
    colours: np.ndarray
    labels: np.ndarray
    n_objects: int
    kinds: tuple[str, ...]
    stacked: int
    touching: int


@dataclass(frozen=True)
class _Thing:
    """One object to place: its kind, box extents, colour and the share of rays it returns."""

    kind: str
    extents: np.ndarray
    colour: tuple[int, int, int]
    returns: float = 1.0


def _draw(kind: str, rng: np.random.Generator) -> _Thing:
    """An object of ``kind`` (one of :data:`KINDS`), its size and colour drawn."""
    colour = PALETTE[int(rng.integers(len(PALETTE)))]
    if kind == "box":
        e = [rng.uniform(0.06, 0.25), rng.uniform(0.05, 0.18), rng.uniform(0.04, 0.2)]
    elif kind == "flat":  # a pad, a folder, a plate of a few centimetres
        e = [rng.uniform(0.12, 0.3), rng.uniform(0.1, 0.22), rng.uniform(0.01, 0.03)]
    elif kind == "thin":  # a pen, a remote, a stick
        e = [rng.uniform(0.1, 0.2), rng.uniform(0.01, 0.025), rng.uniform(0.01, 0.02)]
    elif kind == "bowl":
        diameter = rng.uniform(0.1, 0.2)
        e = [diameter, diameter, rng.uniform(0.04, 0.08)]
    elif kind == "mug":
        radius = rng.uniform(0.03, 0.055)
        e = [2 * radius + 0.024, 2 * radius, rng.uniform(0.08, 0.12)]
    else:  # a tin, a bottle, now and then a glass
        radius = rng.uniform(0.025, 0.06)
        e = [2 * radius, 2 * radius, rng.uniform(0.06, 0.25)]
        if rng.random() < 0.15:
            return _Thing(kind, np.array(e), (190, 205, 210), GLASS_RETURNS)
    return _Thing(kind, np.array(e), colour)


def _solids(thing: _Thing, centre: np.ndarray, yaw: float, base: float) -> list[Primitive]:
    """The solids of ``thing`` with its footprint centred at ``centre`` standing at ``base``
    metres above the table."""
    x, y = float(centre[0]), float(centre[1])
    e, colour = thing.extents, thing.colour
    if thing.kind in ("box", "flat", "thin"):
        return [Primitive("box", (x, y, base + e[2] / 2), yaw, (e[0], e[1], e[2]), colour)]
    if thing.kind == "bowl":
        return [Primitive("ellipsoid", (x, y, base), yaw, (e[0] / 2, e[1] / 2, e[2]), colour)]
    radius = e[1] / 2
    # A mug's body stands half the handle's width off the box centre, the handle beside it.
    ax, ay, _ = _local((x, y), yaw, (-0.012, 0.0, 0.0)) if thing.kind == "mug" else (x, y, 0)
    body = Primitive(
        "cylinder",
        (ax, ay, base + e[2] / 2),
        0.0,
        (radius, radius, e[2]),
        colour,
        returns=thing.returns,
    )
    if thing.kind != "mug":
        return [body]
    handle = Primitive(
        "box",
        _local((ax, ay), yaw, (radius + 0.012, 0.0, base + e[2] / 2)),
        yaw,
        (0.024, 0.014, e[2] * 0.6),
        colour,
    )
    return [body, handle]


def _free(desk: Desk, centre: np.ndarray, yaw: float, extents: np.ndarray) -> bool:
    """Whether a footprint lies on the table's middle and overlaps no object there."""
    corners = footprint_corners(centre[None], yaw_rotation(yaw)[None], extents[None, :2])[0]
    on_table = bool(np.all((corners > TABLE_AREA[0]) & (corners < TABLE_AREA[1])))
    return on_table and desk.footprints_free(centre, extents, yaw, margin=0.0)


def _against(
    desk: Desk, other: int, thing: _Thing, yaw: float, rng: np.random.Generator
) -> np.ndarray | None:
    """A centre for ``thing`` against object ``other``, from a random side: slid in towards
    it until their footprints all but meet (bisection to a millimetre), then touching it or
    left up to :data:`GAP` apart (:data:`TOUCHING`); None when that side has no room."""
    _, there, _, size = desk.objects[other]
    direction = rng.normal(size=2)
    direction /= np.linalg.norm(direction)
    reach = (np.linalg.norm(size[:2]) + np.linalg.norm(thing.extents[:2])) / 2
    far, near = 1.0, 0.0  # in units of reach: far is free, near overlaps
    if not _free(desk, there[:2] + direction * reach, yaw, thing.extents):
        return None
    for _ in range(10):
        middle = (far + near) / 2
        if _free(desk, there[:2] + direction * reach * middle, yaw, thing.extents):
            far = middle
        else:
            near = middle
    gap = 0.0 if rng.random() < TOUCHING else rng.uniform(0.0, GAP)
    return cast("np.ndarray", there[:2] + direction * (reach * far + gap))


def crowded_table(seed: int, n_objects: int | None = None) -> CrowdedFrame:
    """One crowded tabletop (see the module docstring), the same for the same seed.

    Parameters
    ----------
    seed : int
    n_objects : int, optional
        Objects to place (10-20 drawn by default); fewer when the table has no room left.

    Returns
    -------
    CrowdedFrame
    """
    rng = np.random.default_rng([seed, 11])
    wanted = int(rng.integers(10, 21)) if n_objects is None else int(n_objects)
    if wanted < 1:
        raise ValueError(f"n_objects must be at least 1; got {n_objects}")
    desk = Desk(length=1.2, width=0.8, table_height=0.74)
    tops: list[float] = []  # each object's top, metres above the table
    under: list[int] = []  # the object each stands on, -1 for the table
    stacked = touching = 0
    for _ in range(50 * wanted):
        if len(desk.objects) == wanted:
            break
        kind = KINDS[int(rng.integers(len(KINDS)))]
        thing = _draw(kind, rng)
        below = -1
        yaw = float(rng.uniform(-np.pi / 2, np.pi / 2))
        bare = [
            k
            for k, (name, *_) in enumerate(desk.objects)
            if name == "box" and under[k] < 0 and k not in under
        ]
        if kind == "box" and bare and rng.random() < STACKED:
            below = bare[int(rng.integers(len(bare)))]
            _, there, below_yaw, size = desk.objects[below]
            if np.prod(thing.extents[:2]) > 0.6 * np.prod(size[:2]):
                continue  # what stands on a box is smaller than it
            offset = rng.uniform(-0.2, 0.2, 2) * size[:2]
            centre = there[:2] + yaw_rotation(below_yaw)[:2, :2] @ offset
            base = tops[below]
            stacked += 1
        elif desk.objects:
            on_table = [k for k in range(len(desk.objects)) if under[k] < 0]
            found = _against(desk, on_table[int(rng.integers(len(on_table)))], thing, yaw, rng)
            if found is None:
                continue
            centre, base = found, 0.0
            touching += 1
        else:
            centre, base = np.mean(TABLE_AREA, axis=0) + rng.uniform(-0.1, 0.1, 2), 0.0
        desk.add(
            kind,
            [*centre, base + thing.extents[2] / 2],
            yaw,
            thing.extents,
            _solids(thing, centre, yaw, base),
        )
        tops.append(base + float(thing.extents[2]))
        under.append(below)
    camera = _camera(rng)
    frame = scan(desk, camera, rng)
    return CrowdedFrame(
        points=(frame.points - camera.position) @ camera.rotation,
        colours=frame.colours,
        labels=_labels(desk, frame.surface_of),
        n_objects=len(desk.objects),
        kinds=tuple(name for name, *_ in desk.objects),
        stacked=stacked,
        touching=touching,
    )


def _camera(rng: np.random.Generator) -> Camera:
    """A camera 1.0-1.3 m from the table's middle, looking down at 35-45 degrees, from the
    front with up to 20 degrees to either side, as the database's clouds were taken (a
    little farther than their Kinect, so that the tall objects in front stay beyond the
    Kinect V2's 0.5 m)."""
    tilt = np.deg2rad(rng.uniform(35.0, 45.0))
    side = np.deg2rad(rng.uniform(-20.0, 20.0))
    distance = rng.uniform(1.0, 1.3)
    target = np.array([0.6, 0.4, 0.05])
    back = np.array([np.sin(side), -np.cos(side)]) * distance * np.cos(tilt)
    position = np.array([target[0] + back[0], target[1] + back[1], distance * np.sin(tilt)])
    return look_at(position, target)


def _labels(desk: Desk, surface_of: np.ndarray) -> np.ndarray:
    """Each pixel's label in the database's convention from the solid it returned from."""
    n = len(desk.primitives)
    part = np.zeros(n + 3, dtype=np.int64)
    seen: dict[int, int] = {}
    for index, primitive in enumerate(desk.primitives):
        p = seen.get(primitive.owner, 0)
        seen[primitive.owner] = p + 1
        part[index] = 10 * (FIRST_OBJECT + primitive.owner) + p
    part[n] = TABLE_LABEL  # the table top; the floor and the wall stay 0
    return np.where(surface_of >= 0, part[np.maximum(surface_of, 0)], 0)


__all__ = ["HEIGHT", "WIDTH", "CrowdedFrame", "crowded_table"]
