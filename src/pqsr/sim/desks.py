"""Simulated office desks seen through a Kinect V2, with annotations in the KTH format.

Desks (:func:`generate_desk`) are drawn per *owner* (:class:`Owner`: handedness, where the mug
and the phone go, one or two monitors or a laptop, how much clutter, and their own objects,
whose sizes all their scenes share) under a seed. Sizes and relative placements are calibrated
on the statistics of the 351 real KTH desks in ``shared/data`` (medians and spreads below; no
real data is copied): e.g. monitors stand 0.23 m behind the keyboard, the mouse 0.33 m to its
right (98 % of desks), mugs on the owner's side; between owners an object's size varies as
much as the real annotated boxes of its class do, so that classes overlap where real ones do
(a mobile and a mouse, a mug and a glass, a stack of papers and a book).

Every object is built from primitives (:class:`Primitive`: upright boxes, vertical cylinders,
ellipsoids): a monitor is a panel on a neck on a base, a mug a cylinder with a handle, a mouse
an ellipsoid, a keyboard a thin slab, a phone a handset on a base or a flat mobile, a lamp a
foot, a pole and a head. The frame is the KTH table frame: origin at the table's near-left
corner, z = 0 on the top, +x to the seated user's right, +y away from the user; the floor is at
``-table_height`` and a wall stands behind the desk.

The sensor (:func:`scan`): 512 x 424 pixels, 70.6 x 60 degrees field of view, depth range
0.5-4.5 m, at a person's or robot's eye height 1.0-1.6 m above the floor in front of the desk,
looking down at it. Every pixel's ray is cast against every primitive (occlusion is real);
depth noise along the ray follows the axial noise model Fankhauser et al. measured for the
Kinect V2 indoors ("Kinect v2 for Mobile Robot Navigation: Evaluation and Modeling", ICAR
2015): standard deviation ``1.5 - 0.5 z + 0.3 z^2 + 0.1 z^1.5 theta^2 / (pi/2 - theta)^2``
millimetres at depth z (metres) on a surface seen at ``theta`` from its normal: 1.3 mm at 1 m
and 1.7 mm at 2 m face on, 1.7 mm and 2.8 mm at 60 degrees, 7.7 mm and 19.8 mm at 80 degrees
(:func:`simulated_depth_noise`). The field of view frames the desk's middle, so objects at its
ends are often cut by the image border, and objects behind others lose what those hide.
Returns are missing (NaN) where the surface is seen at more than 80 degrees from its normal,
at random (1 %), for most rays through a glass (:data:`GLASS_RETURNS`), and for half of the
pixels at depth edges (a neighbour 3 cm nearer or farther); the other half are *flying
pixels*, as a time-of-flight camera's pixel that sees both sides of an edge returns a depth
between the two. Each point has its surface's colour, shaded by the angle.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import cast

import numpy as np

from ..core.geometry import footprint_corners, matrix_quaternion, yaw_rotation
from ..core.memory import disk_at_hand, refuse_beyond
from ..core.scene import TABLE_CLASS, Scene, SceneObject, Viewpoint, plane_patch

SIMULATOR_VERSION = 3
"""Changes whenever the same seed makes other scenes (2: owners' own objects, real size
spreads, glasses, flying pixels; 3: the Kinect V2's own depth noise, growing with the angle of
incidence), so that a demo folder of another version is made again."""
WIDTH, HEIGHT = 512, 424
FOV_X, FOV_Y = np.deg2rad(70.6), np.deg2rad(60.0)
MIN_RANGE, MAX_RANGE = 0.5, 4.5
Vector = Sequence[float] | np.ndarray
"""A point or a size: three numbers, or an array of them."""
GRAZING = np.cos(np.deg2rad(80.0))
EDGE_JUMP = 0.03
"""Depth step (m) between neighbouring pixels that makes an edge."""
EDGE_DROPPED = 0.5
"""Share of edge pixels the sensor's own filter removes; the rest are flying pixels."""
GLASS_RETURNS = 0.3
"""Share of the rays meeting a glass that return (time-of-flight light passes through it)."""

