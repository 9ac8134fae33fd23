"""Reading files with errors that name the file and the problem."""

from __future__ import annotations

import json
from pathlib import Path

from ..errors import DataFileError


def read_bytes(path: str | Path, error: type[DataFileError] = DataFileError) -> bytes:
    """The file's bytes; a missing or unreadable file raises ``error`` naming it."""
    try:
        return Path(path).read_bytes()
    except OSError as failure:
        raise error(path, f"cannot read ({failure.strerror})") from None


def read_json(path: str | Path, error: type[DataFileError] = DataFileError) -> object:
    """Parse a JSON file; a missing, unreadable or malformed file raises ``error`` naming it."""
    raw = read_bytes(path, error)
    try:
        return json.loads(raw.decode("utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as failure:
        raise error(path, f"not valid JSON ({failure})") from None
