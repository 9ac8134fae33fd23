"""The ``pqsr`` command line: each command parses its options, calls the library, prints.

The flow of the program lives in the library (:mod:`pqsr.perception.segmented_cloud` for clouds,
:mod:`pqsr.evaluation.runs` and :mod:`pqsr.sim.demo` for experiments); what is printed lives in
:mod:`pqsr.cli.tables`. The library is imported inside each command, so that ``pqsr --help``
does not pay for numpy, SciPy or scikit-learn.

Every command turns a :class:`pqsr.errors.PqsrError` (or a bad value) into one line on stderr
and exit status 2, without a traceback.
"""

from __future__ import annotations

import functools
import os
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, TypeVar

import typer
from rich.console import Console

if TYPE_CHECKING:
    from ..core.scene import Scene
    from ..segmentation.plane import SegmentationParams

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

DEFAULT_GROUP = r"^([^_]+)"  # pqsr.core.scene.DEFAULT_GROUP, repeated so --help needs no numpy
DEFAULT_NOISE = 0.01  # pqsr.perception.features.DEFAULT_NOISE
DEFAULT_MODEL = "learned"  # pqsr.models.registry.DEFAULT_MODEL

F = TypeVar("F", bound=Callable[..., Any])


def _user_errors(command: F) -> F:
    """Run a command; report user errors as one line and exit 2."""

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        from ..errors import PqsrError

        try:
            return command(*args, **kwargs)
        except (PqsrError, ValueError) as error:
            errors.print(f"error: {error}", highlight=False, markup=False, soft_wrap=True)
            raise typer.Exit(2) from None

    return wrapper  # type: ignore[return-value]


def _outputs(outputs: list, inputs: list) -> None:
    """Check every output before any work (see :func:`pqsr.io.atomic.check_outputs`)."""
    from ..io.atomic import check_outputs

    check_outputs(outputs, inputs)


def _folder_output(folder: Path) -> None:
    """A folder to write into: it may exist (as a folder); its parent must."""
    from ..errors import DataFileError

    if folder.exists() and not folder.is_dir():
        raise DataFileError(folder, "is a file, not a folder to write into")
    parent = folder.parent if str(folder.parent) else Path(".")
    if not folder.exists() and not parent.is_dir():
        raise DataFileError(folder, f"folder {parent} does not exist")


def _say(text: str) -> None:
    console.print(text, highlight=False, markup=False)


