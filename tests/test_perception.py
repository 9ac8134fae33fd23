"""The Eq. 1 classifier and the box front end."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import box, scene_of, synthetic_desks
from scipy.stats import norm
from sklearn.exceptions import NotFittedError

from pqsr.errors import KnowledgeFileError
from pqsr.perception.classifier import MIXTURE_REG, FeatureClassifier
from pqsr.perception.features import BOX_FEATURES, box_features

# Two classes, two features, modelled without logarithms and with equal priors:
#   A: feature 1 in {0, 2} (mean 1, var 1), feature 2 in {0, 2} (mean 1, var 1)
#   B: feature 1 in {2, 4} (mean 3, var 1), feature 2 in {4, 6} (mean 5, var 1)
X = np.array([[0.0, 0.0], [2.0, 2.0], [2.0, 4.0], [4.0, 6.0]])
Y = ["A", "A", "B", "B"]


def model(**kwargs) -> FeatureClassifier:
    defaults = {"log_features": False, "priors": "uniform", "weights": [1.0, 3.0]}
    return FeatureClassifier(**{**defaults, **kwargs}).fit(X, Y)


def test_eq1_weighted_mean_of_posteriors_by_hand():
    # At x = (2, 2): feature 1 is equally likely under A and B (P(A | x1) = 0.5);
    # feature 2 gives P(A | x2) = N(2; 1, 1) / (N(2; 1, 1) + N(2; 5, 1)) = 1 / (1 + e^-4).
    p2 = norm.pdf(2, 1, 1) / (norm.pdf(2, 1, 1) + norm.pdf(2, 5, 1))
    assert p2 == pytest.approx(1 / (1 + np.exp(-4)))
    expected = (1 * 0.5 + 3 * p2) / 4  # 0.8615
    P = model().predict_proba(np.array([[2.0, 2.0]]))
    np.testing.assert_allclose(P, [[expected, 1 - expected]])


def test_product_combination_by_hand():
    # Weights normalised to (0.25, 0.75), times 2 features: exponents (0.5, 1.5).
    # log p(A) - log p(B) = 0.5 * 0 + 1.5 * (-0.5 + 4.5) = 6.
    P = model(combination="product").predict_proba(np.array([[2.0, 2.0]]))
    np.testing.assert_allclose(P[0, 0], 1 / (1 + np.exp(-6)))


def test_fitted_weights_favour_informative_features():
    rng = np.random.default_rng(0)
    y = np.repeat(["A", "B"], 200)
    informative = np.where(y == "A", 1.0, 3.0) + rng.normal(0, 0.3, 400)
    noise = rng.normal(2.0, 1.0, 400)
    clf = FeatureClassifier(log_features=False).fit(np.column_stack([informative, noise]), y)
    assert clf.weights_[0] > 10 * clf.weights_[1]
    assert clf.weights_.sum() == pytest.approx(1.0)


def test_estimator_contract():
    clf = FeatureClassifier()
    assert clf.fit(X + 1, Y) is clf
    P = clf.predict_proba(X + 1)
    np.testing.assert_allclose(P.sum(axis=1), 1.0)
    np.testing.assert_allclose(np.exp(clf.predict_log_proba(X + 1)), P)
    assert clf.predict(X + 1).tolist() == Y
    assert clf.get_params()["combination"] == "mean"
    np.testing.assert_array_equal(FeatureClassifier().fit(X + 1, Y).predict_proba(X + 1), P)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"combination": "max"}, "combination"),
        ({"priors": "flat"}, "priors"),
        ({"weights": [1.0]}, "weights must be 2 non-negative numbers"),
        ({"weights": "best"}, "weights must be"),
        ({"var_floor": 0}, "var_floor"),
        ({"combination": "mixture", "max_components": 0}, "max_components"),
    ],
)
def test_bad_parameters_raise(kwargs, message):
    with pytest.raises(ValueError, match=message):
        FeatureClassifier(**kwargs).fit(X, Y)


def test_bad_input_raises():
    with pytest.raises(ValueError, match="inconsistent numbers of samples"):
        FeatureClassifier().fit(X, Y[:2])
    with pytest.raises(ValueError, match="NaN"):
        FeatureClassifier().fit(np.array([[np.nan, 1.0]]), ["A"])
    with pytest.raises(NotFittedError, match="not fitted"):
        FeatureClassifier().predict_proba(X)
    with pytest.raises(ValueError, match="expecting 2 features"):
        model().predict_proba(np.ones((1, 3)))


@pytest.mark.parametrize("combination", ["mean", "product", "multivariate", "mixture"])
def test_save_load_round_trip_and_damaged_files(tmp_path, combination):
    clf = FeatureClassifier(combination=combination).fit(X, Y)
    path = tmp_path / "p.json"
    clf.save(path, ["size", "height"])
    loaded, features = FeatureClassifier.load(path)
    assert features == ["size", "height"] and loaded.get_params() == clf.get_params()
    np.testing.assert_array_equal(loaded.predict_proba(X), clf.predict_proba(X))
    document = json.loads(path.read_text())
    for edit, message in (
        ({"format_version": 2}, "format version 2"),
        ({"format_version": True}, "format version True"),
        ({"format": "other"}, "not a pqsr perception file"),
        ({"theta": [[1.0]]}, "'theta' must be finite with shape"),
        ({"var": [[0.0, 1.0]] * 2}, "'var' must be in"),
        ({"class_prior": [-0.5, 1.5]}, "'class_prior' must be >= 0"),
        ({"params": {**document["params"], "combination": "median"}}, "combination must be"),
        ({"params": {**document["params"], "weights": [1.0, -1.0]}}, "weights must be finite"),
    ):
        path.write_text(json.dumps({**document, **edit}))
        with pytest.raises(KnowledgeFileError, match=message) as caught:
            FeatureClassifier.load(path)
        assert str(path) in str(caught.value)
    with pytest.raises(ValueError, match="3 feature names for 2 features"):
        clf.to_dict(["a", "b", "c"])
    if combination == "mixture":
        one = document["mixtures"][0]
        for edit, message in (
            ({"mixtures": document["mixtures"][:1]}, "one mixture for each of 2 classes"),
            ({"mixtures": [{**one, "weights": [0.5]}, one]}, "sum to 1"),
            ({"mixtures": [{**one, "covariances": [[[1.0, 2.0], [0.0, 1.0]]]}, one]}, "symmetric"),
            (
                {"mixtures": [{**one, "covariances": [[[1.0, 2.0], [2.0, 1.0]]]}, one]},
                "inconsistent perception file",
            ),  # not positive definite
            ({"mixtures": [{**one, "means": [[1e300, 0.0]]}, one]}, "within"),
            (
                {"mixtures": [{**one, "means": [[0.0, 0.0]] * 4, "weights": [0.25] * 4}, one]},
                "1 to 3 components",
            ),
        ):
            path.write_text(json.dumps({**document, **edit}))
            with pytest.raises(KnowledgeFileError, match=message):
                FeatureClassifier.load(path)


def test_mixture_perception_by_hand_and_by_bic():
    rng = np.random.default_rng(0)
    # class A has two shapes far apart, class B one between them
    a = np.vstack([rng.normal(0.0, 0.05, (40, 2)), rng.normal(2.0, 0.05, (40, 2))])
    b = rng.normal(1.0, 0.05, (40, 2))
    X = np.exp(np.vstack([a, b]))  # the features are modelled on their logarithms
    y = ["A"] * 80 + ["B"] * 40
    mixture = FeatureClassifier(combination="mixture").fit(X, y)
    assert [len(w) for w, *_ in mixture.mixtures_] == [2, 1]  # BIC: two shapes, one
    single = FeatureClassifier(combination="multivariate").fit(X, y)
    test = np.exp(np.array([[0.0, 0.0], [2.0, 2.0], [1.0, 1.0]]))
    assert mixture.predict(test).tolist() == ["A", "A", "B"]
    # one wide Gaussian for A is surer of nothing: less sure of A at both of A's shapes
    assert np.all(single.predict_proba(test[:2])[:, 0] < mixture.predict_proba(test[:2])[:, 0])
    # by hand: log p(z | A) = log sum_m w_m N(z; mu_m, Sigma_m)
    from scipy.stats import multivariate_normal

    weights, means, covariances, _ = mixture.mixtures_[0]
    z = np.log(test[2])
    expected = np.log(
        sum(
            w * multivariate_normal(mu, cov).pdf(z)
            for w, mu, cov in zip(weights, means, covariances, strict=True)
        )
    )
    assert mixture.log_likelihood(test[2:])[0, 0] == pytest.approx(expected)
    again = FeatureClassifier(combination="mixture").fit(X, y)
    np.testing.assert_array_equal(again.predict_proba(test), mixture.predict_proba(test))


def test_mixture_components_shrink_toward_the_pooled_covariance_by_hand():
    rng = np.random.default_rng(1)
    Z = np.vstack([rng.normal(0.0, [0.3, 0.1], (20, 2)), rng.normal(1.0, 0.2, (5, 2))])
    y = ["big"] * 20 + ["small"] * 5  # under 2 * 15 objects each: one component, shrunk
    tau = 10.0
    fitted = FeatureClassifier(combination="mixture", shrinkage=tau).fit(np.exp(Z), y)
    centre, spread = Z.mean(axis=0), Z.std(axis=0)
    S = (Z - centre) / spread
    own = {c: S[np.array(y) == c] for c in ("big", "small")}
    # one component: its own (biased) covariance plus MIXTURE_REG on the diagonal
    cov = {c: np.cov(v.T, bias=True) + MIXTURE_REG * np.eye(2) for c, v in own.items()}
    pooled = (20 * cov["big"] + 5 * cov["small"]) / 25
    for index, (c, n) in enumerate((("big", 20), ("small", 5))):
        expected = (n * cov[c] + tau * pooled) / (n + tau) * np.outer(spread, spread)
        weights, means, covariances, _ = fitted.mixtures_[index]
        np.testing.assert_allclose(weights, [1.0])
        np.testing.assert_allclose(means[0], Z[np.array(y) == c].mean(axis=0), atol=1e-9)
        np.testing.assert_allclose(covariances[0], expected, rtol=1e-6, atol=1e-9)
    # no shrinkage: each class its own shape; a great deal: every class the pooled one
    alone = FeatureClassifier(combination="mixture", shrinkage=0.0).fit(np.exp(Z), y)
    np.testing.assert_allclose(
        alone.mixtures_[1][2][0], cov["small"] * np.outer(spread, spread), rtol=1e-6
    )
    same = FeatureClassifier(combination="mixture", shrinkage=1e9).fit(np.exp(Z), y)
    np.testing.assert_allclose(same.mixtures_[0][2], same.mixtures_[1][2], rtol=1e-6)
    # a class of 2 * 15 objects or more keeps the covariances its mixture found
    Z = np.vstack([Z, rng.normal(0.0, [0.3, 0.1], (10, 2))])
    y = ["big"] * 20 + ["small"] * 5 + ["big"] * 10
    big = FeatureClassifier(combination="mixture", shrinkage=tau).fit(np.exp(Z), y)
    loose = FeatureClassifier(combination="mixture", shrinkage=0.0).fit(np.exp(Z), y)
    np.testing.assert_array_equal(big.mixtures_[0][2], loose.mixtures_[0][2])
    assert not np.allclose(big.mixtures_[1][2], loose.mixtures_[1][2])


def test_probabilities_for_reorders_and_pads_columns():
    clf = model()
    P = clf.predict_proba(X)
    Q = clf.probabilities_for(X, ["B", "C", "A"])
    np.testing.assert_array_equal(Q[:, [2, 0]], P)
    assert np.all(Q[:, 1] == 0)
    with pytest.raises(ValueError, match=r"classes B of the perception model are not among A$"):
        clf.probabilities_for(X, ["A"])


def test_box_features_exact_without_noise():
    mug = box("m", "Mug", [0.0, 0.0, 0.06], [0.08, 0.1, 0.1])
    table = box("t", "Table", [0.0, 0.0, 0.01], [1.0, 0.5, 0.0])  # top at z = 0.01
    X = box_features(scene_of(table, mug), noise=0.0)
    assert X.shape == (2, len(BOX_FEATURES))
    np.testing.assert_allclose(X[1], [0.1, 0.08, 0.1, 0.008, 0.0008, 0.1])
    np.testing.assert_allclose(X[0], [1.0, 0.5, 1e-3, 0.5, 0.5e-3, 1e-3])  # thickness floored


def test_box_features_noise_is_seeded_and_has_the_given_spread():
    scenes = synthetic_desks(2, 2)
    a = box_features(scenes[0], 0.01, 7)
    np.testing.assert_array_equal(a, box_features(scenes[0], 0.01, 7))
    assert not np.array_equal(a, box_features(scenes[0], 0.01, 8))
    assert not np.array_equal(a, box_features(scenes[1], 0.01, 7))  # seeded per scene too
    big = scene_of(*[box(f"o{i}", "A", [0, 0, 0.5], [0.5, 0.5, 1.0]) for i in range(2000)])
    exact = box_features(big, 0.0)
    noisy = box_features(big, 0.02, 1)
    assert np.std(noisy[:, 2] - exact[:, 2]) == pytest.approx(0.02, rel=0.1)
    with pytest.raises(ValueError, match="noise"):
        box_features(big, -1.0)
