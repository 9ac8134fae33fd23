"""Fetching a data set's files from where its authors publish them: resumable, bounded by
the recorded sizes, and verified by SHA-256 before a file takes its name.

A file is fetched into ``<name>.part`` beside its place; an interrupted fetch leaves the part,
and the next one asks only for the rest (an HTTP range request; a server that ignores it
sends the whole file again, which is taken from the start). A file already in place with its
checksum is not fetched again. A source that sends more than the recorded size, or bytes of
another checksum, is refused naming the file and its URL, and the part is removed. Sources
are ``https://``, ``http://`` or ``file://`` URLs (a local mirror, as the tests use).
"""

from __future__ import annotations

import os
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

from ..errors import DataFileError
from .datasets import DataFile, DataSet
from .files import file_sha256

TIMEOUT = float(os.environ.get("PQSR_DOWNLOAD_TIMEOUT", 60))
"""Seconds a connection may stay silent before the fetch is given up
(``PQSR_DOWNLOAD_TIMEOUT``)."""

STEP = 1 << 20
"""Bytes read at a time."""


def fetch(
    data_set: DataSet,
    folder: str | Path,
    source: str | None = None,
    progress: Callable[[int], None] | None = None,
) -> list[Path]:
    """Fetch every file of ``data_set`` into ``folder/<name>/`` from ``source`` (by default
    the data set's own), skipping those already there with their checksum.

    Parameters
    ----------
    data_set : DataSet
    folder : path
        The data folder; made if missing.
    source : str, optional
        A base URL holding the files at their remote paths (a mirror).
    progress : callable, optional
        Called with the bytes each step adds.

    Returns
    -------
    list of Path
        The data set's files, in place.

    Raises
    ------
    DataFileError
        When the data set has no source, or a file cannot be fetched or is not the recorded
        one, naming it and its URL.
    """
    base = source or data_set.source
    if base is None:
        raise DataFileError(
            data_set.name,
            f"its authors publish it at no stable location pqsr can fetch from: "
            f"{data_set.get_by_hand} ({data_set.published})",
        )
    base = base if base.endswith("/") else base + "/"
    scheme = urllib.parse.urlparse(base).scheme
    if scheme not in ("http", "https", "file"):
        from ..errors import ParameterError

        raise ParameterError("source", f"must be an https://, http:// or file:// URL; got {base!r}")
    place = Path(folder) / data_set.name
    written = []
    for data_file in data_set.files:
        target = place / data_file.path
        if not (target.is_file() and _is(target, data_file)):
            assert data_file.remote is not None  # a data set with a source names each file's
            _fetch_file(urllib.parse.urljoin(base, data_file.remote), target, data_file, progress)
        written.append(target)
    return written


def _is(path: Path, data_file: DataFile) -> bool:
    return path.stat().st_size == data_file.size and file_sha256(path) == data_file.sha256


def _fetch_file(
    url: str, target: Path, data_file: DataFile, progress: Callable[[int], None] | None
) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    part = target.with_name(target.name + ".part")
    have = part.stat().st_size if part.is_file() else 0
    if have > data_file.size:
        part.unlink()
        have = 0
    try:
        with _opened(url, have) as (stream, offset):
            mode = "ab" if offset else "wb"
            with open(part, mode) as out:
                total = offset
                while True:
                    block = stream.read(min(STEP, data_file.size + 1 - total))
                    if not block:
                        break
                    total += len(block)
                    if total > data_file.size:
                        raise _Refused(f"sends more than the {data_file.size} bytes recorded")
                    out.write(block)
                    if progress is not None:
                        progress(len(block))
    except _Refused as refusal:
        part.unlink(missing_ok=True)
        raise DataFileError(target, f"{url} {refusal}") from None
    except (OSError, urllib.error.URLError, ValueError) as error:
        reason = getattr(error, "reason", None) or error
        kept = part.is_file() and part.stat().st_size > 0
        again = "; run the same command to resume" if kept else ""
        raise DataFileError(target, f"could not fetch {url} ({reason}){again}") from None
    if part.stat().st_size != data_file.size or file_sha256(part) != data_file.sha256:
        part.unlink()
        raise DataFileError(
            target, f"{url} is not the file the figures were measured on (its SHA-256 differs)"
        )
    os.replace(part, target)


class _Refused(Exception):
    """What a source sent cannot be the recorded file."""


@contextmanager
def _opened(url: str, offset: int) -> Iterator[tuple[BinaryIO, int]]:
    """``url`` opened at byte ``offset``: the stream and the offset it really starts at (0
    when a server ignores the range asked for)."""
    parsed = urllib.parse.urlparse(url)
    if parsed.scheme == "file":
        with open(urllib.request.url2pathname(parsed.path), "rb") as stream:
            stream.seek(offset)
            yield stream, offset
        return
    request = urllib.request.Request(url, headers={"User-Agent": "pqsr"})
    if offset:
        request.add_header("Range", f"bytes={offset}-")
    with urllib.request.urlopen(request, timeout=TIMEOUT) as response:
        yield response, offset if response.status == 206 else 0
