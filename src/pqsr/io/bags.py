"""Point clouds from robot recordings: ROS 1 ``.bag`` and ROS 2 bags (a folder with
``metadata.yaml``, or one ``.db3`` or ``.mcap`` file), read with the ``rosbags`` package (no
ROS installation needed).

Each ``sensor_msgs/PointCloud2`` message becomes a :class:`~pqsr.io.clouds.PointCloud`
exactly as a PCD file would: x, y, z (and rgb or rgba, packed as PCL packs them) decoded
with the message's own offsets, point and row steps and byte order; an organised message
keeps its ``width x height`` and its points' positions in the message (``indices``), NaN
points dropped as :func:`~pqsr.io.clouds.read_cloud` drops them. The frame's header stamp and
``frame_id`` travel with it (:class:`BagFrame`).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from ..errors import DataFileError
from .clouds import MAX_CLOUD_BYTES, PointCloud

POINTCLOUD2 = ("sensor_msgs/msg/PointCloud2", "sensor_msgs/PointCloud2")
BAG_SUFFIXES = (".bag", ".db3", ".mcap")
LATEST_NS = 2**62
"""The farthest ``start``/``end`` reach past a bag's start (ns; about 146 years)."""

# sensor_msgs/PointField datatypes: numpy kind and size.
_DATATYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def is_bag(path: str | Path) -> bool:
    """A ROS 1 bag, a ROS 2 storage file, or a ROS 2 bag folder (with ``metadata.yaml``)."""
    path = Path(path)
    if path.is_dir():
        return (path / "metadata.yaml").is_file()
    return path.suffix.lower() in BAG_SUFFIXES


@dataclass(frozen=True, eq=False)
class BagFrame:
    """One PointCloud2 message of a recording.

    Attributes
    ----------
    source : str
        The bag.
    topic : str
    index : int
        Position of the message on its topic, 0-based (before ``every`` and the time window).
    stamp : int
        The message header's stamp, nanoseconds.
    frame_id : str
    cloud : PointCloud
    """

    source: str
    topic: str
    index: int
    stamp: int
    frame_id: str
    cloud: PointCloud


class FrameError(DataFileError):
    """A message of a bag that could not be made a cloud; ``index`` is its position on the
    topic (as :attr:`BagFrame.index`)."""

    def __init__(self, path: str | Path, problem: str, index: int) -> None:
        super().__init__(path, problem)
        self.index = index


