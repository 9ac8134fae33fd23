"""What the temperature of a perception fitted apart does to the demo: for each temperature
given, the demo's fold (``pqsr demo``: context from the annotated desks, perception from the
training clouds, evaluated on the other clouds) with the temperature fixed, against the one
the model chooses on the training clouds' desks (``chosen``).

Run: python benchmarks/bench_demo_temperature.py [--out demo] [--seed 0] [--classes paper]
     [--temperatures chosen,1,2,5,10,20] [--models learned] [--prior-sd 0.5,1,2]

The scenes are those of ``pqsr demo --out OUT --seed S`` (generated into ``OUT/scenes`` when
absent, reused when there); each model's context is fitted once and its perception taken
from the clouds at each temperature (``SceneModel.take_perception_from(items,
temperatures)``). It prints, per model and temperature, the temperature taken, the uniform
share, accuracy before and after context, perception's log-loss, and what context put right
and overruled. The temperature is chosen on the training clouds only; the other rows show how
much the evaluation clouds would have liked another, which no choice made on the training
clouds may look at. ``--prior-sd`` gives the ``chosen`` row once for each standard deviation
of the prior on the temperature's log (``take_perception_from(..., prior_sd=)``; by default
``pqsr.models.base.TEMPERATURE_PRIOR_SD``), to see how much that width decides. Per model it
also prints what the choice is made from: the training clouds' negative log-likelihood at
each temperature (its best share), each owner perceived by a perception fitted without them.

``--on-boxes R`` asks instead how well three owners can choose at all, where data is
plentiful: on the demo's annotated desks (box features), R times, a perception of the model's
kind fitted on the desks of three owners drawn at random, the temperature those three choose
(each owner perceived by a perception fitted without them, as ``take_perception_from``
does), beside the temperature of least log-loss on every other owner's desks.
"""

from __future__ import annotations