WorkersOption = Annotated[
    int, typer.Option(help="Processes on this machine (the model is loaded once in each).")
]
SchedulerOption = Annotated[
    str | None,
    typer.Option(
        help="A Dask scheduler address (tcp://host:8786), or 'local' for a "
        "LocalCluster of --workers processes (needs pqsr[dask])."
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
SeedOption = Annotated[int, typer.Option(help="Seed of the plane RANSAC.")]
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


VERBOSE = {"on": False}
"""Set by ``pqsr --verbose``: every dropped annotation row is listed, not only counted."""


@app.callback()
def _options(
    verbose: Annotated[
        bool, typer.Option("--verbose/--quiet", help="List every annotation row left out.")
    ] = False,
) -> None:
    """Context-aware object recognition with probabilistic qualitative spatial relations."""
    VERBOSE["on"] = verbose


@contextmanager
def _warnings_printed() -> Iterator[None]:
    """pqsr's warnings (data left out or changed) on stderr, one line each; dropped annotation
    rows as one summary line unless ``--verbose``."""
    from ..errors import PqsrWarning
    from ..io.annotations import AnnotationWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PqsrWarning)
        yield
    dropped = [w for w in caught if issubclass(w.category, AnnotationWarning)]
    for warning in caught:
        if issubclass(warning.category, AnnotationWarning) and not VERBOSE["on"]:
            continue
        if issubclass(warning.category, PqsrWarning):
            errors.print(
                f"warning: {warning.message}", highlight=False, markup=False, soft_wrap=True
            )
        else:
            warnings.warn_explicit(
                warning.message, warning.category, warning.filename, warning.lineno
            )
    if dropped and not VERBOSE["on"]:
        errors.print(
            f"warning: left out {len(dropped)} annotation row(s) with impossible values "
            "(pqsr --verbose ... lists them)",
            highlight=False,
            markup=False,
            soft_wrap=True,
        )


def _scenes(paths: list[Path], class_map: Path | None) -> list[Scene]:
    """Load scenes; annotation warnings become one line each on stderr."""
    from ..io.annotations import load_scenes

    with _warnings_printed():
        return load_scenes(paths, class_map=_class_map(class_map))


def _class_map(path: Path | None) -> dict[str, str] | None:
    from ..io.annotations import load_class_map

    return load_class_map(path) if path is not None else None


def _one_scene(path: Path, scene_id: str | None, class_map: Path | None = None) -> Scene:
    from ..io.annotations import choose_scene

    return choose_scene(_scenes([path], class_map), path, scene_id)


def _names(text: str | None, option: str = "--classes") -> list[str] | None:
    if text is None:
        return None
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ValueError(f"{option} needs at least one name")
    return names


def _paths(values: list[str] | None) -> list[Path]:
    """Paths from repeated options, each of which may also be comma-separated."""
    return [Path(p) for value in values or [] for p in value.split(",") if p.strip()]


def _segmentation_params(
    up: str, colour_tolerance: str = "60", min_table_area: float = 0.1
) -> SegmentationParams:
    from ..segmentation.plane import SegmentationParams

    if colour_tolerance.strip().lower() == "none":
        colour: float | None = None
    else:
        try:
            colour = float(colour_tolerance)
        except ValueError:
            raise ValueError(
                f"--colour-tolerance must be a number or 'none'; got {colour_tolerance!r}"
            ) from None
        if not colour > 0:
            raise ValueError(f"--colour-tolerance must be positive; got {colour_tolerance!r}")
    if not 0 < min_table_area < 1e4:
        raise ValueError(f"--min-table-area must be a positive area (m²); got {min_table_area}")
    extra = {"colour_tolerance": colour, "min_table_area": float(min_table_area)}
    if up.strip().lower() == "auto":
        return SegmentationParams(up=None, **extra)  # type: ignore[arg-type]
    try:
        vector = tuple(float(v) for v in up.split(","))
    except ValueError:
        raise ValueError(f"--up must be three comma-separated numbers; got {up!r}") from None
    if len(vector) != 3:
        raise ValueError(f"--up must be three comma-separated numbers; got {up!r}")
    return SegmentationParams(up=vector, **extra)  # type: ignore[arg-type]


@app.command()
@_user_errors
def learn(
    scenes: Annotated[list[Path], typer.Argument(help="KTH JSON bundles, XML files or folders.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Knowledge file to write (JSON).")],
    classes: Annotated[
        str | None, typer.Option(help="Comma-separated classes to learn (default: all seen).")
    ] = None,
    denominator: Annotated[
        str, typer.Option(help="'targets' (Eq. 15 as printed) or 'pairs' (mean over pairs).")
    ] = "targets",
    smoothing: Annotated[float, typer.Option(help="Added to every learned value.")] = 1e-3,
    paper: PaperOption = False,
    top: Annotated[int, typer.Option(help="Rows per relation in the summary.")] = 3,
    min_count: Annotated[
        int, typer.Option(help="Summary shows only classes with at least this many objects.")
    ] = 20,
    with_table: Annotated[
        bool,
        typer.Option("--with-table/--no-table", help="Show pairs with the Table in the summary."),
    ] = False,
    class_map: ClassMapOption = None,
) -> None:
    """Learn spatial knowledge f(r, a, b) from labelled scenes and write it to a file."""
    _outputs([out], [*scenes, class_map])
    from ..relations.knowledge import SpatialKnowledge
    from ..relations.qualitative import RelationParams
    from .tables import knowledge_summary

    loaded = _scenes(scenes, class_map)
    model = SpatialKnowledge(
        classes=_names(classes),
        relation_params=RelationParams.paper() if paper else RelationParams(),
        denominator=denominator,  # type: ignore[arg-type]
        smoothing=smoothing,
    )
    start = time.perf_counter()
    model.fit(loaded)
    elapsed = time.perf_counter() - start
    model.save(out)
    knowledge_summary(console, model, sum(len(s) for s in loaded), top, min_count, with_table)
    _say(f"learned from {len(loaded)} scenes in {elapsed * 1000:.0f} ms; wrote {out}")


@app.command()
@_user_errors
def relations(
    scene: Annotated[
        Path, typer.Argument(help="A KTH XML file, or a JSON bundle with --scene-id.")
    ],
    scene_id: Annotated[str | None, typer.Option(help="Which scene of a bundle.")] = None,
    show_all: Annotated[
        bool, typer.Option("--all/--nonzero", help="Also list pairs with every relation 0.")
    ] = False,
    max_rows: Annotated[
        int, typer.Option(help="Show at most this many pairs (a large scene has millions).")
    ] = 1000,
    paper: PaperOption = False,
    class_map: ClassMapOption = None,
) -> None:
    """Print the relation values between the objects of one scene."""
    from ..relations.qualitative import RELATION_NAMES, RelationParams, relation_rows
    from .tables import relations_table

    if max_rows < 0:
        raise ValueError(f"--max-rows must be >= 0; got {max_rows}")
    chosen = _one_scene(scene, scene_id, class_map)
    params = RelationParams.paper() if paper else RelationParams()
    rows = relation_rows(chosen, params, every_pair=show_all)
    relations_table(console, chosen.id, RELATION_NAMES, rows, max_rows)


JointOption = Annotated[
    str | None,
    typer.Option(
        help="Label each scene at once: 'anneal' (simulated annealing; the metric "
        "model's default), 'icm', 'exact' (small scenes; larger are annealed), or "
        "'none' (each object alone; the paper's and the learned model's default)."
    ),
]


def _joint_params(joint: str | None) -> dict:
    """``--joint`` as model parameters (every model takes it)."""
    if joint is None:
        return {}
    from ..context.joint import JOINT_METHODS

    if joint not in JOINT_METHODS:
        raise ValueError(f"--joint must be one of {', '.join(JOINT_METHODS)}; got {joint!r}")
    return {"joint": joint}


ModelOption = Annotated[
    Path | None, typer.Option("--model", help="Model file from `pqsr train` (any model).")
]


@app.command()
@_user_errors
def rerank(
    scene: Annotated[Path, typer.Option(help="Scene file (KTH XML, or a JSON bundle).")],
    probs: Annotated[
        Path,
        typer.Option(help='JSON: {"object id": {"Class": probability, ...}, ...} per object.'),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="JSON file to write.")],
    model: ModelOption = None,
    knowledge: Annotated[
        Path | None, typer.Option(help="Or a knowledge file from `pqsr learn` (P * FI).")
    ] = None,
    scene_id: Annotated[str | None, typer.Option(help="Which scene of a bundle.")] = None,
    class_map: ClassMapOption = None,
) -> None:
    """Re-rank a detector's class probabilities with a model's spatial context."""
    _outputs([out], [scene, probs, model, knowledge, class_map])
    from ..io.probabilities import read_probabilities, reranked_document
    from ..report.writers import write_json
    from .tables import reranked_table

    if (model is None) == (knowledge is None):
        raise ValueError("give a model file (--model) or a knowledge file (--knowledge)")
    chosen = _one_scene(scene, scene_id, class_map)
    if model is not None:
        from ..models.registry import load_model

        recognizer = load_model(model)
        with _warnings_printed():
            P = read_probabilities(probs, chosen, recognizer.classes_)
        document = reranked_document(
            chosen,
            recognizer.classes_,
            P,
            recognizer.context_log_ratio(chosen, P),
            recognizer.rerank(chosen, P),
            str(model),
            "context_log_ratio",
            "model",
        )
    else:
        from ..relations.knowledge import SpatialKnowledge

        kb = SpatialKnowledge.load(knowledge)  # type: ignore[arg-type]
        with _warnings_printed():
            P = read_probabilities(probs, chosen, kb.classes_)
        document = reranked_document(
            chosen,
            kb.classes_,
            P,
            kb.field_intensity(chosen, P),
            kb.rerank(chosen, P),
            str(knowledge),
        )
    write_json(out, document)
    reranked_table(console, document)
    _say(f"wrote {out}")


