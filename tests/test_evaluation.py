"""Evaluation: metrics by hand, folds, the JSON schema, the report's pictures, the CLI."""

from __future__ import annotations

import csv
import json
import warnings

import jsonschema
import numpy as np
import pytest
from conftest import synthetic_desks
from typer.testing import CliRunner

import pqsr
from pqsr.cli import app
from pqsr.core.classes import choose_classes
from pqsr.core.scene import SceneObject, scene_group
from pqsr.evaluation.runs import (
    accuracy,
    context_changes,
    desk_folds,
    explicit_fold,
    headline,
    log_loss,
    macro_f1,
    mean_score_table,
    paper_folds,
    recall_per_class,
    run_evaluation,
)
from pqsr.perception.front_ends import BoxObserver, restrict
from pqsr.report.evaluation_report import PREDICTION_COLUMNS, evaluation_document, evaluation_schema
from pqsr.report.figures import evaluated_scene_figure
from pqsr.report.plots import plot_field, plot_scene, plot_tables

runner = CliRunner()

# Four objects, three classes: truth y, predictions argmax P = (0, 1, 1, 0).
Y = np.array([0, 0, 1, 2])
P = np.array([[0.7, 0.2, 0.1], [0.4, 0.5, 0.1], [0.1, 0.8, 0.1], [0.5, 0.3, 0.2]])


def test_metrics_by_hand():
    assert accuracy(Y, P) == 0.5
    # F1: class 0: tp 1, fp 1, fn 1 -> 0.5; class 1: tp 1, fp 1, fn 0 -> 2/3; class 2: 0.
    assert macro_f1(Y, P, 3) == pytest.approx((0.5 + 2 / 3 + 0) / 3)
    assert log_loss(Y, P) == pytest.approx(-np.mean(np.log([0.7, 0.4, 0.8, 0.2])))
    np.testing.assert_allclose(recall_per_class(Y, P, 3), [0.5, 1.0, 0.0])
    assert np.isnan(recall_per_class(Y, P, 4)[3])  # a class without objects
    assert log_loss(np.array([0]), np.array([[0.0, 1.0]])) == pytest.approx(-np.log(1e-15))


def test_context_changes_count_what_context_put_right_and_overruled_by_hand():
    # Before: argmax P = (0, 1, 1, 0), right for objects 0 and 2. After: (1, 0, 1, 2), right
    # for objects 1, 2 and 3: object 0 overruled, objects 1 and 3 put right, object 2 kept.
    after = np.array([[0.3, 0.6, 0.1], [0.6, 0.3, 0.1], [0.2, 0.7, 0.1], [0.1, 0.2, 0.7]])
    changes = context_changes(Y, P, after, ("a", "b", "c"))
    assert changes == {
        "corrected": 2,
        "overruled": 1,
        "corrected_per_class": {"a": 1, "b": 0, "c": 1},
        "overruled_per_class": {"a": 1, "b": 0, "c": 0},
        "errors_before_per_class": {"a": 1, "b": 0, "c": 1},  # objects 1 and 3
    }
    # The counts are the balance the accuracies show.
    assert accuracy(Y, after) - accuracy(Y, P) == pytest.approx((2 - 1) / 4)
    assert context_changes(Y, P, P, ("a", "b", "c"))["corrected"] == 0
    empty = context_changes(np.zeros(0, int), np.zeros((0, 3)), np.zeros((0, 3)), "abc")
    assert empty["overruled"] == 0 and empty["overruled_per_class"] == {"a": 0, "b": 0, "c": 0}


def test_mean_score_table_and_headline_by_hand():
    table = mean_score_table(Y, P, 3)
    np.testing.assert_allclose(table[:, 0], [0.55, 0.35, 0.1])  # mean of rows 0 and 1
    np.testing.assert_allclose(table[:, 1], P[2])
    np.testing.assert_allclose(table[:, 2], P[3])
    assert headline(table) == [True, True, False]
    padded = np.hstack([P, np.zeros((4, 1))])  # a fourth class that no object has
    assert headline(mean_score_table(Y, padded, 4))[3] is None


