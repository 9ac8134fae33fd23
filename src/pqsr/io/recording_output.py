"""Detections as standard ROS messages in a recording: what ``pqsr detect ... --out
results.mcap`` (or ``results.bag``) writes, for RViz and Foxglove.

Each labelled frame becomes, at its message's stamp and in its ``frame_id``:

* on ``/pqsr/detections``, a ``vision_msgs/msg/Detection3DArray``: per object a
  ``Detection3D`` with its box (centre, orientation and size, in the sensor frame the cloud
  came in), one ``ObjectHypothesisWithPose`` per class with the probability after context
  (the box's pose as the hypothesis' pose), and ``id`` the object's id in the JSON Lines row
  (``segment_3``). An object pqsr calls Unknown carries no hypothesis: vision_msgs takes an
  unlisted class as score 0, so an empty ``results`` is "none of the known classes" (its
  best known class stays in the JSON Lines row);
* on ``/pqsr/markers``, a ``visualization_msgs/msg/MarkerArray``: a DELETEALL first (the
  frame before's markers go), then per object a translucent cube coloured by class and a text
  "class p" above it (grey "Unknown" for an Unknown).

A cloud file has no stamp: its frames are stamped 1 s apart from 0, in the order labelled.
``vision_msgs`` is not in rosbags' built-in type store; its definitions are written here from
the interface the ROS 2 package documents (vision_msgs 4, Humble and later: field names, types
and order as published) and registered with the store, so that readers find them in the file.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ..core.colours import UNKNOWN_GREY, class_colour, rgb
from ..errors import DataFileError
from .bags import FLOAT32, INT32, open_writer, packed_rgb, pointcloud2, serialise

VISION_MSGS = {
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": (
        "vision_msgs/ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n"
    ),
    "vision_msgs/msg/BoundingBox3D": "geometry_msgs/Pose center\ngeometry_msgs/Vector3 size\n",
    "vision_msgs/msg/Detection3D": (
        "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n"
        "vision_msgs/BoundingBox3D bbox\nstring id\n"
    ),
    "vision_msgs/msg/Detection3DArray": (
        "std_msgs/Header header\nvision_msgs/Detection3D[] detections\n"
    ),
}
"""The vision_msgs messages a Detection3DArray is made of, as ROS 2's vision_msgs 4 defines
them (https://docs.ros.org/en/humble/p/vision_msgs/__message_definitions.html)."""

DETECTIONS_TOPIC = "/pqsr/detections"
MARKERS_TOPIC = "/pqsr/markers"
CLOUD_TOPIC = "/pqsr/cloud"
CLOUD = "sensor_msgs/msg/PointCloud2"
DETECTIONS = "vision_msgs/msg/Detection3DArray"
MARKERS = "visualization_msgs/msg/MarkerArray"

RECORDING_SUFFIXES = {".mcap": "mcap", ".bag": "ros1"}
"""What ``--out`` writes by its name: an MCAP file (what ROS 2 records by default, which
``ros2 bag play`` and Foxglove open as it is) or a ROS 1 bag. :func:`write_recording` also
writes a ROS 2 bag folder (sqlite3), kind ``"ros2"``."""


def recording_kind(out: str | Path) -> str | None:
    """``"mcap"`` or ``"ros1"`` for a recording output, by its suffix; None for JSON Lines."""
    return RECORDING_SUFFIXES.get(Path(str(out)).suffix.lower())


def typestore_for(kind: str) -> Any:
    """rosbags' type store for ``kind`` with vision_msgs registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for name, text in VISION_MSGS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def _empty(store: Any, msgtype: str) -> Any:
    """A message of ``msgtype`` with every field at its zero (nested messages too)."""
    from rosbags.interfaces import Nodetype

    def value(node: tuple[Any, Any]) -> Any:
        kind, detail = node
        if kind == Nodetype.NAME:
            return _empty(store, detail)
        if kind == Nodetype.BASE:
            base = detail[0]
            return (
                ""
                if base == "string"
                else False
                if base == "bool"
                else 0.0
                if "float" in base
                else 0
            )
        inner, length = detail
        if inner[0] == Nodetype.BASE and inner[1][0] != "string":  # numbers: a numpy array
            base = inner[1][0]
            dtype = np.dtype(
                "bool" if base == "bool" else "uint8" if base in ("byte", "char") else base
            )
            return np.zeros(length if kind == Nodetype.ARRAY else 0, dtype=dtype)
        if kind == Nodetype.ARRAY:
            return [value(inner) for _ in range(length)]
        return []  # a sequence of messages or strings

    _, fields = store.fielddefs[msgtype]
    return store.types[msgtype](**{name: value(node) for name, node in fields})


def box_in_sensor_frame(
    box: dict[str, Any], table_from_cloud: np.ndarray
) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """A JSON Lines box (centre and yaw in the table frame) as its centre (3,) and orientation
    quaternion ``(x, y, z, w)`` in the frame the cloud came in."""
    from ..core.geometry import matrix_quaternion, yaw_rotation

    T = np.asarray(table_from_cloud, dtype=float)
    rotation, translation = T[:3, :3], T[:3, 3]
    centre = rotation.T @ (np.asarray(box["centre"], dtype=float) - translation)
    w, x, y, z = matrix_quaternion(rotation.T @ yaw_rotation(float(box["yaw"])))
    return centre, (x, y, z, w)  # ROS orders a quaternion x, y, z, w


def frame_messages(store: Any, row: dict[str, Any], stamp: int) -> tuple[Any, Any]:
    """One JSON Lines row as its Detection3DArray and MarkerArray, stamped ``stamp`` (ns)."""
    header = _empty(store, "std_msgs/msg/Header")
    header.stamp.sec, header.stamp.nanosec = divmod(int(stamp), 10**9)
    header.frame_id = str(row.get("frame_id") or "")
    detections = _empty(store, DETECTIONS)
    detections.header = header
    markers = _empty(store, MARKERS)
    clear = _empty(store, "visualization_msgs/msg/Marker")
    clear.header, clear.action = header, 3  # DELETEALL
    markers.markers.append(clear)
    T = np.asarray(row["table"]["T_table_cloud"], dtype=float)
    for k, obj in enumerate(row["objects"]):
        centre, orientation = box_in_sensor_frame(obj["box"], T)
        pose = _empty(store, "geometry_msgs/msg/Pose")
        pose.position.x, pose.position.y, pose.position.z = (float(v) for v in centre)
        q = pose.orientation
        q.x, q.y, q.z, q.w = orientation
        detection = _empty(store, "vision_msgs/msg/Detection3D")
        detection.header, detection.id = header, str(obj["id"])
        detection.bbox.center = pose
        size = detection.bbox.size
        size.x, size.y, size.z = (float(v) for v in obj["box"]["extents"])
        unknown = obj["label"] == "Unknown"
        for name, p in [] if unknown else sorted(obj["distribution"].items(), key=lambda c: -c[1]):
            hypothesis = _empty(store, "vision_msgs/msg/ObjectHypothesisWithPose")
            hypothesis.hypothesis.class_id, hypothesis.hypothesis.score = str(name), float(p)
            hypothesis.pose.pose = pose
            detection.results.append(hypothesis)
        detections.detections.append(detection)
        colour = rgb(UNKNOWN_GREY) if unknown else class_colour(str(obj["label"]))
        for n, (kind, text) in enumerate(((1, ""), (9, _caption(obj, unknown)))):
            marker = _empty(store, "visualization_msgs/msg/Marker")
            marker.header, marker.ns, marker.id, marker.type = header, "pqsr", 2 * k + n, kind
            marker.pose = _empty(store, "geometry_msgs/msg/Pose")
            marker.pose.position.x, marker.pose.position.y = pose.position.x, pose.position.y
            marker.pose.position.z = pose.position.z
            if kind == 1:  # CUBE
                marker.pose.orientation = pose.orientation
                marker.scale = size
            else:  # TEXT_VIEW_FACING, above the box
                marker.pose.orientation.w = 1.0
                marker.pose.position.z += float(obj["box"]["extents"][2]) / 2 + 0.03
                marker.scale.z = 0.03
                marker.text = text
            marker.color.r, marker.color.g, marker.color.b = colour
            marker.color.a = 0.5 if kind == 1 else 1.0
            markers.markers.append(marker)
    return detections, markers


def _caption(obj: dict[str, Any], unknown: bool) -> str:
    if unknown:
        return "Unknown"
    return f"{obj['label']} {max(obj['distribution'].values()):.2f}"


def rows_of(path: Path) -> Iterator[dict[str, Any]]:
    """The labelled rows of a JSON Lines results file, in order (error rows left out)."""
    with open(path, encoding="utf-8") as lines:
        for line in lines:
            if line.strip():
                row = json.loads(line)
                if "objects" in row:
                    yield row


def write_recording(
    rows_file: str | Path, out: str | Path, kind: str, with_cloud: bool = False
) -> int:
    """Write the recording ``out`` of kind ``"mcap"``, ``"ros1"`` or ``"ros2"`` from the
    JSON Lines ``rows_file``; atomically (made beside it, renamed over it). Returns the
    frames written. ``with_cloud``: also, on ``/pqsr/cloud``, each frame's input cloud read
    again from its source, with a ``segment`` field (the row's ``point_segments``).

    Raises
    ------
    DataFileError
        Naming ``out`` when it cannot be written.
    """
    target = Path(str(out).rstrip("/"))
    store = typestore_for(kind)
    scratch = Path(
        tempfile.mkdtemp(prefix=".pqsr-", dir=target.parent if str(target.parent) else ".")
    )
    try:
        made = scratch / ("bag" if kind != "ros1" else "out.bag")
        count = _write(store, kind, made, Path(rows_file), with_cloud)
        if kind == "mcap":
            made = next(made.glob("*.mcap"))
        if target.is_dir() and kind == "ros2":
            shutil.rmtree(target)
        os.replace(made, target)
    except OSError as error:
        raise DataFileError(target, f"cannot write the recording ({error})") from None
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return count


def _write(store: Any, kind: str, path: Path, rows_file: Path, with_cloud: bool) -> int:
    writer, how = open_writer(path, kind)
    count = 0
    with writer:
        detections = writer.add_connection(DETECTIONS_TOPIC, DETECTIONS, typestore=store)
        markers = writer.add_connection(MARKERS_TOPIC, MARKERS, typestore=store)
        clouds = writer.add_connection(CLOUD_TOPIC, CLOUD, typestore=store) if with_cloud else None
        sources = _SourceClouds()
        for count, row in enumerate(rows_of(rows_file), start=1):
            stamp = _stamp(row, count)
            found, drawn = frame_messages(store, row, stamp)
            writer.write(detections, stamp, serialise(store, found, DETECTIONS, how))
            writer.write(markers, stamp, serialise(store, drawn, MARKERS, how))
            if clouds is not None and "point_segments" in row:
                message = cloud_message(store, sources.cloud(row), row, found.header)
                writer.write(clouds, stamp, serialise(store, message, CLOUD, how))
    return count


class _SourceClouds:
    """Each row's input cloud, read again from its source: a cloud file, or a bag read once
    in order (rows come in the order the bag's frames were labelled)."""

    def __init__(self) -> None:
        self.bag: tuple[tuple[str, str | None], Iterator[Any]] | None = None

    def cloud(self, row: dict[str, Any]) -> Any:
        from .bags import BagFrame, read_bag
        from .clouds import read_cloud

        source, topic, index = str(row["source"]), row.get("topic"), row.get("frame")
        if index is None:
            return read_cloud(source)
        if self.bag is None or self.bag[0] != (source, topic):
            self.bag = ((source, topic), iter(read_bag(source, topic)))
        for item in self.bag[1]:
            if isinstance(item, BagFrame) and item.index == index:
                return item.cloud
        raise DataFileError(source, f"frame {index} of {topic} is no longer in the recording")


def cloud_message(store: Any, cloud: Any, row: dict[str, Any], header: Any) -> Any:
    """A frame's cloud as ``sensor_msgs/PointCloud2``: x, y, z, rgb (packed as ROS packs it)
    and ``segment`` (int32; -1 for the table, noise and missing points), every file point in
    file order (NaN where the sensor saw nothing), organised as the input was."""
    runs = np.asarray(row["point_segments"], dtype=np.int64).reshape(-1, 2)
    segment = np.repeat(runs[:, 0], runs[:, 1]).astype(np.int32)
    points = cloud.file_points()
    if len(segment) != len(points):
        raise DataFileError(
            cloud.source, f"holds {len(points)} points where the line says {len(segment)}"
        )
    colours = np.zeros((len(points), 3), dtype=np.uint8)  # black where none was recorded
    if cloud.colours is not None:
        colours[cloud.indices] = cloud.colours
    organised = cloud.width * cloud.height == len(points)
    width, height = (cloud.width, cloud.height) if organised else (len(points), 1)
    points = np.asarray(points, dtype=np.float32)
    columns = [(n, points[:, i], FLOAT32) for i, n in enumerate("xyz")]
    columns += [("rgb", packed_rgb(colours), FLOAT32), ("segment", segment, INT32)]
    message = pointcloud2(store, header, columns, width, height)
    message.is_dense = False  # as the sensor's clouds are: a point may be missing (NaN)
    return message


def _stamp(row: dict[str, Any], number: int) -> int:
    """The row's stamp (ns), or for a cloud file 1 s a frame from 0."""
    stamp = row.get("stamp")
    return int(stamp) if isinstance(stamp, int) and stamp >= 0 else (number - 1) * 10**9
