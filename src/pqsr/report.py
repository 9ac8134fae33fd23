"""Evaluation output: the JSON document (schema ``pqsr-evaluation``) and the PNG report folder."""

from __future__ import annotations

import json
import platform
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ._version import __version__
from .errors import DataFileError
from .io.atomic import write_text_atomic

if TYPE_CHECKING:
    from .evaluation import Fold
    from .figures import ReportFigures
    from .observers import Observer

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


def evaluation_schema() -> dict:
    """The JSON Schema of :func:`evaluation_document`'s output (shipped with the package)."""
    text = resources.files("pqsr").joinpath("schemas/evaluation.schema.json").read_text("utf-8")
    return json.loads(text)


def evaluation_document(results: Mapping[str, tuple[dict, object]], split: dict) -> dict:
    """The ``--json`` document: schema tag, the first model's pooled figures at the top level,
    every model's under ``models`` when there are several, the split and the versions."""
    names = list(results)
    document = {"schema": SCHEMA_NAME, "schema_version": SCHEMA_VERSION, **results[names[0]][0],
                "split": split, "versions": versions()}  # fmt: skip
    if len(names) > 1:
        document["models"] = {name: results[name][0] for name in names}
    return document


def write_evaluation(
    results: dict,
    split: dict,
    folds: Sequence[Fold],
    observer: Observer,
    json_path: str | Path | None = None,
    report_dir: str | Path | None = None,
) -> list[Path]:
    """Write an evaluation's ``--json`` document and its ``--report`` pictures, as asked.

    Returns
    -------
    list of Path
        The files written.
    """
    written: list[Path] = []
    if json_path is not None:
        write_json(json_path, evaluation_document(results, split))
        written.append(Path(json_path))
    if report_dir is not None:
        from .figures import report_figures

        pictures = write_png_report(report_dir, report_figures(results, folds, observer))
        written += [path for paths in pictures.values() for path in paths]
    return written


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


def write_png_report(directory: str | Path, figures: ReportFigures) -> dict[str, list[Path]]:
    """Draw the report's pictures into ``directory`` (created if needed).

    * ``tables_<model>.png``: Table 2 and Table 3 analogues side by side, for each model;
    * ``field_<relation>_<reference>[_<target>].png``: the paper's fields
      (:data:`pqsr.figures.PAPER_FIELDS`);
    * ``learned_<reference>_<target>.png``, when the learned model uses context: its fields
      (:data:`pqsr.figures.LEARNED_FIELDS`);
    * ``scene.png``: the evaluated scene where context changed most labels, with the
      perceived and re-ranked labels and the errors marked.

    Returns
    -------
    dict of str to list of Path
        The files written, under ``"tables:<model>"``, ``"fields"``, ``"learned"`` and
        ``"scene"``.
    """
    from .plots import plot_field, plot_scene, plot_tables

    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise DataFileError(
            directory, f"cannot create the report folder ({error.strerror})"
        ) from None
    written: dict[str, list[Path]] = {}
    for name, (table2, table3, titles) in figures.tables.items():
        written[f"tables:{name}"] = [
            plot_tables([table2, table3], figures.classes, directory / f"tables_{name}.png", titles)
        ]
    written["fields"] = [plot_field(f, directory / f"{f.name}.png") for f in figures.fields]
    written["learned"] = [
        plot_field(f, directory / f"{f.name}.png") for f in figures.learned_fields
    ]
    written["scene"] = (
        [plot_scene(figures.scene, directory / "scene.png")] if figures.scene is not None else []
    )
    return written


def _image(path: Path) -> str:
    import base64

    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return f'<img alt="{path.stem}" src="data:image/png;base64,{data}">'


def _html_table(table, classes: Sequence[str], digits: int) -> str:
    import html

    from .evaluation import column_best

    values = np.array(table, dtype=float)
    best = column_best(values)
    names = [html.escape(c) for c in classes]
    rows = ["<tr><th>predicted \\ true</th>" + "".join(f"<th>{c}</th>" for c in names) + "</tr>"]
    for i, name in enumerate(names):
        cells = []
        for j, v in enumerate(values[i]):
            text = "" if not np.isfinite(v) else f"{v:.{digits}f}"
            cells.append(f'<td class="{"best" if best[i, j] else ""}">{text}</td>')
        rows.append(f"<tr><th>{name}</th>{''.join(cells)}</tr>")
    return '<table class="grid">' + "".join(rows) + "</table>"


def write_html_report(
    path: str | Path,
    results: dict,
    split: dict,
    figures: ReportFigures,
    pictures: dict[str, list[Path]],
    missed: int,
) -> Path:
    """A self-contained HTML report (pictures embedded): the models' figures, Tables 2 and 3
    with their heat maps, the potential fields, and a labelled scene.

    Parameters
    ----------
    results : dict of model name to (report, pooled)
    split : dict
    figures : ReportFigures
    pictures : dict with keys "tables:<model>", "fields", "learned", "scene" (lists of PNGs)
        As :func:`write_png_report` returns it.
    missed : int
        Annotated objects of the class set that no segment matched.
    """
    import html

    path = Path(path)
    classes = figures.classes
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
        alpha = figures.learned_alpha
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
    note = "" if figures.scene is None else f"<p>{html.escape(figures.scene.note)}</p>"
    sections.append(
        '<section id="scene"><h2>One evaluation scene: perceived and re-ranked '
        "labels (red: wrong)</h2>" + note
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
