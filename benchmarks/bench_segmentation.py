"""Segmentation on the 45 labelled Kinect clouds of the modified Object Segmentation Database
(``../shared/data/mosd/learn``): parts found, segments per object, table plane, seconds.

Run: python benchmarks/bench_segmentation.py [--up exact|auto|X,Y,Z] [--clouds 0-44]
[--set NAME=VALUE ...] [--allocator pqsr|system] [--profile]

Each cloud (640 x 480, camera frame) is read, segmented with the defaults (timed after
reading, on one core) and scored against its per-point labels (``pqsr.segmentation.scoring``): a
labelled part (each label of 20 or more) of at least 100 points is found when one of pqsr's
parts has IoU >= 0.5 with it, a whole object (``label // 10``) when one of its segments has.
``--up auto`` (the default) finds up from the cloud; ``--up exact`` gives the segmentation the
up direction of the labelled table points (the best it can be told). ``--set`` changes a
parameter, to see how the figures hold around the defaults. Figures are per category, as the
data set groups its clouds: boxes 0-16, stacked boxes 17-24, occluded 25-32, cylinders 33-44.

With the optional ``open3d`` extra installed (``pip install -e ".[open3d]"``), the same
clouds are also segmented by Open3D's usual pipeline, timed and scored the same way in the
same run, and the ratio of the times printed: RANSAC plane (1 cm, 1000 iterations), the points
1 cm to 1.2 m above it on the camera's side, 1 cm voxels, DBSCAN (eps 2 cm, 10 voxels), each
point labelled by its voxel's cluster, clusters under 100 points dropped. ``--no-open3d``
leaves it out.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MOSD = ROOT.parent / "shared" / "data" / "mosd" / "learn"
CATEGORIES = {
    "boxes": range(0, 17),
    "stacked": range(17, 25),
    "occluded": range(25, 33),
    "cylinders": range(33, 45),
}


def table_up(points: np.ndarray, labels: np.ndarray) -> tuple[float, float, float]:
    """The labelled table's normal, towards the camera (the origin of a camera frame)."""
    table = points[(labels >= 1) & (labels <= 9)]
    table = table[np.all(np.isfinite(table), axis=1)]
    centre = table.mean(axis=0)
    normal = np.linalg.svd(table - centre, full_matrices=False)[2][-1]
    if normal @ (-centre) < 0:
        normal = -normal
    return tuple(float(v) for v in normal)  # type: ignore[return-value]


def open3d_segments(points: np.ndarray, seed: int = 0) -> tuple[list[np.ndarray], np.ndarray]:
    """Open3D's plane-and-clusters pipeline (see the module docstring) on finite camera-frame
    points: the segments (rows of ``points``) and the plane ``(a, b, c, d)``."""
    import open3d as o3d  # optional: the open3d extra

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    o3d.utility.random.seed(seed)
    model, _ = cloud.segment_plane(distance_threshold=0.01, ransac_n=3, num_iterations=1000)
    plane = np.asarray(model, dtype=float)
    if plane[3] < 0:  # the normal towards the camera, at the frame's origin
        plane = -plane
    height = points @ plane[:3] + plane[3]
    above = np.flatnonzero((height > 0.01) & (height < 1.2))
    if len(above) == 0:
        return [], plane
    cells = np.floor(points[above] / 0.01).astype(np.int64)
    cells -= cells.min(axis=0)
    span = cells.max(axis=0) + 1
    keys = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]
    _, voxel, counts = np.unique(keys, return_inverse=True, return_counts=True)
    centres = np.stack(
        [np.bincount(voxel, points[above, c], len(counts)) / counts for c in range(3)], axis=1
    )
    voxels = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(centres))
    labels = np.asarray(voxels.cluster_dbscan(eps=0.02, min_points=10))[voxel]
    segments = [above[labels == k] for k in range(int(labels.max()) + 1)]
    return [s for s in segments if len(s) >= 100], plane


def parse_value(name: str, value: str):
    """A ``--set`` value: ``none``, ``true``/``false``, or a number of the field's type
    (angles given in degrees)."""
    from pqsr.segmentation.plane import SegmentationParams

    words = {"none": None, "true": True, "false": False}
    if value.lower() in words:
        return words[value.lower()]
    number = float(value)
    if name.endswith("_angle"):
        return float(np.deg2rad(number))
    default = getattr(SegmentationParams(), name)
    return int(number) if isinstance(default, int) and not isinstance(default, bool) else number


