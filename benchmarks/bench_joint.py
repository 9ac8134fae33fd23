"""Time of labelling a 30-object scene jointly (issue 14's target: under 50 ms), by every
method of ``pqsr.context.joint``, with the metric model's pair scores included.

Run: python benchmarks/bench_joint.py [--objects 30] [--repeats 20]

The metric model is fitted on the real KTH desks (every class with at least 30 objects, box
front end) when ``../shared/data`` is there, else on the tests' synthetic desks; the scene is
the desk with most objects, filled up to ``--objects`` with objects of other desks.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
KTH = ROOT.parent / "shared" / "data" / "kth3d_total" / "scenes.json"
sys.path.insert(0, str(ROOT / "tests"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    import warnings

    from threadpoolctl import threadpool_limits

    from pqsr.context.joint import label_scene
    from pqsr.core.classes import choose_classes
    from pqsr.io.annotations import load_scenes
    from pqsr.models.metric import MetricModel
    from pqsr.perception.front_ends import BoxObserver

    threadpool_limits(limits=1)
    if KTH.exists():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            scenes = load_scenes([KTH])
        source = "the KTH desks, classes with at least 30 objects"
    else:
        from conftest import synthetic_desks

        scenes, source = synthetic_desks(8, 3), "synthetic desks"
    observer = BoxObserver(choose_classes(scenes, [], 30 if KTH.exists() else None))
    items = [observer(s) for s in scenes]
    began = time.perf_counter()
    model = MetricModel().fit(items)
    fitted = time.perf_counter() - began
    richest = max(items, key=lambda o: int(o.scored.sum()))
    objects = [richest.scene.objects[i] for i in np.flatnonzero(richest.scored)]
    features = [richest.features[i] for i in np.flatnonzero(richest.scored)]
    for item in items:  # fill up with other desks' objects
        for i in np.flatnonzero(item.scored):
            if len(objects) >= args.objects:
                break
            objects.append(replace(item.scene.objects[i], id=f"extra_{len(objects)}"))
            features.append(item.features[i])
    scene = richest.scene.replace(objects=objects[: args.objects])
    k, n_classes = len(scene), len(model.classes_)
    P = model.perception_.predict_proba(np.array(features[:k]))
    full = np.full((k, n_classes), 1e-3)
    full[:, model.perception_.classes_] = P
    print(
        f"metric model fitted on {source} in {fitted:.1f} s: {n_classes} classes, "
        f"{len(model.pairs_)} class pairs modelled; a scene of {k} objects"
    )

    def median_ms(run) -> float:
        run()
        times = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            run()
            times.append(time.perf_counter() - start)
        return 1000 * float(np.median(times))

    scores_ms = median_ms(lambda: model.pair_scores(scene))
    print(f"  pair scores (mixture densities of every pair): {scores_ms:6.1f} ms")
    full = np.maximum(full, 1e-12)
    unary = np.log(full / full.sum(axis=1, keepdims=True))
    pairwise = model._pairwise(scene, model.weight_)
    for method in ("icm", "anneal", "exact"):
        search = median_ms(lambda m=method: label_scene(unary, pairwise, m, 0))
        used = label_scene(unary, pairwise, method, 0)[1]
        total = median_ms(lambda m=method: model.set_params(joint=m).label_jointly(scene, full))
        note = "" if used == method else f" (ran {used}: {n_classes}^{k} labellings)"
        print(
            f"  {method:>6}: search {search:6.1f} ms, whole labelling {total:6.1f} ms "
            f"(ratio to 50 ms: {total / 50:.2f}){note}"
        )


if __name__ == "__main__":
    main()
