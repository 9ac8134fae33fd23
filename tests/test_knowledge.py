"""Learned knowledge (Eq. 15), field intensity (Def. 9), re-ranking, and the knowledge file."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import box, random_scene, scene_of
from hypothesis import given, settings
from hypothesis import strategies as st

from pqsr import DataFileError, KnowledgeFileError, RelationParams, SpatialKnowledge
from pqsr.errors import NotFittedError
from pqsr.relations.fields import field_intensity, rerank_scores

# Three objects in a row along world x (the default viewer's right), all 0.2 x 0.2 x 0.1, so
# near fades at 3 * sqrt(0.08 / 2) = 0.6 and projective relations at 2 * 0.2 = 0.4:
#   M1 (Mug) at x = -0.3, K (Keyboard) at x = 0, M2 (Mug) at x = 0.3.
# near:    (M1, K) = (M2, K) = 1 - 0.3 / 0.6 = 0.5;  (M1, M2) = 1 - 0.6 / 0.6 = 0
# leftOf:  (M1, K) = (K, M2) = 1 - 0.3 / 0.4 = 0.25; (M1, M2): 0.6 / 0.4 > 1 -> 0
# rightOf: (K, M1) = (M2, K) = 0.25; every other relation is 0.
SIZE = [0.2, 0.2, 0.1]
K = box("K", "Keyboard", [0.0, 0.0, 0.05], SIZE)
M1 = box("M1", "Mug", [-0.3, 0.0, 0.05], SIZE)
M2 = box("M2", "Mug", [0.3, 0.0, 0.05], SIZE)
ROW = scene_of(K, M1, M2)
KEYBOARD, MUG = 0, 1


def fitted(**kwargs) -> SpatialKnowledge:
    return SpatialKnowledge(smoothing=0.0, **kwargs).fit([ROW])


def test_eq15_as_printed_divides_by_targets():
    kb = fitted()
    assert kb.classes_ == ("Keyboard", "Mug")
    assert kb.target_counts_.tolist() == [1, 2]
    assert kb.pair_counts_.tolist() == [[0, 2], [2, 2]]
    expected = {
        ("near", "Mug", "Keyboard"): (0.5 + 0.5) / 2,
        ("near", "Keyboard", "Mug"): (0.5 + 0.5) / 1,
        ("near", "Mug", "Mug"): 0.0,
        ("leftOf", "Mug", "Keyboard"): 0.25 / 2,
        ("leftOf", "Keyboard", "Mug"): 0.25 / 1,
        ("rightOf", "Mug", "Keyboard"): 0.25 / 2,
        ("rightOf", "Keyboard", "Mug"): 0.25 / 1,
        ("behind", "Mug", "Keyboard"): 0.0,
        ("on", "Keyboard", "Mug"): 0.0,
    }
    for (relation, a, b), f in expected.items():
        assert kb.value(relation, a, b) == pytest.approx(f), (relation, a, b)


def test_typical_box_is_the_class_mean():
    kb = fitted()
    extents, elevation = kb.typical_box("Mug")
    np.testing.assert_allclose(extents, SIZE)
    assert elevation == pytest.approx(0.05)
    with pytest.raises(ValueError, match="unknown class"):
        kb.typical_box("Teapot")


def test_pair_mean_and_smoothing():
    kb = fitted(denominator="pairs")
    assert kb.value("near", "Keyboard", "Mug") == pytest.approx(1.0 / 2)
    assert kb.value("leftOf", "Mug", "Keyboard") == pytest.approx(0.25 / 2)
    smooth = SpatialKnowledge(smoothing=0.01).fit([ROW])
    assert smooth.value("near", "Mug", "Keyboard") == pytest.approx(0.5 + 0.01)
    assert smooth.value("near", "Keyboard", "Keyboard") == pytest.approx(0.01)  # never seen


def test_fit_ignores_other_classes_and_unlabelled():
    extra = scene_of(K, M1, M2, box("X", None, [0.1, 0.0, 0.05], SIZE))
    kb = SpatialKnowledge(smoothing=0.0).fit([extra])
    np.testing.assert_array_equal(kb.f_, fitted().f_)
    only = SpatialKnowledge(classes=["Mug"], smoothing=0.0).fit([ROW])
    assert only.classes_ == ("Mug",) and only.target_counts_.tolist() == [2]


def test_fit_contract_and_bad_parameters():
    kb = SpatialKnowledge()
    assert kb.fit([ROW]) is kb
    with pytest.raises(ValueError, match="denominator"):
        SpatialKnowledge(denominator="objects").fit([ROW])
    with pytest.raises(ValueError, match="smoothing"):
        SpatialKnowledge(smoothing=-1).fit([ROW])
    with pytest.raises(ValueError, match="no labelled objects"):
        SpatialKnowledge().fit([scene_of(box("X", None, [0, 0, 0.05], SIZE))])
    with pytest.raises(NotFittedError, match="not fitted"):
        SpatialKnowledge().rerank(ROW, np.ones((3, 2)))
    with pytest.raises(ValueError, match="unknown class"):
        kb.value("near", "Mug", "Teapot")


# Field intensity on ROW, objects ordered (K, M1, M2), perceived distributions over
# (Keyboard, Mug):
P = np.array([[0.9, 0.1], [0.5, 0.5], [0.2, 0.8]])
# For M1 (relations: near(M1, K) = 0.5, leftOf(M1, K) = 0.25, nothing else), over R = 7:
#   FI(M1 = Keyboard) = [0.5 * (0.9 * 0 + 0.1 * 1.0) + 0.25 * (0.9 * 0 + 0.1 * 0.25)] / 7
#                     = (0.05 + 0.00625) / 7
#   FI(M1 = Mug)      = [0.5 * (0.9 * 0.5 + 0.1 * 0) + 0.25 * (0.9 * 0.125 + 0.1 * 0)] / 7
#                     = (0.225 + 0.028125) / 7
FI_M1 = np.array([0.05625, 0.253125]) / 7


def test_field_intensity_by_hand():
    intensity = fitted().field_intensity(ROW, P)
    assert intensity.shape == (3, 2)
    np.testing.assert_allclose(intensity[1], FI_M1)


def test_rerank_by_hand_unnormalised_and_normalised():
    kb = fitted()
    np.testing.assert_allclose(kb.scores(ROW, P)[1], P[1] * FI_M1)
    reranked = kb.rerank(ROW, P)
    np.testing.assert_allclose(reranked[1], FI_M1 / FI_M1.sum())  # P[1] is uniform
    np.testing.assert_allclose(reranked.sum(axis=1), 1.0)


def test_hard_references_take_the_argmax_and_the_floor_keeps_classes_alive():
    kb = fitted(reference="hard")
    # K counts as surely a keyboard: FI(M1 = Keyboard) = 0, FI(M1 = Mug) = (0.25 + 0.03125) / 7
    np.testing.assert_allclose(kb.field_intensity(ROW, P)[1], [0.0, 0.28125 / 7], atol=1e-12)
    scores = kb.scores(ROW, P)[1]
    assert scores[KEYBOARD] == pytest.approx(0.5 * 0.01 * 0.28125 / 7)  # floored at 1 %
    assert kb.rerank(ROW, P)[1, KEYBOARD] == pytest.approx(0.01 / 1.01)


def test_object_without_context_keeps_its_perception():
    far = box("F", "Mug", [100.0, 100.0, 0.05], SIZE)
    scene = scene_of(K, M1, M2, far)
    probabilities = np.vstack([P, [0.3, 0.7]])
    kb = fitted()
    assert np.all(kb.field_intensity(scene, probabilities)[3] == 0)
    assert np.all(kb.scores(scene, probabilities)[3] == 0)
    np.testing.assert_allclose(kb.rerank(scene, probabilities)[3], [0.3, 0.7])


def test_bad_probabilities_raise():
    kb = fitted()
    with pytest.raises(ValueError, match=r"shape \(objects, classes\) = \(3, 2\)"):
        kb.rerank(ROW, np.ones((3, 3)))
    with pytest.raises(ValueError, match="non-negative"):
        kb.rerank(ROW, -P)
    with pytest.raises(ValueError, match="sum to 0"):
        kb.rerank(ROW, np.array([[1.0, 0.0], [0.0, 0.0], [0.5, 0.5]]))


def test_functional_core_matches_the_einsum_definition():
    rng = np.random.default_rng(3)
    values = rng.random((7, 5, 5))
    values[:, np.arange(5), np.arange(5)] = 0
    probabilities = rng.dirichlet(np.ones(4), size=5)
    f = rng.random((7, 4, 4))
    expected = np.zeros((5, 4))
    for t in range(5):
        for k in range(4):
            expected[t, k] = (
                sum(
                    probabilities[s, j] * f[r, k, j] * values[r, t, s]
                    for r in range(7)
                    for s in range(5)
                    for j in range(4)
                    if s != t
                )
                / 7
            )
    np.testing.assert_allclose(field_intensity(values, probabilities, f), expected)
    with pytest.raises(ValueError, match="fi_floor"):
        rerank_scores(probabilities, expected, fi_floor=2.0)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(2, 8))
def test_rerank_rows_are_distributions_and_permutation_equivariant(seed, k):
    scene = random_scene(seed, k)
    kb = SpatialKnowledge().fit([random_scene(seed + 1, 8), random_scene(seed + 2, 8)])
    rng = np.random.default_rng(seed)
    probabilities = rng.dirichlet(np.ones(len(kb.classes_)), size=k)
    reranked = kb.rerank(scene, probabilities)
    assert np.all(reranked >= 0)
    np.testing.assert_allclose(reranked.sum(axis=1), 1.0)
    order = rng.permutation(k)
    shuffled = scene.replace(objects=[scene.objects[i] for i in order])
    np.testing.assert_allclose(kb.rerank(shuffled, probabilities[order]), reranked[order])


# -- the knowledge file -----------------------------------------------------------------


def test_save_load_round_trip_is_exact(tmp_path):
    kb = SpatialKnowledge(relation_params=RelationParams(xi=2.5), denominator="pairs").fit(
        [random_scene(1, 9), random_scene(2, 7)]
    )
    path = tmp_path / "k.json"
    kb.save(path)
    loaded = SpatialKnowledge.load(path)
    assert loaded.classes_ == kb.classes_
    assert loaded.relation_names_ == kb.relation_names_
    assert loaded.relation_params_ == kb.relation_params_
    assert loaded.denominator == "pairs"
    for name in ("f_", "sums_", "pair_counts_", "target_counts_", "size_sums_", "elevation_sums_"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(kb, name))
    text = path.read_text()
    assert '"format_version": 1' in text and '"xi": 2.5' in text  # human-readable
    scene = random_scene(5, 6)
    probabilities = np.full((6, len(kb.classes_)), 1.0)
    np.testing.assert_array_equal(
        loaded.rerank(scene, probabilities), kb.rerank(scene, probabilities)
    )


def _saved(tmp_path) -> tuple[dict, object]:
    path = tmp_path / "k.json"
    fitted().save(path)
    return json.loads(path.read_text()), path


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.update(format_version=2), "format version 2 is not supported"),
        (lambda d: d.update(format="something"), "not a pqsr knowledge file"),
        (lambda d: d.pop("sums"), r"missing field\(s\) \['sums'\]"),
        (lambda d: d.update(classes=["Keyboard"]), r"has shape \(2,\); expected \(1,\)"),
        (lambda d: d.update(relations=["near", "under"]), "unknown relation"),
        (lambda d: d["relation_params"].update(xi=-1), r"xi must be in \[1e-6, 1e12\]"),
        (lambda d: d["relation_params"].update(colour=1), "unknown relation parameter"),
        (lambda d: d["f"]["near"][0].__setitem__(0, 0.5), "does not match"),
        (lambda d: d["sums"]["on"][0].__setitem__(0, -1.0), r"numbers in \[0, 1e\+12\]"),
        (lambda d: d["target_counts"].__setitem__(0, 1e-320), "whole numbers"),
        (lambda d: d.update(denominator="mean"), "denominator"),
    ],
)
def test_inconsistent_files_are_refused_with_the_file_named(tmp_path, edit, message):
    data, path = _saved(tmp_path)
    edit(data)
    path.write_text(json.dumps(data))
    with pytest.raises(KnowledgeFileError, match=message) as caught:
        SpatialKnowledge.load(path)
    assert str(path) in str(caught.value)


def test_truncated_and_missing_files(tmp_path):
    _, path = _saved(tmp_path)
    path.write_text(path.read_text()[:200])
    with pytest.raises(KnowledgeFileError, match="not valid JSON"):
        SpatialKnowledge.load(path)
    with pytest.raises(KnowledgeFileError, match="cannot read"):
        SpatialKnowledge.load(tmp_path / "absent.json")


def test_save_is_atomic_and_leaves_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "k.json"
    path.write_text("precious")
    with pytest.raises(DataFileError, match="does not exist"):
        fitted().save(tmp_path / "missing-folder" / "k.json")

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    import pqsr.io.atomic

    monkeypatch.setattr(pqsr.io.atomic.os, "fsync", full_disk)  # the write fails half-way
    with pytest.raises(DataFileError, match="No space left"):
        fitted().save(path)
    assert path.read_text() == "precious"  # the old file survives a failed write
    assert [p.name for p in tmp_path.iterdir()] == ["k.json"]  # and no temporary is left
    monkeypatch.undo()
    fitted().save(path)
    assert json.loads(path.read_text())["format"] == "pqsr-knowledge"
    assert [p.name for p in tmp_path.iterdir()] == ["k.json"]


def test_a_class_set_too_large_for_the_relation_table_is_refused_up_front(tmp_path):
    import itertools

    from test_evaluation import write_bundle
    from typer.testing import CliRunner

    from pqsr.cli import app
    from pqsr.core.scene import Scene, SceneObject, Viewpoint

    letters = "abcdefghijklmnopqrstuvwxyz"
    names = ["Clutter" + "".join(t) for t in itertools.product(letters, repeat=3)][:3000]
    objects = [  # a bundle's class is its object's name: with the table, 3,001 classes
        SceneObject.from_yaw(name, name, [0.01 * i, 0.5, 0.05], 0.0, [0.05] * 3)
        for i, name in enumerate(names)
    ]
    scene = Scene("Desk_1", tuple(objects), Viewpoint([0.0, -1.0, 1.0], [0.0, 1.0, -0.5]))
    bundle = write_bundle(tmp_path / "b.json", [scene])
    done = CliRunner().invoke(app, ["learn", str(bundle), "--out", str(tmp_path / "kb.json")])
    assert done.exit_code == 2
    assert "3,001 classes make a 7 x 3,001 x 3,001 relation table of 0.5 GiB" in done.output
    assert not (tmp_path / "kb.json").exists()
