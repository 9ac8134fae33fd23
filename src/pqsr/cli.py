"""The ``pqsr`` command line: a thin layer over the library.

Every command turns a :class:`pqsr.errors.PqsrError` (or a bad value) into one line on stderr
and exit status 2, without a traceback.
"""

from __future__ import annotations

import functools
import json
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any, TypeVar

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from .classes import load_class_map
from .errors import DataFileError, PqsrError
from .evaluation import DEFAULT_GROUP
from .features import DEFAULT_NOISE
from .io.annotations import AnnotationWarning, load_scenes
from .io.atomic import write_text_atomic
from .io.files import read_json
from .knowledge import SpatialKnowledge
from .models import DEFAULT_MODEL
from .relations import RelationParams, relation_values
from .scene import TABLE_CLASS, Scene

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

F = TypeVar("F", bound=Callable[..., Any])


def _user_errors(command: F) -> F:
    """Run a command; report user errors as one line and exit 2."""

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return command(*args, **kwargs)
        except (PqsrError, ValueError) as error:
            errors.print(f"error: {error}", highlight=False, markup=False, soft_wrap=True)
            raise typer.Exit(2) from None

    return wrapper  # type: ignore[return-value]


ClassMapOption = Annotated[
    Path | None,
    typer.Option("--class-map", help="JSON file mapping annotated class names to merged ones."),
]


def _scenes(paths: list[Path], class_map: Path | None) -> list[Scene]:
    mapping = load_class_map(class_map) if class_map is not None else None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", AnnotationWarning)
        scenes = load_scenes(paths, class_map=mapping)
    for warning in caught:
        if issubclass(warning.category, AnnotationWarning):
            errors.print(
                f"warning: {warning.message}", highlight=False, markup=False, soft_wrap=True
            )
        else:
            warnings.warn_explicit(
                warning.message, warning.category, warning.filename, warning.lineno
            )
    return scenes


def _one_scene(path: Path, scene_id: str | None, class_map: Path | None = None) -> Scene:
    scenes = _scenes([path], class_map)
    if scene_id is None:
        if len(scenes) != 1:
            raise DataFileError(
                path,
                f"holds {len(scenes)} scenes; choose one with --scene-id (e.g. {scenes[0].id})",
            )
        return scenes[0]
    for scene in scenes:
        if scene.id == scene_id:
            return scene
    raise DataFileError(path, f"no scene {scene_id!r}")


@contextmanager
def _timed() -> Iterator[list[float]]:
    elapsed: list[float] = []
    start = time.perf_counter()
    yield elapsed
    elapsed.append(time.perf_counter() - start)


def _split_names(text: str | None) -> list[str] | None:
    if text is None:
        return None
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ValueError("--classes needs at least one class name")
    return names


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
    paper: Annotated[
        bool, typer.Option("--paper", help="Relations exactly as the paper (reference scale).")
    ] = False,
    top: Annotated[int, typer.Option(help="Rows per relation in the summary.")] = 3,
    min_count: Annotated[
        int, typer.Option(help="Summary shows only classes with at least this many objects.")
    ] = 20,
    with_table: Annotated[
        bool, typer.Option("--with-table", help="Show pairs with the Table in the summary.")
    ] = False,
    class_map: ClassMapOption = None,
) -> None:
    """Learn spatial knowledge f(r, a, b) from labelled scenes and write it to a file."""
    loaded = _scenes(scenes, class_map)
    params = RelationParams.paper() if paper else RelationParams()
    model = SpatialKnowledge(
        classes=_split_names(classes),
        relation_params=params,
        denominator=denominator,  # type: ignore[arg-type]
        smoothing=smoothing,
    )
    with _timed() as elapsed:
        model.fit(loaded)
    model.save(out)
    _print_summary(model, sum(len(s) for s in loaded), top, min_count, with_table)
    console.print(
        f"learned from {len(loaded)} scenes in {elapsed[0] * 1000:.0f} ms; wrote {out}",
        highlight=False,
    )


OPPOSITE = {"leftOf": "rightOf", "rightOf": "leftOf", "behind": "inFrontOf", "inFrontOf": "behind"}


