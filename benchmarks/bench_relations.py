"""The relation hot path beside an earlier commit's, in one run (issue 29).

Run: python benchmarks/bench_relations.py [--against b84fda0] [--sizes 100,1000,10000]
[--rounds 3]

Times ``SpatialKnowledge.rerank`` (the seven relations, the field intensity and the
re-ranking) on random desk-like scenes of each size, for this tree and for a git worktree of
``--against`` made beside it in a temporary folder. Each measurement runs in a fresh process
with only that tree's ``src`` on the path; the two trees take turns, round after round, so
that other work on the machine weighs on both alike. It prints each tree's median over the
rounds and the ratio (this tree's time over the other's; the issue's target at 1000 objects
is at most 0.2).

Two layouts: "table" is ``tests/conftest.py``'s ``random_scene`` (every object on one 1.6 m
table, so every pair is near and no pair can be skipped), at every size; "map" is
``benchmarks/bench_scale.py``'s (0.16 m^2 of floor an object, a robot's long-term map), at
10,000 objects and more. Both are drawn from a seed by numpy alone, so both trees re-rank
exactly the same input; the knowledge is fitted on a few small
random scenes of the same classes (the cost does not depend on what was learned).

This tree is timed twice where numba (the ``fast`` extra) is installed: with the tiles of
pairs computed by numpy (``PQSR_COMPILED=0``) and by the compiled kernel
(:mod:`pqsr.relations.compiled`), each against the other commit's time of the same round.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

TIMER = r"""
import json, sys, time
import numpy as np
sys.path.insert(0, sys.argv[4])  # benchmarks/ of this tree: tracked.common draws the scenes
try:
    from pqsr.relations.knowledge import SpatialKnowledge
except ImportError:  # the flat layout of earlier commits
    from pqsr.knowledge import SpatialKnowledge
from tracked.common import CLASSES, floor_scene, table_scene

size, repeats, layout = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
knowledge = SpatialKnowledge(classes=CLASSES).fit([table_scene(s, 30, CLASSES) for s in range(4)])
test = table_scene(size, size, CLASSES) if layout == "table" else floor_scene(size, size)
P = np.random.default_rng(size).dirichlet(np.ones(len(CLASSES)), size=size)
knowledge.rerank(test, P)  # warm up
times = []
for _ in range(repeats):
    start = time.perf_counter()
    knowledge.rerank(test, P)
    times.append(time.perf_counter() - start)
print(json.dumps(times))
"""


def run(tree: Path, size: int, repeats: int, layout: str, compiled: str = "1") -> list[float]:
    """Times of ``repeats`` re-rankings of a ``size``-object scene with ``tree``'s code
    (``compiled``: ``PQSR_COMPILED``, "0" for numpy's tiles)."""
    environment = {
        "PYTHONPATH": str(tree / "src"),
        "OMP_NUM_THREADS": "1",
        "PATH": "/usr/bin",
        "PQSR_COMPILED": compiled,
    }
    done = subprocess.run(
        [sys.executable, "-c", TIMER, str(size), str(repeats), layout, str(ROOT / "benchmarks")],
        capture_output=True,
        text=True,
        check=True,
        env=environment,
        cwd=tree,
    )
    return [float(t) for t in json.loads(done.stdout)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", default="b84fda0", help="commit to compare with")
    parser.add_argument("--sizes", default="100,1000,10000")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    with tempfile.TemporaryDirectory() as folder:
        other = Path(folder) / "other"
        subprocess.run(
            ["git", "worktree", "add", "--detach", str(other), args.against],
            cwd=ROOT,
            check=True,
            capture_output=True,
        )
        try:
            kernels = ["0", "1"] if importlib.util.find_spec("numba") else ["0"]
            names = {"0": "numpy", "1": "compiled"}
            header = ["layout", "objects", f"{args.against} ms"]
            for kernel in kernels:
                header += [f"{names[kernel]} ms", "ratio"]
            print("".join(f"{h:>14}" for h in header))
            cases = [("table", size) for size in sizes]
            cases += [("map", size) for size in sizes if size >= 10_000]
            for layout, size in cases:
                repeats = 20 if size <= 1000 else 2
                ours: dict[str, list[float]] = {kernel: [] for kernel in kernels}
                theirs: list[float] = []
                for _ in range(args.rounds):
                    for kernel in kernels:
                        ours[kernel] += run(ROOT, size, repeats, layout, kernel)
                    theirs += run(other, size, repeats, layout)
                them = 1000 * np.median(theirs)
                row = [layout, str(size), f"{them:.1f}"]
                for kernel in kernels:
                    mine = 1000 * np.median(ours[kernel])
                    row += [f"{mine:.1f}", f"{mine / them:.3f}"]
                print("".join(f"{v:>14}" for v in row), flush=True)
        finally:
            subprocess.run(
                ["git", "worktree", "remove", "--force", str(other)], cwd=ROOT, check=False
            )


if __name__ == "__main__":
    main()
