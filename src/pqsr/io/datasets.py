"""The public data sets pqsr's figures were measured on: what each is, where its authors
publish it, on what terms, how pqsr expects it laid out, and which of its files (by SHA-256)
the figures come from.

:func:`data_sets` reads them from ``data_sets.json`` beside this module. A folder holds a data
set when every file lies at its path under ``DIR/<name>/`` with its recorded checksum
(:func:`check_folder`); :func:`pqsr.io.download.fetch` gets the files of a data set whose
authors publish them at a stable location (a repository pinned at a commit). Nothing is ever
downloaded unless asked for (``pqsr data get``).
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path

from ..errors import ParameterError
from .files import file_sha256


@dataclass(frozen=True)
class DataFile:
    """One file of a data set: its ``path`` under the data set's folder, its path
    ``remote`` under the data set's source (None where there is no source), its size in
    bytes and its SHA-256 (hex)."""

    path: str
    remote: str | None
    size: int
    sha256: str


@dataclass(frozen=True)
class DataSet:
    """A public data set as pqsr uses it.

    Attributes
    ----------
    name : str
        Its folder under a data folder (``DIR/<name>/``) and its name for ``pqsr data``.
    title, citation, published, terms : str
        What it is, whom to cite, where its authors publish it, on what terms.
    source : str or None
        The stable base URL its files are fetched from (a pinned commit), or None when they
        must be got by hand (``get_by_hand`` says how).
    files : tuple of DataFile
    commands : tuple of str
        The documented commands it makes work, with ``{dir}`` for the data folder.
    needs : tuple of str
        Other data sets those commands need too.
    """

    name: str
    title: str
    citation: str
    published: str
    terms: str
    source: str | None
    get_by_hand: str
    files: tuple[DataFile, ...]
    commands: tuple[str, ...]
    needs: tuple[str, ...]

    @property
    def size(self) -> int:
        """Bytes of all its files."""
        return sum(f.size for f in self.files)


@functools.cache
def data_sets() -> dict[str, DataSet]:
    """Every data set by name, in the order ``pqsr data`` lists them (read once from
    ``data_sets.json``)."""
    document = json.loads(Path(__file__).with_name("data_sets.json").read_text("utf-8"))
    sets = {}
    for entry in document["data_sets"]:
        sets[entry["name"]] = DataSet(
            name=entry["name"],
            title=entry["title"],
            citation=entry["citation"],
            published=entry["published"],
            terms=entry["terms"],
            source=entry["source"],
            get_by_hand=entry.get("get_by_hand", ""),
            files=tuple(DataFile(**f) for f in entry["files"]),
            commands=tuple(entry["commands"]),
            needs=tuple(entry["needs"]),
        )
    return sets


def data_set(name: str) -> DataSet:
    """The data set called ``name``.

    Raises
    ------
    ParameterError
        Naming ``name`` and the data sets there are.
    """
    known = data_sets()
    if name not in known:
        raise ParameterError("name", f"no data set {name!r}; there are {', '.join(known)}")
    return known[name]


def data_set_of(path: str | Path) -> str | None:
    """The data set a path lies in by the layout (``.../mosd/learn/learn0.pcd`` is ``mosd``),
    or None: a missing file of one is then named as such, with where to get it."""
    parts = Path(path).parts
    return next((name for name in data_sets() if name in parts), None)


@dataclass(frozen=True)
class FolderCheck:
    """What a data folder holds of one data set: files ``present`` with the recorded
    checksum, ``changed`` (there, with another checksum) and ``missing``, as paths under
    the data folder."""

    data_set: DataSet
    present: tuple[str, ...]
    changed: tuple[str, ...]
    missing: tuple[str, ...]

    @property
    def complete(self) -> bool:
        return not self.changed and not self.missing


def check_folder(folder: str | Path) -> list[FolderCheck]:
    """Each data set's files in ``folder`` (laid out ``folder/<name>/<path>``), checked by
    size and SHA-256.

    Raises
    ------
    DataFileError
        When ``folder`` is not a folder.
    """
    from ..errors import DataFileError

    root = Path(folder)
    if not root.is_dir():
        raise DataFileError(root, "is not a folder (lay the data out as `pqsr data` lists)")
    checks = []
    for data_set in data_sets().values():
        present, changed, missing = [], [], []
        for data_file in data_set.files:
            where = f"{data_set.name}/{data_file.path}"
            path = root / where
            if not path.is_file():
                missing.append(where)
            elif path.stat().st_size != data_file.size or file_sha256(path) != data_file.sha256:
                changed.append(where)
            else:
                present.append(where)
        checks.append(FolderCheck(data_set, tuple(present), tuple(changed), tuple(missing)))
    return checks
