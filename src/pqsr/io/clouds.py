"""Point clouds: PCD (through pypcd4) and PLY (through plyfile), read and written.

A Kinect writes NaN where it has no depth, and an organised cloud keeps those points so that
its rows and columns stay an image. :func:`read_cloud` drops every non-finite point but keeps,
for each point it returns, its 0-based position in the file (``indices``), so that every
result (segments, labels) can refer back to the points of the input file.
"""

from __future__ import annotations

import io
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataFileError
from .atomic import write_bytes_atomic
from .files import read_bytes


@dataclass(frozen=True, eq=False)
class PointCloud:
    """The finite points of a cloud file.

    Attributes
    ----------
    points : ndarray of shape (n, 3), float64
        Coordinates, metres.
    colours : ndarray of shape (n, 3), uint8, or None
        RGB of each point, when the file has colour.
    indices : ndarray of shape (n,), int64
        Position of each point in the file, 0-based, in file order.
    n_input : int
        Number of points in the file, finite or not.
    width, height : int
        The file's organisation (``height == 1`` for an unorganised cloud).
    source : str or None
    sensor : tuple of 3 floats, or None
        Where the sensor was, in the cloud's frame (a PCD's VIEWPOINT); None when the file
        does not say (a camera-frame cloud: the origin).
    sensor_orientation : tuple of 4 floats, or None
        The sensor's orientation in the cloud's frame, a unit quaternion ``(w, x, y, z)`` (a
        PCD's VIEWPOINT); it turns the sensor's optical frame (x right, y down, z ahead) into
        the cloud's. None when the file does not say.
    """

    points: np.ndarray
    colours: np.ndarray | None
    indices: np.ndarray
    n_input: int
    width: int
    height: int = 1
    source: str | None = None
    sensor: tuple[float, float, float] | None = None
    sensor_orientation: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        points = np.asarray(self.points, dtype=float)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"points must be an (n, 3) array; got shape {points.shape}")
        if not np.all(np.isfinite(points)):
            raise ValueError("points must be finite (read_cloud drops the others)")
        indices = np.asarray(self.indices, dtype=np.int64)
        if indices.shape != (len(points),):
            raise ValueError(f"indices must have one entry per point; got {indices.shape}")
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "indices", indices)
        if self.colours is not None:
            colours = np.asarray(self.colours, dtype=np.uint8)
            if colours.shape != points.shape:
                raise ValueError(f"colours must be an (n, 3) array; got {colours.shape}")
            object.__setattr__(self, "colours", colours)

    def __len__(self) -> int:
        return len(self.points)

    def file_points(self) -> np.ndarray:
        """Every point of the file in file order, NaN where it was not finite: shape
        (n_input, 3) (an organised cloud's image again)."""
        out = np.full((self.n_input, 3), np.nan)
        out[self.indices] = self.points
        return out

    @classmethod
    def from_points(
        cls, points: np.ndarray, colours: np.ndarray | None = None, source: str | None = None
    ) -> PointCloud:
        """A cloud from arrays, dropping non-finite points as :func:`read_cloud` does."""
        points = np.asarray(points, dtype=float)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"points must be an (n, 3) array; got shape {points.shape}")
        finite = np.all(np.isfinite(points), axis=1)
        kept = None if colours is None else np.asarray(colours)[finite]
        return cls(
            points[finite], kept, np.flatnonzero(finite), len(points), len(points), 1, source
        )


def _unpack_rgb(packed: np.ndarray) -> np.ndarray:
    """PCL's float-packed RGB (0x00RRGGBB in the bits of a float32 or uint32) to (n, 3) uint8."""
    packed = np.ascontiguousarray(packed)
    bits = packed.view(np.uint32) if packed.dtype.itemsize == 4 else packed.astype(np.uint32)
    return np.column_stack([(bits >> 16) & 255, (bits >> 8) & 255, bits & 255]).astype(np.uint8)


MAX_COORDINATE = 1e9
"""The largest coordinate (m) a point or a sensor position may have: far beyond any frame a
cloud is given in (Earth-centred coordinates are under 7e6 m), and small enough that the
geometry computed from it never overflows. Points beyond are dropped as NaN points are; a
sensor position beyond (a PCD's VIEWPOINT of 1e308, say) is taken as not given."""


