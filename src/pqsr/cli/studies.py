"""Studies on labelled scenes: ``pqsr study`` (fewer desks, noisier boxes),
``study-detectors`` (context behind a family of detectors) and ``evaluate-where``."""

from pathlib import Path
from typing import Annotated, Any

import typer

from ..defaults import DEFAULT_GROUP
from .checks import not_negative, refuse
from .common import (
    EXPERIMENTS,
    ClassesOption,
    ClassMapOption,
    GroupOption,
    JointOption,
    MinCountOption,
    SchedulerOption,
    WorkersOption,
    app,
    class_choice,
    console,
    folder_output,
    joint_params,
    outputs,
    progress_bar,
    say,
    scenes_of,
    tell,
    user_errors,
)


@app.command(rich_help_panel=EXPERIMENTS)
@user_errors
def study(
    scenes: Annotated[list[Path], typer.Argument(help="Labelled scenes (bundles, XML, folders).")],
    out: Annotated[Path, typer.Option(help="Folder for study.json and study.png.")],
    model: Annotated[
        str, typer.Option("--model", help="Model(s), comma-separated.")
    ] = "paper,learned,metric",
    desks: Annotated[
        str | None,
        typer.Option(
            help="Numbers of training desks, comma-separated (default: 1, 2, 4, 8 and all "
            "a fold has, 14 on the KTH desks)."
        ),
    ] = None,
    noise: Annotated[
        str, typer.Option(help="Box noises (m), comma-separated.")
    ] = "0.005,0.01,0.02,0.04",
    classes: ClassesOption = "paper",
    min_count: MinCountOption = None,
    seed: Annotated[
        int, typer.Option(help="Seeds the desks drawn and the box noise.", callback=not_negative)
    ] = 0,
    group: GroupOption = DEFAULT_GROUP,
    workers: WorkersOption = 1,
    class_map: ClassMapOption = None,
) -> None:
    """Every model on fewer training desks and noisier boxes: accuracy and log-loss curves.

    Qualitative against metric context, leave one desk out.
    """
    json_out, png = out / "study.json", out / "study.png"
    folder_output(out)  # it may not exist yet (it is made); then its parent must
    outputs([json_out, png] if out.is_dir() else [out], [*scenes, class_map])
    from ..core.classes import choose_classes
    from ..evaluation.model_study import model_study
    from ..io.atomic import all_or_none, write_json
    from ..models.registry import check_model_names
    from ..report.plots import plot_study
    from .tables import study_table

    models = check_model_names(model)
    counts = None if desks is None else _numbers("--desks", desks, int)
    noises = _numbers("--noise", noise, float)
    pool = scenes_of(scenes, class_map)
    chosen = choose_classes(pool, class_choice(classes), min_count)
    result = model_study(
        pool, models, chosen, counts, noises, seed, group, workers, lambda s: tell(f"done: {s}")
    )
    study_table(console, result)
    out.mkdir(parents=True, exist_ok=True)
    with all_or_none():
        write_json(json_out, result)
        plot_study(result, png)
    say(f"wrote {json_out} and {png}")


@app.command("evaluate-where", rich_help_panel=EXPERIMENTS)
@user_errors
def evaluate_where(
    scenes: Annotated[list[Path], typer.Argument(help="Labelled scenes (bundles, XML, folders).")],
    model: Annotated[
        str, typer.Option("--model", help="Model(s), comma-separated.")
    ] = "learned,paper",
    group: GroupOption = DEFAULT_GROUP,
    resolution: Annotated[float, typer.Option(help="Cell size (m).")] = 0.02,
    json_out: Annotated[Path | None, typer.Option("--json", help="Every figure.")] = None,
    class_map: ClassMapOption = None,
) -> None:
    """Object search, leave one desk out: each object removed, where each model says it is."""
    outputs([json_out], [*scenes, class_map])
    from ..evaluation.runs import desk_folds
    from ..evaluation.search_study import search_study
    from ..io.atomic import write_json
    from ..models.registry import check_model_names
    from .tables import search_table

    models = check_model_names(model)
    folds = desk_folds(scenes_of(scenes, class_map), group)
    with progress_bar() as bar:
        task = bar.add_task("desks", total=len(folds))
        result = search_study(
            folds, models, resolution=resolution, progress=lambda _: bar.advance(task)
        )
    search_table(console, result)
    if json_out is not None:
        write_json(json_out, result)
        say(f"wrote {json_out}")


@app.command("study-detectors", rich_help_panel=EXPERIMENTS)
@user_errors
def study_detectors(
    scenes: Annotated[list[Path], typer.Argument(help="Labelled scenes (bundles, XML, folders).")],
    model: Annotated[
        str, typer.Option("--model", help="Model(s), comma-separated.")
    ] = "learned,paper,metric",
    detector: Annotated[
        list[str] | None,
        typer.Option(
            "--detector",
            help="A detector spec (repeat for several); by default the family a in "
            "{0.6, 0.8, 0.95} x p in {0.5, 0.6, 0.8, 0.9, 0.99} x errors uniform or confusion.",
        ),
    ] = None,
    calibrate: Annotated[
        bool, typer.Option("--calibrate/--no-calibrate", help="Also calibrate to each one.")
    ] = True,
    classes: ClassesOption = "paper",
    min_count: MinCountOption = None,
    seed: Annotated[
        int, typer.Option(help="Seeds the detectors and the box noise.", callback=not_negative)
    ] = 0,
    group: GroupOption = DEFAULT_GROUP,
    joint: JointOption = None,
    workers: WorkersOption = 1,
    scheduler: SchedulerOption = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="Every figure.")] = None,
    class_map: ClassMapOption = None,
) -> None:
    """Context behind simulated detectors, leave one desk out: each alone, re-ranked, calibrated.

    Accuracy and log-loss of each detector alone, re-ranked by each model's context, and
    re-ranked after calibrating to it on the training desks, cross-fitted.
    """
    outputs([json_out], [*scenes, class_map])
    from ..core.classes import choose_classes
    from ..evaluation.detector_study import detector_family, detector_study
    from ..evaluation.runs import desk_folds
    from ..io.atomic import write_json
    from ..models.registry import check_model_names
    from ..perception.front_ends import BoxObserver
    from .tables import detector_table

    models = check_model_names(model)
    specs = list(detector) if detector else detector_family()
    pool = scenes_of(scenes, class_map)
    chosen = choose_classes(pool, class_choice(classes), min_count)
    observer = BoxObserver(chosen, seed=seed, group_pattern=group)  # desks as the folds see them
    folds = desk_folds(pool, group)
    with progress_bar() as bar:
        task = bar.add_task("desks", total=len(folds))
        result = detector_study(
            folds,
            observer,
            models,
            specs,
            calibrate,
            seed,
            joint=joint_params(joint).get("joint"),
            workers=workers,
            scheduler=scheduler,
            progress=lambda _: bar.advance(task),
        )
    detector_table(console, result)
    if json_out is not None:
        write_json(json_out, result)
        say(f"wrote {json_out}")


def _numbers(option: str, text: str, kind: type[float] | type[int]) -> list[Any]:
    """An option's comma-separated numbers (whole ones for ``int``), refused naming it."""
    try:
        return [kind(v) for v in text.split(",") if v.strip()]
    except ValueError:
        wanted = "whole numbers" if kind is int else "numbers"
        raise refuse(option, f"takes {wanted}, comma-separated; got {text!r}") from None
