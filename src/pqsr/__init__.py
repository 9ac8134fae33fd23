"""pqsr: probabilistic qualitative spatial relations for context-aware object recognition.

The data flows: labelled scenes (:func:`load_scenes`) -> relation values
(:func:`relation_values`) -> learned knowledge (:class:`SpatialKnowledge`) -> field intensity
and re-ranked class distributions (:meth:`SpatialKnowledge.rerank`). For clouds,
:class:`Recogniser` runs cloud -> segments -> features -> distributions -> context -> labels;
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
    "DEFAULT_CLASS_MAP": "core.classes",
    "PAPER_CLASSES": "core.classes",
    "class_of": "core.classes",
    "DataFileError": "errors",
    "KnowledgeFileError": "errors",
    "NotFittedError": "errors",
    "PqsrError": "errors",
    "AnnotationWarning": "io.annotations",
    "load_scenes": "io.annotations",
    "read_cloud": "io.clouds",
    "PointCloud": "io.clouds",
    "SpatialKnowledge": "relations.knowledge",
    "RELATIONS": "relations.qualitative",
    "RELATION_NAMES": "relations.qualitative",
    "Relation": "relations.qualitative",
    "RelationParams": "relations.qualitative",
    "RelationValues": "relations.qualitative",
    "relation_values": "relations.qualitative",
    "TABLE_CLASS": "core.scene",
    "Scene": "core.scene",
    "SceneObject": "core.scene",
    "Viewpoint": "core.scene",
    "default_viewpoint": "core.scene",
    "scene_group": "core.scene",
    "FeatureClassifier": "perception.classifier",
    "ContextClassifier": "context.classifier",
    "Observation": "perception.front_ends",
    "BoxObserver": "perception.front_ends",
    "CloudObserver": "perception.front_ends",
    "MODELS": "models.registry",
    "PaperModel": "models.registry",
    "LearnedModel": "models.registry",
    "make_model": "models.registry",
    "run_evaluation": "evaluation.runs",
    "desk_folds": "evaluation.runs",
    "paper_folds": "evaluation.runs",
    "explicit_fold": "evaluation.runs",
    "Recogniser": "pipeline.recogniser",
    "Recognizer": "pipeline.recogniser",
    "load_model": "models.files",
    "save_model": "models.files",
    "load": "models.files",
    "save": "models.files",
    "train_model": "pipeline.training",
    "segment_file": "perception.segmented_cloud",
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
    "Recogniser",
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
    "load",
    "load_model",
    "load_scenes",
    "make_model",
    "paper_folds",
    "read_cloud",
    "relation_values",
    "run_evaluation",
    "save",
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
    from .context.classifier import ContextClassifier
    from .core.classes import DEFAULT_CLASS_MAP, PAPER_CLASSES, class_of
    from .core.scene import (
        TABLE_CLASS,
        Scene,
        SceneObject,
        Viewpoint,
        default_viewpoint,
        scene_group,
    )
    from .errors import DataFileError, KnowledgeFileError, NotFittedError, PqsrError
    from .evaluation.runs import desk_folds, explicit_fold, paper_folds, run_evaluation
    from .io.annotations import AnnotationWarning, load_scenes
    from .io.clouds import PointCloud, read_cloud
    from .models.files import load, load_model, save, save_model
    from .models.registry import MODELS, LearnedModel, PaperModel, make_model
    from .perception.classifier import FeatureClassifier
    from .perception.front_ends import BoxObserver, CloudObserver, Observation
    from .perception.segmented_cloud import segment_file
    from .pipeline.recogniser import Recogniser, Recognizer
    from .pipeline.training import train_model
    from .relations.knowledge import SpatialKnowledge
    from .relations.qualitative import (
        RELATION_NAMES,
        RELATIONS,
        Relation,
        RelationParams,
        RelationValues,
        relation_values,
    )
