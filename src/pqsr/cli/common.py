"""What every command shares: the application, the consoles, user errors, outputs, options.

The library is imported inside each command, so that ``pqsr --help`` does not pay for numpy,
SciPy or scikit-learn; this module imports only typer, rich and :mod:`pqsr.defaults`.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, TypeVar

import typer
from rich.console import Console

from .checks import cell_size, not_negative, seconds, workers

if TYPE_CHECKING:
    from rich.progress import Progress

    from ..core.scene import Scene

app = typer.Typer(
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    help="Context-aware object recognition with probabilistic qualitative spatial relations.",
)
console = Console()
if not console.is_terminal:
    console = Console(width=140)  # piped output: wide enough that no table truncates
errors = Console(stderr=True)

RECOGNISE = "Recognise objects"
PAPER = "The paper's workflow (knowledge and perception files)"
EXPERIMENTS = "Experiments"
"""The panels of ``pqsr --help``, by task."""

VERBOSE = {"on": False}
"""Set by ``pqsr --verbose``: every dropped annotation row is listed, not only counted."""

F = TypeVar("F", bound=Callable[..., Any])


def user_errors(command: F) -> F:
    """Run a command; report user errors as one line on stderr and exit 2."""

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        from ..errors import ParameterError, PqsrError

        try:
            return command(*args, **kwargs)
        except ParameterError as error:
            tell(f"error: {option_named(command, error.name)}: {error.problem}")
            raise typer.Exit(2) from None
        except (PqsrError, ValueError) as error:
            tell(f"error: {error}")
            raise typer.Exit(2) from None

    return wrapper  # type: ignore[return-value]


def option_named(command: Callable[..., Any], name: str) -> str:
    """``command``'s option for the library's parameter ``name``, read from the command's
    signature (``min_table_area`` is ``--min-table-area``, ``class_name`` is ``--class`` where
    declared so, a count ``n_scenes`` is ``--scenes``, an argument ``NAME``); ``name`` itself
    when the command has no such parameter."""
    import inspect
    from typing import get_args

    parameters = inspect.signature(command).parameters
    # A library's count n_scenes is the command's --scenes.
    parameter = parameters.get(name) or parameters.get(name.removeprefix("n_"))
    if parameter is None:
        return name
    for info in get_args(parameter.annotation)[1:]:
        if isinstance(info, typer.models.ArgumentInfo):
            return name.upper()  # as --help shows an argument
        if isinstance(info, typer.models.OptionInfo):
            # Inside Annotated, typer takes Option's first argument (its default) as a name.
            names = [info.default, *(info.param_decls or ())]
            declared = [  # a flag "--calibrate/--no-calibrate" is named by its first half
                d.split("/")[0] for d in names if isinstance(d, str) and d.startswith("--")
            ]
            return max(declared, key=len) if declared else "--" + name.replace("_", "-")
    return name


def progress_bar(*columns: Any, show: bool = True) -> Progress:
    """A transient progress bar on stderr, drawn only on a terminal (and when ``show``):
    piped or logged, a bar is noise, and its end a stray blank line before an error."""
    from rich.progress import Progress

    return Progress(
        *columns, console=errors, transient=True, disable=not (show and errors.is_terminal)
    )


def tell(text: str) -> None:
    """One line on stderr, as written (no markup, no wrapping)."""
    errors.print(text, highlight=False, markup=False, soft_wrap=True)


def say(text: str) -> None:
    """One line on stdout, as written."""
    console.print(text, highlight=False, markup=False, soft_wrap=True)


def say_wrote(*paths: Path | None) -> None:
    """``wrote A and B``: every file a command wrote (None: an output not asked for)."""
    say(f"wrote {' and '.join(str(p) for p in paths if p is not None)}")


def outputs(paths: Sequence[Path | None], inputs: Sequence[Path | None]) -> None:
    """Check every input exists and every output can be written, before any work or any
    heavy import: a mistyped path is refused at once, not after seconds of loading numerical
    libraries (see :func:`pqsr.io.atomic.check_outputs`)."""
    from ..errors import DataFileError
    from ..io.atomic import check_outputs

    for source in inputs:
        if source is not None and not source.exists():
            from ..io.datasets import data_set_of

            name = data_set_of(source)
            hint = f" (a file of the public {name} data set: `pqsr data` says how to get it)"
            raise DataFileError(source, "no such file or folder" + (hint if name else ""))
    check_outputs(list(paths), list(inputs))


def folder_output(folder: Path) -> None:
    """A folder to write into: it may exist (as a folder); its parent must."""
    from ..errors import DataFileError

    if folder.exists() and not folder.is_dir():
        raise DataFileError(folder, "is a file, not a folder to write into")
    parent = folder.parent if str(folder.parent) else Path(".")
    if not folder.exists() and not parent.is_dir():
        raise DataFileError(folder, f"folder {parent} does not exist")


@contextmanager
def warnings_printed() -> Iterator[Callable[[], None]]:
    """pqsr's warnings (data left out or changed) on stderr, one line each; dropped annotation
    rows as one summary line unless ``--verbose``. They are printed when the block ends, or
    earlier by calling what it yields (say, once the data is read and the long work starts)."""
    from ..errors import PqsrWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PqsrWarning)

        def flush() -> None:
            _print_warnings(list(caught))
            caught.clear()

        yield flush
    _print_warnings(caught)


def _print_warnings(caught: list[warnings.WarningMessage]) -> None:
    from ..errors import PqsrWarning
    from ..io.annotations import AnnotationWarning

    dropped = [w for w in caught if issubclass(w.category, AnnotationWarning)]
    for warning in caught:
        if issubclass(warning.category, AnnotationWarning) and not VERBOSE["on"]:
            continue
        if issubclass(warning.category, PqsrWarning):
            tell(f"warning: {warning.message}")
        else:
            warnings.warn_explicit(
                warning.message, warning.category, warning.filename, warning.lineno
            )
    if dropped and not VERBOSE["on"]:
        tell(
            f"warning: left out {len(dropped)} annotation row(s) with impossible values "
            "(pqsr --verbose ... lists them)"
        )


def class_map_of(path: Path | None) -> dict[str, str] | None:
    """The class map file's merges, or None."""
    from ..io.annotations import load_class_map

    return load_class_map(path) if path is not None else None