import argparse
import copy
import time
from pathlib import Path
from typing import Any

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("demo"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--classes", default="paper", choices=("paper", "many"))
    parser.add_argument("--temperatures", default="chosen,1,2,5,10,20")
    parser.add_argument("--models", default="learned")
    parser.add_argument("--on-boxes", type=int, default=0, metavar="R")
    parser.add_argument("--prior-sd", default="", help="comma-separated; '' for the model's")
    args = parser.parse_args()
    if args.on_boxes:
        on_boxes(args.classes, args.seed, args.on_boxes)
        return

    from pqsr.defaults import DEMO_ANNOTATED
    from pqsr.evaluation.runs import explicit_fold, run_evaluation
    from pqsr.io.annotations import load_scenes
    from pqsr.models.base import TEMPERATURE_GRID, TEMPERATURE_PRIOR_SD
    from pqsr.models.registry import make_model
    from pqsr.perception.front_ends import BoxObserver, CloudObserver
    from pqsr.sim.demo import CLASS_SETS, N_SCENES, N_TRAIN, PER_OWNER, ensure_scenes, folder_lock
    from pqsr.sim.desks import annotated_desks

    sds = [float(t) for t in args.prior_sd.split(",")] if args.prior_sd else []
    grids: dict[str, tuple[tuple[float, ...], float]] = {}
    for text in args.temperatures.split(","):
        if text != "chosen":
            grids[text] = (float(text),), TEMPERATURE_PRIOR_SD
            continue
        for sd in sds or [TEMPERATURE_PRIOR_SD]:  # chosen under each prior asked for
            grids[f"sd {sd:g}" if sds else text] = TEMPERATURE_GRID, sd
    classes = CLASS_SETS[args.classes]
    with folder_lock(args.out):
        files = ensure_scenes(args.out / "scenes", N_SCENES, args.seed)
    scenes = load_scenes(files)
    clouds = {s.id: Path(f).with_suffix(".pcd") for s, f in zip(scenes, files, strict=True)}
    observer = SegmentedOnce(CloudObserver(clouds, classes, others="reference"))
    boxes = BoxObserver(classes, others="reference", seed=args.seed)
    context_from = [boxes(d) for d in annotated_desks(DEMO_ANNOTATED, args.seed, PER_OWNER)]
    folds = [explicit_fold(scenes[:N_TRAIN], scenes[N_TRAIN:])]
    train = [observer(s) for s in scenes[:N_TRAIN]]
    print(
        f"seed {args.seed}, classes {args.classes}: context from {len(context_from)} "
        f"annotated desks, perception from {len(train)} clouds, evaluated on "
        f"{len(scenes) - N_TRAIN}"
    )
    header = "model    given   T taken  share  before  after  log-loss  put right  overruled"
    print(header)
    for name in args.models.split(","):
        start = time.perf_counter()
        context = make_model(name).fit(context_from)
        fit_seconds = time.perf_counter() - start
        for text, (grid, sd) in grids.items():
            model = copy.deepcopy(context).take_perception_from(train, grid, sd)
            report, _ = run_evaluation(
                folds, observer, [name], context_from=context_from, fitted={name: model}
            )[name]
            taken = model.training_["perception_from"]
            changes = report["context_changes"]
            errors = sum(changes["errors_before_per_class"].values())
            print(
                f"{name:8} {text:>6} {taken['temperature']:7g} {taken['uniform']:6g} "
                f"{report['accuracy_before']:7.3f} {report['accuracy_after']:6.3f} "
                f"{report['log_loss_before']:9.3f} {changes['corrected']:5d} / "
                f"{errors:<3d} {changes['overruled']:9d}"
            )
        print(f"{name}: context fitted in {fit_seconds:.0f} s; {likelihoods(model, train)}")


def likelihoods(model: Any, train: list[Any]) -> str:
    """The training clouds' negative log-likelihood (nats) at each temperature of the grid,
    at its best share, as ``take_perception_from`` computes it before the prior."""
    from pqsr.models.base import tempering_losses

    inner = model._inner_perceptions(train, model._new_perception)
    held = [o for o in train if o.scored.any() and o.group in inner]
    n = sum(int(o.scored.sum()) for o in held)
    losses = tempering_losses(inner, held, len(model.classes_), model._default_uniform())
    curve = " ".join(f"{t:g}:{n * v:.1f}" for t, v in at_best_share(losses).items())
    return f"training clouds ({n} objects), negative log-likelihood at each T: {curve}"


def at_best_share(losses: dict[tuple[float, float], float]) -> dict[float, float]:
    """Each temperature's least log-loss over the shares, in increasing temperature."""
    best: dict[float, float] = {}
    for (t, _), loss in losses.items():
        best[t] = min(loss, best.get(t, np.inf))
    return dict(sorted(best.items()))


def on_boxes(class_set: str, seed: int, repeats: int) -> None:
    """Temperatures chosen by three owners' annotated desks against the best on the rest."""
    from pqsr.defaults import DEMO_ANNOTATED
    from pqsr.models.base import _tempering_for, tempering_losses
    from pqsr.models.fitting import fit_perception
    from pqsr.models.learned import LearnedModel
    from pqsr.perception.front_ends import BoxObserver
    from pqsr.sim.demo import CLASS_SETS, PER_OWNER
    from pqsr.sim.desks import annotated_desks

    classes = CLASS_SETS[class_set]
    n = len(classes)
    model = LearnedModel()  # its perception, shrinkage and uniform share, as the demo's

    def fit(part: list[Any]) -> Any:
        return fit_perception(part, model.perception, model.shrinkage)

    boxes = BoxObserver(classes, others="reference", seed=seed)
    items = [boxes(d) for d in annotated_desks(DEMO_ANNOTATED, seed, PER_OWNER)]
    owners = sorted({o.group for o in items})
    rng = np.random.default_rng(seed)
    print(f"classes {class_set}, seed {seed}: {len(items)} annotated desks of {len(owners)} owners")
    print("draw  chosen by 3 owners (T, share)  best on the others  log-loss at each T")
    for draw in range(repeats):
        three = set(rng.choice(owners, 3, replace=False))
        train = [o for o in items if o.group in three]
        rest = [o for o in items if o.group not in three and o.scored.any()]
        inner = {g: fit([o for o in train if o.group != g]) for g in three}
        chosen = _tempering_for(inner, [o for o in train if o.scored.any()], n, model.uniform)
        full = fit(train)  # the perception of all three, judged on every other owner's desks
        losses = tempering_losses({o.group: full for o in rest}, rest, n, model.uniform)
        best = min(losses, key=losses.__getitem__)[0]
        curve = " ".join(f"{t:g}:{v:.3f}" for t, v in at_best_share(losses).items())
        print(f"{draw:4d}  {chosen[0]:7g} {chosen[1]:5g}  {best:18g}  {curve}")


class SegmentedOnce:
    """A front end that observes each scene once however many temperatures are evaluated
    (segmenting the clouds again for each would be most of the run)."""

    def __init__(self, observer: Any) -> None:
        self._observer = observer
        self._seen: dict[str, Any] = {}

    def __call__(self, scene: Any) -> Any:
        if scene.id not in self._seen:
            self._seen[scene.id] = self._observer(scene)
        return self._seen[scene.id]

    def __getattr__(self, name: str) -> Any:
        return getattr(self._observer, name)


if __name__ == "__main__":
    main()
