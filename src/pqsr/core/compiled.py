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
compiled loop. The price is mostly paid once a process: numba's import and the start of its
machine-code runtime on the first compiled call, some 0.4 s, against 5-10 ms for each
further loop's cached code (:data:`LOADED_SHARE`). So once a process has taken one
compiled loop, every other is taken after its ``own_share`` of its break-even: a process
segmenting frame after frame takes all of the segmentation's loops within a few hundred frames
of the first, rather than thousands, and one that segments and re-ranks takes the relations'
kernel sooner too. ``PQSR_COMPILED=1`` in the environment takes it
at once, ``PQSR_COMPILED=0`` never, ``auto`` (or unset) by the rule; any other value is
warned of once and taken as ``auto``. Without numba, numpy runs as before. The choice is
made by counted work, not by measured time, so that a run's numbers never depend on how busy
the machine was.
"""

from __future__ import annotations

import os
import threading
import warnings
from collections.abc import Callable
from typing import Generic, TypeVar, cast

from ..errors import PqsrWarning

Loop = TypeVar("Loop", bound=Callable[..., None])

LOADED_SHARE = 1 / 6
"""A loop's own share of its break-even (:class:`CompiledLoop`'s ``own_share``). The first
compiled loop of a process pays 0.4-0.45 s: numba's import (0.11-0.17 s) and the start of its
runtime with that loop's code (some 0.27 s); each further loop's cached code then loads in
5-10 ms (the segmentation's nine in 50-60 ms after the relations' kernel, the kernel in 7-10
ms after them: ``python benchmarks/bench_compiled_switch.py --loads``), a fortieth of the
price or less. A sixth leaves that a wide margin."""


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
        The share of the break-even that is the loop's own load, in (0, 1]: once the process
        has taken a compiled loop (:func:`numba_started`), this one is taken after
        ``own_share * break_even`` units.
    """

    def __init__(self, function: Loop, break_even: int, own_share: float = LOADED_SHARE) -> None:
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
                if self._compiled[0] is not None:  # to be called now: numba's start is paid
                    _started.append(True)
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
        own share of it once the process has taken a compiled loop (:func:`numba_started`)."""
        return self.break_even * (self.own_share if numba_started() else 1.0)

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


_started: list[bool] = []  # a True once any loop's compiled code was made in this process


def numba_started() -> bool:
    """Whether this process has taken a compiled loop: numba's import and its runtime's start,
    most of any loop's load, are then paid."""
    return bool(_started)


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