def _print_summary(
    model: SpatialKnowledge, n_objects: int, top: int, min_count: int, with_table: bool
) -> None:
    counts = model.target_counts_
    classes = Table(title=f"Classes ({int(counts.sum())} of {n_objects} objects used)")
    classes.add_column("class")
    classes.add_column("objects", justify="right")
    for i in np.argsort(-counts, kind="stable"):
        classes.add_row(model.classes_[i], f"{int(counts[i])}")
    console.print(classes)
    shown = [
        i
        for i, n in enumerate(counts)
        if n >= min_count and (with_table or model.classes_[i] != TABLE_CLASS)
    ]
    if len(shown) < 2:
        return
    table = Table(
        title=f"What the data says: strongest f(r, target, reference), classes with >= "
        f"{min_count} objects; projective relations ranked by f minus the opposite's"
    )
    for column in ("relation", "target", "reference", "f", "opposite", "pairs seen"):
        textual = column in ("relation", "target", "reference")
        table.add_column(column, justify="left" if textual else "right")
    index = np.ix_(shown, shown)
    for r, name in enumerate(model.relation_names_):
        other = OPPOSITE.get(name)
        rank = model.f_[r][index].copy()
        if other in model.relation_names_:
            rank -= model.f_[model.relation_names_.index(other)][index]
        np.fill_diagonal(rank, -np.inf)
        for flat in np.argsort(-rank, axis=None, kind="stable")[:top]:
            a, b = shown[flat // len(shown)], shown[flat % len(shown)]
            opposite = (
                f"{other}: {model.value(other, model.classes_[a], model.classes_[b]):.3f}"
                if other in model.relation_names_
                else ""
            )
            table.add_row(
                name,
                model.classes_[a],
                model.classes_[b],
                f"{model.f_[r, a, b]:.3f}",
                opposite,
                f"{int(model.pair_counts_[a, b])}",
            )
        table.add_section()
    console.print(table)


@app.command()
@_user_errors
def relations(
    scene: Annotated[
        Path, typer.Argument(help="A KTH XML file, or a JSON bundle with --scene-id.")
    ],
    scene_id: Annotated[str | None, typer.Option(help="Which scene of a bundle.")] = None,
    show_all: Annotated[
        bool, typer.Option("--all", help="Also list pairs with every relation 0.")
    ] = False,
    paper: Annotated[
        bool, typer.Option("--paper", help="Relations exactly as the paper (reference scale).")
    ] = False,
    class_map: ClassMapOption = None,
) -> None:
    """Print the relation values between the objects of one scene."""
    chosen = _one_scene(scene, scene_id, class_map)
    params = RelationParams.paper() if paper else RelationParams()
    rv = relation_values(chosen, params=params)
    table = Table(title=f"Relations in {chosen.id}: value of r(target, reference)")
    table.add_column("target")
    table.add_column("reference")
    for name in rv.names:
        table.add_column(name, justify="right")
    ids = rv.object_ids
    for t in range(len(ids)):
        for s in range(len(ids)):
            if t == s:
                continue
            row = rv.values[:, t, s]
            if not show_all and not np.any(row > 0):
                continue
            table.add_row(ids[t], ids[s], *[f"{v:.2f}" if v > 0 else "[dim]·[/dim]" for v in row])
    console.print(table)


@app.command()
@_user_errors
def rerank(
    knowledge: Annotated[Path, typer.Option(help="Knowledge file from `pqsr learn`.")],
    scene: Annotated[Path, typer.Option(help="Scene file (KTH XML, or a JSON bundle).")],
    probs: Annotated[
        Path,
        typer.Option(help='JSON: {"object id": {"Class": probability, ...}, ...} per object.'),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="JSON file to write.")],
    scene_id: Annotated[str | None, typer.Option(help="Which scene of a bundle.")] = None,
    class_map: ClassMapOption = None,
) -> None:
    """Re-rank a detector's class probabilities with learned spatial knowledge."""
    model = SpatialKnowledge.load(knowledge)
    chosen = _one_scene(scene, scene_id, class_map)
    P = read_probabilities(probs, chosen, model.classes_)
    intensity = model.field_intensity(chosen, P)
    reranked = model.rerank(chosen, P)
    classes = model.classes_
    result = {
        "scene": chosen.id,
        "knowledge": str(knowledge),
        "classes": list(classes),
        "objects": {
            object_id: {
                "perception": dict(zip(classes, P[i].tolist(), strict=True)),
                "field_intensity": dict(zip(classes, intensity[i].tolist(), strict=True)),
                "reranked": dict(zip(classes, reranked[i].tolist(), strict=True)),
                "label_before": classes[int(np.argmax(P[i]))],
                "label": classes[int(np.argmax(reranked[i]))],
            }
            for i, object_id in enumerate(chosen.ids)
        },
    }
    write_text_atomic(out, json.dumps(result, indent=1) + "\n")
    table = Table(title=f"Re-ranked {chosen.id}")
    for column in ("object", "perception", "p", "re-ranked", "p'"):
        table.add_column(column, justify="right" if column in ("p", "p'") else "left")
    for i, object_id in enumerate(chosen.ids):
        before, after = int(np.argmax(P[i])), int(np.argmax(reranked[i]))
        style = "bold" if before != after else ""
        table.add_row(
            object_id, classes[before], f"{P[i, before]:.2f}", classes[after],
            f"{reranked[i, after]:.2f}", style=style,
        )  # fmt: skip
    console.print(table)
    console.print(f"wrote {out}", highlight=False)


