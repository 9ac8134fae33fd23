"""Evaluation output: the JSON document (schema ``pqsr-evaluation``) and the PNG report folder."""

from __future__ import annotations

import json
import platform
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from .._version import __version__
from ..errors import DataFileError
from ..io.atomic import all_or_none, read_back, write_json, write_text_atomic
from .picture_cache import PictureCache

if TYPE_CHECKING:
    from ..evaluation.experiment import Evaluation
    from ..evaluation.runs import Predictions
    from ..perception.front_ends import MissedObject
    from .figures import ReportFigures

SCHEMA_NAME = "pqsr-evaluation"
SCHEMA_VERSION = 2


def versions() -> dict[str, str]:
    """Versions of pqsr, Python and the numerical libraries, for the record."""
    import scipy
    import sklearn

    return {
        "pqsr": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "scikit-learn": sklearn.__version__,
    }


def evaluation_schema() -> dict[str, Any]:
    """The JSON Schema of :func:`evaluation_document`'s output (shipped with the package)."""
    text = resources.files("pqsr").joinpath("schemas/evaluation.schema.json").read_text("utf-8")
    return cast("dict[str, Any]", json.loads(text))


def evaluation_document(
    results: Mapping[str, tuple[dict[str, Any], object]], split: dict[str, Any]
) -> dict[str, Any]:
    """The ``--json`` document: schema tag, the first model's pooled figures at the top level,
    every model's under ``models`` when there are several, the split and the versions."""
    names = list(results)
    document = {
        "schema": SCHEMA_NAME,
        "schema_version": SCHEMA_VERSION,
        **results[names[0]][0],
        "split": split,
        "versions": versions(),
    }
    if len(names) > 1:
        document["models"] = {name: results[name][0] for name in names}
    return document


def write_evaluation(
    run: Evaluation,
    json_path: str | Path | None = None,
    report_dir: str | Path | None = None,
    predictions_path: str | Path | None = None,
) -> list[Path]:
    """Write an evaluation's ``--json`` document, its ``--report`` pictures (of its models
    fitted on all its training scenes, :meth:`Evaluation.report_models`) and its
    ``--predictions`` table (:func:`predictions_csv`), as asked: all of them, or none when one
    fails.

    Returns
    -------
    list of Path
        The files written.
    """
    models = run.report_models() if report_dir is not None else {}
    with all_or_none():
        written: list[Path] = []
        if predictions_path is not None:
            write_text_atomic(predictions_path, predictions_csv(run.results))
            written.append(Path(predictions_path))
        if json_path is not None:
            write_json(json_path, evaluation_document(run.results, run.split))
            written.append(Path(json_path))
        if report_dir is not None:
            from .figures import report_figures

            figures = report_figures(run.results, models, run.folds, run.observer)
            pictures = write_png_report(report_dir, figures)
            written += [path for paths in pictures.values() for path in paths]
            page = Path(report_dir) / "report.html"
            written.append(write_html_report(page, run.results, run.split, figures, pictures))
        return written


PREDICTION_COLUMNS: tuple[str, ...] = (
    "model",
    "fold",
    "scene",
    "object",
    "true",
    "before",
    "after",
    "true_before",
    "true_after",
)
"""Columns of :func:`predictions_csv`: the model and fold, the object, its true class, the
answer of perception alone and with context, and the probability each gave the true class."""


def predictions_csv(results: Mapping[str, tuple[dict[str, Any], Predictions]]) -> str:
    """Every evaluated object's answers, one CSV row per model, fold and object.

    Parameters
    ----------
    results : dict of model name to (report, pooled predictions)
        As :func:`pqsr.evaluation.runs.run_evaluation` returns them.

    Returns
    -------
    str
        A header of :data:`PREDICTION_COLUMNS`, then the rows in the order of the folds.
        Probabilities are written with 6 digits.
    """
    import csv
    import io

    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(PREDICTION_COLUMNS)
    for name, (report, pooled) in results.items():
        classes = report["settings"]["classes"]  # the class indices' names, in order
        folds = [f["name"] for f in report["folds"] for _ in range(f["n_objects"])]
        y = pooled.y
        answers = zip(pooled.before.argmax(axis=1), pooled.after.argmax(axis=1), strict=True)
        true_before = pooled.before[np.arange(len(y)), y]
        true_after = pooled.after[np.arange(len(y)), y]
        for row in zip(
            folds,
            pooled.scene_ids,
            pooled.object_ids,
            y,
            answers,
            true_before,
            true_after,
            strict=True,
        ):
            fold, scene, obj, truth, (before, after), p_before, p_after = row
            writer.writerow(
                [
                    name,
                    fold,
                    scene,
                    obj,
                    classes[truth],
                    classes[before],
                    classes[after],
                    f"{p_before:.6f}",
                    f"{p_after:.6f}",
                ]
            )
    return buffer.getvalue()


