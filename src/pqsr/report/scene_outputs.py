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
    from ..pipeline.recogniser import Detection
    from ..pipeline.where import SceneSearch
    from ..search.maps import SearchMap


def write_segmentation(segmented: SegmentedCloud, json_path: Path, png: Path | None) -> None:
    """``pqsr segment``'s outputs: every segment with its points and box, and its picture."""
    with all_or_none():
        write_json(json_path, segmented.to_document())
        if png is not None:
            plot_scene(segmentation_figure(segmented.scene, segmented.top_view()), png)


def write_detection(
    detection: Detection,
    json_path: Path,
    png: Path | None = None,
    where: SearchMap | None = None,
) -> dict[str, Any]:
    """``pqsr detect``'s outputs for one cloud: the labelled objects (and, given ``where``,
    where an object of its class would be), and their picture. Returns the document written."""
    document = detection.to_document()
    if where is not None:
        document["where"] = where.to_dict()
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