def _paths(values: list[str] | None) -> list[Path]:
    """Paths from repeated options, each of which may also be comma-separated."""
    return [Path(p) for value in values or [] for p in value.split(",") if p.strip()]


def _fmt(value: float | None, digits: int = 3) -> str:
    return "-" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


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
            "(the paper as METHOD.md reads it). The first is the one --json puts at the top."
        ),
    ] = DEFAULT_MODEL,
    json_out: Annotated[
        Path | None, typer.Option("--json", help="Write every figure here.")
    ] = None,
    report: Annotated[Path | None, typer.Option(help="Folder for the PNG report.")] = None,
    class_map: ClassMapOption = None,
) -> None:
    """Measure perception alone and re-ranked on labelled scenes (Tables 2 and 3, accuracy)."""
    from rich.progress import Progress

    from .evaluation import (
        EvaluationSettings,
        choose_classes,
        desk_folds,
        explicit_fold,
        paper_folds,
        run_evaluation,
    )
    from .models import MODELS

    models = [m.strip() for m in model.split(",") if m.strip()]
    unknown = [m for m in models if m not in MODELS]
    if unknown or not models:
        raise ValueError(f"unknown model(s) {unknown}; known: {list(MODELS)}")
    if train or test:
        if not (train and test):
            raise ValueError("--train and --test go together")
        if scenes:
            raise ValueError(
                "give scenes either as arguments (with --split) or with --train/--test"
            )
        train_scenes = _scenes(_paths(train), class_map)
        test_scenes = _scenes(_paths(test), class_map)
        folds = [explicit_fold(train_scenes, test_scenes, group)]
        pool = train_scenes
        split_info = {"kind": "explicit", "group_pattern": group,
                      "train_sources": [str(p) for p in _paths(train)],
                      "test_sources": [str(p) for p in _paths(test)]}  # fmt: skip
    else:
        if not scenes:
            raise ValueError("no scenes given (arguments, or --train and --test)")
        pool = _scenes(list(scenes), class_map)
        if split == "desk":
            folds = desk_folds(pool, group)
            split_info = {"kind": "desk", "group_pattern": group}
        elif split == "paper":
            folds = paper_folds(pool, repeats, seed, desk_disjoint=desk_disjoint, pattern=group)
            split_info = {"kind": "paper", "group_pattern": group, "repeats": repeats,
                          "seed": seed, "n_train": 6, "n_test": 20,
                          "desk_disjoint": desk_disjoint}  # fmt: skip
        else:
            raise ValueError(f"--split must be 'desk' or 'paper'; got {split!r}")
        split_info["sources"] = [str(p) for p in scenes]
    class_names = (
        choose_classes(pool, min_count=min_count)
        if min_count is not None
        else choose_classes(pool, "paper" if classes == "paper" else _split_names(classes))
    )
    settings = EvaluationSettings(
        classes=class_names, others=others, noise=noise, seed=seed, group_pattern=group
    )
    with Progress(console=errors, transient=True) as bar:
        task = bar.add_task(f"{split_info['kind']} folds", total=len(folds))
        results = run_evaluation(folds, settings, models, lambda _: bar.advance(task))
    for name in models:
        _print_evaluation(results[name][0], class_names, split_info)
    if len(models) > 1:
        _print_comparison(results)
    primary, pooled = results[models[0]]
    if json_out is not None:
        from .report import evaluation_document, write_json

        document = evaluation_document(primary, split_info)
        if len(models) > 1:
            document["models"] = {name: results[name][0] for name in models}
        write_json(json_out, document)
        console.print(f"wrote {json_out}", highlight=False)
    if report is not None:
        from .report import write_png_report

        trained = {s.id: s for fold in folds for s in fold.train}
        written = write_png_report(
            report, primary, class_names, list(trained.values()), pooled, folds, settings,
        )  # fmt: skip
        console.print(f"wrote {len(written)} pictures into {report}", highlight=False)