def decode_pointcloud2(message: object, source: str = "<message>") -> PointCloud:
    """A ``sensor_msgs/PointCloud2`` message (as ``rosbags`` deserialises it) as a cloud.

    Raises
    ------
    DataFileError
        Naming ``source``: no x, y or z field, fields outside the point, a data block shorter
        than ``row_step * height``, or more points than :data:`MAX_CLOUD_BYTES` allows.
    """
    width, height = int(message.width), int(message.height)  # type: ignore[attr-defined]
    point_step = int(message.point_step)  # type: ignore[attr-defined]
    row_step = int(message.row_step)  # type: ignore[attr-defined]
    big = bool(message.is_bigendian)  # type: ignore[attr-defined]
    data = np.asarray(message.data, dtype=np.uint8)  # type: ignore[attr-defined]
    fields = {f.name: f for f in message.fields}  # type: ignore[attr-defined]
    missing = [n for n in ("x", "y", "z") if n not in fields]
    if missing:
        raise DataFileError(
            source, f"PointCloud2 has no {', '.join(missing)} field (has {sorted(fields)})"
        )
    if width < 0 or height < 0 or point_step <= 0 or row_step < width * point_step:
        raise DataFileError(
            source,
            f"PointCloud2 sizes do not fit: width {width}, height "
            f"{height}, point_step {point_step}, row_step {row_step}",
        )
    if row_step * height > MAX_CLOUD_BYTES:
        raise DataFileError(
            source,
            f"PointCloud2 of {row_step * height:,} bytes is more than "
            f"the {MAX_CLOUD_BYTES:,} allowed (PQSR_MAX_CLOUD_BYTES)",
        )
    if data.size < row_step * height:
        raise DataFileError(
            source,
            f"PointCloud2 data holds {data.size:,} bytes; its sizes need {row_step * height:,}",
        )
    names = [n for n in ("x", "y", "z", "rgb", "rgba") if n in fields]
    formats, offsets = [], []
    for name in names:
        field = fields[name]
        kind = _DATATYPES.get(int(field.datatype))
        if kind is None or int(field.offset) + int(kind[1]) > point_step:
            raise DataFileError(
                source,
                f"PointCloud2 field {name!r} has datatype "
                f"{field.datatype} at offset {field.offset}, outside "
                f"a point of {point_step} bytes",
            )
        formats.append((">" if big else "<") + kind)
        offsets.append(int(field.offset))
    dtype = np.dtype(
        {"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step}
    )
    rows = np.lib.stride_tricks.as_strided(
        data[: row_step * height].view(np.uint8),
        shape=(height, width * point_step),
        strides=(row_step, 1),
    )
    points = np.ascontiguousarray(rows).view(dtype).reshape(-1)
    with np.errstate(invalid="ignore"):
        xyz = np.column_stack([points[n].astype(float) for n in ("x", "y", "z")])
    colours = None
    packed = "rgb" if "rgb" in names else "rgba" if "rgba" in names else None
    if packed is not None:
        bits = points[packed].astype(points[packed].dtype.newbyteorder("="))
        bits = bits.view(np.uint32) if bits.dtype.itemsize == 4 else bits.astype(np.uint32)
        colours = np.column_stack([(bits >> 16) & 255, (bits >> 8) & 255, bits & 255])
    dense = bool(getattr(message, "is_dense", False))
    finite = np.all(np.isfinite(xyz), axis=1)
    if dense and finite.all():  # a dense cloud promises no invalid point: nothing to drop
        keep = np.arange(len(xyz))
    else:
        keep = np.flatnonzero(finite)
    return PointCloud(
        xyz[keep],
        None if colours is None else colours[keep].astype(np.uint8),
        keep,
        len(xyz),
        width,
        height,
        source,
    )


def read_bag(
    path: str | Path,
    topic: str | None = None,
    every: int = 1,
    start: float | None = None,
    end: float | None = None,
) -> Iterator[BagFrame | DataFileError]:
    """The PointCloud2 frames of a recording, one at a time.

    Parameters
    ----------
    path : str or Path
        A ``.bag`` (ROS 1), ``.db3`` or ``.mcap`` file, or a ROS 2 bag folder.
    topic : str, optional
        The PointCloud2 topic; by default the only one (an error lists them when there are
        several).
    every : int, default 1
        Keep every N-th message of the topic.
    start, end : float, optional
        Keep the messages recorded from ``start`` up to ``end`` seconds after the first
        message of the bag.

    Yields
    ------
    BagFrame, or DataFileError
        A frame, or the error of a message that could not be decoded (a :class:`FrameError`
        naming the bag, the topic and the message), or of a chunk that could not be read (the
        last item), so that a caller can count it and go on.

    Raises
    ------
    DataFileError
        When the bag cannot be opened or has no such topic.
    """
    try:
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise DataFileError(
            path, "reading ROS bags needs rosbags: pip install 'pqsr[ros]'"
        ) from None

    from .bag_compression import bound_decompression

    bound_decompression()
    path = Path(path)
    if every < 1:
        raise ValueError(f"every must be at least 1; got {every}")
    for name, seconds in (("start", start), ("end", end)):
        if seconds is not None and not (math.isfinite(seconds) and seconds >= 0):
            raise ValueError(f"{name} must be a finite number of seconds >= 0; got {seconds}")
    if not path.exists():
        raise DataFileError(path, "no such bag")
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except (AnyReaderError, OSError, ValueError, KeyError, AssertionError) as error:
        raise DataFileError(path, f"not a readable ROS bag ({_one_line(error)})") from None
    try:
        clouds = sorted({c.topic for c in reader.connections if c.msgtype in POINTCLOUD2})
        if topic is None:
            if len(clouds) != 1:
                found = ", ".join(clouds) if clouds else "none"
                raise DataFileError(path, f"give --topic: PointCloud2 topics in the bag: {found}")
            topic = clouds[0]
        if topic not in clouds:
            kinds = {c.topic: c.msgtype for c in reader.connections}
            what = f"is a {kinds[topic]} topic" if topic in kinds else "is not in the bag"
            raise DataFileError(
                path, f"topic {topic} {what}; PointCloud2 topics: {', '.join(clouds) or 'none'}"
            )
        connections = [c for c in reader.connections if c.topic == topic]
        first = reader.start_time
        # Nanoseconds past the start, capped within int64 (a century is 3.2e18 ns).
        low = None if start is None else first + int(min(start * 1e9, LATEST_NS))
        high = None if end is None else first + int(min(end * 1e9, LATEST_NS)) + 1
        index = -1
        # Every message of the topic is counted (not decoded) from the start, so that a frame's
        # index does not depend on the window asked for (it keys --resume).
        messages = reader.messages(connections=connections, stop=high)
        while True:
            try:
                connection, time_ns, raw = next(messages)
            except StopIteration:
                break
            except Exception as error:  # a damaged chunk ends what can be read of the bag
                yield DataFileError(
                    path, f"{topic}: cannot read on after message {index} ({_one_line(error)})"
                )
                break
            index += 1
            if index % every or (low is not None and time_ns < low):
                continue
            where = f"{path}[{topic} #{index}]"
            try:
                message = reader.deserialize(raw, connection.msgtype)
                cloud = decode_pointcloud2(message, where)
                header = message.header  # type: ignore[attr-defined]
                stamp = int(header.stamp.sec) * 10**9 + int(header.stamp.nanosec)
            except DataFileError as error:
                yield FrameError(where, error.problem, index)
                continue
            except Exception as error:  # a message that does not deserialise
                problem = f"not a PointCloud2 message ({_one_line(error)})"
                yield FrameError(where, problem, index)
                continue
            yield BagFrame(str(path), topic, index, stamp, str(header.frame_id), cloud)
    finally:
        reader.close()


def _one_line(error: BaseException) -> str:
    text = " ".join(str(error).split()) or type(error).__name__
    return text if len(text) <= 160 else text[:157] + "..."


FLOAT32, INT32 = 7, 5
"""``sensor_msgs/PointField`` datatype codes pqsr writes (rgb is declared FLOAT32, as ROS's
drivers do, holding the packed word's bits)."""


def open_writer(path: Path, kind: str, compression: str | None = None) -> tuple[Any, str]:
    """A new rosbags writer of ``kind`` ``"ros1"`` (a ``.bag`` file), ``"ros2"`` (a bag folder,
    SQLite 3) or ``"mcap"`` (a bag folder, MCAP), and how its messages are serialised
    (``"ros1"`` or ``"cdr"``). ``compression``: ROS 1 ``"bz2"`` or ``"lz4"`` chunks; ROS 2 zstd
    by ``"message"``, ``"file"`` or (MCAP) ``"storage"``."""
    if kind == "ros1":
        from rosbags.rosbag1 import Writer as Writer1

        writer: Any = Writer1(path)
        if compression is not None:
            writer.set_compression(Writer1.CompressionFormat[compression.upper()])
        return writer, "ros1"
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
    writer = Writer2(path, version=9, storage_plugin=plugin)
    if compression is not None:
        writer.set_compression(CompressionMode[compression.upper()], CompressionFormat.ZSTD)
    return writer, "cdr"


def serialise(store: Any, message: Any, msgtype: str, how: str) -> bytes:
    """A message's bytes, ROS 1 or CDR (ROS 2) as :func:`open_writer` says."""
    if how == "ros1":
        return cast(bytes, store.serialize_ros1(message, msgtype))
    return cast(bytes, store.serialize_cdr(message, msgtype))


def pointcloud2(
    store: Any,
    header: Any,
    columns: list[tuple[str, np.ndarray, int]],
    width: int,
    height: int,
    big_endian: bool = False,
) -> Any:
    """A ``sensor_msgs/PointCloud2`` of named columns ``(name, values (n,) of 4-byte numbers,
    PointField datatype)``, in this order, ``height`` rows of ``width`` points; dense when
    every x, y, z is finite."""
    order = ">" if big_endian else "<"
    layout = np.dtype([(name, order + values.dtype.str[1:]) for name, values, _ in columns])
    record = np.zeros(len(columns[0][1]), dtype=layout)
    fields = []
    PointField = store.types["sensor_msgs/msg/PointField"]
    for k, (name, values, datatype) in enumerate(columns):  # 4 bytes a column
        record[name] = values
        fields.append(PointField(name=name, offset=4 * k, datatype=datatype, count=1))
    xyz = [values for name, values, _ in columns if name in ("x", "y", "z")]
    return store.types["sensor_msgs/msg/PointCloud2"](
        header=header,
        height=height,
        width=width,
        fields=fields,
        is_bigendian=big_endian,
        point_step=layout.itemsize,
        row_step=layout.itemsize * width,
        data=np.frombuffer(record.tobytes(), dtype=np.uint8),
        is_dense=bool(all(np.all(np.isfinite(v)) for v in xyz)),
    )


def packed_rgb(colours: np.ndarray) -> np.ndarray:
    """RGB (n, 3) as ROS packs it in one 32-bit word: ``r << 16 | g << 8 | b``, (n,) u4."""
    c = np.asarray(colours).astype(np.uint32)
    return ((c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]).astype(np.uint32)


def write_bag(
    path: str | Path,
    frames: Iterator[tuple[np.ndarray, np.ndarray | None, int, int]] | list[Any],
    topic: str = "/camera/depth/points",
    frame_id: str = "camera_depth_optical_frame",
    ros: int = 2,
    big_endian: bool = False,
    compression: str | None = None,
) -> None:
    """Write clouds as ``sensor_msgs/PointCloud2`` messages into a new bag (for tests, and to
    turn PCD files into a recording).

    Parameters
    ----------
    path : str or Path
        A ``.bag`` file (``ros=1``), or a ROS 2 bag folder (``ros=2``; SQLite 3 storage,
        or MCAP when the name ends in ``.mcap``); it must not exist.
    frames : iterable of (points, colours, width, height)
        ``points`` of shape (width * height, 3), NaN kept; ``colours`` (n, 3) uint8 or None.
    topic, frame_id : str
    ros : {1, 2}
    big_endian : bool, default False
        Write the point data big-endian (``is_bigendian``), as some sensors do.
    compression : str, optional
        ROS 1: ``"bz2"`` or ``"lz4"`` chunks; ROS 2: zstd by ``"message"``, by ``"file"``, or
        (MCAP) by ``"storage"`` chunk.
    """
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    store = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
    msgtype = "sensor_msgs/msg/PointCloud2"
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    kind = "ros1" if ros == 1 else "mcap" if path.suffix == ".mcap" else "ros2"
    writer, how = open_writer(path, kind, compression)
    with writer:
        connection = writer.add_connection(topic, msgtype, typestore=store)
        for number, (points, colours, width, height) in enumerate(frames):
            points = np.asarray(points, dtype=np.float32)
            columns = [(n, points[:, i], FLOAT32) for i, n in enumerate("xyz")]
            if colours is not None:
                columns.append(("rgb", packed_rgb(colours), FLOAT32))
            stamp: Any = Time(sec=1_700_000_000 + number // 10, nanosec=(number % 10) * 100_000_000)
            header = (
                Header(seq=number, stamp=stamp, frame_id=frame_id)
                if ros == 1
                else Header(stamp=stamp, frame_id=frame_id)
            )
            message = pointcloud2(store, header, columns, width, height, big_endian)
            raw = serialise(store, message, msgtype, how)
            writer.write(connection, stamp.sec * 10**9 + stamp.nanosec, raw)
