"""Evaluation of perception alone ("before") against perception re-ranked by context ("after").

Protocols (:func:`desk_folds`, :func:`paper_folds`, :func:`explicit_fold`):

* leave one desk out: each desk (group) is the test set once, the other desks train;
* the paper's protocol: 6 training and 20 evaluation scenes drawn at random, repeated with
  seeds; by default the two draws come from different desks (``desk_disjoint=True``), since a
  desk's scenes share its owner's habits and a random draw would test on the training desks;
* explicit training and test scenes.

In every fold each model is fitted on the training scenes only; nothing is tuned on the test
scenes. How a scene is perceived is the front end's business (:mod:`pqsr.perception.front_ends`):
each scene is observed once and every model and fold sees the same observation.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.parallel import map_ordered
from ..core.scene import Scene, scene_group
from ..defaults import DEFAULT_GROUP
from ..errors import ParameterError, some_of
from ..models.base import Recognition, SceneModel
from ..models.registry import DEFAULT_MODEL, make_model
from ..perception.front_ends import Observation, Observer
from .simulated_detectors import Detector, make_detector

LOG_LOSS_EPS = 1e-15


@dataclass(frozen=True)
class Fold:
    """One train/test split: its name, scenes, and the groups (desks) on each side."""

    name: str
    train: tuple[Scene, ...]
    test: tuple[Scene, ...]
    train_groups: tuple[str, ...] = ()
    test_groups: tuple[str, ...] = ()


def desk_folds(scenes: Sequence[Scene], pattern: str = DEFAULT_GROUP) -> list[Fold]:
    """Leave one desk out: a fold per group, in sorted group order."""
    groups = [scene_group(s, pattern) for s in scenes]
    names = sorted(set(groups))
    if len(names) < 2:
        raise ParameterError(
            "group",
            f"finds {len(names)} desk(s) ({some_of(names)}); leaving one out needs 2 or more",
        )
    folds = []
    for name in names:
        train = tuple(s for s, g in zip(scenes, groups, strict=True) if g != name)
        test = tuple(s for s, g in zip(scenes, groups, strict=True) if g == name)
        folds.append(Fold(name, train, test, tuple(n for n in names if n != name), (name,)))
    return folds


def paper_folds(
    scenes: Sequence[Scene],
    repeats: int = 10,
    seed: int = 0,
    n_train: int = 6,
    n_test: int = 20,
    desk_disjoint: bool = True,
    pattern: str = DEFAULT_GROUP,
) -> list[Fold]:
    """The paper's protocol: ``n_train`` training and ``n_test`` evaluation scenes at random.

    Repeat ``r`` draws with ``numpy.random.default_rng([seed, r])``. With ``desk_disjoint``,
    desks are shuffled and taken for training until they hold ``n_train`` scenes; the
    evaluation scenes are drawn from the other desks.
    """
    if repeats < 1 or n_train < 1 or n_test < 1:
        raise ParameterError(
            "repeats", f"with n_train and n_test, must be at least 1; got {repeats}"
        )
    if n_train + n_test > len(scenes):
        raise ValueError(f"need {n_train + n_test} scenes for one draw; have {len(scenes)}")
    groups = np.array([scene_group(s, pattern) for s in scenes])
    folds = []
    for repeat in range(repeats):
        rng = np.random.default_rng([seed, repeat])
        if desk_disjoint:
            order = rng.permutation(sorted(set(groups)))
            taken: list[str] = []
            pool: list[int] = []
            for desk in order:
                if len(pool) >= n_train:
                    break
                taken.append(desk)
                pool.extend(np.flatnonzero(groups == desk))
            rest = np.flatnonzero(~np.isin(groups, taken))
            if len(rest) < n_test:
                raise ValueError("not enough scenes on the other desks for a desk-disjoint draw")
            train_index = rng.choice(pool, n_train, replace=False)
            test_index = rng.choice(rest, n_test, replace=False)
        else:
            chosen = rng.choice(len(scenes), n_train + n_test, replace=False)
            train_index, test_index = chosen[:n_train], chosen[n_train:]
        train = tuple(scenes[i] for i in sorted(train_index))
        test = tuple(scenes[i] for i in sorted(test_index))
        folds.append(
            Fold(
                f"repeat {repeat}",
                train,
                test,
                tuple(sorted({groups[i] for i in train_index})),
                tuple(sorted({groups[i] for i in test_index})),
            )
        )
    return folds


def explicit_fold(
    train: Sequence[Scene], test: Sequence[Scene], pattern: str = DEFAULT_GROUP
) -> Fold:
    """A single fold from given training and test scenes."""
    if not train or not test:
        raise ValueError("explicit evaluation needs training and test scenes")

    def groups(scenes: Sequence[Scene]) -> tuple[str, ...]:
        return tuple(sorted({scene_group(s, pattern) for s in scenes}))

    return Fold("explicit", tuple(train), tuple(test), groups(train), groups(test))


def make_folds(
    split: str,
    scenes: Sequence[Scene],
    group: str = DEFAULT_GROUP,
    repeats: int = 10,
    seed: int = 0,
    desk_disjoint: bool = True,
) -> tuple[list[Fold], dict[str, Any]]:
    """The folds of ``--split desk`` or ``--split paper``, and their description.

    Returns
    -------
    folds : list of Fold
    split : dict
        ``kind`` and the protocol's settings, as the evaluation document records them.
    """
    if split == "desk":
        return desk_folds(scenes, group), {"kind": "desk", "group_pattern": group}
    if split == "paper":
        folds = paper_folds(scenes, repeats, seed, desk_disjoint=desk_disjoint, pattern=group)
        return folds, {
            "kind": "paper",
            "group_pattern": group,
            "repeats": repeats,
            "seed": seed,
            "n_train": 6,
            "n_test": 20,
            "desk_disjoint": desk_disjoint,
        }
    raise ParameterError("split", f"must be 'desk' or 'paper'; got {split!r}")


# -- metrics -------------------------------------------------------------------------------


def accuracy(y: np.ndarray, P: np.ndarray) -> float:
    """Top-1 accuracy of class distributions ``P`` (n, C) against integer labels ``y`` (n,)."""
    return float(np.mean(np.argmax(P, axis=1) == y)) if len(y) else float("nan")


def log_loss(y: np.ndarray, P: np.ndarray) -> float:
    """Mean negative log-probability of the true class (probabilities clipped at 1e-15)."""
    if not len(y):
        return float("nan")
    return float(-np.mean(np.log(np.clip(P[np.arange(len(y)), y], LOG_LOSS_EPS, 1.0))))


def recall_per_class(y: np.ndarray, P: np.ndarray, n_classes: int) -> np.ndarray:
    """Recall of each class (NaN for a class with no objects): ndarray of shape (C,)."""
    predicted = np.argmax(P, axis=1)
    out = np.full(n_classes, np.nan)
    for c in range(n_classes):
        mask = y == c
        if mask.any():
            out[c] = np.mean(predicted[mask] == c)
    return out


def macro_f1(y: np.ndarray, P: np.ndarray, n_classes: int) -> float:
    """F1 averaged over the classes that occur among the true labels."""
    predicted = np.argmax(P, axis=1)
    scores = []
    for c in range(n_classes):
        if not np.any(y == c):
            continue
        tp = np.sum((predicted == c) & (y == c))
        fp = np.sum((predicted == c) & (y != c))
        fn = np.sum((predicted != c) & (y == c))
        scores.append(2 * tp / (2 * tp + fp + fn))
    return float(np.mean(scores)) if scores else float("nan")


def mean_score_table(y: np.ndarray, S: np.ndarray, n_classes: int) -> np.ndarray:
    """The paper's Tables 2 and 3: ``T[i, j]`` = mean of ``S[:, i]`` over objects of class j.

    Rows are predicted classes, columns true classes; a class with no objects gets NaN.

    Returns
    -------
    ndarray of shape (C, C)
    """
    table = np.full((n_classes, n_classes), np.nan)
    for j in range(n_classes):
        mask = y == j
        if mask.any():
            table[:, j] = S[mask].mean(axis=0)
    return table


def column_best(table: np.ndarray) -> np.ndarray:
    """Where each column (true class) of a mean-score table has its highest value.

    Returns
    -------
    ndarray of bool, shape (C, C)
        One True per column with a finite value, at its first maximum.

    Examples
    --------
    >>> column_best(np.array([[0.2, np.nan], [0.7, np.nan]])).tolist()
    [[False, False], [True, False]]
    """
    table = np.asarray(table, dtype=float)
    best = np.zeros(table.shape, dtype=bool)
    for j in range(table.shape[1]):
        if np.isfinite(table[:, j]).any():
            best[np.nanargmax(table[:, j]), j] = True
    return best


def headline(table: np.ndarray) -> list[bool | None]:
    """For each true class (column), whether its highest mean score is on its own row."""
    return [
        None if np.all(np.isnan(table[:, j])) else bool(np.nanargmax(table[:, j]) == j)
        for j in range(table.shape[1])
    ]


def summarise(y: np.ndarray, P: np.ndarray, classes: Sequence[str]) -> dict[str, Any]:
    """Accuracy, macro-F1, log-loss and per-class recall of one set of predictions."""
    return {
        "accuracy": accuracy(y, P),
        "macro_f1": macro_f1(y, P, len(classes)),
        "log_loss": log_loss(y, P),
        "recall": dict(
            zip(classes, _nan_to_none(recall_per_class(y, P, len(classes))), strict=True)
        ),
    }


def context_changes(
    y: np.ndarray, before: np.ndarray, after: np.ndarray, classes: Sequence[str]
) -> dict[str, Any]:
    """How many answers context put right and how many right ones it overruled.

    Accuracy before and after says only the balance; a user who puts context behind a
    detector also wants to know how often it overrules a right answer.

    Parameters
    ----------
    y : ndarray of shape (n,)
        True class indices.
    before, after : ndarray of shape (n, C)
        Distributions without and with context; an answer is the most probable class.
    classes : sequence of C str

    Returns
    -------
    dict
        ``corrected`` (wrong before, right after) and ``overruled`` (right before, wrong
        after), each a count of objects; ``corrected_per_class`` and
        ``overruled_per_class``, the same counted by true class, and
        ``errors_before_per_class``, perception's errors by true class.

    Examples
    --------
    >>> y = np.array([0, 0, 1])
    >>> before = np.array([[0.9, 0.1], [0.4, 0.6], [0.2, 0.8]])
    >>> after = np.array([[0.8, 0.2], [0.7, 0.3], [0.6, 0.4]])
    >>> context_changes(y, before, after, ("a", "b"))["corrected"]
    1
    """
    right_before = np.argmax(before, axis=1) == y
    right_after = np.argmax(after, axis=1) == y
    corrected = ~right_before & right_after
    overruled = right_before & ~right_after

    def per_class(mask: np.ndarray) -> dict[str, int]:
        counts = np.bincount(y[mask], minlength=len(classes))
        return {c: int(counts[i]) for i, c in enumerate(classes)}

    return {
        "corrected": int(corrected.sum()),
        "overruled": int(overruled.sum()),
        "corrected_per_class": per_class(corrected),
        "overruled_per_class": per_class(overruled),
        "errors_before_per_class": per_class(~right_before),
    }


def _nan_to_none(values: np.ndarray) -> list[Any]:
    return [None if np.isnan(v) else float(v) for v in np.asarray(values, dtype=float).ravel()]


def table_to_json(table: np.ndarray) -> list[list[float | None]]:
    """A (C, C) table as nested lists with NaN written as null."""
    return [_nan_to_none(row) for row in table]


# -- running a fold ------------------------------------------------------------------------


@dataclass
class Predictions:
    """What one fold (or all folds pooled) predicted for its evaluation objects.

    Attributes
    ----------
    y : ndarray of shape (n,)
        True class index of each evaluated object.
    before : ndarray of shape (n, C)
        Perception's distributions.
    after : ndarray of shape (n, C)
        Re-ranked distributions.
    scores : ndarray of shape (n, C)
        Unnormalised re-ranked scores ``P * FI`` (Table 3's values).
    scene_ids, object_ids : list of str
    n_scenes : int
    unknown : ndarray of shape (2, 2), int
        Objects judged Unknown: ``[[in-set kept, in-set rejected], [out-of-set kept,
        out-of-set rejected]]`` (out of set: kept as references, of a class outside the set).
    """

    y: np.ndarray
    before: np.ndarray
    after: np.ndarray
    scores: np.ndarray
    scene_ids: list[str] = field(default_factory=list)
    object_ids: list[str] = field(default_factory=list)
    n_scenes: int = 0
    unknown: np.ndarray = field(default_factory=lambda: np.zeros((2, 2), dtype=int))

    @classmethod
    def pooled(cls, parts: Sequence[Predictions], n_classes: int) -> Predictions:
        """All parts' objects together."""

        def stack(name: str) -> np.ndarray:
            arrays = [getattr(p, name) for p in parts]
            return np.concatenate(arrays) if arrays else np.zeros((0, n_classes))

        return cls(
            np.concatenate([p.y for p in parts]).astype(int) if parts else np.zeros(0, int),
            stack("before"),
            stack("after"),
            stack("scores"),
            [s for p in parts for s in p.scene_ids],
            [o for p in parts for o in p.object_ids],
            sum(p.n_scenes for p in parts),
            sum((p.unknown for p in parts), np.zeros((2, 2), dtype=int)),
        )


def predict_fold(
    model: SceneModel,
    items: Sequence[Observation],
    n_classes: int,
    detector: Detector | None = None,
    seed: int = 0,
    jointly: bool = False,
) -> Predictions:
    """Run a fitted model on every test scene and keep the scored objects.

    With a ``detector``, its distributions replace the model's perception and the model
    re-ranks them (:meth:`pqsr.models.base.SceneModel.rerank`), each object alone as
    ``pqsr rerank`` does; with ``jointly`` too, the model labels each scene at once by its
    ``joint`` method (:meth:`pqsr.models.base.SceneModel.label_jointly`).
    """
    parts = []
    for item in items:
        if not item.scored.any():
            continue
        if detector is None:
            result = model.recognise(item)
        else:
            given = detector(item, seed)
            if jointly:
                after = model.label_jointly(item.scene, given)[1]
            else:
                after = model.rerank(item.scene, given)
            result = Recognition(given, after, after, model.unknown(item))
        keep = item.scored
        known = item.scene.labels
        outside = ~keep & np.array([label is not None for label in known], dtype=bool)
        unknown = np.array(
            [
                [np.sum(keep & ~result.unknown), np.sum(keep & result.unknown)],
                [np.sum(outside & ~result.unknown), np.sum(outside & result.unknown)],
            ],
            dtype=int,
        )
        parts.append(
            Predictions(
                item.labels[keep],
                result.before[keep],
                result.after[keep],
                result.scores[keep],
                [item.scene.id] * int(keep.sum()),
                [item.scene.ids[i] for i in np.flatnonzero(keep)],
                1,
                unknown,
            )
        )
    return Predictions.pooled(parts, n_classes)


def calibration_halves(
    name: str, train: Sequence[Observation], model_params: Mapping[str, object] | None = None
) -> list[tuple[SceneModel, list[Observation]]]:
    """The two half-models of a cross-fitted calibration: model ``name`` fitted on every
    other training desk (sorted) and on the rest, each paired with the scored observations
    of the half it was not fitted on; empty with fewer than two desks."""
    desks = sorted({o.group for o in train})
    if len(desks) < 2:
        return []
    return [
        (
            fit_model(name, [o for o in train if o.group in fit_on], model_params),
            [o for o in train if o.group not in fit_on and o.scored.any()],
        )
        for fit_on in (set(desks[0::2]), set(desks[1::2]))
    ]


def calibrate_cross_fitted(
    model: SceneModel,
    halves: Sequence[tuple[SceneModel, Sequence[Observation]]],
    detector: Detector,
    seed: int = 0,
) -> dict[str, Any] | None:
    """Calibrate ``model`` to ``detector`` on its own training desks, cross-fitted.

    A user calibrates on scenes the model was not trained on. Without such scenes, each
    training desk's context is taken from a model fitted without it (``halves``,
    :func:`calibration_halves`), so that the context calibrated is what the model says on a
    new desk, and the uncalibrated default the choice must not fall below is ``model``'s own
    (a model fitted on half the desks chooses a different weight of its own). A choice that
    changes the default's answers must hold when made without each desk and judged on it
    (``desks`` of :meth:`pqsr.models.base.SceneModel.calibrate`).

    Parameters
    ----------
    model : SceneModel
        Fitted on all of the training desks; ``calibration_`` is set in place.
    halves : sequence of (SceneModel, sequence of Observation)
        Each a model and the scored observations it was not fitted on.
    detector : Detector
    seed : int
        Seeds the detector's draws.

    Returns
    -------
    dict or None
        ``model.calibration_``; None (and ``model`` unchanged) without halves.
    """
    scenes, given, labels, context = [], [], [], []
    for half, held in halves:
        for o in held:
            P = detector(o, seed)
            scenes.append(o.scene)
            given.append(P)
            labels.append(np.where(o.scored, o.labels, -1))
            context.append(half.context_log_ratio(o.scene, P))
    if not scenes:
        return None
    desks = [o.group for _, held in halves for o in held]
    model.calibrate(scenes, given, labels, context=context, desks=desks)
    return model.calibration_


def report_predictions(predictions: Predictions, classes: Sequence[str]) -> dict[str, Any]:
    """Every figure of one fold or of the pool: metrics and the Table 2 / 3 analogues."""
    n = len(classes)
    y = predictions.y
    table2 = mean_score_table(y, predictions.before, n)
    table3 = mean_score_table(y, predictions.scores, n)
    table3_normalised = mean_score_table(y, predictions.after, n)
    before = summarise(y, predictions.before, classes)
    after = summarise(y, predictions.after, classes)
    return {
        "n_objects": len(y),
        "n_scenes": predictions.n_scenes,
        "accuracy_before": before["accuracy"],
        "accuracy_after": after["accuracy"],
        "macro_f1_before": before["macro_f1"],
        "macro_f1_after": after["macro_f1"],
        "log_loss_before": before["log_loss"],
        "log_loss_after": after["log_loss"],
        "recall_before": before["recall"],
        "recall_after": after["recall"],
        "objects_per_class": {c: int(np.sum(y == i)) for i, c in enumerate(classes)},
        "context_changes": context_changes(y, predictions.before, predictions.after, classes),
        "table2": {"mean_probability": table_to_json(table2)},
        "table3": {
            "mean_score": table_to_json(table3),
            "mean_probability": table_to_json(table3_normalised),
        },
        "headline_before": dict(zip(classes, headline(table2), strict=True)),
        "headline_after": dict(zip(classes, headline(table3), strict=True)),
        "unknown": {
            "in_set": int(predictions.unknown[0].sum()),
            "in_set_rejected": int(predictions.unknown[0, 1]),
            "out_of_set": int(predictions.unknown[1].sum()),
            "out_of_set_rejected": int(predictions.unknown[1, 1]),
        },
    }


SPREAD_KEYS = (
    "accuracy_before",
    "accuracy_after",
    "macro_f1_before",
    "macro_f1_after",
    "log_loss_before",
    "log_loss_after",
)


@dataclass(frozen=True, eq=False)
class FoldJob:
    """Everything one fold's evaluation needs, so that it can run in another process."""

    fold: Fold
    train: list[Observation]
    test: list[Observation]
    models: tuple[str, ...]
    params: dict[str, Any]
    detector: str | None
    calibrate: bool
    seed: int
    n_classes: int
    context_from: tuple[Observation, ...] = ()
    fitted: Mapping[str, SceneModel] = field(default_factory=dict)


def _no_state() -> None:
    return None


def evaluate_fold(
    _: None, job: FoldJob
) -> dict[str, tuple[Predictions, dict[str, Any], dict[str, Any]]]:
    """Fit every model on one fold's training observations and predict its test ones.

    Returns
    -------
    dict of model name to (predictions, the fold's figures, the model's description)
    """
    classes = job.train[0].classes
    simulated = None if job.detector is None else make_detector(job.detector, job.train)
    out = {}
    for name in job.models:
        if name in job.fitted:
            model = copy.copy(job.fitted[name])  # calibration below must not reach the caller's
        else:
            model = fit_model(name, job.train, job.params, job.context_from)
        described = model.describe()
        if simulated is not None and job.calibrate:
            halves = calibration_halves(name, job.train, job.params)
            described["calibration"] = calibrate_cross_fitted(model, halves, simulated, job.seed)
        predictions = predict_fold(model, job.test, job.n_classes, simulated, job.seed)
        out[name] = (predictions, report_predictions(predictions, classes), described)
    return out


def fit_model(
    name: str,
    train: Sequence[Observation],
    model_params: Mapping[str, object] | None = None,
    context_from: Sequence[Observation] = (),
) -> SceneModel:
    """Model ``name`` fitted on ``train``; or, with ``context_from``, its context fitted on
    those (many annotated desks, say) and its perception on ``train``
    (:meth:`pqsr.models.base.SceneModel.take_perception_from`)."""
    model = make_model(name, **(model_params or {}))
    if not context_from:
        return model.fit(train)
    return model.fit(context_from).take_perception_from(train)


def fit_on_all_training(
    folds: Sequence[Fold],
    observer: Observer,
    models: Sequence[str],
    model_params: Mapping[str, object] | None = None,
    context_from: Sequence[Observation] = (),
) -> dict[str, SceneModel]:
    """Each model fitted once on every training scene of the evaluation (the union of the
    folds' training sets, in order of first appearance): the models a report draws, since a
    fold's own model saw only part of the data. ``context_from`` as :func:`fit_model`.

    Returns
    -------
    dict of model name to fitted SceneModel
    """
    training = {s.id: s for fold in folds for s in fold.train}
    items = [observer(s) for s in training.values()]
    return {name: fit_model(name, items, model_params, context_from) for name in models}


def observe_once(observer: Observer) -> Callable[[Sequence[Scene]], list[Observation]]:
    """The observations of scenes, each scene observed once however many folds hold it (a box
    front end draws its noise once a scene, a cloud front end segments once)."""
    observed: dict[str, Observation] = {}

    def items(scenes: Sequence[Scene]) -> list[Observation]:
        for scene in scenes:
            if scene.id not in observed:
                observed[scene.id] = observer(scene)
        return [observed[s.id] for s in scenes]

    return items


def run_evaluation(
    folds: Sequence[Fold],
    observer: Observer,
    models: Sequence[str] = (DEFAULT_MODEL,),
    progress: Callable[[Fold], None] | None = None,
    detector: str | None = None,
    calibrate: bool = False,
    seed: int = 0,
    model_params: Mapping[str, object] | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    context_from: Sequence[Observation] = (),
    fitted: Mapping[str, SceneModel] | None = None,
) -> dict[str, tuple[dict[str, Any], Predictions]]:
    """Fit and evaluate each model on every fold; report each fold and the pool.

    The folds run one after another, or on ``workers`` processes, or on a Dask cluster
    (``scheduler``, see :func:`pqsr.core.parallel.map_ordered`); the results are the same.

    Parameters
    ----------
    folds : sequence of Fold
    observer : Observer
        The front end (:mod:`pqsr.perception.front_ends`): how a scene is perceived, and the class
        set. Each scene is observed once.
    models : sequence of str
        Names from :data:`pqsr.models.registry.MODELS`, evaluated on the same folds and
        observations.
    progress : callable, optional
        Called with each fold once every model is done with it.
    detector : str, optional
        A simulated external detector (:func:`pqsr.evaluation.simulated_detectors.make_detector`)
        whose distributions each model re-ranks instead of its own perception's.
    calibrate : bool
        With a detector: calibrate each model to it on its training desks first, cross-fitted
        (:func:`calibrate_cross_fitted`).
    seed : int
        Seeds the detector's draws.
    model_params : mapping, optional
        Hyper-parameters every model is made with (``unknown_quantile``, say).
    workers, scheduler
        Where the folds run.
    context_from : sequence of Observation
        When given, every fold's models learn their context from these (many annotated
        desks, say) and their perception from the fold's training scenes (:func:`fit_model`).
    fitted : mapping of model name to SceneModel, optional
        With a single fold: models already fitted on its training scenes (by
        :func:`fit_on_all_training`, say), evaluated as they are rather than fitted again.

    Returns
    -------
    dict of model name to (report, pooled predictions)
        ``report`` holds the pooled figures at the top level (see :func:`report_predictions`),
        ``folds`` with each fold's figures and scenes, ``spread`` with the mean and standard
        deviation of the per-fold figures, ``model`` and ``settings`` (the front end's), and
        with ``context_from``, ``context_from`` (its scenes and desks).
    """
    if not folds:
        raise ValueError("no folds to evaluate")
    if not models:
        raise ValueError("no models to evaluate")
    params = dict(model_params or {})
    for name in models:
        make_model(name, **params)  # unknown names and parameters fail before any work
    classes = observer.classes
    items = observe_once(observer)
    parts: dict[str, list[Predictions]] = {name: [] for name in models}
    fold_reports: dict[str, list[dict[str, Any]]] = {name: [] for name in models}
    description: dict[str, dict[str, Any]] = {}
    if calibrate and detector is None:
        raise ParameterError("calibrate", "needs a --detector to calibrate to")
    if calibrate and context_from:
        raise ValueError("calibration to a detector takes the context from the training scenes")
    if fitted and len(folds) != 1:
        raise ValueError("models fitted beforehand stand for a single fold's")
    # Observed here, once a scene; the folds then run anywhere (pqsr.core.parallel), in order.
    jobs = (
        FoldJob(
            fold,
            items(fold.train),
            items(fold.test),
            tuple(models),
            params,
            detector,
            calibrate,
            seed,
            len(classes),
            tuple(context_from),
            dict(fitted or {}),
        )
        for fold in folds
    )
    for fold, outcome in zip(
        folds, map_ordered(evaluate_fold, jobs, _no_state, workers, scheduler), strict=True
    ):
        for name, (predictions, figures, described) in outcome.items():
            description[name] = described
            parts[name].append(predictions)
            fold_reports[name].append(
                {
                    "name": fold.name,
                    "train_groups": list(fold.train_groups),
                    "test_groups": list(fold.test_groups),
                    "train_scenes": [s.id for s in fold.train],
                    "test_scenes": [s.id for s in fold.test],
                    **figures,
                }
            )
        if progress is not None:
            progress(fold)
    results = {}
    for name in models:
        pooled = Predictions.pooled(parts[name], len(classes))
        report = report_predictions(pooled, classes)
        report["spread"] = {
            key: {
                "mean": float(np.nanmean([f[key] for f in fold_reports[name]])),
                "std": float(np.nanstd([f[key] for f in fold_reports[name]])),
            }
            for key in SPREAD_KEYS
        }
        report["folds"] = fold_reports[name]
        report["model"] = description[name]
        report["settings"] = observer.describe()
        if detector is not None:
            report["detector"] = {"spec": detector, "calibrated": calibrate, "seed": seed}
        if context_from:
            report["context_from"] = {
                "n_scenes": len(context_from),
                "n_groups": len({o.group for o in context_from}),
            }
        results[name] = (report, pooled)
    return results