def write_png_report(directory: str | Path, figures: ReportFigures) -> dict[str, list[Path]]:
    """Draw the report's pictures into ``directory`` (created if needed).

    * ``tables_<model>.png``: Table 2 and Table 3 analogues side by side, for each model;
    * ``field_<model>_<relation>_<reference>_<target>.png`` (the parts that are set): the
      fields each model offers (:meth:`pqsr.models.base.SceneModel.report_fields`);
    * ``scene_<k>.png``: the evaluated scenes where context changed most labels, with the
      perceived and re-ranked labels, the changes and the errors marked.

    A picture already in the folder, drawn from the same data by the same code and unchanged
    since, is kept rather than drawn again (:mod:`pqsr.report.picture_cache`).

    Returns
    -------
    dict of str to list of Path
        The files written, under ``"tables:<model>"``, ``"fields:<model>"`` and ``"scene"``.
    """
    from .plots import plot_field, plot_scene, plot_tables

    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise DataFileError(
            directory, f"cannot create the report folder ({error.strerror})"
        ) from None
    _remove_stale_pictures(directory, figures)
    cache = PictureCache(directory)
    written: dict[str, list[Path]] = {}
    for name, (table2, table3, titles) in figures.tables.items():
        written[f"tables:{name}"] = [
            cache.picture(
                plot_tables, f"tables_{name}.png", [table2, table3], figures.classes, titles=titles
            )
        ]
    for name, fields in figures.fields.items():
        written[f"fields:{name}"] = [cache.picture(plot_field, f"{f.name}.png", f) for f in fields]
    written["scene"] = [
        cache.picture(plot_scene, f"scene_{k}.png", figure)
        for k, figure in enumerate(figures.scenes, start=1)
    ]
    cache.save()
    return written


PICTURE_NAMES = ("tables_*.png", "field_*.png", "scene_*.png")
"""What :func:`write_png_report` names its pictures: the only files of the folder it removes."""


def _remove_stale_pictures(directory: Path, figures: ReportFigures) -> None:
    """Remove the report's pictures of an earlier run that this one will not draw again
    (another model, fewer changed scenes): the folder then holds this report's pictures
    only, never a picture of other results beside them. Other files are left alone."""
    coming = {f"tables_{name}.png" for name in figures.tables}
    coming |= {f"{f.name}.png" for fields in figures.fields.values() for f in fields}
    coming |= {f"scene_{k}.png" for k in range(1, len(figures.scenes) + 1)}
    for pattern in PICTURE_NAMES:
        for old in directory.glob(pattern):
            if old.name not in coming and old.is_file() and not old.is_symlink():
                old.unlink()


def _image(path: Path) -> str:
    import base64

    data = base64.b64encode(read_back(path)).decode("ascii")
    return f'<img alt="{path.stem}" src="data:image/png;base64,{data}">'


def _html_table(
    table: Any, classes: Sequence[str], digits: int, marks: Mapping[str, bool | None]
) -> str:
    """A Table 2/3 grid; each true class's header marked as the terminal marks it: ✓ when its
    column's highest value is on its own row (the paper's test), ✗ when not."""
    import html

    from ..evaluation.runs import column_best

    values = np.array(table, dtype=float)
    best = column_best(values)
    names = [html.escape(c) for c in classes]
    signs: dict[bool | None, str] = {True: " ✓", False: " ✗"}
    header = "".join(
        f"<th>{name}{signs.get(marks.get(c), '')}</th>"
        for c, name in zip(classes, names, strict=True)
    )
    rows = [f"<tr><th>predicted \\ true</th>{header}</tr>"]
    for i, name in enumerate(names):
        cells = []
        for j, v in enumerate(values[i]):
            text = "" if not np.isfinite(v) else f"{v:.{digits}f}"
            cells.append(f'<td class="{"best" if best[i, j] else ""}">{text}</td>')
        rows.append(f"<tr><th>{name}</th>{''.join(cells)}</tr>")
    return '<table class="grid">' + "".join(rows) + "</table>"


