"""Freed memory kept for the next arrays: how the ``pqsr`` command sets up C's allocator.

The pipeline's whole-image passes (:mod:`pqsr.segmentation.surfaces`: normals, folds, the
neighbour graph) make hundreds of temporary arrays of a few hundred kilobytes to a few
megabytes for every frame. By default glibc's allocator hands the freed top of its heap back
to the system as soon as more than a few megabytes lie free there, and serves larger arrays
by mapping fresh memory; every such array then costs the system's fresh zeroed pages, one
page fault each 4 kB, before any arithmetic on it. Told to keep what is freed, the next
frame's arrays reuse the same pages. ``benchmarks/bench_pipeline.py --allocator system``
times the pipeline without this setting, beside the default that the ``pqsr`` command uses
(``docs/results.md``, "Segmentation on labelled Kinect clouds").

What is kept is bounded: at most :data:`KEPT_FREED` bytes, and at most a quarter of the
memory at hand (:func:`pqsr.core.memory.memory_at_hand`) so that under an address-space limit
(``ulimit -v``) kept memory never takes the room a later array needs. Arrays of more than
:data:`MAPPED_FROM` bytes are still mapped and unmapped on their own. It changes no result,
only where memory comes from. A program that uses the library in a long-running process (a
robot's node) may call :func:`keep_freed_memory` once at its start, as ``pqsr`` does.
"""

from __future__ import annotations

import ctypes
import os

from .memory import memory_at_hand

KEPT_FREED = 256 << 20
"""Most bytes of freed memory the allocator keeps at the top of its heap (256 MiB)."""

MAPPED_FROM = 32 << 20
"""Arrays of more bytes than this (32 MiB, glibc's largest threshold) are mapped on their own."""

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)
_LARGEST_INT = 2**31 - 1


def _glibc() -> bool:
    """Whether this process runs on GNU libc (asked of the C library, not read from files)."""
    try:
        return os.confstr("CS_GNU_LIBC_VERSION") is not None
    except (ValueError, OSError, AttributeError):  # not a name this system knows
        return False


def keep_freed_memory(at_most: int = KEPT_FREED) -> bool:
    """Tell glibc's allocator to keep up to ``at_most`` freed bytes for the next allocations
    (see the module docstring).

    Parameters
    ----------
    at_most : int, default :data:`KEPT_FREED`
        Bytes; lowered to a quarter of the memory at hand.

    Returns
    -------
    bool
        Whether the setting was made: False where the C library is not glibc, or where
        ``at_most`` (so lowered) is no more than :data:`MAPPED_FROM`.

    Raises
    ------
    ValueError
        For a negative ``at_most``.
    """
    if at_most < 0:
        raise ValueError(f"at_most must be a number of bytes, 0 or more; got {at_most}")
    if not _glibc():
        return False
    kept = min(int(at_most), memory_at_hand() // 4, _LARGEST_INT)  # mallopt takes a C int
    if kept <= MAPPED_FROM:  # too little room to keep the arrays worth keeping
        return False
    try:
        libc = ctypes.CDLL(None)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    # the mapping threshold first: setting either fixes both, no longer adjusted by glibc
    return bool(mallopt(_M_MMAP_THRESHOLD, MAPPED_FROM)) and bool(mallopt(_M_TRIM_THRESHOLD, kept))