# Calibration from the real KTH desks: the median extents (long, short, height) in metres of
# each class's annotated boxes, and their spread, (p90 - p10) / 2.563, the standard deviation a
# normal distribution with that 10-90 % range has. Boxes of the 351 desks; an owner's objects
# are drawn from these once (between owners the spread is the real one) and vary by
# WITHIN_OWNER from scene to scene. The monitor's and the lamp's shapes are the simulator's own;
# a mobile and a desk telephone are both "Phone" in the real data, whose spread mixes the two.
SIZES = {
    "Keyboard": ((0.445, 0.150, 0.050), (0.020, 0.037, 0.016)),
    "Monitor": ((0.549, 0.203, 0.470), (0.073, 0.063, 0.051)),
    "Mouse": ((0.127, 0.079, 0.050), (0.016, 0.013, 0.010)),
    "Mug": ((0.134, 0.107, 0.111), (0.024, 0.016, 0.018)),
    "Glass": ((0.093, 0.093, 0.124), (0.018, 0.018, 0.026)),
    "Telephone": ((0.230, 0.190, 0.090), (0.030, 0.030, 0.015)),
    "Mobile": ((0.140, 0.070, 0.015), (0.012, 0.006, 0.004)),
    "Papers": ((0.309, 0.232, 0.057), (0.055, 0.048, 0.034)),
    "Book": ((0.252, 0.189, 0.075), (0.045, 0.041, 0.046)),
    "Laptop": ((0.357, 0.282, 0.216), (0.027, 0.040, 0.030)),
    "Bottle": ((0.097, 0.087, 0.233), (0.018, 0.018, 0.043)),
    "Lamp": ((0.180, 0.160, 0.450), (0.020, 0.020, 0.060)),
}
WITHIN_OWNER = 0.03
"""Relative spread of an owner's object from one scene to the next (a stack of papers grows, a
monitor is turned)."""
MONITOR_BEHIND = (0.23, 0.05)  # metres behind the keyboard, spread
MOUSE_SIDE = (0.33, 0.05)
PALETTES: dict[str, tuple[tuple[int, int, int], ...]] = {
    "Keyboard": ((40, 40, 45), (25, 25, 25), (220, 220, 215), (170, 170, 175)),
    "Monitor": ((25, 25, 30), (45, 45, 50), (200, 200, 200)),
    "Mouse": ((60, 60, 70), (20, 20, 20), (230, 230, 230), (150, 150, 160)),
    "Mug": ((200, 60, 50), (240, 240, 235), (40, 60, 150), (30, 30, 30), (230, 200, 60)),
    "Glass": ((190, 205, 210),),
    "Telephone": ((95, 90, 110), (30, 30, 30), (200, 200, 195)),
    "Mobile": ((20, 20, 20), (230, 230, 230), (120, 120, 130)),
    "Papers": ((240, 240, 235), (230, 225, 200)),
    "Book": ((60, 90, 160), (160, 50, 40), (40, 120, 60), (230, 220, 200), (30, 30, 30)),
    "Laptop": ((150, 150, 155), (30, 30, 35), (200, 200, 205)),
    "Bottle": ((60, 160, 80), (200, 220, 230), (40, 80, 170), (230, 230, 230)),
    "Lamp": ((220, 200, 60), (30, 30, 30), (230, 230, 230)),
}
"""The colours an owner's object of each class may have, one drawn per owner: as in real
offices, a mug or a book may be any colour and a keyboard, a mouse and a mobile are all often
black, so that colour tells classes apart no better than it does on real desks."""
COLOURS = {
    **{name: palette[0] for name, palette in PALETTES.items()},
    "Table": (150, 120, 90),
    "floor": (110, 100, 90),
    "wall": (225, 225, 220),
}
"""The surroundings' colours, and each class's first (an object not of an owner's drawing)."""
CLASS_MAP = {"Telephone": "Phone", "Mobile": "Phone"}


@dataclass(frozen=True)
class Owner:
    """The habits and belongings of a desk's owner, which all of their scenes share
    (``mobile``: how often the phone on the desk is their mobile rather than the desk phone;
    ``glass``: how often a glass stands by the mug; ``belongings`` and ``colours``: the extents
    and the colour of each of their objects, drawn once from :data:`SIZES` and
    :data:`PALETTES`)."""

    right_handed: bool
    mug_right: bool
    phone_right: bool
    two_monitors: bool
    laptop: bool
    mobile: float
    clutter: int
    keyboard_shift: float
    glass: float = 0.0
    belongings: tuple[tuple[str, tuple[float, float, float]], ...] = ()
    colours: tuple[tuple[str, tuple[int, int, int]], ...] = ()

    @classmethod
    def draw(cls, rng: np.random.Generator) -> Owner:
        right = bool(rng.random() < 0.9)
        mug_right = bool(rng.random() < 0.7)
        phone_right = bool(rng.random() < 0.35)
        two_monitors = bool(rng.random() < 0.4)
        laptop = bool(rng.random() < 0.3)
        mobile = float(rng.uniform(0.1, 0.5))
        clutter = int(rng.integers(1, 4))
        keyboard_shift = float(rng.normal(0.0, 0.12))
        glass = float(rng.uniform(0.0, 0.4))
        belongings = tuple(
            (name, cast("tuple[float, float, float]", tuple(map(float, _drawn(*sizes, rng)))))
            for name, sizes in SIZES.items()
        )
        colours = tuple(
            (name, palette[int(rng.integers(len(palette)))]) for name, palette in PALETTES.items()
        )
        return cls(
            right, mug_right, phone_right, two_monitors, laptop, mobile, clutter,
            keyboard_shift, glass, belongings, colours,
        )  # fmt: skip

    def colour_of(self, name: str) -> tuple[int, int, int]:
        """The colour of the owner's object ``name`` (the class's first for an owner made by
        hand)."""
        return dict(self.colours).get(name, COLOURS[name])

    def size_of(self, name: str, rng: np.random.Generator) -> np.ndarray:
        """Extents of the owner's object ``name`` in one scene: theirs, varied a little."""
        own = dict(self.belongings).get(name)
        if own is None:  # an owner made by hand: any object of the class
            return _drawn(*SIZES[name], rng)
        return np.asarray(np.maximum(np.asarray(own) * (1 + rng.normal(0, WITHIN_OWNER, 3)), 0.005))


