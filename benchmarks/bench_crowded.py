"""Segmentation on simulated crowded tabletops (:func:`pqsr.sim.crowded.crowded_table`): 10-20
objects of mixed shapes, touching, stacked and hiding one another, labelled as the Object
Segmentation Database's clouds are, and scored as ``bench_segmentation.py`` scores those.

Run: python benchmarks/bench_crowded.py [--tables N] [--first SEED] [--why]
[--set NAME=VALUE ...] [--allocator pqsr|system]

A labelled part (each label of 20 or more) of at least 100 points is found when one of
pqsr's parts has IoU >= 0.5 with it, a whole object (``label // 10``) when one of its
segments has. Figures per kind of object (a mug is two parts, its body and its handle; the
handle seldom has 100 points), then in all; with the ``open3d`` extra, Open3D's
plane-and-DBSCAN pipeline (``bench_segmentation.open3d_segments``) on the same frames, and
the times of both on one core. ``--why`` adds, for each object pqsr missed, why: merged with
the objects it touches (and whether one is of its colour), split, or mostly in no segment.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_segmentation import (
    add_allocator_option,
    add_set_option,
    open3d_segments,
    set_values,
    use_allocator,
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tables", type=int, default=20)
    parser.add_argument("--first", type=int, default=0, help="seed of the first table")
    parser.add_argument("--no-open3d", action="store_true")
    parser.add_argument("--why", action="store_true", help="say why each missed object was")
    add_set_option(parser)
    add_allocator_option(parser)
    args = parser.parse_args()
    use_allocator(args.allocator)
    os.environ["OMP_NUM_THREADS"] = "1"
    try:
        import open3d  # noqa: F401
    except ImportError:
        args.no_open3d = True
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)

    from pqsr.io.clouds import PointCloud
    from pqsr.segmentation.objects import segment_cloud
    from pqsr.segmentation.plane import SegmentationError, SegmentationParams
    from pqsr.segmentation.scoring import score_segmentation, whole_objects
    from pqsr.sim.crowded import HEIGHT, KINDS, WIDTH, crowded_table

    params = replace(SegmentationParams(), **set_values(args.set))
    who = ["pqsr"] + ([] if args.no_open3d else ["Open3D"])
    found = {w: {k: [0, 0, 0, 0] for k in (*dict.fromkeys(KINDS), "all")} for w in who}
    seconds: dict[str, list[float]] = {w: [] for w in who}
    objects = stacked = touching = 0
    reasons: Counter[str] = Counter()
    noise: list[float] = []  # the depth noise each table measured, over the Kinect model's
    for seed in range(args.first, args.first + args.tables):
        frame = crowded_table(seed)
        objects, stacked, touching = (
            objects + frame.n_objects,
            stacked + frame.stacked,
            touching + frame.touching,
        )
        finite = np.flatnonzero(np.all(np.isfinite(frame.points), axis=1))
        cloud = PointCloud(
            frame.points[finite], frame.colours[finite], finite, WIDTH * HEIGHT, WIDTH, HEIGHT
        )
        for name in who:
            began = time.perf_counter()
            if name == "pqsr":
                try:
                    s = segment_cloud(cloud, params, seed=0)
                except SegmentationError as error:
                    print(f"table {seed}: {error}")
                    continue
                took = time.perf_counter() - began
                if s.params.noise_scale is not None:
                    noise.append(s.params.noise_scale)
                if args.why:
                    labels = np.full(WIDTH * HEIGHT, -1)
                    labels[cloud.indices] = s.labels
                    reasons.update(why_missed(frame, whole_objects(frame.labels), labels))
                parts = [cloud.indices[s.parts == k] for k in range(int(s.parts.max()) + 1)]
                segments = [cloud.indices[s.labels == k] for k in range(s.n_segments)]
                plane = np.append(s.plane.normal, s.plane.offset)
            else:
                found_by, plane = open3d_segments(cloud.points)
                took = time.perf_counter() - began
                parts = segments = [cloud.indices[f] for f in found_by]
            seconds[name].append(took)
            by_part = score_segmentation(frame.labels, parts, frame.points, plane)
            by_object = score_segmentation(
                whole_objects(frame.labels), segments, frame.points, plane
            )
            for column, score in ((0, by_part), (2, by_object)):
                for p in score.parts:
                    kind = frame.kinds[p.label // 10 - 2]
                    for key in (kind, "all"):
                        found[name][key][column] += int(p.found)
                        found[name][key][column + 1] += 1
    print(
        f"{args.tables} crowded tables (seeds {args.first}-{args.first + args.tables - 1}): "
        f"{objects} objects, {stacked} stacked on a box, {touching} placed against another"
    )
    for name in who:
        print(f"{name}: parts found, whole objects found (of those with 100 points or more)")
        for kind, (pf, pn, of, on) in found[name].items():
            print(
                f"  {kind:>9} parts {pf:>4} / {pn:<4} ({pf / max(pn, 1):.2f})   "
                f"objects {of:>4} / {on:<4} ({of / max(on, 1):.2f})"
            )
        print(f"  median time a table, one core: {np.median(seconds[name]):.3f} s")
    if noise:
        print(
            f"depth noise measured on the tables: {min(noise):.2f}-{max(noise):.2f} of a Kinect's"
        )
    if args.why:
        print("objects pqsr missed, by why:")
        for reason, count in reasons.most_common():
            print(f"  {count:>4}  {reason}")


def why_missed(frame, whole: np.ndarray, segment_of: np.ndarray) -> list[str]:
    """Why each object of 100 points or more that no segment matches (IoU >= 0.5) was
    missed: its best-overlapping segment holds other objects (merged, named by kind, and
    whether one is of its colour), or holds less than half of it (split), or it is mostly
    in no segment. ``whole``: the frame's labels as whole objects, ``segment_of`` each pixel's
    segment (-1 for none)."""
    reasons = []
    for label in np.unique(whole[whole >= 20]):
        mine = whole == label
        if mine.sum() < 100:
            continue
        kind = frame.kinds[label // 10 - 2]
        ids, counts = np.unique(segment_of[mine], return_counts=True)
        best, shared = ids[np.argmax(counts)], counts.max()
        if best < 0:
            reasons.append(f"{kind}: mostly in no segment")
            continue
        segment = segment_of == best
        if shared / (mine.sum() + segment.sum() - shared) >= 0.5:
            continue
        if shared < mine.sum() / 2:
            reasons.append(f"{kind}: split")
            continue
        others = np.unique(whole[segment & ~mine])
        others = others[others >= 20]
        colour = frame.colours[mine][0].astype(int)
        alike = any(
            np.abs(frame.colours[whole == o][0].astype(int) - colour).sum() < 60 for o in others
        )
        names = ", ".join(sorted({frame.kinds[o // 10 - 2] for o in others}))
        reasons.append(f"{kind}: merged with {names}" + (" (one of its colour)" if alike else ""))
    return reasons


if __name__ == "__main__":
    main()