def _from_fields(
    data: np.ndarray,
    path: Path,
    width: int,
    height: int,
    sensor: tuple[float, float, float] | None = None,
    orientation: tuple[float, float, float, float] | None = None,
) -> PointCloud:
    names = data.dtype.names or ()
    missing = [n for n in ("x", "y", "z") if n not in names]
    if missing:
        raise DataFileError(path, f"no {', '.join(missing)} field (has {list(names)})")
    with np.errstate(invalid="ignore"):  # a signalling NaN warns when cast; it is dropped
        xyz = np.column_stack([data[n].astype(float) for n in ("x", "y", "z")])
    colours = None
    if "rgb" in names or "rgba" in names:
        colours = _unpack_rgb(data["rgb" if "rgb" in names else "rgba"])
    elif all(n in names for n in ("r", "g", "b")):
        colours = np.column_stack([data[n] for n in ("r", "g", "b")]).astype(np.uint8)
    elif all(n in names for n in ("red", "green", "blue")):
        colours = np.column_stack([data[n] for n in ("red", "green", "blue")]).astype(np.uint8)
    with np.errstate(invalid="ignore"):
        finite = np.all(np.abs(xyz) <= MAX_COORDINATE, axis=1)  # NaN compares False
    if sensor is not None and not all(abs(v) <= MAX_COORDINATE for v in sensor):
        sensor = orientation = None  # a position no sensor had: as if none were given
    return PointCloud(
        xyz[finite],
        None if colours is None else colours[finite],
        np.flatnonzero(finite),
        len(xyz),
        width,
        height,
        str(path),
        sensor,
        orientation,
    )


def _one_line(error: Exception, limit: int = 160) -> str:
    """A library's error as one plain, bounded line.

    pypcd4 validates headers with pydantic, whose errors span lines and link to its site: the
    first problem is told as "header field X: what is wrong".
    """
    details = getattr(error, "errors", None)
    if callable(details):
        try:
            first = details()[0]
            where = ".".join(str(part) for part in first.get("loc", ()))
            field = where.split(".")[0].upper() if where else "?"
            text = f"header field {field}: {first.get('msg', error)}"
            if where and "." in where:
                text += f" (item {where.split('.', 1)[1]})"
        except (IndexError, TypeError, AttributeError):
            text = " ".join(str(error).split())
    else:
        text = " ".join(str(error).split()) or type(error).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _parse(
    path: Path, kind: str, parse: Callable[[io.BytesIO], tuple[np.ndarray, int, int, int]]
) -> tuple[np.ndarray, int, int, int]:
    """Read a file and parse it with a library; any failure names the file and the problem.

    ``parse(buffer)`` returns (structured points, declared point count, width, height).
    """
    raw = read_bytes(path)
    try:
        data, declared, width, height = parse(io.BytesIO(raw))
    except DataFileError:
        raise
    except Exception as error:  # the libraries raise many kinds on bad input
        raise DataFileError(path, f"not a readable {kind} file ({_one_line(error)})") from None
    data = np.atleast_1d(data)  # a one-point ascii file reads as a 0-d array
    if len(data) != declared:
        raise DataFileError(
            path, f"truncated: the header says {declared} points, the data holds {len(data)}"
        )
    return data, declared, width, height


MAX_CLOUD_BYTES = int(os.environ.get("PQSR_MAX_CLOUD_BYTES", 4 * 2**30))
"""The most a cloud's points may take in memory (bytes; ``PQSR_MAX_CLOUD_BYTES`` raises it):
a header that promises more is refused before anything is allocated."""