@dataclass(frozen=True)
class Primitive:
    """A solid: ``kind`` "box" (extents), "cylinder" (radius, radius, height, vertical axis) or
    "ellipsoid" (semi-axes); centre and yaw in the table frame; its object's index (-1: none);
    the share of the sensor's rays that return from it (a glass lets most through)."""

    kind: str
    centre: tuple[float, float, float]
    yaw: float
    size: tuple[float, float, float]
    colour: tuple[int, int, int]
    owner: int = -1
    returns: float = 1.0


@dataclass
class Desk:
    """A generated desk: the annotated objects (in order) and the solids they are made of."""

    length: float
    width: float
    table_height: float
    objects: list[tuple[str, np.ndarray, float, np.ndarray]] = field(default_factory=list)
    primitives: list[Primitive] = field(default_factory=list)

    def add(
        self, name: str, centre: Vector, yaw: float, extents: Vector, parts: list[Primitive]
    ) -> None:
        """An annotated object (name, box centre, yaw, box extents) and its solids."""
        index = len(self.objects)
        self.objects.append((name, np.asarray(centre, float), float(yaw), np.asarray(extents)))
        for part in parts:
            self.primitives.append(dataclasses.replace(part, owner=index))

    def footprints_free(
        self, centre: Vector, extents: Vector, yaw: float, margin: float = 0.02
    ) -> bool:
        """No other object's footprint overlaps this one's (separating axes of rectangles)."""
        mine = _corners(centre, yaw, np.asarray(extents[:2]) + margin)
        return not any(
            _overlap(mine, _corners(other, other_yaw, size[:2]))
            for _, other, other_yaw, size in self.objects
        )


def _corners(centre: Vector, yaw: float, size: Vector) -> np.ndarray:
    return cast(
        "np.ndarray",
        footprint_corners(
            np.asarray(centre, dtype=float)[None], yaw_rotation(yaw)[None], np.asarray(size)[None]
        )[0],
    )


def _overlap(a: np.ndarray, b: np.ndarray) -> bool:
    for polygon in (a, b):
        for edge in np.diff(np.vstack([polygon, polygon[:1]]), axis=0):
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


def _drawn(
    median: Sequence[float], spread: Sequence[float], rng: np.random.Generator
) -> np.ndarray:
    """Extents drawn around ``median`` with ``spread``, the long side kept the longer."""
    e = np.maximum(np.asarray(median) + rng.normal(0, spread), 0.005)
    e[:2] = np.sort(e[:2])[::-1]
    return np.asarray(e)


def _local(centre: Vector, yaw: float, offset: Vector) -> tuple[float, float, float]:
    c, s = np.cos(yaw), np.sin(yaw)
    x, y, z = offset
    return (centre[0] + c * x - s * y, centre[1] + s * x + c * y, z)


