"""The paper's workflow: learn knowledge, look at relations and fields, train perception on
clouds (``pqsr learn``, ``relations``, ``field``, ``train-perception``)."""

import time
from pathlib import Path
from typing import Annotated

import typer

from .checks import not_negative
from .common import (
    PAPER,
    ClassMapOption,
    PaperOption,
    SceneIdOption,
    SeedOption,
    UpOption,
    app,
    class_map_of,
    console,
    names,
    one_scene,
    outputs,
    say,
    scenes_of,
    user_errors,
)


@app.command(rich_help_panel=PAPER)
@user_errors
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
    top: Annotated[
        int, typer.Option(help="Rows per relation in the summary.", callback=not_negative)
    ] = 3,
    min_count: Annotated[
        int, typer.Option(help="Summary shows only classes with at least this many objects.")
    ] = 20,
    with_table: Annotated[
        bool,
        typer.Option("--with-table/--no-table", help="Show pairs with the Table in the summary."),
    ] = False,
    class_map: ClassMapOption = None,
) -> None:
    """Learn spatial knowledge f(r, a, b) (Eq. 15) from labelled scenes and write it to a file."""
    outputs([out], [*scenes, class_map])
    from ..models.files import save
    from ..relations.knowledge import SpatialKnowledge
    from ..relations.qualitative import RelationParams
    from .scene_tables import knowledge_summary

    loaded = scenes_of(scenes, class_map)
    model = SpatialKnowledge(
        classes=names(classes),
        relation_params=RelationParams.paper() if paper else RelationParams(),
        denominator=denominator,  # type: ignore[arg-type]
        smoothing=smoothing,
    )
    start = time.perf_counter()
    model.fit(loaded)
    elapsed = time.perf_counter() - start
    save(model, out)
    knowledge_summary(console, model, sum(len(s) for s in loaded), top, min_count, with_table)
    say(f"learned from {len(loaded)} scenes in {elapsed * 1000:.0f} ms; wrote {out}")


@app.command(rich_help_panel=PAPER)
@user_errors
def relations(
    scene: Annotated[
        Path, typer.Argument(help="A KTH XML file, or a JSON bundle with --scene-id.")
    ],
    scene_id: SceneIdOption = None,
    show_all: Annotated[
        bool, typer.Option("--all/--nonzero", help="Also list pairs with every relation 0.")
    ] = False,
    max_rows: Annotated[
        int, typer.Option(help="Show at most this many pairs (a large scene has millions).")
    ] = 1000,
    paper: PaperOption = False,
    class_map: ClassMapOption = None,
) -> None:
    """Print the seven relation values between the objects of one scene."""
    from ..relations.qualitative import RELATION_NAMES, RelationParams, relation_rows
    from .scene_tables import relations_table

    if max_rows < 0:
        raise ValueError(f"--max-rows: must be 0 or more; got {max_rows}")
    chosen = one_scene(scene, scene_id, class_map)
    params = RelationParams.paper() if paper else RelationParams()
    rows = relation_rows(chosen, params, every_pair=show_all)
    relations_table(console, chosen.id, RELATION_NAMES, rows, max_rows)


@app.command(rich_help_panel=PAPER)
@user_errors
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
    outputs([out], [knowledge])
    from ..pipeline.recogniser import load_knowledge
    from ..report.plots import plot_field

    if not half_width > 0:
        raise ValueError(f"--half-width: must be positive; got {half_width}")
    grid = load_knowledge(knowledge).field_grid(relation, reference, target, half_width)
    title = f"SPF {relation}({target or 'any class'}, {reference})"
    plot_field(grid, out, title, "f(r, target, reference) * r(t, s)")
    say(f"wrote {out}")


@app.command("train-perception", rich_help_panel=PAPER)
@user_errors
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
    """Train the perception classifier (Eq. 1) on labelled clouds.

    Each cloud is segmented and its segments matched to the annotated objects.
    """
    outputs([out], [*labelled, class_map])
    from ..models.files import save
    from ..perception.cloud_training import train_perception as train
    from ..perception.features import CLOUD_FEATURES
    from ..segmentation.plane import SegmentationParams
    from .scene_tables import training_clouds_table

    params = SegmentationParams.from_options(up)
    model, clouds = train(labelled, combination, params, seed, class_map_of(class_map))
    save(model, out, features=CLOUD_FEATURES)
    training_clouds_table(console, clouds)
    n = sum(len(c.matched) for c in clouds)
    say(f"trained on {n} segments of {len(model.classes_)} classes; wrote {out}")
