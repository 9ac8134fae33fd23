"""Joint labelling (pqsr.context.joint) and the metric model (pqsr.models.metric): scores by hand,
the search methods against every labelling, determinism, and the model's mixtures and file."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from conftest import synthetic_desks

from pqsr.context.joint import (
    anneal,
    conditionals,
    exact,
    icm,
    label_scene,
    scene_score,
    symmetric,
)
from pqsr.models.metric import MetricModel, Mixture, pair_offsets
from pqsr.perception.front_ends import BoxObserver


def _problem(seed: int, k: int = 5, n_classes: int = 3):
    rng = np.random.default_rng(seed)
    unary = np.log(rng.dirichlet(np.ones(n_classes), size=k))
    return unary, symmetric(rng.normal(0, 1.0, (k, k, n_classes, n_classes)))


def _brute_force(unary, pairwise):
    k, n_classes = unary.shape
    every = [np.array(c) for c in itertools.product(range(n_classes), repeat=k)]
    return max(every, key=lambda labels: scene_score(labels, unary, pairwise))


def test_scene_score_by_hand():
    unary = np.log([[0.6, 0.4], [0.5, 0.5], [0.9, 0.1]])
    raw = np.zeros((3, 3, 2, 2))
    raw[0, 1, 1, 1] = 1.0  # objects 0 and 1 both class 1: +1
    raw[2, 0, 0, 1] = 0.5  # object 2 class 0 with object 0 class 1: +0.5
    W = symmetric(raw)
    assert np.allclose(W[1, 0, 1, 1], 1.0) and np.allclose(W[0, 2, 1, 0], 0.5)
    labels = np.array([1, 1, 0])
    expected = np.log(0.4) + np.log(0.5) + np.log(0.9) + 1.0 + 0.5
    assert scene_score(labels, unary, W) == pytest.approx(expected)
    # Object 1's conditional given the others: class 1 gains 1 from object 0.
    c = conditionals(labels, unary, W)
    assert c[1, 1] / c[1, 0] == pytest.approx(np.e)
    np.testing.assert_allclose(c.sum(axis=1), 1.0)


@pytest.mark.parametrize("seed", range(12))
def test_exact_is_the_best_labelling_and_the_searches_never_beat_it(seed):
    unary, W = _problem(seed)
    best = _brute_force(unary, W)
    top = scene_score(best, unary, W)
    assert scene_score(exact(unary, W), unary, W) == pytest.approx(top)
    found = [scene_score(f(unary, W), unary, W) for f in (icm, anneal)]
    assert all(s <= top + 1e-9 for s in found)
    start = np.argmax(unary, axis=1)
    assert found[0] >= scene_score(start, unary, W) - 1e-12  # icm only climbs


def test_annealing_finds_the_optimum_of_small_scenes_and_repeats_itself():
    hits = 0
    for seed in range(30):
        unary, W = _problem(100 + seed, k=6)
        best = scene_score(_brute_force(unary, W), unary, W)
        hits += scene_score(anneal(unary, W, seed=seed), unary, W) >= best - 1e-9
    assert hits >= 29  # annealing reaches the optimum nearly always
    unary, W = _problem(7, k=30, n_classes=6)
    np.testing.assert_array_equal(anneal(unary, W, seed=3), anneal(unary, W, seed=3))


def test_label_scene_picks_a_method_and_refuses_an_unknown_one():
    unary, W = _problem(1, k=4)
    assert label_scene(unary, W, "exact")[1] == "exact"
    big_unary, big_W = _problem(2, k=12, n_classes=6)  # 6^12 labellings: annealed
    assert label_scene(big_unary, big_W, "exact")[1] == "anneal"
    labels, used = label_scene(unary, W, "none")
    assert used == "none" and np.array_equal(labels, np.argmax(unary, axis=1))
    with pytest.raises(ValueError, match="unknown joint labelling 'greedy'"):
        label_scene(unary, W, "greedy")
    assert label_scene(np.zeros((0, 3)), np.zeros((0, 0, 3, 3)), "anneal")[0].shape == (0,)


def test_a_mixtures_density_by_hand():
    one = Mixture(np.array([1.0]), np.zeros((1, 3)), np.eye(3)[None] * 0.04)
    # A 3-D Gaussian of sd 0.2 at the origin: log p(0) = -1.5 log(2 pi) - 3 log 0.2.
    assert one.log_density(np.zeros(3)) == pytest.approx(-1.5 * np.log(2 * np.pi) - 3 * np.log(0.2))
    x = np.array([0.2, 0.0, 0.0])  # one sd away: half a nat less
    assert one.log_density(x) == pytest.approx(one.log_density(np.zeros(3)) - 0.5)
    two = Mixture(
        np.array([1.0, 1.0]), np.array([[0.0, 0, 0], [1.0, 0, 0]]), np.stack([np.eye(3) * 0.04] * 2)
    )
    assert two.log_density(np.zeros(3)) == pytest.approx(
        np.log(
            0.5 * np.exp(one.log_density(np.zeros(3)))
            + 0.5 * np.exp(one.log_density(np.array([-1.0, 0, 0])))
        )
    )
    with pytest.raises(ValueError, match="positive definite"):
        Mixture(np.array([1.0]), np.zeros((1, 3)), -np.eye(3)[None])


def test_bic_takes_two_components_for_two_clusters_and_one_for_one():
    rng = np.random.default_rng(0)
    two = np.vstack([rng.normal(0, 0.02, (200, 3)), rng.normal([0.5, 0, 0], 0.02, (200, 3))])
    assert len(Mixture.fit(two, 3, 8, 0).weights) == 2
    assert len(Mixture.fit(rng.normal(0, 0.02, (300, 3)), 3, 8, 0).weights) == 1


def test_pair_offsets_are_centre_differences_and_turn_with_the_table():
    scene = synthetic_desks(1, 1)[0]
    x = pair_offsets(scene)
    i, j = 1, 2
    np.testing.assert_allclose(x[i, j], scene.objects[j].centre - scene.objects[i].centre)
    np.testing.assert_allclose(x, -x.transpose(1, 0, 2))


@pytest.fixture(scope="module")
def fitted():
    observer = BoxObserver()
    train = [observer(s) for s in synthetic_desks(6, 2)]
    return observer, train, MetricModel().fit(train)


def test_the_metric_model_fits_labels_and_keeps_its_file(fitted, tmp_path):
    from pqsr.models.registry import load_model, save_model

    _, train, model = fitted
    assert model.pairs_ and model.weight_ in model.weight_grid
    assert np.allclose(model.pmi_, model.pmi_.T)
    item = train[0]
    recognition = model.recognise(item)
    np.testing.assert_allclose(recognition.after.sum(axis=1), 1.0)
    scores = model.pair_scores(item.scene)
    k = len(item.scene)
    assert scores.shape == (k, k, len(model.classes_), len(model.classes_))
    assert np.all(scores[np.arange(k), np.arange(k)] == 0)
    assert np.all(scores >= np.log(model.background) + model.pmi_.min() / 2 - 1e-9)
    save_model(model, tmp_path / "m.json")
    again = load_model(tmp_path / "m.json")
    np.testing.assert_allclose(again.recognise(item).after, recognition.after)
    alone = MetricModel(joint="none").fit(train)
    assert alone.recognise(item).after.shape == recognition.after.shape


def test_joint_labelling_is_invariant_to_the_order_of_the_objects(fitted):
    """Listing a scene's objects in another order relabels them, nothing more (the exact
    search; annealing's proposals follow the order)."""
    _, train, _ = fitted
    item = train[1]
    model = MetricModel(joint="exact").fit(train)
    order = np.random.default_rng(0).permutation(len(item.scene))
    P = model.perceive(item)
    moved = item.scene.replace(objects=[item.scene.objects[i] for i in order])
    labels, after = model.label_jointly(item.scene, P)
    labels_moved, after_moved = model.label_jointly(moved, P[order])
    np.testing.assert_array_equal(labels_moved, labels[order])
    np.testing.assert_allclose(after_moved, after[order], atol=1e-9)


