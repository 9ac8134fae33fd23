"""One scene's results written: JSON with a top-down picture, all or none.

``pqsr segment``, ``pqsr detect`` and ``pqsr where`` each write a document and, if asked, a
picture of the table from above; both are written or neither (:func:`pqsr.io.atomic.all_or_none`).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..io.atomic import all_or_none, write_json, write_text_atomic
from .plots import SceneFigure, plot_scene, plot_search_map, segmentation_figure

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
    html_path: Path | None = None,
) -> dict[str, Any]:
    """``pqsr detect``'s outputs for one cloud: the labelled objects (and, given ``where``,
    where an object of its class would be), their picture, and a page with the cloud in 3-D
    (``html_path``). Returns the document written."""
    document = detection.to_document()
    if where is not None:
        document["where"] = where.to_dict()
    segmented = detection.segmented
    figure = segmentation_figure(segmented.scene, segmented.top_view(), detection.labels)
    with all_or_none():
        write_json(json_path, document)
        if png is not None:
            plot_scene(figure, png)
        if html_path is not None:
            write_text_atomic(html_path, detection_page(detection, figure))
    return document


def detection_page(detection: Detection, figure: SceneFigure) -> str:
    """A self-contained page with one detected cloud in 3-D: each segment's label and
    probability after context, and perception's, when the pointer is over it."""
    import html

    from .scene3d import scene_3d_html, viewer_script

    details = [""]
    for i, obj in enumerate(detection.segmented.scene.objects[1:], start=1):
        before, after = detection.labels_before[i - 1], detection.labels[i - 1]
        now = "Unknown" if detection.unknown[i] else f"{after} {detection.reranked[i].max():.2f}"
        details.append(f"{obj.id}: {now} (perception {before} {detection.perception[i].max():.2f})")
    view = scene_3d_html(replace(figure, details=details), "view3d-1")
    title = html.escape(str(detection.segmented.cloud.source))
    return (
        f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>{title}</title>'
        f"{viewer_script()}</head><body><h1>{title}</h1><p>{len(details) - 1} segments: drag "
        "to turn, scroll to zoom, point at one for its label.</p>" + view + "</body></html>"
    )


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