def test_leave_one_desk_out_never_shares_a_desk():
    scenes = synthetic_desks(4, 2)
    folds = desk_folds(scenes)
    assert [f.name for f in folds] == ["Desk0", "Desk1", "Desk2", "Desk3"]
    for fold in folds:
        train = {scene_group(s) for s in fold.train}
        test = {scene_group(s) for s in fold.test}
        assert train.isdisjoint(test) and test == {fold.name}
        assert len(fold.train) + len(fold.test) == len(scenes)
    with pytest.raises(ValueError, match=r"finds 1 desk.*needs 2 or more"):
        desk_folds(scenes[:2])


def test_paper_folds_are_seeded_and_desk_disjoint():
    scenes = synthetic_desks(8, 5)
    folds = paper_folds(scenes, repeats=3, seed=4)
    assert [f.name for f in folds] == ["repeat 0", "repeat 1", "repeat 2"]
    again = paper_folds(scenes, repeats=3, seed=4)
    for a, b in zip(folds, again, strict=True):
        assert [s.id for s in a.test] == [s.id for s in b.test]
    for fold in folds:
        assert len(fold.train) == 6 and len(fold.test) == 20
        assert set(fold.train_groups).isdisjoint(fold.test_groups)
        assert {scene_group(s) for s in fold.train} == set(fold.train_groups)
    mixed = paper_folds(scenes, repeats=1, seed=4, desk_disjoint=False)[0]
    assert len({s.id for s in mixed.train} | {s.id for s in mixed.test}) == 26
    with pytest.raises(ValueError, match="need 26 scenes"):
        paper_folds(scenes[:10])


def test_class_sets():
    scenes = synthetic_desks(2, 2)
    assert choose_classes(scenes) == pqsr.PAPER_CLASSES
    assert choose_classes(scenes, ["Mug", "Mouse"]) == ("Mug", "Mouse")
    assert choose_classes(scenes, min_count=4) == (
        "Keyboard",
        "Monitor",
        "Mouse",
        "Mug",
        "Phone",
        "Table",
    )
    with pytest.raises(ValueError, match="at least two"):
        choose_classes(scenes, min_count=100)
    assert choose_classes(scenes, "all") == choose_classes(scenes, min_count=1)
    with pytest.raises(ValueError, match="'paper', 'all' or a list"):
        choose_classes(scenes, "most")


def test_others_are_kept_as_references_but_never_scored():
    scene = synthetic_desks(1, 1)[0]
    dropped, scored = restrict(scene, ("Mug", "Mouse"), "drop")
    assert dropped.labels == ["Mouse", "Mug"] and scored.all()
    kept, scored = restrict(scene, ("Mug", "Mouse"), "reference")
    assert len(kept) == len(scene) and scored.sum() == 2
    with pytest.raises(ValueError, match="others"):
        BoxObserver(others="ignore")


@pytest.mark.parametrize("model", ["paper", "learned"])
def test_run_evaluation_reports_folds_and_pool_and_is_deterministic(model):
    scenes = synthetic_desks(4, 2)
    observer = BoxObserver(noise=0.01, seed=3)
    report, pooled = run_evaluation(desk_folds(scenes), observer, [model])[model]
    assert report["model"]["name"] == model
    assert report["n_objects"] == len(scenes) * 6 and report["n_scenes"] == len(scenes)
    assert sum(f["n_objects"] for f in report["folds"]) == report["n_objects"]
    assert 0 <= report["accuracy_before"] <= 1 and 0 <= report["accuracy_after"] <= 1
    np.testing.assert_allclose(pooled.after.sum(axis=1), 1.0)
    assert report["settings"] == observer.describe()
    again, _ = run_evaluation(desk_folds(scenes), BoxObserver(noise=0.01, seed=3), [model])[model]
    assert again["accuracy_after"] == report["accuracy_after"]
    assert again["table3"] == report["table3"]
    with_others, _ = run_evaluation(
        [explicit_fold(scenes[:6], scenes[6:])],  # two test scenes
        BoxObserver(classes=("Mug", "Mouse"), others="reference"),
        [model],
    )[model]
    assert with_others["n_objects"] == 2 * 2


class CountingObserver(BoxObserver):
    """A box front end that records every observation it makes."""

    def __init__(self) -> None:
        super().__init__()
        self.made: dict[str, list] = {}

    def __call__(self, scene):
        observed = super().__call__(scene)
        self.made.setdefault(scene.id, []).append(observed)
        return observed