def _shape(
    name: str,
    centre: Vector,
    yaw: float,
    e: np.ndarray,
    colour: tuple[int, int, int] | None = None,
) -> list[Primitive]:
    """The solids of an object of class ``name`` with box centre, yaw and extents ``e``, of
    ``colour`` (by default the class's first)."""
    colour = COLOURS[name] if colour is None else colour
    x, y = centre[0], centre[1]
    if name == "Monitor":
        panel_height = e[2] * 0.7
        base = (0.6 * e[1], 0.8 * e[1], 0.02)
        return [
            Primitive("box", (x, y, 0.01), yaw, (min(0.25, e[0]), base[1], 0.02), colour),
            Primitive(
                "box",
                _local(centre, yaw, (0, 0.02, e[2] * 0.2)),
                yaw,
                (0.05, 0.03, e[2] * 0.4),
                colour,
            ),
            Primitive(
                "box",
                _local(centre, yaw, (0, 0.05, e[2] - panel_height / 2)),
                yaw,
                (e[0], 0.03, panel_height),
                colour,
            ),
        ]
    if name == "Mug":
        radius = e[1] / 2 * 0.85
        return [
            Primitive("cylinder", (x, y, e[2] / 2), 0.0, (radius, radius, e[2]), colour),
            Primitive(
                "box",
                _local(centre, yaw, (radius + 0.012, 0, e[2] / 2)),
                yaw,
                (0.024, 0.012, e[2] * 0.6),
                colour,
            ),
        ]
    if name == "Mouse":
        return [Primitive("ellipsoid", (x, y, 0.0), yaw, (e[0] / 2, e[1] / 2, e[2]), colour)]
    if name in ("Bottle", "Glass"):
        returns = GLASS_RETURNS if name == "Glass" else 1.0
        size = (e[0] / 2, e[0] / 2, e[2])
        return [Primitive("cylinder", (x, y, e[2] / 2), 0.0, size, colour, returns=returns)]
    if name == "Telephone":
        return [
            Primitive("box", (x, y, e[2] * 0.3), yaw, (e[0], e[1], e[2] * 0.6), colour),
            Primitive(
                "box",
                _local(centre, yaw, (0, e[1] * 0.25, e[2] * 0.8)),
                yaw,
                (e[0], e[1] * 0.3, e[2] * 0.4),
                colour,
            ),
        ]
    if name == "Laptop":
        return [
            Primitive("box", (x, y, 0.01), yaw, (e[0], e[1], 0.02), colour),
            Primitive(
                "box",
                _local(centre, yaw, (0, e[1] / 2 - 0.01, e[2] / 2)),
                yaw,
                (e[0], 0.012, e[2]),
                (30, 30, 35),
            ),
        ]
    if name == "Lamp":
        return [
            Primitive("cylinder", (x, y, 0.015), 0.0, (0.08, 0.08, 0.03), colour),
            Primitive("box", (x, y, e[2] / 2), yaw, (0.02, 0.02, e[2]), colour),
            Primitive(
                "box",
                _local(centre, yaw, (0.04, 0, e[2] - 0.03)),
                yaw,
                (e[0] * 0.8, 0.08, 0.05),
                colour,
            ),
        ]
    return [Primitive("box", (x, y, e[2] / 2), yaw, tuple(e), colour)]  # a slab or a block


def generate_desk(owner: Owner, rng: np.random.Generator) -> Desk:
    """One scene of an owner's desk: objects placed by the owner's habits, sizes drawn."""
    desk = Desk(
        length=float(np.clip(rng.normal(1.6, 0.15), 1.2, 2.0)),
        width=float(np.clip(rng.normal(0.78, 0.05), 0.65, 0.9)),
        table_height=float(rng.uniform(0.70, 0.76)),
    )
    L, W = desk.length, desk.width

    def place(name: str, x: float, y: float, yaw: float) -> bool:
        e = owner.size_of(name, rng)
        x = float(np.clip(x, e[0] / 2 + 0.02, L - e[0] / 2 - 0.02))
        y = float(np.clip(y, e[1] / 2 + 0.02, W - e[1] / 2 - 0.02))
        centre = np.array([x, y, e[2] / 2])
        if not desk.footprints_free(centre, e, yaw, margin=0.0):
            return False
        desk.add(name, centre, yaw, e, _shape(name, centre, yaw, e, owner.colour_of(name)))
        return True

    kx = L / 2 + owner.keyboard_shift + rng.normal(0, 0.03)
    ky = 0.20 + rng.normal(0, 0.03)
    place("Keyboard", kx, ky, rng.normal(0, 0.05))
    monitors = [0.0] if not owner.two_monitors else [-0.3, 0.3]
    for dx in monitors:
        behind = rng.normal(*MONITOR_BEHIND) + 0.05
        place("Monitor", kx + dx + rng.normal(0, 0.03), ky + behind, rng.normal(0, 0.08))
    side = 1.0 if owner.right_handed else -1.0
    place(
        "Mouse",
        kx + side * rng.normal(*MOUSE_SIDE),
        ky + rng.normal(-0.02, 0.03),
        rng.normal(0, 0.2),
    )
    mug_side = 1.0 if owner.mug_right else -1.0
    for _ in range(5):
        if place("Mug", kx + mug_side * rng.uniform(0.42, 0.62), ky + rng.uniform(0.0, 0.2), 0.0):
            break
    if rng.random() < owner.glass:  # a glass by the mug, or where the mug would be
        for _ in range(5):
            if place(
                "Glass", kx + mug_side * rng.uniform(0.4, 0.7), ky + rng.uniform(0.0, 0.3), 0.0
            ):
                break
    phone_side = 1.0 if owner.phone_right else -1.0
    phone = "Mobile" if rng.random() < owner.mobile else "Telephone"
    for _ in range(5):
        if place(
            phone,
            kx + phone_side * rng.uniform(0.55, 0.75),
            ky + rng.uniform(0.05, 0.3),
            rng.normal(0, 0.3),
        ):
            break
    if owner.laptop:
        place("Laptop", kx - side * 0.6, ky + 0.2, rng.normal(0, 0.1))
    for _ in range(owner.clutter):
        name = str(rng.choice(["Papers", "Book", "Bottle", "Lamp"]))
        for _ in range(10):
            if place(
                name,
                rng.uniform(0.1, L - 0.1),
                rng.uniform(0.1, W - 0.1),
                rng.uniform(-np.pi, np.pi),
            ):
                break
    return desk


