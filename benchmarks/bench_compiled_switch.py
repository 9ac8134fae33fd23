"""When a process that segments frame after frame takes each compiled loop, in the automatic
mode (``PQSR_COMPILED`` unset): the 45 labelled Kinect clouds of ``../shared/data/mosd/learn``
segmented in turn, as a robot's node segments its camera's frames, and the frame at which
each of the segmentation's loops (``pqsr.core.compiled.CompiledLoop``) was first taken.

Run: python benchmarks/bench_compiled_switch.py [--frames 1500] [--whole-break-even]

``--whole-break-even`` makes every loop wait for its whole break-even even once numba is
imported (the rule before ``own_share``), to compare. Needs the ``fast`` extra (numba).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MOSD = ROOT.parent / "shared" / "data" / "mosd" / "learn"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1500, help="at most this many frames")
    parser.add_argument("--whole-break-even", action="store_true")
    args = parser.parse_args()
    if not MOSD.is_dir():
        sys.exit(f"skipped: {MOSD} is absent (see shared/data/README.md)")
    if importlib.util.find_spec("numba") is None:
        sys.exit("skipped: numba is not installed (pip install -e '.[fast]')")
    os.environ.pop("PQSR_COMPILED", None)  # the automatic mode
    from pqsr.core.allocator import keep_freed_memory
    from pqsr.io.clouds import read_cloud
    from pqsr.segmentation import (
        compiled_folds,
        compiled_graph,
        compiled_moments,
        compiled_normals,
        compiled_plane,
        compiled_table,
    )
    from pqsr.segmentation.objects import segment_cloud

    keep_freed_memory()
    loops = {
        "fold tests": compiled_folds.FOLD_TESTS,
        "components": compiled_graph.COMPONENTS,
        "regrowing": compiled_graph.REGROWING,
        "grid edges": compiled_graph.EDGES,
        "normals' cubic": compiled_normals.CUBIC_TERMS,
        "normals' vectors": compiled_normals.LEAST_VECTORS,
        "moment sums": compiled_moments.WINDOW_SUMS,
        "plane cells": compiled_plane.PLANE_CELLS,
        "table rows": compiled_table.TABLE_ROWS,
    }
    if args.whole_break_even:
        for loop in loops.values():
            loop.own_share = 1.0
    clouds = [read_cloud(MOSD / f"learn{n}.pcd") for n in range(45)]
    taken: dict[str, tuple[int, float]] = {}
    start = time.perf_counter()
    frame = 0
    while frame < args.frames and len(taken) < len(loops):
        segment_cloud(clouds[frame % len(clouds)], None, 0)
        frame += 1
        for name, loop in loops.items():
            if name not in taken and loop._compiled:  # made: taken from now on
                taken[name] = (frame, time.perf_counter() - start)
    rule = "whole break-even" if args.whole_break_even else "own share once numba is imported"
    print(f"automatic mode ({rule}); {frame} frames in {time.perf_counter() - start:.1f} s")
    for name in loops:
        if name in taken:
            at, seconds = taken[name]
            print(f"  {name:<17} taken at frame {at:>5} ({seconds:6.1f} s)")
        else:
            print(f"  {name:<17} not taken in {frame} frames")


if __name__ == "__main__":
    main()
