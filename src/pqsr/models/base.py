"""What every complete model shares: the estimator contract, Unknown, calibration, its file.

A complete model (:mod:`pqsr.models.registry`) perceives each object of a scene and re-ranks with
context. Besides its own perception and context, every model here offers:

Re-ranking any detector's distributions (:meth:`SceneModel.rerank`)
    The context enters as a term that *multiplies* the given distribution,
    ``P_after ∝ P^tau * exp(beta * L)``, where ``L`` (:meth:`SceneModel.context_log_ratio`,
    shape (k, C)) is what the scene's layout says for each class, whatever produced ``P``: for
    the paper's model the log field intensity, for the learned model the log-likelihood ratio
    ``log Q(k | context) - log prior(k)`` of a context model that never sees the object's own
    distribution. For a calibrated detector this is Bayes' rule with context as independent
    evidence. ``tau = 1`` and ``beta`` = the model's own weight unless the model was
    calibrated.
    Context re-ranks the detector's hypotheses and makes no new ones: a class the detector
    gives under 1 % never ends above its most likely class
    (:func:`pqsr.context.robust.keep_ruled_out_below`).
Calibration to a detector (:meth:`SceneModel.calibrate`)
    On held-out scenes with a detector's outputs and the true classes, ``(tau, beta)`` are
    chosen from a grid (:func:`pqsr.context.calibration.choose_weights`): the smallest
    log-loss among the pairs that answer as the uncalibrated default does, and those that
    answer otherwise (the detector alone among them) and beat it clearly. On the calibration
    data calibrated re-ranking never gets fewer objects right than the default. A detector
    whose confidences are not probabilities (always right at 0.6, say) is made surer, as
    sure as the number of objects it was right on warrants.
Perception from other data (:meth:`SceneModel.take_perception_from`)
    Context learned from many annotated desks, perception from the segments of few clouds;
    the model then re-ranks its own perception as any detector's, calibrated to it, after
    tempering it (a temperature and a uniform share, chosen on those clouds' desks, each
    perceived by a perception fitted without it): fitted on few examples, perception is
    far surer of itself than it is right.
Unknown (:meth:`SceneModel.unknown`)
    An object whose features are unlikely under every class (its largest class-conditional
    log-density, :meth:`pqsr.perception.classifier.FeatureClassifier.log_likelihood`, below a
    threshold) is Unknown. The threshold is the ``unknown_quantile`` (default 1 %) of the same score
    over the training objects, each scored by a perception fitted without its desk, so that about
    that share of known objects on a new desk is rejected.
A file (:meth:`SceneModel.to_dict`, :func:`pqsr.models.registry.load_model`)
    JSON: format name and version, pqsr version, the model's name and parameters, classes,
    features, front end, a summary of the training data, and every fitted array; all checked
    on load.
"""

from __future__ import annotations

from abc import ABCMeta, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, cast

import numpy as np
from sklearn.base import BaseEstimator

from .._version import __version__
from ..context.calibration import BETA_GRID, TAU_GRID, choose_weights
from ..context.joint import JOINT_METHODS
from ..context.robust import keep_ruled_out_below
from ..core.params import (
    Constraint,
    Grid,
    InstanceOf,
    Interval,
    Options,
    is_number,
    validate_params,
)
from ..core.scene import Scene
from ..errors import NotFittedError, ParameterError, some_of
from ..perception.classifier import FeatureClassifier
from ..perception.front_ends import Observation
from ..relations.fields import FieldGrid
from ..relations.qualitative import Boxes, RelationParams, weighted_relations
from ..search.maps import SearchMap, TableGrid, search_map, table_grid
from .fitting import class_set, normalised_log, perceive_with, softmax, training_set

FORMAT_NAME = "pqsr-model"
FORMAT_VERSION = 2
INNER_FOLDS = 15
"""Most perceptions fitted without part of the training desks
(:meth:`SceneModel._inner_perceptions`): one a desk up to this many desks, as in a
leave-one-desk-out fold of the 15 KTH desks."""
UNIFORM_GRID = (0.01, 0.02, 0.05, 0.1, 0.2, 0.3)
"""Shares of a uniform distribution :meth:`SceneModel.take_perception_from` chooses among."""
TEMPERATURE_GRID = (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0)
"""Temperatures of perception's log-probabilities :meth:`SceneModel.take_perception_from`
chooses among, with the uniform share."""
TEMPERATURE_PRIOR_SD = 1.0
"""Standard deviation of the prior on the natural log of that temperature (mean 0: a
perception is as sure as it should be until the data say otherwise; 1: seldom wrong about it
by more than a factor of e squared). See :func:`_tempering_for`."""
SEARCH_BLOCK = 4096
"""Cells scored at once by :meth:`SceneModel.where`."""
UNKNOWN = "Unknown"
"""The label of an object unlike every known class."""


