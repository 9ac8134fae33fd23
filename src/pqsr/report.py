"""Evaluation output: the JSON document (schema ``pqsr-evaluation``) and the PNG report folder."""

from __future__ import annotations

import json
import platform
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

import numpy as np

from . import __version__
from .errors import DataFileError
from .evaluation import EvaluationSettings, Fold, Predictions
from .io.atomic import write_text_atomic
from .knowledge import SpatialKnowledge
from .scene import Scene

SCHEMA_NAME = "pqsr-evaluation"
SCHEMA_VERSION = 1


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


def evaluation_schema() -> dict:
    """The JSON Schema of :func:`evaluation_document`'s output (shipped with the package)."""
    text = resources.files("pqsr").joinpath("schemas/evaluation.schema.json").read_text("utf-8")
    return json.loads(text)


def evaluation_document(report: dict, split: dict) -> dict:
    """The ``--json`` document: schema tag, pooled figures at the top level, split, versions."""
    return {"schema": SCHEMA_NAME, "schema_version": SCHEMA_VERSION, **report, "split": split,
            "versions": versions()}  # fmt: skip


def write_json(path: str | Path, document: dict) -> None:
    """Write a document as indented JSON, atomically; NaN is written as null."""
    write_text_atomic(path, json.dumps(_finite(document), indent=1) + "\n")


def _finite(value):
    if isinstance(value, float) and not np.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def write_png_report(
    directory: str | Path,
    report: dict,
    classes: Sequence[str],
    training: Sequence[Scene],
    pooled: Predictions,
    folds: Sequence[Fold],
    settings: EvaluationSettings,
) -> list[Path]:
    """Write the report's pictures into ``directory`` (created if needed).

    * ``tables.png``: Table 2 and Table 3 analogues side by side;
    * ``field_<relation>_<reference>[_<target>].png``: the paper's fields
      (:data:`pqsr.plots.PAPER_FIELDS`) from Eq. 15 knowledge learned on ``training``;
    * ``learned_<reference>_<target>.png``, for the learned model: the fields it uses
      (:data:`pqsr.plots.LEARNED_FIELDS`), from a model fitted on ``training``;
    * ``scene.png``: the evaluated scene where context changed most labels, with the
      perceived and re-ranked labels and the errors marked.

    Returns
    -------
    list of Path
        The files written.
    """
    from .evaluation import observe, restrict
    from .models import LearnedModel
    from .plots import (
        LEARNED_FIELDS,
        PAPER_FIELDS,
        plot_field,
        plot_learned_field,
        plot_scene,
        plot_tables,
    )

    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise DataFileError(
            directory, f"cannot create the report folder ({error.strerror})"
        ) from None
    title = "Re-ranked: mean P * FI (Table 3)" if report["model"]["name"] == "paper" else (
        "With learned context: mean probability (Table 3)")  # fmt: skip
    written = [
        plot_tables(
            [np.array(report["table2"]["mean_probability"], dtype=float),
             np.array(report["table3"]["mean_score"], dtype=float)],
            classes,
            directory / "tables.png",
            ("Perception: mean probability (Table 2)", title),
        )
    ]  # fmt: skip
    knowledge = SpatialKnowledge(classes=classes).fit(
        restrict(s, classes, "drop")[0] for s in training
    )
    seen = {c for c, n in zip(knowledge.classes_, knowledge.target_counts_, strict=True) if n > 0}
    for relation, reference, target in PAPER_FIELDS:
        if reference not in seen or (target is not None and target not in seen):
            continue
        name = "_".join(p for p in ("field", relation, reference, target) if p)
        half = 1.3 if reference == "Table" else 0.8
        written.append(
            plot_field(knowledge, relation, reference, directory / f"{name}.png", target, half)
        )
    if report["model"]["name"] == "learned":
        model = LearnedModel(classes).fit([observe(s, settings) for s in training])
        for reference, target in LEARNED_FIELDS if model.context_ is not None else ():
            if reference in seen and target in seen:
                path = directory / f"learned_{reference}_{target}.png"
                written.append(plot_learned_field(model, knowledge, reference, target, path,
                                                  half_width=0.8))  # fmt: skip
    scene = _most_changed_scene(pooled, folds)
    if scene is not None:
        evaluated, _ = restrict(scene, classes, settings.others)
        rows = [i for i, s in enumerate(pooled.scene_ids) if s == scene.id]
        by_id = {pooled.object_ids[i]: i for i in rows}
        before = [classes[int(np.argmax(pooled.before[by_id[o]]))] if o in by_id else "-"
                  for o in evaluated.ids]  # fmt: skip
        after = [classes[int(np.argmax(pooled.after[by_id[o]]))] if o in by_id else "-"
                 for o in evaluated.ids]  # fmt: skip
        written.append(plot_scene(evaluated, directory / "scene.png", None, before, after))
    return written


def _most_changed_scene(pooled: Predictions, folds: Sequence[Fold]) -> Scene | None:
    if not len(pooled.y):
        return None
    changed = np.argmax(pooled.before, axis=1) != np.argmax(pooled.after, axis=1)
    ids = np.array(pooled.scene_ids)
    names, first = np.unique(ids, return_index=True)
    counts = {n: int(changed[ids == n].sum()) for n in names}
    best = max(names[np.argsort(first)], key=lambda n: counts[n])
    for fold in folds:
        for scene in fold.test:
            if scene.id == best:
                return scene
    return None


