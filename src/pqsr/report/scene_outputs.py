"""One scene's results written: JSON with a top-down picture, all or none.

``pqsr segment``, ``pqsr detect`` and ``pqsr where`` each write a document and, if asked, a
picture of the table from above; both are written or neither (:func:`pqsr.io.atomic.all_or_none`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..io.atomic import all_or_none, write_json
from .plots import plot_scene, plot_search_map, segmentation_figure

if TYPE_CHECKING:
    from ..perception.segmented_cloud import SegmentedCloud
    from ..pipeline.recogniser import Detection, Recogniser
    from ..pipeline.where import SceneSearch


def write_segmentation(segmented: SegmentedCloud, json_path: Path, png: Path | None) -> None:
    """``pqsr segment``'s outputs: every segment with its points and box, and its picture."""
    with all_or_none():
        write_json(json_path, segmented.to_document())
        if png is not None:
            plot_scene(segmentation_figure(segmented.scene, segmented.top_view()), png)


def write_detection(
    recogniser: Recogniser,
    detection: Detection,
    json_path: Path,
    png: Path | None = None,
    where_class: str | None = None,
) -> dict[str, Any]:
    """``pqsr detect``'s outputs for one cloud: the labelled objects (and, with
    ``where_class``, where an object of that class would be), and their picture. Returns the
    document written."""
    document = detection.to_document()
    if where_class is not None:
        scene = detection.segmented.scene
        found = recogniser.model.where(scene, where_class, probabilities=detection.reranked)
        document["where"] = found.to_dict()
    with all_or_none():
        write_json(json_path, document)
        if png is not None:
            segmented = detection.segmented
            figure = segmentation_figure(segmented.scene, segmented.top_view(), detection.labels)
            plot_scene(figure, png)
    return document


def write_search(
    searched: SceneSearch, model: str, json_path: Path, png: Path | None = None
) -> dict[str, Any]:
    """``pqsr where``'s outputs: the map and its peaks, and the table with the heat map (the
    hidden objects' true position marked). Returns the document written."""
    document = searched.to_document(model)
    write_json(json_path, document)
    if png is not None:
        truth = searched.hidden[0].centre[:2] if searched.hidden else None
        plot_search_map(searched.found, searched.rest, png, truth)
    return document