@dataclass(frozen=True)
class FieldView:
    """One of a model's fields as a report draws it (:meth:`SceneModel.report_fields`).

    Attributes
    ----------
    reference, target, relation
        The arguments of :meth:`SceneModel.field_grid`.
    title : str
        The picture's title.
    value : str
        What the colour means.
    diverging : bool
        Whether values run from against (negative) to for (positive) rather than from 0 up.
    half_width : float
        How far around the reference the field is drawn, in metres.
    """

    reference: str
    target: str | None
    relation: str | None
    title: str
    value: str
    diverging: bool
    half_width: float

    @property
    def name(self) -> str:
        """A file-name stem: the parts that are set, joined by underscores."""
        parts = (self.relation, self.reference, self.target)
        return "_".join(p for p in parts if p)


@dataclass(frozen=True)
class Recognition:
    """A model's output for one scene: arrays over all its objects.

    Attributes
    ----------
    before : ndarray of shape (k, C)
        Perception's distributions.
    after : ndarray of shape (k, C)
        Re-ranked distributions (rows sum to 1).
    scores : ndarray of shape (k, C)
        Unnormalised re-ranked scores, as Table 3 averages them (``P * FI`` for the paper's
        model, the re-ranked probability for the learned one).
    unknown : ndarray of bool, shape (k,)
        Objects unlike every known class (all False when the model has no threshold).
    """

    before: np.ndarray
    after: np.ndarray
    scores: np.ndarray
    unknown: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))


