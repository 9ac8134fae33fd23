"""Objects, viewpoints and scenes: the data model every other module works on.

Frames follow ``docs/method.md``: metres, world z up (gravity), the table top is the support plane.
An object's ``rotation`` maps vectors from the object's own frame into the world frame
(``R_world_object``); its ``extents`` ``(w, h, d)`` are the box's sizes along its own x, y and z
axes, so ``w`` and ``h`` span the reference face (the footprint) and ``d`` is the thickness.

All classes are frozen; their arrays are read-only copies, validated on construction.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import cast

import numpy as np
from numpy.typing import ArrayLike

from ..defaults import DEFAULT_GROUP
from .geometry import footprint_corners, yaw_rotation

TABLE_CLASS = "Table"
"""Class name of the support surface, which takes part in the relations like any object."""

_UP = np.array([0.0, 0.0, 1.0])


def _frozen_array(value: object, shape: tuple[int, ...], what: str) -> np.ndarray:
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError):
        problem = f"{what} must be a numeric array of shape {shape}; got {value!r}"
        raise ValueError(problem) from None
    if array.shape != shape:
        raise ValueError(f"{what} must be an array of shape {shape}; got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{what} must be finite; got {array.tolist()}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class SceneObject:
    """One object of a scene: an oriented box with an optional class label.

    Parameters
    ----------
    id : str
        Name of the object, unique within its scene (``"Monitor_1"``).
    label : str or None
        Class name (``"Monitor"``), or None when the object is unlabelled.
    centre : array_like of shape (3,)
        Centre of the box in the world frame, metres.
    rotation : array_like of shape (3, 3)
        Proper rotation ``R_world_object``.
    extents : array_like of shape (3,)
        Box sizes ``(w, h, d)`` along the object's x, y, z axes. ``w`` and ``h`` must be
        positive; ``d`` may be 0 for a planar patch such as a table top.
    indices : array_like of int, optional
        0-based indices of the object's points in its source cloud, when known.

    Examples
    --------
    >>> mug = SceneObject("Mug", "Mug", centre=[0.2, 0.3, 0.05], rotation=np.eye(3),
    ...                   extents=[0.09, 0.09, 0.1])
    >>> mug.yaw
    0.0
    """

    id: str
    label: str | None
    centre: np.ndarray
    rotation: np.ndarray
    extents: np.ndarray
    indices: np.ndarray | None = field(default=None)

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not self.id:
            raise ValueError(f"object id must be a non-empty string; got {self.id!r}")
        if self.label is not None and (not isinstance(self.label, str) or not self.label):
            raise ValueError(
                f"object {self.id!r}: label must be a non-empty string or None; got {self.label!r}"
            )
        centre = _frozen_array(self.centre, (3,), f"object {self.id!r}: centre")
        rotation = _frozen_array(self.rotation, (3, 3), f"object {self.id!r}: rotation")
        if (
            not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6)
            or np.linalg.det(rotation) < 0
        ):
            raise ValueError(f"object {self.id!r}: rotation must be a proper rotation matrix")
        extents = _frozen_array(self.extents, (3,), f"object {self.id!r}: extents")
        if np.any(extents[:2] <= 0) or extents[2] < 0:
            raise ValueError(
                f"object {self.id!r}: extents (w, h, d) must have w > 0, h > 0 and d >= 0; "
                f"got {extents.tolist()}"
            )
        object.__setattr__(self, "centre", centre)
        object.__setattr__(self, "rotation", rotation)
        object.__setattr__(self, "extents", extents)
        if self.indices is not None:
            indices = np.array(self.indices, dtype=np.int64).reshape(-1)
            if np.any(indices < 0):
                raise ValueError(f"object {self.id!r}: point indices must be >= 0")
            indices.setflags(write=False)
            object.__setattr__(self, "indices", indices)

    @classmethod
    def from_yaw(
        cls,
        id: str,
        label: str | None,
        centre: ArrayLike,
        yaw: float,
        extents: ArrayLike,
        indices: ArrayLike | None = None,
    ) -> SceneObject:
        """Build an upright object turned by ``yaw`` about the world z axis."""
        return cls(
            id,
            label,
            np.asarray(centre, dtype=float),
            yaw_rotation(yaw),
            np.asarray(extents, dtype=float),
            None if indices is None else np.asarray(indices),
        )

    @property
    def yaw(self) -> float:
        """Heading of the object's x axis about world z, radians in (-pi, pi]."""
        return float(np.arctan2(self.rotation[1, 0], self.rotation[0, 0]))

    @property
    def footprint(self) -> np.ndarray:
        """The corners of the box seen from above: ndarray of shape (4, 2), counter-clockwise."""
        return cast(
            "np.ndarray",
            footprint_corners(self.centre[None], self.rotation[None], self.extents[None])[0],
        )

    def with_label(self, label: str | None) -> SceneObject:
        """The same object with another class label."""
        return SceneObject(self.id, label, self.centre, self.rotation, self.extents, self.indices)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SceneObject):
            return NotImplemented
        same_indices = (self.indices is None and other.indices is None) or (
            self.indices is not None
            and other.indices is not None
            and np.array_equal(self.indices, other.indices)
        )
        return (
            self.id == other.id
            and self.label == other.label
            and np.array_equal(self.centre, other.centre)
            and np.array_equal(self.rotation, other.rotation)
            and np.array_equal(self.extents, other.extents)
            and same_indices
        )

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, eq=False)
class Viewpoint:
    """The sensor pose from which projective relations are judged.

    The viewer frame (``docs/method.md``) has x forward (the viewing direction projected onto the
    horizontal plane), y to the viewer's left and z up.

    Parameters
    ----------
    position : array_like of shape (3,)
        Sensor position in the world frame, metres.
    direction : array_like of shape (3,)
        Viewing direction in the world frame; it must not be vertical.

    Examples
    --------
    >>> v = Viewpoint(position=[0.0, -1.0, 1.2], direction=[0.0, 1.0, -0.5])
    >>> v.rotation.round(3).tolist()  # rows: forward, left, up
    [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    """

    position: np.ndarray
    direction: np.ndarray

    def __post_init__(self) -> None:
        position = _frozen_array(self.position, (3,), "viewpoint position")
        direction = _frozen_array(self.direction, (3,), "viewpoint direction")
        if np.hypot(direction[0], direction[1]) < 1e-9 * max(1.0, float(np.linalg.norm(direction))):
            raise ValueError(
                "viewpoint direction must have a horizontal component (a sensor looking straight "
                f"up or down has no left or right); got {direction.tolist()}"
            )
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "direction", direction)

    @cached_property
    def rotation(self) -> np.ndarray:
        """ndarray of shape (3, 3): ``R_viewer_world``; its rows are the viewer's axes."""
        forward = np.array([self.direction[0], self.direction[1], 0.0])
        forward /= np.linalg.norm(forward)
        left = np.cross(_UP, forward)
        rotation = np.stack([forward, left, _UP])
        rotation.setflags(write=False)
        return rotation

    def to_viewer(self, points_world: np.ndarray) -> np.ndarray:
        """Express world points in the viewer frame.

        Parameters
        ----------
        points_world : ndarray of shape (..., 3)

        Returns
        -------
        ndarray of shape (..., 3)
            ``c_o q`` for each point ``q``.
        """
        return cast(
            "np.ndarray", (np.asarray(points_world, dtype=float) - self.position) @ self.rotation.T
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Viewpoint):
            return NotImplemented
        return np.array_equal(self.position, other.position) and np.array_equal(
            self.direction, other.direction
        )

    __hash__ = None  # type: ignore[assignment]