def write_html_report(
    path: str | Path,
    results: dict[str, Any],
    split: dict[str, Any],
    figures: ReportFigures,
    pictures: dict[str, list[Path]],
    missed: Mapping[str, Sequence[MissedObject]] | None = None,
) -> Path:
    """A self-contained HTML report (pictures embedded): the models' figures side by side,
    Tables 2 and 3 of each, the potential fields, and a labelled scene, each with a sentence
    on what it shows.

    Parameters
    ----------
    results : dict of model name to (report, pooled)
    split : dict
    figures : ReportFigures
    pictures : dict with keys "tables:<model>", "fields:<model>", "scene" (lists of PNGs)
        As :func:`write_png_report` returns it.
    missed : dict of scene id to list of MissedObject, optional
        Annotated objects of the class set that no segment matched, and why (the demo's
        clouds); listed in the report.
    """
    import html

    from .scene3d import scene_3d_html, viewer_script

    path = Path(path)
    classes = figures.classes
    names = list(results)
    rows = []
    for name in names:
        report = results[name][0]
        rows.append(
            f"<tr><th>{html.escape(name)}</th>"
            + "".join(
                f"<td>{report[f'{k}_{w}']:.3f}</td>"
                for k in ("accuracy", "macro_f1", "log_loss")
                for w in ("before", "after")
            )
            + f"<td>{report['context_changes']['corrected']}</td>"
            + f"<td>{report['context_changes']['overruled']}</td>"
            + f"<td>{report['n_objects']}</td>"
            + f"<td>{html.escape(report['model']['context'])}</td></tr>"
        )
    n_missed = None if missed is None else sum(len(v) for v in missed.values())
    sections = [
        f"<h1>{html.escape(_title(split))}</h1>",
        f"<p>{_what_was_run(split, n_missed)}</p>",
    ]
    sections.append(
        '<section id="summary"><h2>Accuracy before and after</h2>'
        "<p><em>Before</em> is perception alone, <em>after</em> perception re-ranked with "
        "spatial context; log-loss is the mean of -log(probability of the true class), lower "
        "is better. <em>Put right</em> counts the objects perception had wrong and context "
        "right, <em>overruled</em> the right answers context changed to wrong ones.</p>"
        '<table class="grid">'
        "<tr><th>model</th><th>accuracy before</th><th>accuracy after</th>"
        "<th>macro-F1 before</th><th>macro-F1 after</th><th>log-loss before</th>"
        "<th>log-loss after</th><th>put right</th><th>overruled</th><th>objects</th>"
        "<th>context</th></tr>" + "".join(rows) + "</table></section>"
    )
    sections.append(_changes_per_class(results, classes))
    sections.append(
        '<section id="scene"><h2>Where context changed most</h2>'
        "<p>The evaluated scenes where context changed most labels, seen from above: the "
        "table's outline and each object's box, numbered; the list beside gives each object's "
        "label before and after context (perceived -> re-ranked), marks the ones context "
        "changed, and gives the true class where the label after context is wrong. Green: "
        "context put it right; red: wrong after context. Below each picture the same scene in "
        "3-D: drag to turn it, scroll to zoom, point at an object for its probabilities.</p>"
        + "".join(
            _image(p) + scene_3d_html(figure, f"view3d-{k}")
            for k, (p, figure) in enumerate(
                zip(pictures.get("scene", []), figures.scenes, strict=False), start=1
            )
        )
        + "</section>"
    )
    if missed:
        sections.append(_missed_section(missed))
    for name in names:
        report = results[name][0]
        third = figures.tables[name][2][1]
        sections.append(
            f'<section id="tables-{html.escape(name)}"><h2>Tables 2 and 3, model '
            f"{html.escape(name)}</h2>"
            "<p>Each column is a true class, each row a class the model could say: a cell is "
            "the mean score the model gave to its row's class over the objects of its column's "
            "class. The shaded cell is the column's highest; the paper's test is that it lies on "
            "the diagonal for every class (✓ where it does, ✗ where not).</p>"
            "<h3>Table 2: perception alone, mean probability</h3>"
            + _html_table(
                report["table2"]["mean_probability"], classes, 3, report["headline_before"]
            )
            + f"<h3>{html.escape(third)}</h3>"
            + _html_table(report["table3"]["mean_score"], classes, 4, report["headline_after"])
            + "</section>"
        )
    for name, text in figures.texts.items():
        fields = []
        for figure, picture in zip(
            figures.fields[name], pictures.get(f"fields:{name}", []), strict=False
        ):
            peak = float(figure.grid.values.max())
            empty = (
                '<p class="note">Nearly empty: no such pair was seen in the training scenes '
                f"(the largest value is {peak:.4f}).</p>"
                if not figure.diverging and peak < 0.01
                else ""
            )
            fields.append(f"<figure>{_image(picture)}{empty}</figure>")
        if not fields and not text:
            continue
        sections.append(
            f'<section id="fields-{html.escape(name)}"><h2>What the context of model '
            f"{html.escape(name)} learned from the training scenes</h2>"
            "<p>Seen from above, a reference object of typical size sits at the origin (cyan "
            f"box) and the viewer stands below the picture. {html.escape(text)}</p>"
            + "".join(fields)
            + "</section>"
        )
    versions_text = ", ".join(f"{k} {v}" for k, v in versions().items())
    sections.append(f"<footer><p>{html.escape(versions_text)}</p></footer>")
    style = (
        "body{font-family:sans-serif;max-width:1200px;margin:2em auto;color:#222}"
        "table.grid{border-collapse:collapse;margin:0.5em 0}"
        "table.grid td,table.grid th{border:1px solid #ccc;padding:3px 8px;text-align:right}"
        "td.best{background:#d8e8ff;font-weight:bold}img{max-width:100%;margin:0.5em 0}"
        "figure{display:inline-block;margin:0 1em 1em 0;vertical-align:top;max-width:48%}"
        "p.note{font-size:90%;color:#555;max-width:30em}"
    )
    document = (
        '<!DOCTYPE html><html><head><meta charset="utf-8"><title>pqsr report</title>'
        f"<style>{style}</style>{viewer_script()}</head><body>"
        + "".join(sections)
        + "</body></html>"
    )
    write_text_atomic(path, document)
    return path


