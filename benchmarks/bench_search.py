"""Speed of a search map (issue 16 target: a 30-object scene at 2 cm in under 20 ms).

Run: python benchmarks/bench_search.py [--repeats N]

Fits both models on the real KTH desks when they are in ../shared/data (else on small
generated desks), then times ``model.where`` on desk-sized scenes of 5, 30 and 100 objects at
2 cm cells (a 1.6 x 0.8 m table: 3200 cells), and prints the median and the ratio to 20 ms.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

from conftest import KTH_JSON, synthetic_desks  # noqa: E402

from pqsr.core.scene import Scene, SceneObject, default_viewpoint  # noqa: E402
from pqsr.io.annotations import load_scenes  # noqa: E402
from pqsr.models.registry import make_model  # noqa: E402
from pqsr.perception.front_ends import BoxObserver  # noqa: E402

TARGET_MS = 20.0


def desk(n: int, seed: int) -> Scene:
    rng = np.random.default_rng(seed)
    table = SceneObject(
        "table", "Table", np.array([0.8, 0.4, 0.0]), np.eye(3), np.array([1.6, 0.8, 0.0])
    )
    labels = ("Keyboard", "Monitor", "Mouse", "Mug", "Phone")
    objects = [table]
    for i in range(n - 1):
        centre = [*rng.uniform([0, 0], [1.6, 0.8]), 0.04]
        yaw, size = rng.uniform(-np.pi, np.pi), rng.uniform(0.04, 0.2, 3)
        objects.append(SceneObject.from_yaw(f"o{i}", labels[i % 5], centre, yaw, size))
    return Scene(f"desk{n}", tuple(objects), default_viewpoint(table))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    if KTH_JSON.exists():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            scenes = load_scenes(KTH_JSON)
        source = "the 351 real KTH desks"
    else:
        scenes = synthetic_desks(4, 3)
        source = f"small generated desks ({KTH_JSON} is absent)"
    observer = BoxObserver()
    items = [observer(s) for s in scenes]
    models = {name: make_model(name).fit(items) for name in ("learned", "paper")}
    print(f"models fitted on {source}; maps at 2 cm over a 1.6 x 0.8 m table")
    print("".join(f"{h:>16}" for h in ("objects", "learned ms", "paper ms", "learned/20 ms")))
    for n in (5, 30, 100):
        scene = desk(n, n)
        times = {}
        for name, model in models.items():
            model.where(scene, "Mug")  # warm up (kernel images are made once)
            runs = []
            for _ in range(args.repeats):
                start = time.perf_counter()
                model.where(scene, "Mug")
                runs.append(time.perf_counter() - start)
            times[name] = 1000 * float(np.median(runs))
        row = (
            n,
            f"{times['learned']:.2f}",
            f"{times['paper']:.2f}",
            f"{times['learned'] / TARGET_MS:.2f}",
        )
        print("".join(f"{v:>16}" for v in row))


if __name__ == "__main__":
    main()
