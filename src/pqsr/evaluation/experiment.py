"""``pqsr evaluate`` as one call: scene files to folds, a front end, and every model's results.

:func:`evaluate_files` reads the scenes, builds the folds of the protocol asked for (leave one
desk out, the paper's draws, or explicit training and test files), chooses the class set on
the pooled scenes, and runs :func:`pqsr.evaluation.runs.run_evaluation`. What it returns is
everything the command line prints and :func:`pqsr.report.evaluation_report.write_evaluation`
writes.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..core.classes import choose_classes
from ..core.scene import Scene
from ..defaults import DEFAULT_GROUP, DEFAULT_NOISE
from ..errors import ParameterError
from ..io.annotations import load_scenes
from ..models.base import SceneModel
from ..models.registry import check_model_names
from ..perception.front_ends import BoxObserver, Others
from .runs import Fold, explicit_fold, fit_on_all_training, make_folds, run_evaluation
from .simulated_detectors import make_detector


@dataclass(frozen=True)
class Evaluation:
    """What one ``pqsr evaluate`` measured.

    Attributes
    ----------
    results : dict
        Per model name, ``(summary, per-fold predictions)`` as
        :func:`pqsr.evaluation.runs.run_evaluation` returns them.
    split : dict
        The protocol and its settings, as the evaluation document records them.
    folds : list of Fold
    observer : BoxObserver
        The front end every model saw.
    classes : tuple of str
    model_params : dict
        The hyper-parameters every model was made with.
    """

    results: dict[str, Any]
    split: dict[str, Any]
    folds: list[Fold]
    observer: BoxObserver
    classes: tuple[str, ...]
    model_params: dict[str, Any] = field(default_factory=dict)

    def report_models(self) -> dict[str, SceneModel]:
        """Every evaluated model fitted on all the evaluation's training scenes, for the
        report's pictures (:func:`pqsr.evaluation.runs.fit_on_all_training`)."""
        return fit_on_all_training(self.folds, self.observer, list(self.results), self.model_params)


def evaluation_folds(
    scenes: Sequence[Path] = (),
    split: str = "desk",
    train: Sequence[Path] = (),
    test: Sequence[Path] = (),
    group: str = DEFAULT_GROUP,
    repeats: int = 10,
    seed: int = 0,
    desk_disjoint: bool = True,
    class_map: Mapping[str, str] | None = None,
) -> tuple[list[Scene], list[Fold], dict[str, Any]]:
    """The pooled scenes, the folds and their description, from scene files.

    Either ``scenes`` with ``split`` (``"desk"`` or ``"paper"``), or ``train`` and ``test``.
    """
    if train or test:
        if not (train and test):
            raise ParameterError("train", "and --test go together: give both or neither")
        if scenes:
            raise ParameterError(
                "train", "takes the place of scene arguments: give one or the other"
            )
        pool = load_scenes(list(train), class_map=class_map)
        folds = [explicit_fold(pool, load_scenes(list(test), class_map=class_map), group)]
        split_info: dict[str, Any] = {
            "kind": "explicit",
            "group_pattern": group,
            "train_sources": [str(p) for p in train],
            "test_sources": [str(p) for p in test],
        }
        return pool, folds, split_info
    if not scenes:
        raise ValueError("no scenes given (arguments, or --train and --test)")
    pool = load_scenes(list(scenes), class_map=class_map)
    folds, split_info = make_folds(split, pool, group, repeats, seed, desk_disjoint)
    split_info["sources"] = [str(p) for p in scenes]
    return pool, folds, split_info


def evaluate_files(
    scenes: Sequence[Path] = (),
    *,
    models: str = "learned",
    split: str = "desk",
    train: Sequence[Path] = (),
    test: Sequence[Path] = (),
    group: str = DEFAULT_GROUP,
    repeats: int = 10,
    seed: int = 0,
    desk_disjoint: bool = True,
    classes: Sequence[str] | str = "paper",
    min_count: int | None = None,
    others: Others = "drop",
    noise: float = DEFAULT_NOISE,
    detector: str | None = None,
    calibrate: bool = False,
    model_params: Mapping[str, Any] | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    class_map: Mapping[str, str] | None = None,
    on_folds: Callable[[int, str], None] | None = None,
    progress: Callable[[Fold], None] | None = None,
) -> Evaluation:
    """Every model of ``models`` (comma-separated names) on the folds of the scene files.

    Model names and a detector specification are checked before any file is read.
    ``on_folds(n, kind)`` is told how many folds there are before the work starts;
    ``progress`` is called as each fold is done.
    """
    names = check_model_names(models)
    if detector is not None and detector != "confusion":
        make_detector(detector, [])  # a bad specification fails before any data is read
    pool, folds, split_info = evaluation_folds(
        scenes, split, train, test, group, repeats, seed, desk_disjoint, class_map
    )
    chosen = choose_classes(pool, classes, min_count)
    observer = BoxObserver(chosen, others, noise, seed, group)
    if on_folds is not None:
        on_folds(len(folds), split_info["kind"])
    results = run_evaluation(
        folds,
        observer,
        names,
        progress,
        detector,
        calibrate,
        seed,
        dict(model_params or {}),
        workers,
        scheduler,
    )
    return Evaluation(results, split_info, folds, observer, chosen, dict(model_params or {}))