def _changes_per_class(results: dict[str, Any], classes: Sequence[str]) -> str:
    """What context did to each class: perception's errors, put right, overruled, per model."""
    import html

    head = "".join(f'<th colspan="3">{html.escape(name)}</th>' for name in results)
    sub = "<th>errors before</th><th>put right</th><th>overruled</th>" * len(results)
    rows = []
    for c in classes:
        cells = []
        for report, _ in results.values():
            changes = report["context_changes"]
            errors = changes.get("errors_before_per_class", {}).get(c, "")
            cells.append(
                f"<td>{errors}</td><td>{changes['corrected_per_class'].get(c, 0)}</td>"
                f"<td>{changes['overruled_per_class'].get(c, 0)}</td>"
            )
        rows.append(f"<tr><th>{html.escape(c)}</th>{''.join(cells)}</tr>")
    return (
        '<section id="changes"><h2>What context did, class by class</h2>'
        "<p>For the objects of each true class: how many perception alone had wrong, how many "
        "of them context put right, and how many right answers it overruled.</p>"
        f'<table class="grid"><tr><th rowspan="2">class</th>{head}</tr><tr>{sub}</tr>'
        + "".join(rows)
        + "</table></section>"
    )


def _missed_section(missed: Mapping[str, Sequence[MissedObject]]) -> str:
    """Every annotated object no segment matched, and why; these are not scored."""
    import html

    rows = "".join(
        f"<tr><td>{html.escape(scene)}</td><td>{html.escape(m.id)}</td>"
        f'<td>{html.escape(m.label)}</td><td style="text-align:left">'
        f"{html.escape(m.reason)}</td></tr>"
        for scene, objects in missed.items()
        for m in objects
    )
    return (
        '<section id="missed"><h2>Objects the segmentation missed</h2>'
        "<p>Annotated objects that no segment matched (point sets overlapping by at least half "
        "of their union), and why; they are not scored.</p>"
        '<table class="grid"><tr><th>scene</th><th>object</th><th>class</th><th>why</th></tr>'
        + rows
        + "</table></section>"
    )


def _title(split: dict[str, Any]) -> str:
    return {
        "demo": "pqsr demo: the paper's experiment on simulated Kinect V2 desks",
        "desk": "pqsr evaluation: leave one desk out",
        "paper": "pqsr evaluation: the paper's protocol, 6 training and 20 evaluation scenes",
        "explicit": "pqsr evaluation: given training and test scenes",
    }.get(split.get("kind", ""), "pqsr evaluation")


def _what_was_run(split: dict[str, Any], missed: int | None) -> str:
    import html

    kind = split.get("kind")
    if kind == "demo":
        text = (
            f"{split['n_train']} training and {split['n_test']} evaluation scenes (seed "
            f"{split['seed']}); every cloud went through the point-cloud pipeline and its "
            "segments were matched to the annotations by point indices."
        )
        if split.get("n_annotated"):
            text += (
                f" Perception learned from the {split['n_train']} training clouds, context from "
                f"{split['n_annotated']} desks of {split['n_annotated_owners']} other owners "
                "annotated with boxes (as real data comes: many annotated desks, few clouds); "
                "the evaluation desks' owners are in neither."
            )
    elif kind == "desk":
        text = (
            "Each desk was evaluated once with models trained on all the other desks "
            "(a desk's scenes share its owner's habits)."
        )
    elif kind == "paper":
        text = (
            f"{split.get('repeats')} random draws (seed {split.get('seed')}) of 6 training "
            "and 20 evaluation scenes"
            + (", from different desks" if split.get("desk_disjoint") else "")
            + "."
        )
    else:
        text = "Models trained on the training scenes, evaluated on the test scenes."
    if missed:
        text += f" {missed} annotated objects were not segmented and are not scored."
    sources = ", ".join(split.get("sources", []) or split.get("train_sources", []))
    return html.escape(text + (f" Scenes: {sources}." if sources else ""))