@app.command()
@_user_errors
def evaluate(
    scenes: Annotated[
        list[Path] | None,
        typer.Argument(help="Labelled scenes for --split desk or paper (bundles, XML, folders)."),
    ] = None,
    split: Annotated[str, typer.Option(help="'desk' (leave one desk out) or 'paper'.")] = "desk",
    train: Annotated[
        list[str] | None, typer.Option(help="Training files or folders (repeat or comma-separate).")
    ] = None,
    test: Annotated[
        list[str] | None, typer.Option(help="Test files or folders (with --train).")
    ] = None,
    group: Annotated[
        str, typer.Option(help="Regex whose first group names a scene's desk.")
    ] = DEFAULT_GROUP,
    repeats: Annotated[int, typer.Option(help="Draws for --split paper.")] = 10,
    workers: WorkersOption = 1,
    scheduler: SchedulerOption = None,
    seed: Annotated[int, typer.Option(help="Seed of the draws and of the sensor noise.")] = 0,
    desk_disjoint: Annotated[
        bool, typer.Option(help="--split paper: train and test scenes from different desks.")
    ] = True,
    classes: Annotated[
        str, typer.Option(help="'paper' (the six classes) or a comma-separated list.")
    ] = "paper",
    min_count: Annotated[
        int | None, typer.Option(help="Every class with at least this many training objects.")
    ] = None,
    others: Annotated[
        str, typer.Option(help="Objects of other classes: 'drop' or keep as 'reference'.")
    ] = "drop",
    noise: Annotated[float, typer.Option(help="Box front end noise (m).")] = DEFAULT_NOISE,
    model: Annotated[
        str,
        typer.Option(
            help="Model(s), comma-separated: 'learned' (default, strongest) or 'paper' "
            "(the paper as docs/method.md reads it). The first is the one --json puts at the top."
        ),
    ] = DEFAULT_MODEL,
    detector: Annotated[
        str | None,
        typer.Option(
            help="Re-rank a simulated detector instead of perception: 'true:P' (the "
            "true class at P) or 'confusion' (drawn from perception's confusions)."
        ),
    ] = None,
    calibrate: Annotated[
        bool,
        typer.Option(
            "--calibrate/--no-calibrate", help="With --detector: calibrate on held-out desks."
        ),
    ] = False,
    unknown_quantile: Annotated[
        float, typer.Option(help="Share of known objects the Unknown threshold may reject.")
    ] = 0.01,
    json_out: Annotated[
        Path | None, typer.Option("--json", help="Write every figure here.")
    ] = None,
    report: Annotated[Path | None, typer.Option(help="Folder for the PNG report.")] = None,
    predictions: Annotated[
        Path | None,
        typer.Option(help="CSV of every object's answers before and after, per model and fold."),
    ] = None,
    class_map: ClassMapOption = None,
    joint: JointOption = None,
) -> None:
    """Measure perception alone and re-ranked on labelled scenes (Tables 2 and 3, accuracy)."""
    inputs = [*(scenes or []), *_paths(train), *_paths(test), class_map]
    # The report folder may not exist yet (it is made); then its parent must.
    page = None if report is None else report / "report.html" if report.is_dir() else report
    _outputs([json_out, page, predictions], inputs)
    from rich.progress import Progress

    from ..core.classes import choose_classes
    from ..evaluation.runs import explicit_fold, make_folds, run_evaluation
    from ..models.registry import make_model
    from ..perception.front_ends import BoxObserver
    from ..report.writers import write_evaluation
    from . import tables as show

    models = _names(model, "--model") or []
    for name in models:
        make_model(name)  # an unknown model fails before any data is read
    model_params = {"unknown_quantile": unknown_quantile, **_joint_params(joint)}
    if detector is not None:
        from ..evaluation.detectors import make_detector

        if detector != "confusion":
            make_detector(detector, [])  # a bad spec fails before any data is read
    if train or test:
        if not (train and test):
            raise ValueError("--train and --test go together")
        if scenes:
            raise ValueError(
                "give scenes either as arguments (with --split) or with --train/--test"
            )
        pool = _scenes(_paths(train), class_map)
        folds = [explicit_fold(pool, _scenes(_paths(test), class_map), group)]
        split_info = {
            "kind": "explicit",
            "group_pattern": group,
            "train_sources": [str(p) for p in _paths(train)],
            "test_sources": [str(p) for p in _paths(test)],
        }
    else:
        if not scenes:
            raise ValueError("no scenes given (arguments, or --train and --test)")
        pool = _scenes(list(scenes), class_map)
        folds, split_info = make_folds(split, pool, group, repeats, seed, desk_disjoint)
        split_info["sources"] = [str(p) for p in scenes]
    chosen = choose_classes(
        pool, "paper" if classes == "paper" else _names(classes) or [], min_count
    )
    observer = BoxObserver(chosen, others, noise, seed, group)  # type: ignore[arg-type]
    with Progress(console=errors, transient=True) as bar:
        task = bar.add_task(f"{split_info['kind']} folds", total=len(folds))
        results = run_evaluation(
            folds,
            observer,
            models,
            lambda _: bar.advance(task),
            detector,
            calibrate,
            seed,
            model_params,
            workers,
            scheduler,
        )
    for name in models:
        show.evaluation(console, results[name][0], chosen, split_info)
    if len(models) > 1:
        show.comparison(console, results)
    written = write_evaluation(results, split_info, folds, observer, json_out, report, predictions)
    for path in (json_out, predictions):
        if path is not None:
            _say(f"wrote {path}")
    if report is not None:
        pictures = sum(path.suffix == ".png" for path in written)
        _say(f"wrote {pictures} pictures and report.html into {report}")


