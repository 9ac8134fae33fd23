"""Context behind a family of detectors: the simulated detectors, the robust weight, the study."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from conftest import DATA, need, synthetic_desks
from test_evaluation import write_bundle
from typer.testing import CliRunner

from pqsr.cli import app
from pqsr.context.robust import choose_robust_weight, noisy_labels, simulated_detector
from pqsr.errors import DataFileError
from pqsr.evaluation.detector_study import detector_family, detector_study
from pqsr.evaluation.runs import desk_folds
from pqsr.evaluation.simulated_detectors import SimulatedDetector, make_detector
from pqsr.io.probabilities import read_confusion
from pqsr.perception.front_ends import BoxObserver

runner = CliRunner()


@pytest.fixture(scope="module")
def items():
    observer = BoxObserver()
    return [observer(s) for s in synthetic_desks(4, 3)]


def _accuracy(detector, items, seed=0):
    right = total = 0
    for item in items:
        P = detector(item, seed)
        known = item.labels >= 0
        right += int(np.sum(np.argmax(P, axis=1)[known] == item.labels[known]))
        total += int(known.sum())
    return right / total


def test_a_detector_of_the_family_by_hand(items):
    item = items[0]
    P = SimulatedDetector(1.0, 0.6)(item)
    known = item.labels >= 0
    n = len(item.classes)
    np.testing.assert_allclose(P[known, item.labels[known]], 0.6)  # always right at a = 1
    np.testing.assert_allclose(np.sort(P[known], axis=1)[:, :-1], 0.4 / (n - 1))
    np.testing.assert_allclose(P.sum(axis=1), 1.0)
    wrong = SimulatedDetector(0.5, 0.9)
    np.testing.assert_array_equal(wrong(item, seed=3), wrong(item, seed=3))  # seeded per scene
    assert abs(_accuracy(wrong, items) - 0.5) < 0.1
    mistakes = [
        (np.argmax(wrong(i), axis=1) != i.labels) & (i.labels >= 0) for i in items
    ]  # as confident when wrong: the wrong answer gets p
    assert all(
        np.allclose(wrong(i).max(axis=1)[m], 0.9) for i, m in zip(items, mistakes, strict=True)
    )


def test_detector_specs_parse_and_bad_ones_name_the_problem(items, tmp_path):
    assert make_detector("a=0.8,p=0.6", items).spec == "a=0.8,p=0.6"
    spread = make_detector("a=0.8,p=0.6,spread=20", items)
    draws = np.concatenate([spread(i).max(axis=1) for i in items])
    assert draws.std() > 0.01 and abs(draws.mean() - 0.6) < 0.1  # drawn around p
    confusion = make_detector("a=0.8,p=0.9,errors=confusion,others=similar", items)
    assert confusion.confusion.shape == (6, 6) and confusion.class_means.shape[0] == 6
    for spec, message in (
        ("a=0.8", "needs a= .* and p="),
        ("a=0.8,p=1.5", "p must be in"),
        ("a=0,p=0.5", "accuracy a must be in"),
        ("a=0.8,p=0.6,q=1", "'q=1' is not one of"),
        ("a=x,p=0.6", "a= must be a number"),
        ("a=0.8,p=0.6,others=any", "others must be random or similar"),
        ("a=0.8,p=0.6,errors=none.csv", "no confusion table none.csv"),
        ("always", "must be 'true:P'"),
    ):
        with pytest.raises(ValueError, match=message):
            make_detector(spec, [])
    with pytest.raises(ValueError, match="must exceed 1/6"):
        SimulatedDetector(0.8, 0.1)(items[0])


def test_a_confusion_table_of_the_users(tmp_path, items):
    classes = items[0].classes
    path = tmp_path / "c.csv"
    order = list(reversed(classes))
    rows = ["true\\predicted," + ",".join(order)]
    for c in classes:
        rows.append(
            c + "," + ",".join("9" if c == d else ("1" if d == "Mug" else "0") for d in order)
        )
    path.write_text("\n".join(rows) + "\n")
    counts = read_confusion(path, classes)
    assert counts[classes.index("Mouse"), classes.index("Mug")] == 1
    assert counts[classes.index("Mouse"), classes.index("Mouse")] == 9
    detector = make_detector(f"a=0.5,p=0.9,errors={path}", items)
    for item in items:
        answers = np.argmax(detector(item), axis=1)
        wrong = (
            (answers != item.labels) & (item.labels >= 0) & (item.labels != classes.index("Mug"))
        )
        assert np.all(answers[wrong] == classes.index("Mug"))  # the only error the table makes
    path.write_text("x,Mouse\nMouse,1\n")
    with pytest.raises(DataFileError, match="must name each class once"):
        read_confusion(path, classes)
    path.write_text(rows[0] + "\n" + rows[1].replace("9", "-1") + "\n" + "\n".join(rows[2:]))
    with pytest.raises(DataFileError, match=r"c\.csv.*counts must be numbers"):
        read_confusion(path, classes)


def test_noisy_neighbours_and_the_family_by_hand():
    rng = np.random.default_rng(0)
    labels = rng.integers(0, 4, 4000)
    noisy = noisy_labels(labels, labels, 0.25, 4, rng)
    assert abs(np.mean(noisy != labels) - 0.25) < 0.03
    labels[:10] = -1
    assert np.all(noisy_labels(labels, np.full(4000, 2), 0.5, 4, rng)[:10] == 2)
    P = simulated_detector(np.array([0, 1, 2]), 1.0, 0.7, 3, rng)
    np.testing.assert_allclose(P, [[0.7, 0.15, 0.15], [0.15, 0.7, 0.15], [0.15, 0.15, 0.7]])


def test_the_robust_weight_refuses_a_context_that_would_cost_a_detector_accuracy():
    rng = np.random.default_rng(1)
    y = rng.integers(0, 3, 3000)
    # A context that knows the class well (on the right class, +2 nats), and one that points
    # confidently at a wrong class: the first is taken, the second never.
    good = np.where(np.eye(3)[y] > 0, 2.0, -1.0)
    bad = np.where(np.eye(3)[(y + 1) % 3] > 0, 4.0, -2.0)
    betas = (0.0, 0.5, 1.0, 2.0)
    beta, _, figures = choose_robust_weight([{0.1: good}], [y], [0.8], betas)
    assert beta > 0 and figures["mean_log_loss_after"] < figures["mean_log_loss_before"]
    assert figures["worst_accuracy_change"] >= -0.002
    beta, _, _ = choose_robust_weight([{0.1: bad}], [y], [0.8], betas)
    assert beta == 0.0
    with pytest.raises(ValueError, match="include 0"):
        choose_robust_weight([{0.1: good}], [y], [0.8], (1.0,))


def test_the_study_runs_every_model_behind_every_detector(tmp_path):
    scenes = synthetic_desks(4, 1)
    folds = desk_folds(scenes)
    specs = detector_family([0.8], [0.6], ["uniform", "confusion"])
    assert specs == ["a=0.8,p=0.6", "a=0.8,p=0.6,errors=confusion"]
    result = detector_study(folds, BoxObserver(), ["paper", "learned"], specs)
    for model in ("paper", "learned"):
        for spec in specs:
            row = result["results"][model][spec]
            assert 0 < row["accuracy_before"] <= 1 and "log_loss_calibrated" in row
    again = detector_study(folds, BoxObserver(), ["paper", "learned"], specs, workers=2)
    assert json.dumps(again, sort_keys=True) == json.dumps(result, sort_keys=True)
    bundle = write_bundle(tmp_path / "b.json", scenes)
    out = tmp_path / "s.json"
    done = runner.invoke(
        app,
        [
            *("study-detectors", str(bundle), "--model", "paper"),
            *("--detector", "a=0.8,p=0.9", "--no-calibrate", "--json", str(out)),
            *("--joint", "icm"),
        ],
    )
    assert done.exit_code == 0, done.output
    assert "a=0.8,p=0.9" in done.output
    written = json.loads(out.read_text())
    assert "accuracy_calibrated" not in written["results"]["paper"]["a=0.8,p=0.9"]
    assert (written["joint"], result["joint"]) == ("icm", "none")
    bad = runner.invoke(app, ["study-detectors", str(bundle), "--detector", "a=2,p=0.5"])
    assert bad.exit_code == 2 and "accuracy a must be in" in bad.output


@pytest.mark.slow
def test_real_desks_context_holds_behind_the_family(tmp_path):
    """Issue 25's targets on the KTH desks, leave one desk out, every model uncalibrated."""
    need(DATA)
    from pqsr.io.annotations import load_scenes

    scenes = load_scenes(DATA / "kth3d_total" / "scenes.json")
    specs = detector_family([0.6, 0.8, 0.95], [0.6, 0.9], ["uniform"])
    result = detector_study(
        desk_folds(scenes), BoxObserver(), ["learned", "paper"], specs, calibrate=False, workers=2
    )
    for model, rows in result["results"].items():
        for spec, row in rows.items():
            assert row["accuracy_after"] >= row["accuracy_before"] - 0.002, (model, spec)
            assert row["log_loss_after"] <= row["log_loss_before"], (model, spec)


