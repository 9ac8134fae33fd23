"""A report's pictures drawn again only when what they show has changed.

Drawing takes most of a report's time: a table of twelve classes, or a field, takes
matplotlib a second or more to lay out and encode. A second ``pqsr demo`` on the same folder
reuses its scenes and models, so it would draw every picture again exactly as before. Instead
each picture gets a key: the SHA-256 of what it is drawn from (the figure's data, pickled
only to be hashed and never read back), the drawing function's name, pqsr's own sources
(:func:`pqsr.io.files.source_digest`) and matplotlib's version. ``pictures.json`` in the
folder records each picture's key and the SHA-256 of its PNG. A picture is kept only when both
match; otherwise it is drawn. A record that is missing or damaged is treated as no record, and
a PNG that was edited or removed since is drawn again.
"""

from __future__ import annotations

import hashlib
import json
import pickle
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..io.atomic import read_back, write_text_atomic
from ..io.files import file_sha256, read_manifest, source_digest

RECORD = "pictures.json"
"""The file in a report's picture folder that records what each picture was drawn from."""


def picture_key(draw: Callable[..., Path], *inputs: Any, **options: Any) -> str | None:
    """What a picture drawn by ``draw`` from ``inputs`` and ``options`` depends on, as a
    SHA-256 (hex); None when they cannot be pickled (the picture is then always drawn)."""
    import matplotlib

    try:
        data = pickle.dumps((inputs, sorted(options.items())), protocol=pickle.HIGHEST_PROTOCOL)
    except (pickle.PicklingError, TypeError, AttributeError, RecursionError):
        return None
    digest = hashlib.sha256()
    for part in (draw.__qualname__, source_digest(), matplotlib.__version__):
        digest.update(part.encode())
        digest.update(b"\0")
    digest.update(data)
    return digest.hexdigest()


class PictureCache:
    """The pictures of one folder: which may be kept, and what was drawn this time.

    Parameters
    ----------
    directory : Path
        The picture folder; its :data:`RECORD` is read once, here.
    """

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        recorded = read_manifest(directory / RECORD) or {}
        pictures = recorded.get("pictures")
        self._recorded: dict[str, Any] = pictures if isinstance(pictures, dict) else {}
        self._now: dict[str, dict[str, str]] = {}
        self.drawn: list[str] = []
        """The names of the pictures drawn this time (the others were kept)."""

    def picture(self, draw: Callable[..., Path], name: str, *inputs: Any, **options: Any) -> Path:
        """The PNG ``name`` in the folder, drawn by ``draw(*inputs, path=..., **options)``
        unless the one there was drawn from the same by the same code and is unchanged since."""
        path = self.directory / name
        key = picture_key(draw, *inputs, **options)
        before = self._recorded.get(name)
        if (
            key is not None
            and isinstance(before, dict)
            and before.get("key") == key
            and not path.is_symlink()
            and before.get("sha256") == file_sha256(path)
        ):
            self._now[name] = {"key": key, "sha256": before["sha256"]}
            return path
        draw(*inputs, path=path, **options)
        self.drawn.append(name)
        if key is not None:  # the bytes as the block writing them will leave them
            self._now[name] = {"key": key, "sha256": hashlib.sha256(read_back(path)).hexdigest()}
        return path

    def save(self) -> None:
        """Write the record of the pictures the folder now holds (atomically; inside an
        :func:`pqsr.io.atomic.all_or_none` block, with the pictures or not at all)."""
        document = {"format": "pqsr-report-pictures", "pictures": self._now}
        write_text_atomic(self.directory / RECORD, json.dumps(document, indent=1))
