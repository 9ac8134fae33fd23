"""Exceptions raised by pqsr.

Every error a user can cause with bad input is a :class:`PqsrError`; the command-line
interface turns it into one line on stderr and a non-zero exit status.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path


class PqsrError(Exception):
    """Base class of every error pqsr raises on purpose.

    Every one survives pickling whatever its constructor takes, so that an error raised in a
    worker process reaches the parent as itself (Python rebuilds an exception by calling its
    class with ``args``, which fails for ``DataFileError(path, problem)`` and breaks the
    whole pool).
    """

    def __reduce__(self) -> tuple[object, ...]:
        return (_rebuilt, (type(self), self.args, self.__dict__))


def _rebuilt(kind: type[PqsrError], args: tuple[object, ...], state: dict[str, object]) -> object:
    """``kind`` with ``args`` and attributes ``state``, without calling its ``__init__``."""
    error = kind.__new__(kind, *args)
    error.args = args
    error.__dict__.update(state)
    return error


class DataFileError(PqsrError, ValueError):
    """A file could not be read or does not hold what it should.

    Parameters
    ----------
    path : str or Path
        The file at fault; it is named at the start of the message.
    problem : str
        What is wrong with it, in words a user can act on.
    """

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class ParameterError(PqsrError, ValueError):
    """A parameter has a value it cannot take.

    The parameter's name is kept apart from the problem, so that the command line names the
    option a user typed (``min_table_area`` is ``--min-table-area``) while a Python caller
    reads the keyword it passed.

    Parameters
    ----------
    name : str
        The parameter, as a keyword (``min_table_area``).
    problem : str
        What is wrong, as it reads after the name (``"must be positive; got -1"``).

    Examples
    --------
    >>> str(ParameterError("voxel", "must be positive; got 0"))
    'voxel must be positive; got 0'
    """

    def __init__(self, name: str, problem: str) -> None:
        self.name = name
        self.problem = problem
        super().__init__(f"{name} {problem}")


class KnowledgeFileError(DataFileError):
    """A knowledge file is malformed, of another format version, or inconsistent."""


class PqsrWarning(UserWarning):
    """Something in the user's data was left out or changed; the command line prints it."""


class NotFittedError(PqsrError, ValueError, AttributeError):
    """A model was used before it was fitted or loaded (the same bases as scikit-learn's)."""


def some_of(names: Sequence[str], shown: int = 5) -> str:
    """The first ``shown`` names, comma-separated, and how many more: a message that names
    100,000 unknown ids stays one readable line.

    Examples
    --------
    >>> some_of(["a", "b"])
    'a, b'
    >>> some_of([str(i) for i in range(8)], shown=3)
    '0, 1, 2 and 5 more (8 in all)'
    """
    names = [str(n) for n in names]
    if len(names) <= shown:
        return ", ".join(names)
    return f"{', '.join(names[:shown])} and {len(names) - shown} more ({len(names)} in all)"
