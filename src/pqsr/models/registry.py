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

A model is saved whole, perception and context, as one JSON file
(:func:`pqsr.models.files.save` and :func:`pqsr.models.files.load`, which save and load
knowledge and perception files too). A new model is a subclass of
:class:`pqsr.models.base.SceneModel` and a line in :data:`MODELS`.
"""

from __future__ import annotations

from typing import Any

from ..defaults import DEFAULT_MODEL
from ..errors import ParameterError
from .base import UNKNOWN, Recognition, SceneModel
from .files import load, load_model, model_from_data, save, save_model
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
    "load",
    "load_model",
    "make_model",
    "model_from_data",
    "save",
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
        raise ParameterError("model", f"unknown model {name!r}; known: {', '.join(MODELS)}")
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
        raise ParameterError("model", "needs at least one name")
    for name in names:
        if name not in MODELS:
            raise ParameterError("model", f"unknown model {name!r}; known: {', '.join(MODELS)}")
    return names
