"""Relations (Eq. 8-14): hand-computed values on each side of every threshold, and properties."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import box, moved, random_scene, rigid_motion, scene_of
from hypothesis import given, settings
from hypothesis import strategies as st

from pqsr import RELATION_NAMES, RelationParams, Viewpoint, relation_values
from pqsr.core.scene import Scene, SceneObject, default_viewpoint
from pqsr.relations import qualitative
from pqsr.relations.pairs import Bounds, outer
from pqsr.relations.qualitative import (
    RELATIONS,
    Boxes,
    compute_relations,
    normalise,
    spatial_order,
    weighted_relations,
)

PAPER = RelationParams.paper()


def value(scene, name, t, s, **params):
    return float(relation_values(scene, **params)[name][t, s])


def test_registry_order_and_kinds():
    assert RELATION_NAMES == ("near", "above", "on", "leftOf", "rightOf", "behind", "inFrontOf")
    assert [RELATIONS[n].kind for n in RELATION_NAMES] == ["binary"] * 3 + ["projective"] * 4


def test_normalise_eq8_edges():
    v = np.array([[0.0, 0.0, 1.0, -0.1], [0.4, 0.0, 1.0000001, 0.0], [0, 0, 0, 0], [0, 0, 0, 0]])
    holds = np.ones_like(v, dtype=bool)
    holds[1, 0] = False
    out = normalise(v, holds)
    assert out[0, 1] == 1.0  # v = 0 -> 1
    assert out[0, 2] == 0.0  # v = 1 -> 0
    assert out[0, 3] == 0.0  # v < 0 -> 0
    assert out[1, 2] == 0.0  # v > 1 -> 0
    assert out[1, 0] == 0.0  # condition fails -> 0, not 1 - v


# Two boxes on a table, seen by the default viewer (looking along +y, its left is world -x):
# A: centre (0, 0, 0.05), extents (0.2, 0.1, 0.1), area 0.02
# B: centre (0.3, 0.4, 0.05), extents (0.4, 0.2, 0.1), area 0.08
# |A - B| = 0.5, combined area 0.1, sqrt(0.1 / 2) = 0.2236068
A = box("A", None, [0.0, 0.0, 0.05], [0.2, 0.1, 0.1])
B = box("B", None, [0.3, 0.4, 0.05], [0.4, 0.2, 0.1])
AB = scene_of(A, B)


def test_near_scaled_by_hand():
    expected = 1 - 0.5 / (3 * np.sqrt(0.05))  # 0.2546440
    assert value(AB, "near", 0, 1) == pytest.approx(expected)
    assert value(AB, "near", 1, 0) == pytest.approx(expected)
    assert value(AB, "near", 0, 1, k_near=0.5 / np.sqrt(0.05)) == pytest.approx(0.0)  # v = 1
    assert value(AB, "near", 0, 1, k_near=2.0) == 0.0  # v = 1.118 > 1


def test_near_literal_is_zero_for_desk_objects_and_one_at_the_same_place():
    assert value(AB, "near", 0, 1, near_variant="literal") == 0.0  # v = 22.36
    close = scene_of(A, box("C", None, [0.001, 0.0, 0.05], [0.2, 0.1, 0.1]))
    # v = (0.001 / 0.04) / sqrt(0.02) = 0.1767767
    assert value(close, "near", 0, 1, near_variant="literal") == pytest.approx(
        1 - 0.025 / np.sqrt(0.02)
    )


def test_left_right_by_hand_both_scales():
    # Viewer y: A 0, B -0.3, so A is left of B by 0.3.
    assert value(AB, "leftOf", 0, 1) == pytest.approx(1 - 0.3 / (0.3 * 2))  # pair width 0.3
    assert value(AB, "rightOf", 1, 0) == pytest.approx(0.5)
    assert value(AB, "rightOf", 0, 1) == 0.0
    assert value(AB, "leftOf", 1, 0) == 0.0
    assert value(AB, "leftOf", 0, 1, params=PAPER) == pytest.approx(
        1 - 0.3 / (0.4 * 2)
    )  # s_w = 0.4
    assert value(AB, "rightOf", 1, 0, params=PAPER) == pytest.approx(1 - 0.3 / (0.2 * 2))


def test_behind_in_front_by_hand_and_threshold():
    # Viewer x: B is 0.4 farther than A.
    assert value(AB, "behind", 1, 0) == pytest.approx(1 - 0.4 / 0.6)
    assert value(AB, "inFrontOf", 0, 1) == pytest.approx(1 - 0.4 / 0.6)
    assert value(AB, "behind", 0, 1) == 0.0
    # Paper scale: behind(B, A) divides by A's width 0.2: v = 0.4 / 0.4 = 1 exactly -> 0.
    assert value(AB, "behind", 1, 0, params=PAPER) == 0.0
    assert value(AB, "behind", 1, 0, params=PAPER, xi=2.0 * 1.01) == pytest.approx(1 - 1 / 1.01)
    assert value(AB, "inFrontOf", 0, 1, params=PAPER) == pytest.approx(1 - 0.4 / 0.8)


def test_projective_side_thresholds():
    # Just inside and just outside xi widths: pair width 0.2, xi = 2 -> fades out at 0.4.
    ref = box("s", None, [0.0, 0.0, 0.05], [0.2, 0.2, 0.1])
    inside = scene_of(ref, box("t", None, [-0.39, 0.0, 0.05], [0.2, 0.2, 0.1]))
    outside = scene_of(ref, box("t", None, [-0.41, 0.0, 0.05], [0.2, 0.2, 0.1]))
    assert value(inside, "leftOf", 1, 0) == pytest.approx(0.025)
    assert value(outside, "leftOf", 1, 0) == 0.0
    level = scene_of(ref, box("t", None, [0.0, 0.0, 0.5], [0.2, 0.2, 0.1]))  # no separation
    for name in ("leftOf", "rightOf", "behind", "inFrontOf"):
        assert value(level, name, 1, 0) == 0.0


# A table top (plane patch, d = 0) and a cup standing on it.
TABLE = SceneObject("T", "Table", [0.0, 0.0, 0.0], np.eye(3), [1.0, 1.0, 0.0])
CUP = box("C", None, [0.1, 0.2, 0.05], [0.1, 0.1, 0.1])


def test_on_and_above_a_table_by_hand():
    scene = scene_of(TABLE, CUP)
    assert value(scene, "on", 1, 0) == pytest.approx(1 - 0.05 / 0.3)
    near = 1 - np.sqrt(0.0525) / (3 * np.sqrt(1.01 / 2))  # 0.8925236
    assert value(scene, "near", 1, 0) == pytest.approx(near)
    assert value(scene, "above", 1, 0) == pytest.approx(near)
    assert value(scene, "on", 0, 1) == 0.0  # the table is below the cup
    assert value(scene, "above", 0, 1) == 0.0


def test_on_thresholds_height_and_face():
    high = box("C", None, [0.1, 0.2, 0.31], [0.1, 0.1, 0.1])
    assert value(scene_of(TABLE, high), "on", 1, 0) == 0.0  # 0.31 > lambda
    assert value(scene_of(TABLE, high), "above", 1, 0) > 0.0  # still over the face
    edge_in = box("C", None, [0.5, 0.0, 0.05], [0.1, 0.1, 0.1])  # |x| = w / 2: inside
    edge_out = box("C", None, [0.5001, 0.0, 0.05], [0.1, 0.1, 0.1])
    assert value(scene_of(TABLE, edge_in), "on", 1, 0) == pytest.approx(1 - 0.05 / 0.3)
    assert value(scene_of(TABLE, edge_out), "on", 1, 0) == 0.0
    assert value(scene_of(TABLE, edge_out), "above", 1, 0) == 0.0


def test_on_a_thick_box_measures_from_its_top():
    base = box("S", None, [0.0, 0.0, 0.1], [0.4, 0.4, 0.2])  # top at z = 0.2
    resting = box("T", None, [0.0, 0.0, 0.25], [0.1, 0.1, 0.1])
    sunk = box("T", None, [0.0, 0.0, 0.15], [0.1, 0.1, 0.1])  # centre below the top face
    assert value(scene_of(base, resting), "on", 1, 0) == pytest.approx(1 - 0.05 / 0.3)
    assert value(scene_of(base, sunk), "on", 1, 0) == 0.0
    assert value(scene_of(base, sunk), "above", 1, 0) > 0.0  # higher than s_p = 0.1


def test_on_respects_the_reference_yaw():
    strip = box("S", None, [0.0, 0.0, 0.0], [0.4, 0.1, 0.0], yaw=np.pi / 2)  # long along world y
    along = box("T", None, [0.0, 0.15, 0.05], [0.05, 0.05, 0.1])
    across = box("T", None, [0.15, 0.0, 0.05], [0.05, 0.05, 0.1])
    assert value(scene_of(strip, along), "on", 1, 0) == pytest.approx(1 - 0.05 / 0.3)
    assert value(scene_of(strip, across), "on", 1, 0) == 0.0


def test_paper_mouse_right_of_keyboard():
    keyboard = box("kb", "Keyboard", [0.5, 0.3, 0.02], [0.45, 0.15, 0.04])
    mouse = box("m", "Mouse", [0.85, 0.3, 0.02], [0.06, 0.1, 0.04])
    scene = scene_of(keyboard, mouse)
    assert value(scene, "rightOf", 1, 0) > 0.0 and value(scene, "leftOf", 1, 0) == 0.0
    turned = scene.replace(viewpoint=Viewpoint([0.5, 2.0, 1.2], [0.0, -1.0, -0.5]))
    assert value(turned, "leftOf", 1, 0) == pytest.approx(value(scene, "rightOf", 1, 0))


def test_unknown_parameter_and_bad_values_raise():
    with pytest.raises(ValueError, match="unknown relation parameter"):
        relation_values(AB, lambda_=0.2)
    with pytest.raises(ValueError, match="xi must be in"):
        relation_values(AB, xi=0.0)
    with pytest.raises(ValueError, match="near_variant"):
        RelationParams(near_variant="loose")
    with pytest.raises(ValueError, match="unknown relation"):
        relation_values(AB, relations=["under"])


def test_selection_and_empty_scene():
    rv = relation_values(AB, relations=["behind", "near"])
    assert rv.names == ("behind", "near") and rv.values.shape == (2, 2, 2)
    with pytest.raises(KeyError, match="no relation"):
        rv["on"]
    assert relation_values(scene_of()).values.shape == (7, 0, 0)


# -- properties on random scenes --------------------------------------------------------

seeds = st.integers(0, 2**32 - 1)
sizes = st.integers(2, 9)
param_sets = st.sampled_from([RelationParams(), PAPER, RelationParams(near_variant="literal")])


@settings(max_examples=60, deadline=None)
@given(seed=seeds, k=sizes, params=param_sets)
def test_range_and_zero_diagonal(seed, k, params):
    values = relation_values(random_scene(seed, k), params=params).values
    assert values.shape == (7, k, k)
    assert np.all((values >= 0) & (values <= 1))
    assert np.all(values[:, np.arange(k), np.arange(k)] == 0)


@settings(max_examples=60, deadline=None)
@given(seed=seeds, k=sizes)
def test_mirror_pairs(seed, k):
    rv = relation_values(random_scene(seed, k))
    np.testing.assert_array_equal(rv["leftOf"], rv["rightOf"].T)
    np.testing.assert_array_equal(rv["behind"], rv["inFrontOf"].T)
    np.testing.assert_allclose(rv["near"], rv["near"].T)
    paper = relation_values(random_scene(seed, k), params=PAPER)
    # The paper's scale keeps the sides mirrored, though not the degrees:
    for a, b in (("leftOf", "rightOf"), ("behind", "inFrontOf")):
        assert not np.any((paper[a] > 0) & (paper[a].T > 0))  # never both ways
        assert not np.any((paper[a] > 0) & (paper[b] > 0))  # never both sides
    # With no fade-out the sides alone decide, and they mirror: t left of s <=> s right of t.
    sides = relation_values(random_scene(seed, k), params=RelationParams.paper(xi=1e9))
    for a, b in (("leftOf", "rightOf"), ("behind", "inFrontOf")):
        np.testing.assert_array_equal(sides[a] > 0, sides[b].T > 0)


@settings(max_examples=40, deadline=None)
@given(seed=seeds, k=sizes, motion=seeds)
def test_binary_relations_invariant_under_world_motion(seed, k, motion):
    scene = random_scene(seed, k)
    before = relation_values(scene)
    rotation, translation = rigid_motion(motion)
    after = relation_values(moved(scene, rotation, translation, move_viewer=False))
    for name in ("near", "above", "on"):
        np.testing.assert_allclose(after[name], before[name], atol=1e-9)
    # near and on are measured in the objects' own frames: any rotation keeps them.
    rotation, translation = rigid_motion(motion, full_3d=True)
    tilted = relation_values(moved(scene, rotation, translation, move_viewer=False))
    for name in ("near", "on"):
        np.testing.assert_allclose(tilted[name], before[name], atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(seed=seeds, k=sizes, motion=seeds, params=param_sets)
def test_projective_relations_invariant_under_world_and_viewer_motion(seed, k, motion, params):
    scene = random_scene(seed, k)
    rotation, translation = rigid_motion(motion)
    before = relation_values(scene, params=params)
    after = relation_values(moved(scene, rotation, translation, move_viewer=True), params=params)
    np.testing.assert_allclose(after.values, before.values, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(seed=seeds, k=sizes, order=seeds)
def test_permutation_equivariance(seed, k, order):
    scene = random_scene(seed, k)
    permutation = np.random.default_rng(order).permutation(k)
    shuffled = scene.replace(objects=[scene.objects[i] for i in permutation])
    before = relation_values(scene).values
    after = relation_values(shuffled).values
    np.testing.assert_allclose(after, before[:, permutation][:, :, permutation], rtol=0, atol=1e-12)


@settings(max_examples=20, deadline=None)
@given(seed=seeds, k=st.integers(3, 9))
def test_targets_against_other_references_match_the_scene_matrix(seed, k):
    scene = random_scene(seed, k)
    boxes = Boxes.of(scene)
    full = compute_relations(boxes, scene.viewpoint.rotation)
    rows, cols = [0, 2], [1, *range(3, k)]  # disjoint: no object faces itself
    part = compute_relations(
        boxes.take(rows), scene.viewpoint.rotation, references=boxes.take(cols)
    )
    np.testing.assert_allclose(part, full[:, rows][:, :, cols], rtol=0, atol=1e-12)


@settings(max_examples=20, deadline=None)
@given(seed=seeds, k=st.integers(2, 150), params=param_sets)
def test_weighted_relations_equal_the_product_with_the_full_tensor(seed, k, params):
    scene = random_scene(seed, k)
    boxes, view = Boxes.of(scene), scene.viewpoint.rotation
    weights = np.random.default_rng(seed).random((k, 4))
    expected = compute_relations(boxes, view, params) @ weights
    np.testing.assert_allclose(
        weighted_relations(boxes, view, weights, params), expected, rtol=1e-10, atol=1e-10
    )
    fast = weighted_relations(boxes, view, weights, params, dtype=np.float32)
    np.testing.assert_allclose(fast, expected, rtol=1e-4, atol=1e-4)


REFERENCE_SUMS = Path(__file__).parent / "data" / "relation_sums.npz"
REFERENCE_PARAMS = {
    "pair": RelationParams(),
    "paper": PAPER,
    "literal": RelationParams(near_variant="literal"),
}


@pytest.mark.parametrize("compiled", ["0", "1"])
@pytest.mark.parametrize("tile", [qualitative.TILE, 16, 7])
def test_tiled_sums_keep_the_values_of_the_blocked_code(tile, compiled, monkeypatch):
    """The sums the code before the tiles gave (commit b3879fa; tests/data/make_relation_sums.py
    wrote them), to 1e-12, whatever the tile: upright and tilted boxes, each reading, the tiles
    computed by numpy and (where numba is installed) by the compiled kernel."""
    monkeypatch.setattr(qualitative, "TILE", tile)
    monkeypatch.setenv("PQSR_COMPILED", compiled)
    stored = np.load(REFERENCE_SUMS)
    for key in stored.files:
        seed_, k_, pose, name = key.split("_")
        seed, k = int(seed_[4:]), int(k_[1:])
        scene = random_scene(seed, k)
        if pose == "tilted":
            scene = moved(scene, *rigid_motion(seed, full_3d=True), move_viewer=False)
        weights = np.random.default_rng(seed).random((k, 2))
        sums = weighted_relations(
            Boxes.of(scene), scene.viewpoint.rotation, weights, REFERENCE_PARAMS[name]
        )
        np.testing.assert_allclose(sums, stored[key], rtol=0, atol=1e-12, err_msg=key)


def spread_scene(seed: int, k: int, side: float) -> Scene:
    """k boxes scattered over a side x side floor (a robot's map): most pairs far apart."""
    rng = np.random.default_rng(seed)
    objects = []
    for i in range(k):
        extents = rng.uniform([0.03, 0.03, 0.01], [0.6, 0.4, 0.5])
        centre = [*rng.uniform(0, side, 2), extents[2] / 2 + rng.uniform(0, 0.3)]
        label = "AB"[i % 2]
        objects.append(SceneObject.from_yaw(f"o{i}", label, centre, rng.uniform(-3, 3), extents))
    return Scene(f"spread{seed}", tuple(objects), default_viewpoint())


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10**6), params=param_sets, tile=st.sampled_from([5, 9, 32]))
def test_tiles_skipped_far_apart_lose_nothing(seed, params, tile):
    """Tiles of objects far apart are skipped (the relations vanish there); the sums stay those
    of the whole tensor, in float64 to 1e-12 and in float32 to its precision."""
    scene = spread_scene(seed, 90, side=6.0)
    boxes, view = Boxes.of(scene), scene.viewpoint.rotation
    weights = np.random.default_rng(seed).random((90, 3))
    expected = compute_relations(boxes, view, params) @ weights
    old = qualitative.TILE
    try:
        qualitative.TILE = tile
        sums = weighted_relations(boxes, view, weights, params)
        fast = weighted_relations(boxes, view, weights, params, dtype=np.float32)
    finally:
        qualitative.TILE = old
    np.testing.assert_allclose(sums, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast, expected, rtol=1e-4, atol=1e-4)