def _image(path: Path) -> str:
    import base64

    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return f'<img alt="{path.stem}" src="data:image/png;base64,{data}">'


def _html_table(table, classes: Sequence[str], digits: int) -> str:
    values = np.array(table, dtype=float)
    rows = ["<tr><th>predicted \\ true</th>" + "".join(f"<th>{c}</th>" for c in classes) + "</tr>"]
    for i, name in enumerate(classes):
        cells = []
        for j in range(len(classes)):
            v = values[i, j]
            best = np.isfinite(values[:, j]).any() and np.nanargmax(values[:, j]) == i
            text = "" if not np.isfinite(v) else f"{v:.{digits}f}"
            cells.append(f'<td class="{"best" if best else ""}">{text}</td>')
        rows.append(f"<tr><th>{name}</th>{''.join(cells)}</tr>")
    return '<table class="grid">' + "".join(rows) + "</table>"


def write_html_report(
    path: str | Path,
    results: dict,
    split: dict,
    classes: Sequence[str],
    pictures: dict[str, list[Path]],
    missed: int,
) -> Path:
    """A self-contained HTML report (pictures embedded): the models' figures, Tables 2 and 3
    with their heat maps, the potential fields, and a labelled scene.

    Parameters
    ----------
    results : dict of model name to (report, pooled)
    split : dict
    classes : sequence of str
    pictures : dict with keys "tables:<model>", "fields", "learned", "scene" (lists of PNGs)
    missed : int
        Annotated objects of the class set that no segment matched.
    """
    import html

    path = Path(path)
    names = list(results)
    rows = []
    for name in names:
        report = results[name][0]
        rows.append(
            f"<tr><th>{name}</th>"
            + "".join(
                f"<td>{report[f'{k}_{w}']:.3f}</td>"
                for k in ("accuracy", "macro_f1", "log_loss")
                for w in ("before", "after")
            )
            + f"<td>{report['n_objects']}</td>"
            + f"<td>{html.escape(report['model']['context'])}</td></tr>"
        )
    sections = [
        "<h1>pqsr demo: the paper's experiment on simulated Kinect V2 desks</h1>",
        f"<p>{split['n_train']} training and {split['n_test']} evaluation scenes (seed "
        f"{split['seed']}), every cloud through the point-cloud pipeline; segments matched to "
        f"the annotations by point indices; {missed} annotated objects were not segmented "
        "and are not scored. <em>before</em>: perception alone; <em>after</em>: with spatial "
        "context.</p>",
        '<section id="summary"><h2>Accuracy before and after</h2><table class="grid">'
        "<tr><th>model</th><th>accuracy before</th><th>accuracy after</th>"
        "<th>macro-F1 before</th><th>macro-F1 after</th><th>log-loss before</th>"
        "<th>log-loss after</th><th>objects</th><th>context</th></tr>"
        + "".join(rows)
        + "</table></section>",
    ]
    for name in names:
        report = results[name][0]
        third = "mean P * FI (unnormalised)" if name == "paper" else "mean probability"
        sections.append(
            f'<section id="tables-{name}"><h2>Tables 2 and 3, model {name}</h2>'
            "<h3>Table 2: mean perception probability (rows predicted, columns true)</h3>"
            + _html_table(report["table2"]["mean_probability"], classes, 3)
            + f"<h3>Table 3: {third} after context</h3>"
            + _html_table(report["table3"]["mean_score"], classes, 4)
            + "".join(_image(p) for p in pictures.get(f"tables:{name}", []))
            + "</section>"
        )
    sections.append(
        '<section id="fields"><h2>Spatial potential fields (Fig. 2), learned from '
        "the training scenes</h2>"
        + "".join(_image(p) for p in pictures.get("fields", []))
        + "</section>"
    )
    if pictures.get("learned"):
        alpha = results.get("learned", ({"model": {}},))[0]["model"].get("alpha")
        weight = (
            ""
            if alpha is None
            else f"<p>Weight of this context against perception, chosen on the training desks: "
            f"alpha = {alpha:.2f}{' (not used: it did not help there)' if alpha == 0 else ''}.</p>"
        )
        sections.append(
            '<section id="learned-fields"><h2>The fields the learned model uses</h2>'
            + weight
            + "".join(_image(p) for p in pictures["learned"])
            + "</section>"
        )
    sections.append(
        '<section id="scene"><h2>One evaluation scene: perceived and re-ranked '
        "labels (red: wrong)</h2>"
        + "".join(_image(p) for p in pictures.get("scene", []))
        + "</section>"
    )
    versions_text = ", ".join(f"{k} {v}" for k, v in versions().items())
    sections.append(f"<footer><p>{html.escape(versions_text)}</p></footer>")
    style = (
        "body{font-family:sans-serif;max-width:1200px;margin:2em auto;color:#222}"
        "table.grid{border-collapse:collapse;margin:0.5em 0}"
        "table.grid td,table.grid th{border:1px solid #ccc;padding:3px 8px;text-align:right}"
        "td.best{background:#d8e8ff;font-weight:bold}img{max-width:100%;margin:0.5em 0}"
    )
    document = (
        '<!DOCTYPE html><html><head><meta charset="utf-8"><title>pqsr demo</title>'
        f"<style>{style}</style></head><body>" + "".join(sections) + "</body></html>"
    )
    write_text_atomic(path, document)
    return path
