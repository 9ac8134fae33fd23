"""The complete recognition models by name, and their files.

``paper`` (:class:`pqsr.models.paper.PaperModel`)
    The paper as ``docs/method.md`` reads it: Eq. 1 perception and the field intensity re-ranking.
``learned`` (:class:`pqsr.models.learned.LearnedModel`, the default)
    Multivariate perception and a context model learned by inner cross-validation over desks.
``metric`` (:class:`pqsr.models.metric.MetricModel`)
    Kunze et al.'s metric model: Gaussian mixtures of relative positions, co-occurrence, and
    the whole scene labelled at once (simulated annealing by default).

All follow scikit-learn's estimator contract where it fits data that are scenes rather than
one feature matrix: hyper-parameters are set in ``__init__`` and nothing else happens there
(``get_params``, ``set_params`` and ``sklearn.base.clone`` work), ``fit`` takes a sequence of
:class:`pqsr.perception.front_ends.Observation` and returns the model, fitted attributes end in
``_``, a model used before ``fit`` raises :class:`pqsr.errors.NotFittedError`, and per scene
``predict_proba(observation)`` gives a ``(k, C)`` distribution whose columns are ``classes_``
and ``predict(observation)`` the ``k`` labels. ``recognise`` gives what an evaluation needs;
``rerank(scene, P)`` re-ranks any detector's distributions; ``unknown`` flags objects unlike
every class; ``calibrate`` fits the re-ranking to a detector (:mod:`pqsr.models.base`).

A model is saved whole, perception and context, as one JSON file (:func:`save_model`,
:func:`load_model`). A new model is a subclass of :class:`pqsr.models.base.SceneModel` and a
line in :data:`MODELS`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..defaults import DEFAULT_MODEL
from ..errors import KnowledgeFileError
from ..io.atomic import write_text_atomic
from ..io.files import read_json
from .base import UNKNOWN, Recognition, SceneModel, check_format
from .learned import LearnedModel
from .metric import MetricModel
from .paper import PaperModel

MODELS: dict[str, type[SceneModel]] = {
    "paper": PaperModel,
    "learned": LearnedModel,
    "metric": MetricModel,
}
"""Every model by the name ``--model`` takes. A new model is a :class:`SceneModel` subclass in
a file of its own and one line here; ``train``, ``evaluate``, ``detect`` and model files then
know it by name."""


__all__ = [
    "DEFAULT_MODEL",
    "MODELS",
    "UNKNOWN",
    "LearnedModel",
    "MetricModel",
    "PaperModel",
    "Recognition",
    "SceneModel",
    "check_model_names",
    "load_model",
    "make_model",
    "model_from_data",
    "save_model",
]


def make_model(name: str, **params: Any) -> SceneModel:
    """A model by name, with its hyper-parameters.

    Examples
    --------
    >>> make_model("learned", min_desks=2).min_desks
    2
    """
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; known: {', '.join(MODELS)}")
    return MODELS[name](**params)


def check_model_names(text: str) -> list[str]:
    """Model names from a comma-separated list, each checked against :data:`MODELS` (so that an
    unknown model fails before any data is read).

    Examples
    --------
    >>> check_model_names("learned, paper")
    ['learned', 'paper']
    """
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ValueError("--model needs at least one name")
    for name in names:
        if name not in MODELS:
            raise ValueError(f"unknown model {name!r}; known: {', '.join(MODELS)}")
    return names


def save_model(model: SceneModel, path: str | Path, **provenance: Any) -> None:
    """Write a fitted model to one JSON file, atomically.

    ``provenance`` (``front_end``, ``sources``) is stored with it.
    """
    # Compact: the learned model's search offsets are thousands of numbers (about 136 KB so,
    # 320 KB indented); `python -m json.tool` shows the file laid out.
    text = json.dumps(model.to_dict(**provenance), separators=(",", ":"))
    write_text_atomic(path, text + "\n")


def load_model(path: str | Path) -> SceneModel:
    """Read a model file written by :func:`save_model` (``pqsr train``).

    Raises
    ------
    KnowledgeFileError
        Naming the file: not a model file, another version, or any field missing,
        malformed or inconsistent.
    """
    path = Path(path)
    return model_from_data(read_json(path, KnowledgeFileError), path)


def model_from_data(data: object, path: str | Path) -> SceneModel:
    """A model from a model file's parsed JSON (:func:`load_model` without the reading);
    errors name ``path``."""
    path = Path(path)
    data = check_format(data, path)
    name = data["model"]
    if not isinstance(name, str) or name not in MODELS:
        raise KnowledgeFileError(path, f"unknown model {name!r}; known: {', '.join(MODELS)}")
    try:
        model = MODELS[name].from_dict(data, path)
    except KnowledgeFileError:
        raise
    except (KeyError, TypeError, ValueError, OverflowError) as error:
        what = f"missing field {error}" if isinstance(error, KeyError) else str(error)
        raise KnowledgeFileError(path, f"damaged model file ({what})") from None
    return model
