"""Exceptions raised by pqsr.

Every error a user can cause with bad input is a :class:`PqsrError`; the command-line
interface turns it into one line on stderr and a non-zero exit status.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path


class PqsrError(Exception):
    """Base class of every error pqsr raises on purpose."""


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
