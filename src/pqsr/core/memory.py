"""The memory and disk at hand, so that the size an option implies is checked before any of it
is allocated or written.

A count a user types (``--annotated 10**9`` desks, ``--scenes 10**7`` clouds) asks for memory
or disk in proportion; allocating first would end in ``MemoryError`` (or the kernel's OOM
killer) hours in, or fill the disk. Each check here compares an estimate of what is needed
with what the machine has now, and refuses, naming the option, when it cannot fit.

Memory at hand is the least of the memory the kernel says is available (``MemAvailable``)
and what the address-space limit (``ulimit -v``, as clusters and containers set) leaves
above what this process already maps.
"""

from __future__ import annotations

import resource
import shutil
from pathlib import Path

from ..errors import ParameterError


def memory_at_hand() -> int:
    """Bytes this process may still allocate: the available memory, or less where its
    address-space limit leaves less (either unknown or unlimited, the other bounds it)."""
    bounds = []
    try:
        with open("/proc/meminfo", encoding="ascii") as info:
            for line in info:
                if line.startswith("MemAvailable:"):
                    bounds.append(int(line.split()[1]) * 1024)
                    break
    except OSError:  # not Linux: no figure, no bound
        pass
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        bounds.append(max(0, soft - _mapped()))
    return min(bounds) if bounds else 1 << 62


def _mapped() -> int:
    """Bytes of address space this process maps now (``VmSize``), 0 where unknown."""
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def disk_at_hand(folder: str | Path) -> int:
    """Free bytes on the file system that holds ``folder`` (or its nearest existing parent)."""
    place = Path(folder).absolute()
    while not place.exists() and place != place.parent:
        place = place.parent
    return shutil.disk_usage(place).free


def refuse_beyond(name: str, what: str, needed: float, at_hand: int, where: str) -> None:
    """Refuse parameter ``name`` when ``needed`` bytes exceed ``at_hand`` (of ``where``:
    "memory" or "disk").

    Raises
    ------
    ParameterError
        ``"<name> <what> need about <needed>, more than the <at_hand> of <where> at hand"``.

    Examples
    --------
    >>> refuse_beyond("scenes", "10 scenes", 2e9, 10**9, "disk")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    pqsr.errors.ParameterError: scenes 10 scenes need about 2.0 GB, more than the 1.0 GB of ...
    """
    if needed > at_hand:
        raise ParameterError(
            name,
            f"{what} need about {_size(needed)}, more than the {_size(at_hand)} of {where} at hand",
        )


def _size(nbytes: float) -> str:
    """Bytes in a unit a reader takes in at a glance (decimal, as disks are sold)."""
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if nbytes >= scale:
            return f"{nbytes / scale:.1f} {unit}"
    return f"{nbytes / 1e3:.1f} kB"
