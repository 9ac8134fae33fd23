"""What the command line prints: rich tables of knowledge, relations, re-ranking and results.

Printing only; every number comes from the library. Names from the user's files are printed
literally (never as rich markup).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

import numpy as np
from rich.console import Console
from rich.table import Table
from rich.text import Text

from ..core.scene import TABLE_CLASS
from ..relations.qualitative import RELATIONS

if TYPE_CHECKING:
    from ..pipeline.recognizer import Detection
    from ..relations.knowledge import SpatialKnowledge
    from ..segmentation.scoring import SegmentationScore


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def fmt(value: float | None, digits: int = 3) -> str:
    """A number with ``digits`` decimals; "-" for None or a non-finite value."""
    return "-" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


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


def comparison(console: Console, results: dict) -> None:
    table = Table(title="Models side by side on the same folds (pooled)")
    table.add_column("model")
    for column in (
        "accuracy before",
        "accuracy after",
        "macro-F1 before",
        "macro-F1 after",
        "log-loss before",
        "log-loss after",
        "fold accuracy after",
    ):
        table.add_column(column, justify="right")
    for name, (report, _) in results.items():
        spread = report["spread"]["accuracy_after"]
        table.add_row(
            name,
            *[
                fmt(report[f"{k}_{w}"])
                for k in ("accuracy", "macro_f1", "log_loss")
                for w in ("before", "after")
            ],
            f"{fmt(spread['mean'])} ± {fmt(spread['std'])}",
        )
    console.print(table)


def evaluation(console: Console, result: dict, classes: Sequence[str], split: dict) -> None:
    """One model's evaluation: the summary, per-class recall, Tables 2 and 3, per fold."""
    from ..evaluation.runs import column_best

    summary = Table(
        title=f"model {result['model']['name']}, {split['kind']} split: {result['n_objects']} "
        f"objects in {result['n_scenes']} scenes, {_count(len(result['folds']), 'fold')} "
        "(before: perception alone, after: with context)"
    )
    for column in ("", "before", "after", "fold mean ± std (before)", "fold mean ± std (after)"):
        summary.add_column(column, justify="left" if not column else "right")
    for key, label in (
        ("accuracy", "top-1 accuracy"),
        ("macro_f1", "macro-F1"),
        ("log_loss", "log-loss"),
    ):
        spread = result["spread"]
        summary.add_row(
            label,
            fmt(result[f"{key}_before"]),
            fmt(result[f"{key}_after"]),
            f"{fmt(spread[f'{key}_before']['mean'])} ± {fmt(spread[f'{key}_before']['std'])}",
            f"{fmt(spread[f'{key}_after']['mean'])} ± {fmt(spread[f'{key}_after']['std'])}",
        )
    console.print(summary)
    changes = result["context_changes"]
    console.print(
        f"Context put {_count(changes['corrected'], 'object')} right and overruled "
        f"{_count(changes['overruled'], 'right answer')}."
    )
    recall = Table(title="Per-class recall, and the objects context put right and overruled")
    recall.add_column("class")
    for column in ("objects", "before", "after", "put right", "overruled"):
        recall.add_column(column, justify="right")
    for c in classes:
        recall.add_row(
            Text(c),
            str(result["objects_per_class"][c]),
            fmt(result["recall_before"][c]),
            fmt(result["recall_after"][c]),
            str(changes["corrected_per_class"][c]),
            str(changes["overruled_per_class"][c]),
        )
    console.print(recall)
    for title, table, marks, digits in (
        (
            "Table 2 analogue: mean perception probability",
            result["table2"]["mean_probability"],
            result["headline_before"],
            3,
        ),
        (
            "Table 3 analogue: mean re-ranked score (P * FI unnormalised for the paper model)",
            result["table3"]["mean_score"],
            result["headline_after"],
            5,
        ),
    ):
        grid = Table(
            title=f"{title}; rows predicted, columns true; * = the column's highest",
            caption="a true class is marked ✓ when its column's highest value is on its own "
            "row (the paper's test), ✗ when not",
        )
        grid.add_column("predicted")
        for c in classes:
            mark = "✓" if marks[c] else "✗" if marks[c] is False else ""
            grid.add_column(Text(f"{c} {mark}"), justify="right")
        values = np.array(table, dtype=float)
        best = column_best(values)
        for i, c in enumerate(classes):
            cells = [("*" if best[i, j] else "") + fmt(v, digits) for j, v in enumerate(values[i])]
            grid.add_row(Text(c), *cells)
        console.print(grid)
    if len(result["folds"]) > 1:
        per_fold = Table(title="Per fold")
        for column in ("fold", "test groups", "objects", "before", "after"):
            per_fold.add_column(
                column, justify="right" if column in ("objects", "before", "after") else "left"
            )
        for fold in result["folds"]:
            per_fold.add_row(
                Text(fold["name"]),
                Text(groups(fold["test_groups"])),
                str(fold["n_objects"]),
                fmt(fold["accuracy_before"]),
                fmt(fold["accuracy_after"]),
            )
        console.print(per_fold)


