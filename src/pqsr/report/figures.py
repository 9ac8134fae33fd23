"""What the report shows, computed: the tables, the models' fields, and one labelled scene.

:func:`report_figures` turns an evaluation's results into plain data that
:mod:`pqsr.report.plots` draws and :mod:`pqsr.report.evaluation_report` lays out; drawing fits
nothing. The fields are those of the models themselves, each fitted once more on every training
scene of the evaluation (the union of the folds' training sets): the paper's Fig. 2 fields from the
paper model's Eq. 15 knowledge, and, when the learned model uses context, the fields it learned.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..core.scene import TABLE_CLASS
from ..evaluation.runs import Fold, Predictions
from ..models.registry import LearnedModel, PaperModel
from ..perception.front_ends import Observation, Observer
from .plots import FieldFigure, SceneFigure


@dataclass(frozen=True)
class ReportFigures:
    """Everything the report draws.

    Attributes
    ----------
    classes : tuple of str
    tables : dict of model name to (table2, table3, titles)
        Mean-score tables of shape (C, C), rows predicted, columns true.
    fields : list of FieldFigure
        The paper's Fig. 2 fields.
    learned_fields : list of FieldFigure
        Those of the learned model, when it uses context.
    learned_alpha : float or None
        The learned model's weight of context against perception.
    scene : SceneFigure or None
    """

    classes: tuple[str, ...]
    tables: dict[str, tuple[np.ndarray, np.ndarray, tuple[str, str]]]
    fields: list[FieldFigure]
    learned_fields: list[FieldFigure]
    learned_alpha: float | None
    scene: SceneFigure | None


def report_figures(
    results: Mapping[str, tuple[dict[str, Any], Predictions]],
    folds: Sequence[Fold],
    observer: Observer,
) -> ReportFigures:
    """The report's figures from :func:`pqsr.evaluation.runs.run_evaluation`'s results.

    Parameters
    ----------
    results : mapping of model name to (report, pooled predictions)
        The first model's predictions choose the scene shown.
    folds : sequence of Fold
        The evaluation's folds; the models are fitted once more on all their training scenes.
    observer : Observer
        The front end the evaluation used (it remembers what it observed).
    """
    classes = tuple(observer.classes)
    tables = {}
    for name, (report, _) in results.items():
        third = (
            "Re-ranked: mean P * FI (Table 3)"
            if report["model"]["name"] == "paper"
            else ("With learned context: mean probability (Table 3)")
        )
        tables[name] = (
            np.array(report["table2"]["mean_probability"], dtype=float),
            np.array(report["table3"]["mean_score"], dtype=float),
            ("Perception: mean probability (Table 2)", third),
        )
    training = {s.id: s for fold in folds for s in fold.train}
    items = [observer(s) for s in training.values()]
    paper = PaperModel().fit(items)
    seen = {c for c, n in zip(paper.classes_, paper.knowledge_.target_counts_, strict=True) if n}
    fields = [
        FieldFigure(
            "_".join(p for p in ("field", relation, reference, target) if p),
            paper.field_grid(reference, target, relation, _half_width(reference)),
            f"SPF {relation}({target or 'any class'}, {reference})",
            "f(r, target, reference) * r(t, s)",
            diverging=False,
        )
        for reference, target, relation in paper.report_fields()
        if reference in seen and (target is None or target in seen)
    ]
    learned_fields, alpha = [], None
    if "learned" in results:
        learned = LearnedModel().fit(items)
        if learned.context_ is not None:
            alpha = learned.alpha_
            learned_fields = [
                FieldFigure(
                    f"learned_{reference}_{target}",
                    learned.field_grid(reference, target, relation, _half_width(reference)),
                    f"learned: a {reference} at the origin, evidence for {target} (all relations)",
                    f"logit of {target} minus mean logit",
                    diverging=True,
                )
                for reference, target, relation in learned.report_fields()
                if reference in seen and target in seen
            ]
    first = next(iter(results))
    scene = _scene_figure(results[first][1], folds, observer, classes, first)
    return ReportFigures(classes, tables, fields, learned_fields, alpha, scene)


def _half_width(reference: str) -> float:
    """How far around a reference a field is drawn: the table's reach, or a desk object's."""
    return 1.3 if reference == TABLE_CLASS else 0.8


def _scene_figure(
    pooled: Predictions,
    folds: Sequence[Fold],
    observer: Observer,
    classes: tuple[str, ...],
    model: str,
) -> SceneFigure | None:
    """The evaluated scene where context changed most labels (the first such)."""
    if not len(pooled.y):
        return None
    changed = np.argmax(pooled.before, axis=1) != np.argmax(pooled.after, axis=1)
    ids = np.array(pooled.scene_ids)
    names, first = np.unique(ids, return_index=True)
    counts = {n: int(changed[ids == n].sum()) for n in names}
    best = max(names[np.argsort(first)], key=lambda n: counts[n])
    annotated = next(s for fold in folds for s in fold.test if s.id == best)
    observed = observer(annotated)
    rows = [i for i, s in enumerate(pooled.scene_ids) if s == best]
    figure = evaluated_scene_figure(observed, pooled, rows, classes)
    views = getattr(observer, "views", {})
    note = (
        f"Model {model}: context changed {counts[best]} label(s) here, more than in any other "
        "evaluated scene."
        if counts[best]
        else f"Model {model}: context changed no label in "
        "any evaluated scene; this is the first one."
    )
    return replace(figure, view=views.get(best), note=note)


def evaluated_scene_figure(
    observed: Observation, pooled: Predictions, rows: Sequence[int], classes: Sequence[str]
) -> SceneFigure:
    """Captions ``id / perceived -> re-ranked (/ true)`` for the scored objects of a scene."""
    by_id = {pooled.object_ids[i]: i for i in rows}
    captions, wrong = [], []
    for obj, label in zip(observed.scene.objects, observed.labels, strict=True):
        if obj.label == TABLE_CLASS and obj.id not in by_id:
            captions.append("")
            wrong.append(False)
        elif obj.id in by_id:
            i = by_id[obj.id]
            before = classes[int(np.argmax(pooled.before[i]))]
            after = classes[int(np.argmax(pooled.after[i]))]
            true = classes[int(label)]
            lines = [obj.id, f"{before} -> {after}"] + ([f"true: {true}"] if after != true else [])
            # The table is the frame the others stand in: captioned only when it is wrong.
            right_table = obj.label == TABLE_CLASS and after == true
            captions.append("" if right_table else "\n".join(lines))
            wrong.append(after != true)
        else:
            captions.append(f"{obj.id}\n(not scored)")
            wrong.append(False)
    return SceneFigure(observed.scene, captions, wrong)
