"""``pqsr evaluate``: perception alone and with context on labelled scenes, fold by fold."""

from pathlib import Path
from typing import Annotated

import typer

from ..defaults import DEFAULT_GROUP, DEFAULT_MODEL, DEFAULT_NOISE, UNKNOWN_QUANTILE
from .checks import not_negative
from .common import (
    EXPERIMENTS,
    ClassesOption,
    ClassMapOption,
    GroupOption,
    JointOption,
    MinCountOption,
    NoiseOption,
    OthersOption,
    SchedulerOption,
    UnknownQuantileOption,
    WorkersOption,
    app,
    class_choice,
    class_map_of,
    console,
    joint_params,
    outputs,
    paths,
    progress_bar,
    say,
    user_errors,
    warnings_printed,
)


@app.command(rich_help_panel=EXPERIMENTS)
@user_errors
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
    group: GroupOption = DEFAULT_GROUP,
    repeats: Annotated[int, typer.Option(help="Draws for --split paper.")] = 10,
    workers: WorkersOption = 1,
    scheduler: SchedulerOption = None,
    seed: Annotated[
        int, typer.Option(help="Seed of the draws and of the sensor noise.", callback=not_negative)
    ] = 0,
    desk_disjoint: Annotated[
        bool, typer.Option(help="--split paper: train and test scenes from different desks.")
    ] = True,
    classes: ClassesOption = "paper",
    min_count: MinCountOption = None,
    others: OthersOption = "drop",
    noise: NoiseOption = DEFAULT_NOISE,
    model: Annotated[
        str,
        typer.Option(
            help="Model(s), comma-separated: 'learned' (default, strongest), 'paper' "
            "(the paper as docs/method.md reads it) or 'metric'. The first is the one --json "
            "puts at the top."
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
    unknown_quantile: UnknownQuantileOption = UNKNOWN_QUANTILE,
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
    inputs = [*(scenes or []), *paths(train), *paths(test), class_map]
    # The report folder may not exist yet (it is made); then its parent must.
    page = None if report is None else report / "report.html" if report.is_dir() else report
    outputs([json_out, page, predictions], inputs)
    from rich.progress import TaskID

    from ..evaluation.experiment import evaluate_files
    from ..report.evaluation_report import write_evaluation
    from . import tables as show

    model_params = {"unknown_quantile": unknown_quantile, **joint_params(joint)}
    bar = progress_bar()  # started once the data is read
    task: list[TaskID] = []

    with warnings_printed() as flush:

        def started(n: int, kind: str) -> None:
            flush()  # what reading the scenes left out, before the long work
            bar.start()
            task.append(bar.add_task(f"{kind} folds", total=n))

        try:
            run = evaluate_files(
                scenes or [],
                models=model,
                split=split,
                train=paths(train),
                test=paths(test),
                group=group,
                repeats=repeats,
                seed=seed,
                desk_disjoint=desk_disjoint,
                classes=class_choice(classes),
                min_count=min_count,
                others=others,  # type: ignore[arg-type]
                noise=noise,
                detector=detector,
                calibrate=calibrate,
                model_params=model_params,
                workers=workers,
                scheduler=scheduler,
                class_map=class_map_of(class_map),
                on_folds=started,
                progress=lambda _: bar.advance(task[0]),
            )
        finally:
            if task:
                bar.stop()
    for name in run.results:
        show.evaluation(console, run.results[name][0], run.classes, run.split)
    if len(run.results) > 1:
        show.comparison(console, run.results)
    written = write_evaluation(run, json_out, report, predictions)
    for path in (json_out, predictions):
        if path is not None:
            say(f"wrote {path}")
    if report is not None:
        pictures = sum(path.suffix == ".png" for path in written)
        say(f"wrote {pictures} pictures and report.html into {report}")