def groups(names: list[str]) -> str:
    """A fold's test desks, at most three named."""
    return ",".join(names) if len(names) <= 3 else f"{len(names)} desks ({names[0]}, ...)"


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


def reranked_table(console: Console, document: dict) -> None:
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
        out.add_row(
            obj.id,
            str(len(detection.segmented.indices[i - 1])),
            Text(before),
            fmt(detection.perception[i].max(), 2),
            Text(after),
            fmt(detection.reranked[i].max(), 2),
        )
    console.print(out)
    n_unknown = int(detection.unknown.sum())
    if n_unknown:
        console.print(
            f"{n_unknown} segment(s) unlike every known class are Unknown (their best "
            "known class and its p' are kept in the JSON)",
            highlight=False,
        )


def search_table(console: Console, result: dict) -> None:
    """Search-area fractions of each model and baseline, overall and per class."""
    methods = result["methods"]
    classes = sorted({c for m in methods.values() for c in m["per_class"]})
    table = Table(
        title=Text(
            f"Where to look, leave one desk out: share of the table searched before finding the "
            f"object (median; {result['n_objects']} objects, {result['resolution']} m cells)"
        )
    )
    for column in ("method", "median", "mean", "log-density", *classes):
        table.add_column(Text(column), justify="left" if column == "method" else "right")
    for name, figures in methods.items():
        table.add_row(
            Text(name),
            fmt(figures["median"]),
            fmt(figures["mean"]),
            fmt(figures["mean_log_density"], 2),
            *[fmt(figures["per_class"][c]["median"]) for c in classes],
        )
    console.print(table)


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
    console.print(
        Text(
            f"{found} of {len(parts.parts)} parts found (IoU >= 0.5) among "
            f"{parts.n_segments} parts; {whole} of {len(objects.parts)} whole objects "
            f"among {objects.n_segments} segments; table plane "
            f"{100 * parts.table_distance:.2f} cm from the labelled table "
            "(median)"
        )
    )


def study_table(console: Console, study: dict) -> None:
    """Accuracy and log-loss after context of each model, per training desks and noise."""
    for key, title in (("desks", "training desks"), ("noise", "box noise (m)")):
        table = Table(
            title=Text(
                f"Leave one desk out: accuracy / log-loss with context, "
                f"by {title} (perception alone in brackets)"
            )
        )
        table.add_column(title)
        for model in study["models"]:
            table.add_column(model, justify="right")
        for point, figures in study[key].items():
            table.add_row(
                point,
                *[
                    f"{figures[m]['accuracy_after']:.3f} / {figures[m]['log_loss_after']:.3f} "
                    f"({figures[m]['accuracy_before']:.3f})"
                    for m in study["models"]
                ],
            )
        console.print(table)