def _print_comparison(results: dict) -> None:
    table = Table(title="Models side by side on the same folds (pooled)")
    table.add_column("model")
    for column in ("accuracy before", "accuracy after", "macro-F1 before", "macro-F1 after",
                   "log-loss before", "log-loss after", "fold accuracy after"):  # fmt: skip
        table.add_column(column, justify="right")
    for name, (report, _) in results.items():
        spread = report["spread"]["accuracy_after"]
        table.add_row(
            name, *[_fmt(report[f"{k}_{w}"]) for k in ("accuracy", "macro_f1", "log_loss")
                    for w in ("before", "after")],
            f"{_fmt(spread['mean'])} ± {_fmt(spread['std'])}",
        )  # fmt: skip
    console.print(table)


def _print_evaluation(result: dict, classes: tuple[str, ...], split: dict) -> None:
    summary = Table(
        title=f"model {result['model']['name']}, {split['kind']} split: {result['n_objects']} "
        f"objects in {result['n_scenes']} scenes, {len(result['folds'])} folds "
        "(before: perception alone, after: with context)"
    )
    for column in ("", "before", "after", "fold mean ± std (before)", "fold mean ± std (after)"):
        summary.add_column(column, justify="left" if not column else "right")
    for key, label in (("accuracy", "top-1 accuracy"), ("macro_f1", "macro-F1"),
                       ("log_loss", "log-loss")):  # fmt: skip
        spread = result["spread"]
        summary.add_row(
            label,
            _fmt(result[f"{key}_before"]),
            _fmt(result[f"{key}_after"]),
            f"{_fmt(spread[f'{key}_before']['mean'])} ± {_fmt(spread[f'{key}_before']['std'])}",
            f"{_fmt(spread[f'{key}_after']['mean'])} ± {_fmt(spread[f'{key}_after']['std'])}",
        )
    console.print(summary)
    recall = Table(title="Per-class recall")
    recall.add_column("class")
    for column in ("objects", "before", "after"):
        recall.add_column(column, justify="right")
    for c in classes:
        recall.add_row(
            c, str(result["objects_per_class"][c]), _fmt(result["recall_before"][c]),
            _fmt(result["recall_after"][c]),
        )  # fmt: skip
    console.print(recall)
    for title, table, marks, digits in (
        ("Table 2 analogue: mean perception probability", result["table2"]["mean_probability"],
         result["headline_before"], 3),
        ("Table 3 analogue: mean re-ranked score (P * FI unnormalised for the paper model)",
         result["table3"]["mean_score"], result["headline_after"], 5),
    ):  # fmt: skip
        grid = Table(title=f"{title}; rows predicted, columns true; * = column's highest")
        grid.add_column("predicted")
        for c in classes:
            grid.add_column(f"{c} {'ok' if marks[c] else 'NO' if marks[c] is False else ''}",
                            justify="right")  # fmt: skip
        values = np.array(table, dtype=float)
        for i, c in enumerate(classes):
            cells = []
            for j in range(len(classes)):
                v = values[i, j]
                best = np.isfinite(values[:, j]).any() and np.nanargmax(values[:, j]) == i
                cells.append(("*" if best else "") + _fmt(v, digits))
            grid.add_row(c, *cells)
        console.print(grid)
    if len(result["folds"]) > 1:
        per_fold = Table(title="Per fold")
        for column in ("fold", "test groups", "objects", "before", "after"):
            per_fold.add_column(
                column, justify="right" if column in ("objects", "before", "after") else "left"
            )
        for fold in result["folds"]:
            per_fold.add_row(
                fold["name"], _groups(fold["test_groups"]), str(fold["n_objects"]),
                _fmt(fold["accuracy_before"]), _fmt(fold["accuracy_after"]),
            )  # fmt: skip
        console.print(per_fold)