class SceneModel(BaseEstimator, metaclass=ABCMeta):  # type: ignore[misc]  # sklearn is untyped
    """Base of the complete models: see the module docstring.

    An abstract base: a subclass sets ``name`` and its ``_parameter_constraints``, and
    implements the abstract hooks (``fit``, ``describe``, ``perceive``, ``recognise``,
    ``context_log_ratio``, ``_context_weight``, ``field_grid``, ``_fitted_to_dict`` and
    ``_fitted_from_dict``); everything else (re-ranking any detector, calibration, joint
    labelling, Unknown, object search, the model file) is built here on those hooks.

    The estimator contract is scikit-learn's (parameters stored by ``__init__`` and nothing
    else done there, so ``clone``, ``get_params`` and ``set_params`` work), but ``fit`` takes
    a sequence of observations (a scene each, with its objects' features) rather than
    ``(X, y)``: the context of an object is the other objects of its scene, so rows are not
    independent samples and scikit-learn's data checks do not apply.
    """

    name: ClassVar[str] = ""
    unknown_quantile: float
    joint: str  # how a scene is labelled (:mod:`pqsr.context.joint`); every model takes it

    # -- fitting ---------------------------------------------------------------------------

    def _check_fitted(self) -> None:
        if not hasattr(self, "perception_"):
            raise NotFittedError(
                f"this {type(self).__name__} is not fitted; call fit() with observations first"
            )

    _parameter_constraints: ClassVar[dict[str, list[Constraint]]] = {
        "unknown_quantile": [Interval(0, 1, closed="left")],
        "joint": [Options(JOINT_METHODS)],
        "relation_params": [InstanceOf(RelationParams, optional=True)],
    }
    """What each hyper-parameter accepts; a subclass adds its own (the classes' tables are
    merged along the method resolution order)."""

    @classmethod
    def parameter_constraints(cls) -> dict[str, list[Constraint]]:
        """Every hyper-parameter's constraints, the model's own and its bases'."""
        merged: dict[str, list[Constraint]] = {}
        for klass in reversed(cls.__mro__):
            merged.update(vars(klass).get("_parameter_constraints", {}))
        return merged

    def _check_params(self) -> None:
        """Refuse hyper-parameters the model cannot use, naming the one (a ValueError). Run by
        ``fit`` and when a model file is read."""
        validate_params(self.get_params(deep=False), self.parameter_constraints())

    def _fit_common(self, items: Sequence[Observation]) -> tuple[str, ...]:
        self._check_params()
        classes = class_set(items)
        names = items[0].feature_names
        if any(o.feature_names != names for o in items):
            raise ValueError("the training observations have different features")
        _, y = training_set(items)
        counts = np.bincount(y, minlength=len(classes))
        self.classes_ = classes
        self.features_ = tuple(names)
        self.training_: dict[str, Any] = {
            "n_scenes": len(items),
            "n_objects": len(y),
            "objects_per_class": {c: int(n) for c, n in zip(classes, counts, strict=True)},
            "groups": sorted({o.group for o in items}),
        }
        self.calibration_: dict[str, Any] | None = None
        return classes

    def _inner_perceptions(
        self, items: Sequence[Observation], make: Callable[[Sequence[Observation]], Any]
    ) -> dict[str, Any]:
        """For each group (desk), a perception fitted without it (none with one group).

        Up to :data:`INNER_FOLDS` desks, one perception a desk; beyond, the desks (sorted) are
        dealt into that many sets and each set's perception is fitted without the whole set,
        so that hundreds of annotated desks cost as much as :data:`INNER_FOLDS` do.
        """
        groups = sorted({o.group for o in items})
        if len(groups) < 2:
            return {}
        sets = (
            [groups[i::INNER_FOLDS] for i in range(INNER_FOLDS)]
            if len(groups) > INNER_FOLDS
            else [[g] for g in groups]
        )
        out = {}
        for held_out in sets:
            inner = [o for o in items if o.group not in held_out]
            if any(o.scored.any() for o in inner):
                perception = make(inner)
                out.update(dict.fromkeys(held_out, perception))
        return out

    def _fit_unknown(
        self, items: Sequence[Observation], perception: FeatureClassifier, inner: Mapping[str, Any]
    ) -> None:
        """The Unknown threshold: a quantile of out-of-desk scores of the training objects."""
        scores = []
        for item in items:
            if not item.scored.any():
                continue
            judge = inner.get(item.group, perception)
            scores.append(judge.log_likelihood(item.features[item.scored]).max(axis=1))
        values = np.concatenate(scores)
        self.unknown_threshold_ = (
            float(np.quantile(values, self.unknown_quantile, method="lower"))
            if self.unknown_quantile > 0
            else -np.inf
        )

    # -- perception from other data ------------------------------------------------------

    def _new_perception(self, items: Sequence[Observation]) -> FeatureClassifier:
        """A perception of this model's kind fitted on ``items``: what :meth:`fit` fits."""
        raise NotImplementedError(f"the {self.name} model cannot take its perception elsewhere")

    def _default_uniform(self) -> float:
        """The share of a uniform distribution the model mixes into perception (none)."""
        return 0.0

    def _uniform_share(self) -> float:
        """The share of a uniform distribution mixed into perception: the model's own, or the
        one :meth:`take_perception_from` chose for a perception fitted apart."""
        fitted = getattr(self, "training_", {}).get("perception_from", {}).get("uniform")
        return self._default_uniform() if fitted is None else float(fitted)

    def _perception_temperature(self) -> float:
        """What perception's log-probabilities are divided by: 1, or the temperature
        :meth:`take_perception_from` chose for a perception fitted apart."""
        fitted = getattr(self, "training_", {}).get("perception_from", {}).get("temperature")
        return 1.0 if fitted is None else float(fitted)

    def _perceive_own(self, item: Observation) -> np.ndarray:
        """``item``'s distributions (k, C) by the model's perception, tempered and mixed with
        a uniform distribution as fitted."""
        self.check_features(item)
        return perceive_with(
            self.perception_,
            item.features,
            len(self.classes_),
            self._uniform_share(),
            self._perception_temperature(),
        )

    def perception_is_separate(self) -> bool:
        """Whether perception was fitted on other data than the context
        (:meth:`take_perception_from`); the model then re-ranks its own perception as any
        detector's (:meth:`rerank`)."""
        return "perception_from" in getattr(self, "training_", {})

    def take_perception_from(
        self,
        items: Sequence[Observation],
        temperatures: Sequence[float] = TEMPERATURE_GRID,
        prior_sd: float = TEMPERATURE_PRIOR_SD,
    ) -> SceneModel:
        """Perception and the Unknown threshold fitted anew on ``items``; the context kept.

        Real data comes as many desks annotated with boxes and few recorded as clouds: the
        context learns from the many (:meth:`fit` on their box observations), perception from
        the segments of the few. What the model's context learned of its *own* perception (the
        learned model's stacked context) does not hold for the new one, so from now on every
        object is re-ranked as any detector's distribution is (:meth:`rerank`), calibrated to
        the new perception on ``items`` (:meth:`calibrate`), each desk of ``items`` perceived
        by a perception fitted without it. The context was not fitted on ``items``: what it
        says there is what it says on a new desk.

        A perception fitted on few clouds is sure of itself where it has no ground to be (an
        owner's mug unlike the three it saw): a few examples of a class give class
        log-likelihoods far apart, so that the class it takes gets all but everything and the
        second most likely no more than the least, and a class it gives under 1 % is one
        context may not raise (:func:`pqsr.context.robust.keep_ruled_out_below`).
        So how sure it is, is chosen on those desks too: its log-probabilities are divided by
        a temperature (temperature scaling, as in Guo et al., "On Calibration of Modern
        Neural Networks", ICML 2017), which keeps its answers and the order of the others,
        and a share of a uniform distribution is mixed in; the pair of
        :data:`TEMPERATURE_GRID` and :data:`UNIFORM_GRID` most probable given the out-of-desk
        log-loss, under a prior that keeps the temperature near 1 where so few desks cannot
        tell (:func:`_tempering_for`), the share never below the model's own.

        Parameters
        ----------
        items : sequence of Observation
            Of the model's classes; every one with the same features (a cloud front end's, say).
        temperatures : sequence of float, default :data:`TEMPERATURE_GRID`
            The temperatures to choose among; one value fixes it (to see what the choice
            does: ``benchmarks/bench_demo_temperature.py``).
        prior_sd : float, default :data:`TEMPERATURE_PRIOR_SD`
            Standard deviation of the prior on the temperature's log (:func:`_tempering_for`).

        Returns
        -------
        self

        Raises
        ------
        ValueError
            Other classes than the model's, features that differ, no scored object, or a
            temperature or prior width that is not a positive finite number.
        """
        self._check_fitted()
        if not temperatures or not all(
            is_number(t) and 0 < float(t) < np.inf for t in temperatures
        ):
            raise ValueError(f"temperatures must be positive numbers; got {list(temperatures)}")
        if not (is_number(prior_sd) and 0 < float(prior_sd) < np.inf):
            raise ValueError(f"prior_sd must be a positive number; got {prior_sd!r}")
        if not items or any(tuple(o.classes) != self.classes_ for o in items):
            raise ValueError(
                "perception must be fitted on observations of the model's classes "
                f"({some_of(self.classes_, 20)})"
            )
        names = tuple(items[0].feature_names)
        if any(tuple(o.feature_names) != names for o in items):
            raise ValueError("the observations for perception have different features")
        _, y = training_set(items)
        if not len(y):
            raise ValueError("no labelled objects to fit perception on")
        perception = self._new_perception(items)
        inner = self._inner_perceptions(items, self._new_perception)
        context_features = list(self.features_)  # what the context itself was fitted on
        self.perception_, self.features_ = perception, names
        self._fit_unknown(items, perception, inner)
        counts = np.bincount(y, minlength=len(self.classes_))
        self.training_ = {
            **self.training_,
            "perception_from": {
                "n_scenes": len(items),
                "n_objects": len(y),
                "objects_per_class": {
                    c: int(n) for c, n in zip(self.classes_, counts, strict=True)
                },
                "groups": sorted({o.group for o in items}),
                "context_features": context_features,
            },
        }
        self.calibration_ = None
        held = [o for o in items if o.scored.any() and o.group in inner]
        n = len(self.classes_)
        temperature, uniform = _tempering_for(
            inner, held, n, self._default_uniform(), temperatures, prior_sd
        )
        self.training_["perception_from"].update(temperature=temperature, uniform=uniform)
        if held:
            self.calibrate(
                [o.scene for o in held],
                [perceive_with(inner[o.group], o.features, n, uniform, temperature) for o in held],
                [np.where(o.scored, o.labels, -1) for o in held],
            )
        return self

    # -- using -----------------------------------------------------------------------------

    @abstractmethod
    def fit(self, items: Sequence[Observation]) -> SceneModel:
        """Fit perception, context and the Unknown threshold on observations; returns self.

        Implementations call :meth:`_fit_common` first and :meth:`_fit_unknown` last.
        """

    @abstractmethod
    def describe(self) -> dict[str, Any]:
        """What the fitted model is, for people: ``name``, ``perception``, ``context``."""

    @abstractmethod
    def perceive(self, item: Observation) -> np.ndarray:
        """Perception's distribution of every object: ndarray of shape (k, C)."""

    @abstractmethod
    def recognise(self, item: Observation, perceived: np.ndarray | None = None) -> Recognition:
        """Perception, re-ranked distribution and Table 3's score for every object.

        ``perceived`` (k, C) replaces the model's own perception where the caller knows
        better (a segmented table is a table); it is re-ranked as the model re-ranks its own.
        """

    @abstractmethod
    def context_log_ratio(self, scene: Scene, probabilities: np.ndarray) -> np.ndarray:
        """What the scene's layout says for each class of each object: shape (k, C).

        ``probabilities`` (k, C) weigh the neighbours (as references); an object's own row
        does not enter its own term.
        """

    @abstractmethod
    def _context_weight(self) -> float:
        """The weight ``beta`` of :meth:`context_log_ratio` in :meth:`rerank` uncalibrated."""

    @abstractmethod
    def field_grid(
        self,
        reference: str,
        target: str | None = None,
        relation: str | None = None,
        half_width: float = 1.0,
        resolution: int = 161,
    ) -> FieldGrid:
        """What the model learned of where ``target`` stands around a ``reference`` (of its
        typical size, at the origin), on a ``resolution`` x ``resolution`` top-down grid of
        half-width ``half_width`` metres; through one ``relation`` where the model has
        qualitative relations, or all of them (None). Each model's own reading: see its
        class."""

    def report_fields(self) -> list[FieldView]:
        """The fields a report draws of this model, with their captions: none unless a model
        says which of its fields are worth a look. Only classes the model was trained on
        objects of are drawn (:meth:`_trained_on`)."""
        return []

    def report_text(self) -> str:
        """What a report says of :meth:`report_fields` beside the pictures (plain text; none
        by default)."""
        return ""

    context_table_title: ClassVar[str] = "With context: mean probability (Table 3)"
    """The title of the mean-score table after context (the paper's Table 3)."""

    def _trained_on(self, *names: str | None) -> bool:
        """Whether the training set held objects of every named class (None is any class)."""
        counts = self.training_.get("objects_per_class", {})
        return all(name is None or counts.get(name, 0) > 0 for name in names)

    context_name: ClassVar[str] = "context_log_ratio"
    """What :meth:`context` gives, as ``pqsr rerank``'s document names it."""
    source_name: ClassVar[str] = "model"
    """What this is, as ``pqsr rerank``'s document names its file."""

    def context(self, scene: Scene, probabilities: np.ndarray) -> np.ndarray:
        """The context term of :meth:`rerank`: :meth:`context_log_ratio`, (k, C)."""
        return self.context_log_ratio(scene, probabilities)

    def unknown_score(self, features: np.ndarray) -> np.ndarray:
        """The largest class-conditional log-density of each row of ``features``: (n,)."""
        self._check_fitted()
        if not len(features):
            return np.zeros(0)
        return cast("np.ndarray", self.perception_.log_likelihood(features).max(axis=1))

    def unknown(self, item: Observation) -> np.ndarray:
        """Which objects are unlike every known class: ndarray of bool, shape (k,)."""
        return self.unknown_score(item.features) < self.unknown_threshold_

    def check_features(self, item: Observation) -> None:
        """The observation must measure the features the model was fitted on."""
        self._check_fitted()
        if tuple(item.feature_names) != self.features_:
            raise ValueError(
                f"the model takes the features {', '.join(self.features_)}; the observation "
                f"has {', '.join(item.feature_names)}"
            )

    def rerank(self, scene: Scene, probabilities: np.ndarray) -> np.ndarray:
        """Re-rank any detector's distributions with the scene's context (see the module).

        ``softmax(tau log P + beta L)``, the context term capped so that no class the
        detector gives under :data:`RULED_OUT` ends above its most likely class
        (:func:`pqsr.context.robust.keep_ruled_out_below`).

        Parameters
        ----------
        scene : Scene
        probabilities : array_like of shape (k, C)
            Columns in ``classes_`` order; rows are normalised.

        Returns
        -------
        ndarray of shape (k, C)
            Rows sum to 1.
        """
        from ..relations.fields import check_probabilities

        self._check_fitted()
        P = check_probabilities(probabilities, len(scene), len(self.classes_))
        tau, beta = self.rerank_weights()
        unary = tau * normalised_log(P)
        context = beta * self.context_log_ratio(scene, P)
        P = P / P.sum(axis=1, keepdims=True)
        return softmax(unary + keep_ruled_out_below(unary, context, P))

    def label_jointly(
        self, scene: Scene, probabilities: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The scene labelled at once by ``joint`` (:func:`pqsr.context.joint.label_scene_local`):
        each object's score is ``tau log P + beta * context``, its context that of the
        others' *labels* (:meth:`context_log_ratio` of one-hot rows), so labels that agree
        with each other are sought together rather than each object alone.

        Returns
        -------
        labels : ndarray of int, shape (k,)
        after : ndarray of shape (k, C)
            Each object's distribution given the others' labels (rows sum to 1).
        """
        from ..context.joint import label_scene_local
        from ..relations.fields import check_probabilities

        self._check_fitted()
        n = len(self.classes_)
        P = check_probabilities(probabilities, len(scene), n)
        tau, beta = self.rerank_weights()
        unary = tau * normalised_log(P)

        def local(labels: np.ndarray) -> np.ndarray:
            return np.asarray(beta * self.context_log_ratio(scene, np.eye(n)[labels]))

        labels, _ = label_scene_local(unary, local, self.joint, int(getattr(self, "seed", 0)))
        return labels, softmax(unary + local(labels))

    def rerank_weights(self) -> tuple[float, float]:
        """``(tau, beta)`` of :meth:`rerank`: the calibrated ones, or ``(1, own weight)``."""
        self._check_fitted()
        if self.calibration_ is not None:
            return float(self.calibration_["tau"]), float(self.calibration_["beta"])
        return 1.0, self._context_weight()

    def calibrate(
        self,
        scenes: Sequence[Scene],
        probabilities: Sequence[np.ndarray],
        labels: Sequence[np.ndarray],
        tau_grid: Sequence[float] = TAU_GRID,
        beta_grid: Sequence[float] = BETA_GRID,
        context: Sequence[np.ndarray] | None = None,
        desks: Sequence[str] | None = None,
    ) -> SceneModel:
        """Fit ``(tau, beta)`` of :meth:`rerank` to a detector, on scenes held out from training
        (:func:`pqsr.context.calibration.choose_weights`).

        Parameters
        ----------
        scenes : sequence of Scene
        probabilities : sequence of ndarray of shape (k_i, C)
            The detector's distributions for each scene's objects.
        labels : sequence of ndarray of int, shape (k_i,)
            True class index of each object, -1 for objects not to score.
        tau_grid, beta_grid : sequence of float
        context : sequence of ndarray of shape (k_i, C), optional
            Each scene's context log-ratio, when it is to come from elsewhere than this
            model (from models fitted without the scene, when the scenes are this model's
            training scenes: :func:`pqsr.evaluation.runs.calibrate_cross_fitted`); by default
            :meth:`context_log_ratio`.
        desks : sequence of str, optional
            Each scene's desk: a choice that changes the default's answers must then also
            hold when it is made without each desk in turn and judged on that desk
            (``groups`` of :func:`pqsr.context.calibration.choose_weights`).

        Returns
        -------
        self
            With ``calibration_`` = ``{"tau", "beta", "log_loss", "log_loss_detector",
            "log_loss_uncalibrated", "n_objects"}``.
        """
        from ..relations.fields import check_probabilities

        self._check_fitted()
        n = len(scenes)
        if not (n == len(probabilities) == len(labels)) or not scenes:
            raise ValueError("calibration needs as many scenes, probability sets and label sets")
        if context is not None and len(context) != n:
            raise ValueError("calibration needs one context log-ratio per scene")
        if desks is not None and len(desks) != n:
            raise ValueError("calibration needs one desk per scene")
        logs, ratios, truths, groups = [], [], [], []
        for i, (scene, P, y) in enumerate(zip(scenes, probabilities, labels, strict=True)):
            P = check_probabilities(P, len(scene), len(self.classes_))
            y = np.asarray(y, dtype=int)
            keep = y >= 0
            if not keep.any():
                continue
            ratio = self.context_log_ratio(scene, P) if context is None else context[i]
            if np.shape(ratio) != P.shape:
                raise ValueError(f"scene {scene.id!r}: its context log-ratio is not {P.shape}")
            logs.append(normalised_log(P)[keep])
            ratios.append(np.asarray(ratio, dtype=float)[keep])
            truths.append(y[keep])
            if desks is not None:
                groups.extend([str(desks[i])] * int(keep.sum()))
        if not truths:
            raise ValueError("no labelled objects to calibrate on")
        self.calibration_ = choose_weights(
            np.concatenate(logs),
            np.concatenate(ratios),
            np.concatenate(truths),
            self._context_weight(),
            tau_grid,
            beta_grid,
            groups=None if desks is None else np.unique(groups, return_inverse=True)[1],
        )
        return self

    # -- where to look ---------------------------------------------------------------------

    def where(
        self,
        scene: Scene,
        class_name: str,
        resolution: float = 0.02,
        probabilities: np.ndarray | None = None,
    ) -> SearchMap:
        """Where an object of ``class_name`` is likely to be on the scene's table.

        A hypothetical object of the class, of its typical size and height, is placed at
        every cell of a grid over the table top (:func:`pqsr.search.maps.table_grid`) and scored
        against the objects present (:meth:`_cell_scores`); cells other objects stand on get
        nothing.

        Parameters
        ----------
        scene : Scene
            The objects present, in the table frame.
        class_name : str
        resolution : float, default 0.02
            Cell size, metres.
        probabilities : ndarray of shape (k, C), optional
            The objects' perceived distributions; by default their labels (objects without a
            known label count as every class alike).

        Returns
        -------
        SearchMap
        """
        self._check_fitted()
        if class_name not in self.classes_:
            raise ParameterError(
                "class_name", f"unknown class {class_name!r}; known: {some_of(self.classes_, 20)}"
            )
        grid = table_grid(scene, resolution)
        P = self._references(scene, probabilities)
        return search_map(
            class_name, grid, self._map_scores(scene, class_name, grid, P), resolution
        )

    def _map_scores(
        self, scene: Scene, class_name: str, grid: TableGrid, P: np.ndarray
    ) -> np.ndarray:
        """Scores of the free cells (n_free,): a hypothetical object of the class, of its
        typical size and height, at each cell, scored by :meth:`_cell_scores`."""
        extents, elevation = self.knowledge_.typical_box(class_name)
        points = grid.points
        n = len(points)
        centres = np.column_stack([points, np.full(n, grid.top + elevation)])
        boxes = Boxes(centres, np.broadcast_to(np.eye(3), (n, 3, 3)), np.tile(extents, (n, 1)))
        scores = np.zeros(n)
        k = self.classes_.index(class_name)
        for start in range(0, n, SEARCH_BLOCK):  # bounded memory on large grids and scenes
            part = Boxes(*(a[start : start + SEARCH_BLOCK] for a in boxes))
            scores[start : start + SEARCH_BLOCK] = self._cell_scores(scene, k, part, P)
        return scores

    def _references(self, scene: Scene, probabilities: np.ndarray | None) -> np.ndarray:
        """How each object of the scene counts as a reference: shape (k, C)."""
        n = len(self.classes_)
        if probabilities is not None:
            from ..relations.fields import check_probabilities

            return check_probabilities(probabilities, len(scene), n)
        P = np.full((len(scene), n), 1.0 / n)
        for i, obj in enumerate(scene.objects):
            if obj.label in self.classes_:
                P[i] = np.eye(n)[self.classes_.index(obj.label)]
        return P

    def _cell_scores(self, scene: Scene, k: int, cells: Boxes, P: np.ndarray) -> np.ndarray:
        """Non-negative score of class ``k`` at each cell: the paper's field intensity of a
        hypothetical object there (Def. 9), from :attr:`knowledge_`."""
        knowledge = self.knowledge_
        if not len(scene):
            return np.ones(len(cells.centres))
        weighted = weighted_relations(
            cells,
            scene.viewpoint.rotation,
            P,
            knowledge.relation_params_,
            knowledge.relation_names_,
            references=Boxes.of(scene),
        )  # (R, n, C): each relation's class mass around each cell
        return cast(
            "np.ndarray", np.einsum("rnj,rj->n", weighted, knowledge.f_[:, k, :]) / len(weighted)
        )

    def predict_proba(self, item: Observation) -> np.ndarray:
        """The re-ranked distribution of every object: ndarray of shape (k, C), rows sum to 1."""
        return self.recognise(item).after

    def predict(self, item: Observation) -> np.ndarray:
        """The re-ranked label of every object: ndarray of str, shape (k,)."""
        after = self.predict_proba(item)
        return cast("np.ndarray", np.array(self.classes_, dtype=object)[np.argmax(after, axis=1)])

    # -- files -----------------------------------------------------------------------------

    def to_dict(self, **provenance: Any) -> dict[str, Any]:
        """The fitted model as a JSON-ready mapping (the model file, :data:`FORMAT_VERSION`).

        ``provenance`` (for example ``front_end`` and ``sources``) is stored as given.
        """
        self._check_fitted()
        provenance = {**getattr(self, "provenance_", {}), **provenance}
        return {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "pqsr_version": __version__,
            "model": self.name,
            "params": self._params_to_dict(),
            "classes": list(self.classes_),
            "features": list(self.features_),
            "training": self.training_,
            **provenance,
            "unknown_threshold": self.unknown_threshold_,
            "calibration": self.calibration_,
            "perception": self.perception_.to_dict(self.features_),
            **self._fitted_to_dict(),
        }

    def _params_to_dict(self) -> dict[str, Any]:
        """The hyper-parameters as a model file holds them (JSON-ready)."""
        return {
            k: (v.to_dict() if hasattr(v, "to_dict") else list(v) if isinstance(v, tuple) else v)
            for k, v in self.get_params(deep=False).items()
        }

    @classmethod
    def _params_from_dict(cls, params: dict[str, Any]) -> dict[str, Any]:
        """The ``__init__`` arguments from :meth:`_params_to_dict`'s output."""
        params = dict(params)
        if isinstance(params.get("relation_params"), dict):
            params["relation_params"] = RelationParams.from_dict(params["relation_params"])
        for key, accepted in cls.parameter_constraints().items():
            if any(isinstance(c, Grid) for c in accepted) and isinstance(params.get(key), list):
                params[key] = tuple(params[key])  # grids are kept as tuples
        return params

    @abstractmethod
    def _fitted_to_dict(self) -> dict[str, Any]:
        """The fitted arrays particular to the model, JSON-ready (:meth:`to_dict` adds the
        rest)."""

    @abstractmethod
    def _fitted_from_dict(self, data: dict[str, Any], path: Path) -> None:
        """Set the fitted arrays particular to the model from :meth:`_fitted_to_dict`'s
        output, checking each (errors name ``path``)."""

    @classmethod
    def from_dict(cls, data: dict[str, Any], path: str | Path = "<model>") -> SceneModel:
        """Rebuild a model of this class from :meth:`to_dict` output (checked by
        :func:`pqsr.models.registry.load_model`, which also checks the format)."""
        path = Path(path)
        if not isinstance(data["params"], dict):
            raise ValueError("'params' must be a mapping")
        model = cls(**cls._params_from_dict(data["params"]))
        model._check_params()
        classes = data["classes"]
        features = data["features"]
        if not (isinstance(classes, list) and classes and all(isinstance(c, str) for c in classes)):
            raise ValueError("'classes' must be a non-empty list of names")
        if not (isinstance(features, list) and all(isinstance(f, str) for f in features)):
            raise ValueError("'features' must be a list of names")
        model.classes_ = tuple(classes)
        model.features_ = tuple(features)
        model.training_ = dict(data["training"])
        _check_perception_from(model.training_.get("perception_from"))
        perception, names = FeatureClassifier.from_dict(data["perception"], path)
        if tuple(names) != model.features_:
            raise ValueError("the perception's features are not the model's")
        if any(not 0 <= int(c) < len(classes) for c in perception.classes_):
            raise ValueError("the perception knows classes outside the model's")
        model.perception_ = perception
        threshold = data["unknown_threshold"]
        if threshold is not None and not (
            isinstance(threshold, int | float) and np.isfinite(threshold)
        ):
            raise ValueError("'unknown_threshold' must be a finite number (or null for none)")
        model.unknown_threshold_ = -np.inf if threshold is None else float(threshold)
        calibration = data["calibration"]
        if calibration is not None:
            if not isinstance(calibration, dict) or not {"tau", "beta"} <= set(calibration):
                raise ValueError("'calibration' must hold tau and beta")
            tau, beta = float(calibration["tau"]), float(calibration["beta"])
            if not (np.isfinite(tau) and tau > 0 and np.isfinite(beta) and beta >= 0):
                raise ValueError("'calibration' needs tau > 0 and beta >= 0")
        model.calibration_ = calibration
        model.provenance_ = {k: data[k] for k in ("front_end", "sources") if k in data}
        model._fitted_from_dict(data, path)
        return model


