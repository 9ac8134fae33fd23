"""Decompression of recordings bounded by what may come out of it.

A ROS 1 bag's chunks (bz2, lz4), an MCAP file's chunks (zstd, lz4) and a ROS 2 bag's
messages or files (zstd) are compressed. rosbags, which reads them, decompresses each in one
call: a chunk of a few kilobytes that expands to gigabytes (a decompression bomb) is held
whole in memory before anything can refuse it. :func:`bound_decompression` replaces the
decompressors rosbags looks up, once per process, with ones that stop at
:data:`MAX_CHUNK_BYTES` and raise rosbags' own reader error, which the bag reader turns into a
frame error naming the bag; an MCAP chunk whose header declares more is refused before any
decompression.
"""

from __future__ import annotations

import bz2
import os
from collections.abc import Callable
from typing import Any, BinaryIO

MAX_CHUNK_BYTES = int(os.environ.get("PQSR_MAX_CHUNK_BYTES", 128 * 2**20))
"""The most one chunk, message or compressed file of a recording may expand to (bytes;
``PQSR_MAX_CHUNK_BYTES`` raises it): many times a depth camera's frame (3.5 MB) or a dense
lidar sweep's, far less than the memory of a small machine."""

_DONE: list[bool] = []


class ExpansionError(ValueError):
    """Raised (as rosbags' reader error) when compressed data expands beyond the bound."""


def _too_large(limit: int) -> str:
    return f"compressed data expands beyond {limit:,} bytes (set PQSR_MAX_CHUNK_BYTES to read it)"


def bounded_bz2(data: bytes, limit: int | None = None) -> bytes:
    """``bz2.decompress`` (every stream of ``data``) that stops past ``limit`` bytes.

    Raises
    ------
    ExpansionError
    """
    return _every_stream(data, limit, bz2.BZ2Decompressor, "the end-of-stream marker")


def _every_stream(data: bytes, limit: int | None, make: Callable[[], Any], end: str) -> bytes:
    """Decompress the streams (frames) of ``data`` one after another, each by a decompressor
    ``make()`` gives, stopping as soon as more than ``limit`` bytes came out."""
    limit = MAX_CHUNK_BYTES if limit is None else limit
    parts, total = [], 0
    while data:
        decompressor = make()
        part = decompressor.decompress(data, max_length=limit - total + 1)
        total += len(part)
        parts.append(part)
        if total > limit or not (decompressor.eof or decompressor.needs_input):
            raise ExpansionError(_too_large(limit))
        if not decompressor.eof:
            raise ValueError(f"compressed data ended before {end}")
        data = decompressor.unused_data
    return b"".join(parts)


def bounded_lz4(data: bytes, limit: int | None = None) -> bytes:
    """``lz4.frame.decompress`` that stops past ``limit`` bytes.

    Raises
    ------
    ExpansionError
    """
    import lz4.frame  # type: ignore[import-untyped]

    limit = MAX_CHUNK_BYTES if limit is None else limit
    decompressor = lz4.frame.LZ4FrameDecompressor()
    out = decompressor.decompress(data, max_length=limit + 1)
    if len(out) > limit or not (decompressor.eof or decompressor.needs_input):
        raise ExpansionError(_too_large(limit))
    return bytes(out)


def bounded_zstd(data: bytes, limit: int | None = None) -> bytes:
    """``zstd.decompress`` (every frame of ``data``) that stops past ``limit`` bytes.

    Raises
    ------
    ExpansionError
    """
    return _every_stream(data, limit, _zstd().ZstdDecompressor, "the end of a frame")


class _BoundedStream:
    """A decompressing file that raises past :data:`MAX_CHUNK_BYTES` bytes read from it."""

    def __init__(self, stream: BinaryIO, limit: int) -> None:
        self._stream, self._limit, self._read = stream, limit, 0

    def read(self, size: int = -1) -> bytes:
        """Up to ``size`` bytes (all, for -1), taken 1 MiB at a time: reading to the end is
        never one allocation of the bound's size."""
        parts = []
        while size < 0 or size > 0:
            step = 1 << 20 if size < 0 else min(size, 1 << 20)
            part = self._stream.read(step)
            self._read += len(part)
            if self._read > self._limit:
                raise ExpansionError(_too_large(self._limit))
            if not part:
                break
            parts.append(part)
            size -= 0 if size < 0 else len(part)
        return b"".join(parts)

    def __enter__(self) -> _BoundedStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self._stream.close()


class _BoundedZstd:
    """The ``zstd`` module as rosbags' ROS 2 reader uses it, with bounded output."""

    def __init__(self, zstd: Any) -> None:
        self._zstd = zstd

    def decompress(self, data: bytes) -> bytes:
        return bounded_zstd(data)

    def open(self, stream: BinaryIO, mode: str = "rb") -> _BoundedStream:
        return _BoundedStream(self._zstd.open(stream, mode), MAX_CHUNK_BYTES)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._zstd, name)


def _zstd() -> Any:
    try:
        from compression import zstd  # type: ignore[import-not-found]  # Python >= 3.14
    except ImportError:
        from backports import zstd
    return zstd


def _as_reader_error(decompress: Callable[[bytes], bytes], error: type[Exception]) -> Any:
    def bounded(data: bytes, *_: object) -> bytes:
        try:
            return decompress(data)
        except ExpansionError as failure:
            raise error(str(failure)) from None

    return bounded


def bound_decompression() -> None:
    """Put the bounded decompressors where rosbags looks them up (once per process)."""
    if _DONE:
        return
    from rosbags.rosbag1 import ReaderError as Rosbag1Error
    from rosbags.rosbag1 import reader as rosbag1
    from rosbags.rosbag2 import ReaderError as Rosbag2Error
    from rosbags.rosbag2 import reader as rosbag2
    from rosbags.rosbag2 import storage_mcap

    rosbag1.decompressors["bz2"] = _as_reader_error(bounded_bz2, Rosbag1Error)
    rosbag1.decompressors["lz4"] = _as_reader_error(bounded_lz4, Rosbag1Error)
    storage_mcap.DECOMPRESSORS["lz4"] = _declared(bounded_lz4, Rosbag2Error)
    storage_mcap.DECOMPRESSORS["zstd"] = _declared(bounded_zstd, Rosbag2Error)
    # The ROS 2 reader calls its module's zstd.decompress (messages) and zstd.open (files).
    names = vars(rosbag2)
    names["zstd"] = _BoundedZstd(names["zstd"])
    _DONE.append(True)


def _declared(decompress: Callable[[bytes, int], bytes], error: type[Exception]) -> Any:
    """An MCAP decompressor ``(data, declared size)``: a chunk declaring more than the bound
    is refused before it is decompressed; one expanding beyond what it declared stops there."""

    def bounded(data: bytes, size: int) -> bytes:
        if size > MAX_CHUNK_BYTES:
            raise error(_too_large(MAX_CHUNK_BYTES) + f": the chunk declares {size:,}")
        try:
            return decompress(data, max(size, 0))
        except ExpansionError as failure:
            raise error(str(failure)) from None

    return bounded
