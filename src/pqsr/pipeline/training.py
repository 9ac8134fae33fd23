"""``pqsr train``: a complete model from annotated scenes or labelled clouds, in one call.

* Box front end (default): KTH JSON bundles, XML files or folders of them; each annotated box
  is measured with sensor noise (:class:`pqsr.perception.front_ends.BoxObserver`).
* Cloud front end: KTH annotation XML files with point indices, each cloud found beside its
  XML (:func:`pqsr.perception.cloud_training.cloud_of`); every cloud is segmented and the segments
  matched to the annotations (:class:`pqsr.perception.front_ends.CloudObserver`).

The model (``learned`` or ``paper``) is fitted on every scene given and returned with what
its file should record of where it came from.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..core.classes import choose_classes
from ..core.scene import TABLE_CLASS, Scene
from ..defaults import DEFAULT_GROUP, DEFAULT_NOISE
from ..errors import DataFileError, ParameterError
from ..io.annotations import load_scenes
from ..io.files import read_json
from ..io.probabilities import probability_rows
from ..models.base import SceneModel
from ..models.registry import make_model
from ..perception.cloud_training import cloud_of
from ..perception.front_ends import BoxObserver, CloudObserver, Observer, Others
from ..segmentation.plane import SegmentationParams

FrontEnd = Literal["box", "cloud"]


def annotation_files(paths: Sequence[str | Path]) -> list[Path]:
    """The XML files among ``paths`` and in the folders among them, sorted within a folder."""
    files: list[Path] = []
    for path in map(Path, paths):
        files.extend(sorted(path.glob("*.xml")) if path.is_dir() else [path])
    return files


def train_model(
    sources: Sequence[str | Path],
    model: str = "learned",
    front_end: FrontEnd = "box",
    classes: Sequence[str] | str = "paper",
    min_count: int | None = None,
    others: Others = "drop",
    noise: float = DEFAULT_NOISE,
    seed: int = 0,
    group_pattern: str = DEFAULT_GROUP,
    params: SegmentationParams | None = None,
    class_map: Mapping[str, str] | None = None,
    **model_params: object,
) -> tuple[SceneModel, dict[str, Any]]:
    """Fit a complete model on every scene of ``sources``.

    Parameters
    ----------
    sources : sequence of path
        Box front end: bundles, XML files, folders. Cloud front end: XML files or folders of
        them, each with its cloud beside it.
    model : {"learned", "paper", "metric"}
    front_end : {"box", "cloud"}
    classes, min_count
        The class set (:func:`pqsr.core.classes.choose_classes`), counted in these scenes.
    others : {"drop", "reference"}
    noise, seed
        Box noise and its seed; for clouds, ``seed`` seeds the plane RANSAC.
    group_pattern : str
        Regex naming a scene's desk (the model validates context across desks).
    params : SegmentationParams, optional
        For clouds.
    class_map : mapping, optional
    **model_params
        Hyper-parameters of the model.

    Returns
    -------
    model : PaperModel or LearnedModel
        Fitted.
    provenance : dict
        ``front_end`` (the observer's settings) and ``sources``, for the model file.
    """
    estimator = make_model(model, **model_params)
    if front_end == "box":
        scenes = load_scenes(list(sources), class_map=class_map)
        chosen = choose_classes(scenes, classes, min_count)
        observer: Observer = BoxObserver(chosen, others, noise, seed, group_pattern)
    elif front_end == "cloud":
        files = annotation_files(sources)
        scenes = [scene for path in files for scene in load_scenes([path], class_map=class_map)]
        clouds = {scene.id: cloud_of(path) for scene, path in zip(scenes, files, strict=True)}
        chosen = choose_classes(scenes, classes, min_count)
        if TABLE_CLASS not in chosen:  # every segmented cloud has its table
            chosen = (*chosen, TABLE_CLASS)
        observer = CloudObserver(clouds, chosen, others, seed, params, group_pattern)
    else:
        raise ParameterError("front_end", f"must be 'box' or 'cloud'; got {front_end!r}")
    estimator.fit([observer(scene) for scene in scenes])
    provenance = {"front_end": observer.describe(), "sources": [str(s) for s in sources]}
    estimator.provenance_ = provenance  # what a model file records, so that the same holds unsaved
    return estimator, provenance


def calibrate_from_files(
    model: SceneModel, scenes: Sequence[Scene], probs: str | Path
) -> dict[str, Any]:
    """Calibrate ``model`` to a detector from its outputs on held-out labelled scenes.

    Parameters
    ----------
    model : SceneModel
        Fitted; changed in place (``calibration_``).
    scenes : sequence of Scene
        Labelled scenes the model was not trained on.
    probs : path
        JSON ``{"scene id": {"object id": {"Class": probability}}}``: the detector's outputs.
        A scene's objects without an entry are left out (the table is taken as a ``Table``);
        scenes without an entry are skipped.

    Returns
    -------
    dict
        ``model.calibration_``.

    Raises
    ------
    DataFileError
        Naming ``probs``: not such a mapping, or no scene of ``scenes`` in it.
    """
    data = read_json(probs)
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise DataFileError(probs, 'expected {"scene id": {"object id": {"Class": probability}}}')
    chosen, matrices, labels = [], [], []
    index = {c: i for i, c in enumerate(model.classes_)}
    for scene in scenes:
        if scene.id not in data:
            continue
        rows = data[scene.id]
        kept = scene.replace(
            objects=[
                o
                for o in scene.objects
                if o.id in rows or (o.label == TABLE_CLASS and o.label in index)
            ]
        )
        matrices.append(probability_rows(rows, kept, model.classes_, probs))
        labels.append(np.array([index.get(str(o.label), -1) for o in kept.objects]))
        chosen.append(kept)
    if not chosen:
        raise DataFileError(probs, "holds none of the scenes given")
    if all(o.label == TABLE_CLASS for scene in chosen for o in scene.objects):
        # The table alone (taken as a Table, surely right) is nothing to calibrate on.
        raise DataFileError(probs, "holds no object's probabilities for the scenes given")
    model.calibrate(chosen, matrices, labels)
    assert model.calibration_ is not None
    return model.calibration_