@dataclass(frozen=True)
class Camera:
    """The sensor pose: ``position`` and ``R_world_camera`` (camera x right, y down, z ahead)."""

    position: np.ndarray
    rotation: np.ndarray

    @property
    def viewpoint(self) -> Viewpoint:
        return Viewpoint(self.position, self.rotation[:, 2])


def place_camera(desk: Desk, rng: np.random.Generator) -> Camera:
    """A person or robot 1.0-1.6 m tall in front of the desk, looking down at it."""
    eye = rng.uniform(1.0, 1.6) - desk.table_height
    position = np.array([desk.length / 2 + rng.normal(0, 0.15), -rng.uniform(0.45, 0.8), eye])
    target = np.array([desk.length / 2 + rng.normal(0, 0.1), desk.width * 0.45, 0.0])
    return look_at(position, target)


def look_at(position: Vector, target: Vector) -> Camera:
    """An upright camera (not rolled) at ``position`` looking at ``target``, table frame."""
    position = np.asarray(position, dtype=float)
    forward = np.asarray(target, dtype=float) - position
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return Camera(position, np.column_stack([right, down, forward]))


def _environment(desk: Desk) -> list[Primitive]:
    L, W, H = desk.length, desk.width, desk.table_height
    return [
        Primitive("box", (L / 2, W / 2, -0.015), 0.0, (L, W, 0.03), COLOURS["Table"]),
        Primitive("box", (L / 2, W / 2, -H - 0.01), 0.0, (8.0, 8.0, 0.02), COLOURS["floor"]),
        Primitive("box", (L / 2, W + 0.35, 0.5), 0.0, (8.0, 0.02, 3.0), COLOURS["wall"]),
    ]