def _groups(names: list[str]) -> str:
    return ",".join(names) if len(names) <= 3 else f"{len(names)} desks ({names[0]}, ...)"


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
    from .plots import plot_field

    model = SpatialKnowledge.load(knowledge)
    if not half_width > 0:
        raise ValueError(f"--half-width must be positive; got {half_width}")
    plot_field(model, relation, reference, out, target, half_width)
    console.print(f"wrote {out}", highlight=False)


def _segmentation_params(up: str):
    from .segmentation import SegmentationParams

    try:
        vector = tuple(float(v) for v in up.split(","))
    except ValueError:
        raise ValueError(f"--up must be three comma-separated numbers; got {up!r}") from None
    if len(vector) != 3:
        raise ValueError(f"--up must be three comma-separated numbers; got {up!r}")
    return SegmentationParams(up=vector)  # type: ignore[arg-type]


def _segment(cloud_path: Path, up: str, seed: int):
    from .io.clouds import read_cloud
    from .pipeline import scene_from_segmentation
    from .segmentation import segment_cloud

    cloud = read_cloud(cloud_path)
    segmentation = segment_cloud(cloud, _segmentation_params(up), seed)
    return cloud, segmentation, scene_from_segmentation(cloud, segmentation, cloud_path.stem)


def _segments_document(cloud, segmentation, segmented) -> dict:
    from .features import CLOUD_FEATURES

    return {
        "source": str(cloud.source),
        "n_points_file": int(cloud.n_input),
        "n_points_finite": len(cloud),
        "table": {
            "plane": list(segmentation.plane.model),
            "T_table_cloud": segmentation.T_table_cloud.tolist(),
            "size": segmentation.table_size.tolist(),
            "n_plane_points": len(segmentation.plane.inliers),
        },
        "segments": [
            {
                "id": obj.id,
                "indices": segmented.indices[i].tolist(),
                "box": {
                    "centre": obj.centre.tolist(),
                    "yaw": obj.yaw,
                    "extents": obj.extents.tolist(),
                },
                "features": dict(zip(CLOUD_FEATURES, segmented.features[i].tolist(), strict=True)),
            }
            for i, obj in enumerate(segmented.scene.objects[1:])
        ],
        "params": {
            k: (list(v) if isinstance(v, tuple) else v)
            for k, v in vars(segmentation.params).items()
        },
    }


UpOption = Annotated[
    str, typer.Option(help="The cloud's up direction, x,y,z (a Kinect camera frame: 0,-1,0).")
]


@app.command()
@_user_errors
def segment(
    cloud: Annotated[Path, typer.Argument(help="A .pcd or .ply cloud.")],
    json_out: Annotated[Path, typer.Option("--json", help="Segments as JSON.")],
    png: Annotated[Path | None, typer.Option(help="Top-down picture of the segments.")] = None,
    up: UpOption = "0,0,1",
    seed: Annotated[int, typer.Option(help="Seed of the plane RANSAC.")] = 0,
) -> None:
    """Find the table and the objects on it; write every segment with its points and box."""
    loaded, segmentation, segmented = _segment(cloud, up, seed)
    from .report import write_json

    write_json(json_out, _segments_document(loaded, segmentation, segmented))
    if png is not None:
        from .plots import plot_segments

        plot_segments(segmentation.to_table(loaded.points), segmentation.labels,
                      segmented.scene, png)  # fmt: skip
    console.print(
        f"{segmentation.n_segments} segments on a {segmentation.table_size[0]:.2f} x "
        f"{segmentation.table_size[1]:.2f} m table ({len(loaded)} points); wrote {json_out}",
        highlight=False,
    )


