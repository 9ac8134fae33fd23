"""Labelled scenes from KTH annotations: the JSON bundle, annotation XML files, or folders.

Conventions (``shared/data/README.md``): the KTH frame is table-aligned, origin at a table
corner, z = 0 on the top, +x to the seated user's right, +y away from the user. An object's
pose ``(x, y, z)`` is the *minimum corner* of its box, which spans ``[0, length] x [0, width] x
[0, height]`` in the object frame, rotated by ``(roll, pitch, yaw)`` about that corner; pqsr
stores the box centre, the rotation and the extents ``(length, width, height)``.
"""

from __future__ import annotations

import math
import re
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..core.classes import class_of
from ..core.params import is_number
from ..core.scene import TABLE_CLASS, Scene, SceneObject, Viewpoint, default_viewpoint, plane_patch
from ..errors import DataFileError, PqsrWarning
from .files import read_bytes, read_json

MAX_DIMENSION = 10.0
"""Box extents above this (metres) are annotation faults (the KTH tool wrote some near 1e35)."""
MAX_COORDINATE = 1000.0
"""Pose coordinates beyond this (metres) are annotation faults."""
TABLE_ID = "Table"
_POSE_KEYS = ("x", "y", "z", "roll", "pitch", "yaw")
_DIMENSION_KEYS = ("length", "width", "height")


class AnnotationWarning(PqsrWarning):
    """A row of an annotation file was dropped because its values cannot be real."""