def test_models_and_folds_share_one_observation_of_each_scene():
    scenes = synthetic_desks(4, 2)
    observer = CountingObserver()
    results = run_evaluation(desk_folds(scenes), observer, ["paper", "learned"])
    # Every scene is measured once, although it is in 3 training folds and 1 test fold and
    # two models use it: both models saw exactly the same features.
    assert sorted(observer.made) == sorted(s.id for s in scenes)
    assert all(len(made) == 1 for made in observer.made.values())
    paper, learned = results["paper"][1], results["learned"][1]
    np.testing.assert_array_equal(paper.y, learned.y)
    assert paper.object_ids == learned.object_ids
    assert not np.array_equal(paper.before, learned.before)  # different perception models
    with pytest.raises(ValueError, match="unknown model"):
        run_evaluation(desk_folds(scenes), observer, ["best"])


def test_classes_without_the_table_evaluate():
    scenes = synthetic_desks(3, 2)
    observer = BoxObserver(classes=("Keyboard", "Mouse", "Monitor"))
    report, _ = run_evaluation(desk_folds(scenes), observer, ["learned"])["learned"]
    assert report["n_objects"] == 3 * len(scenes)


def test_json_document_validates_against_its_schema(tmp_path):
    scenes = synthetic_desks(3, 2)
    results = run_evaluation(desk_folds(scenes), BoxObserver(), ["learned", "paper"])
    document = evaluation_document(results, {"kind": "desk", "group_pattern": "x"})
    jsonschema.validate(json.loads(json.dumps(document)), evaluation_schema())
    assert document["model"]["name"] == "learned" and set(document["models"]) == {
        "learned",
        "paper",
    }
    changes = document["context_changes"]
    assert changes["corrected"] - changes["overruled"] == round(
        (document["accuracy_after"] - document["accuracy_before"]) * document["n_objects"]
    )
    assert sum(changes["corrected_per_class"].values()) == changes["corrected"]
    older = {k: v for k, v in document.items() if k != "context_changes"}
    jsonschema.validate(json.loads(json.dumps(older)), evaluation_schema())  # still valid
    broken = dict(document, accuracy_after=1.5)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(broken, evaluation_schema())
    no_noise = dict(
        document, settings={k: v for k, v in document["settings"].items() if k != "noise"}
    )
    with pytest.raises(jsonschema.ValidationError):  # the box front end records its noise
        jsonschema.validate(no_noise, evaluation_schema())


def test_plots_are_written_and_non_empty(tmp_path):
    scenes = synthetic_desks(2, 2)
    kb = pqsr.SpatialKnowledge().fit(scenes)
    table = np.random.default_rng(0).random((6, 6))
    observed = BoxObserver()(scenes[0])
    k, C = len(observed.scene), len(observed.classes)
    from pqsr.evaluation.runs import Predictions

    pooled = Predictions(
        observed.labels,
        np.eye(C)[observed.labels],
        np.full((k, C), 1 / C),
        np.full((k, C), 1 / C),
        [scenes[0].id] * k,
        observed.scene.ids,
        1,
    )
    figure = evaluated_scene_figure(observed, pooled, range(k), observed.classes)
    assert figure.wrong.count(True) == k - 1  # all but the first class after a uniform tie
    paths = [
        plot_tables([table, table / 100], list(kb.classes_), tmp_path / "t.png"),
        plot_field(kb.field_grid("rightOf", "Keyboard", "Mouse"), tmp_path / "f.png", "t", "l"),
        plot_scene(figure, tmp_path / "s.png"),
    ]
    for path in paths:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5000


