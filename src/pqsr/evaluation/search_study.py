"""How well the search maps find objects on desks they have not seen (``pqsr evaluate-where``).

Leave one desk out: for every object of the class set but the table in a test scene, the
object is removed, and each model is asked where an object of its class is, from the objects
that remain (by their labels). The maps are scored by the search-area fraction and the
log-density of the true centre (:mod:`pqsr.search.maps`), against two baselines without context:
the uniform map over the free table and the class's position prior learned from the training
desks' tables.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..core.classes import PAPER_CLASSES
from ..core.scene import TABLE_CLASS
from ..models.registry import make_model
from ..perception.front_ends import BoxObserver, restrict
from ..search.maps import PositionPrior, SearchMap, log_density, search_area_fraction, uniform_map
from .runs import Fold

BASELINES = ("uniform", "position prior")


def search_study(
    folds: Sequence[Fold],
    models: Sequence[str] = ("learned", "paper"),
    classes: Sequence[str] = PAPER_CLASSES,
    resolution: float = 0.02,
    progress: Callable[[Fold], None] | None = None,
) -> dict[str, Any]:
    """Search-area fractions and log-densities of every model and baseline, pooled over folds.

    Returns
    -------
    dict
        ``methods``: for each model and baseline, ``median`` and ``mean`` search-area fraction,
        ``mean_log_density`` (per m², of the true centre), and the same ``per_class``;
        ``n_objects``; ``resolution``.
    """
    methods = [*models, *BASELINES]
    rows: dict[str, list[tuple[str, float, float]]] = {m: [] for m in methods}
    observer = BoxObserver(tuple(classes))
    for fold in folds:
        train = [restrict(s, classes, "drop")[0] for s in fold.train]
        fitted = {name: make_model(name).fit([observer(s) for s in fold.train]) for name in models}
        prior = PositionPrior().fit(train)
        for annotated in fold.test:
            scene, _ = restrict(annotated, classes, "drop")
            for i, obj in enumerate(scene.objects):
                if obj.label is None or obj.label == TABLE_CLASS:
                    continue
                rest = scene.replace(objects=[o for j, o in enumerate(scene.objects) if j != i])
                maps: dict[str, SearchMap] = {
                    name: model.where(rest, obj.label, resolution) for name, model in fitted.items()
                }
                maps["uniform"] = uniform_map(rest, obj.label, resolution)
                maps["position prior"] = prior.where(rest, obj.label, resolution)
                for name, found in maps.items():
                    rows[name].append(
                        (
                            obj.label,
                            search_area_fraction(found, obj.centre),
                            log_density(found, obj.centre),
                        )
                    )
        if progress is not None:
            progress(fold)
    return {
        "resolution": resolution,
        "n_objects": len(rows[methods[0]]),
        "methods": {name: _summary(rows[name]) for name in methods},
    }


def _summary(rows: Sequence[tuple[str, float, float]]) -> dict[str, Any]:
    def stats(chosen: Sequence[tuple[str, float, float]]) -> dict[str, Any]:
        fractions = np.array([r[1] for r in chosen])
        logs = np.array([r[2] for r in chosen])
        finite = logs[np.isfinite(logs)]
        return {
            "n": len(chosen),
            "median": float(np.median(fractions)),
            "mean": float(np.mean(fractions)),
            "mean_log_density": float(np.mean(finite)) if len(finite) else None,
            "missed": int(np.sum(~np.isfinite(logs))),
        }

    classes = sorted({r[0] for r in rows})
    return {**stats(rows), "per_class": {c: stats([r for r in rows if r[0] == c]) for c in classes}}
