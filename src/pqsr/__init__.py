"""pqsr: probabilistic qualitative spatial relations for context-aware object recognition.

The data flows: labelled scenes (:func:`load_scenes`) -> relation values
(:func:`relation_values`) -> learned knowledge (:class:`SpatialKnowledge`) -> field intensity
and re-ranked class distributions (:meth:`SpatialKnowledge.rerank`).
"""

__version__ = "0.1.0"

from .classes import DEFAULT_CLASS_MAP, PAPER_CLASSES, class_of
from .errors import DataFileError, KnowledgeFileError, PqsrError
from .io.annotations import AnnotationWarning, load_scenes
from .knowledge import SpatialKnowledge
from .relations import RELATION_NAMES, RELATIONS, RelationParams, RelationValues, relation_values
from .scene import TABLE_CLASS, Scene, SceneObject, Viewpoint, default_viewpoint

__all__ = [
    "DEFAULT_CLASS_MAP",
    "PAPER_CLASSES",
    "RELATIONS",
    "RELATION_NAMES",
    "TABLE_CLASS",
    "AnnotationWarning",
    "DataFileError",
    "KnowledgeFileError",
    "PqsrError",
    "RelationParams",
    "RelationValues",
    "Scene",
    "SceneObject",
    "SpatialKnowledge",
    "Viewpoint",
    "__version__",
    "class_of",
    "default_viewpoint",
    "load_scenes",
    "relation_values",
]