def test_the_metric_model_says_where_a_missing_mouse_is(fitted):
    """Mice stand near (1.15, 0.25) on these desks: with the mouse taken away, the most
    likely cell is within 15 cm of where it stood."""
    _, _, model = fitted
    scene = synthetic_desks(1, 1, seed=5)[0]
    mouse = next(o for o in scene.objects if o.label == "Mouse")
    rest = scene.replace(objects=[o for o in scene.objects if o.label != "Mouse"])
    found = model.where(rest, "Mouse")
    assert np.isclose(found.density.sum(), 1.0) and np.all(np.isfinite(found.density))
    row, column = np.unravel_index(np.argmax(found.density), found.density.shape)
    assert np.hypot(found.x[column] - mouse.centre[0], found.y[row] - mouse.centre[1]) < 0.15


def _local_of(W):
    """A context function of the others' labels, from a pairwise table (k, k, C, C)."""

    def local(labels):
        k = len(labels)
        return W[:, np.arange(k), :, labels].sum(axis=0)

    return local


@pytest.mark.parametrize("seed", range(6))
def test_the_searches_through_a_context_function_match_the_table_ones(seed):
    from pqsr.context.joint import icm_local, label_scene_local

    unary, W = _problem(seed, k=4)
    local = _local_of(W)
    np.testing.assert_array_equal(icm_local(unary, local), icm(unary, W))
    exact_labels, used = label_scene_local(unary, local, "exact")
    assert used == "exact"
    assert scene_score(exact_labels, unary, W) == pytest.approx(
        scene_score(exact(unary, W), unary, W)
    )
    annealed, used = label_scene_local(unary, local, "anneal", seed=seed)
    assert (
        used == "anneal"
        and scene_score(annealed, unary, W) >= scene_score(icm(unary, W), unary, W) - 2.0
    )  # a local maximum, seldom far from ICM's
    big_unary, big_W = _problem(seed, k=6, n_classes=6)  # 6^6 labellings: annealed
    assert label_scene_local(big_unary, _local_of(big_W), "exact")[1] == "anneal"


@pytest.mark.parametrize("name", ["paper", "learned"])
@pytest.mark.parametrize("joint", ["icm", "anneal", "exact"])
def test_every_model_labels_a_scene_jointly(name, joint):
    from pqsr.models.registry import make_model

    observer = BoxObserver()
    train = [observer(s) for s in synthetic_desks(4, 2)]
    small = {"trees": 0} if name == "learned" else {}  # the trees are not what is tested
    model = make_model(name, joint=joint, **small).fit(train)
    item = train[0]
    recognition = model.recognise(item)
    np.testing.assert_allclose(recognition.after.sum(axis=1), 1.0)
    labels, after = model.label_jointly(item.scene, model.perceive(item))
    np.testing.assert_array_equal(np.argmax(after, axis=1), labels)  # a local maximum
    again = make_model(name, joint=joint, **small).fit(train).recognise(item)
    np.testing.assert_array_equal(again.after, recognition.after)  # seeded
    with pytest.raises(ValueError, match="joint must be one of"):
        make_model(name, joint="greedy").fit(train)
