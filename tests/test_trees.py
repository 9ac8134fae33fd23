"""The boosted trees as arrays (pqsr.context.trees) and the placement features
(pqsr.relations.placement)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from sklearn.ensemble import HistGradientBoostingClassifier

from pqsr.context.trees import BoostedTrees
from pqsr.core.scene import Scene, SceneObject, Viewpoint, default_viewpoint, plane_patch
from pqsr.relations import placement
from pqsr.relations.placement import neighbour_masses, table_placement


def _data(n_classes: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(300, 4))
    y = (X[:, 0] > 0).astype(int) + (n_classes > 2) * (X[:, 1] > 0.3)
    return X, y * 2 + 1  # class indices that are not 0..L-1


@pytest.mark.parametrize("n_classes", [2, 3])
def test_boosted_trees_predict_as_scikit_learn_and_survive_a_file(n_classes):
    X, y = _data(n_classes)
    ours = BoostedTrees(iterations=20, seed=3).fit(X, y)
    theirs = HistGradientBoostingClassifier(
        max_iter=20,
        max_leaf_nodes=15,
        l2_regularization=1.0,
        early_stopping=False,
        random_state=3,
    ).fit(X, y)
    test = np.random.default_rng(1).normal(size=(50, 4))
    np.testing.assert_allclose(ours.predict_proba(test), theirs.predict_proba(test), atol=1e-12)
    assert ours.classes_.tolist() == theirs.classes_.tolist()
    again = BoostedTrees.from_dict(json.loads(json.dumps(ours.to_dict())))
    np.testing.assert_array_equal(again.predict_proba(test), ours.predict_proba(test))
    assert BoostedTrees(iterations=20, seed=3).fit(X, y).to_dict() == ours.to_dict()


def _stump() -> dict:
    """One tree by hand: feature 1 <= 0.5 adds -1 to class column 1, else +2."""
    tree = {
        "column": 1,
        "feature": [1, -1, -1],
        "threshold": [0.5, 0.0, 0.0],
        "left": [1, 0, 0],
        "right": [2, 0, 0],
        "value": [0.0, -1.0, 2.0],
    }
    return {"classes": [0, 4], "n_features": 2, "baseline": [0.0, 0.5], "trees": [tree]}


def test_a_tree_by_hand():
    model = BoostedTrees.from_dict(_stump())
    logits = model.decision_function(np.array([[9.0, 0.5], [9.0, 0.6]]))
    np.testing.assert_allclose(logits, [[0.0, -0.5], [0.0, 2.5]])
    p = 1 / (1 + np.exp(-0.5))  # softmax of (0, -0.5): class 0 is the likelier
    np.testing.assert_allclose(model.predict_proba(np.array([[0.0, 0.0]]))[0], [p, 1 - p])


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d["trees"][0].update(left=[0, 0, 0]), "child must come after"),
        (lambda d: d["trees"][0].update(right=[3, 0, 0]), "child must come after"),
        (lambda d: d["trees"][0].update(right=[1, 0, 0]), "child of one node at most"),
        (lambda d: d["trees"][0].update(feature=[2, -1, -1]), "feature index outside"),
        (lambda d: d["trees"][0].update(feature=[1.0, -1, -1]), "whole numbers"),
        (lambda d: d["trees"][0].update(left=[-(2**63), 0, 0]), "whole numbers"),
        (lambda d: d["trees"][0].update(right=[2**62, 0, 0]), "whole numbers"),
        (lambda d: d["trees"][0].update(value=[0.0, True, 2.0]), "incomplete"),
        (lambda d: d["trees"][0].update(value=[0.0, 1e300, 2.0]), "within"),
        (lambda d: d["trees"][0].update(value=[0.0, 1.0]), "one entry per node"),
        (lambda d: d["trees"][0].update(column=2), "'column'"),
        (lambda d: d.update(classes=[4, 0]), "increasing"),
        (lambda d: d.update(baseline=[0.0]), "'baseline'"),
        (lambda d: d.update(n_features=True), "'n_features'"),
        (lambda d: d.pop("classes"), "incomplete"),
        (lambda d: d.update(trees={}), "list of 'trees'"),
    ],
)
def test_damaged_trees_are_refused(edit, message):
    data = _stump()
    edit(data)
    with pytest.raises(ValueError, match=message):
        BoostedTrees.from_dict(data)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.update(right=[1, 0, 0]), "tree 2: a node must be the child of one node"),
        (lambda t: t.update(left=[3, 0, 0]), "tree 2: a child must come after"),
        (lambda t: t.update(feature=[1, 2, -1]), "tree 2: a feature index outside"),
        (lambda t: t.update(threshold=[0.5, float("nan"), 0.0]), "tree 2: thresholds"),
    ],
)
def test_a_damaged_tree_among_others_is_named(edit, message):
    """The trees are checked all at once; the error still names the tree that fails, and
    a child index that would be in range of the trees' nodes together is not."""
    data = _stump()
    data["trees"] = [dict(data["trees"][0]) for _ in range(4)]
    edit(data["trees"][2])
    with pytest.raises(ValueError, match=message):
        BoostedTrees.from_dict(data)
    data["trees"][2] = dict(_stump()["trees"][0])
    assert len(BoostedTrees.from_dict(data).trees_) == 4


