"""Context behind a family of detectors (``pqsr study-detectors``): does it help whoever's
detector it sits behind?

On leave-one-desk-out folds, every model is fitted once per fold; then, for every simulated
detector of the family (:mod:`pqsr.evaluation.simulated_detectors`), the detector's
distributions of the held-out desk are re-ranked by the model's context
(:meth:`pqsr.models.base.SceneModel.rerank`), uncalibrated and calibrated. The fold's model is
calibrated to each detector on its own training desks, cross-fitted
(:func:`pqsr.evaluation.runs.calibrate_cross_fitted`): each desk's context from a model
fitted on the half of the desks without it. The two half-desk models are fitted once per fold
and model; the calibration is made anew for each detector.

Every figure is pooled over the held-out desks: accuracy and log-loss of the detector alone
("before") and re-ranked ("after").
"""

from __future__ import annotations

import copy
import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from ..core.parallel import map_ordered
from ..models.registry import make_model
from ..perception.front_ends import Observation, Observer
from .runs import (
    Fold,
    Predictions,
    calibrate_cross_fitted,
    calibration_halves,
    observe_once,
    predict_fold,
    summarise,
)
from .simulated_detectors import Detector, make_detector

ACCURACIES = (0.6, 0.8, 0.95)
CONFIDENCES = (0.5, 0.6, 0.8, 0.9, 0.99)
ERRORS = ("uniform", "confusion")


def detector_family(
    accuracies: Sequence[float] = ACCURACIES,
    confidences: Sequence[float] = CONFIDENCES,
    errors: Sequence[str] = ERRORS,
) -> list[str]:
    """The specs of every detector of the grid ``accuracies x confidences x errors``.

    Examples
    --------
    >>> detector_family([0.8], [0.6, 0.9], ["uniform"])
    ['a=0.8,p=0.6', 'a=0.8,p=0.9']
    """
    specs = []
    for error, a, p in itertools.product(errors, accuracies, confidences):
        spec = f"a={a:g},p={p:g}"
        specs.append(spec if error == "uniform" else f"{spec},errors={error}")
    return specs


@dataclass(frozen=True, eq=False)
class StudyJob:
    """One fold of the study, so that it can run in another process."""

    train: list[Observation]
    test: list[Observation]
    models: tuple[str, ...]
    detectors: tuple[str, ...]
    calibrate: bool
    seed: int
    n_classes: int
    params: dict[str, Any]
    jointly: bool


def _no_state() -> None:
    return None


def study_fold(_: None, job: StudyJob) -> dict[str, dict[str, dict[str, Predictions]]]:
    """Every model's predictions behind every detector on one fold.

    Returns
    -------
    dict of model name to dict of detector spec to dict of ``"uncalibrated"`` (and
    ``"calibrated"``) to Predictions
    """
    detectors: dict[str, Detector] = {s: make_detector(s, job.train) for s in job.detectors}
    out: dict[str, dict[str, dict[str, Predictions]]] = {}
    for name in job.models:
        model = make_model(name, **job.params).fit(job.train)
        halves = calibration_halves(name, job.train, job.params) if job.calibrate else []
        out[name] = {}
        for spec, detector in detectors.items():
            runs = {
                "uncalibrated": predict_fold(
                    model, job.test, job.n_classes, detector, job.seed, job.jointly
                )
            }
            calibrated = copy.copy(model)  # calibration_ is set on the copy, anew per detector
            if calibrate_cross_fitted(calibrated, halves, detector, job.seed) is not None:
                runs["calibrated"] = predict_fold(
                    calibrated, job.test, job.n_classes, detector, job.seed, job.jointly
                )
            out[name][spec] = runs
    return out


def detector_study(
    folds: Sequence[Fold],
    observer: Observer,
    models: Sequence[str],
    detectors: Sequence[str],
    calibrate: bool = True,
    seed: int = 0,
    model_params: Mapping[str, Any] | None = None,
    joint: str | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    progress: Callable[[Fold], None] | None = None,
) -> dict[str, Any]:
    """Every model behind every detector, on the folds.

    Parameters
    ----------
    folds : sequence of Fold
    observer : Observer
    models : sequence of str
        Names from :data:`pqsr.models.registry.MODELS`.
    detectors : sequence of str
        Detector specs (:func:`pqsr.evaluation.simulated_detectors.make_detector`).
    calibrate : bool
        Also calibrate each model to each detector on its training desks, cross-fitted.
    seed : int
        Seeds the detectors' draws.
    model_params : mapping, optional
    joint : str, optional
        Label each held-out scene at once by this method of
        :func:`pqsr.context.joint.label_scene_local` (every model takes it); by default each
        object is re-ranked alone, as ``pqsr rerank`` does.
    workers, scheduler
        Where the folds run (:func:`pqsr.core.parallel.map_ordered`).

    Returns
    -------
    dict
        ``results``: for each model and detector, ``accuracy_before``, ``log_loss_before``,
        ``accuracy_after``, ``log_loss_after`` and, calibrated, ``accuracy_calibrated``,
        ``log_loss_calibrated``; ``models``, ``detectors``, ``classes``, ``n_folds``,
        ``n_objects``, ``seed``.
    """
    if not folds or not models or not detectors:
        raise ValueError("the detector study needs folds, models and detectors")
    params = dict(model_params or {})
    if joint is not None:
        params["joint"] = joint
    jointly = joint is not None and joint != "none"
    for name in models:
        make_model(name, **params)
    for spec in detectors:
        if spec != "confusion":  # which needs the training scenes, and is always well formed
            make_detector(spec, [])  # a bad spec fails before any work
    classes = tuple(observer.classes)
    items = observe_once(observer)

    jobs = (
        StudyJob(
            items(f.train),
            items(f.test),
            tuple(models),
            tuple(detectors),
            calibrate,
            seed,
            len(classes),
            params,
            jointly,
        )
        for f in folds
    )
    parts: dict[str, dict[str, dict[str, list[Predictions]]]] = {}
    for fold, outcome in zip(
        folds, map_ordered(study_fold, jobs, _no_state, workers, scheduler), strict=True
    ):
        for name, by_detector in outcome.items():
            for spec, runs in by_detector.items():
                for kind, predictions in runs.items():
                    parts.setdefault(name, {}).setdefault(spec, {}).setdefault(kind, []).append(
                        predictions
                    )
        if progress is not None:
            progress(fold)
    results: dict[str, dict[str, dict[str, float]]] = {}
    n_objects = 0
    for name, by_detector in parts.items():
        results[name] = {}
        for spec, runs in by_detector.items():
            plain = Predictions.pooled(runs["uncalibrated"], len(classes))
            before = summarise(plain.y, plain.before, classes)
            after = summarise(plain.y, plain.after, classes)
            row = {
                "accuracy_before": before["accuracy"],
                "log_loss_before": before["log_loss"],
                "accuracy_after": after["accuracy"],
                "log_loss_after": after["log_loss"],
            }
            if "calibrated" in runs:
                pooled = Predictions.pooled(runs["calibrated"], len(classes))
                calibrated = summarise(pooled.y, pooled.after, classes)
                row["accuracy_calibrated"] = calibrated["accuracy"]
                row["log_loss_calibrated"] = calibrated["log_loss"]
            results[name][spec] = row
            n_objects = len(plain.y)
    return {
        "results": results,
        "models": list(models),
        "detectors": list(detectors),
        "classes": list(classes),
        "n_folds": len(folds),
        "n_objects": n_objects,
        "seed": seed,
        "calibrated": calibrate,
        "joint": joint if jointly else "none",
    }