def rpy_rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``Rz(yaw) @ Ry(pitch) @ Rx(roll)``: ndarray of shape (3, 3), ``R_world_object``."""
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def kth_object(
    name: str,
    pose: Mapping[str, float],
    dimensions: Mapping[str, float],
    class_map: Mapping[str, str] | None = None,
    indices: Iterable[int] | None = None,
) -> SceneObject:
    """Convert one KTH annotation row (minimum corner, RPY, sizes) to a :class:`SceneObject`.

    Examples
    --------
    >>> obj = kth_object("Mug_1", dict(x=1, y=2, z=0, roll=0, pitch=0, yaw=0),
    ...                  dict(length=0.1, width=0.2, height=0.3))
    >>> obj.label, obj.centre.tolist()
    ('Mug', [1.05, 2.1, 0.15])
    """
    rotation = rpy_rotation(pose["roll"], pose["pitch"], pose["yaw"])
    size = np.array([dimensions[k] for k in _DIMENSION_KEYS], dtype=float)
    corner = np.array([pose["x"], pose["y"], pose["z"]], dtype=float)
    centre = corner + rotation @ (size / 2.0)
    points = None if indices is None else np.fromiter(indices, dtype=np.int64)
    return SceneObject(name, class_of(name, class_map), centre, rotation, size, points)


def _row_problem(pose: Mapping[str, float], dimensions: Mapping[str, float]) -> str | None:
    values = [*pose.values(), *dimensions.values()]
    if not all(math.isfinite(v) for v in values):
        return "non-finite values"
    size = [dimensions[k] for k in _DIMENSION_KEYS]
    if min(size) <= 0 or max(size) > MAX_DIMENSION:
        shown = [float(f"{v:.4g}") for v in size]
        return f"absurd dimensions {shown} (each must be in (0, {MAX_DIMENSION}] m)"
    if max(abs(pose[k]) for k in ("x", "y", "z")) > MAX_COORDINATE:
        return "absurd position"
    return None


def table_from_dimensions(length: float, width: float) -> SceneObject:
    """The table top as a plane patch spanning ``[0, length] x [0, width]`` at z = 0."""
    return plane_patch(TABLE_ID, [length / 2.0, width / 2.0], [length, width])


def estimate_table(objects: Sequence[SceneObject]) -> SceneObject | None:
    """Estimate the table top when a file does not give its size.

    The KTH frame's origin is a table corner and the table lies in the quadrant x >= 0, y >= 0,
    so the estimate is the smallest axis-aligned rectangle at z = 0 that holds the origin and
    every object's footprint (the four bottom corners of each box, rotated). It can only be
    too small, never too large: a desk whose far part is empty is cut short.

    Returns
    -------
    SceneObject or None
        None when there are no objects to estimate from.
    """
    if not objects:
        return None
    points = np.concatenate([np.zeros((1, 2)), *(obj.footprint for obj in objects)])
    low, high = points.min(axis=0), points.max(axis=0)
    size = np.maximum(high - low, 1e-3)
    centre = (low + high) / 2.0
    return plane_patch(TABLE_ID, centre, size)


def _build_scene(
    scene_id: str,
    objects: list[SceneObject],
    table: SceneObject | None,
    source: Path,
    viewpoint: Viewpoint | None,
) -> Scene:
    ids = {o.id for o in objects}
    if table is not None:
        if TABLE_ID in ids:
            table = SceneObject(
                f"{TABLE_ID}_surface", TABLE_CLASS, table.centre, table.rotation, table.extents
            )
        objects = [table, *objects]
    view = default_viewpoint(table) if viewpoint is None else viewpoint
    return Scene(scene_id, tuple(objects), view, str(source))


def _unique_id(name: str, taken: dict[str, int]) -> str:
    """``name``, or ``name#2``, ``name#3``... when taken; ``taken`` counts the tries of each
    name, so that many objects of one name cost linear, not quadratic, time."""
    if name not in taken:
        taken[name] = 1
        return name
    n = taken[name]
    while True:
        n += 1
        candidate = f"{name}#{n}"
        if candidate not in taken:
            taken[name] = n
            taken[candidate] = 1
            return candidate


def _numbers(
    values: Mapping[str, object], keys: Sequence[str], where: str, path: Path
) -> dict[str, Any]:
    out = {}
    for key in keys:
        if key not in values:
            raise DataFileError(path, f"{where}: missing '{key}'")
        value = values[key]
        text = value.strip() if isinstance(value, str) else None
        # A JSON number, or decimal text; not a boolean, not Python's "1_000" or "0x10".
        if is_number(value) or (text is not None and _DECIMAL.fullmatch(text)):
            out[key] = float(value)  # type: ignore[arg-type]
        else:
            raise DataFileError(path, f"{where}: '{key}' is not a number ({value!r})")
    return out


_DECIMAL = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?|[+-]?(nan|inf|infinity)", re.I)
"""A decimal number as annotation text writes one (non-finite ones are then dropped)."""


def _convert_rows(
    rows: Iterable[tuple[str, dict[str, Any], dict[str, Any], np.ndarray | None]],
    scene_id: str,
    class_map: Mapping[str, str] | None,
) -> list[SceneObject]:
    objects: list[SceneObject] = []
    taken: dict[str, int] = {}
    for name, pose, dimensions, indices in rows:
        problem = _row_problem(pose, dimensions)
        if problem is not None:
            warnings.warn(
                f"scene {scene_id}: dropped object {name!r}: {problem}",
                AnnotationWarning,
                stacklevel=4,
            )
            continue
        obj = kth_object(name, pose, dimensions, class_map, indices)
        unique = _unique_id(name, taken)
        if unique != name:
            obj = SceneObject(unique, obj.label, obj.centre, obj.rotation, obj.extents, indices)
        objects.append(obj)
    return objects


_PQSR_FORMAT = re.compile(rb'"format"\s*:\s*"pqsr-')
"""How every file pqsr writes for itself begins, indented or compact."""


def _pqsr_file(path: Path) -> bool:
    """A JSON file pqsr wrote for itself (a model, knowledge, a manifest): not scenes."""
    if path.suffix.lower() != ".json":
        return False
    try:
        with open(path, "rb") as stream:
            head = stream.read(200)
    except OSError:
        return False
    return head.lstrip().startswith(b"{") and _PQSR_FORMAT.search(head) is not None


def load_kth_json(
    path: str | Path,
    class_map: Mapping[str, str] | None = None,
    viewpoint: Viewpoint | None = None,
) -> list[Scene]:
    """Read the KTH JSON bundle: a list of ``{"file", "objects": [{name, x..yaw, length..}]}``.

    The bundle has no table sizes; each scene's table is estimated with
    :func:`estimate_table`.
    """
    path = Path(path)
    data = read_json(path)
    if not isinstance(data, list):
        raise DataFileError(path, "expected a JSON list of scenes ({'file', 'objects'} each)")
    scenes = []
    for number, entry in enumerate(data):
        where = f"scene {number}"
        if not isinstance(entry, dict) or not isinstance(entry.get("objects"), list):
            raise DataFileError(path, f"{where}: expected an object with an 'objects' list")
        scene_id = Path(str(entry.get("file", f"scene_{number}"))).stem
        rows = []
        for row_number, row in enumerate(entry["objects"]):
            if not isinstance(row, dict) or not isinstance(row.get("name"), str):
                raise DataFileError(path, f"scene {scene_id}, object {row_number}: no 'name'")
            where = f"scene {scene_id}, object {row['name']!r}"
            rows.append(
                (
                    row["name"],
                    _numbers(row, _POSE_KEYS, where, path),
                    _numbers(row, _DIMENSION_KEYS, where, path),
                    None,
                )
            )
        objects = _convert_rows(rows, scene_id, class_map)
        scenes.append(_build_scene(scene_id, objects, estimate_table(objects), path, viewpoint))
    return scenes


def _child_text(element: ET.Element, tag: str, where: str, path: Path) -> str:
    child = element.find(tag)
    if child is None or child.text is None or not child.text.strip():
        raise DataFileError(path, f"{where}: missing <{tag}>")
    return child.text.strip()


def _xml_numbers(
    element: ET.Element | None, keys: Sequence[str], where: str, path: Path
) -> dict[str, Any]:
    if element is None:
        raise DataFileError(path, f"{where}: missing element")
    return _numbers({k: _child_text(element, k, where, path) for k in keys}, keys, where, path)


def load_kth_xml(
    path: str | Path,
    class_map: Mapping[str, str] | None = None,
    viewpoint: Viewpoint | None = None,
) -> Scene:
    """Read one KTH annotation XML file (``<scenario>``) as a scene.

    The table comes from ``<scenario><dimensions>`` (length along x, width along y, from the
    origin corner); without it, from :func:`estimate_table`. Objects keep their ``<indices>``.
    """
    path = Path(path)
    raw = read_bytes(path)
    try:
        # One feed of the whole (bounded) file: expat fed in chunks, as ``ET.parse`` does,
        # rescans a token that spans chunks from its start, quadratic in the token's length
        # (a 64 MB attribute took 25 s that way, 0.3 s this way).
        parser = ET.XMLParser()
        parser.feed(raw)
        root = parser.close()
    except ET.ParseError as error:
        raise DataFileError(path, f"not well-formed XML ({error})") from None
    except (LookupError, ValueError) as error:  # an encoding Python does not know
        raise DataFileError(path, f"cannot decode the XML ({error})") from None
    if root.tag != "scenario":
        raise DataFileError(path, f"expected a KTH <scenario> document; got <{root.tag}>")
    scene_id = path.stem
    container = root.find("allObjects")
    rows = []
    for number, element in enumerate([] if container is None else container.findall("object")):
        name_element = element.find("name")
        name = (name_element.text or "").strip() if name_element is not None else ""
        if not name:
            raise DataFileError(path, f"object {number}: missing <name>")
        where = f"object {name!r}"
        pose = _xml_numbers(element.find("pose"), _POSE_KEYS, f"{where} <pose>", path)
        dims = _xml_numbers(
            element.find("dimensions"), _DIMENSION_KEYS, f"{where} <dimensions>", path
        )
        indices = None
        index_element = element.find("indices")
        if index_element is not None and index_element.text and index_element.text.strip():
            try:
                indices = np.array(index_element.text.split(), dtype=np.int64)
            except (ValueError, OverflowError):
                raise DataFileError(
                    path, f"{where}: <indices> must be whole numbers below 2^63"
                ) from None
            if np.any(indices < 0):
                raise DataFileError(path, f"{where}: <indices> must not be negative")
        rows.append((name, pose, dims, indices))
    objects = _convert_rows(rows, scene_id, class_map)
    table = None
    dims_element = root.find("dimensions")
    if dims_element is not None:
        size = _xml_numbers(dims_element, ("length", "width"), "table <dimensions>", path)
        if not all(math.isfinite(v) and 0 < v <= MAX_DIMENSION for v in size.values()):
            raise DataFileError(path, f"table <dimensions> must be in (0, {MAX_DIMENSION}] m")
        table = table_from_dimensions(size["length"], size["width"])
    else:
        table = estimate_table(objects)
    return _build_scene(scene_id, objects, table, path, viewpoint)


def load_scenes(
    path: str | Path | Sequence[str | Path],
    class_map: Mapping[str, str] | None = None,
    viewpoint: Viewpoint | None = None,
) -> list[Scene]:
    """Read labelled scenes from a KTH JSON bundle, a KTH annotation XML file, or a folder.

    Parameters
    ----------
    path : path or sequence of paths
        A ``.json`` bundle, an ``.xml`` annotation, a folder (every ``.json`` and ``.xml``
        below it, in sorted order), or a list of any of these.
    class_map : mapping of str to str, optional
        Class merges on top of :data:`pqsr.core.classes.DEFAULT_CLASS_MAP` (see
        :func:`pqsr.core.classes.class_of`).
    viewpoint : Viewpoint, optional
        Viewer for every scene; by default :func:`pqsr.core.scene.default_viewpoint` of each
        scene's table (the user's side of the desk, looking along +y).

    Returns
    -------
    list of Scene
        Each with its table as an object of class ``Table`` first, then the annotated objects.

    Raises
    ------
    DataFileError
        For a missing, unreadable or malformed file (the message names it). Rows with
        non-finite or absurd values are dropped with an :class:`AnnotationWarning`.
    """
    if isinstance(path, str | Path):
        paths: list[Path] = [Path(path)]
    else:
        paths = [Path(p) for p in path]
    scenes: list[Scene] = []
    for item in paths:
        if item.is_dir():
            files = sorted(
                p for p in item.rglob("*") if p.suffix.lower() in (".json", ".xml") and p.is_file()
            )
            views = {
                p.name[: -len(VIEWPOINT_SUFFIX)]: p
                for p in files
                if p.name.endswith(VIEWPOINT_SUFFIX)
            }
            files = [
                p for p in files if not p.name.endswith(VIEWPOINT_SUFFIX) and not _pqsr_file(p)
            ]
            if not files:
                raise DataFileError(item, "folder holds no .json or .xml annotation files")
            found = load_scenes(files, class_map, viewpoint)
            if viewpoint is None:  # a scene's own viewpoint file (pqsr generate writes them)
                found = [
                    s.replace(viewpoint=read_viewpoint(views[s.id])) if s.id in views else s
                    for s in found
                ]
            scenes.extend(found)
        elif item.name.endswith(VIEWPOINT_SUFFIX):
            raise DataFileError(
                item, "is a viewpoint file, not scenes (give its folder, or the scene's XML)"
            )
        elif item.suffix.lower() == ".xml":
            scenes.append(load_kth_xml(item, class_map, viewpoint))
        elif item.suffix.lower() == ".json":
            scenes.extend(load_kth_json(item, class_map, viewpoint))
        elif not item.exists():
            raise DataFileError(item, "no such file or folder")
        else:
            raise DataFileError(
                item, "unknown annotation format (expected .json, .xml or a folder)"
            )
    return scenes


VIEWPOINT_SUFFIX = ".viewpoint.json"
"""A scene's sensor pose beside its annotation (``<scene id>.viewpoint.json``)."""


