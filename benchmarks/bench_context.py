"""Speed of relations and context inference per scene (issue 6 targets: 100 objects < 1 ms,
1000 objects < 30 ms), for the learned model and the paper's field intensity.

Run: python benchmarks/bench_context.py [--repeats N]

Then, for model files (issue 10 target: load a model file and re-rank a 100-object scene in
under 5 ms after loading): each model's file size, the time to load it (with the libraries
imported), and the time to re-rank another detector's distributions for 100 objects.

It fits both models on small generated desks (the inference cost does not depend on what was
learned), then times, on scenes of 10 to 1000 random objects, the whole per-scene inference
after perception: the seven relations, then the context model (learned) or the field
intensity and re-ranking (paper). It prints the median and the ratio to the target.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from conftest import random_scene, synthetic_desks

from pqsr.models.registry import LearnedModel, PaperModel, load_model, save_model
from pqsr.perception.front_ends import BoxObserver

TARGETS_MS = {100: 1.0, 1000: 30.0}


def median_ms(function, repeats: int) -> float:
    function()  # warm up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return 1000 * float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=50)
    args = parser.parse_args()
    observer = BoxObserver()
    items = [observer(s) for s in synthetic_desks(4, 3)]
    learned = LearnedModel().fit(items)
    paper = PaperModel().fit(items)
    n_classes = len(observer.classes)
    header = ("objects", "learned ms", "paper ms", "target ms", "learned/target")
    print("".join(f"{h:>16}" for h in header))
    for k in (10, 100, 300, 1000):
        scene = random_scene(k, k, labels=observer.classes)
        P = np.random.default_rng(k).dirichlet(np.ones(n_classes), size=k)
        repeats = args.repeats if k <= 300 else max(5, args.repeats // 5)
        t_learned = median_ms(lambda s=scene, p=P: learned.rerank(s, p), repeats)
        t_paper = median_ms(lambda s=scene, p=P: paper.rerank(s, p), repeats)
        target = TARGETS_MS.get(k)
        ratio = f"{t_learned / target:.2f}" if target else "-"
        shown = f"{target:.0f}" if target else "-"
        print("".join(f"{v:>16}" for v in (k, f"{t_learned:.3f}", f"{t_paper:.3f}", shown, ratio)))
    print()
    header = ("model file", "KB", "load ms", "rerank 100 ms", "ratio to 5 ms")
    print("".join(f"{h:>16}" for h in header))
    scene = random_scene(100, 100, labels=observer.classes)
    P = np.random.default_rng(100).dirichlet(np.ones(n_classes), size=100)
    with tempfile.TemporaryDirectory() as folder:
        for model in (learned, paper):
            path = Path(folder) / f"{model.name}.json"
            save_model(model, path)
            load_ms = median_ms(lambda p=path: load_model(p), args.repeats)
            loaded = load_model(path)
            rerank_ms = median_ms(lambda m=loaded: m.rerank(scene, P), args.repeats)
            row = (
                model.name,
                f"{path.stat().st_size / 1024:.0f}",
                f"{load_ms:.2f}",
                f"{rerank_ms:.3f}",
                f"{(load_ms + rerank_ms) / 5.0:.2f}",
            )
            print("".join(f"{v:>16}" for v in row))


if __name__ == "__main__":
    main()