def add_set_option(parser: argparse.ArgumentParser) -> None:
    """``--set NAME=VALUE``, repeatable: another value of a SegmentationParams field, as
    :func:`parse_value` reads it (the segmentation benchmarks all take it)."""
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="another value of a SegmentationParams field (angles in degrees; none, true, "
        "false), e.g. --set concave_angle=30 or --set grid=false; repeatable",
    )


def add_allocator_option(parser: argparse.ArgumentParser) -> None:
    """``--allocator pqsr|system``: keep freed memory as the ``pqsr`` command does
    (:func:`pqsr.core.allocator.keep_freed_memory`, the default), or leave the C library's
    defaults (the segmentation benchmarks all take it)."""
    parser.add_argument(
        "--allocator",
        choices=("pqsr", "system"),
        default="pqsr",
        help="keep freed memory as `pqsr` does (default), or the C library's defaults",
    )


def use_allocator(choice: str) -> None:
    """Set the allocator up as ``--allocator`` says, and say how."""
    from pqsr.core.allocator import keep_freed_memory

    kept = choice == "pqsr" and keep_freed_memory()
    print(f"allocator: {'freed memory kept, as pqsr does' if kept else 'the C library defaults'}")


def set_values(settings: list[str]) -> dict:
    """The fields ``--set`` changes, by name, each value read by :func:`parse_value`."""
    return {name: parse_value(name, value) for name, value in (s.split("=", 1) for s in settings)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--up", default="auto")
    parser.add_argument("--clouds", default="0-44")
    parser.add_argument(
        "--colour-tolerance",
        default="60",
        help="RGB distance of colour region growing, or 'none' (geometry only)",
    )
    add_set_option(parser)
    add_allocator_option(parser)
    parser.add_argument("--no-open3d", action="store_true", help="leave Open3D out")
    parser.add_argument(
        "--profile",
        action="store_true",
        help="run pqsr's segmentation under cProfile (every cloud but the first) and print "
        "each stage's time a cloud",
    )
    args = parser.parse_args()
    if not MOSD.is_dir():
        sys.exit(f"skipped: {MOSD} is absent (see shared/data/README.md)")
    use_allocator(args.allocator)  # for both pipelines: one process
    os.environ["OMP_NUM_THREADS"] = "1"  # Open3D's DBSCAN on one core too
    try:
        import open3d  # noqa: F401
    except ImportError:
        args.no_open3d = True
        print("Open3D is not installed (pip install -e '.[open3d]'): pqsr alone")
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)  # one core, as the figures are quoted
    from pqsr.io.clouds import read_cloud
    from pqsr.segmentation.objects import segment_cloud
    from pqsr.segmentation.plane import SegmentationError, SegmentationParams
    from pqsr.segmentation.scoring import read_point_labels, score_segmentation, whole_objects

    changes = set_values(args.set)
    profiler = cProfile.Profile() if args.profile else None
    low, high = (int(v) for v in args.clouds.split("-"))
    rows, o3d_rows = [], []
    noise: list[float] = []  # the depth noise each cloud measured, over the Kinect model's
    for number in range(low, high + 1):
        path = MOSD / f"learn{number}.pcd"
        cloud = read_cloud(path)
        labels = read_point_labels(path)
        points = cloud.file_points()
        if args.up == "exact":
            up = table_up(points, labels)
        elif args.up == "auto":
            up = None  # found from the cloud (pqsr.segmentation.plane.estimate_up)
        else:
            up = tuple(float(v) for v in args.up.split(","))
        colour = None if args.colour_tolerance == "none" else float(args.colour_tolerance)
        params = replace(SegmentationParams(up=up, colour_tolerance=colour), **changes)  # type: ignore[arg-type]
        began = time.perf_counter()
        try:
            if profiler is not None and number > low:  # the first pays for imports and loads
                profiler.enable()
            segmentation = segment_cloud(cloud, params, 0)
        except SegmentationError as error:
            rows.append((number, None, time.perf_counter() - began, str(error), None))
            continue
        finally:
            if profiler is not None:
                profiler.disable()
        seconds = time.perf_counter() - began
        if segmentation.params.noise_scale is not None:
            noise.append(segmentation.params.noise_scale)
        parts = segmentation.labels if segmentation.parts is None else segmentation.parts
        objects = [cloud.indices[segmentation.labels == s] for s in range(segmentation.n_segments)]
        surfaces = [cloud.indices[parts == s] for s in range(int(parts.max()) + 1)]
        plane = np.append(segmentation.plane.normal, segmentation.plane.offset)
        whole = score_segmentation(whole_objects(labels), objects, points, plane)
        rows.append(
            (number, score_segmentation(labels, surfaces, points, plane), seconds, "", whole)
        )
        if not args.no_open3d:
            began = time.perf_counter()
            segments, o3d_plane = open3d_segments(cloud.points)
            o3d_seconds = time.perf_counter() - began
            found_by = [cloud.indices[s] for s in segments]
            o3d_rows.append(
                (
                    number,
                    score_segmentation(labels, found_by, points, o3d_plane),
                    o3d_seconds,
                    "",
                    score_segmentation(whole_objects(labels), found_by, points, o3d_plane),
                )
            )
    print_table("pqsr", rows)
    if o3d_rows:
        print_table("Open3D", o3d_rows)
        ours = np.median([r[2] for r in rows])
        theirs = np.median([r[2] for r in o3d_rows])
        print(
            f"median time a cloud, one core: pqsr {ours:.3f} s, Open3D {theirs:.3f} s, "
            f"ratio {ours / theirs:.2f}"
        )
    if noise:
        print(
            f"depth noise measured on the tables: {min(noise):.2f}-{max(noise):.2f} of a Kinect's"
        )
    for number, score, _, error, _ in rows:
        if score is None:
            print(f"learn{number}: {error}")
    if profiler is not None:
        print_stages(profiler, len(rows) - 1)