def _cloud_of(annotation: Path) -> Path:
    """The cloud an annotation file describes: <annotatedFrom>'s file name, or the same stem."""
    import xml.etree.ElementTree as ET

    candidates = []
    try:
        source = ET.parse(annotation).getroot().findtext("annotatedFrom")
    except (OSError, ET.ParseError):
        source = None
    if source and source.strip():
        candidates.append(annotation.parent / Path(source.strip()).name)
    candidates += [annotation.with_suffix(".pcd"), annotation.with_suffix(".ply")]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise DataFileError(
        annotation, f"no cloud found for it (looked for {', '.join(c.name for c in candidates)})"
    )


@app.command("train-perception")
@_user_errors
def train_perception(
    labelled: Annotated[
        list[Path],
        typer.Argument(help="KTH annotation XML files; each cloud is found beside its XML."),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Perception file to write.")],
    combination: Annotated[
        str, typer.Option(help="'mean' (Eq. 1), 'product' or 'multivariate'.")
    ] = "mean",
    up: UpOption = "0,0,1",
    seed: Annotated[int, typer.Option(help="Seed of the plane RANSAC.")] = 0,
    class_map: ClassMapOption = None,
) -> None:
    """Train the perception classifier on labelled clouds (segments matched to annotations)."""
    from .features import CLOUD_FEATURES
    from .io.perception_file import save_perception
    from .perception import FeatureClassifier
    from .pipeline import match_segments

    rows, labels = [], []
    table = Table(title="Training segments")
    for column in ("cloud", "segments", "matched", "classes"):
        table.add_column(column)
    for annotation in labelled:
        (annotated,) = _scenes([annotation], class_map)
        cloud_path = _cloud_of(annotation)
        _, _, segmented = _segment(cloud_path, up, seed)
        matched = match_segments(segmented.indices, annotated, segmented.scene.objects[1:])
        for features, label in zip(segmented.features, matched, strict=True):
            if label is not None:
                rows.append(features)
                labels.append(label)
        found = [m for m in matched if m is not None]
        table.add_row(cloud_path.name, str(len(matched)), str(len(found)), ", ".join(sorted(found)))
    if len(set(labels)) < 2:
        raise ValueError(f"training needs matched segments of at least two classes; got {labels}")
    model = FeatureClassifier(combination=combination).fit(np.array(rows), labels)
    save_perception(out, model, CLOUD_FEATURES)
    console.print(table)
    console.print(f"trained on {len(labels)} segments of {len(set(labels))} classes; wrote {out}",
                  highlight=False)  # fmt: skip


@app.command()
@_user_errors
def detect(
    cloud: Annotated[Path, typer.Argument(help="A .pcd or .ply cloud.")],
    perception: Annotated[Path, typer.Option(help="File from `pqsr train-perception`.")],
    knowledge: Annotated[Path, typer.Option(help="File from `pqsr learn`.")],
    json_out: Annotated[Path, typer.Option("--json", help="Objects with their labels.")],
    png: Annotated[Path | None, typer.Option(help="Top-down picture with labels.")] = None,
    up: UpOption = "0,0,1",
    seed: Annotated[int, typer.Option(help="Seed of the plane RANSAC.")] = 0,
) -> None:
    """Segment a cloud, perceive each object, re-rank with spatial knowledge, label it."""
    from .features import CLOUD_FEATURES
    from .io.perception_file import load_perception

    model, features = load_perception(perception)
    kb = SpatialKnowledge.load(knowledge)
    if list(features) != list(CLOUD_FEATURES):
        raise DataFileError(perception, f"its features {features} are not the cloud features")
    unknown = [c for c in model.classes_ if c not in kb.classes_]
    if unknown:
        raise DataFileError(knowledge, f"has no classes {unknown} that the perception knows")
    loaded, segmentation, segmented = _segment(cloud, up, seed)
    scene = segmented.scene
    classes = kb.classes_
    P = np.zeros((len(scene), len(classes)))
    P[1:] = model.probabilities_for(segmented.features, classes) if len(scene) > 1 else 0.0
    if TABLE_CLASS in classes:
        P[0, classes.index(TABLE_CLASS)] = 1.0
    else:
        P[0] = 1.0 / len(classes)
    reranked = kb.rerank(scene, P)
    document = _segments_document(loaded, segmentation, segmented)
    for i, entry in enumerate(document["segments"], start=1):
        entry["perception"] = dict(zip(classes, P[i].tolist(), strict=True))
        entry["reranked"] = dict(zip(classes, reranked[i].tolist(), strict=True))
        entry["label_before"] = classes[int(np.argmax(P[i]))]
        entry["label"] = classes[int(np.argmax(reranked[i]))]
    from .report import write_json

    write_json(json_out, document)
    out = Table(title=f"Objects in {cloud.name}")
    for column in ("segment", "points", "perceived", "p", "label", "p'"):
        out.add_column(column, justify="right" if column in ("points", "p", "p'") else "left")
    for entry in document["segments"]:
        out.add_row(entry["id"], str(len(entry["indices"])), entry["label_before"],
                    _fmt(entry["perception"][entry["label_before"]], 2), entry["label"],
                    _fmt(entry["reranked"][entry["label"]], 2))  # fmt: skip
    console.print(out)
    if png is not None:
        from .plots import plot_segments

        names = [e["label"] for e in document["segments"]]
        plot_segments(segmentation.to_table(loaded.points), segmentation.labels, scene, png, names)
    console.print(f"wrote {json_out}", highlight=False)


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
    from rich.progress import Progress

    from .simulate import generate_dataset

    with Progress(console=errors, transient=True) as bar:
        task = bar.add_task("simulating", total=scenes)
        files = generate_dataset(scenes, seed, out, per_owner, lambda _: bar.advance(task))
    console.print(f"wrote {len(files)} scenes (.pcd, .xml, .viewpoint.json) into {out}",
                  highlight=False)  # fmt: skip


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
    from rich.progress import Progress

    from .demo import run_demo
    from .models import MODELS
    from .report import evaluation_document, write_html_report, write_json

    models = [m.strip() for m in model.split(",") if m.strip()]
    if not models or any(m not in MODELS for m in models):
        raise ValueError(f"unknown model(s) in {model!r}; known: {list(MODELS)}")
    out.mkdir(parents=True, exist_ok=True)
    with Progress(console=errors, transient=True) as bar:
        tasks: dict[str, object] = {}

        def progress(stage: str, done: int, total: int) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=total)
            bar.update(tasks[stage], completed=done)

        results, split, all_scenes, observer = run_demo(out, models, scenes, train, seed, progress)
    classes = results[models[0]][0]["settings"]["classes"]
    for name in models:
        _print_evaluation(results[name][0], tuple(classes), split)
    if len(models) > 1:
        _print_comparison(results)
    document = evaluation_document(results[models[0]][0], split)
    if len(models) > 1:
        document["models"] = {name: results[name][0] for name in models}
    write_json(out / "results.json", document)
    pictures = _demo_pictures(out / "report_files", results, classes, all_scenes[:train],
                              all_scenes[train:], observer)  # fmt: skip
    missed = sum(len(v) for v in observer.missed.values())
    report = write_html_report(out / "report.html", results, split, classes, pictures, missed)
    console.print(f"wrote {out / 'results.json'} and {report}", highlight=False)


