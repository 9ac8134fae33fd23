"""Clouds to segments, and segments scored (``pqsr segment``, ``pqsr score-segments``)."""

from pathlib import Path
from typing import Annotated

import typer

from .common import (
    RECOGNISE,
    ColourOption,
    SeedOption,
    TableAreaOption,
    UpOption,
    app,
    console,
    outputs,
    say,
    user_errors,
)


@app.command(rich_help_panel=RECOGNISE)
@user_errors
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
    outputs([json_out, png], [cloud])
    from ..perception.segmented_cloud import segment_file
    from ..report.scene_outputs import write_segmentation
    from ..segmentation.plane import SegmentationParams

    params = SegmentationParams.from_options(up, colour_tolerance, min_table_area)
    segmented = segment_file(cloud, params, seed)
    write_segmentation(segmented, json_out, png)
    segmentation = segmented.segmentation
    size = segmentation.table_size
    parts = sum(len(p) for p in segmented.part_indices)
    written = " and ".join(str(p) for p in (json_out, png) if p is not None)
    found_up = ", ".join(f"{v:.2f}" for v in segmentation.params.up or ())
    noise = segmentation.params.noise_scale
    measured = "" if noise is None else f", depth noise {noise:.2f} of a Kinect's"
    say(
        f"{segmentation.n_segments} segments ({parts} parts) on a {size[0]:.2f} x "
        f"{size[1]:.2f} m table ({len(segmented.cloud)} points), up {found_up}{measured}; "
        f"wrote {written}"
    )


@app.command("score-segments", rich_help_panel=RECOGNISE)
@user_errors
def score_segments(
    cloud: Annotated[
        Path, typer.Argument(help="A PCD cloud with a per-point 'label' field (or --labels).")
    ],
    segments: Annotated[Path, typer.Option(help="The segments of it, from `pqsr segment`.")],
    labels: Annotated[
        Path | None,
        typer.Option(
            help="A KTH annotation XML whose objects' point <indices> label the cloud instead."
        ),
    ] = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="The scores as JSON.")] = None,
    min_points: Annotated[
        int, typer.Option(help="Score parts of at least this many points.")
    ] = 100,
) -> None:
    """Score a segmentation against a labelled cloud's per-point labels.

    Parts and whole objects found (IoU >= 0.5), segments per object, and the table plane's
    distance to the labelled table.
    """
    outputs([json_out], [cloud, segments, labels])
    from ..io.atomic import write_json
    from ..segmentation.scoring import score_file
    from .scene_tables import segment_score_table

    parts, objects = score_file(cloud, segments, min_points, labels)
    segment_score_table(console, cloud.name, parts, objects)
    if json_out is not None:
        write_json(json_out, {"parts": parts.to_dict(), "objects": objects.to_dict()})
        say(f"wrote {json_out}")