@settings(max_examples=40, deadline=None)
@given(seed=seeds, shift=st.floats(0.0, 3.0), params=param_sets, full_3d=st.booleans())
def test_a_relation_said_to_vanish_between_two_groups_is_zero_there(seed, shift, params, full_3d):
    """Relation.vanishes is conservative: where it says a relation is 0 between two groups of
    boxes, every pair of them has it 0 (the groups drawn apart by a random shift)."""
    scene = random_scene(seed, 24)
    if full_3d:
        scene = moved(scene, *rigid_motion(seed, full_3d=True), move_viewer=False)
    boxes, view = Boxes.of(scene), scene.viewpoint.rotation
    first, second = boxes.take(np.arange(12)), boxes.take(np.arange(12, 24))
    direction = np.random.default_rng(seed).normal(size=3)
    second = second._replace(centres=second.centres + shift * direction / np.linalg.norm(direction))
    bounds = [Bounds.of(group, view, params) for group in (first, second)]
    values = compute_relations(first, view, params, references=second)
    for r, name in enumerate(RELATION_NAMES):
        vanishes = RELATIONS[name].vanishes
        if vanishes is not None and vanishes(bounds[0], bounds[1], params, 0.0):
            assert np.all(values[r] == 0), name


def test_far_groups_vanish_and_near_ones_do_not():
    """The tests skip what they can: two tables 5 m apart share no binary relation, one 1.5 m
    ahead is in front and not behind; one table's halves share all."""
    scene = spread_scene(0, 40, side=1.0)
    boxes, view = Boxes.of(scene), scene.viewpoint.rotation
    params = RelationParams()
    near_half = Bounds.of(boxes.take(np.arange(20)), view, params)
    other_half = Bounds.of(boxes.take(np.arange(20, 40)), view, params)
    far = Bounds.of(boxes._replace(centres=boxes.centres + np.array([0.0, 5.0, 0.0])), view, params)
    here = Bounds.of(boxes, view, params)
    for name in ("near", "above", "on"):
        assert RELATIONS[name].vanishes(here, far, params, 0.0)
        assert not RELATIONS[name].vanishes(near_half, other_half, params, 0.0)
    # The default viewer looks along +y: the table here is in front of one 1.5 m on (and not
    # behind it), and 5 m on too far for either.
    ahead = Bounds.of(
        boxes._replace(centres=boxes.centres + np.array([0.0, 1.5, 0.0])), view, params
    )
    assert not RELATIONS["inFrontOf"].vanishes(here, ahead, params, 0.0)
    assert RELATIONS["behind"].vanishes(here, ahead, params, 0.0)
    assert RELATIONS["inFrontOf"].vanishes(here, far, params, 0.0)


