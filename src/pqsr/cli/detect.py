"""``pqsr detect``: label the objects of one cloud, or of many clouds and recordings."""

import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from .common import (
    RECOGNISE,
    ColourOption,
    EndOption,
    ModelFileOption,
    SchedulerOption,
    SeedOption,
    StartOption,
    TableAreaOption,
    UpOption,
    WorkersOption,
    app,
    console,
    errors,
    on_off,
    outputs,
    progress_bar,
    say,
    say_wrote,
    tell,
    user_errors,
    warnings_printed,
)

if TYPE_CHECKING:
    from ..segmentation.plane import SegmentationParams


@app.command(rich_help_panel=RECOGNISE)
@user_errors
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
        Path | None,
        typer.Option(
            "--out",
            "-o",
            help="Many: one JSON line a frame (.jsonl), or a recording of ROS detection and "
            "marker messages (.mcap, .bag).",
        ),
    ] = None,
    model: ModelFileOption = None,
    perception: Annotated[
        Path | None, typer.Option(help="Or a file from `pqsr train-perception` (with --knowledge).")
    ] = None,
    knowledge: Annotated[Path | None, typer.Option(help="File from `pqsr learn`.")] = None,
    png: Annotated[Path | None, typer.Option(help="Top-down picture with labels.")] = None,
    html_out: Annotated[
        Path | None, typer.Option("--html", help="One cloud: a page showing it in 3-D.")
    ] = None,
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
    start: StartOption = None,
    end: EndOption = None,
    workers: WorkersOption = 1,
    scheduler: SchedulerOption = None,
    resume: Annotated[
        bool, typer.Option(help="--out: continue a results file, after the frames it holds.")
    ] = False,
    with_cloud: Annotated[
        bool,
        typer.Option(
            "--with-cloud", help="--out .mcap/.bag: also each frame's cloud, with its segments."
        ),
    ] = False,
    up: UpOption = "auto",
    colour_tolerance: ColourOption = "60",
    min_table_area: TableAreaOption = 0.1,
    seed: SeedOption = 0,
) -> None:
    """Segment a cloud, perceive each object, re-rank with spatial context, label it.

    One cloud with --json (and --png, --where); or clouds, folders, globs and bags with --out.
    """
    from ..errors import ParameterError

    if out is not None:
        from ..segmentation.plane import SegmentationParams

        if json_out is not None or png is not None or where_class is not None or html_out:
            raise ParameterError(
                "out", "labels many frames; --json, --png, --html and --where are for one"
            )
        if model is None:
            raise ParameterError("out", "needs a model file (--model, from `pqsr train`)")
        if with_cloud and out.suffix.lower() not in (".mcap", ".bag"):
            raise ParameterError(
                "with_cloud", "needs a recording to carry the clouds: --out .mcap or .bag"
            )
        if every < 1:
            raise ValueError(f"--every: must be at least 1; got {every}")
        if start is not None and end is not None and start >= end:
            raise ValueError(f"--start: must come before --end; got {start:g} and {end:g}")
        _detect_many(
            inputs,
            out,
            model,
            on_off(unknown, "--unknown"),
            SegmentationParams.from_options(up, colour_tolerance, min_table_area),
            seed=seed,
            topic=topic,
            every=every,
            start=start,
            end=end,
            workers=workers,
            scheduler=scheduler,
            resume=resume,
            with_cloud=with_cloud,
        )
        return
    if json_out is None:
        raise ValueError("give --json OUT for one cloud, or --out RESULTS.jsonl for many")
    if len(inputs) != 1 or not inputs[0].lower().endswith((".pcd", ".ply")):
        raise ValueError("--json: takes one .pcd or .ply cloud; use --out for many or for bags")
    cloud = Path(inputs[0])
    outputs([json_out, png, html_out], [cloud, model, perception, knowledge])
    from ..pipeline.recogniser import Recogniser
    from ..report.scene_outputs import write_detection
    from ..segmentation.plane import SegmentationParams
    from .scene_tables import detection_table

    params = SegmentationParams.from_options(up, colour_tolerance, min_table_area)
    recogniser = Recogniser.open(
        model, perception, knowledge, params, seed, on_off(unknown, "--unknown")
    )
    detection = recogniser.detect(cloud)
    found = None if where_class is None else recogniser.where(detection, where_class)
    write_detection(detection, json_out, png, found, html_out)
    detection_table(console, cloud.name, detection)
    say_wrote(json_out, png, html_out)


def _detect_many(
    inputs: list[str],
    out: Path,
    model: Path,
    unknown: bool,
    params: "SegmentationParams",
    *,
    seed: int,
    topic: str | None,
    every: int,
    start: float | None,
    end: float | None,
    workers: int,
    scheduler: str | None,
    resume: bool,
    with_cloud: bool = False,
) -> None:
    """Many frames to one JSON line each, with a progress bar on a terminal."""
    from rich.progress import BarColumn, TextColumn, TimeElapsedColumn

    from ..pipeline.batch import detect_many, expand_inputs

    with warnings_printed():  # special files of a folder or a glob, skipped
        paths = expand_inputs(inputs)
    outputs([out], [*paths, model])  # never an input, resumed or not
    show = errors.is_terminal and not os.environ.get("CI")
    columns = [
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
    ]
    began = time.perf_counter()
    with (
        warnings_printed(),  # a cut-off last line dropped by --resume, say
        progress_bar(*columns, show=show) as bar,
    ):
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
            seed=seed,
            unknown=unknown,
            topic=topic,
            every=every,
            start=start,
            end=end,
            workers=workers,
            scheduler=scheduler,
            resume=resume,
            progress=progress,
            with_cloud=with_cloud,
        )
    for problem in summary.errors or []:
        tell(f"warning: {problem}")
    rate = (summary.done + summary.failed) / max(summary.seconds, 1e-9)
    wrote = f"; wrote {out}" if summary.done + summary.failed else ""
    if wrote and out.suffix.lower() in (".mcap", ".bag"):
        wrote += f" (from its rows, {out.name}.jsonl, which --resume continues)"
    line = (
        f"{summary.done} frames labelled, {summary.failed} failed, {summary.skipped} "
        f"already in {out}; {rate:.2f} frames/s{wrote}"
    )
    if out.is_file():
        say(line)
    else:  # the results stream to stdout or a pipe: the summary must not join them
        tell(line)
    if summary.done == 0 and summary.skipped == 0:
        sys.stdout.flush()
        if summary.failed:
            tell(
                f"error: {out}: not written: none of the {summary.failed} frames could be "
                "labelled (see above)"
            )
        else:
            tell(
                "error: no frame to label in "
                + ", ".join(inputs)
                + (" between --start and --end" if start is not None or end is not None else "")
            )
        raise typer.Exit(2)
