"""Hot loops that numba compiles, taken only once they pay for numba's load (the ``fast`` extra).

A few passes of pqsr are written twice: as whole-array numpy operations, and as one plain
Python loop in the same arithmetic and order (so the same numbers), which `numba
<https://numba.pydata.org>`_ compiles where it is installed (``pip install "pqsr[fast]"``).
Compiled, such a loop keeps each element's numbers in registers where numpy reads and writes
whole arrays a few dozen times. But numba's import and the cached machine code's load cost
each process time (and the first compilation on a fresh install more, once;
numba caches the code beside the module, or in its user cache where that is not writable),
more than a single command on one scene or one frame would save.

:class:`CompiledLoop` decides, as one rents skis until the rent has cost a few times their
price: the numpy version counts its work (:meth:`CompiledLoop.count`) until it reaches the
loop's break-even, about four times the load's worth, and from then on the process uses the
compiled loop. The price is numba's import and the loop's own cached code; a process pays the
import once, so once numba is imported (by another loop, or by the program) a loop whose own
code is a small part of its price is taken after that part of its break-even
(``own_share``): the segmentation's loops load in some 25 ms each against numba's 130-280 ms,
so a process segmenting frame after frame takes every one of them within a few hundred
frames of the first, rather than thousands. ``PQSR_COMPILED=1`` in the environment takes it
at once, ``PQSR_COMPILED=0`` never, ``auto`` (or unset) by the rule; any other value is
warned of once and taken as ``auto``. Without numba, numpy runs as before. The choice is
made by counted work, not by measured time, so that a run's numbers never depend on how busy
the machine was.
"""

from __future__ import annotations

import os
import sys
import threading
import warnings
from collections.abc import Callable
from typing import Generic, TypeVar, cast

from ..errors import PqsrWarning

Loop = TypeVar("Loop", bound=Callable[..., None])


class CompiledLoop(Generic[Loop]):
    """A plain-Python loop, compiled by numba on demand and taken by the rule above.

    Parameters
    ----------
    function : callable
        The loop, written so that numba compiles it in nopython mode; it writes its results
        into arrays it is given and returns None.
    break_even : int
        Units of the numpy version's work (:meth:`count`) after which the compiled loop is
        taken in the automatic mode.
    own_share : float
        The share of the break-even that is the loop's own load, in (0, 1]: once numba is
        imported, the loop is taken after ``own_share * break_even`` units.
    """

    def __init__(self, function: Loop, break_even: int, own_share: float = 1.0) -> None:
        if not 0.0 < own_share <= 1.0:
            raise ValueError(f"own_share must be in (0, 1], not {own_share}")
        self.function, self.break_even, self.own_share = function, break_even, own_share
        self._lock = threading.Lock()
        self._compiled: list[Loop | None] = []  # empty: not tried; [None]: no numba
        self._numpy_work = 0

    def compiled(self) -> Loop | None:
        """The compiled loop (numba's dispatcher, made once a process), or None without numba
        or with ``PQSR_COMPILED=0``."""
        if mode() == "0":
            return None
        with self._lock:
            if not self._compiled:
                self._compiled.append(_jit(self.function))
            return self._compiled[0]

    def chosen(self) -> Loop | None:
        """The compiled loop if it is to be used now, else None for the numpy version."""
        switch = mode()
        if switch == "0":
            return None
        with self._lock:
            if self._compiled:  # made (or known not to be had)
                return self._compiled[0]
            if switch != "1" and self._numpy_work < self.threshold():
                return None
        return self.compiled()

    def threshold(self) -> float:
        """The numpy work after which the automatic mode takes the loop: its break-even, or its
        own share of it once numba is imported (:func:`numba_imported`)."""
        return self.break_even * (self.own_share if numba_imported() else 1.0)

    def count(self, work: int) -> None:
        """Count work the numpy version did, towards :meth:`chosen`."""
        with self._lock:
            self._numpy_work += work

    def chosen_for(self, work: int) -> Loop | None:
        """:meth:`chosen` for a call of ``work`` units: the compiled loop, or None after
        counting the work the numpy version is about to do."""
        compiled = self.chosen()
        if compiled is None:
            self.count(work)
        return compiled

    def reset(self) -> None:
        """Forget the counted work and the compiled loop (for tests of the rule)."""
        with self._lock:
            self._compiled.clear()
            self._numpy_work = 0


SMALL_LOOP_SHARE = 1 / 6
"""The own share (:class:`CompiledLoop`'s ``own_share``) of a small loop's break-even: a
segmentation loop's cached code loads in some 25 ms, numba's import takes 130-280 ms
(docs/results.md, "Segmentation on labelled Kinect clouds"), so its own load is a sixth of
its price at most. The relations' kernel, whose code loads in about 330 ms, keeps its
whole break-even."""


def numba_imported() -> bool:
    """Whether this process has imported numba: its import, the larger part of a loop's
    load, is then paid."""
    return "numba" in sys.modules


MODES = ("0", "1", "auto")
"""The values of ``PQSR_COMPILED``: never, at once, by the rule (unset is ``auto``)."""

_warned: set[str] = set()


def mode() -> str:
    """``PQSR_COMPILED`` as one of :data:`MODES`: unset is ``auto``, and so is a value that is
    none of them, after a warning (once a value per process) that names it."""
    value = os.environ.get("PQSR_COMPILED", "auto").strip().lower() or "auto"
    if value in MODES:
        return value
    if value not in _warned:
        _warned.add(value)
        warnings.warn(
            f"PQSR_COMPILED={value!r} is none of 0, 1 or auto: compiled loops are taken "
            "automatically, once they pay for numba's load",
            PqsrWarning,
            stacklevel=3,
        )
    return "auto"


def _jit(function: Loop) -> Loop | None:
    """numba's dispatcher of ``function``: it compiles each argument type on its first call
    and keeps the code in its cache for the next process."""
    try:
        import numba
    except (ImportError, OSError):  # not installed, or a numba that does not fit this numpy
        return None

    def jit(cache: bool) -> Loop:
        compiled = numba.njit(
            function, cache=cache, nogil=True, boundscheck=False, error_model="numpy"
        )
        return cast("Loop", compiled)

    try:
        return jit(cache=True)
    except RuntimeError:  # no folder to cache in: compile for each process alone
        return jit(cache=False)