def ray_cast(
    primitives: list[Primitive], origin: np.ndarray, directions: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest hit of each ray.

    Parameters
    ----------
    primitives : list of Primitive
    origin : ndarray of shape (3,)
    directions : ndarray of shape (n, 3)
        Unit ray directions.

    Returns
    -------
    distance : ndarray of shape (n,)
        Along the ray; inf where nothing is hit.
    which : ndarray of int, shape (n,)
        Index of the primitive hit, -1 for none.
    normal : ndarray of shape (n, 3)
        Unit surface normal at the hit, in the world frame.
    """
    n = len(directions)
    best = np.full(n, np.inf)
    which = np.full(n, -1)
    normal = np.zeros((n, 3))
    for index, part in enumerate(primitives):
        rotation = yaw_rotation(part.yaw)
        o = rotation.T @ (origin - np.asarray(part.centre))
        d = directions @ rotation  # = (R^T d) for each row
        t, local_normal = _intersect(part.kind, np.asarray(part.size, float), o, d)
        closer = t < best
        if closer.any():
            best[closer] = t[closer]
            which[closer] = index
            normal[closer] = local_normal[closer] @ rotation.T
    return best, which, normal


def _intersect(
    kind: str, size: np.ndarray, o: np.ndarray, d: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Distance to a primitive in its own frame (inf for a miss) and the local normals."""
    n = len(d)
    with np.errstate(divide="ignore", invalid="ignore"):
        if kind == "box":
            half = size / 2
            t1, t2 = (-half - o) / d, (half - o) / d
            near, far = np.minimum(t1, t2), np.maximum(t1, t2)
            t_near, t_far = near.max(axis=1), far.min(axis=1)
            hit = (t_far >= t_near) & (t_near > 1e-6)
            axis = near.argmax(axis=1)
            normal = np.zeros((n, 3))
            normal[np.arange(n), axis] = -np.sign(d[np.arange(n), axis])
            return np.where(hit, t_near, np.inf), normal
        if kind == "ellipsoid":  # the lower half is below the table: only the dome is seen
            a = size
            oo, dd = o / a, d / a
            A = (dd * dd).sum(axis=1)
            B = 2 * (dd @ oo)
            C = oo @ oo - 1
            disc = B * B - 4 * A * C
            t = (-B - np.sqrt(np.maximum(disc, 0))) / (2 * A)
            point = o + t[:, None] * d
            hit = (disc >= 0) & (t > 1e-6) & (point[:, 2] >= 0)
            normal = point / (a * a)
            normal /= np.linalg.norm(normal, axis=1, keepdims=True) + 1e-12
            return np.where(hit, t, np.inf), normal
        radius, height = size[0], size[2]
        A = d[:, 0] ** 2 + d[:, 1] ** 2
        B = 2 * (o[0] * d[:, 0] + o[1] * d[:, 1])
        C = o[0] ** 2 + o[1] ** 2 - radius**2
        disc = B * B - 4 * A * C
        t_side = (-B - np.sqrt(np.maximum(disc, 0))) / (2 * A)
        z_side = o[2] + t_side * d[:, 2]
        side = (disc >= 0) & (t_side > 1e-6) & (np.abs(z_side) <= height / 2)
        t_cap = (np.sign(o[2]) * height / 2 - o[2]) / d[:, 2]
        cap_point = o[None, :2] + t_cap[:, None] * d[:, :2]
        cap = (t_cap > 1e-6) & ((cap_point**2).sum(axis=1) <= radius**2) & (abs(o[2]) > height / 2)
        t = np.where(side, t_side, np.inf)
        t = np.where(cap & (t_cap < t), t_cap, t)
        normal = np.zeros((n, 3))
        side_point = o[None, :2] + t_side[:, None] * d[:, :2]
        normal[:, :2] = side_point / radius
        use_cap = cap & (t == t_cap)
        normal[use_cap] = [0.0, 0.0, np.sign(o[2])]
        return t, normal


def camera_rays(camera: Camera) -> np.ndarray:
    """Unit ray directions of every pixel, row-major (424 rows of 512), in the world frame."""
    fx = (WIDTH / 2) / np.tan(FOV_X / 2)
    fy = (HEIGHT / 2) / np.tan(FOV_Y / 2)
    u, v = np.meshgrid(np.arange(WIDTH) + 0.5, np.arange(HEIGHT) + 0.5)
    local = np.column_stack(
        [(u.ravel() - WIDTH / 2) / fx, (v.ravel() - HEIGHT / 2) / fy, np.ones(u.size)]
    )
    local /= np.linalg.norm(local, axis=1, keepdims=True)
    return cast("np.ndarray", local @ camera.rotation.T)


def _across_the_edge(grid: np.ndarray) -> np.ndarray:
    """For each pixel of a (rows, columns) depth image, the depth of the 4-neighbour farthest
    from its own when that is more than :data:`EDGE_JUMP` away; NaN elsewhere."""
    best = np.full(grid.shape, np.nan)
    gap = np.zeros(grid.shape)
    padded = np.pad(grid, 1, constant_values=np.nan)
    rows, columns = grid.shape
    for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        other = padded[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + columns]
        with np.errstate(invalid="ignore"):
            jump = np.abs(other - grid)
            wider = jump > np.maximum(gap, EDGE_JUMP)
        best = np.where(wider, other, best)
        gap = np.where(wider, jump, gap)
    return best


def simulated_depth_noise(
    depth: np.ndarray | float, incidence: np.ndarray | float = 0.0
) -> np.ndarray:
    """Standard deviation of a Kinect V2's depth noise along the ray (Fankhauser et al., 2015).

    ``sigma_z = 1.5 - 0.5 z + 0.3 z^2 + 0.1 z^(3/2) theta^2 / (pi/2 - theta)^2`` mm, the axial
    model they fitted indoors; the first three terms grow with the distance as the returned
    light weakens, the last with how obliquely the surface is seen.

    Parameters
    ----------
    depth : ndarray or float
        Depth ``z`` along the camera's axis, metres; any shape.
    incidence : ndarray or float
        Angle ``theta`` (radians, ``[0, pi/2)``) between the ray and the surface's normal;
        broadcast against ``depth``. The scan drops returns beyond :data:`GRAZING` (80
        degrees), where the term is 64 times its value at 45 degrees.

    Returns
    -------
    ndarray
        Standard deviation in metres, the broadcast shape.
    """
    z = np.asarray(depth, dtype=float)
    theta = np.asarray(incidence, dtype=float)
    oblique = theta**2 / (np.pi / 2 - theta) ** 2
    return np.asarray(1e-3 * (1.5 - 0.5 * z + 0.3 * z**2 + 0.1 * z**1.5 * oblique))


@dataclass(frozen=True, eq=False)
class Scan:
    """An organised simulated frame: (424 * 512, 3) points with NaN, colours, hit objects.

    ``object_of`` is each pixel's annotated object (-1: none or no return); ``surface_of``
    the solid it returned from: an index into the desk's primitives followed by the table
    top, the floor and the wall (-1: no return)."""

    points: np.ndarray
    colours: np.ndarray
    object_of: np.ndarray
    camera: Camera
    surface_of: np.ndarray


def scan(desk: Desk, camera: Camera, rng: np.random.Generator) -> Scan:
    """Ray-cast the desk from the camera, with the sensor's noise and missing returns."""
    objects = desk.primitives
    everything = [*objects, *_environment(desk)]
    directions = camera_rays(camera)
    distance, which, normal = ray_cast(everything, camera.position, directions)
    depth = distance * (directions @ camera.rotation[:, 2])  # z in the camera frame
    valid = np.isfinite(distance) & (depth >= MIN_RANGE) & (depth <= MAX_RANGE)
    cosine = np.abs(np.einsum("ij,ij->i", normal, directions))
    valid &= cosine >= GRAZING
    grid = np.where(valid, depth, np.nan).reshape(HEIGHT, WIDTH)
    across = _across_the_edge(grid).ravel()  # the depth on the far side of an edge, or NaN
    edge = np.isfinite(across)
    valid &= ~(edge & (rng.random(len(valid)) < EDGE_DROPPED))
    valid &= rng.random(len(valid)) >= 0.01
    returns = np.array([p.returns for p in everything] + [1.0])[which]  # -1: nothing hit
    valid &= rng.random(len(valid)) < returns
    # A flying pixel: a time-of-flight pixel that sees both sides of an edge returns a depth
    # between them (a "mixed pixel"), so a veil of points trails from an object's outline
    # towards what lies behind or in front of it.
    mixed = np.where(edge & valid, rng.random(len(valid)), 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        distance = np.where(
            mixed > 0, distance * (1 + mixed * (np.nan_to_num(across) / depth - 1)), distance
        )
    depth = distance * (directions @ camera.rotation[:, 2])
    incidence = np.arccos(np.clip(cosine, GRAZING, 1.0))
    noisy = distance + rng.normal(0.0, 1.0, len(distance)) * simulated_depth_noise(
        np.where(valid, depth, 1.0), incidence
    )
    points = camera.position + directions * np.where(valid, noisy, np.nan)[:, None]
    palette = np.array([p.colour for p in everything], dtype=float)
    shade = 0.55 + 0.45 * cosine[:, None]
    colours = palette[np.maximum(which, 0)] * shade + rng.normal(0, 4, (len(which), 3))
    colours = np.clip(np.where(valid[:, None], colours, 0), 0, 255).astype(np.uint8)
    owners = np.array([p.owner for p in objects] + [-1] * (len(everything) - len(objects)))
    object_of = np.where(valid & (which >= 0), owners[np.maximum(which, 0)], -1)
    return Scan(points, colours, object_of, camera, np.where(valid, which, -1))


def annotation_scene(
    desk: Desk, frame: Scan | None, scene_id: str, camera: Camera | None = None
) -> Scene:
    """The desk's objects as an annotated scene (table first), with each object's pixels in
    ``frame``; without a frame, boxes alone, seen from ``camera`` (the frame's otherwise)."""
    table = plane_patch(TABLE_CLASS, [desk.length / 2, desk.width / 2], [desk.length, desk.width])
    objects, counts = [table], dict[str, int]()
    for index, (name, centre, yaw, extents) in enumerate(desk.objects):
        counts[name] = counts.get(name, 0) + 1
        object_id = name if counts[name] == 1 else f"{name}_{counts[name] - 1}"
        label = CLASS_MAP.get(name, name)
        pixels = None if frame is None else np.flatnonzero(frame.object_of == index)
        objects.append(SceneObject.from_yaw(object_id, label, centre, yaw, extents, pixels))
    seen_from = frame.camera if camera is None and frame is not None else camera
    if seen_from is None:
        raise ValueError("a scene without a frame needs the camera it is seen from")
    return Scene(scene_id, tuple(objects), seen_from.viewpoint)


def annotated_desks(n_scenes: int, seed: int, scenes_per_owner: int = 2) -> list[Scene]:
    """``n_scenes`` annotated desks of ``n_scenes / scenes_per_owner`` owners, boxes only.

    As real annotated data comes (many desks annotated with boxes, few recorded as clouds),
    these are what context can learn from: each is an owner's desk and a viewpoint drawn as
    for :func:`dataset_scene`, without the ray casting, so a desk takes a millisecond. Owner
    ``k``'s scenes are ``Annotated<k>_Table_<j>``; the owners come from ``default_rng([seed,
    2])``, a stream :func:`dataset_scene` never draws from.
    """
    if n_scenes < 1 or scenes_per_owner < 1:
        raise ValueError("n_scenes and scenes_per_owner must be at least 1")
    owners_rng = np.random.default_rng([seed, 2])
    owners = [Owner.draw(owners_rng) for _ in range(-(-n_scenes // scenes_per_owner))]
    scenes: list[Scene] = []
    for number in range(n_scenes):
        k, j = divmod(number, scenes_per_owner)
        rng = np.random.default_rng([seed, 3, number])
        desk = generate_desk(owners[k], rng)
        camera = place_camera(desk, rng)
        scenes.append(annotation_scene(desk, None, f"Annotated{k:03d}_Table_{j}", camera))
    return scenes


def simulate_scene(seed: int, owner: Owner, scene_id: str) -> tuple[Desk, Scan, Scene]:
    """One scene of an owner's desk, scanned: the desk, the frame and its annotation."""
    rng = np.random.default_rng(seed)
    desk = generate_desk(owner, rng)
    camera = place_camera(desk, rng)
    frame = scan(desk, camera, rng)
    return desk, frame, annotation_scene(desk, frame, scene_id)


def dataset_scene(seed: int, number: int, scenes_per_owner: int = 2) -> tuple[Desk, Scan, Scene]:
    """Scene ``number`` of the data set :func:`generate_dataset` writes for ``seed``.

    Owner ``k = number // scenes_per_owner`` is the k-th owner drawn from
    ``default_rng([seed, 0])``; the scene's own seed comes from ``default_rng([seed, 1,
    number])``, so any scene can be made alone, and the same seed always makes the same set.

    Returns
    -------
    desk : Desk
    scan : Scan
    scene : Scene
        The annotation, id ``Owner<k>_Table_<j>``.
    """
    k, j = divmod(number, scenes_per_owner)
    owners_rng = np.random.default_rng([seed, 0])
    owner = [Owner.draw(owners_rng) for _ in range(k + 1)][k]
    scene_seed = int(np.random.default_rng([seed, 1, number]).integers(2**31))
    return simulate_scene(scene_seed, owner, f"Owner{k:02d}_Table_{j}")


SCENE_FILE_BYTES = 3.6e6
"""What a generated scene's files take on disk: the binary PCD of a 512 x 424 frame (3.4 MB,
16 bytes a point), its annotation XML and its viewpoint."""


def generate_dataset(
    n_scenes: int,
    seed: int,
    out: str | Path,
    scenes_per_owner: int = 2,
    progress: Callable[[int], None] | None = None,
) -> list[Path]:
    """Write ``n_scenes`` simulated scenes into ``out``: for each, ``<id>.pcd`` (binary,
    organised 512 x 424 with NaN), ``<id>.xml`` (KTH annotation with point indices and the
    table's size) and ``<id>.viewpoint.json`` (the camera). Owner k's scenes are named
    ``Owner<k>_Table_<j>``, so the desk is the first token as for the real data.

    Returns
    -------
    list of Path
        The annotation files, in order.
    """
    import json

    from ..io.annotations import kth_xml
    from ..io.atomic import write_text_atomic
    from ..io.clouds import write_pcd_arrays

    if n_scenes < 1 or scenes_per_owner < 1:
        raise ValueError("n_scenes and scenes_per_owner must be at least 1")
    out = Path(out)
    refuse_beyond(
        "n_scenes", f"{n_scenes} scenes", n_scenes * SCENE_FILE_BYTES, disk_at_hand(out), "disk"
    )
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for number in range(n_scenes):
        _, frame, annotation = dataset_scene(seed, number, scenes_per_owner)
        scene_id = annotation.id
        camera = frame.camera
        write_pcd_arrays(
            out / f"{scene_id}.pcd",
            frame.points,
            frame.colours,
            WIDTH,
            HEIGHT,
            (*camera.position, *matrix_quaternion(camera.rotation)),
        )
        write_text_atomic(out / f"{scene_id}.xml", kth_xml(annotation, f"{scene_id}.pcd"))
        write_text_atomic(
            out / f"{scene_id}.viewpoint.json",
            json.dumps(
                {
                    "position": camera.position.tolist(),
                    "direction": camera.rotation[:, 2].tolist(),
                    "R_world_camera": camera.rotation.tolist(),
                },
                indent=1,
            )
            + "\n",
        )
        written.append(out / f"{scene_id}.xml")
        if progress is not None:
            progress(number)
    return written
