"""Reading files with errors that name the file and the problem."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path
from typing import Any, BinaryIO

from ..errors import DataFileError

MAX_FILE_BYTES = int(os.environ.get("PQSR_MAX_FILE_BYTES", 4 * 2**30))
"""The largest file pqsr reads (bytes; ``PQSR_MAX_FILE_BYTES`` raises it): a device or pipe
that never ends is cut off there with an error, not read until memory runs out."""


READ_STEP = 1 << 24
"""Bytes read at a time from a file whose size is not known beforehand (a pipe, a device)."""


def read_bytes(
    path: str | Path, error: type[DataFileError] = DataFileError, limit: int | None = None
) -> bytes:
    """The file's bytes, at most ``limit`` (default :data:`MAX_FILE_BYTES`).

    The bound is never an allocation of its size: a regular file larger than the limit is
    refused by its size before anything is read, and one within it is read at its size; a
    pipe or a device is read :data:`READ_STEP` bytes at a time until it ends or passes the
    limit.

    Raises
    ------
    DataFileError
        (or ``error``) naming the file: missing, unreadable, or larger than the limit.
    """
    limit = MAX_FILE_BYTES if limit is None else limit
    too_large = f"larger than {limit:,} bytes (set PQSR_MAX_FILE_BYTES to read it)"
    try:
        with open(path, "rb") as stream:
            status = os.fstat(stream.fileno())
            if stat.S_ISREG(status.st_mode):
                if status.st_size > limit:
                    raise error(path, too_large)
                data = stream.read(status.st_size + 1)  # one more: a file that grew meanwhile
            else:
                data = _read_in_steps(stream, limit + 1)
    except OSError as failure:
        raise error(path, f"cannot read ({failure.strerror})") from None
    if len(data) > limit:
        raise error(path, too_large)
    return data


def _read_in_steps(stream: BinaryIO, most: int) -> bytes:
    """At most ``most`` bytes of ``stream``, read :data:`READ_STEP` at a time."""
    parts, total = [], 0
    while total < most:
        part = stream.read(min(READ_STEP, most - total))
        if not part:
            break
        parts.append(part)
        total += len(part)
    return b"".join(parts)


def read_json(path: str | Path, error: type[DataFileError] = DataFileError) -> object:
    """Parse a JSON file; a missing, unreadable or malformed file raises ``error`` naming it."""
    return parse_json(read_bytes(path, error), path, error)


def parse_json(raw: bytes, path: str | Path, error: type[DataFileError] = DataFileError) -> object:
    """Parse the bytes of a JSON file (as :func:`read_json` does; errors name ``path``)."""
    try:
        return json.loads(
            raw.decode("utf-8"),
            parse_int=_bounded_int,
            parse_constant=_no_constant,
            object_pairs_hook=_unique_keys,
        )
    except _NotANumber as constant:
        raise error(path, f"not valid JSON ({constant} is not a JSON number)") from None
    except _TwiceNamed as key:
        raise error(path, f"{key} is named twice in one object; which one counts?") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as failure:
        raise error(path, f"not valid JSON ({failure})") from None
    except RecursionError:
        raise error(path, "not valid JSON here: nested too deep") from None


class _NotANumber(ValueError):
    """``NaN``, ``Infinity`` or ``-Infinity``, which Python's json reads and JSON forbids."""


def _no_constant(text: str) -> float:
    """pqsr writes no such number (see :func:`pqsr.io.atomic.write_json`), and a threshold,
    weight or probability of NaN would pass every range check; refused where it is read."""
    raise _NotANumber(text)


class _TwiceNamed(ValueError):
    """A key twice in one JSON object (Python's json would keep the last, silently)."""


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object as a dict, its keys each once: the same object id or class twice in a
    probabilities file would otherwise leave which one counts to the writer's order."""
    found = dict(pairs)
    if len(found) < len(pairs):
        seen: set[str] = set()
        for key, _ in pairs:
            if key in seen:
                raise _TwiceNamed(repr(key))
            seen.add(key)
    return found


def _bounded_int(text: str) -> int | float:
    """A JSON integer; one of more than 18 digits becomes a float (inf beyond 1e308), which
    every reader then checks, instead of an int too large for any array."""
    return int(text) if len(text.lstrip("-")) <= 18 else float(text)


def check_header(
    data: object,
    path: str | Path,
    name: str,
    version: int,
    what: str,
    again: str,
    hint: str = "",
) -> dict[str, Any]:
    """The first check of every file pqsr writes: its ``format`` name and ``format_version``.

    Parameters
    ----------
    data : object
        The parsed JSON.
    name, version : the format's name and the version this pqsr reads.
    what : str
        What the file is, for the message ("knowledge", "model").
    again : str
        How to make a file of this version ("relearn it with `pqsr learn`").
    hint : str
        Appended when the file is another pqsr format.

    Raises
    ------
    KnowledgeFileError
        Naming ``path``.
    """
    from ..errors import KnowledgeFileError

    if not isinstance(data, dict) or data.get("format") != name:
        other = isinstance(data, dict) and str(data.get("format", "")).startswith("pqsr-")
        raise KnowledgeFileError(
            path, f'not a pqsr {what} file (expected "format": "{name}"){hint if other else ""}'
        )
    found = data.get("format_version")
    if type(found) is not int or found != version:
        raise KnowledgeFileError(
            path,
            f"{what} format version {found!r} is not supported; this pqsr reads version "
            f"{version} ({again})",
        )
    return data


def file_sha256(path: str | Path) -> str | None:
    """SHA-256 (hex) of a file, read a megabyte at a time; None when it cannot be read (a
    cache's file gone or unreadable is one to make again)."""
    import hashlib

    digest = hashlib.sha256()
    try:
        with open(path, "rb") as stream:
            for block in iter(lambda: stream.read(1 << 20), b""):
                digest.update(block)
    except OSError:
        return None
    return digest.hexdigest()


def source_digest() -> str:
    """SHA-256 (hex) of pqsr's own source files, their paths and contents: what a cache of
    things this code made (the demo's models, a report's pictures) is made by. Computed once
    a process (the sources of a running process do not change under it)."""
    global _SOURCE_DIGEST
    if _SOURCE_DIGEST is None:
        import hashlib

        root = Path(__file__).resolve().parents[1]
        digest = hashlib.sha256()
        for path in sorted(root.rglob("*.py")):
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
        _SOURCE_DIGEST = digest.hexdigest()
    return _SOURCE_DIGEST


_SOURCE_DIGEST: str | None = None


def read_manifest(path: str | Path) -> dict[str, Any] | None:
    """A cache's manifest: its JSON object, or None when it is missing, damaged or not an
    object (what it describes is then made anew, never trusted)."""
    try:
        recorded = json.loads(Path(path).read_bytes())
    except (OSError, ValueError, RecursionError):
        return None
    return recorded if isinstance(recorded, dict) else None
