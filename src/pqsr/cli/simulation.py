"""Simulated desks: ``pqsr generate`` and ``pqsr demo`` (the paper's experiment on them)."""

from pathlib import Path
from typing import Annotated

import typer

from ..defaults import DEMO_ANNOTATED, DEMO_CLASS_SETS
from .checks import not_negative, refuse
from .common import EXPERIMENTS, app, console, folder_output, progress_bar, say, user_errors


@app.command(rich_help_panel=EXPERIMENTS)
@user_errors
def generate(
    scenes: Annotated[int, typer.Option("--scenes", min=1, help="How many scenes.")] = 26,
    seed: Annotated[int, typer.Option(help="Seed of the whole set.", callback=not_negative)] = 0,
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder to write into.")] = Path(
        "generated"
    ),
    per_owner: Annotated[int, typer.Option(min=1, help="Scenes per desk owner.")] = 2,
) -> None:
    """Simulate office desks seen by a Kinect V2: PCD, KTH annotation XML and viewpoint each."""
    folder_output(out)
    from ..sim.desks import generate_dataset

    with progress_bar() as bar:
        task = bar.add_task("simulating", total=scenes)
        files = generate_dataset(scenes, seed, out, per_owner, lambda _: bar.advance(task))
    say(f"wrote {len(files)} scenes (.pcd, .xml, .viewpoint.json) into {out}")


def _class_set(value: str) -> str:
    if value not in DEMO_CLASS_SETS:
        raise refuse("--classes", f"must be one of {', '.join(DEMO_CLASS_SETS)}; got {value!r}")
    return value


@app.command(rich_help_panel=EXPERIMENTS)
@user_errors
def demo(
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder for scenes and results.")] = Path(
        "demo"
    ),
    scenes: Annotated[int, typer.Option("--scenes", min=2, help="Scenes in all.")] = 26,
    train: Annotated[int, typer.Option("--train", help="Training scenes (the rest evaluate).")] = 6,
    seed: Annotated[
        int, typer.Option(help="Seed of the simulated desks.", callback=not_negative)
    ] = 0,
    model: Annotated[
        str,
        typer.Option(help="Model(s), comma-separated; the first goes to the top of results.json."),
    ] = "paper,learned",
    annotated: Annotated[
        int,
        typer.Option(
            "--annotated",
            min=1,
            help="Desks annotated with boxes (of other owners) that context learns from.",
        ),
    ] = DEMO_ANNOTATED,
    classes: Annotated[
        str,
        typer.Option(
            "--classes",
            help="'paper' (the paper's six) or 'many' (those and Papers, Book, Bottle, Glass, "
            "Laptop, Lamp).",
            callback=_class_set,
        ),
    ] = "paper",
) -> None:
    """The paper's experiment end to end on simulated Kinect V2 desks, with an HTML report.

    Perception learns from the training scenes' clouds, context from many annotated desks.
    """
    folder_output(out)
    from rich.progress import TaskID

    from ..models.registry import check_model_names
    from ..sim.demo import run_demo
    from . import tables as show

    models = check_model_names(model)  # an unknown model fails before anything is written
    with progress_bar() as bar:
        tasks: dict[str, TaskID] = {}

        def progress(stage: str, done: int, total: int) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=total)
            bar.update(tasks[stage], completed=done)

        result = run_demo(out, models, scenes, train, seed, progress, annotated, classes)
    classes = result.results[models[0]][0]["settings"]["classes"]
    for name in models:
        show.evaluation(console, result.results[name][0], classes, result.split)
    if len(models) > 1:
        show.comparison(console, result.results)
    say(f"wrote {' and '.join(str(p) for p in result.written)}")
