"""The checks of options that several commands share, run while the options are parsed:
before any work or output, each refusal one line ``error: --OPTION: problem``, status 2."""

from __future__ import annotations

import typer


def refuse(option: str, problem: str) -> typer.Exit:
    """``error: OPTION: problem`` on stderr; raise what this returns to exit with status 2."""
    from .common import tell

    tell(f"error: {option}: {problem}")
    return typer.Exit(2)


def workers(value: int) -> int:
    """``--workers``, checked while the options are parsed, before any work or output: at
    least 1, and at most this machine's cores (``PQSR_MAX_WORKERS`` raises the cap, say for
    a remote ``--scheduler``), for every worker is a process holding a model."""
    import os

    cores = os.cpu_count() or 1
    cap = os.environ.get("PQSR_MAX_WORKERS", "")
    allowed = int(cap) if cap.isdigit() and int(cap) > 0 else cores
    if value < 1:
        raise refuse("--workers", f"must be at least 1; got {value}")
    if value > allowed:
        raise refuse(
            "--workers",
            f"{value} is more than the {allowed} this machine allows ({cores} cores); "
            "set PQSR_MAX_WORKERS to allow more",
        )
    return value


def seconds(param: typer.CallbackParam, value: float | None) -> float | None:
    """``--start``/``--end``: a finite number of seconds, not negative (or not given)."""
    import math

    if value is not None and not (math.isfinite(value) and value >= 0):
        raise refuse(f"--{param.name}", f"must be a finite number of seconds >= 0; got {value}")
    return value


def not_negative(param: typer.CallbackParam, value: int) -> int:
    """An option that counts something: 0 or more."""
    if value < 0:
        raise refuse(f"--{param.name}", f"must be 0 or more; got {value}")
    return value


def cell_size(value: float) -> float:
    """``--resolution``: a cell size that is a positive, finite number of metres."""
    import math

    if not (math.isfinite(value) and value > 0):
        raise refuse("--resolution", f"must be a positive number of metres; got {value}")
    return value
