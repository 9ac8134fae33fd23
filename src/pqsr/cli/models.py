"""A model file made and used: ``pqsr train``, ``calibrate``, ``rerank`` and ``where``."""

import time
from pathlib import Path
from typing import Annotated

import typer

from ..defaults import DEFAULT_GROUP, DEFAULT_MODEL, DEFAULT_NOISE, UNKNOWN_QUANTILE
from .checks import not_negative
from .common import (
    RECOGNISE,
    ClassMapOption,
    GroupOption,
    JointOption,
    MinCountOption,
    ModelFileOption,
    NoiseOption,
    OthersOption,
    ResolutionOption,
    SceneIdOption,
    UnknownQuantileOption,
    UpOption,
    app,
    class_choice,
    class_map_of,
    console,
    joint_params,
    one_scene,
    outputs,
    say,
    say_wrote,
    scenes_of,
    user_errors,
    warnings_printed,
)


@app.command(rich_help_panel=RECOGNISE)
@user_errors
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
    min_count: MinCountOption = None,
    others: OthersOption = "drop",
    noise: NoiseOption = DEFAULT_NOISE,
    seed: Annotated[
        int,
        typer.Option(help="Seed of the box noise or of the plane RANSAC.", callback=not_negative),
    ] = 0,
    group: GroupOption = DEFAULT_GROUP,
    unknown_quantile: UnknownQuantileOption = UNKNOWN_QUANTILE,
    up: UpOption = "auto",
    class_map: ClassMapOption = None,
    joint: JointOption = None,
) -> None:
    """Fit a whole recogniser (perception and context) and write it to one model file."""
    outputs([out], [*sources, class_map])
    from ..models.files import save
    from ..pipeline.training import train_model
    from ..segmentation.plane import SegmentationParams

    start = time.perf_counter()
    with warnings_printed():
        fitted, provenance = train_model(
            [str(s) for s in sources],
            model=model,
            front_end=front_end,  # type: ignore[arg-type]
            classes=class_choice(classes),
            min_count=min_count,
            others=others,  # type: ignore[arg-type]
            noise=noise,
            seed=seed,
            group_pattern=group,
            params=SegmentationParams.from_options(up),
            class_map=class_map_of(class_map),
            unknown_quantile=unknown_quantile,
            **joint_params(joint),
        )
    save(fitted, out, **provenance)
    summary = fitted.training_
    say(
        f"trained {fitted.name} on {summary['n_objects']} objects of "
        f"{len(fitted.classes_)} classes in {summary['n_scenes']} scenes "
        f"({len(summary['groups'])} desks) in {time.perf_counter() - start:.1f} s; "
        f"context: {fitted.describe()['context']}; wrote {out}"
    )


@app.command(rich_help_panel=RECOGNISE)
@user_errors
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
    """Fit how much context re-weighs your detector, on scenes held out from training."""
    outputs([out], [*scenes, model, probs, class_map])
    from ..models.files import load_model, save
    from ..pipeline.training import calibrate_from_files

    fitted = load_model(model)
    with warnings_printed():
        calibration = calibrate_from_files(fitted, scenes_of(scenes, class_map), probs)
    save(fitted, out)
    say(
        f"calibrated on {calibration['n_objects']} objects: tau {calibration['tau']:g}, "
        f"beta {calibration['beta']:g}; log-loss {max(0.0, calibration['log_loss_detector']):.3f} "
        f"(detector alone) -> {max(0.0, calibration['log_loss']):.3f}; wrote {out}"
    )


@app.command(rich_help_panel=RECOGNISE)
@user_errors
def rerank(
    scene: Annotated[Path, typer.Option(help="Scene file (KTH XML, or a JSON bundle).")],
    probs: Annotated[
        Path,
        typer.Option(
            help='JSON: {"object id": {"Class": probability, ...}, ...} per object; an object '
            "id is its annotation's <name> (repeats as Name#2).",
        ),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="JSON file to write.")],
    model: ModelFileOption = None,
    knowledge: Annotated[
        Path | None, typer.Option(help="Or a knowledge file from `pqsr learn` (P * FI).")
    ] = None,
    scene_id: SceneIdOption = None,
    class_map: ClassMapOption = None,
) -> None:
    """Re-rank your detector's class probabilities with a model's spatial context."""
    outputs([out], [scene, probs, model, knowledge, class_map])
    from ..io.atomic import write_json
    from ..io.probabilities import read_probabilities, reranked_document
    from ..pipeline.recogniser import load_reranker
    from .scene_tables import reranked_table

    reranker, source = load_reranker(model, knowledge)
    chosen = one_scene(scene, scene_id, class_map)
    with warnings_printed():
        P = read_probabilities(probs, chosen, reranker.classes_)
    document = reranked_document(chosen, reranker, P, str(source))
    write_json(out, document)
    reranked_table(console, document)
    say(f"wrote {out}")


@app.command(rich_help_panel=RECOGNISE)
@user_errors
def where(
    scene: Annotated[
        Path, typer.Argument(help="A KTH XML file, or a JSON bundle with --scene-id.")
    ],
    model: Annotated[Path, typer.Option("--model", help="Model file from `pqsr train`.")],
    class_name: Annotated[str, typer.Option("--class", help="The class to look for, e.g. Mug.")],
    json_out: Annotated[Path, typer.Option("--json", help="The map and its peaks (JSON).")],
    png: Annotated[Path | None, typer.Option(help="The table with the heat map.")] = None,
    scene_id: SceneIdOption = None,
    resolution: ResolutionOption = 0.02,
    class_map: ClassMapOption = None,
) -> None:
    """Where to look for an object of a class, from the objects of a scene (object search).

    Objects of that class in the scene are taken out first: the map says where one would be,
    and their true positions are marked.
    """
    outputs([json_out, png], [scene, model, class_map])
    from ..models.files import load_model
    from ..pipeline.where import search_scene
    from ..report.scene_outputs import write_search

    fitted = load_model(model)
    searched = search_scene(fitted, one_scene(scene, scene_id, class_map), class_name, resolution)
    document = write_search(searched, str(model), json_out, png)
    for number, peak in enumerate(document["peaks"], start=1):
        say(f"{number}. x {peak['x']:.2f} m, y {peak['y']:.2f} m: p {peak['p']:.4f}")
    say_wrote(json_out, png)
