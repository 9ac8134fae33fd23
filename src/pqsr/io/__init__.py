"""Reading and writing files: annotations, knowledge, atomic writes."""

from .annotations import load_scenes

__all__ = ["load_scenes"]