def plane_patch(
    id: str, centre_xy: ArrayLike, size: ArrayLike, label: str = TABLE_CLASS
) -> SceneObject:
    """A table top: an axis-aligned plane patch (``d = 0``) at z = 0.

    Examples
    --------
    >>> plane_patch("table", [0.6, 0.4], [1.2, 0.8]).extents.tolist()
    [1.2, 0.8, 0.0]
    """
    x, y = np.asarray(centre_xy, dtype=float)[:2]
    length, width = np.asarray(size, dtype=float)[:2]
    return SceneObject(id, label, np.array([x, y, 0.0]), np.eye(3), np.array([length, width, 0.0]))


def default_viewpoint(table: SceneObject | None = None) -> Viewpoint:
    """The default viewer for table-frame data: at the user's side of the desk, looking along +y.

    KTH desks are annotated in a table frame with +x to the seated user's right and +y away
    from the user, so this viewer's left is world -x. It stands 0.6 m in front of the table's
    near edge, 1.3 m above the top, over the table's centre line, and looks along +y (tilted
    down, which does not affect the projective relations).

    Parameters
    ----------
    table : SceneObject, optional
        The table; without it the viewer stands over x = 0.

    Returns
    -------
    Viewpoint
    """
    if table is None:
        x, near_edge = 0.0, 0.0
    else:
        x = float(table.centre[0])
        near_edge = float(table.centre[1] - table.extents[1] / 2)
    return Viewpoint(np.array([x, near_edge - 0.6, 1.3]), np.array([0.0, 1.0, -0.8]))


