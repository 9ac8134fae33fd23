"""One way to save and load anything pqsr fits: a complete model, knowledge, or perception.

:func:`save` writes the fitted thing's ``to_dict`` as one JSON file, atomically
(:func:`pqsr.io.atomic.write_text_atomic`); :func:`load` reads any such file and gives back
the fitted thing, chosen by the file's ``format`` name:

``pqsr-model`` (``pqsr train``)
    A :class:`pqsr.models.base.SceneModel`, perception and context (:func:`load_model`).
``pqsr-knowledge`` (``pqsr learn``)
    A :class:`pqsr.relations.knowledge.SpatialKnowledge`, the paper's Eq. 15 tables.
``pqsr-perception`` (``pqsr train-perception``)
    A :class:`pqsr.perception.classifier.FeatureClassifier`, its feature names in
    ``features_``.

Every file carries its format's version and is checked field by field when read; errors
name the file. The older ways (``SpatialKnowledge.save`` and ``.load``,
``FeatureClassifier.save`` and ``.load``) write and read the same files.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ..errors import KnowledgeFileError
from ..io.atomic import write_text_atomic
from ..io.files import check_header, read_json
from ..perception.classifier import FORMAT_NAME as PERCEPTION_FORMAT
from ..perception.classifier import FeatureClassifier
from ..relations.knowledge import FORMAT_NAME as KNOWLEDGE_FORMAT
from ..relations.knowledge import SpatialKnowledge
from .base import FORMAT_NAME as MODEL_FORMAT
from .base import FORMAT_VERSION as MODEL_VERSION
from .base import SceneModel

Fitted = SceneModel | SpatialKnowledge | FeatureClassifier
"""Anything :func:`save` writes and :func:`load` reads."""


def save(fitted: Fitted, path: str | Path, **provenance: Any) -> None:
    """Write a fitted model, knowledge or perception to one JSON file, atomically.

    Parameters
    ----------
    fitted : SceneModel, SpatialKnowledge or FeatureClassifier
    path : str or Path
    **provenance
        For a model, stored with it (``front_end``, ``sources``). For a perception,
        ``features``: the name of each column it was fitted on (by default its
        ``features_``).
    """
    if isinstance(fitted, SceneModel):
        # Compact: the learned model's search offsets are thousands of numbers (about 136 KB
        # so, 320 KB indented); `python -m json.tool` shows the file laid out.
        text = json.dumps(fitted.to_dict(**provenance), separators=(",", ":"))
    elif isinstance(fitted, SpatialKnowledge):
        if provenance:
            raise TypeError(f"knowledge takes no provenance; got {', '.join(provenance)}")
        text = json.dumps(fitted.to_dict(), indent=1)
    elif isinstance(fitted, FeatureClassifier):
        features: Sequence[str] | None = provenance.pop("features", None)
        if provenance:
            raise TypeError(f"a perception takes only 'features'; got {', '.join(provenance)}")
        if features is None:
            features = getattr(fitted, "features_", None)
        if features is None:
            raise ValueError("give the perception's feature names (features=...)")
        text = json.dumps(fitted.to_dict(features), indent=1)
    else:
        raise TypeError(f"pqsr cannot save a {type(fitted).__name__}")
    write_text_atomic(path, text + "\n")


def check_format(data: object, path: str | Path) -> dict[str, Any]:
    """The top level of a model file: format, version and the common fields.

    Raises
    ------
    KnowledgeFileError
        Naming ``path``.
    """
    data = check_header(
        data,
        path,
        MODEL_FORMAT,
        MODEL_VERSION,
        "model",
        "train it again with `pqsr train`",
        " (another pqsr file: knowledge and perception files go with --knowledge and "
        "--perception; pqsr train makes a model file)",
    )
    required = (
        "model",
        "params",
        "classes",
        "features",
        "training",
        "unknown_threshold",
        "calibration",
        "perception",
    )
    missing = [k for k in required if k not in data]
    if missing:
        raise KnowledgeFileError(path, f"missing field(s) {', '.join(missing)}")
    return data


def _perception(data: object, path: Path) -> FeatureClassifier:
    model, features = FeatureClassifier.from_dict(data, path)
    model.features_ = tuple(features)
    return model


def _model(data: object, path: Path) -> SceneModel:
    from .registry import MODELS  # the registry re-exports this module's functions

    data = check_format(data, path)
    name = data["model"]
    if not isinstance(name, str) or name not in MODELS:
        raise KnowledgeFileError(path, f"unknown model {name!r}; known: {', '.join(MODELS)}")
    try:
        return MODELS[name].from_dict(data, path)
    except KnowledgeFileError:
        raise
    except (KeyError, TypeError, ValueError, OverflowError) as error:
        what = f"missing field {error}" if isinstance(error, KeyError) else str(error)
        raise KnowledgeFileError(path, f"damaged model file ({what})") from None


READERS: dict[str, Callable[[object, Path], Fitted]] = {
    MODEL_FORMAT: _model,
    KNOWLEDGE_FORMAT: SpatialKnowledge.from_dict,
    PERCEPTION_FORMAT: _perception,
}
"""How each file format is read, by its ``format`` name."""


def load(path: str | Path) -> Fitted:
    """Read any file :func:`save` writes; what comes back depends on the file.

    Raises
    ------
    KnowledgeFileError
        Naming the file: missing, not JSON, not a pqsr file, another version, or any field
        missing, malformed or inconsistent.
    """
    path = Path(path)
    return from_data(read_json(path, KnowledgeFileError), path)


def from_data(data: object, path: str | Path) -> Fitted:
    """:func:`load` of parsed JSON; errors name ``path``."""
    path = Path(path)
    name = data.get("format") if isinstance(data, dict) else None
    if not isinstance(name, str) or name not in READERS:
        raise KnowledgeFileError(
            path, f'not a pqsr file (its "format" must be one of {", ".join(READERS)})'
        )
    return READERS[name](data, path)


def load_model(path: str | Path) -> SceneModel:
    """Read a model file (``pqsr train``); any other file is refused, naming it.

    Raises
    ------
    KnowledgeFileError
        Naming the file: not a model file, another version, or any field missing,
        malformed or inconsistent.
    """
    path = Path(path)
    return model_from_data(read_json(path, KnowledgeFileError), path)


def model_from_data(data: object, path: str | Path) -> SceneModel:
    """A model from a model file's parsed JSON (:func:`load_model` without the reading)."""
    return _model(data, Path(path))


def save_model(model: SceneModel, path: str | Path, **provenance: Any) -> None:
    """:func:`save` for a model (``provenance``: ``front_end``, ``sources``)."""
    if not isinstance(model, SceneModel):
        raise TypeError(f"save_model saves a SceneModel, not a {type(model).__name__}")
    save(model, path, **provenance)


__all__ = ["READERS", "from_data", "load", "load_model", "model_from_data", "save", "save_model"]