def _desk() -> Scene:
    table = plane_patch("t", [0.0, 0.0], [1.6, 0.8])
    objects = [
        table,
        SceneObject.from_yaw("m", "Mug", [0.5, 0.3, 0.05], 0.3, [0.08, 0.08, 0.1]),
        SceneObject.from_yaw("k", "Keyboard", [0.0, -0.2, 0.015], 0.0, [0.45, 0.15, 0.03]),
        SceneObject.from_yaw("p", "Phone", [0.1, -0.2, 0.045], np.pi / 4, [0.12, 0.06, 0.01]),
    ]
    return Scene("s", tuple(objects), default_viewpoint(table))


def test_table_placement_by_hand():
    rows = table_placement(_desk())
    # keyboard: 0.2 m behind the near edge (y = -0.4), 0.6 m from the far one, on the centre
    # line, 0.2 m from the nearest edge, square to the table, on the table top
    np.testing.assert_allclose(rows[2], [0.2, 0.6, 0.0, 0.2, 0.0, 0.0], atol=1e-12)
    # phone: at 45 degrees, lying on the keyboard (bottom 0.04 above the top)
    np.testing.assert_allclose(rows[3, 4:], [1.0, 0.04], atol=1e-12)
    # the mug, 0.3 m turned: |sin 0.6|
    assert rows[1, 4] == pytest.approx(abs(np.sin(0.6)))


def _moved(scene: Scene, angle: float, shift: np.ndarray) -> Scene:
    """The scene and its viewer turned about z by ``angle`` and shifted: a rigid motion."""
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    objects = [
        SceneObject(o.id, o.label, R @ o.centre + shift, R @ o.rotation, o.extents)
        for o in scene.objects
    ]
    view = Viewpoint(R @ scene.viewpoint.position + shift, R @ scene.viewpoint.direction)
    return Scene(scene.id, tuple(objects), view)


def test_placement_moves_with_the_world_and_its_viewer_and_follows_the_objects():
    scene = _desk()
    P = np.random.default_rng(0).dirichlet(np.ones(3), size=len(scene))
    moved = _moved(scene, 1.1, np.array([3.0, -2.0, 0.7]))
    np.testing.assert_allclose(table_placement(moved), table_placement(scene), atol=1e-9)
    np.testing.assert_allclose(neighbour_masses(moved, P), neighbour_masses(scene, P), atol=1e-9)
    order = np.array([2, 0, 3, 1])
    shuffled = scene.replace(objects=[scene.objects[i] for i in order])
    np.testing.assert_allclose(table_placement(shuffled), table_placement(scene)[order])
    np.testing.assert_allclose(
        neighbour_masses(shuffled, P[order]), neighbour_masses(scene, P)[order]
    )


