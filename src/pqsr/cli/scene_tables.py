"""What the command line prints about one scene or file: knowledge, relations, re-ranking,
detections, segment scores and training clouds.

Printing only; every number comes from the library. Names from the user's files are printed
literally (never as rich markup).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from rich.console import Console
from rich.table import Table
from rich.text import Text

from ..core.scene import TABLE_CLASS
from ..relations.qualitative import RELATIONS
from .tables import fmt

if TYPE_CHECKING:
    from ..perception.cloud_training import TrainingCloud
    from ..pipeline.recogniser import Detection
    from ..relations.knowledge import SpatialKnowledge
    from ..segmentation.scoring import SegmentationScore


def knowledge_summary(
    console: Console,
    model: SpatialKnowledge,
    n_objects: int,
    top: int,
    min_count: int,
    with_table: bool,
) -> None:
    counts = model.target_counts_
    classes = Table(title=f"Classes ({int(counts.sum())} of {n_objects} objects used)")
    classes.add_column("class")
    classes.add_column("objects", justify="right")
    for i in np.argsort(-counts, kind="stable"):
        classes.add_row(Text(model.classes_[i]), f"{int(counts[i])}")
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
        other = RELATIONS[name].mirror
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
                Text(model.classes_[a]),
                Text(model.classes_[b]),
                f"{model.f_[r, a, b]:.3f}",
                opposite,
                f"{int(model.pair_counts_[a, b])}",
            )
        table.add_section()
    console.print(table)


def relations_table(
    console: Console,
    scene_id: str,
    names: Sequence[str],
    rows: Iterable[tuple[str, str, np.ndarray]],
    max_rows: int,
) -> int:
    """Up to ``max_rows`` (target, reference) pairs of a scene with their relation values
    (:func:`pqsr.relations.qualitative.relation_rows`); a last line says when more were left out.

    Returns
    -------
    int
        The pairs shown.
    """
    table = Table(title=Text(f"Relations in {scene_id}: value of r(target, reference)"))
    table.add_column("target")
    table.add_column("reference")
    for name in names:
        table.add_column(name, justify="right")
    shown, more = 0, False
    for target, reference, values in rows:
        if shown == max_rows:
            more = True
            break
        cells = [f"{v:.2f}" if v > 0 else Text("·", style="dim") for v in values]
        table.add_row(Text(target), Text(reference), *cells)
        shown += 1
    console.print(table)
    if more:
        console.print(
            Text(
                f"... more pairs not shown: the first {max_rows} are above "
                "(raise --max-rows to see more)"
            )
        )
    return shown


def reranked_table(console: Console, document: dict[str, Any]) -> None:
    """Perceived and re-ranked label of every object (``pqsr rerank``'s output)."""
    table = Table(title=Text(f"Re-ranked {document['scene']}"))
    for column in ("object", "perception", "p", "re-ranked", "p'"):
        table.add_column(column, justify="right" if column in ("p", "p'") else "left")
    for object_id, entry in document["objects"].items():
        before, after = entry["label_before"], entry["label"]
        table.add_row(
            Text(object_id),
            Text(before),
            f"{entry['perception'][before]:.2f}",
            Text(after),
            f"{entry['reranked'][after]:.2f}",
            style="bold" if before != after else "",
        )
    console.print(table)


def detection_table(console: Console, name: str, detection: Detection) -> None:
    """Every segment of a cloud with its perceived and re-ranked label."""
    out = Table(title=Text(f"Objects in {name}"))
    for column in ("segment", "points", "perceived", "p", "label", "p'"):
        out.add_column(column, justify="right" if column in ("points", "p", "p'") else "left")
    for i, obj in enumerate(detection.segmented.scene.objects[1:], start=1):
        before, after = detection.labels_before[i - 1], detection.labels[i - 1]
        unknown = bool(detection.unknown[i])
        out.add_row(
            obj.id,
            str(len(detection.segmented.indices[i - 1])),
            Text(before),
            fmt(detection.perception[i].max(), 2),
            Text(after),
            # An Unknown has no probability: its best known class's would read as its own.
            "-" if unknown else fmt(detection.reranked[i].max(), 2),
        )
    console.print(out)
    n_unknown = int(detection.unknown.sum())
    if n_unknown:
        console.print(
            f"{n_unknown} segment(s) unlike every known class are Unknown, so p' is '-' (their "
            "best known class and its probability are kept in the JSON)",
            highlight=False,
        )


def segment_score_table(
    console: Console, name: str, parts: SegmentationScore, objects: SegmentationScore
) -> None:
    """Each labelled part's best IoU with a part found, and the summary of the parts' and the
    whole objects' scores."""
    table = Table(title=Text(f"Parts of {name} against its labels"))
    for column in ("part", "object", "points", "best IoU", "found", "segments in object"):
        table.add_column(column, justify="left" if column == "part" else "right")
    for part in parts.parts:
        table.add_row(
            str(part.label),
            str(part.object),
            str(part.n_points),
            f"{part.best_iou:.2f}",
            "yes" if part.found else "no",
            str(objects.segments_per_object.get(part.object, 0)),
        )
    console.print(table)
    found = sum(p.found for p in parts.parts)
    whole = sum(p.found for p in objects.parts)
    table_line = (
        "no labelled table points to measure the plane against"
        if math.isnan(parts.table_distance)
        else f"table plane {100 * parts.table_distance:.2f} cm from the labelled table (median)"
    )
    console.print(
        Text(
            f"{found} of {len(parts.parts)} parts found (IoU >= 0.5) among "
            f"{parts.n_segments} parts; {whole} of {len(objects.parts)} whole objects "
            f"among {objects.n_segments} segments; {table_line}"
        )
    )


def training_clouds_table(console: Console, clouds: Sequence[TrainingCloud]) -> None:
    """``pqsr train-perception``: each cloud's segments and the annotated classes matched."""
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