def test_above_vanishes_beyond_the_footprint_though_near():
    """Two 0.2 m boxes 0.5 m apart: near (reach 3 sqrt(0.04) = 0.6 m) but the target is
    outside the reference's face, whose reach is its half diagonal, 0.14 m: above is 0."""
    params = RelationParams()
    view = np.eye(3)
    box = Boxes(np.zeros((1, 3)), np.eye(3)[None], np.full((1, 3), 0.2))
    other = box._replace(centres=np.array([[0.5, 0.0, 0.3]]))
    here, there = (Bounds.of(b, view, params) for b in (box, other))
    assert not RELATIONS["near"].vanishes(there, here, params, 0.0)
    assert RELATIONS["above"].vanishes(there, here, params, 0.0)
    assert compute_relations(other, view, params, references=box)[1, 0, 0] == 0.0  # above


def test_spatial_order_is_a_permutation_in_patches():
    centres = np.random.default_rng(0).uniform(0, 10, (1000, 3))
    order = spatial_order(centres, 100)
    assert sorted(order.tolist()) == list(range(1000))
    runs = centres[order].reshape(10, 100, 3)
    spans = np.ptp(runs[:, :, :2], axis=1).prod(axis=1)  # each run's bounding area
    assert np.all(spans < 0.5 * 100)  # patches, not strips of the whole floor


