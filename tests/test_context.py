"""The learned context model (pqsr.context.classifier) and the complete models (pqsr.models)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import synthetic_desks
from sklearn.base import clone

from pqsr.context.classifier import (
    ContextClassifier,
    blend,
    blend_log_loss,
    choose_blend_weight,
    context_features,
    feature_names,
    spread_columns,
)
from pqsr.core.scene import Scene, SceneObject, default_viewpoint
from pqsr.errors import NotFittedError
from pqsr.models.registry import MODELS, LearnedModel, PaperModel, make_model
from pqsr.perception.front_ends import BoxObserver


def test_context_features_by_hand():
    rv = np.zeros((2, 3, 3))
    rv[0, 0, 1] = 0.5  # relation 0: object 0 to object 1
    rv[1, 0, 2] = 1.0  # relation 1: object 0 to object 2
    P = np.array([[1.0, 0.0], [0.2, 0.8], [0.6, 0.4]])
    features = context_features(rv, P)
    assert features.shape == (3, 2 + 2 * 2 + 2)
    row = features[0]
    np.testing.assert_allclose(row[:2], np.log(np.clip(P[0], 1e-6, None) / (1 + 1e-6)))
    np.testing.assert_allclose(row[2:4], [0.5 * 0.2, 0.5 * 0.8])  # relation 0, classes 0 and 1
    np.testing.assert_allclose(row[4:6], [0.6, 0.4], rtol=1e-5)  # relation 1
    np.testing.assert_allclose(row[6:], [0.8, 1.2], rtol=1e-5)  # the others' class mass
    assert feature_names(["A", "B"], ["near", "on"])[2:4] == ["near(t, A)", "near(t, B)"]


def test_blend_by_hand():
    log_p, log_q = np.log([[0.8, 0.2]]), np.log([[0.2, 0.8]])
    # alpha = 0.5: sqrt(0.8 * 0.2) for both classes, so an even split.
    np.testing.assert_allclose(blend(log_p, log_q, 0.5), [[0.5, 0.5]])
    np.testing.assert_allclose(blend(log_p, log_q, 0.0), [[0.8, 0.2]])
    # P^0.75 Q^0.25 for class 0: 0.8^0.75 0.2^0.25 = 0.5657, class 1: 0.2^0.75 0.8^0.25 = 0.2828
    np.testing.assert_allclose(blend(log_p, log_q, 0.25), [[2 / 3, 1 / 3]], rtol=1e-12)
    assert blend_log_loss(log_p, log_q, np.array([0]), 0.25) == pytest.approx(-np.log(2 / 3))
    alpha, losses = choose_blend_weight(log_p, log_q, np.array([1]), (0.0, 0.5, 1.0))
    assert alpha == 1.0 and losses[0.5] == pytest.approx(np.log(2))
    with pytest.raises(ValueError, match="alpha_grid"):
        choose_blend_weight(log_p, log_q, np.array([1]), (2.0,))


def test_spread_columns_floors_the_missing_classes():
    out = spread_columns(np.array([[0.25, 0.75]]), np.array([2, 0]), 3)
    np.testing.assert_allclose(out, [[0.75, 1e-6, 0.25]], atol=2e-6)
    np.testing.assert_allclose(out.sum(), 1.0)


def _toy(n=400, seed=0):
    """Only the third column tells the class."""
    rng = np.random.default_rng(seed)
    y = rng.integers(0, 2, n)
    signal = np.where(y == 1, 1.0, -1.0) + rng.normal(0, 0.5, n)
    return np.column_stack([rng.normal(size=(n, 2)), signal]), y, rng.integers(0, 8, n)


def test_context_classifier_chooses_C_on_groups_and_keeps_out_of_fold_probabilities():
    X, y, groups = _toy()
    model = ContextClassifier().fit(X, y, groups)
    assert model.C_ in model.C_grid and set(model.cv_log_loss_) == set(model.C_grid)
    assert model.C_ == min(model.cv_log_loss_, key=model.cv_log_loss_.get)
    assert model.cv_proba_.shape == (len(y), 2)
    assert np.mean(model.predict(X) == y) > 0.95
    np.testing.assert_allclose(model.predict_proba(X).sum(axis=1), 1.0)
    alone = ContextClassifier().fit(X, y)  # no groups: every row its own group
    assert alone.cv_proba_ is not None
    with pytest.raises(ValueError, match="C must be positive"):
        ContextClassifier(C=-1).fit(X, y)
    with pytest.raises(ValueError, match="groups must have one entry per row"):
        ContextClassifier().fit(X, y, groups[:3])


def test_learned_model_keeps_perception_when_context_is_noise():
    """Context features of pure noise: the blend weight chosen out of fold stays low."""
    rng = np.random.default_rng(1)
    y = rng.integers(0, 2, 400)
    log_p = np.log(np.where(y[:, None] == np.arange(2), 0.9, 0.1))
    X = np.column_stack([log_p, rng.normal(size=(400, 5))])
    context = ContextClassifier().fit(X[:, 2:], y, rng.integers(0, 8, 400))
    alpha, losses = choose_blend_weight(log_p, np.log(context.cv_proba_), y)
    assert alpha <= 0.25 and losses[alpha] <= losses[1.0]


@pytest.mark.parametrize("name", list(MODELS))
def test_models_follow_the_estimator_contract(name):
    observer = BoxObserver()
    items = [observer(s) for s in synthetic_desks(4, 2)]
    model = make_model(name, **({"trees": 10} if name == "learned" else {}))  # a few trees do
    before = model.get_params()
    with pytest.raises(NotFittedError, match="not fitted"):
        model.predict(items[0])
    assert not [a for a in vars(model) if a.endswith("_")]  # nothing fitted in __init__
    assert model.fit(items) is model
    assert model.get_params() == before  # fit changes no parameter
    P = model.predict_proba(items[0])
    assert P.shape == (len(items[0].scene), len(model.classes_))
    np.testing.assert_allclose(P.sum(axis=1), 1.0)
    labels = model.predict(items[0])
    assert list(labels) == [model.classes_[i] for i in np.argmax(P, axis=1)]
    twin = clone(model).fit(items)  # same parameters, same data: same model
    np.testing.assert_array_equal(twin.predict_proba(items[1]), model.predict_proba(items[1]))
    assert make_model(name, **before).get_params() == before


def test_learned_model_needs_three_desks_for_context():
    observer = BoxObserver()
    items = [observer(s) for s in synthetic_desks(4, 2)]
    model = LearnedModel(trees=0).fit(items)  # the regression's context; trees not tested here
    assert model.context_ is not None and "logistic" in model.describe()["context"]
    assert 0.0 <= model.alpha_ <= 1.0 and model.alpha_ in model.cv_blend_log_loss_
    one_desk = LearnedModel(trees=0).fit(items[:2])
    assert one_desk.context_ is None and one_desk.describe()["context"].startswith("none")
    result = one_desk.recognise(items[3])
    np.testing.assert_allclose(result.after, result.before, rtol=1e-12)
    assert np.all(result.before > 0)  # the uniform mix: nothing is impossible
    fixed = LearnedModel(alpha=0.0, trees=0).fit(items)
    result = fixed.recognise(items[3])
    np.testing.assert_allclose(result.after, result.before / result.before.sum(1, keepdims=True))
    with pytest.raises(ValueError, match="alpha"):
        LearnedModel(alpha=2).fit(items)


def test_paper_model_uses_the_papers_relations_and_eq1():
    observer = BoxObserver()
    items = [observer(s) for s in synthetic_desks(3, 2)]
    model = PaperModel().fit(items)
    assert model.knowledge_.relation_params_.projective_scale == "reference"
    assert model.perception_.combination == "mean"
    assert model.classes_ == observer.classes
    with pytest.raises(ValueError, match="unknown model"):
        make_model("best")


def test_paper_model_rerank_moves_an_ambiguous_object_toward_its_place():
    """The paper's example: a thing right of a keyboard is more likely a mouse than a mug."""
    observer = BoxObserver()
    model = PaperModel().fit([observer(s) for s in synthetic_desks(4, 3)])
    classes = model.classes_
    keyboard = SceneObject.from_yaw("kb", "Keyboard", [0.8, 0.25, 0.015], 0.0, [0.45, 0.15, 0.03])
    thing = SceneObject.from_yaw("t", None, [1.15, 0.25, 0.03], 0.0, [0.1, 0.08, 0.06])
    table = SceneObject("table", "Table", [0.8, 0.4, 0.0], np.eye(3), [1.6, 0.8, 0.0])
    scene = Scene("s", (table, keyboard, thing), default_viewpoint(table))
    P = np.full((3, len(classes)), 1e-3)
    P[0, classes.index("Table")] = P[1, classes.index("Keyboard")] = 1.0
    P[2, classes.index("Mouse")] = P[2, classes.index("Mug")] = 0.5
    after = model.rerank(scene, P)
    assert after[2, classes.index("Mouse")] > after[2, classes.index("Mug")]
    lonely = Scene("alone", (thing,), default_viewpoint())
    np.testing.assert_allclose(model.rerank(lonely, P[2:]), P[2:] / P[2:].sum())
