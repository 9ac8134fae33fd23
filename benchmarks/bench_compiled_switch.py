"""When a process that segments frame after frame takes each compiled loop, in the automatic
mode (``PQSR_COMPILED`` unset): the 45 labelled Kinect clouds of ``../shared/data/mosd/learn``
segmented in turn, as a robot's node segments its camera's frames, and the frame at which
each of the segmentation's loops (``pqsr.core.compiled.CompiledLoop``) was first taken.

Run: python benchmarks/bench_compiled_switch.py [--frames 1500] [--whole-break-even] [--loads]

``--whole-break-even`` makes every loop wait for its whole break-even even once a compiled
loop has run (the rule before ``own_share``), to compare. ``--loads`` instead measures what
the rule weighs, in fresh processes (three rounds): numba's import (after numpy, scipy and
pqsr), then, with ``PQSR_COMPILED=1``, a cloud's first segmentation less its second (the
segmentation's nine loops' code) and a 1,000-object scene's first re-ranking less its
second (the relations' kernel's), in either order: whichever comes first pays the start of
numba's runtime too. With ``PQSR_COMPILED=0`` the same differences are numpy's own first
calls. Needs the ``fast`` extra (numba).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MOSD = ROOT.parent / "shared" / "data" / "mosd" / "learn"

LOADS = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])  # benchmarks/: tracked.common draws the re-ranked scene
import numpy as np
from pqsr.io.clouds import read_cloud
from pqsr.relations.knowledge import SpatialKnowledge
from pqsr.segmentation.objects import segment_cloud
from tracked.common import CLASSES, table_scene

cloud = read_cloud(sys.argv[2])
knowledge = SpatialKnowledge(classes=CLASSES).fit([table_scene(s, 30, CLASSES) for s in range(4)])
scene = table_scene(1000, 1000, CLASSES)
P = np.random.default_rng(0).dirichlet(np.ones(len(CLASSES)), size=1000)

def twice(work):
    times = []
    for _ in range(2):
        start = time.perf_counter()
        work()
        times.append(time.perf_counter() - start)
    return times[0] - times[1]

start = time.perf_counter()
import numba  # noqa: F401
imported = time.perf_counter() - start
work = {
    "segmentation": lambda: segment_cloud(cloud, None, 0),
    "relations": lambda: knowledge.rerank(scene, P),
}
print(json.dumps({"import": imported, **{name: twice(work[name]) for name in sys.argv[3:]}}))
"""
"""Run in a fresh process: numba's import, then each first call less the second, in the
order given."""


def loads(rounds: int = 3) -> None:
    """Print what :func:`main`'s rule weighs (the module docstring's ``--loads``)."""
    orders = (("segmentation", "relations"), ("relations", "segmentation"))
    cases = [(switch, order) for switch in ("1", "0") for order in orders]
    measured: dict[tuple[str, tuple[str, ...]], list[dict[str, float]]] = {c: [] for c in cases}
    for _ in range(rounds):
        for switch, order in cases:
            where = [str(ROOT / "benchmarks"), str(MOSD / "learn3.pcd")]
            done = subprocess.run(
                [sys.executable, "-c", LOADS, *where, *order],
                capture_output=True,
                text=True,
                check=True,
                env={**os.environ, "PQSR_COMPILED": switch, "OMP_NUM_THREADS": "1"},
            )
            measured[switch, order].append(json.loads(done.stdout))

    def span(values: list[float]) -> str:
        return f"{1000 * min(values):.0f}-{1000 * max(values):.0f} ms"

    every = [m["import"] for runs in measured.values() for m in runs]
    print(f"numba's import: {span(every)}")
    print("first call less the second, ms (PQSR_COMPILED=1: the code's load; =0: numpy's own)")
    for switch, order in cases:
        runs = measured[switch, order]
        parts = [f"{name} {span([m[name] for m in runs])}" for name in order]
        print(f"  PQSR_COMPILED={switch}, in this order: " + ", then ".join(parts))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1500, help="at most this many frames")
    parser.add_argument("--whole-break-even", action="store_true")
    parser.add_argument("--loads", action="store_true", help="measure the loads the rule weighs")
    args = parser.parse_args()
    if not MOSD.is_dir():
        sys.exit(f"skipped: {MOSD} is absent (see shared/data/README.md)")
    if importlib.util.find_spec("numba") is None:
        sys.exit("skipped: numba is not installed (pip install -e '.[fast]')")
    if args.loads:
        loads()
        return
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
    rule = "whole break-even" if args.whole_break_even else "own share once a loop has run"
    print(f"automatic mode ({rule}); {frame} frames in {time.perf_counter() - start:.1f} s")
    for name in loops:
        if name in taken:
            at, seconds = taken[name]
            print(f"  {name:<17} taken at frame {at:>5} ({seconds:6.1f} s)")
        else:
            print(f"  {name:<17} not taken in {frame} frames")


if __name__ == "__main__":
    main()
