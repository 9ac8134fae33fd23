"""Per-stage time of the point-cloud pipeline (`pqsr detect`), on a Kinect V2-sized
unorganised cloud (512 x 424 = 217,088 points, generated here), on a simulated Kinect V2
frame in its camera's optical frame (organised, so segmented on its image grid) and on the
real desk cloud of shared/data.

Run: python benchmarks/bench_pipeline.py [--repeats N] [--set NAME=VALUE ...]
[--allocator pqsr|system]

Stages: read (binary PCD for the generated clouds, the ASCII file for the real one),
segmentation as ``pqsr segment`` runs it (:func:`pqsr.segmentation.objects.segment_cloud`: up found,
support plane, table frame, objects), features (boxes and cluster features), the table's
features (which ``pqsr detect`` gives perception with the segments'), classification (Eq. 1),
relations and re-ranking (field intensity). The aim (issue 4): all of detect after reading
under 0.3 s on one core; the ratio to that is printed. ``--set`` changes a
:class:`pqsr.segmentation.plane.SegmentationParams` field as ``bench_segmentation.py`` takes
it (``--set step_noise=none`` times the segmentation without its steps). The process keeps
freed memory as the ``pqsr`` command does (:func:`pqsr.core.allocator.keep_freed_memory`);
``--allocator system`` leaves the C library's defaults, to see what that setting is worth.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(HERE / "tests"))
sys.path.insert(0, str(HERE / "benchmarks"))

from bench_segmentation import (  # noqa: E402
    add_allocator_option,
    add_set_option,
    set_values,
    use_allocator,
)
from cloudgen import desk_cloud  # noqa: E402

from pqsr.io.clouds import PointCloud, read_cloud, write_pcd, write_pcd_arrays  # noqa: E402
from pqsr.perception.classifier import FeatureClassifier  # noqa: E402
from pqsr.perception.segmented_cloud import scene_from_segmentation  # noqa: E402
from pqsr.relations.knowledge import SpatialKnowledge  # noqa: E402
from pqsr.segmentation.objects import segment_cloud  # noqa: E402
from pqsr.segmentation.plane import SegmentationParams  # noqa: E402

KINECT_POINTS = 512 * 424
TARGET_S = 0.3


def kinect_frame() -> PointCloud:
    """The generated desk, padded with NaN (missing depth) to a full Kinect V2 frame."""
    cloud, _ = desk_cloud(seed=1, spacing=0.0032, nan_fraction=0.0)
    points = cloud.points[:KINECT_POINTS]
    colours = cloud.colours[:KINECT_POINTS]
    missing = KINECT_POINTS - len(points)
    points = np.vstack([points, np.full((max(missing, 0), 3), np.nan)])
    colours = np.vstack([colours, np.zeros((max(missing, 0), 3), np.uint8)])
    order = np.random.default_rng(0).permutation(KINECT_POINTS)
    return PointCloud.from_points(points[order], colours[order])


def camera_frame() -> tuple[np.ndarray, np.ndarray]:
    """A simulated Kinect V2 frame (``pqsr.sim.desks``) turned into its camera's optical frame,
    as a robot records it: points (NaN kept) and colours, 424 rows of 512."""
    from pqsr.sim.desks import dataset_scene

    _, frame, _ = dataset_scene(0, 0)
    return (frame.points - frame.camera.position) @ frame.camera.rotation, frame.colours


def stages(
    path: Path,
    perception: FeatureClassifier | None,
    knowledge: SpatialKnowledge | None,
    params: SegmentationParams,
):
    times = {}
    start = time.perf_counter()
    cloud = read_cloud(path)
    times["read"] = time.perf_counter() - start
    start = time.perf_counter()
    segmentation = segment_cloud(cloud, params, seed=0)
    times["segmentation"] = time.perf_counter() - start
    start = time.perf_counter()
    segmented = scene_from_segmentation(cloud, segmentation)
    times["features"] = time.perf_counter() - start
    start = time.perf_counter()
    _ = segmented.table_features
    times["table features"] = time.perf_counter() - start
    if perception is None:  # first run: fit stand-ins on this cloud's own segments
        labels = [["Keyboard", "Mug", "Phone"][i % 3] for i in range(len(segmented.features))]
        perception = FeatureClassifier().fit(segmented.features, labels)
        objects = segmented.scene.objects
        labelled = [o.with_label(lab) for o, lab in zip(objects[1:], labels, strict=True)]
        knowledge = SpatialKnowledge(classes=["Table", "Keyboard", "Mug", "Phone"]).fit(
            [segmented.scene.replace(objects=[objects[0], *labelled])]
        )
    start = time.perf_counter()
    P = np.zeros((len(segmented.scene), len(knowledge.classes_)))
    P[1:] = perception.probabilities_for(segmented.features, knowledge.classes_)
    P[0, knowledge.classes_.index("Table")] = 1.0
    times["classification"] = time.perf_counter() - start
    start = time.perf_counter()
    knowledge.rerank(segmented.scene, P)
    times["relations+rerank"] = time.perf_counter() - start
    return times, perception, knowledge, segmentation.n_segments, len(cloud)


def report(name: str, path: Path, repeats: int, params: SegmentationParams) -> None:
    _, perception, knowledge, n_segments, n_points = stages(path, None, None, params)
    runs = [stages(path, perception, knowledge, params)[0] for _ in range(repeats)]
    print(f"\n{name}: {n_points} finite points, {n_segments} segments, median of {repeats} runs")
    total = 0.0
    for stage in runs[0]:
        median = float(np.median([r[stage] for r in runs]))
        if stage != "read":
            total += median
        print(f"  {stage:<18} {1000 * median:8.1f} ms")
    print(
        f"  {'detect after read':<18} {1000 * total:8.1f} ms   ratio to {TARGET_S} s: "
        f"{total / TARGET_S:.2f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    add_set_option(parser)
    add_allocator_option(parser)
    args = parser.parse_args()
    use_allocator(args.allocator)
    params = replace(SegmentationParams(), **set_values(args.set))
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    with tempfile.TemporaryDirectory() as folder:
        frame = Path(folder) / "kinect.pcd"
        write_pcd(frame, kinect_frame())
        report(
            f"generated Kinect V2-sized cloud ({KINECT_POINTS} points)", frame, args.repeats, params
        )
        points, colours = camera_frame()
        write_pcd_arrays(Path(folder) / "camera.pcd", points, colours, 512, 424)
        report(
            "simulated Kinect V2 frame, camera frame, organised (512 x 424)",
            Path(folder) / "camera.pcd",
            args.repeats,
            params,
        )
    real = HERE.parent / "shared" / "data" / "kth_annotation_tool" / "example_segmentated.pcd"
    if real.exists():
        report("real desk cloud (example_segmentated.pcd)", real, args.repeats, params)
    else:
        print(f"\nskipped the real cloud: {real} is absent")


if __name__ == "__main__":
    main()