def check_pcd_header(raw: bytes, path: Path) -> None:
    """Refuse a PCD whose header promises more than the file can hold or memory allows.

    A 142-byte file that claims a billion values per point, or a ``binary_compressed`` block
    that would inflate to gigabytes, is refused here, before pypcd4 allocates for it.

    Raises
    ------
    DataFileError
        Naming the file and the header field at fault.
    """
    end = raw.find(b"\nDATA")
    if end < 0:
        return  # not a PCD header pqsr can check; pypcd4 will say what is wrong
    line_end = raw.find(b"\n", end + 1)
    header = raw[: line_end if line_end >= 0 else len(raw)].decode("ascii", "replace")
    fields: dict[str, list[str]] = {}
    for line in header.splitlines():
        parts = line.split()
        if parts and not parts[0].startswith("#"):
            fields[parts[0].upper()] = parts[1:]
    try:
        sizes = [int(v) for v in fields.get("SIZE", [])]
        counts = [int(v) for v in fields.get("COUNT", ["1"] * len(sizes))]
        points = int(fields.get("POINTS", ["0"])[0])
        width = int(fields.get("WIDTH", ["0"])[0])
        height = int(fields.get("HEIGHT", ["1"])[0])
    except (ValueError, IndexError):
        return  # malformed numbers: pypcd4's own message names them
    if any(n < 1 for n in counts) or any(s < 1 or s > 8 for s in sizes) or points < 0:
        raise DataFileError(path, "header field SIZE or COUNT or POINTS is out of range")
    if width * height != points:
        raise DataFileError(
            path, f"header says WIDTH x HEIGHT = {width} x {height} but POINTS {points}"
        )
    row = sum(s * n for s, n in zip(sizes, counts, strict=False))
    promised = row * points
    if promised > MAX_CLOUD_BYTES:
        raise DataFileError(
            path,
            f"header promises {promised:,} bytes of points, more than the "
            f"{MAX_CLOUD_BYTES:,} allowed (set PQSR_MAX_CLOUD_BYTES to raise it)",
        )
    data = fields.get("DATA", [""])[0].lower()
    body = len(raw) - (line_end + 1 if line_end >= 0 else len(raw))
    values = points * sum(counts)
    if data == "ascii" and values > (body + 1) // 2:  # each value takes a digit and a space
        raise DataFileError(
            path,
            f"truncated: the header promises {values:,} values, the file's "
            f"{body:,} bytes of text hold at most {(body + 1) // 2:,}",
        )
    if data == "binary" and promised > body:
        raise DataFileError(
            path,
            f"truncated: the header promises {promised:,} bytes of points, the file holds {body:,}",
        )
    if data == "binary_compressed" and body >= 8:
        start = line_end + 1
        compressed, uncompressed = np.frombuffer(raw[start : start + 8], dtype="<u4")
        if (
            int(uncompressed) != promised
            or int(compressed) > body - 8
            or int(uncompressed) > 100 * max(int(compressed), 1)  # LZF inflates less than 100x
        ):
            raise DataFileError(
                path,
                f"compressed block sizes ({int(compressed):,} -> {int(uncompressed):,} "
                f"bytes) do not fit the header ({promised:,} bytes) or the file",
            )


def read_pcd(path: str | Path) -> PointCloud:
    """Read a PCD file (ascii, binary or binary_compressed; rgb packed or r, g, b fields).

    Raises
    ------
    DataFileError
        If the file is missing, malformed or truncated.
    """
    from pypcd4 import pypcd4

    def parse(buffer: io.BytesIO) -> tuple[np.ndarray, int, int, int]:
        check_pcd_header(buffer.getvalue(), Path(path))
        cloud = pypcd4.PointCloud.from_fileobj(buffer)  # type: ignore[arg-type]  # any binary file
        meta = cloud.metadata
        sensor.extend(float(v) for v in tuple(meta.viewpoint)[:7])
        return cloud.pc_data, meta.points, int(meta.width), int(meta.height)

    path = Path(path)
    sensor: list[float] = []
    data, _, width, height = _parse(path, "PCD", parse)
    where = tuple(sensor[:3]) if len(sensor) >= 3 and all(np.isfinite(sensor[:3])) else None
    turn = np.array(sensor[3:7]) if len(sensor) == 7 else np.zeros(0)
    orientation = None
    if len(turn) == 4 and np.all(np.isfinite(turn)) and 0.5 < np.linalg.norm(turn) < 2:
        orientation = tuple(float(v) for v in turn / np.linalg.norm(turn))
    return _from_fields(data, path, width, height, where, orientation)  # type: ignore[arg-type]


