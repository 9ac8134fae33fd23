"""The ``pqsr`` application: its global options, its commands, and the entry point.

Each group of commands lives in a module of its own (:mod:`~pqsr.cli.models`,
:mod:`~pqsr.cli.detect`, :mod:`~pqsr.cli.clouds`, :mod:`~pqsr.cli.experiments`,
:mod:`~pqsr.cli.studies`, :mod:`~pqsr.cli.simulation`, :mod:`~pqsr.cli.paper`); importing them
registers them on :data:`pqsr.cli.common.app`. Every command turns a
:class:`pqsr.errors.PqsrError` (or a bad value) into one line on stderr and exit status 2,
without a traceback.

The command modules carry their annotations as objects, not as postponed strings (no
``from __future__ import annotations``): typer reads every command's signature at each start,
and strings would be compiled and evaluated for every option of every command before even
``pqsr --help`` answers (``benchmarks/bench_cli.py`` times it).
"""

from typing import Annotated

import typer

from .._version import __version__
from . import clouds, data, detect, experiments, models, paper, simulation, studies  # noqa: F401
from .common import VERBOSE, app, say, tell

COMMAND_ORDER = (
    "train", "detect", "rerank", "calibrate", "where", "segment", "score-segments",
    "evaluate", "study", "study-detectors", "evaluate-where", "generate", "demo",
    "learn", "relations", "field", "train-perception",
)  # fmt: skip
"""How ``pqsr --help`` lists the commands within each panel: by task, most used first."""


def _name(command: typer.models.CommandInfo) -> str:
    callback = command.callback
    return command.name or (callback.__name__.replace("_", "-") if callback else "")


app.registered_commands.sort(key=lambda command: COMMAND_ORDER.index(_name(command)))


def _version(value: bool) -> None:
    if value:
        say(f"pqsr {__version__}")
        raise typer.Exit()


@app.callback()
def _options(
    verbose: Annotated[
        bool, typer.Option("--verbose/--quiet", help="List every annotation row left out.")
    ] = False,
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
    debug: Annotated[
        bool,
        typer.Option(
            "--debug", help="Show the traceback of an internal error (or set PQSR_DEBUG=1)."
        ),
    ] = False,
) -> None:
    """Context-aware object recognition with probabilistic qualitative spatial relations."""
    VERBOSE["on"] = verbose


def main() -> None:
    """Entry point of the ``pqsr`` console script.

    User errors are one line and exit status 2 (each command's own handler); Ctrl-C is
    "interrupted", status 130; SIGTERM is "terminated", status 143, and ends the command
    as Ctrl-C would, so a file being written is cleaned away and nothing half-written is
    left; any other exception is a bug: one line and status 70, or the traceback with
    ``--debug`` or ``PQSR_DEBUG=1``. The process keeps freed memory for its next arrays
    (:func:`pqsr.core.allocator.keep_freed_memory`).
    """
    import os
    import signal
    import sys

    from ..core.allocator import keep_freed_memory

    keep_freed_memory()

    debug = os.environ.get("PQSR_DEBUG") == "1" or "--debug" in sys.argv
    if "--debug" in sys.argv:
        sys.argv.remove("--debug")

    def terminated(signum: int, frame: object) -> None:
        raise Terminated

    signal.signal(signal.SIGTERM, terminated)
    try:
        code = app(standalone_mode=False)
    except Terminated:
        tell("terminated")
        sys.exit(143)
    except KeyboardInterrupt:
        tell("interrupted")
        sys.exit(130)
    except typer.Exit as done:
        sys.exit(done.exit_code)
    except Exception as error:  # the last guard: a bug, told in one line
        if type(error).__name__ == "Abort":  # Ctrl-C as the command-line library reports it
            tell("interrupted")
            sys.exit(130)
        if callable(getattr(error, "show", None)) and hasattr(error, "exit_code"):
            tell(usage_line(error))  # a usage error: one line, as pqsr's own
            sys.exit(error.exit_code)
        if debug:
            raise
        tell(
            f"internal error: {type(error).__name__}: {error} — a bug in pqsr; rerun with "
            "--debug (or PQSR_DEBUG=1) for the traceback, and please report it"
        )
        sys.exit(70)
    if code == 130:  # the command-line library's answer to Ctrl-C in a command, unsaid
        tell("interrupted")
    sys.exit(code if isinstance(code, int) else 0)


def usage_line(error: Exception) -> str:
    """A usage error of the command-line library (an option mistyped, missing or unknown) as
    pqsr's one line, ``error: --OPTION: problem (see 'pqsr COMMAND --help')``, instead of the
    library's framed box of several lines.

    Examples
    --------
    >>> import typer
    >>> usage_line(typer.BadParameter("'x' is not a valid integer.", param_hint="--seed"))
    "error: --seed: 'x' is not a valid integer"
    """
    context = getattr(error, "ctx", None)
    path = getattr(context, "command_path", "") or "pqsr"
    see = f" (see '{path} --help')" if context is not None else ""
    param = getattr(error, "param", None)
    opts = [o for o in getattr(param, "opts", ()) if o.startswith("--")]
    hint = getattr(error, "param_hint", None)
    if not opts and isinstance(hint, str) and hint.startswith("--"):
        opts = [hint]
    name = max(opts, key=len) if opts else getattr(error, "option_name", None)
    message = str(getattr(error, "message", "") or error).rstrip(".")
    kind = type(error).__name__
    if kind == "MissingParameter" and name:
        return f"error: {name}: missing{see}"
    if kind == "NoSuchOption" and name:
        return f"error: {name}: no such option{see}"
    if kind in ("BadParameter", "BadOptionUsage") and name:
        return f"error: {name}: {message}{see}"
    format_message = getattr(error, "format_message", None)
    text = str(format_message() if callable(format_message) else error).rstrip(".")
    return f"error: {text}{see}"


class Terminated(BaseException):
    """SIGTERM, raised where the command is: a BaseException, so that no ``except
    Exception`` on the way takes it for an error to go on from, and every ``finally`` (and
    the atomic writes' clean-up) runs."""


if __name__ == "__main__":
    main()