def _check_perception_from(separate: object) -> None:
    """A model file's record of a perception fitted apart (:meth:`SceneModel.take_perception_from`)
    must give a share in [0, 1) and a positive temperature (a file before temperatures has
    none: 1)."""
    if separate is None:
        return
    if not isinstance(separate, dict):
        raise ValueError("'training.perception_from' must be a mapping")
    uniform, temperature = separate.get("uniform", 0.0), separate.get("temperature", 1.0)
    if not (is_number(uniform) and 0 <= uniform < 1):
        raise ValueError("'training.perception_from.uniform' must be a number in [0, 1)")
    if not (is_number(temperature) and 0 < temperature < np.inf):
        raise ValueError("'training.perception_from.temperature' must be a positive number")


def tempering_losses(
    inner: Mapping[str, FeatureClassifier],
    items: Sequence[Observation],
    n_classes: int,
    floor: float,
    temperatures: Sequence[float] = TEMPERATURE_GRID,
) -> dict[tuple[float, float], float]:
    """The log-loss on the items' scored objects of every temperature of ``temperatures``
    and share of :data:`UNIFORM_GRID` (at least ``floor``), each item perceived by the
    perception of its desk in ``inner`` (one fitted without it, or any one for all): a dict
    of ``(temperature, share)`` to log-loss, in the order of :func:`_tempering_for`'s ties
    (temperatures nearest 1 on a log scale first, then the least share); empty without any
    scored object."""
    truths = [o.labels[o.scored] for o in items]
    if not items or not sum(len(y) for y in truths):
        return {}
    y = np.concatenate(truths)
    rows = np.arange(len(y))
    shares = sorted({floor, *(u for u in UNIFORM_GRID if u >= floor)})
    losses: dict[tuple[float, float], float] = {}
    for temperature in sorted(map(float, temperatures), key=lambda t: abs(np.log(t))):
        P = np.concatenate(
            [
                perceive_with(inner[o.group], o.features[o.scored], n_classes, 0.0, temperature)
                for o in items
            ]
        )[rows, y]
        with np.errstate(divide="ignore"):  # no share at all may leave a true class at 0
            for u in shares:
                losses[temperature, u] = float(-np.mean(np.log((1 - u) * P + u / n_classes)))
    return losses