def test_a_class_without_objects_draws_an_empty_column_without_warnings(tmp_path):
    # With many classes, a class may have no objects among those scored: its column of the
    # mean-score table is NaN, and the picture leaves it blank rather than warn.
    table = np.array([[0.9, np.nan, 0.2], [0.1, np.nan, 0.8], [0.0, np.nan, 0.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        path = plot_tables([table, table], ["A", "B", "C"], tmp_path / "t.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_field_grid_follows_the_learned_relation():
    kb = pqsr.SpatialKnowledge().fit(synthetic_desks(2, 2))
    grid = kb.field_grid("rightOf", "Keyboard", "Mouse", resolution=41)
    assert grid.values.shape == (41, 41)
    right, left = grid.values[:, grid.x > 0.1].mean(), grid.values[:, grid.x < -0.1].mean()
    assert right > 0 and left == 0  # viewer's right is +x
    with pytest.raises(ValueError, match="unknown relation"):
        kb.field_grid("under", "Keyboard")


def write_bundle(path, scenes):
    """Scenes as a KTH JSON bundle (minimum corners, no table row)."""
    bundle = [
        {
            "file": f"{s.id}.xml",
            "objects": [
                {
                    "name": o.id,
                    "x": float(o.centre[0] - o.extents[0] / 2),
                    "y": float(o.centre[1] - o.extents[1] / 2),
                    "z": 0.0,
                    "roll": 0,
                    "pitch": 0,
                    "yaw": 0.0,
                    "length": float(o.extents[0]),
                    "width": float(o.extents[1]),
                    "height": float(o.extents[2]),
                }
                for o in s.objects
                if o.label != "Table"
            ],
        }
        for s in scenes
    ]
    path.write_text(json.dumps(bundle))
    return path


def test_cli_paper_split_as_the_readme_runs_it(tmp_path):
    """`pqsr evaluate SCENES --model learned,paper --split paper`, on 32 small desks."""
    bundle = write_bundle(tmp_path / "b.json", synthetic_desks(8, 4))
    out = tmp_path / "out.json"
    result = runner.invoke(
        app,
        [
            "evaluate",
            str(bundle),
            "--model",
            "learned,paper",
            "--split",
            "paper",
            "--repeats",
            "3",
            "--json",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    document = json.loads(out.read_text())
    jsonschema.validate(document, evaluation_schema())
    assert document["split"] == {
        "kind": "paper",
        "group_pattern": "^([^_]+)",
        "repeats": 3,
        "seed": 0,
        "n_train": 6,
        "n_test": 20,
        "desk_disjoint": True,
        "sources": [str(bundle)],
    }
    assert len(document["folds"]) == 3 and document["n_objects"] == 3 * 20 * 6
    for fold in document["folds"]:
        assert len(fold["train_scenes"]) == 6 and len(fold["test_scenes"]) == 20
        assert set(fold["train_groups"]).isdisjoint(fold["test_groups"])
    # 6 training scenes of at most two desks: too few to validate context on.
    assert document["models"]["learned"]["model"]["context"].startswith("none")


def test_cli_min_count_chooses_the_classes_as_the_readme_runs_it(tmp_path):
    """`--min-count N`: every class with at least N objects in the scenes given."""
    scenes = synthetic_desks(3, 2)
    lamp = SceneObject.from_yaw("Lamp", "Lamp", [0.2, 0.7, 0.2], 0.0, [0.15, 0.15, 0.4])
    scenes = [s.replace(objects=[*s.objects, lamp]) if i < 3 else s for i, s in enumerate(scenes)]
    bundle = write_bundle(tmp_path / "b.json", scenes)
    out = tmp_path / "out.json"
    result = runner.invoke(
        app,
        ["evaluate", str(bundle), "--min-count", "3", "--others", "reference", "--json", str(out)],
    )
    assert result.exit_code == 0, result.output
    classes = json.loads(out.read_text())["settings"]["classes"]
    assert classes == ["Keyboard", "Lamp", "Monitor", "Mouse", "Mug", "Phone", "Table"]
    result = runner.invoke(app, ["evaluate", str(bundle), "--min-count", "4", "--json", str(out)])
    assert "Lamp" not in json.loads(out.read_text())["settings"]["classes"]
    result = runner.invoke(app, ["evaluate", str(bundle), "--min-count", "100"])
    assert result.exit_code == 2 and result.stderr.startswith(
        "error: --min-count: 100 leaves 0 of the 7"
    )


def test_cli_evaluate_explicit_split_writes_json_and_report(tmp_path):
    folder = tmp_path / "desks"
    folder.mkdir()
    scenes = synthetic_desks(3, 2)
    write_bundle(folder / "train.json", scenes[:4])
    write_bundle(folder / "test.json", scenes[4:])
    out, report = tmp_path / "out.json", tmp_path / "rep"
    result = runner.invoke(
        app,
        [
            "evaluate",
            "--train",
            str(folder / "train.json"),
            "--test",
            str(folder / "test.json"),
            "--json",
            str(out),
            "--report",
            str(report),
        ],
    )
    assert result.exit_code == 0, result.output
    assert "Table 2 analogue" in result.output and "Table 3 analogue" in result.output
    document = json.loads(out.read_text())
    jsonschema.validate(document, evaluation_schema())
    assert document["split"]["kind"] == "explicit" and document["n_scenes"] == 2
    assert {p.name for p in report.iterdir()} >= {"tables_learned.png", "scene_1.png"}


def test_cli_evaluate_writes_every_objects_answers(tmp_path):
    bundle = tmp_path / "desks.json"
    write_bundle(bundle, synthetic_desks(3, 2))
    out, table = tmp_path / "out.json", tmp_path / "answers.csv"
    result = runner.invoke(
        app,
        [
            "evaluate",
            str(bundle),
            "--model",
            "learned,paper",
            "--json",
            str(out),
            "--predictions",
            str(table),
        ],
    )
    assert result.exit_code == 0, result.output
    assert "answers.csv" in result.output.replace("\n", "")  # the path may wrap
    document = json.loads(out.read_text())
    rows = list(csv.DictReader(table.open()))
    assert tuple(rows[0]) == PREDICTION_COLUMNS
    for name, report in document["models"].items():
        mine = [r for r in rows if r["model"] == name]
        assert len(mine) == report["n_objects"]
        right_before = np.array([r["true"] == r["before"] for r in mine])
        right_after = np.array([r["true"] == r["after"] for r in mine])
        assert right_after.mean() == pytest.approx(report["accuracy_after"])
        assert int(np.sum(right_before & ~right_after)) == report["context_changes"]["overruled"]
        log_loss_after = -np.mean(np.log(np.maximum([float(r["true_after"]) for r in mine], 1e-15)))
        assert log_loss_after == pytest.approx(report["log_loss_after"], abs=1e-4)
        for fold in report["folds"]:  # each row names the fold that tested its scene
            assert {r["scene"] for r in mine if r["fold"] == fold["name"]} <= set(
                fold["test_scenes"]
            )
    before = bundle.read_bytes()  # never written over an input
    result = runner.invoke(app, ["evaluate", str(bundle), "--predictions", str(bundle)])
    assert result.exit_code == 2 and bundle.read_bytes() == before


def test_cli_evaluate_and_field_errors(tmp_path):
    result = runner.invoke(app, ["evaluate"])
    assert result.exit_code == 2 and "no scenes given" in result.stderr
    (tmp_path / "a.json").write_text("[]")
    result = runner.invoke(app, ["evaluate", "--train", str(tmp_path / "a.json")])
    assert result.exit_code == 2 and result.stderr.startswith(
        "error: --train: and --test go together"
    )
    kb = tmp_path / "k.json"
    pqsr.SpatialKnowledge().fit(synthetic_desks(2, 1)).save(kb)
    field = ["field", "--knowledge", str(kb), "--out", str(tmp_path / "f.png")]
    result = runner.invoke(app, [*field, "--relation", "rightOf", "--reference", "Teapot"])
    assert result.exit_code == 2 and "unknown class 'Teapot'" in result.stderr
    result = runner.invoke(app, [*field, "--relation", "behind", "--reference", "Keyboard"])
    assert result.exit_code == 0 and (tmp_path / "f.png").stat().st_size > 5000


@pytest.mark.slow  # every KTH fold: CI runs it with -m slow
def test_real_desks_leave_one_desk_out(kth_json, tmp_path):
    out, report = tmp_path / "out.json", tmp_path / "rep"
    result = runner.invoke(
        app,
        [
            "evaluate",
            str(kth_json),
            "--split",
            "desk",
            "--json",
            str(out),
            "--report",
            str(report),
            "--model",
            "learned,paper",
            "--workers",
            "2",  # the same numbers as serially (tested), in half the time
        ],
    )
    assert result.exit_code == 0, result.output
    assert "Models side by side" in result.output
    document = json.loads(out.read_text())
    jsonschema.validate(document, evaluation_schema())
    assert document["n_scenes"] == 351 and len(document["folds"]) == 15
    for fold in document["folds"]:
        assert set(fold["train_groups"]).isdisjoint(fold["test_groups"])
        assert not set(fold["train_scenes"]) & set(fold["test_scenes"])
    # The paper's method: far above always guessing the most common class, and context helps.
    paper = document["models"]["paper"]
    counts = document["objects_per_class"]
    majority = max(counts.values()) / sum(counts.values())
    assert paper["accuracy_before"] > majority + 0.4
    assert paper["accuracy_after"] > paper["accuracy_before"]
    # The default model (issue 6 targets): >= 0.94, macro-F1 >= 0.85, lower log-loss.
    assert document["model"]["name"] == "learned"
    assert document["accuracy_after"] >= 0.94 and document["macro_f1_after"] >= 0.85
    assert document["log_loss_after"] < document["log_loss_before"]
    assert len(list(report.glob("field_paper_*.png"))) >= 4
    assert len(list(report.glob("field_learned_*.png"))) >= 2


def test_folds_on_two_processes_and_on_dask_give_the_same_results():
    scenes = synthetic_desks(4, 1)
    folds = desk_folds(scenes)
    observer = BoxObserver()
    serial = run_evaluation(folds, observer, ["learned", "paper"])
    for where in ({"workers": 2}, {"workers": 2, "scheduler": "local"}):
        other = run_evaluation(folds, observer, ["learned", "paper"], **where)
        for name in ("learned", "paper"):
            assert json.dumps(other[name][0], default=str) == json.dumps(
                serial[name][0], default=str
            )
            np.testing.assert_array_equal(other[name][1].after, serial[name][1].after)


def test_the_model_study_trains_on_fewer_desks_and_noisier_boxes(tmp_path):
    from pqsr.cli import app
    from pqsr.evaluation.model_study import fewer_desks, model_study

    scenes = synthetic_desks(4, 2)
    folds = desk_folds(scenes)
    cut = fewer_desks(folds[0], 1, seed=0)
    assert len(cut.train_groups) == 1 and len(cut.train) == 2 and cut.test == folds[0].test
    assert fewer_desks(folds[0], 1, seed=0) == cut  # seeded
    assert fewer_desks(folds[0], 9, seed=0) is folds[0]
    result = model_study(scenes, ["paper", "metric"], desks=[1, 3], noises=[0.0, 0.04])
    assert set(result["desks"]) == {"1", "3"} and set(result["noise"]) == {"0", "0.04"}
    for point in [*result["desks"].values(), *result["noise"].values()]:
        for figures in point.values():
            assert 0 <= figures["accuracy_after"] <= 1 and figures["log_loss_after"] >= 0
    # Noisier boxes make perception worse.
    noisy, clean = result["noise"]["0.04"]["paper"], result["noise"]["0"]["paper"]
    assert noisy["accuracy_before"] <= clean["accuracy_before"]
    from pqsr.io.annotations import kth_xml

    bundle = tmp_path / "desks"
    bundle.mkdir()
    for scene in scenes:
        (bundle / f"{scene.id}.xml").write_text(kth_xml(scene, f"{scene.id}.pcd"))
    command = [
        "study",
        str(bundle),
        "--out",
        str(tmp_path / "s"),
        "--model",
        "paper",
        "--desks",
        "1",
        "--noise",
        "0.01",
    ]
    outcome = CliRunner().invoke(app, command)
    assert outcome.exit_code == 0, outcome.output
    assert (tmp_path / "s" / "study.png").stat().st_size > 10000
    assert json.loads((tmp_path / "s" / "study.json").read_text())["desks"]["1"]["paper"]
    bad = CliRunner().invoke(
        app, ["study", str(bundle), "--out", str(tmp_path / "t"), "--desks", "one"]
    )
    assert bad.exit_code == 2 and "error: --desks: takes whole numbers" in bad.output
    (tmp_path / "a file").write_text("kept")
    refused = {  # four desks: a fold trains on three
        ("--desks", "4"): "--desks: 4 is more than the 3 training desks of a fold",
        ("--desks", ""): "--desks: needs numbers of desks of 1 or more",
        ("--desks", "0,1"): "--desks: needs numbers of desks of 1 or more",
        ("--noise", "nan"): "--noise: needs finite noises of 0 m or more",
        ("--out", str(tmp_path / "a file")): "is a file, not a folder to write into",
    }
    for options, message in refused.items():
        given = ["study", str(bundle), "--out", str(tmp_path / "t"), "--model", "paper"]
        bad = CliRunner().invoke(app, [*given, *options])
        assert bad.exit_code == 2 and f"{message}" in bad.output, (options, bad.output)
    assert not (tmp_path / "t").exists() and (tmp_path / "a file").read_text() == "kept"