def read_viewpoint(path: str | Path) -> Viewpoint:
    """Read a viewpoint file: ``{"position": [x, y, z], "direction": [x, y, z], ...}``.

    Raises
    ------
    DataFileError
        Naming the file, if it is not such a mapping or its vectors are invalid.
    """
    data = read_json(path)
    if not isinstance(data, dict) or not {"position", "direction"} <= set(data):
        raise DataFileError(path, 'expected {"position": [x, y, z], "direction": [x, y, z]}')
    try:
        return Viewpoint(
            np.array(data["position"], dtype=float), np.array(data["direction"], dtype=float)
        )
    except (TypeError, ValueError) as error:
        raise DataFileError(path, str(error)) from None


def kth_xml(scene: Scene, annotated_from: str, colours: Sequence[str] | None = None) -> str:
    """A scene as a KTH annotation XML document (the format :func:`load_kth_xml` reads).

    The scene's first ``Table`` object gives ``<dimensions>`` (its extents; the table is
    assumed to span ``[0, length] x [0, width]``); every other object is written with its box's
    minimum corner as ``<pose>``, its extents as ``<dimensions>`` and its point indices.
    """
    tables = [o for o in scene.objects if o.label == TABLE_CLASS and o.extents[2] == 0]
    lines = [
        '<?xml version="1.0" encoding="utf-8"?>',
        "<scenario>",
        "   <type>Table</type>",
        f"   <annotatedFrom>{_escape(annotated_from)}</annotatedFrom>",
    ]
    if tables:
        length, width = tables[0].extents[:2]
        lines += [
            "   <dimensions>",
            f"      <length>{length:.7g}</length>",
            f"      <width>{width:.7g}</width>",
            "   </dimensions>",
        ]
    objects = [o for o in scene.objects if not (tables and o is tables[0])]
    lines += ["   <allObjects>", f"      <numberOfObjects>{len(objects)}</numberOfObjects>"]
    for number, obj in enumerate(objects):
        corner = obj.centre - obj.rotation @ (obj.extents / 2)
        roll = float(np.arctan2(obj.rotation[2, 1], obj.rotation[2, 2]))
        pitch = float(-np.arcsin(np.clip(obj.rotation[2, 0], -1, 1)))
        colour = colours[number % len(colours)] if colours else "red"
        lines += [
            "      <object>",
            f"         <name>{_escape(obj.id)}</name>",
            f"         <color>{colour}</color>",
            "         <pose>",
            *[
                f"            <{k}>{v:.9g}</{k}>"
                for k, v in zip(_POSE_KEYS, (*corner, roll, pitch, obj.yaw), strict=True)
            ],
            "         </pose>",
            "         <dimensions>",
            *[
                f"            <{k}>{v:.9g}</{k}>"
                for k, v in zip(_DIMENSION_KEYS, obj.extents, strict=True)
            ],
            "         </dimensions>",
            "         <indices>"
            + ("" if obj.indices is None else " ".join(map(str, obj.indices.tolist())))
            + "</indices>",
            "      </object>",
        ]
    lines += ["   </allObjects>", "</scenario>", ""]
    return "\n".join(lines)


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def choose_scene(scenes: Sequence[Scene], path: str | Path, scene_id: str | None) -> Scene:
    """The one scene of a file, or the one named ``scene_id`` among those it holds.

    Raises
    ------
    DataFileError
        Naming ``path``, if it holds no scene, several without a ``scene_id``, or not that one.
    """
    if not scenes:
        raise DataFileError(path, "holds no scene")
    if scene_id is None:
        if len(scenes) != 1:
            raise DataFileError(
                path,
                f"holds {len(scenes)} scenes; choose one with --scene-id (e.g. {scenes[0].id})",
            )
        return scenes[0]
    for scene in scenes:
        if scene.id == scene_id:
            return scene
    raise DataFileError(path, f"no scene {scene_id!r}")


def load_class_map(path: str | Path) -> dict[str, str]:
    """Read a class map: a JSON object from annotated class name to merged class name.

    Raises
    ------
    DataFileError
        If the file is missing, not JSON, or not a mapping of strings to strings.
    """
    path = Path(path)
    data = read_json(path)
    if not isinstance(data, dict) or not all(
        isinstance(k, str) and isinstance(v, str) and v for k, v in data.items()
    ):
        raise DataFileError(
            path,
            'class map must be a JSON object of names to class names, e.g. {"Mobile": "Phone"}',
        )
    return data
