"""pqsr: probabilistic qualitative spatial relations for context-aware object recognition.

The data flows: labelled scenes (:func:`load_scenes`) -> relation values
(:func:`relation_values`) -> learned knowledge (:class:`SpatialKnowledge`) -> field intensity
and re-ranked class distributions (:meth:`SpatialKnowledge.rerank`). For clouds,
:class:`Recognizer` runs cloud -> segments -> features -> distributions -> context -> labels;
for experiments, :func:`run_evaluation` fits the models of :data:`MODELS` on observations made
by a front end (:class:`BoxObserver`, :class:`CloudObserver`).

The names below are imported on first use, so ``import pqsr`` (and ``pqsr --help``) stays
fast.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from ._version import __version__

_EXPORTS = {
    "DEFAULT_CLASS_MAP": "classes",
    "PAPER_CLASSES": "classes",
    "class_of": "classes",
    "DataFileError": "errors",
    "KnowledgeFileError": "errors",
    "NotFittedError": "errors",
    "PqsrError": "errors",
    "AnnotationWarning": "io.annotations",
    "load_scenes": "io.annotations",
    "read_cloud": "io.clouds",
    "PointCloud": "io.clouds",
    "SpatialKnowledge": "knowledge",
    "RELATIONS": "relations",
    "RELATION_NAMES": "relations",
    "Relation": "relations",
    "RelationParams": "relations",
    "RelationValues": "relations",
    "relation_values": "relations",
    "TABLE_CLASS": "scene",
    "Scene": "scene",
    "SceneObject": "scene",
    "Viewpoint": "scene",
    "default_viewpoint": "scene",
    "scene_group": "scene",
    "FeatureClassifier": "perception",
    "ContextClassifier": "context",
    "Observation": "observers",
    "BoxObserver": "observers",
    "CloudObserver": "observers",
    "MODELS": "models",
    "PaperModel": "models",
    "LearnedModel": "models",
    "make_model": "models",
    "run_evaluation": "evaluation",
    "desk_folds": "evaluation",
    "paper_folds": "evaluation",
    "explicit_fold": "evaluation",
    "Recognizer": "recognizer",
    "load_model": "models",
    "save_model": "models",
    "train_model": "training",
    "segment_file": "pipeline",
}

__all__ = [
    "DEFAULT_CLASS_MAP",
    "MODELS",
    "PAPER_CLASSES",
    "RELATIONS",
    "RELATION_NAMES",
    "TABLE_CLASS",
    "AnnotationWarning",
    "BoxObserver",
    "CloudObserver",
    "ContextClassifier",
    "DataFileError",
    "FeatureClassifier",
    "KnowledgeFileError",
    "LearnedModel",
    "NotFittedError",
    "Observation",
    "PaperModel",
    "PointCloud",
    "PqsrError",
    "Recognizer",
    "Relation",
    "RelationParams",
    "RelationValues",
    "Scene",
    "SceneObject",
    "SpatialKnowledge",
    "Viewpoint",
    "__version__",
    "class_of",
    "default_viewpoint",
    "desk_folds",
    "explicit_fold",
    "load_model",
    "load_scenes",
    "make_model",
    "paper_folds",
    "read_cloud",
    "relation_values",
    "run_evaluation",
    "save_model",
    "scene_group",
    "segment_file",
    "train_model",
]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'pqsr' has no attribute {name!r}")


def __dir__() -> list[str]:
    return __all__


if TYPE_CHECKING:
    from .classes import DEFAULT_CLASS_MAP, PAPER_CLASSES, class_of
    from .context import ContextClassifier
    from .errors import DataFileError, KnowledgeFileError, NotFittedError, PqsrError
    from .evaluation import desk_folds, explicit_fold, paper_folds, run_evaluation
    from .io.annotations import AnnotationWarning, load_scenes
    from .io.clouds import PointCloud, read_cloud
    from .knowledge import SpatialKnowledge
    from .models import MODELS, LearnedModel, PaperModel, load_model, make_model, save_model
    from .observers import BoxObserver, CloudObserver, Observation
    from .perception import FeatureClassifier
    from .pipeline import segment_file
    from .recognizer import Recognizer
    from .relations import (
        RELATION_NAMES,
        RELATIONS,
        Relation,
        RelationParams,
        RelationValues,
        relation_values,
    )
    from .scene import (
        TABLE_CLASS,
        Scene,
        SceneObject,
        Viewpoint,
        default_viewpoint,
        scene_group,
    )
    from .training import train_model
