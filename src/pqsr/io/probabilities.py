"""A detector's class probabilities in, re-ranked distributions out (``pqsr rerank``'s files).

The input is a JSON object from object id to ``{class: probability}``, one entry per object of
the scene; classes an entry does not name get 0 and rows are normalised. The output is
``{"scene", "knowledge", "classes", "objects": {id: {"perception", "field_intensity",
"reranked", "label_before", "label"}}}``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import DataFileError
from ..scene import Scene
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
    missing = [i for i in scene.ids if i not in data]
    if missing:
        raise DataFileError(
            path, f"no probabilities for object(s) {', '.join(missing)} of {scene.id}"
        )
    extra = sorted(set(data) - set(scene.ids))
    if extra:
        raise DataFileError(path, f"object(s) {', '.join(extra)} are not in scene {scene.id}")
    index = {c: j for j, c in enumerate(classes)}
    P = np.zeros((len(scene), len(classes)))
    for i, object_id in enumerate(scene.ids):
        row = data[object_id]
        if not isinstance(row, dict) or not row:
            raise DataFileError(path, f"object {object_id!r}: expected a class-probability map")
        for name, value in row.items():
            if name not in index:
                raise DataFileError(
                    path,
                    f"object {object_id!r}: unknown class {name!r}; known: {', '.join(classes)}",
                )
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not (np.isfinite(value) and value >= 0)
            ):
                raise DataFileError(
                    path, f"object {object_id!r}: probability of {name} must be a number >= 0"
                )
            P[i, index[name]] = value
        if P[i].sum() <= 0:
            raise DataFileError(path, f"object {object_id!r}: probabilities sum to 0")
    return P / P.sum(axis=1, keepdims=True)


def reranked_document(
    scene: Scene,
    classes: Sequence[str],
    perception: np.ndarray,
    intensity: np.ndarray,
    reranked: np.ndarray,
    knowledge: str,
) -> dict:
    """``pqsr rerank``'s output for one scene (JSON-ready); arrays of shape (k, C)."""
    classes = list(classes)
    return {
        "scene": scene.id,
        "knowledge": knowledge,
        "classes": classes,
        "objects": {
            object_id: {
                "perception": dict(zip(classes, perception[i].tolist(), strict=True)),
                "field_intensity": dict(zip(classes, intensity[i].tolist(), strict=True)),
                "reranked": dict(zip(classes, reranked[i].tolist(), strict=True)),
                "label_before": classes[int(np.argmax(perception[i]))],
                "label": classes[int(np.argmax(reranked[i]))],
            }
            for i, object_id in enumerate(scene.ids)
        },
    }