def test_context_never_raises_a_class_the_detector_ruled_out():
    from pqsr.context.robust import RULED_OUT, keep_ruled_out_below

    rng = np.random.default_rng(2)
    P = rng.dirichlet(np.full(6, 0.3), 5000)
    unary = np.log(P)
    context = rng.normal(0, 8, P.shape)  # a context far surer than any fitted one
    capped = keep_ruled_out_below(unary, context, P)
    top = np.argmax(unary + capped, axis=1)
    assert np.all(P[np.arange(len(P)), top] >= RULED_OUT)
    plausible = P >= RULED_OUT
    np.testing.assert_array_equal(capped[plausible], context[plausible])  # left alone there
    assert np.all(capped <= context)
    # The same with a sharper or flatter detector term (calibrated tau).
    capped = keep_ruled_out_below(2.0 * unary, context, P)
    assert np.all(P[np.arange(len(P)), np.argmax(2.0 * unary + capped, axis=1)] >= RULED_OUT)


def test_the_learned_rerank_keeps_ruled_out_classes_down_on_a_crowded_table(items):
    from pqsr.context.robust import RULED_OUT
    from pqsr.models.registry import make_model

    model = make_model("learned", trees=0).fit(items)
    assert model.independent_features_ == "saturated"
    rng = np.random.default_rng(0)
    scene = items[0].scene
    crowded = scene.replace(  # the desk's objects four times over, a little apart
        objects=[
            dataclasses.replace(
                o, id=f"{o.id}_{n}", centre=o.centre + np.array([0.03 * n, 0.02 * n, 0])
            )
            for n in range(4)
            for o in scene.objects
        ]
    )
    P = rng.dirichlet(np.full(len(model.classes_), 0.2), len(crowded))
    after = model.rerank(crowded, P)
    np.testing.assert_allclose(after.sum(axis=1), 1.0)
    assert np.all(P[np.arange(len(P)), np.argmax(after, axis=1)] >= RULED_OUT)
    # A model file of before (summed neighbour features) keeps its reading.
    data = model.to_dict()
    del data["independent_features"]
    from pqsr.models.files import model_from_data

    assert model_from_data(data, "old.json").independent_features_ == "sums"


def test_a_box_trained_model_re_ranks_segments_as_any_detector(items):
    """Segments are not the boxes its perception was fitted on: the detector-independent
    context re-ranks them, and no segment leaves as a class perception ruled out."""
    from cloudgen import desk_cloud

    from pqsr.context.robust import RULED_OUT
    from pqsr.models.registry import make_model
    from pqsr.pipeline.recogniser import Recogniser

    model = make_model("learned", trees=0).fit(items)
    recogniser = Recogniser(model)
    cloud, _ = desk_cloud()
    detection = recogniser.detect_cloud(cloud, "desk")
    observed = recogniser.observe(detection.segmented)
    expected = model.rerank(observed.scene, detection.perception)
    np.testing.assert_allclose(detection.reranked, expected)
    rows = np.arange(len(expected))
    assert np.all(detection.perception[rows, np.argmax(detection.reranked, axis=1)] >= RULED_OUT)