def _tempering_for(
    inner: Mapping[str, FeatureClassifier],
    items: Sequence[Observation],
    n_classes: int,
    floor: float,
    temperatures: Sequence[float] = TEMPERATURE_GRID,
    prior_sd: float = TEMPERATURE_PRIOR_SD,
) -> tuple[float, float]:
    """The temperature of ``temperatures`` and the share of :data:`UNIFORM_GRID` (at
    least ``floor``) most probable given the items' scored objects; ``(1, floor)`` without any
    object.

    The temperature's log has a normal prior of mean 0 and standard deviation ``prior_sd``;
    the share has none. So the pair taken is the one of least
    ``n * log_loss + log(T)^2 / (2 sd^2)``, ``n`` the number of objects and ``log_loss`` their
    mean (:func:`tempering_losses`): the negative log posterior, up to a constant. Why a
    prior: the choice is made on the few clouds perception is fitted on (in the demo a few
    dozen objects of three owners), whose log-likelihoods at temperatures from 0.5 to 20 can
    lie a few nats apart, within the noise of so few objects; the least log-loss alone then lands
    anywhere in that range from one draw of the data to the next, and a temperature of 20 makes
    perception all but flat, so that context overrules right answers as readily as it puts
    wrong ones right. The prior decides only between temperatures the data cannot tell apart,
    and matters less the more objects there are. A tie goes to the temperature nearest 1 (on
    a log scale), then to the least share.
    """
    losses = tempering_losses(inner, items, n_classes, floor, temperatures)
    if not losses:
        return 1.0, floor
    n = sum(int(np.count_nonzero(o.scored)) for o in items)
    prior = 2.0 * float(prior_sd) ** 2

    def negative_log_posterior(pair: tuple[float, float]) -> float:
        return n * losses[pair] + float(np.log(pair[0])) ** 2 / prior

    return min(losses, key=negative_log_posterior)