def test_near_is_exactly_symmetric():
    values = relation_values(random_scene(3, 40))["near"]
    np.testing.assert_array_equal(values, values.T)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10**6),
    sizes=st.tuples(st.integers(1, 40), st.integers(1, 40)),
    dtype=st.sampled_from([np.float64, np.float32]),
)
def test_outer_by_a_product_is_the_ufunc_outer_bit_for_bit(seed, sizes, dtype):
    """The pair tiles' outer sums and differences are written by a matrix product; they must
    be the numbers ``np.add.outer`` and ``np.subtract.outer`` give, not merely close."""
    rng = np.random.default_rng(seed)
    a = (rng.standard_normal(sizes[0]) * 10.0 ** rng.integers(-3, 3)).astype(dtype)
    b = (rng.standard_normal(sizes[1]) * 10.0 ** rng.integers(-3, 3)).astype(dtype)
    b[: sizes[1] // 3] = a[0]  # exact cancellations too
    np.testing.assert_array_equal(outer(a, b), np.add.outer(a, b))
    np.testing.assert_array_equal(outer(a, b, -1.0), np.subtract.outer(a, b))
    out = np.empty(sizes, dtype=dtype)
    assert outer(a, b, -1.0, out=out) is out
    assert outer(a, b).dtype == dtype


def test_normalise_zeroes_outside_the_unit_interval_and_the_condition():
    """Eq. 8 by hand: 1 - v in [0, 1] only, and only where the condition holds."""
    v = np.array([[-0.5, 0.0, 0.25, 1.0, 1.5], [0.5, 0.5, -1e-20, 2.0, 0.75]])
    holds = np.array([[True, True, True, True, True], [True, False, True, True, False]])
    assert normalise(v).tolist() == [[0.0, 1.0, 0.75, 0.0, 0.0], [0.5, 0.5, 1.0, 0.0, 0.25]]
    assert normalise(v, holds).tolist() == [[0.0, 1.0, 0.75, 0.0, 0.0], [0.5, 0.0, 1.0, 0.0, 0.0]]
    distances = np.abs(v)
    assert normalise(distances, holds, nonnegative=True).tolist() == [
        [0.5, 1.0, 0.75, 0.0, 0.0],
        [0.5, 0.0, 1.0, 0.0, 0.0],
    ]
