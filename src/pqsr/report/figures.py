"""What the report shows, computed: the tables, the models' fields, and one labelled scene.

:func:`report_figures` turns an evaluation's results and its fitted models into plain data that
:mod:`pqsr.report.plots` draws and :mod:`pqsr.report.evaluation_report` lays out; drawing fits
nothing. Each model says which of its fields are worth a look and how to caption them
(:meth:`pqsr.models.base.SceneModel.report_fields`); this module names no model.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..core.scene import TABLE_CLASS
from ..evaluation.runs import Fold, Predictions
from ..models.base import SceneModel
from ..perception.front_ends import Observation, Observer
from .plots import FieldFigure, SceneFigure

TABLE2_TITLE = "Perception: mean probability (Table 2)"
CHANGED_SCENES = 3
"""Scenes the report shows where context changed most labels."""


@dataclass(frozen=True)
class ReportFigures:
    """Everything the report draws.

    Attributes
    ----------
    classes : tuple of str
    tables : dict of model name to (table2, table3, titles)
        Mean-score tables of shape (C, C), rows predicted, columns true.
    fields : dict of model name to list of FieldFigure
        The fields each model offers (:meth:`SceneModel.report_fields`), maybe none.
    texts : dict of model name to str
        How to read each model's fields (:meth:`SceneModel.report_text`).
    scenes : list of SceneFigure
        The evaluated scenes where context changed most labels (at most
        :data:`CHANGED_SCENES`; the first scene when it changed none).
    """

    classes: tuple[str, ...]
    tables: dict[str, tuple[np.ndarray, np.ndarray, tuple[str, str]]]
    fields: dict[str, list[FieldFigure]]
    texts: dict[str, str]
    scenes: list[SceneFigure]


def report_figures(
    results: Mapping[str, tuple[dict[str, Any], Predictions]],
    models: Mapping[str, SceneModel],
    folds: Sequence[Fold],
    observer: Observer,
) -> ReportFigures:
    """The report's figures from :func:`pqsr.evaluation.runs.run_evaluation`'s results.

    Parameters
    ----------
    results : mapping of model name to (report, pooled predictions)
        The first model's predictions choose the scene shown.
    models : mapping of model name to fitted SceneModel
        The models whose fields are drawn, fitted as the caller chose
        (:func:`pqsr.evaluation.runs.fit_on_all_training`); one for each of ``results``.
    folds : sequence of Fold
        The evaluation's folds.
    observer : Observer
        The front end the evaluation used (it remembers what it observed).
    """
    classes = tuple(observer.classes)
    tables = {
        name: (
            np.array(report["table2"]["mean_probability"], dtype=float),
            np.array(report["table3"]["mean_score"], dtype=float),
            (TABLE2_TITLE, models[name].context_table_title),
        )
        for name, (report, _) in results.items()
    }
    fields = {
        name: [
            FieldFigure(
                f"field_{name}_{view.name}",
                model.field_grid(view.reference, view.target, view.relation, view.half_width),
                view.title,
                view.value,
                view.diverging,
            )
            for view in model.report_fields()
        ]
        for name, model in models.items()
    }
    texts = {name: model.report_text() for name, model in models.items()}
    first = next(iter(results))
    scenes = _scene_figures(results[first][1], folds, observer, classes, first)
    return ReportFigures(classes, tables, fields, texts, scenes)


def _scene_figures(
    pooled: Predictions,
    folds: Sequence[Fold],
    observer: Observer,
    classes: tuple[str, ...],
    model: str,
) -> list[SceneFigure]:
    """The evaluated scenes where context changed most labels, most first (ties in order);
    the first scene alone when context changed none."""
    if not len(pooled.y):
        return []
    changed = np.argmax(pooled.before, axis=1) != np.argmax(pooled.after, axis=1)
    ids = np.array(pooled.scene_ids)
    names, first = np.unique(ids, return_index=True)
    in_order = list(names[np.argsort(first)])
    counts = {n: int(changed[ids == n].sum()) for n in names}
    chosen = sorted((n for n in in_order if counts[n]), key=lambda n: -counts[n])
    chosen = chosen[:CHANGED_SCENES] or in_order[:1]
    views = getattr(observer, "views", {})
    figures = []
    for rank, name in enumerate(chosen, start=1):
        annotated = next(s for fold in folds for s in fold.test if s.id == name)
        rows = [i for i, s in enumerate(pooled.scene_ids) if s == name]
        figure = evaluated_scene_figure(observer(annotated), pooled, rows, classes)
        most = "the most" if rank == 1 else f"the {_ORDINALS.get(rank, f'{rank}th')} most"
        note = (
            f"Model {model}: context changed {counts[name]} label(s) here (green: put right, "
            f"red: wrong after context), {most} of any evaluated scene."
            if counts[name]
            else f"Model {model}: context changed no label in any evaluated scene; this is "
            "the first one."
        )
        figures.append(replace(figure, view=views.get(name), note=note))
    return figures


_ORDINALS = {2: "second", 3: "third"}


def evaluated_scene_figure(
    observed: Observation, pooled: Predictions, rows: Sequence[int], classes: Sequence[str]
) -> SceneFigure:
    """Captions ``id / perceived -> re-ranked (/ true)`` for the scored objects of a scene."""
    by_id = {pooled.object_ids[i]: i for i in rows}
    captions, wrong, changed, details = [], [], [], []
    for obj, label in zip(observed.scene.objects, observed.labels, strict=True):
        details.append(f"{obj.id} (not scored)")
        if obj.label == TABLE_CLASS and obj.id not in by_id:
            captions.append("")
            wrong.append(False)
            changed.append(False)
        elif obj.id in by_id:
            i = by_id[obj.id]
            before = classes[int(np.argmax(pooled.before[i]))]
            after = classes[int(np.argmax(pooled.after[i]))]
            true = classes[int(label)]
            mark = " (changed by context)" if before != after else ""
            lines = [obj.id, f"{before} -> {after}{mark}"]
            lines += [f"true: {true}"] if after != true else []
            # The table is the frame the others stand in: captioned only when it is wrong.
            right_table = obj.label == TABLE_CLASS and after == true
            captions.append("" if right_table else "\n".join(lines))
            wrong.append(after != true)
            changed.append(before != after)
            p_before = float(np.max(pooled.before[i]))
            p_after = float(np.max(pooled.after[i]))
            verdict = "right" if after == true else f"wrong, true {true}"
            details[-1] = (
                f"{obj.id}: perception {before} {p_before:.2f}, with context {after} "
                f"{p_after:.2f} ({verdict})"
            )
        else:
            captions.append(f"{obj.id}\n(not scored)")
            wrong.append(False)
            changed.append(False)
    return SceneFigure(observed.scene, captions, wrong, changed=changed, details=details)
