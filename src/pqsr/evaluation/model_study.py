"""Qualitative against metric context, as training data shrinks and boxes get noisier
(``pqsr study``), after Thippur et al., "A comparison of qualitative and metric spatial
relation models for scene understanding" (AAAI 2015), on the same leave-one-desk-out folds.

* Training desks: in every fold (one desk held out), each model is trained on ``n`` of the
  other desks (all their scenes), the ``n`` drawn at random per fold (seeded), for every ``n``
  of ``desks`` (1, 2, 4, 8 and 14 by default; 14 is every other desk of the KTH set).
* Box noise: with every other desk for training, the boxes of both training and test scenes
  are perturbed by each standard deviation of ``noises`` (metres, as ``--noise``).

Every point is the pooled accuracy and log-loss over the held-out desks, perception alone
("before") and with context ("after"); the models are those of :mod:`pqsr.models.registry`
(``paper`` and the learned model are qualitative relations, ``metric`` the mixtures of positions).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..core.classes import PAPER_CLASSES
from ..core.scene import Scene, scene_group
from ..defaults import DEFAULT_GROUP, DEFAULT_NOISE, MAX_NOISE
from ..perception.front_ends import BoxObserver
from .runs import Fold, desk_folds, run_evaluation

DESKS = (1, 2, 4, 8)
"""The numbers of training desks tried by default, those a fold has fewer of, and then all
it has (14 on the 15 KTH desks)."""
NOISES = (0.005, 0.01, 0.02, 0.04)
FIGURES = (
    "accuracy_before",
    "accuracy_after",
    "log_loss_before",
    "log_loss_after",
    "macro_f1_after",
    "n_objects",
)


def fewer_desks(fold: Fold, n: int, seed: int, pattern: str = DEFAULT_GROUP) -> Fold:
    """The fold with its training scenes cut to those of ``n`` of its desks, drawn at random
    (``seed`` and the fold's name seed the draw; all desks when there are no more)."""
    desks = sorted({scene_group(s, pattern) for s in fold.train})
    if n >= len(desks):
        return fold
    rng = np.random.default_rng([seed, *fold.name.encode()])
    kept = set(rng.choice(desks, n, replace=False).tolist())
    train = tuple(s for s in fold.train if scene_group(s, pattern) in kept)
    return Fold(fold.name, train, fold.test, tuple(sorted(kept)), fold.test_groups)


def model_study(
    scenes: Sequence[Scene],
    models: Sequence[str] = ("paper", "learned", "metric"),
    classes: Sequence[str] = PAPER_CLASSES,
    desks: Sequence[int] | None = None,
    noises: Sequence[float] = NOISES,
    seed: int = 0,
    pattern: str = DEFAULT_GROUP,
    workers: int = 1,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Every model's figures for each number of training desks and each box noise.

    Returns
    -------
    dict
        ``desks``: for each ``n`` (as a string), each model's :data:`FIGURES`; ``noise``: the
        same for each noise; ``models``, ``classes``, ``n_desks`` (in the data), ``seed``.
    """
    if desks is not None and (not desks or any(type(n) is not int or n < 1 for n in desks)):
        raise ValueError(f"--desks: needs numbers of desks of 1 or more; got {list(desks)}")
    if not noises or any(not (np.isfinite(s) and 0 <= s <= MAX_NOISE) for s in noises):
        raise ValueError(f"--noise: needs finite noises of 0 m or more, to 1 m; got {list(noises)}")
    folds = desk_folds(scenes, pattern)
    n_desks = len(folds)
    training = n_desks - 1  # each fold leaves one desk out
    if desks is None:
        desks = [n for n in DESKS if n < training] + [training]
    if max(desks) > training:
        raise ValueError(
            f"--desks: {max(desks)} is more than the {training} training desks of a fold "
            "(leave one desk out)"
        )

    def figures(chosen: Sequence[Fold], noise: float) -> dict[str, Any]:
        observer = BoxObserver(tuple(classes), noise=noise, seed=seed, group_pattern=pattern)
        results = run_evaluation(chosen, observer, models, seed=seed, workers=workers)
        return {name: {k: results[name][0][k] for k in FIGURES} for name in models}

    by_desks = {}
    for n in desks:
        by_desks[str(n)] = figures([fewer_desks(f, n, seed, pattern) for f in folds], DEFAULT_NOISE)
        if progress is not None:
            progress(f"{n} training desks")
    by_noise = {}
    for noise in noises:
        by_noise[f"{noise:g}"] = figures(folds, noise)
        if progress is not None:
            progress(f"noise {noise:g} m")
    return {
        "models": list(models),
        "classes": list(classes),
        "n_desks": n_desks,
        "seed": seed,
        "desks": by_desks,
        "noise": by_noise,
    }