STAGES = {
    "segment_cloud": "all of the segmentation",
    "estimate_up": "up found",
    "find_support_plane": "support plane (RANSAC, largest patch, rectangle)",
    "_largest_patch": "  of which the planes' largest patches and outlines",
    "table_frame": "table frame (the rectangle of the patch's outline)",
    "table_rows": "the table's band and the points over it",
    "depth_noise_scale": "depth noise measured on the band",
    "grid_objects": "objects on the image grid",
    "_regions": "  the groups of pixels within reach (a grown mask)",
    "grid_surface": "normals (window moments)",
    "window_sums": "  of which the windows' moment sums",
    "fold_pixels": "fold tests",
    "_regrow": "regrowing",
    "_objects_of_parts": "objects of parts",
}
"""Functions whose cumulative time :func:`print_stages` prints, and what each is."""


def print_stages(profiler: cProfile.Profile, clouds: int) -> None:
    """Each stage's cumulative time a cloud under the profiler (which adds its own cost:
    shares, not absolute times, are what to read)."""
    stats = pstats.Stats(profiler).stats  # type: ignore[attr-defined]
    total: dict[str, float] = {}
    for (_, _, name), (_, _, _, cumulative, _) in stats.items():
        if name in STAGES:
            total[name] = total.get(name, 0.0) + cumulative
    print("stages under cProfile, ms a cloud (nested: a stage includes those below it)")
    for name, what in STAGES.items():
        print(f"  {1000 * total.get(name, 0.0) / max(clouds, 1):7.1f}  {name}: {what}")


def print_table(who: str, rows: list) -> None:
    """Parts and whole objects found per category, as the module docstring says."""
    print(
        f"{who}: labelled parts (each label of 20 or more) against its parts, and whole "
        "objects (label // 10) against its segments"
    )
    print(
        f"{'category':>10} {'clouds':>6} {'tables':>6} {'parts':>6} {'found':>6} "
        f"{'fraction':>8} {'objects':>7} {'found':>6} {'fraction':>8} {'seg/obj':>8} "
        f"{'plane cm':>8} {'s/cloud':>8}"
    )
    for name, members in [*CATEGORIES.items(), ("all", range(0, 45))]:
        chosen = [r for r in rows if r[0] in members]
        if not chosen:
            continue
        scored = [r[1] for r in chosen if r[1] is not None]
        parts = [p for s in scored for p in s.parts]
        found = sum(p.found for p in parts)
        whole = [p for r in chosen if r[4] is not None for p in r[4].parts]
        whole_found = sum(p.found for p in whole)
        per_object = [
            n for r in chosen if r[4] is not None for n in r[4].segments_per_object.values()
        ]
        plane = [s.table_distance for s in scored]
        per = np.median(per_object) if per_object else 0.0
        print(
            f"{name:>10} {len(chosen):>6} {len(scored):>6} {len(parts):>6} {found:>6} "
            f"{found / max(len(parts), 1):>8.2f} {len(whole):>7} {whole_found:>6} "
            f"{whole_found / max(len(whole), 1):>8.2f} {per:>8.1f} "
            f"{100 * np.median(plane) if plane else float('nan'):>8.2f} "
            f"{np.median([r[2] for r in chosen]):>8.3f}"
        )


if __name__ == "__main__":
    main()
