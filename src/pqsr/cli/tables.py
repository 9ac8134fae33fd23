"""What the command line prints of an evaluation: results, comparisons, studies and searches.

Printing only; every number comes from the library. Names from the user's files are printed
literally (never as rich markup).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from rich.console import Console
from rich.table import Table
from rich.text import Text

if TYPE_CHECKING:
    pass


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def fmt(value: float | None, digits: int = 3) -> str:
    """A number with ``digits`` decimals; "-" for None or a non-finite value."""
    return "-" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def comparison(console: Console, results: dict[str, Any]) -> None:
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


def evaluation(
    console: Console, result: dict[str, Any], classes: Sequence[str], split: dict[str, Any]
) -> None:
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


def search_table(console: Console, result: dict[str, Any]) -> None:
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


def study_table(console: Console, study: dict[str, Any]) -> None:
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


def detector_table(console: Console, study: dict[str, Any]) -> None:
    """Each model behind each detector: accuracy and log-loss alone, re-ranked, calibrated."""
    for model in study["models"]:
        table = Table(
            title=Text(
                f"{model}, leave one desk out ({study['n_objects']} objects): accuracy / "
                "log-loss of the detector alone, re-ranked, and re-ranked calibrated"
            )
        )
        for column in ("detector", "alone", "re-ranked", "calibrated"):
            table.add_column(column, justify="left" if column == "detector" else "right")
        for spec, row in study["results"][model].items():
            calibrated = (
                f"{row['accuracy_calibrated']:.3f} / {row['log_loss_calibrated']:.3f}"
                if "accuracy_calibrated" in row
                else "-"
            )
            table.add_row(
                spec,
                f"{row['accuracy_before']:.3f} / {row['log_loss_before']:.3f}",
                f"{row['accuracy_after']:.3f} / {row['log_loss_after']:.3f}",
                calibrated,
            )
        console.print(table)