def read_ply(path: str | Path) -> PointCloud:
    """Read a PLY file (ascii or binary) with a ``vertex`` element holding x, y, z.

    Raises
    ------
    DataFileError
        If the file is missing, malformed or truncated.
    """
    import plyfile

    def parse(buffer: io.BytesIO) -> tuple[np.ndarray, int, int, int]:
        ply = plyfile.PlyData.read(buffer)
        if "vertex" not in [element.name for element in ply.elements]:
            raise ValueError("no 'vertex' element")
        vertices = np.asarray(ply["vertex"].data)
        return vertices, len(vertices), len(vertices), 1

    path = Path(path)
    data, _, width, height = _parse(path, "PLY", parse)
    return _from_fields(data, path, width, height)


def read_cloud(path: str | Path) -> PointCloud:
    """Read a ``.pcd`` or ``.ply`` point cloud; non-finite points are dropped, indices kept.

    Examples
    --------
    >>> import tempfile, os
    >>> folder = tempfile.mkdtemp()
    >>> cloud = PointCloud.from_points(np.array([[0, 0, 0], [np.nan, 0, 0], [1, 2, 3.0]]))
    >>> write_pcd(os.path.join(folder, "c.pcd"), cloud)
    >>> read_cloud(os.path.join(folder, "c.pcd")).points.tolist()
    [[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]]
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".pcd":
        return read_pcd(path)
    if suffix == ".ply":
        return read_ply(path)
    if not path.exists():
        raise DataFileError(path, "no such file")
    raise DataFileError(path, "unknown cloud format (expected .pcd or .ply)")


def write_pcd(path: str | Path, cloud: PointCloud, encoding: str = "binary") -> None:
    """Write a cloud's finite points as PCD (``binary`` by default, or ``ascii``,
    ``binary_compressed``), atomically; see :func:`write_pcd_arrays`."""
    write_pcd_arrays(path, cloud.points, cloud.colours, encoding=encoding)


def write_pcd_arrays(
    path: str | Path,
    points: np.ndarray,
    colours: np.ndarray | None = None,
    width: int | None = None,
    height: int = 1,
    viewpoint: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0),
    encoding: str = "binary",
) -> None:
    """Write points (NaN allowed: an organised cloud keeps them) as PCD, atomically.

    Parameters
    ----------
    points : ndarray of shape (n, 3)
    colours : ndarray of shape (n, 3), uint8, optional
        Written into an ``rgb`` field packed as PCL packs it (0x00RRGGBB), typed as an unsigned
        32-bit integer: the float-typed form holds a denormal number that an ASCII writer
        rounds away.
    width, height : int
        Organisation; ``width * height`` must be ``n`` (default: ``n`` by 1).
    viewpoint : 7 floats
        PCD's VIEWPOINT: sensor position and orientation quaternion (w, x, y, z).
    encoding : {"binary", "ascii", "binary_compressed"}
    """
    from pypcd4 import pypcd4

    choices = {
        "binary": pypcd4.Encoding.BINARY,
        "ascii": pypcd4.Encoding.ASCII,
        "binary_compressed": pypcd4.Encoding.BINARY_COMPRESSED,
    }
    if encoding not in choices:
        raise ValueError(f"encoding must be one of {list(choices)}; got {encoding!r}")
    points = np.asarray(points, dtype=np.float32)
    width = len(points) if width is None else int(width)
    if width * height != len(points):
        raise ValueError(f"width * height = {width * height} but there are {len(points)} points")
    columns: list[np.ndarray] = [points[:, 0], points[:, 1], points[:, 2]]
    fields, types = ["x", "y", "z"], [np.float32, np.float32, np.float32]
    if colours is not None:
        c = np.asarray(colours).astype(np.uint32)
        columns.append((c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2])
        fields.append("rgb")
        types.append(np.uint32)  # type: ignore[arg-type]  # pypcd4 takes any numpy type
    out = pypcd4.PointCloud.from_points(columns, fields, types)
    metadata = out.metadata.model_copy(
        update={"width": width, "height": height, "viewpoint": tuple(map(float, viewpoint))}
    )
    buffer = io.BytesIO()
    pypcd4.PointCloud(metadata, out.pc_data).save(buffer, encoding=choices[encoding])
    write_bytes_atomic(path, buffer.getvalue())
