"""Write files so that a reader never sees half of one and a failure leaves the old one.

* A regular file (or a new one) is written to a temporary file beside it, flushed to disk and
  renamed over it; a file it replaces keeps its permission bits.
* A symbolic link is followed: its target is replaced as above, the link stays a link.
* Anything else that exists at the path (a device such as ``/dev/null``, a FIFO, a socket) is
  opened and written in place: it is never replaced by a regular file.
* Inside :func:`all_or_none`, a command's outputs are all written, or none.
* A temporary file left by a killed process (SIGKILL) is removed by the next write to the
  same file.
"""

from __future__ import annotations

import json
import math
import os
import stat
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from ..errors import DataFileError


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` as the module describes.

    Inside :func:`all_or_none` the write is staged and happens when the block ends.

    Raises
    ------
    DataFileError
        If the folder does not exist or cannot be written; ``path`` is left as it was.
    """
    staged = _stage(Path(path), data)
    batch = _BATCH.get()
    if batch is None:
        staged.commit()
    else:
        batch.append(staged)


@contextmanager
def all_or_none() -> Iterator[None]:
    """Write every file of a block, or none of them.

    Each write inside the block goes to its temporary file at once (so that a full disk fails
    inside the block); the files are renamed into place, and special files written, only when
    the block ends without an error. An error or interrupt removes every temporary file and
    leaves every output as it was. Blocks nest: an inner block joins the outer one.

    Examples
    --------
    >>> import tempfile, os
    >>> folder = tempfile.mkdtemp()
    >>> try:
    ...     with all_or_none():
    ...         write_text_atomic(os.path.join(folder, "a.json"), "{}")
    ...         raise ValueError("the second output failed")
    ... except ValueError:
    ...     pass
    >>> os.listdir(folder)
    []
    """
    if _BATCH.get() is not None:
        yield
        return
    batch: list[_Staged] = []
    token = _BATCH.set(batch)
    try:
        yield
    except BaseException:
        for staged in batch:
            staged.discard()
        raise
    finally:
        _BATCH.reset(token)
    # Special files first: they are the writes that can still fail (a FIFO without reader).
    batch.sort(key=lambda staged: staged.temporary is not None)
    for number, staged in enumerate(batch):
        try:
            staged.commit()
        except BaseException:
            for rest in batch[number + 1 :]:
                rest.discard()
            raise


def read_back(path: str | Path) -> bytes:
    """The bytes at ``path`` as the current :func:`all_or_none` block will leave them (what
    was written to it inside the block), or the file's own outside one; for outputs made from
    other outputs, such as a page that embeds its pictures."""
    wanted = os.path.realpath(path)
    for staged in reversed(_BATCH.get() or []):
        if os.path.realpath(staged.target) == wanted:
            if staged.temporary is None:
                return staged.data or b""
            return staged.temporary.read_bytes()
    return Path(path).read_bytes()


_BATCH: ContextVar[list[_Staged] | None] = ContextVar("pqsr_output_batch", default=None)


@dataclass
class _Staged:
    """One write made ready: a temporary file beside a regular target, or the bytes for a
    special file (device, FIFO) to be written in place."""

    path: Path
    target: Path
    temporary: Path | None = None
    data: bytes | None = None

    def commit(self) -> None:
        if self.temporary is None:
            _write_in_place(self.path, self.target, self.data or b"")
            return
        try:
            os.replace(self.temporary, self.target)
        except BaseException as error:
            self.discard()
            if isinstance(error, OSError):
                raise DataFileError(self.path, f"cannot write ({error.strerror})") from None
            raise

    def discard(self) -> None:
        if self.temporary is not None:
            self.temporary.unlink(missing_ok=True)


def _stage(path: Path, data: bytes) -> _Staged:
    target = Path(os.path.realpath(path)) if path.is_symlink() else path
    try:
        mode = os.stat(target).st_mode
    except FileNotFoundError:
        mode = None
    except OSError as error:
        raise DataFileError(path, f"cannot write ({error.strerror})") from None
    if mode is not None and not stat.S_ISREG(mode):
        if stat.S_ISDIR(mode):
            raise DataFileError(path, "is a folder, not a file")
        return _Staged(path, target, data=data)
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise DataFileError(path, f"folder {folder} does not exist")
    _remove_orphans(folder, target.name)
    try:
        # The writer's process id in the name: a file left by a killed run is known as such.
        handle, name = tempfile.mkstemp(
            prefix=f".{target.name}.{os.getpid()}.", suffix=".tmp", dir=folder
        )
    except OSError as error:
        raise DataFileError(path, f"cannot write here ({error.strerror})") from None
    temporary = Path(name)
    if mode is None:
        umask = os.umask(0)
        os.umask(umask)
        bits = 0o666 & ~umask  # mkstemp makes it private; a plain new file is not
    else:
        bits = stat.S_IMODE(mode)  # the file it replaces keeps its permissions
    try:
        os.chmod(temporary, bits)
        with os.fdopen(handle, "wb") as stream:
            stream.write(data)
            stream.flush()
            os.fsync(stream.fileno())
    except BaseException as error:
        temporary.unlink(missing_ok=True)
        if isinstance(error, OSError):
            raise DataFileError(path, f"cannot write ({error.strerror})") from None
        raise
    return _Staged(path, target, temporary)


def _remove_orphans(folder: Path, name: str) -> None:
    """Remove the temporary files of writes to ``name`` whose process is gone (a run killed
    with SIGKILL, which no handler sees, leaves its temporary file behind; the next write to
    the same file takes it away). A live writer's file is never touched."""
    prefix = f".{name}."
    try:
        entries = [e for e in os.listdir(folder) if e.startswith(prefix) and e.endswith(".tmp")]
    except OSError:
        return
    for entry in entries:
        pid_text = entry[len(prefix) :].split(".", 1)[0]
        if not pid_text.isdigit() or int(pid_text) == os.getpid() or _alive(int(pid_text)):
            continue
        try:
            (folder / entry).unlink()
        except OSError:
            pass


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True  # another user's process, or not a pid: leave its file alone
    return True


def _write_in_place(path: Path, target: Path, data: bytes) -> None:
    try:
        # Non-blocking open: a FIFO without a reader is an error, not a hang.
        fd = os.open(target, os.O_WRONLY | os.O_NONBLOCK)
    except OSError as error:
        problem = "a FIFO with no reader" if error.errno == 6 else error.strerror  # ENXIO
        raise DataFileError(path, f"cannot write ({problem})") from None
    try:
        os.set_blocking(fd, True)
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view) :]
    except OSError as error:
        raise DataFileError(path, f"cannot write ({error.strerror})") from None
    finally:
        os.close(fd)


def open_for_appending(path: str | Path) -> TextIO:
    """A text stream that appends to ``path``: a regular file (made if missing), or a FIFO or
    device written as a stream, opened without blocking so that a FIFO with no reader is an
    error naming it rather than a hang.

    Raises
    ------
    DataFileError
    """
    path = Path(path)
    try:
        if path.is_file() or not path.exists():
            return open(path, "a", encoding="utf-8")
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_NONBLOCK)
        os.set_blocking(fd, True)
        return os.fdopen(fd, "w", encoding="utf-8")
    except OSError as error:
        problem = "a FIFO with no reader" if error.errno == 6 else error.strerror  # ENXIO
        raise DataFileError(path, f"cannot write ({problem})") from None


def write_text_atomic(path: str | Path, text: str) -> None:
    """Text version of :func:`write_bytes_atomic` (UTF-8)."""
    write_bytes_atomic(path, text.encode("utf-8"))


def check_outputs(
    outputs: Sequence[str | Path | None], inputs: Sequence[str | Path | None] = ()
) -> None:
    """Refuse, before any work, outputs that cannot be written or would replace an input.

    Each output's folder must exist; no output may be one of the inputs (the same file, by
    resolved path or by inode), and no two outputs the same file.

    Raises
    ------
    DataFileError
        Naming the output at fault.
    """
    given = [Path(o) for o in outputs if o is not None]
    sources = [Path(i) for i in inputs if i is not None]
    seen: list[Path] = []
    for output in given:
        folder = output.parent if str(output.parent) else Path(".")
        if not folder.is_dir():
            raise DataFileError(output, f"folder {folder} does not exist")
        for source in sources:
            if _same(output, source):
                raise DataFileError(output, f"is also an input ({source}); it would be replaced")
        for other in seen:
            if _same(output, other):
                raise DataFileError(output, "is given twice as an output")
        seen.append(output)


def _same(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        return False
    return os.path.realpath(a) == os.path.realpath(b)


def write_json(path: str | Path, document: Mapping[str, Any]) -> None:
    """Write a document as indented JSON, atomically; NaN is written as null."""
    write_text_atomic(path, json.dumps(_finite(document), indent=1) + "\n")


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value