def scenes_of(paths: Sequence[Path], class_map: Path | None) -> list[Scene]:
    """Load scenes; annotation warnings become one line each on stderr."""
    from ..io.annotations import load_scenes

    with warnings_printed():
        return load_scenes(list(paths), class_map=class_map_of(class_map))


def one_scene(path: Path, scene_id: str | None, class_map: Path | None = None) -> Scene:
    """One scene of a file: the only one, or the one named by ``--scene-id``."""
    from ..io.annotations import choose_scene

    return choose_scene(scenes_of([path], class_map), path, scene_id)


def names(text: str | None, option: str = "--classes") -> list[str] | None:
    """Comma-separated names, or None when the option was not given."""
    if text is None:
        return None
    found = [n.strip() for n in text.split(",") if n.strip()]
    if not found:
        raise ValueError(f"{option}: needs at least one name")
    return found


def class_choice(text: str) -> Sequence[str] | str:
    """``--classes``: ``paper``, ``all`` or a comma-separated list."""
    return text if text in ("paper", "all") else names(text) or []


def paths(values: Sequence[str] | None) -> list[Path]:
    """Paths from repeated options, each of which may also be comma-separated."""
    return [Path(p) for value in values or [] for p in value.split(",") if p.strip()]


def joint_params(joint: str | None) -> dict[str, str]:
    """``--joint`` as model parameters (every model takes it)."""
    if joint is None:
        return {}
    from ..context.joint import JOINT_METHODS

    if joint not in JOINT_METHODS:
        raise ValueError(f"--joint: must be one of {', '.join(JOINT_METHODS)}; got {joint!r}")
    return {"joint": joint}


def on_off(value: str, option: str) -> bool:
    """An ``on``/``off`` option."""
    if value not in ("on", "off"):
        raise ValueError(f"{option} must be 'on' or 'off'; got {value!r}")
    return value == "on"


ResolutionOption = Annotated[
    float,
    typer.Option(help="Cell size (m); a grid holds at most 4 million.", callback=cell_size),
]
StartOption = Annotated[
    float | None,
    typer.Option(help="Bags: from this many seconds after the bag starts.", callback=seconds),
]
EndOption = Annotated[
    float | None, typer.Option(help="Bags: up to this many seconds.", callback=seconds)
]
WorkersOption = Annotated[
    int,
    typer.Option(
        help="Processes on this machine (the model is loaded once in each); at most its "
        "cores unless PQSR_MAX_WORKERS allows more.",
        callback=workers,
    ),
]
SchedulerOption = Annotated[
    str | None,
    typer.Option(
        help="A Dask scheduler address (tcp://host:8786), or 'local' for a "
        "LocalCluster of --workers processes (needs pqsr\\[dask])."
    ),
]
ClassMapOption = Annotated[
    Path | None,
    typer.Option("--class-map", help="JSON file mapping annotated class names to merged ones."),
]
UpOption = Annotated[
    str,
    typer.Option(
        help="The cloud's up direction, x,y,z, or 'auto': found from the cloud (the "
        "dominant plane orientation facing the sensor), at any camera tilt."
    ),
]
SeedOption = Annotated[int, typer.Option(help="Seed of the plane RANSAC.", callback=not_negative)]
ColourOption = Annotated[
    str,
    typer.Option(
        help="RGB distance within which a voxel joins a region, or 'none': parts by "
        "geometry alone (textured objects, shaded faces)."
    ),
]
TableAreaOption = Annotated[
    float, typer.Option(help="Smallest table top (m²), as its rectangle; less for close-ups.")
]
PaperOption = Annotated[
    bool,
    typer.Option("--paper/--no-paper", help="Relations exactly as the paper (reference scale)."),
]
JointOption = Annotated[
    str | None,
    typer.Option(
        help="Label each scene at once: 'anneal' (simulated annealing; the metric "
        "model's default), 'icm', 'exact' (small scenes; larger are annealed), or "
        "'none' (each object alone; the paper's and the learned model's default)."
    ),
]
ModelFileOption = Annotated[
    Path | None, typer.Option("--model", help="Model file from `pqsr train` (any model).")
]
SceneIdOption = Annotated[str | None, typer.Option(help="Which scene of a bundle.")]
GroupOption = Annotated[str, typer.Option(help="Regex whose first group names a scene's desk.")]
ClassesOption = Annotated[
    str, typer.Option(help="'paper' (the six classes) or a comma-separated list.")
]
MinCountOption = Annotated[
    int | None, typer.Option(help="Every class with at least this many training objects.")
]
OthersOption = Annotated[
    str, typer.Option(help="Objects of other classes: 'drop' or keep as 'reference'.")
]
NoiseOption = Annotated[float, typer.Option(help="Box front end noise (m).")]
UnknownQuantileOption = Annotated[
    float, typer.Option(help="Share of known objects the Unknown threshold may reject.")
]