@app.command()
@_user_errors
def field(
    knowledge: Annotated[Path, typer.Option(help="Knowledge file from `pqsr learn`.")],
    relation: Annotated[str, typer.Option(help="Relation name, e.g. rightOf.")],
    reference: Annotated[str, typer.Option(help="Reference class, e.g. Keyboard.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="PNG file to write.")],
    target: Annotated[
        str | None, typer.Option(help="Target class; by default the sum over all classes.")
    ] = None,
    half_width: Annotated[float, typer.Option(help="Half-width of the drawn area (m).")] = 0.8,
) -> None:
    """Draw a learned spatial potential field top-down around a reference (the paper's Fig. 2)."""
    _outputs([out], [knowledge])
    from ..relations.knowledge import SpatialKnowledge
    from ..report.plots import plot_field

    model = SpatialKnowledge.load(knowledge)
    if not half_width > 0:
        raise ValueError(f"--half-width must be positive; got {half_width}")
    grid = model.field_grid(relation, reference, target, half_width)
    title = f"SPF {relation}({target or 'any class'}, {reference})"
    plot_field(grid, out, title, "f(r, target, reference) * r(t, s)")
    _say(f"wrote {out}")


@app.command()
@_user_errors
def segment(
    cloud: Annotated[Path, typer.Argument(help="A .pcd or .ply cloud.")],
    json_out: Annotated[Path, typer.Option("--json", help="Segments as JSON.")],
    png: Annotated[Path | None, typer.Option(help="Top-down picture of the segments.")] = None,
    up: UpOption = "auto",
    colour_tolerance: ColourOption = "60",
    min_table_area: TableAreaOption = 0.1,
    seed: SeedOption = 0,
) -> None:
    """Find the table and the objects on it; write every segment with its points and box."""
    _outputs([json_out, png], [cloud])
    from ..io.atomic import all_or_none
    from ..perception.segmented_cloud import segment_file
    from ..report.plots import plot_scene, segmentation_figure
    from ..report.writers import write_json

    params = _segmentation_params(up, colour_tolerance, min_table_area)
    segmented = segment_file(cloud, params, seed)
    with all_or_none():
        write_json(json_out, segmented.to_document())
        if png is not None:
            plot_scene(segmentation_figure(segmented.scene, segmented.top_view()), png)
    segmentation = segmented.segmentation
    size = segmentation.table_size
    parts = sum(len(p) for p in segmented.part_indices)
    written = " and ".join(str(p) for p in (json_out, png) if p is not None)
    up = ", ".join(f"{v:.2f}" for v in segmentation.params.up or ())
    _say(
        f"{segmentation.n_segments} segments ({parts} parts) on a {size[0]:.2f} x "
        f"{size[1]:.2f} m table ({len(segmented.cloud)} points), up {up}; "
        f"wrote {written}"
    )


@app.command("score-segments")
@_user_errors
def score_segments(
    cloud: Annotated[Path, typer.Argument(help="A PCD cloud with a per-point 'label' field.")],
    segments: Annotated[Path, typer.Option(help="The segments of it, from `pqsr segment`.")],
    json_out: Annotated[Path | None, typer.Option("--json", help="The scores as JSON.")] = None,
    min_points: Annotated[
        int, typer.Option(help="Score parts of at least this many points.")
    ] = 100,
) -> None:
    """Score a segmentation against a labelled cloud: parts and whole objects found
    (IoU >= 0.5), segments per object, the table plane's distance to the labelled table."""
    _outputs([json_out], [cloud, segments])
    from ..report.writers import write_json
    from ..segmentation.scoring import score_file
    from .tables import segment_score_table

    parts, objects = score_file(cloud, segments, min_points)
    segment_score_table(console, cloud.name, parts, objects)
    if json_out is not None:
        write_json(json_out, {"parts": parts.to_dict(), "objects": objects.to_dict()})
        _say(f"wrote {json_out}")


@app.command("train-perception")
@_user_errors
def train_perception(
    labelled: Annotated[
        list[Path],
        typer.Argument(help="KTH annotation XML files; each cloud is found beside its XML."),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Perception file to write.")],
    combination: Annotated[
        str, typer.Option(help="'mean' (Eq. 1), 'product', 'multivariate' or 'mixture'.")
    ] = "mean",
    up: UpOption = "auto",
    seed: SeedOption = 0,
    class_map: ClassMapOption = None,
) -> None:
    """Train the perception classifier on labelled clouds (segments matched to annotations)."""
    _outputs([out], [*labelled, class_map])
    from rich.table import Table
    from rich.text import Text

    from ..io.annotations import load_class_map
    from ..perception.features import CLOUD_FEATURES
    from ..perception.segmented_cloud import train_perception as train

    mapping = load_class_map(class_map) if class_map is not None else None
    model, clouds = train(labelled, combination, _segmentation_params(up), seed, mapping)
    model.save(out, CLOUD_FEATURES)
    table = Table(title="Training segments")
    for column in ("cloud", "segments", "matched", "classes"):
        table.add_column(column)
    for entry in clouds:
        table.add_row(
            Text(entry.cloud.name),
            str(entry.n_segments),
            str(len(entry.matched)),
            Text(", ".join(entry.matched)),
        )
    console.print(table)
    n = sum(len(c.matched) for c in clouds)
    _say(f"trained on {n} segments of {len(model.classes_)} classes; wrote {out}")


@app.command()
@_user_errors
def detect(
    inputs: Annotated[
        list[str],
        typer.Argument(
            help="Clouds (.pcd, .ply), folders, globs and ROS bags (.bag, .db3, "
            ".mcap, a ROS 2 bag folder).",
            metavar="INPUT...",
        ),
    ],
    json_out: Annotated[
        Path | None, typer.Option("--json", help="One cloud: its objects with their labels.")
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="Many: one JSON line a frame (.jsonl).")
    ] = None,
    model: ModelOption = None,
    perception: Annotated[
        Path | None, typer.Option(help="Or a file from `pqsr train-perception` (with --knowledge).")
    ] = None,
    knowledge: Annotated[Path | None, typer.Option(help="File from `pqsr learn`.")] = None,
    png: Annotated[Path | None, typer.Option(help="Top-down picture with labels.")] = None,
    unknown: Annotated[
        str, typer.Option(help="'on': segments unlike every known class are Unknown; 'off'.")
    ] = "on",
    where_class: Annotated[
        str | None, typer.Option("--where", help="Also map where an object of this class is.")
    ] = None,
    topic: Annotated[
        str | None, typer.Option(help="Bags: the PointCloud2 topic (default: the only one).")
    ] = None,
    every: Annotated[int, typer.Option(help="Bags: every N-th frame.")] = 1,
    start: Annotated[
        float | None, typer.Option(help="Bags: from this many seconds after the bag starts.")
    ] = None,
    end: Annotated[float | None, typer.Option(help="Bags: up to this many seconds.")] = None,
    workers: WorkersOption = 1,
    scheduler: SchedulerOption = None,
    resume: Annotated[
        bool, typer.Option(help="--out: continue a results file, after the frames it holds.")
    ] = False,
    up: UpOption = "auto",
    colour_tolerance: ColourOption = "60",
    min_table_area: TableAreaOption = 0.1,
    seed: SeedOption = 0,
) -> None:
    """Segment a cloud, perceive each object, re-rank with spatial context, label it.

    One cloud with --json (and --png, --where); or clouds, folders, globs and bags with --out.
    """
    if out is not None:
        if json_out is not None or png is not None or where_class is not None:
            raise ValueError("--out labels many frames; --json, --png and --where are for one")
        if model is None:
            raise ValueError("--out needs a model file (--model, from `pqsr train`)")
        params = _segmentation_params(up, colour_tolerance, min_table_area)
        _detect_many(
            inputs,
            out,
            model,
            unknown,
            topic,
            every,
            start,
            end,
            workers,
            scheduler,
            resume,
            params,
            seed,
        )
        return
    if json_out is None:
        raise ValueError("give --json OUT for one cloud, or --out RESULTS.jsonl for many")
    if len(inputs) != 1 or not inputs[0].lower().endswith((".pcd", ".ply")):
        raise ValueError("--json takes one .pcd or .ply cloud; use --out for many or for bags")
    cloud = Path(inputs[0])
    _outputs([json_out, png], [cloud, model, perception, knowledge])
    from ..io.atomic import all_or_none
    from ..pipeline.recognizer import Recognizer
    from ..report.plots import plot_scene, segmentation_figure
    from ..report.writers import write_json
    from .tables import detection_table

    if unknown not in ("on", "off"):
        raise ValueError(f"--unknown must be 'on' or 'off'; got {unknown!r}")
    params = _segmentation_params(up, colour_tolerance, min_table_area)
    if model is not None:
        if perception is not None or knowledge is not None:
            raise ValueError("give --model, or --perception with --knowledge, not both")
        from ..models.registry import load_model

        recognizer = Recognizer(load_model(model), params, seed)
    elif perception is not None and knowledge is not None:
        recognizer = Recognizer.from_files(perception, knowledge, params, seed)
    else:
        raise ValueError(
            "give a model file (--model, from `pqsr train`), or --perception with --knowledge"
        )
    recognizer.unknown = unknown == "on"
    detection = recognizer.detect(cloud)
    document = detection.to_document()
    if where_class is not None:
        scene = detection.segmented.scene
        found = recognizer.model.where(scene, where_class, probabilities=detection.reranked)
        document["where"] = found.to_dict()
    with all_or_none():
        write_json(json_out, document)
        if png is not None:
            segmented = detection.segmented
            plot_scene(
                segmentation_figure(segmented.scene, segmented.top_view(), detection.labels), png
            )
    detection_table(console, cloud.name, detection)
    _say(f"wrote {json_out}")


def _detect_many(
    inputs, out, model, unknown, topic, every, start, end, workers, scheduler, resume, params, seed
) -> None:
    import sys

    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from ..pipeline.batch import detect_many, expand_inputs

    if unknown not in ("on", "off"):
        raise ValueError(f"--unknown must be 'on' or 'off'; got {unknown!r}")
    if every < 1:
        raise ValueError(f"--every must be at least 1; got {every}")
    paths = expand_inputs(inputs)
    _outputs([out], [*paths, model])  # never an input, resumed or not
    show = errors.is_terminal and not os.environ.get("CI")
    columns = [
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
    ]
    began = time.perf_counter()
    with Progress(*columns, console=errors, transient=True, disable=not show) as bar:
        task = bar.add_task("frames", total=None, rate="")

        def progress(done: int, failed: int, skipped: int) -> None:
            rate = (done + failed) / max(time.perf_counter() - began, 1e-9)
            bar.update(
                task,
                completed=done + failed,
                rate=f"{rate:.1f} frames/s, {failed} failed, {skipped} already done",
            )

        summary = detect_many(
            paths,
            model,
            out,
            params,
            seed,
            unknown == "on",
            topic,
            every,
            start,
            end,
            workers,
            scheduler,
            resume,
            progress,
        )
    for problem in summary.errors or []:
        errors.print(f"warning: {problem}", highlight=False, markup=False, soft_wrap=True)
    rate = (summary.done + summary.failed) / max(summary.seconds, 1e-9)
    line = (
        f"{summary.done} frames labelled, {summary.failed} failed, {summary.skipped} "
        f"already in {out}; {rate:.2f} frames/s; wrote {out}"
    )
    if out.is_file():
        _say(line)
    else:  # the results stream to stdout or a pipe: the summary must not join them
        errors.print(line, highlight=False, markup=False, soft_wrap=True)
    if summary.done == 0 and summary.skipped == 0:
        sys.stdout.flush()
        raise typer.Exit(2)  # nothing could be read


@app.command()
@_user_errors
def where(
    scene: Annotated[
        Path, typer.Argument(help="A KTH XML file, or a JSON bundle with --scene-id.")
    ],
    model: Annotated[Path, typer.Option("--model", help="Model file from `pqsr train`.")],
    class_name: Annotated[str, typer.Option("--class", help="The class to look for, e.g. Mug.")],
    json_out: Annotated[Path, typer.Option("--json", help="The map and its peaks (JSON).")],
    png: Annotated[Path | None, typer.Option(help="The table with the heat map.")] = None,
    scene_id: Annotated[str | None, typer.Option(help="Which scene of a bundle.")] = None,
    resolution: Annotated[float, typer.Option(help="Cell size (m).")] = 0.02,
    class_map: ClassMapOption = None,
) -> None:
    """Where to look for an object of a class, from the objects of a scene (object search).

    Objects of that class in the scene are taken out first: the map says where one would be,
    and their true positions are marked.
    """
    _outputs([json_out, png], [scene, model, class_map])
    from ..models.registry import load_model
    from ..report.plots import plot_search_map
    from ..report.writers import write_json

    fitted = load_model(model)
    chosen = _one_scene(scene, scene_id, class_map)
    hidden = [o for o in chosen.objects if o.label == class_name]
    rest = chosen.replace(objects=[o for o in chosen.objects if o.label != class_name])
    found = fitted.where(rest, class_name, resolution)
    document = {
        "scene": chosen.id,
        "model": str(model),
        **found.to_dict(),
        "true_positions": [o.centre[:2].tolist() for o in hidden],
    }
    write_json(json_out, document)
    if png is not None:
        truth = hidden[0].centre[:2] if hidden else None
        plot_search_map(found, rest, png, truth)
    for number, peak in enumerate(document["peaks"], start=1):
        _say(f"{number}. x {peak['x']:.2f} m, y {peak['y']:.2f} m: p {peak['p']:.4f}")
    _say(f"wrote {json_out}")


@app.command()
@_user_errors
def study(
    scenes: Annotated[list[Path], typer.Argument(help="Labelled scenes (bundles, XML, folders).")],
    out: Annotated[Path, typer.Option(help="Folder for study.json and study.png.")],
    model: Annotated[str, typer.Option("--model", help="Model(s), comma-separated.")] = (
        "paper,learned,metric"
    ),
    desks: Annotated[str, typer.Option(help="Numbers of training desks, comma-separated.")] = (
        "1,2,4,8,14"
    ),
    noise: Annotated[str, typer.Option(help="Box noises (m), comma-separated.")] = (
        "0.005,0.01,0.02,0.04"
    ),
    classes: Annotated[
        str, typer.Option(help="'paper' (the six classes) or a comma-separated list.")
    ] = "paper",
    min_count: Annotated[
        int | None, typer.Option(help="Every class with at least this many objects.")
    ] = None,
    seed: Annotated[int, typer.Option(help="Seeds the desks drawn and the box noise.")] = 0,
    group: Annotated[
        str, typer.Option(help="Regex whose first group names a scene's desk.")
    ] = DEFAULT_GROUP,
    workers: Annotated[int, typer.Option(help="Processes for the folds.")] = 1,
    class_map: ClassMapOption = None,
) -> None:
    """Qualitative against metric context: every model, leave one desk out, trained on fewer
    desks and on noisier boxes; accuracy and log-loss as curves."""
    json_out, png = out / "study.json", out / "study.png"
    # The folder may not exist yet (it is made); then its parent must.
    _outputs([json_out, png] if out.is_dir() else [out], [*scenes, class_map])
    from ..core.classes import choose_classes
    from ..evaluation.model_study import model_study
    from ..io.atomic import all_or_none
    from ..models.registry import make_model
    from ..report.plots import plot_study
    from ..report.writers import write_json
    from .tables import study_table

    models = _names(model, "--model") or []
    for name in models:
        make_model(name)
    try:
        counts = [int(v) for v in desks.split(",") if v.strip()]
        noises = [float(v) for v in noise.split(",") if v.strip()]
    except ValueError:
        raise ValueError(
            "--desks takes whole numbers and --noise numbers, comma-separated"
        ) from None
    pool = _scenes(scenes, class_map)
    chosen = choose_classes(
        pool, "paper" if classes == "paper" else _names(classes) or [], min_count
    )
    result = model_study(
        pool,
        models,
        chosen,
        counts,
        noises,
        seed,
        group,
        workers,
        lambda step: errors.print(f"done: {step}", highlight=False),
    )
    study_table(console, result)
    out.mkdir(parents=True, exist_ok=True)
    with all_or_none():
        write_json(json_out, result)
        plot_study(result, png)
    _say(f"wrote {json_out} and {png}")


@app.command("evaluate-where")
@_user_errors
def evaluate_where(
    scenes: Annotated[list[Path], typer.Argument(help="Labelled scenes (bundles, XML, folders).")],
    model: Annotated[str, typer.Option("--model", help="Model(s), comma-separated.")] = (
        "learned,paper"
    ),
    group: Annotated[
        str, typer.Option(help="Regex whose first group names a scene's desk.")
    ] = DEFAULT_GROUP,
    resolution: Annotated[float, typer.Option(help="Cell size (m).")] = 0.02,
    json_out: Annotated[Path | None, typer.Option("--json", help="Every figure.")] = None,
    class_map: ClassMapOption = None,
) -> None:
    """Object search, leave one desk out: each object removed, where each model says it is."""
    _outputs([json_out], [*scenes, class_map])
    from rich.progress import Progress

    from ..evaluation.runs import desk_folds
    from ..evaluation.search_study import search_study
    from ..models.registry import make_model
    from ..report.writers import write_json
    from .tables import search_table

    models = _names(model, "--model") or []
    for name in models:
        make_model(name)
    folds = desk_folds(_scenes(scenes, class_map), group)
    with Progress(console=errors, transient=True) as bar:
        task = bar.add_task("desks", total=len(folds))
        result = search_study(
            folds, models, resolution=resolution, progress=lambda _: bar.advance(task)
        )
    search_table(console, result)
    if json_out is not None:
        write_json(json_out, result)
        _say(f"wrote {json_out}")


@app.command()
@_user_errors
def train(
    sources: Annotated[
        list[Path],
        typer.Argument(
            help="Box front end: KTH bundles, XML files, folders. Cloud front end: "
            "annotation XML files (or folders) with their clouds beside them."
        ),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Model file to write (JSON).")],
    model: Annotated[
        str, typer.Option("--model", help="'learned', 'paper' or 'metric'.")
    ] = DEFAULT_MODEL,
    front_end: Annotated[
        str, typer.Option(help="'box' (annotated boxes with noise) or 'cloud' (segmented clouds).")
    ] = "box",
    classes: Annotated[
        str, typer.Option(help="'paper' (the six classes), 'all', or a comma-separated list.")
    ] = "paper",
    min_count: Annotated[
        int | None, typer.Option(help="Every class with at least this many objects.")
    ] = None,
    others: Annotated[
        str, typer.Option(help="Objects of other classes: 'drop' or keep as 'reference'.")
    ] = "drop",
    noise: Annotated[float, typer.Option(help="Box front end noise (m).")] = DEFAULT_NOISE,
    seed: Annotated[int, typer.Option(help="Seed of the box noise or of the plane RANSAC.")] = 0,
    group: Annotated[
        str, typer.Option(help="Regex whose first group names a scene's desk.")
    ] = DEFAULT_GROUP,
    unknown_quantile: Annotated[
        float, typer.Option(help="Share of known objects the Unknown threshold may reject.")
    ] = 0.01,
    up: UpOption = "auto",
    class_map: ClassMapOption = None,
    joint: JointOption = None,
) -> None:
    """Fit a whole recognizer (perception and context) and write it to one model file."""
    _outputs([out], [*sources, class_map])
    from ..models.registry import save_model
    from ..pipeline.training import train_model

    chosen = "paper" if classes == "paper" else "all" if classes == "all" else _names(classes)
    start = time.perf_counter()
    with _warnings_printed():
        fitted, provenance = train_model(
            [str(s) for s in sources],
            model,
            front_end,
            chosen or [],
            min_count,  # type: ignore[arg-type]
            others,
            noise,
            seed,
            group,
            _segmentation_params(up),
            _class_map(class_map),  # type: ignore[arg-type]
            unknown_quantile=unknown_quantile,
            **_joint_params(joint),
        )
    save_model(fitted, out, **provenance)
    summary: dict = fitted.training_
    _say(
        f"trained {fitted.name} on {summary['n_objects']} objects of "
        f"{len(fitted.classes_)} classes in {summary['n_scenes']} scenes "
        f"({len(summary['groups'])} desks) in {time.perf_counter() - start:.1f} s; "
        f"context: {fitted.describe()['context']}; wrote {out}"
    )


@app.command()
@_user_errors
def calibrate(
    scenes: Annotated[
        list[Path], typer.Argument(help="Held-out labelled scenes the model was not trained on.")
    ],
    model: Annotated[Path, typer.Option("--model", help="Model file from `pqsr train`.")],
    probs: Annotated[
        Path,
        typer.Option(help='Your detector\'s outputs: {"scene id": {"object id": {"Class": p}}}.'),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Calibrated model file to write.")],
    class_map: ClassMapOption = None,
) -> None:
    """Fit how much context re-weighs a detector's outputs, on scenes held out from training."""
    _outputs([out], [*scenes, model, probs, class_map])
    from ..models.registry import load_model, save_model
    from ..pipeline.training import calibrate_from_files

    fitted = load_model(model)
    with _warnings_printed():
        calibration = calibrate_from_files(fitted, _scenes(scenes, class_map), probs)
    save_model(fitted, out)
    _say(
        f"calibrated on {calibration['n_objects']} objects: tau {calibration['tau']:g}, "
        f"beta {calibration['beta']:g}; log-loss {calibration['log_loss_detector']:.3f} "
        f"(detector alone) -> {calibration['log_loss']:.3f}; wrote {out}"
    )


@app.command()
@_user_errors
def generate(
    scenes: Annotated[int, typer.Option("--scenes", help="How many scenes.")] = 26,
    seed: Annotated[int, typer.Option(help="Seed of the whole set.")] = 0,
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder to write into.")] = Path(
        "generated"
    ),
    per_owner: Annotated[int, typer.Option(help="Scenes per desk owner.")] = 2,
) -> None:
    """Simulate office desks seen by a Kinect V2: PCD, KTH annotation XML and viewpoint each."""
    _folder_output(out)
    from rich.progress import Progress

    from ..sim.desks import generate_dataset

    with Progress(console=errors, transient=True) as bar:
        task = bar.add_task("simulating", total=scenes)
        files = generate_dataset(scenes, seed, out, per_owner, lambda _: bar.advance(task))
    _say(f"wrote {len(files)} scenes (.pcd, .xml, .viewpoint.json) into {out}")


@app.command()
@_user_errors
def demo(
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder for scenes and results.")] = (
        Path("demo")
    ),
    scenes: Annotated[int, typer.Option("--scenes", help="Scenes in all.")] = 26,
    train: Annotated[int, typer.Option("--train", help="Training scenes (the rest evaluate).")] = 6,
    seed: Annotated[int, typer.Option(help="Seed of the simulated desks.")] = 0,
    model: Annotated[
        str,
        typer.Option(help="Model(s), comma-separated; the first goes to the top of results.json."),
    ] = "paper,learned",
) -> None:
    """The paper's experiment end to end on simulated Kinect V2 desks, with an HTML report."""
    _folder_output(out)
    from rich.progress import Progress, TaskID

    from ..models.registry import make_model
    from ..sim.demo import run_demo
    from . import tables as show

    models = _names(model, "--model") or []
    for name in models:
        make_model(name)  # an unknown model fails before anything is written
    with Progress(console=errors, transient=True) as bar:
        tasks: dict[str, TaskID] = {}

        def progress(stage: str, done: int, total: int) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=total)
            bar.update(tasks[stage], completed=done)

        result = run_demo(out, models, scenes, train, seed, progress)
    classes = result.results[models[0]][0]["settings"]["classes"]
    for name in models:
        show.evaluation(console, result.results[name][0], classes, result.split)
    if len(models) > 1:
        show.comparison(console, result.results)
    _say(f"wrote {' and '.join(str(p) for p in result.written)}")


def main() -> None:
    """Entry point of the ``pqsr`` console script.

    User errors are one line and exit status 2 (each command's own handler); Ctrl-C is
    "interrupted", status 130; SIGTERM ends the command as Ctrl-C would, so a file being
    written is cleaned away and nothing half-written is left; any other exception is a bug:
    one line and status 70, or the traceback with ``--debug`` or ``PQSR_DEBUG=1``.
    """
    import os
    import signal
    import sys

    debug = os.environ.get("PQSR_DEBUG") == "1" or "--debug" in sys.argv
    if "--debug" in sys.argv:
        sys.argv.remove("--debug")

    def terminated(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, terminated)
    try:
        code = app(standalone_mode=False)
    except KeyboardInterrupt:
        errors.print("interrupted", highlight=False)
        sys.exit(130)
    except typer.Exit as done:
        sys.exit(done.exit_code)
    except Exception as error:  # the last guard: a bug, told in one line
        if type(error).__name__ == "Abort":  # Ctrl-C as the command-line library reports it
            errors.print("interrupted", highlight=False)
            sys.exit(130)
        show = getattr(error, "show", None)
        if callable(show) and hasattr(error, "exit_code"):
            show()  # a usage error: the library's own message
            sys.exit(error.exit_code)
        if debug:
            raise
        errors.print(
            f"internal error: {type(error).__name__}: {error} — a bug in pqsr; rerun with "
            "--debug (or PQSR_DEBUG=1) for the traceback, and please report it",
            highlight=False,
            markup=False,
            soft_wrap=True,
        )
        sys.exit(70)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
