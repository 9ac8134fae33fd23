"""The paper's experiment end to end on simulated Kinect V2 desks (``pqsr demo``).

26 scenes of 13 desk owners (two each) are generated (or reused), every cloud goes through the
whole point-cloud pipeline (support plane, segmentation, boxes, features), segments are matched
to the annotations by point indices, and, as in the paper, perception and knowledge are
trained on 6 scenes (the first three owners) and evaluated on the other 20 (ten owners the
models never saw). Objects the segmentation missed are counted, not scored.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from .classes import PAPER_CLASSES
from .evaluation import EvaluationSettings, explicit_fold, restrict, run_evaluation
from .features import cloud_features, segment_box
from .io.annotations import load_scenes
from .io.clouds import read_cloud
from .models import Observation
from .pipeline import match_segments, scene_from_segmentation
from .scene import TABLE_CLASS, Scene
from .segmentation import segment_cloud
from .simulate import generate_dataset

N_SCENES, N_TRAIN, PER_OWNER = 26, 6, 2
MANIFEST = "manifest.json"


def ensure_scenes(
    folder: Path, n_scenes: int = N_SCENES, seed: int = 0, progress: Callable | None = None
) -> list[Path]:
    """The annotation files of the demo's scenes, generated unless the folder already holds
    the same set (same count and seed, recorded in ``manifest.json``)."""
    manifest = folder / MANIFEST
    expected = {"n_scenes": n_scenes, "seed": seed, "scenes_per_owner": PER_OWNER}
    if manifest.is_file():
        try:
            recorded = json.loads(manifest.read_text())
        except json.JSONDecodeError:
            recorded = None
        files = sorted(folder.glob("Owner*_Table_*.xml"))
        if recorded == {**expected, "files": [f.name for f in files]} and all(
            f.with_suffix(".pcd").is_file() for f in files
        ):
            return files
    files = generate_dataset(n_scenes, seed, folder, PER_OWNER, progress)
    from .io.atomic import write_text_atomic

    write_text_atomic(manifest, json.dumps({**expected, "files": [f.name for f in files]}))
    return files


class CloudObserver:
    """Perceives a scene through its cloud: segments matched to its annotation by indices.

    The observed scene holds the table (label ``Table``, its features measured from the plane's
    points) and every segment, labelled with the annotated class it matches (None otherwise).
    Each scene is perceived once; asking again returns what was seen.
    """

    def __init__(
        self,
        settings: EvaluationSettings,
        clouds: dict[str, Path],
        progress: Callable[[int], None] | None = None,
    ) -> None:
        self.settings = settings
        self.clouds = clouds
        self.progress = progress
        self.missed: dict[str, list[str]] = {}
        self.seen: dict[str, Observation] = {}

    def __call__(self, annotated: Scene) -> Observation:
        if annotated.id not in self.seen:
            self.seen[annotated.id] = self._perceive(annotated)
            if self.progress is not None:
                self.progress(len(self.seen))
        return self.seen[annotated.id]

    def _perceive(self, annotated: Scene) -> Observation:
        cloud = read_cloud(self.clouds[annotated.id])
        segmentation = segment_cloud(cloud, seed=0)
        segmented = scene_from_segmentation(cloud, segmentation, annotated.id)
        matched = match_segments(segmented.indices, annotated)
        table_points = segmentation.to_table(cloud.points[segmentation.plane.inliers])
        _, _, extents = segment_box(table_points)
        colours = None if cloud.colours is None else cloud.colours[segmentation.plane.inliers]
        table_features = cloud_features(table_points, colours, extents, 0.0)
        objects = [segmented.scene.objects[0].with_label(TABLE_CLASS)] + [
            obj.with_label(label)
            for obj, label in zip(segmented.scene.objects[1:], matched, strict=True)
        ]
        scene = segmented.scene.replace(objects=objects)
        features = np.vstack([table_features, segmented.features])
        found = {m for m in matched if m is not None}
        self.missed[annotated.id] = [
            o.label for o in annotated.objects[1:]
            if o.label in self.settings.classes and o.label not in found
        ]  # fmt: skip
        evaluated, scored = restrict(scene, self.settings.classes, self.settings.others)
        keep = [scene.ids.index(i) for i in evaluated.ids]
        index = {c: i for i, c in enumerate(self.settings.classes)}
        labels = np.array([index.get(o.label, -1) if o.label else -1 for o in evaluated.objects])
        return Observation(evaluated, scored, features[keep], labels, annotated.id.split("_")[0])


def run_demo(
    folder: Path,
    models: Sequence[str] = ("paper", "learned"),
    n_scenes: int = N_SCENES,
    n_train: int = N_TRAIN,
    seed: int = 0,
    progress: Callable[[str, int, int], None] | None = None,
) -> tuple[dict, dict, list[Scene], CloudObserver]:
    """Generate (or reuse), segment, train on ``n_train`` scenes, evaluate on the rest.

    Returns
    -------
    results : dict of model name to (report, pooled predictions)
    split : dict
    scenes : list of Scene
        The annotated scenes, training ones first.
    observer : CloudObserver
    """
    if not 1 <= n_train < n_scenes:
        raise ValueError(f"need 1 <= train scenes < scenes; got {n_train} of {n_scenes}")
    scene_folder = folder / "scenes"

    def generated(number: int) -> None:
        if progress is not None:
            progress("generating scenes", number + 1, n_scenes)

    files = ensure_scenes(scene_folder, n_scenes, seed, generated)
    scenes = load_scenes(files)
    settings = EvaluationSettings(classes=PAPER_CLASSES, others="reference", seed=seed)
    clouds = {s.id: Path(f).with_suffix(".pcd") for s, f in zip(scenes, files, strict=True)}

    def segmented(count: int) -> None:
        if progress is not None:
            progress("segmenting clouds", count, n_scenes)

    observer = CloudObserver(settings, clouds, segmented)
    fold = explicit_fold(scenes[:n_train], scenes[n_train:])
    results = run_evaluation([fold], settings, models, observer=observer)
    split = {
        "kind": "demo",
        "group_pattern": "^([^_]+)",
        "seed": seed,
        "n_train": n_train,
        "n_test": n_scenes - n_train,
        "sources": [str(scene_folder)],
    }
    return results, split, scenes, observer