@dataclass(frozen=True, eq=False)
class Scene:
    """A set of objects seen from one viewpoint.

    Parameters
    ----------
    id : str
        Name of the scene (for KTH data, the annotation file name without ``.xml``).
    objects : sequence of SceneObject
        The objects, ids unique. Order matters: every per-object array follows it.
    viewpoint : Viewpoint
        The sensor pose; projective relations are judged from it.
    source : str, optional
        The file the scene was read from.

    Examples
    --------
    >>> table = SceneObject("Table", "Table", [0.6, 0.4, 0.0], np.eye(3), [1.2, 0.8, 0.0])
    >>> scene = Scene("demo", [table], default_viewpoint(table))
    >>> scene.centres.shape
    (1, 3)
    """

    id: str
    objects: tuple[SceneObject, ...]
    viewpoint: Viewpoint
    source: str | None = None

    def __post_init__(self) -> None:
        objects = tuple(self.objects)
        for obj in objects:
            if not isinstance(obj, SceneObject):
                raise TypeError(
                    f"scene {self.id!r}: objects must be SceneObject instances; got {type(obj)}"
                )
        ids = [o.id for o in objects]
        if len(set(ids)) != len(ids):
            repeated = sorted({i for i in ids if ids.count(i) > 1})
            raise ValueError(f"scene {self.id!r}: object ids must be unique; repeated {repeated}")
        if not isinstance(self.viewpoint, Viewpoint):
            raise TypeError(f"scene {self.id!r}: viewpoint must be a Viewpoint")
        object.__setattr__(self, "objects", objects)

    def __len__(self) -> int:
        return len(self.objects)

    @cached_property
    def centres(self) -> np.ndarray:
        """ndarray of shape (k, 3): object centres."""
        return _stack([o.centre for o in self.objects], (0, 3))

    @cached_property
    def rotations(self) -> np.ndarray:
        """ndarray of shape (k, 3, 3): object rotations ``R_world_object``."""
        return _stack([o.rotation for o in self.objects], (0, 3, 3))

    @cached_property
    def extents(self) -> np.ndarray:
        """ndarray of shape (k, 3): box extents ``(w, h, d)``."""
        return _stack([o.extents for o in self.objects], (0, 3))

    @property
    def labels(self) -> list[str | None]:
        """Class label of each object, None where unlabelled."""
        return [o.label for o in self.objects]

    @property
    def ids(self) -> list[str]:
        """Id of each object."""
        return [o.id for o in self.objects]

    def replace(
        self,
        objects: Sequence[SceneObject] | None = None,
        viewpoint: Viewpoint | None = None,
    ) -> Scene:
        """A copy with other objects or another viewpoint."""
        return Scene(
            self.id,
            tuple(self.objects if objects is None else objects),
            self.viewpoint if viewpoint is None else viewpoint,
            self.source,
        )


def scene_group(scene: Scene | str, pattern: str = DEFAULT_GROUP) -> str:
    r"""The group (desk) of a scene: the first capture group of ``pattern`` in its id.

    The one rule for a scene's desk, used by every split and front end. A pattern without a
    group gives the whole match; an id the pattern does not match is a group of its own.

    Parameters
    ----------
    scene : Scene or str
        A scene or its id.
    pattern : str
        A regular expression (``re.search``).

    Raises
    ------
    ValueError
        If ``pattern`` is not a valid regular expression.

    Examples
    --------
    >>> scene_group("David_Table_131028_Aft_seg"), scene_group("desk7", r"desk(\d+)")
    ('David', '7')
    >>> scene_group("lab", r"^([^_]+)_")
    'lab'
    """
    scene_id = scene if isinstance(scene, str) else scene.id
    try:
        match = re.search(pattern, scene_id)
    except re.error as error:
        raise ValueError(
            f"the group pattern {pattern!r} is not a regular expression ({error})"
        ) from None
    if match is None:
        return scene_id
    return match.group(1) if match.groups() else match.group(0)


def table_height(scene: Scene) -> float:
    """Height of the scene's table top: the top face of its first ``Table`` object, else 0."""
    for obj in scene.objects:
        if obj.label == TABLE_CLASS:
            return float(obj.centre[2] + obj.extents[2] / 2.0)
    return 0.0


def _stack(arrays: list[np.ndarray], empty_shape: tuple[int, ...]) -> np.ndarray:
    stacked = np.stack(arrays) if arrays else np.zeros(empty_shape)
    stacked.setflags(write=False)
    return stacked