def _demo_pictures(folder: Path, results, classes, training, testing, observer) -> dict:
    from .evaluation import restrict
    from .io.clouds import read_cloud
    from .models import LearnedModel
    from .plots import (
        LEARNED_FIELDS,
        PAPER_FIELDS,
        plot_field,
        plot_learned_field,
        plot_segments,
        plot_tables,
    )
    from .segmentation import segment_cloud

    folder.mkdir(parents=True, exist_ok=True)
    pictures: dict[str, list[Path]] = {}
    for name, (report, _) in results.items():
        pictures[f"tables:{name}"] = [
            plot_tables(
                [
                    np.array(report["table2"]["mean_probability"], dtype=float),
                    np.array(report["table3"]["mean_score"], dtype=float),
                ],
                classes,
                folder / f"tables_{name}.png",
                ("Perception (Table 2)", f"With context, {name} (Table 3)"),
            )
        ]
    knowledge = SpatialKnowledge(classes=classes).fit(
        restrict(s, classes, "drop")[0] for s in training
    )
    seen = {c for c, n in zip(knowledge.classes_, knowledge.target_counts_, strict=True) if n}
    pictures["fields"] = [
        plot_field(
            knowledge,
            r,
            ref,
            folder / f"field_{r}_{ref}_{t or 'all'}.png",
            t,
            1.3 if ref == TABLE_CLASS else 0.8,
        )
        for r, ref, t in PAPER_FIELDS
        if ref in seen and (t is None or t in seen)
    ]
    if "learned" in results:
        model = LearnedModel(classes).fit([observer(s) for s in training])
        if model.context_ is not None:
            pictures["learned"] = [
                plot_learned_field(
                    model, knowledge, ref, t, folder / f"learned_{ref}_{t}.png", half_width=0.8
                )
                for ref, t in LEARNED_FIELDS
                if ref in seen and t in seen
            ]
    name = "paper" if "paper" in results else next(iter(results))
    _, pooled = results[name]
    before, after = np.argmax(pooled.before, axis=1), np.argmax(pooled.after, axis=1)
    ids = np.array(pooled.scene_ids)
    changed = {s: int(np.sum((before != after)[ids == s])) for s in set(pooled.scene_ids)}
    chosen = max(testing, key=lambda s: (changed.get(s.id, 0), s.id == testing[0].id))
    cloud = read_cloud(observer.clouds[chosen.id])
    segmentation = segment_cloud(cloud, seed=0)
    observed = observer(chosen)
    rows = {
        o: i
        for i, (s, o) in enumerate(zip(pooled.scene_ids, pooled.object_ids, strict=True))
        if s == chosen.id
    }
    captions, wrong = [], []
    for obj in observed.scene.objects:
        if not obj.id.startswith("segment_"):
            continue
        if obj.id in rows:
            i = rows[obj.id]
            perceived, reranked = classes[before[i]], classes[after[i]]
            captions.append(f"{perceived} -> {reranked}")
            wrong.append(reranked != obj.label)
        else:
            captions.append("(not scored)")
            wrong.append(False)
    segments_scene = observed.scene.replace(
        objects=[observed.scene.objects[0]]
        + [o for o in observed.scene.objects if o.id.startswith("segment_")]
    )
    pictures["scene"] = [
        plot_segments(
            segmentation.to_table(cloud.points),
            segmentation.labels,
            segments_scene,
            folder / "scene.png",
            captions,
            wrong,
        )
    ]
    return pictures


