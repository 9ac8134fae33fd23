"""A detector's class probabilities in, re-ranked distributions out (``pqsr rerank``'s files).

The input is a JSON object from object id to ``{class: probability}``, one entry per object of
the scene (the table may be left out: it is then surely the ``Table``, when that is a known
class); classes an entry does not name get 0, classes the model does not know are left out
with a warning, and rows are normalised. The output is
``{"scene", "knowledge", "classes", "objects": {id: {"perception", "field_intensity",
"reranked", "label_before", "label"}}}``.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar, Protocol, cast

import numpy as np

from ..core.scene import TABLE_CLASS, Scene
from ..errors import DataFileError, PqsrWarning, some_of
from .files import read_json


def read_probabilities(path: str | Path, scene: Scene, classes: Sequence[str]) -> np.ndarray:
    """Read a detector's per-object class probabilities into a ``(k, C)`` matrix.

    Parameters
    ----------
    path : str or Path
    scene : Scene
        Its objects are the rows, in scene order.
    classes : sequence of str
        The columns.

    Returns
    -------
    ndarray of shape (k, C)
        Rows sum to 1.

    Raises
    ------
    DataFileError
        On bad JSON, a missing object, an unknown class, or an invalid probability.
    """
    data = read_json(path)
    if not isinstance(data, dict):
        raise DataFileError(path, 'expected {"object id": {"Class": probability}}')
    return probability_rows(data, scene, classes, path)


def probability_rows(
    data: dict[str, Any], scene: Scene, classes: Sequence[str], path: str | Path
) -> np.ndarray:
    """One scene's ``{object id: {class: probability}}`` as a ``(k, C)`` matrix (see
    :func:`read_probabilities`); errors name ``path``."""
    classes = [str(c) for c in classes]
    table = TABLE_CLASS in classes
    missing = [
        o.id for o in scene.objects if o.id not in data and not (table and o.label == TABLE_CLASS)
    ]
    if missing:
        raise DataFileError(
            path, f"no probabilities for object(s) {some_of(missing)} of {scene.id}"
        )
    extra = sorted(set(data) - set(scene.ids))
    if extra:
        raise DataFileError(path, f"object(s) {some_of(extra)} are not in scene {scene.id}")
    index = {c: j for j, c in enumerate(classes)}
    P = np.zeros((len(scene), len(classes)))
    ignored: set[str] = set()
    for i, obj in enumerate(scene.objects):
        object_id = obj.id
        if object_id not in data:  # the table, left out
            P[i, index[TABLE_CLASS]] = 1.0
            continue
        row = data[object_id]
        if not isinstance(row, dict) or not row:
            raise DataFileError(path, f"object {object_id!r}: expected a class-probability map")
        for name, value in row.items():
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not (np.isfinite(value) and value >= 0)
            ):
                raise DataFileError(
                    path, f"object {object_id!r}: probability of {name} must be a number >= 0"
                )
            if name not in index:
                ignored.add(str(name))
                continue
            P[i, index[name]] = value
        if P[i].sum() <= 0:
            raise DataFileError(
                path,
                f"object {object_id!r}: no probability for any known class ({', '.join(classes)})",
            )
    if ignored:
        warnings.warn(
            f"{path}: left out the class(es) {some_of(sorted(ignored))}, which the model does "
            f"not know (it knows {some_of(classes, 20)})",
            PqsrWarning,
            stacklevel=2,
        )
    P /= P.max(axis=1, keepdims=True)  # scores as large as 1e308 sum without overflow
    return cast("np.ndarray", P / P.sum(axis=1, keepdims=True))


class Reranker(Protocol):
    """What re-ranks a detector's distributions: a model file's model or a knowledge file's
    knowledge (:class:`pqsr.models.base.SceneModel`,
    :class:`pqsr.relations.knowledge.SpatialKnowledge`)."""

    classes_: tuple[str, ...]
    context_name: ClassVar[str]
    source_name: ClassVar[str]

    def context(self, scene: Scene, probabilities: np.ndarray) -> np.ndarray: ...

    def rerank(self, scene: Scene, probabilities: np.ndarray) -> np.ndarray: ...


def reranked_document(
    scene: Scene, reranker: Reranker, perception: np.ndarray, source: str
) -> dict[str, Any]:
    """``pqsr rerank``'s output for one scene (JSON-ready): each object's perception, the
    reranker's context term (under its :attr:`~Reranker.context_name`) and the re-ranked
    distribution; ``perception`` has shape (k, C), ``source`` names the reranker's file."""
    classes = list(reranker.classes_)
    context = reranker.context(scene, perception)
    reranked = reranker.rerank(scene, perception)
    return {
        "scene": scene.id,
        reranker.source_name: source,
        "classes": classes,
        "objects": {
            object_id: {
                "perception": dict(zip(classes, perception[i].tolist(), strict=True)),
                reranker.context_name: dict(zip(classes, context[i].tolist(), strict=True)),
                "reranked": dict(zip(classes, reranked[i].tolist(), strict=True)),
                "label_before": classes[int(np.argmax(perception[i]))],
                "label": classes[int(np.argmax(reranked[i]))],
            }
            for i, object_id in enumerate(scene.ids)
        },
    }


MAX_CONFUSION_BYTES = 1 << 20
"""The largest confusion CSV read (a 300-class table of counts fits many times)."""


def read_confusion(path: str | Path, classes: Sequence[str]) -> np.ndarray:
    """A detector's confusion counts from a CSV file, in the order of ``classes``.

    The first row names the predicted classes (its first cell is free, e.g.
    ``true\\predicted``), each further row starts with a true class and gives the counts of
    each predicted class: every class of ``classes`` once as a row and as a column, in any
    order, the counts finite and non-negative.

    Returns
    -------
    ndarray of shape (C, C)
        ``[true, predicted]`` counts.

    Raises
    ------
    DataFileError
        Naming the file and the problem.
    """
    import csv
    import io

    from .files import read_bytes

    path = Path(path)
    raw = read_bytes(path, limit=MAX_CONFUSION_BYTES)
    try:
        rows = [r for r in csv.reader(io.StringIO(raw.decode("utf-8-sig"))) if any(r)]
    except (UnicodeDecodeError, csv.Error) as error:
        raise DataFileError(path, f"not a CSV file ({error})") from None
    if len(rows) < 2:
        raise DataFileError(path, "a confusion table needs a header row and a row per class")
    columns = [c.strip() for c in rows[0][1:]]
    names = [r[0].strip() for r in rows[1:]]
    wanted = set(classes)
    for what, found in (("columns", columns), ("rows", names)):
        if len(set(found)) != len(found) or set(found) != wanted:
            raise DataFileError(
                path,
                f"its {what} must name each class once: {', '.join(classes)}; "
                f"found {', '.join(found)}",
            )
    counts = np.zeros((len(classes), len(classes)))
    for row, name in zip(rows[1:], names, strict=True):
        if len(row) != len(columns) + 1:
            raise DataFileError(path, f"row {name!r} has {len(row) - 1} counts for {len(columns)}")
        try:
            values = [float(v) for v in row[1:]]
        except ValueError:
            raise DataFileError(
                path, f"row {name!r} holds something that is not a number"
            ) from None
        for column, value in zip(columns, values, strict=True):
            if not (np.isfinite(value) and 0 <= value <= 1e12):
                raise DataFileError(path, f"row {name!r}: counts must be numbers in [0, 1e12]")
            counts[list(classes).index(name), list(classes).index(column)] = value
    return counts
