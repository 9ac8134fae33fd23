"""The learned context model (pqsr.context) and the models built on it (pqsr.models)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import synthetic_desks

from pqsr.context import ContextClassifier, context_features, feature_names
from pqsr.evaluation import EvaluationSettings, observe
from pqsr.models import LearnedModel, PaperModel, make_model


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


def _toy(n=400, seed=0):
    """Perception is useless (uniform); a context feature tells the class."""
    rng = np.random.default_rng(seed)
    y = rng.integers(0, 2, n)
    log_p = np.full((n, 2), np.log(0.5))
    signal = np.where(y == 1, 1.0, -1.0) + rng.normal(0, 0.5, n)
    return np.column_stack([log_p, signal]), y, rng.integers(0, 8, n)


def test_context_classifier_learns_and_chooses_on_training_data():
    X, y, groups = _toy()
    model = ContextClassifier().fit(X, y, groups)
    assert model.C_ in model.C_grid and set(model.cv_log_loss_) == set(model.C_grid)
    assert model.alpha_ == 1.0  # perception knows nothing, so context takes all the weight
    P = model.predict_proba(X)
    np.testing.assert_allclose(P.sum(axis=1), 1.0)
    assert np.mean(np.argmax(P, axis=1) == y) > 0.95


def test_context_classifier_keeps_perception_when_context_is_noise():
    rng = np.random.default_rng(1)
    y = rng.integers(0, 2, 400)
    p = np.where(y[:, None] == np.arange(2), 0.9, 0.1)  # perception is right and confident
    X = np.column_stack([np.log(p), rng.normal(size=(400, 5))])
    model = ContextClassifier().fit(X, y, rng.integers(0, 8, 400))
    losses = model.cv_blend_log_loss_
    assert losses[model.alpha_] == min(losses.values())  # chosen on held-out training folds
    assert np.mean(np.argmax(model.predict_proba(X), axis=1) == y) == 1.0


def test_context_classifier_contract_and_errors():
    X, y, groups = _toy(100)
    fixed = ContextClassifier(C=0.1, alpha=0.5)
    assert fixed.fit(X, y, groups) is fixed and fixed.C_ == 0.1 and fixed.alpha_ == 0.5
    again = ContextClassifier(C=0.1, alpha=0.5).fit(X, y, groups)
    np.testing.assert_array_equal(again.predict_proba(X), fixed.predict_proba(X))
    wider = ContextClassifier(C=0.1, alpha=0.5).fit(
        np.column_stack([X[:, :2], np.full(len(X), np.log(1e-6)), X[:, 2:]]), y, groups, n_classes=3
    )
    assert wider.predict_proba(np.column_stack([X[:, :2], np.full(len(X), np.log(1e-6)),
                                                X[:, 2:]]))[:, 2].max() < 1e-4  # fmt: skip
    with pytest.raises(ValueError, match="C must be positive"):
        ContextClassifier(C=-1).fit(X, y)
    with pytest.raises(ValueError, match="alpha"):
        ContextClassifier(alpha=2).fit(X, y)
    with pytest.raises(RuntimeError, match="not fitted"):
        ContextClassifier().predict_proba(X)


def test_learned_model_needs_three_desks_for_context():
    settings = EvaluationSettings()
    items = [observe(s, settings) for s in synthetic_desks(4, 2)]
    model = LearnedModel(settings.classes).fit(items)
    assert model.context_ is not None and "logistic" in model.describe()["context"]
    result = model.predict(items[0])
    np.testing.assert_allclose(result.after.sum(axis=1), 1.0)
    one_desk = LearnedModel(settings.classes).fit(items[:2])
    assert one_desk.context_ is None and one_desk.describe()["context"].startswith("none")
    result = one_desk.predict(items[3])
    np.testing.assert_allclose(result.after, result.before, rtol=1e-12)
    assert np.all(result.before > 0)  # the uniform mix: nothing is impossible


def test_paper_model_is_the_paper():
    model = make_model("paper", ("Table", "Keyboard", "Monitor", "Mouse", "Mug", "Phone"))
    assert isinstance(model, PaperModel)
    assert model.relation_params.projective_scale == "reference"
    settings = EvaluationSettings()
    items = [observe(s, settings) for s in synthetic_desks(3, 2)]
    model.fit(items)
    assert model.perception_.combination == "mean"
    result = model.predict(items[0])
    np.testing.assert_allclose(result.after, model.knowledge_.rerank(items[0].scene, result.before))
    with pytest.raises(ValueError, match="unknown model"):
        make_model("best", settings.classes)
