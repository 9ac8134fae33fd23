"""The learned model (``--model learned``, the default): mixture perception, learned context.

Perception is a Gaussian mixture per class over the log-features (full covariances, so
correlated features are not double-counted; 1 to 3 components by BIC, so a class with two
shapes keeps both; :class:`pqsr.perception.classifier.FeatureClassifier`), mixed with 1 % of a
uniform distribution so that a class missing from the training scenes is unlikely rather than
impossible. Context is learned from one inner cross-validation over the training desks: a
perception fitted without a desk perceives that desk, so context learns from the mistakes
perception really makes (:mod:`pqsr.context.classifier`). It is learned three ways:

* the *stacked* context, a logistic regression on ``log P`` and the relation features,
  blended with perception: what re-ranks the model's own perception (``recognise``,
  ``predict_proba``, evaluation);
* the *boosted* context, gradient-boosted trees (:mod:`pqsr.context.trees`) on the stacked
  context's features, the measured features themselves, where the object stands on its table
  and how much of each class stands around it within 10 and 30 cm and on which side
  (:mod:`pqsr.relations.placement`), blended geometrically with the stacked result, its weight
  chosen on the same out-of-desk folds (0 included). A linear regression can only add up
  evidence; trees can say "flat, at the back, with a keyboard in front: a laptop", and cut
  sizes where no Gaussian's boundary lies;
* the *detector-independent* context, the same regression without the object's own ``log P``
  and with each neighbour taken as its most likely class: its ``log Q(k | context) - log
  prior(k)`` multiplies any other detector's distribution (:meth:`LearnedModel.rerank`, see
  :mod:`pqsr.models.base`). The stacked context has learned how sharp this perception is and
  would overrule a softer detector; and a neighbour's most likely class, unlike its spread,
  does not depend on how sharp the detector is. It is fitted on neighbours mislabelled as
  poorer detectors would label them, and its weight is chosen so that it holds behind a whole
  family of detectors (:mod:`pqsr.context.robust`).

Context learned on one owner's desk does not transfer to another's, and with fewer than
``min_desks`` (3) training desks there is no held-out desk to find that out on: the inner
cross-validation would run within a desk and trust context far too much. Then the model uses
no context. What these choices measure is in ``docs/results.md`` and ``docs/models.md``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar, cast

import numpy as np
from sklearn.model_selection import GroupKFold

from ..context.calibration import BETA_GRID
from ..context.classifier import (
    DEFAULT_ALPHA_GRID,
    DEFAULT_C_GRID,
    PROBABILITY_FLOOR,
    ContextClassifier,
    blend,
    choose_blend_weight,
    context_features,
    feature_names,
    normalised_probabilities,
    spread_columns,
)
from ..context.robust import (
    NEIGHBOUR_ERRORS,
    PERCEPTION_ACCURACY,
    choose_robust_weight,
    noisy_labels,
)
from ..context.trees import BoostedTrees
from ..core.params import Constraint, Grid, Interval, Options
from ..core.scene import Scene
from ..errors import some_of
from ..perception.classifier import PERCEPTIONS, FeatureClassifier
from ..perception.front_ends import Observation
from ..relations.fields import (
    VIEWER,
    FieldGrid,
    check_probabilities,
    grid_targets,
    reference_at_origin,
)
from ..relations.knowledge import SpatialKnowledge
from ..relations.placement import PLACEMENT_NAMES, neighbour_masses, table_placement
from ..relations.qualitative import (
    RELATION_NAMES,
    Boxes,
    RelationParams,
    compute_relations,
    weighted_relations,
)
from ..search.maps import OffsetModel, TableGrid
from .base import FieldView, Recognition, SceneModel
from .fitting import PERCEPTION_CONSTRAINTS, SEED, fit_perception, perceive_with, scored_scene


class LearnedModel(SceneModel):
    """Multivariate perception and a learned, stacked context model (``--model learned``).

    Parameters
    ----------
    relation_params : RelationParams, optional
        Relations of the context features; the symmetric default by default.
    shrinkage : float, default 10.0
        ``tau`` of the multivariate perception.
    perception : {"mixture", "multivariate"}, default "mixture"
        Perception's combination (:class:`pqsr.perception.classifier.FeatureClassifier`): a Gaussian
        mixture per class (components by BIC) or one Gaussian (the default before).
    C : float or "auto", default "auto"
        Inverse regularisation of the context regressions ("auto": chosen from ``C_grid`` by
        cross-validation over the training desks).
    alpha : float or "auto", default "auto"
        Weight of context against perception (:func:`pqsr.context.classifier.blend`); "auto" chooses
        it from ``alpha_grid`` on the out-of-fold context of the training desks.
    uniform : float, default 0.01
        Share of a uniform distribution mixed into perception.
    min_desks : int, default 3
        Fewest training desks on which context is learned at all.
    C_grid, alpha_grid : sequence of float
    unknown_quantile : float, default 0.01
        Share of training objects (scored out of their desk) below the Unknown threshold; 0
        disables Unknown.
    joint : {"none", "icm", "anneal", "exact"}, default "none"
        "none": the stacked context re-ranks each object; otherwise the scene is labelled at
        once with the detector-independent context, each object's context that of the
        others' labels (:meth:`pqsr.models.base.SceneModel.label_jointly`).
    trees : int, default 100
        Boosting rounds of the boosted context (0: none).
    boosted_weight : float or "auto", default "auto"
        Weight of the boosted context against the stacked one; "auto" chooses it from
        :data:`BOOSTED_GRID` on the out-of-desk folds.
    seed : int, default 0
        Seeds the boosted trees.

    Attributes
    ----------
    classes_, features_, training_, unknown_threshold_, calibration_
        As :class:`pqsr.models.paper.PaperModel`.
    perception_ : FeatureClassifier
        Multivariate, fitted on the class indices.
    context_ : ContextClassifier or None
        The stacked context; None with fewer than ``min_desks`` training desks.
    context_columns_ : ndarray of int
        Class-set index of each of ``context_.classes_``.
    alpha_ : float
        The weight of the stacked context in the blend (0 without context).
    cv_blend_log_loss_ : dict of float to float
        Out-of-fold log-loss of each alpha candidate.
    independent_context_ : ContextClassifier or None
        The detector-independent context (no own ``log P``).
    independent_columns_ : ndarray of int
    prior_ : ndarray of shape (C,)
        Class frequencies of the training objects (floored).
    context_weight_ : float
        ``beta`` of the detector-independent context, chosen to hold behind a family of
        simulated detectors on the out-of-desk context (:mod:`pqsr.context.robust`; 0 without
        context).
    context_floor_ : float
        Floor on its probabilities (:data:`FLOOR_GRID`), chosen with ``context_weight_``.
    robust_figures_ : dict
        What that choice gives over the family on the training desks.
    boosted_ : BoostedTrees or None
        The boosted context (:meth:`_boosted_features`); None without context, with
        ``trees=0`` or when its weight is 0.
    boosted_weight_ : float
        Its weight against the stacked context's blend (:data:`BOOSTED_GRID`), chosen on the
        same out-of-desk folds.
    cv_boosted_log_loss_ : dict of float to float
    knowledge_ : SpatialKnowledge
        Statistics of the training scenes (typical sizes, Eq. 15), for drawing its fields.
    search_ : OffsetModel
        Where each class stands relative to the others and on the table, for :meth:`where`.
    """

    name = "learned"

    _parameter_constraints: ClassVar[dict[str, list[Constraint]]] = {
        **PERCEPTION_CONSTRAINTS,
        "C": [Options(("auto",)), Interval(0, 1e6, closed="right")],
        "alpha": [Options(("auto",)), Interval(0, 1)],
        "min_desks": [Interval(2, 10**6, whole=True)],
        "C_grid": [Grid(Interval(0, 1e6))],
        "alpha_grid": [Grid(Interval(0, 1))],
        "trees": [Interval(0, 10**4, whole=True)],
        "boosted_weight": [Options(("auto",)), Interval(0, 1)],
        "seed": SEED,
    }

    def __init__(
        self,
        relation_params: RelationParams | None = None,
        shrinkage: float = 10.0,
        perception: str = "mixture",
        C: float | str = "auto",
        alpha: float | str = "auto",
        uniform: float = 0.01,
        min_desks: int = 3,
        C_grid: Sequence[float] = DEFAULT_C_GRID,
        alpha_grid: Sequence[float] = DEFAULT_ALPHA_GRID,
        unknown_quantile: float = 0.01,
        joint: str = "none",
        trees: int = 100,
        boosted_weight: float | str = "auto",
        seed: int = 0,
    ) -> None:
        self.joint = joint
        self.trees = trees
        self.boosted_weight = boosted_weight
        self.seed = seed
        self.relation_params = relation_params
        self.shrinkage = shrinkage
        self.perception = perception
        self.C = C
        self.alpha = alpha
        self.uniform = uniform
        self.min_desks = min_desks
        self.C_grid = C_grid
        self.alpha_grid = alpha_grid
        self.unknown_quantile = unknown_quantile

    def _relation_params(self) -> RelationParams:
        return RelationParams() if self.relation_params is None else self.relation_params

    def describe(self) -> dict[str, Any]:
        """What the model is and what it chose, for the results."""
        context = getattr(self, "context_", None)
        chosen = (
            {
                "C": context.C_,
                "alpha": self.alpha_,
                "context_weight": self.context_weight_,
                "context_floor": self.context_floor_,
                "boosted_weight": self.boosted_weight_,
            }
            if context is not None
            else {}
        )
        return {
            "name": self.name,
            "perception": PERCEPTIONS[self.perception],
            "context": self._context_text(context is not None),
            "relation_params": self._relation_params().to_dict(),
            "shrinkage": self.shrinkage,
            "uniform": self.uniform,
            "min_desks": self.min_desks,
            "joint": self.joint,
            "trees": self.trees,
            **chosen,
        }

    def _context_text(self, fitted: bool) -> str:
        """What re-ranks this model's perception, in a phrase for reports."""
        if not fitted:
            return "none: fewer than min_desks training desks to validate it on"
        if self.perception_is_separate():
            temperature = self._perception_temperature()
            return (
                "learned from other desks than perception: a logistic regression on the "
                "neighbours' most likely classes, calibrated to this perception (tempered "
                f"at {temperature:g} on its own desks)"
            )
        if self.trees > 0 and getattr(self, "boosted_weight_", 0.0) > 0:
            return (
                "a logistic regression on perception and the relations to the neighbours, "
                "blended with boosted trees on where each object stands"
            )
        return "a logistic regression on perception and the relations to the neighbours"

    def _perception(self, items: Sequence[Observation]) -> FeatureClassifier:
        return fit_perception(items, self.perception, self.shrinkage)

    def _new_perception(self, items: Sequence[Observation]) -> FeatureClassifier:
        return self._perception(items)

    def _default_uniform(self) -> float:
        return float(self.uniform)

    def _independent_features(self, scene: Scene, P: np.ndarray) -> np.ndarray:
        """Relation and co-occurrence features with every neighbour as its argmax class."""
        return self._labelled_features(scene, np.argmax(P, axis=1), P.shape[1])

    def _labelled_features(self, scene: Scene, labels: np.ndarray, n_classes: int) -> np.ndarray:
        """The detector-independent context's features with the neighbours of these class
        indices (k,): shape (k, F - C).

        Each relation's class mass and each class count is saturated, ``1 - exp(-m)``: how
        surely there is such a neighbour, rather than how many. Summed masses grow with the
        clutter, and a linear model extrapolates them; a crowded table (a real desk's cloud
        holds three times the objects of a training desk) would then make its answers
        confident beyond anything seen in training. Model files written before read the sums
        (``independent_features``).
        """
        hard = np.zeros((len(labels), n_classes))
        hard[np.arange(len(labels)), labels] = 1.0
        masses = self._features(scene, hard)[:, n_classes:]
        if self.independent_features_ == "sums":
            return masses
        return cast("np.ndarray", -np.expm1(-np.maximum(masses, 0.0)))

    def _features(self, scene: Scene, P: np.ndarray) -> np.ndarray:
        weighted = weighted_relations(
            Boxes.of(scene),
            scene.viewpoint.rotation,
            normalised_probabilities(P),
            self._relation_params(),
            dtype=np.float32,
        )
        return context_features(None, P, weighted)

    def _boosted_features(
        self, scene: Scene, P: np.ndarray, measured: np.ndarray, linear: np.ndarray
    ) -> np.ndarray:
        """The boosted context's features: the stacked context's (``linear``, (k, F)), the
        measured features themselves (k, n_features), the place on the table
        (:func:`pqsr.relations.placement.table_placement`) and the class masses around each object
        (:func:`pqsr.relations.placement.neighbour_masses`): shape (k, F + n_features + 6 + 4 C)."""
        P = normalised_probabilities(P)
        return np.hstack([linear, measured, table_placement(scene), neighbour_masses(scene, P)])

    def fit(self, items: Sequence[Observation]) -> LearnedModel:
        """Fit perception, the Unknown threshold, and both contexts by inner CV over desks."""
        classes = self._fit_common(items)
        n_classes = len(classes)
        perception = self._perception(items)
        inner = self._inner_perceptions(items, self._perception)
        self._fit_unknown(items, perception, inner)
        scored = [scored_scene(o) for o in items]
        self.knowledge_ = SpatialKnowledge(
            classes=classes, relation_params=self._relation_params()
        ).fit(scored)
        self.search_ = OffsetModel().fit(scored, [o.group for o in items])
        counts = np.array(list(self.training_["objects_per_class"].values()), dtype=float)
        prior = np.maximum(counts / counts.sum(), PROBABILITY_FLOOR)
        self.prior_ = prior / prior.sum()
        self.context_: ContextClassifier | None = None
        self.independent_context_: ContextClassifier | None = None
        self.context_columns_ = self.independent_columns_ = np.zeros(0, dtype=int)
        self.alpha_ = self.context_weight_ = 0.0
        self.context_floor_ = FLOOR_GRID[0]
        self.robust_figures_: dict[str, float] = {}
        self.independent_features_ = "saturated"
        self.cv_blend_log_loss_: dict[float, float] = {}
        self.boosted_: BoostedTrees | None = None
        self.boosted_weight_ = 0.0
        self.cv_boosted_log_loss_: dict[float, float] = {}
        if len({o.group for o in items}) < self.min_desks:
            self.perception_ = perception
            return self
        with_trees = self.trees > 0 and self.boosted_weight != 0
        X, B, y, g = [], [], [], []
        H: list[list[np.ndarray]] = [[] for _ in range(1 + len(NEIGHBOUR_ERRORS))]
        rng = np.random.default_rng(self.seed)
        for held_out, inner_perception in inner.items():
            for item in items:
                if item.group != held_out or not item.scored.any():
                    continue
                P = perceive_with(inner_perception, item.features, n_classes, self.uniform)
                linear = self._features(item.scene, P)
                X.append(linear[item.scored])
                if with_trees:
                    boosted = self._boosted_features(item.scene, P, item.features, linear)
                    B.append(boosted[item.scored])
                # The copies of the detector-independent context (pqsr.context.robust): the
                # neighbours as this perception labels them, then mislabelled at each rate.
                perceived = np.argmax(P, axis=1)
                H[0].append(self._labelled_features(item.scene, perceived, n_classes)[item.scored])
                for copy, error in enumerate(NEIGHBOUR_ERRORS, start=1):
                    noisy = noisy_labels(item.labels, perceived, error, n_classes, rng)
                    H[copy].append(
                        self._labelled_features(item.scene, noisy, n_classes)[item.scored]
                    )
                y.append(item.labels[item.scored])
                g.extend([held_out] * int(item.scored.sum()))
        features, labels, groups = np.concatenate(X), np.concatenate(y), np.array(g)
        context = ContextClassifier(C=self.C, C_grid=self.C_grid).fit(features, labels, groups)
        columns = context.classes_.astype(int)
        if self.alpha != "auto":
            self.alpha_ = float(self.alpha)
        elif context.cv_proba_ is not None:
            log_q = np.log(spread_columns(context.cv_proba_, columns, n_classes))
            self.alpha_, self.cv_blend_log_loss_ = choose_blend_weight(
                features[:, :n_classes], log_q, labels, self.alpha_grid
            )
        if with_trees and self.boosted_weight != "auto":
            self.boosted_weight_ = float(self.boosted_weight)
            self.boosted_ = self._trees().fit(np.concatenate(B), labels)
        elif with_trees and context.cv_proba_ is not None:
            self._fit_boosted(
                np.concatenate(B),
                labels,
                groups,
                features[:, :n_classes],
                spread_columns(context.cv_proba_, columns, n_classes),
            )
        copies = len(H)
        independent = ContextClassifier(C=self.C, C_grid=self.C_grid).fit(
            np.concatenate([np.concatenate(rows) for rows in H]),
            np.tile(labels, copies),
            np.tile(groups, copies),  # a copy stays with its desk: out of fold is out of desk
        )
        self.independent_columns_ = independent.classes_.astype(int)
        if independent.cv_proba_ is not None:
            Q = spread_columns(independent.cv_proba_, self.independent_columns_, n_classes)
            ratios = [
                {floor: _log_ratio(part, self.prior_, floor) for floor in FLOOR_GRID}
                for part in np.split(Q, copies)
            ]
            self.context_weight_, self.context_floor_, self.robust_figures_ = choose_robust_weight(
                ratios,
                [labels] * copies,
                [PERCEPTION_ACCURACY] + [1.0 - e for e in NEIGHBOUR_ERRORS],
                BETA_GRID,
                seed=self.seed,
            )
        self.independent_context_ = independent
        self.context_, self.context_columns_ = context, columns
        self.perception_ = perception
        return self

    def _fit_boosted(
        self,
        B: np.ndarray,
        y: np.ndarray,
        groups: np.ndarray,
        log_p: np.ndarray,
        cv_q: np.ndarray,
    ) -> None:
        """The boosted context and its weight, on the stacked context's out-of-desk folds.

        ``B`` (n, F_b) are the training objects' boosted features (their perception fitted
        without their desk), ``log_p`` (n, C) that perception, ``cv_q`` (n, C) the stacked
        regression's out-of-fold probabilities. The trees are fitted on the same grouped folds
        as the regression's ``C`` was chosen on; the weight of their probabilities in a
        geometric blend with the stacked result is the one of :data:`BOOSTED_GRID` with the
        smallest out-of-fold log-loss (:func:`pqsr.context.classifier.choose_blend_weight`, ties to
        the smaller weight); the trees are then fitted
        on every training object, if their weight is not 0.
        """
        n_classes = log_p.shape[1]
        stacked = np.log(np.maximum(blend(log_p, np.log(cv_q), self.alpha_), PROBABILITY_FLOOR))
        splits = min(3, len(np.unique(groups)))
        held_out = np.full_like(cv_q, 1.0 / n_classes)
        for train, test in GroupKFold(splits).split(B, y, groups):
            trees = self._trees().fit(B[train], y[train])
            held_out[test] = spread_columns(trees.predict_proba(B[test]), trees.classes_, n_classes)
        self.boosted_weight_, self.cv_boosted_log_loss_ = choose_blend_weight(
            stacked, np.log(held_out), y, BOOSTED_GRID
        )
        if self.boosted_weight_ > 0:
            self.boosted_ = self._trees().fit(B, y)

    def _trees(self) -> BoostedTrees:
        return BoostedTrees(iterations=self.trees, seed=self.seed)

    def perceive(self, item: Observation) -> np.ndarray:
        return self._perceive_own(item)

    def _stacked(self, scene: Scene, P: np.ndarray, measured: np.ndarray) -> np.ndarray:
        """The stacked context's re-ranking of this model's own perception ``P`` (k, C) of
        objects with these measured features (k, n_features), the boosted context blended in."""
        P = np.asarray(P, dtype=float)
        if self.context_ is None:
            return cast("np.ndarray", P / P.sum(axis=1, keepdims=True))
        features = self._features(scene, P)
        Q = np.zeros((len(P), len(self.classes_)))
        Q[:, self.context_columns_] = self.context_.predict_proba(features)
        log_q = np.log(np.maximum(Q, PROBABILITY_FLOOR))
        stacked = blend(features[:, : len(self.classes_)], log_q, self.alpha_)
        if self.boosted_ is None or self.boosted_weight_ == 0:
            return stacked
        boosted = self.boosted_.predict_proba(self._boosted_features(scene, P, measured, features))
        log_b = np.log(spread_columns(boosted, self.boosted_.classes_, len(self.classes_)))
        return blend(np.log(np.maximum(stacked, PROBABILITY_FLOOR)), log_b, self.boosted_weight_)

    def context_log_ratio(self, scene: Scene, probabilities: np.ndarray) -> np.ndarray:
        """``log Q(k | context) - log prior(k)`` of the detector-independent context."""
        self._check_fitted()
        P = check_probabilities(probabilities, len(scene), len(self.classes_))
        if self.independent_context_ is None:
            return np.zeros_like(P)
        features = self._independent_features(scene, P)
        Q = np.zeros(P.shape)
        Q[:, self.independent_columns_] = self.independent_context_.predict_proba(features)
        return _log_ratio(Q, self.prior_, self.context_floor_)

    def _context_weight(self) -> float:
        return self.context_weight_

    def _map_scores(
        self, scene: Scene, class_name: str, grid: TableGrid, P: np.ndarray
    ) -> np.ndarray:
        """Where the class stands relative to the objects present (each by its most likely
        class), times its position prior on the table (:class:`pqsr.search.maps.OffsetModel`)."""
        labelled = scene.replace(
            objects=[  # an object like every class alike is no reference
                obj.with_label(None if np.ptp(row) < 1e-12 else self.classes_[int(np.argmax(row))])
                for obj, row in zip(scene.objects, P, strict=True)
            ]
        )
        return self.search_.scores(labelled, class_name, grid.points, grid.resolution)

    def recognise(self, item: Observation, perceived: np.ndarray | None = None) -> Recognition:
        P = self.perceive(item) if perceived is None else np.asarray(perceived, dtype=float)
        if self.joint != "none":
            after = self.label_jointly(item.scene, P)[1]
            return Recognition(P, after, after, self.unknown(item))
        if self.perception_is_separate():  # the stacked context knows another perception
            after = self.rerank(item.scene, P)
        else:
            after = self._stacked(item.scene, P, item.features)
        return Recognition(P, after, after, self.unknown(item))

    def field_grid(
        self,
        reference: str,
        target: str | None = None,
        relation: str | None = None,
        half_width: float = 1.0,
        resolution: int = 161,
    ) -> FieldGrid:
        """The field the stacked context uses, on a top-down grid.

        At each grid point: how much a reference of class ``reference`` (typical size, at the
        origin) raises the logit of ``target`` above the mean logit of all classes, through one
        relation or (``relation=None``) all of them. Positive: the placement speaks for
        ``target``.

        Raises
        ------
        ValueError
            If the model learned no context, or never saw a ``target``.
        """
        self._check_fitted()
        if target is None:
            raise ValueError("the learned model's fields are of one target class; give target")
        context = self.context_
        if context is None:
            raise ValueError("this model learned no context (fewer than min_desks training desks)")
        classes = list(self.classes_)
        names = feature_names(classes)
        coef = context.coef_ / context.scale_[None, :]
        rows = {int(c): i for i, c in enumerate(self.context_columns_)}
        if target not in classes or classes.index(target) not in rows:
            raise ValueError(f"the model never saw a {target}")
        if reference not in classes:
            raise ValueError(f"unknown class {reference!r}; known: {some_of(classes, 20)}")
        relative = coef[rows[classes.index(target)]] - coef.mean(axis=0)
        relations = [relation] if relation is not None else list(RELATION_NAMES)
        extents, elevation = self.knowledge_.typical_box(reference)
        references = reference_at_origin(extents, elevation)
        xs, boxes = grid_targets(*self.knowledge_.typical_box(target), half_width, resolution)
        values = compute_relations(
            boxes, VIEWER.rotation, self._relation_params(), relations, references
        )
        field = np.zeros(len(xs) ** 2)
        for r, name in enumerate(relations):
            field += relative[names.index(f"{name}(t, {reference})")] * values[r, :, 0]
        return FieldGrid(xs, xs, field.reshape(len(xs), len(xs)), extents)

    def report_text(self) -> str:
        """How to read :meth:`report_fields`, with the weight the context got."""
        self._check_fitted()
        if self.context_ is None or not self.alpha_:
            return (
                "Nothing here: on these training desks the learned context did not beat "
                "perception alone on held-out desks (its weight is 0), so the learned model "
                "uses perception alone and its fields are not shown."
            )
        return (
            f"Its weight against perception, chosen on the training desks: alpha = "
            f"{self.alpha_:.2f}. Red: a reference of the named class at that offset speaks for "
            "the target class, blue: against it. The seams along x = 0 and y = 0 are where a "
            "target passes from one side of the reference to the other (left of to right of, "
            "behind to in front of): the relations are defined by sides. Inside the reference's "
            "footprint on and above take over, and saturate."
        )

    def report_fields(self) -> list[FieldView]:
        """Where mice, mugs, monitors and phones stand around keyboards and monitors, of the
        classes the model was trained on (none when the model uses no context: none learned,
        or its weight 0)."""
        self._check_fitted()
        if self.context_ is None or not self.alpha_:
            return []
        pairs = [
            ("Keyboard", "Mouse"),
            ("Keyboard", "Mug"),
            ("Keyboard", "Monitor"),
            ("Monitor", "Phone"),
        ]
        return [
            FieldView(
                reference,
                target,
                None,
                f"learned: a {reference} at the origin, evidence for {target} (all relations)",
                f"logit of {target} minus mean logit",
                diverging=True,
                half_width=0.8,
            )
            for reference, target in pairs
            if self._trained_on(reference, target)
        ]

    def _fitted_to_dict(self) -> dict[str, Any]:
        def context(model: ContextClassifier | None) -> dict[str, Any] | None:
            return None if model is None else model.to_dict()

        return {
            "knowledge": self.knowledge_.to_dict(),
            "prior": self.prior_.tolist(),
            "context": context(self.context_),
            "alpha": self.alpha_,
            "independent_context": context(self.independent_context_),
            "independent_features": self.independent_features_,
            "context_weight": self.context_weight_,
            "context_floor": self.context_floor_,
            "boosted": None if self.boosted_ is None else self.boosted_.to_dict(),
            "boosted_weight": self.boosted_weight_,
            "search": self.search_.to_dict(),
        }

    def _fitted_from_dict(self, data: dict[str, Any], path: Path) -> None:
        n_classes = len(self.classes_)
        knowledge = SpatialKnowledge.from_dict(data["knowledge"], path)
        if knowledge.classes_ != self.classes_:
            raise ValueError("the knowledge's classes are not the model's")
        prior = np.array(data["prior"], dtype=float)
        if prior.shape != (n_classes,) or np.any(prior <= 0) or not np.all(np.isfinite(prior)):
            raise ValueError(f"'prior' must be {n_classes} positive numbers")
        alpha, weight = float(data["alpha"]), float(data["context_weight"])
        floor = float(data["context_floor"])
        if not (0 <= alpha <= 1 and 0 <= weight < np.inf and 0 < floor < 1):
            raise ValueError(
                "'alpha' must be in [0, 1], 'context_weight' >= 0 and 'context_floor' in (0, 1)"
            )
        self.search_ = OffsetModel.from_dict(data["search"])
        self.knowledge_, self.prior_ = knowledge, prior
        self.alpha_, self.context_weight_, self.context_floor_ = alpha, weight, floor
        self.cv_blend_log_loss_, self.robust_figures_ = {}, {}
        self.independent_features_ = data.get("independent_features", "sums")
        if self.independent_features_ not in ("sums", "saturated"):
            raise ValueError("'independent_features' must be 'sums' or 'saturated'")
        width = n_classes + len(RELATION_NAMES) * n_classes + n_classes
        self.context_, self.context_columns_ = self._context_from(data["context"], width)
        self.independent_context_, self.independent_columns_ = self._context_from(
            data["independent_context"], width - n_classes
        )
        self.boosted_weight_ = float(data["boosted_weight"])
        if not 0 <= self.boosted_weight_ <= 1:
            raise ValueError("'boosted_weight' must be in [0, 1]")
        self.cv_boosted_log_loss_ = {}
        self.boosted_ = None
        if data["boosted"] is not None:
            boosted = BoostedTrees.from_dict(data["boosted"])
            n_features = width + self._context_measured() + len(PLACEMENT_NAMES) + 4 * n_classes
            if boosted.n_features_in_ != n_features or np.any(boosted.classes_ >= n_classes):
                raise ValueError(
                    f"the boosted context must take {n_features} features and know the "
                    "model's classes"
                )
            if self.context_ is None:
                raise ValueError("a boosted context needs the stacked context it blends with")
            self.boosted_ = boosted

    def _context_measured(self) -> int:
        """How many measured features the boosted context was fitted with: the model's own,
        or, when perception came from other data (:meth:`take_perception_from`), those of
        the data the context was fitted on."""
        separate = self.training_.get("perception_from")
        if not isinstance(separate, dict):
            return len(self.features_)
        names = separate.get("context_features")
        if not (isinstance(names, list) and all(isinstance(n, str) for n in names)):
            raise ValueError("a perception taken from other data must name the context's features")
        return len(names)

    def _context_from(
        self, data: object, width: int
    ) -> tuple[ContextClassifier | None, np.ndarray]:
        if data is None:
            return None, np.zeros(0, dtype=int)
        model = ContextClassifier.from_dict(data)
        if model.n_features_in_ != width:
            raise ValueError(
                f"a context model takes {width} features; this one {model.n_features_in_}"
            )
        columns = model.classes_.astype(int)
        if np.any(columns >= len(self.classes_)):
            raise ValueError("a context model knows classes outside the model's")
        return model, columns


BOOSTED_GRID = (0.0, 0.25, 0.5, 0.75, 1.0)
"""Weights of the boosted context against the stacked one (0: the stacked one alone)."""

FLOOR_GRID = (0.1, 0.03, 0.01, 0.001, 1e-6)
"""Floors on the detector-independent context's probabilities, most cautious first: a
regression's extreme probabilities are where it is least calibrated, and the floor bounds how
far context can push a class down (to ``log(floor / prior)``)."""


def _log_ratio(Q: np.ndarray, prior: np.ndarray, floor: float) -> np.ndarray:
    """``log Q - log prior`` with ``Q`` floored at ``floor`` and renormalised: shape (n, C)."""
    Q = np.maximum(Q, floor)
    return cast("np.ndarray", np.log(Q / Q.sum(axis=1, keepdims=True)) - np.log(prior))