def read_probabilities(path: Path, scene: Scene, classes: tuple[str, ...]) -> np.ndarray:
    """Read a detector's per-object class probabilities into a ``(k, C)`` matrix.

    The file is a JSON object from object id to ``{class: probability}``; classes the file does
    not mention get 0; rows are normalised.

    Raises
    ------
    DataFileError
        On bad JSON, a missing object, an unknown class, or an invalid probability.
    """
    data = read_json(path)
    if not isinstance(data, dict):
        raise DataFileError(path, 'expected {"object id": {"Class": probability}}')
    missing = [i for i in scene.ids if i not in data]
    if missing:
        raise DataFileError(path, f"no probabilities for object(s) {missing} of {scene.id}")
    extra = sorted(set(data) - set(scene.ids))
    if extra:
        raise DataFileError(path, f"object(s) {extra} are not in scene {scene.id}")
    index = {c: j for j, c in enumerate(classes)}
    P = np.zeros((len(scene), len(classes)))
    for i, object_id in enumerate(scene.ids):
        row = data[object_id]
        if not isinstance(row, dict) or not row:
            raise DataFileError(path, f"object {object_id!r}: expected a class-probability map")
        for name, value in row.items():
            if name not in index:
                raise DataFileError(
                    path, f"object {object_id!r}: unknown class {name!r}; known: {list(classes)}"
                )
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not (np.isfinite(value) and value >= 0)
            ):
                raise DataFileError(
                    path, f"object {object_id!r}: probability of {name} must be a number >= 0"
                )
            P[i, index[name]] = value
        if P[i].sum() <= 0:
            raise DataFileError(path, f"object {object_id!r}: probabilities sum to 0")
    return P / P.sum(axis=1, keepdims=True)


def main() -> None:
    """Entry point of the ``pqsr`` console script."""
    app()


if __name__ == "__main__":
    main()