def test_neighbour_masses_by_hand_in_blocks(monkeypatch):
    scene = _desk()
    P = np.eye(4)
    whole = neighbour_masses(scene, P)
    monkeypatch.setattr(placement, "BLOCK_ELEMENTS", 5)  # one target a block
    np.testing.assert_array_equal(neighbour_masses(scene, P), whole)
    # keyboard (index 2) and phone (3): 0.1 m apart across the view (the viewer's left is -x)
    assert whole[2, 3] == pytest.approx(np.exp(-0.5))  # 10 cm kernel, class 3 = the phone
    assert whole[2, 4 + 3] == pytest.approx(np.exp(-0.01 / 0.18))  # 30 cm kernel
    kernel = np.exp(-0.01 / 0.08)
    assert whole[2, 12 + 3] == pytest.approx(-0.1 * kernel / (kernel + 1e-3))  # to its right
    assert whole[2, 8 + 3] == pytest.approx(0.0)  # no forward offset
    assert whole[2, 2] == 0.0 and whole[2, 4 + 2] == 0.0  # not its own neighbour


def test_placement_without_a_table_uses_the_objects_and_takes_empty_scenes():
    scene = _desk()
    rest = scene.replace(objects=list(scene.objects[1:]))
    rows = table_placement(rest)
    assert rows.shape == (3, 6) and np.all(np.isfinite(rows))
    assert rows[:, 3].min() == pytest.approx(0.0)  # the outermost centres span the rectangle
    empty = scene.replace(objects=[])
    assert table_placement(empty).shape == (0, 6)
    assert neighbour_masses(empty, np.zeros((0, 3))).shape == (0, 12)


def test_trees_of_different_depths_walk_as_one_tree_at_a_time_does():
    """The packed walk (deepest trees first, a leaf leading to itself) gives each tree's own
    leaf: trees of depth 1 to 4 with rows that stop at every level, against a walk of each
    tree alone, node by node."""
    rng = np.random.default_rng(3)
    X = rng.uniform(0.0, 1.0, (40, 3))
    trees = []
    for depth in (1, 4, 2, 3, 1):  # a chain down the left children: leaves at every level
        feature, threshold, left, right, value = [], [], [], [], []
        for level in range(depth):
            node = len(feature)
            feature.append(int(rng.integers(0, 3)))
            threshold.append(float(rng.uniform(0.3, 0.7)))
            left.append(node + 2 if level < depth - 1 else node + 1)
            right.append(node + 1 if level < depth - 1 else node + 2)
            value.append(0.0)
            if level < depth - 1:  # the right child is a leaf here, the left goes on
                feature.append(-1)
                threshold.append(0.0)
                left.append(0)
                right.append(0)
                value.append(float(rng.normal()))
        for _ in range(2):
            feature.append(-1)
            threshold.append(0.0)
            left.append(0)
            right.append(0)
            value.append(float(rng.normal()))
        trees.append(
            {
                "column": len(trees) % 2,
                "feature": feature,
                "threshold": threshold,
                "left": left,
                "right": right,
                "value": value,
            }
        )
    data = {"classes": [0, 1], "n_features": 3, "baseline": [0.1, -0.2], "trees": trees}
    model = BoostedTrees.from_dict(data)
    expected = np.tile([0.1, -0.2], (len(X), 1))
    for tree in trees:
        for r, x in enumerate(X):
            node = 0
            while tree["feature"][node] >= 0:
                goes_left = x[tree["feature"][node]] <= tree["threshold"][node]
                node = tree["left"][node] if goes_left else tree["right"][node]
            expected[r, tree["column"]] += tree["value"][node]
    np.testing.assert_allclose(model.decision_function(X), expected, rtol=0, atol=1e-12)
