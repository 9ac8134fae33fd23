"""The whole recogniser: model files, re-ranking any detector, calibration, Unknown."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from cloudgen import desk_cloud
from conftest import KTH_JSON, need, synthetic_desks
from test_evaluation import write_bundle
from typer.testing import CliRunner

from pqsr.cli import app
from pqsr.core.scene import SceneObject
from pqsr.errors import KnowledgeFileError
from pqsr.evaluation.runs import desk_folds, run_evaluation
from pqsr.evaluation.simulated_detectors import ConfusionDetector, TrueClassDetector, make_detector
from pqsr.io.annotations import load_scenes
from pqsr.io.clouds import write_pcd
from pqsr.models.base import TEMPERATURE_GRID
from pqsr.models.registry import MODELS, load_model, make_model, save_model
from pqsr.perception.front_ends import BoxObserver
from pqsr.pipeline.training import train_model

runner = CliRunner()


@pytest.fixture(scope="module")
def observations():
    observer = BoxObserver()
    return [observer(s) for s in synthetic_desks(4, 3)]


@pytest.fixture(scope="module")
def learned_on_all(observations):
    """A learned model fitted on every observation, shared by the tests that only use it."""
    return make_model("learned").fit(observations)


@pytest.fixture(scope="module")
def learned_on_nine(observations):
    """A learned model fitted on the first nine observations (the rest are held out)."""
    return make_model("learned").fit(observations[:9])


@pytest.fixture(scope="module")
def learned_file(learned_on_all, tmp_path_factory):
    """One saved learned model's text, which the damaged-file tests each edit a copy of."""
    path = tmp_path_factory.mktemp("model") / "m.json"
    save_model(learned_on_all, path)
    return path.read_text()


@pytest.mark.parametrize("name", list(MODELS))
def test_model_file_round_trip_is_exact(tmp_path, observations, name):
    model = make_model(name).fit(observations[:9])
    path = tmp_path / "m.json"
    save_model(model, path, front_end={"front_end": "box"}, sources=["x.json"])
    loaded = load_model(path)
    assert loaded.get_params() == model.get_params() and loaded.classes_ == model.classes_
    item = observations[10]
    before, after = model.recognise(item), loaded.recognise(item)
    for a, b in zip(before.__dict__.values(), after.__dict__.values(), strict=True):
        np.testing.assert_array_equal(a, b)
    P = np.random.default_rng(0).dirichlet(np.ones(6), size=len(item.scene))
    np.testing.assert_array_equal(model.rerank(item.scene, P), loaded.rerank(item.scene, P))
    document = json.loads(path.read_text())
    assert document["front_end"] == {"front_end": "box"} and document["training"]["n_scenes"] == 9
    assert document["features"] == list(BoxObserver.features)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.update(format="pqsr-knowledge"), "not a pqsr model file"),
        (lambda d: d.update(format_version=1), "model format version 1 is not supported"),
        (lambda d: d.update(format_version=True), "model format version True"),
        (lambda d: d.pop("perception"), "missing field"),
        (lambda d: d.update(model="best"), "unknown model 'best'"),
        (lambda d: d["context"].update(coef=[[1.0]]), "context 'coef' must be finite"),
        (lambda d: d.update(prior=[0.5, 0.5]), "'prior' must be 6 positive numbers"),
        (lambda d: d.update(calibration={"tau": -1, "beta": 0}), "tau > 0"),
        (lambda d: d["perception"].update(classes=[0, 1, 2, 3, 4, 9]), "outside the model's"),
        (lambda d: d.update(unknown_threshold=float("nan")), "NaN is not a JSON number"),
        (lambda d: d.update(context_weight=float("-inf")), "-Infinity is not a JSON number"),
        (lambda d: d.update(unknown_threshold="1e999"), "must be a finite number"),
        (
            lambda d: d["training"].update(perception_from={"temperature": 0}),
            "temperature' must be a positive number",
        ),
        (
            lambda d: d["training"].update(perception_from={"uniform": "0.1"}),
            "uniform' must be a number in",
        ),
        (lambda d: d["training"].update(perception_from=[]), "must be a mapping"),
    ],
)
def test_damaged_model_files_are_refused_naming_the_file(tmp_path, learned_file, edit, message):
    path = tmp_path / "m.json"
    document = json.loads(learned_file)
    edit(document)
    # A number too large for a float (written as a quoted string above) reads as infinity.
    path.write_text(json.dumps(document).replace('"1e999"', "1e999"))
    with pytest.raises(KnowledgeFileError, match=message) as caught:
        load_model(path)
    assert str(caught.value).startswith(str(path))


def test_detectors_by_hand(observations):
    item = observations[0]
    P = TrueClassDetector(0.6)(item)
    assert P[0].tolist() == pytest.approx([0.6, 0.08, 0.08, 0.08, 0.08, 0.08])
    np.testing.assert_allclose(P.sum(axis=1), 1.0)
    confusion = np.diag([10.0] * 6)
    confusion[3, 4] = confusion[4, 3] = 10.0  # mice and mugs taken for each other half the time
    detector = ConfusionDetector(confusion)
    Q = detector(item, seed=1)
    np.testing.assert_array_equal(Q, detector(item, seed=1))  # seeded per scene
    mouse = item.scene.labels.index("Mouse")
    assert Q[mouse, 3] == pytest.approx(Q[mouse, 4])  # the posterior of either draw: 50/50
    with pytest.raises(ValueError, match="true:P"):
        make_detector("always", [])
    with pytest.raises(ValueError, match=r"in \(0, 1\)"):
        make_detector("true:1.5", [])


def test_calibration_never_does_worse_than_the_default_on_its_data(observations, learned_on_nine):
    held = observations[9:]
    detector = TrueClassDetector(0.6)  # always right, and under-states itself
    scenes = [o.scene for o in held]
    given = [detector(o) for o in held]
    labels = [np.where(o.scored, o.labels, -1) for o in held]

    def right(model):
        return sum(
            int(np.sum(np.argmax(model.rerank(s, P), axis=1)[y >= 0] == y[y >= 0]))
            for s, P, y in zip(scenes, given, labels, strict=True)
        )

    default = right(learned_on_nine)
    model = copy.deepcopy(learned_on_nine).calibrate(scenes, given, labels)
    calibration = model.calibration_
    assert calibration["log_loss"] <= calibration["log_loss_detector"]
    assert right(model) >= default  # never fewer right than the default on its data
    # The same scenes twelve times over: where the default overrules this detector, the
    # detector's lead is now evidence enough, and every answer is its own.
    many = copy.deepcopy(learned_on_nine).calibrate(scenes * 12, given * 12, labels * 12)
    assert right(many) == sum(int(np.sum(y >= 0)) for y in labels)
    with pytest.raises(ValueError, match="tau = 1 and beta = 0"):
        model.calibrate([held[0].scene], [detector(held[0])], [labels[0]], tau_grid=(2.0,))


def test_the_learned_context_term_ignores_how_sharp_the_detector_is(observations, learned_on_nine):
    """It sees neighbours as their most likely class and never the object's own row."""
    model = learned_on_nine
    item = observations[10]
    soft = TrueClassDetector(0.5)(item)
    sharp = TrueClassDetector(0.99)(item)
    np.testing.assert_allclose(
        model.context_log_ratio(item.scene, soft), model.context_log_ratio(item.scene, sharp)
    )
    changed = soft.copy()
    changed[2] = np.roll(changed[2], 1)  # another class for one object: its own row is not used
    np.testing.assert_allclose(
        model.context_log_ratio(item.scene, changed)[2],
        model.context_log_ratio(item.scene, soft)[2],
    )


def test_unknown_flags_what_is_unlike_every_class(observations, learned_on_all):
    model = learned_on_all
    observer = BoxObserver(others="reference")
    scene = synthetic_desks(1, 1, seed=9)[0]
    wardrobe = SceneObject.from_yaw("Wardrobe", "Wardrobe", [0.2, 0.6, 0.9], 0.0, [1.2, 0.6, 1.8])
    item = observer(scene.replace(objects=[*scene.objects, wardrobe]))
    unknown = model.unknown(item)
    assert unknown[item.scene.ids.index("Wardrobe")] and not unknown[item.scored].any()
    rejected = np.concatenate([model.unknown(o)[o.scored] for o in observations])
    assert rejected.mean() <= 0.05  # about unknown_quantile of the training objects
    never = make_model("learned", unknown_quantile=0.0, trees=0).fit(
        observations
    )  # no trees: not tested
    assert not never.unknown(item).any()


def test_detector_evaluation_reports_before_after_and_calibration():
    scenes = synthetic_desks(4, 3)
    folds = desk_folds(scenes)
    results = run_evaluation(
        folds, BoxObserver(), ["learned", "paper"], detector="true:0.75", calibrate=True
    )
    for report, _ in results.values():
        assert report["accuracy_before"] == 1.0  # the simulated detector is always right
        assert report["detector"] == {"spec": "true:0.75", "calibrated": True, "seed": 0}
        assert report["model"]["calibration"]["tau"] >= 1
        assert report["log_loss_after"] <= report["log_loss_before"]
    with pytest.raises(ValueError, match="calibrate needs a --detector"):
        run_evaluation(folds, BoxObserver(), ["learned"], calibrate=True)


def test_cli_train_rerank_calibrate_and_detect_with_either_model(tmp_path):
    scenes = synthetic_desks(4, 3)
    bundle = write_bundle(tmp_path / "train.json", scenes[:9])
    held = write_bundle(tmp_path / "held.json", scenes[9:])
    for name in ("learned", "paper"):
        model = tmp_path / f"{name}.json"
        result = runner.invoke(app, ["train", str(bundle), "--model", name, "--out", str(model)])
        assert result.exit_code == 0, result.output
        assert f"trained {name} on" in result.output and load_model(model).name == name
        (scene,) = [s for s in load_scenes(held) if s.id == scenes[9].id]
        probs = {
            o.id: {o.label: 0.6, "Mug": 0.4} if o.label != "Mug" else {"Mug": 1.0}
            for o in scene.objects
            if o.label != "Table"
        }
        (tmp_path / "p.json").write_text(json.dumps(probs))
        out = tmp_path / "o.json"
        result = runner.invoke(
            app,
            [
                "rerank",
                "--model",
                str(model),
                "--scene",
                str(held),
                "--scene-id",
                scene.id,
                "--probs",
                str(tmp_path / "p.json"),
                "--out",
                str(out),
            ],
        )
        assert result.exit_code == 0, result.output
        document = json.loads(out.read_text())
        assert document["model"] == str(model) and "context_log_ratio" in document["objects"]["Mug"]
        outputs = {
            s.id: {o.id: {o.label: 0.6, "Phone": 0.4} for o in s.objects} for s in load_scenes(held)
        }
        (tmp_path / "outputs.json").write_text(json.dumps(outputs))
        calibrated = tmp_path / f"{name}_cal.json"
        result = runner.invoke(
            app,
            [
                "calibrate",
                str(held),
                "--model",
                str(model),
                "--probs",
                str(tmp_path / "outputs.json"),
                "--out",
                str(calibrated),
            ],
        )
        assert result.exit_code == 0, result.output
        fitted = load_model(calibrated).calibration_
        assert fitted["log_loss"] <= fitted["log_loss_detector"]  # surer than 0.6, rightly
        assert json.loads(calibrated.read_text())["sources"] == [str(bundle)]  # kept
    cloud, _ = desk_cloud()
    write_pcd(tmp_path / "desk.pcd", cloud)
    result = runner.invoke(
        app,
        [
            "detect",
            str(tmp_path / "desk.pcd"),
            "--model",
            str(tmp_path / "learned.json"),
            "--json",
            str(tmp_path / "d.json"),
            "--unknown",
            "off",
        ],
    )
    assert result.exit_code == 0, result.output
    segments = json.loads((tmp_path / "d.json").read_text())["segments"]
    assert len(segments) == 3 and not any(s["unknown"] for s in segments)
    result = runner.invoke(app, ["detect", str(tmp_path / "desk.pcd"), "--json", "x.json"])
    assert result.exit_code == 2 and result.stderr.startswith("error: --model: needed")
    result = runner.invoke(
        app,
        [
            "detect",
            str(tmp_path / "desk.pcd"),
            "--model",
            str(tmp_path / "o.json"),
            "--json",
            "x.json",
        ],
    )
    assert result.exit_code == 2 and "not a pqsr model file" in result.stderr


def test_a_trained_file_scores_held_out_desks_as_evaluate_does(tmp_path):
    """pqsr train on all desks but one, then the model file on that desk == pqsr evaluate."""
    scenes = synthetic_desks(5, 3)
    train_file = write_bundle(tmp_path / "train.json", scenes[:12])
    test_file = write_bundle(tmp_path / "test.json", scenes[12:])
    model, _ = train_model([train_file])
    save_model(model, tmp_path / "m.json")
    loaded = load_model(tmp_path / "m.json")
    observer = BoxObserver()
    right = total = 0
    for scene in load_scenes(test_file):
        item = observer(scene)
        right += int(
            np.sum(
                np.argmax(loaded.predict_proba(item), axis=1)[item.scored]
                == item.labels[item.scored]
            )
        )
        total += int(item.scored.sum())
    out = tmp_path / "e.json"
    result = runner.invoke(
        app, ["evaluate", "--train", str(train_file), "--test", str(test_file), "--json", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert json.loads(out.read_text())["accuracy_after"] == right / total


@pytest.mark.slow  # every KTH fold: CI runs it with -m slow
def test_real_desks_a_model_file_reproduces_the_held_out_desk(tmp_path):
    need(KTH_JSON)
    from pqsr.evaluation.runs import predict_fold

    scenes = load_scenes(KTH_JSON)
    fold = desk_folds(scenes)[0]
    observer = BoxObserver()
    train = [observer(s) for s in fold.train]
    model = make_model("learned").fit(train)
    save_model(model, tmp_path / "m.json")
    test = [observer(s) for s in fold.test]
    direct = predict_fold(model, test, 6)
    through_file = predict_fold(load_model(tmp_path / "m.json"), test, 6)
    np.testing.assert_array_equal(direct.after, through_file.after)
    report = run_evaluation([fold], observer, ["learned"])["learned"][0]
    accuracy = float(np.mean(np.argmax(through_file.after, axis=1) == through_file.y))
    assert accuracy == report["accuracy_after"]


def test_the_boosted_context_is_chosen_out_of_desk_saved_and_seeded(tmp_path, observations):
    from pqsr.models.learned import BOOSTED_GRID

    auto = make_model("learned", trees=10).fit(observations)
    losses = auto.cv_boosted_log_loss_
    assert set(losses) == set(BOOSTED_GRID)
    assert auto.boosted_weight_ == min(losses, key=losses.__getitem__)
    assert (auto.boosted_ is None) == (auto.boosted_weight_ == 0)
    fixed = make_model("learned", trees=10, boosted_weight=0.5).fit(observations)
    plain = make_model("learned", trees=0).fit(observations)
    assert fixed.boosted_ is not None and plain.boosted_ is None and not plain.cv_boosted_log_loss_
    item = observations[4]
    with_trees, without = fixed.recognise(item).after, plain.recognise(item).after
    np.testing.assert_allclose(with_trees.sum(axis=1), 1.0)
    assert not np.allclose(with_trees, without)  # the trees move the distributions
    # the stacked part is the same without the trees: trees=0 is the stacked model
    np.testing.assert_array_equal(
        plain.recognise(item).after,
        make_model("learned", boosted_weight=0.0).fit(observations).recognise(item).after,
    )
    path = tmp_path / "m.json"
    save_model(fixed, path)
    np.testing.assert_array_equal(load_model(path).recognise(item).after, with_trees)
    again = make_model("learned", trees=10, boosted_weight=0.5).fit(observations)
    np.testing.assert_array_equal(again.recognise(item).after, with_trees)
    document = json.loads(path.read_text())
    document["boosted"]["n_features"] += 1
    path.write_text(json.dumps(document))
    with pytest.raises(KnowledgeFileError, match="boosted context must take"):
        load_model(path)


def test_behind_a_detector_joint_labelling_labels_each_scene_at_once(observations, learned_on_nine):
    from pqsr.evaluation.runs import predict_fold

    model = copy.copy(learned_on_nine)
    model.joint = "icm"
    detector = make_detector("a=0.6,p=0.6", observations[:9])
    held = observations[9:]
    jointly = predict_fold(model, held, 6, detector, seed=3, jointly=True)
    alone = predict_fold(model, held, 6, detector, seed=3)
    expected = np.concatenate(
        [model.label_jointly(o.scene, detector(o, 3))[1][o.scored] for o in held]
    )
    np.testing.assert_allclose(jointly.after, expected)
    assert not np.allclose(jointly.after, alone.after)  # the flag is not ignored
    np.testing.assert_allclose(
        alone.after,
        np.concatenate([model.rerank(o.scene, detector(o, 3))[o.scored] for o in held]),
    )


@pytest.mark.parametrize("name", ["learned", "paper"])
def test_perception_taken_from_other_data_keeps_the_context(tmp_path, observations, name):
    """Context from many annotated desks, perception from few clouds, as real data comes."""
    context_from = [BoxObserver(seed=5)(s) for s in synthetic_desks(5, 2, seed=3)]
    model = make_model(name).fit(context_from)
    scene = observations[0].scene
    flat = np.full((len(scene), 6), 1 / 6)
    knowledge = model.context_log_ratio(scene, flat)
    model.take_perception_from(observations)
    assert model.perception_is_separate()
    figures = model.training_["perception_from"]
    assert figures["n_scenes"] == len(observations)
    assert figures["groups"] == sorted({o.group for o in observations})
    assert model.training_["n_scenes"] == len(context_from)  # the context's data, kept
    np.testing.assert_allclose(model.context_log_ratio(scene, flat), knowledge)
    assert model.calibration_ is not None  # to the new perception, desk by desk out of it
    assert figures["uniform"] >= model._default_uniform()
    assert figures["temperature"] in TEMPERATURE_GRID
    item = observations[5]
    result = model.recognise(item)
    np.testing.assert_allclose(result.before, model.perceive(item))
    np.testing.assert_allclose(result.after, model.rerank(item.scene, result.before))
    path = tmp_path / "m.json"
    save_model(model, path)
    loaded = load_model(path)
    assert loaded.perception_is_separate()
    np.testing.assert_allclose(loaded.recognise(item).after, result.after)
    fixed = make_model(name).fit(context_from)
    for bad in ((), (0.0,), (np.nan,), ("2",)):  # refused before anything is changed
        with pytest.raises(ValueError, match="temperatures must be positive"):
            fixed.take_perception_from(observations, bad)
    for bad_sd in (0.0, -1.0, np.inf, np.nan):
        with pytest.raises(ValueError, match="prior_sd must be a positive number"):
            fixed.take_perception_from(observations, prior_sd=bad_sd)
    assert not fixed.perception_is_separate()
    fixed.take_perception_from(observations, (5.0,))
    assert fixed.training_["perception_from"]["temperature"] == 5.0
    with pytest.raises(ValueError, match="model's classes"):
        make_model(name).fit(context_from).take_perception_from(
            [BoxObserver(classes=("Table", "Mug"))(s) for s in synthetic_desks(2, 1)]
        )


def test_perception_of_other_features_than_the_context_saves_and_loads(tmp_path, observations):
    """The demo's case: the context (its boosted trees too) fitted on annotated boxes, the
    perception on clouds, whose features are others; the model file must load back."""
    import dataclasses

    context_from = [BoxObserver(seed=5)(s) for s in synthetic_desks(5, 2, seed=3)]
    model = make_model("learned", boosted_weight=0.5).fit(context_from)
    assert model.boosted_ is not None
    rng = np.random.default_rng(0)
    clouds = [
        dataclasses.replace(
            o,
            features=np.column_stack([o.features, rng.normal(size=len(o.features))]),
            feature_names=(*o.feature_names, "extra"),
        )
        for o in observations
    ]
    model.take_perception_from(clouds)
    assert model.features_ == (*observations[0].feature_names, "extra")
    path = tmp_path / "m.json"
    save_model(model, path)
    loaded = load_model(path)
    np.testing.assert_allclose(loaded.recognise(clouds[5]).after, model.recognise(clouds[5]).after)


def test_evaluation_can_take_context_from_other_scenes():
    scenes = synthetic_desks(4, 2)
    context_from = [BoxObserver(seed=1)(s) for s in synthetic_desks(6, 2, seed=8)]
    results = run_evaluation(
        desk_folds(scenes)[:2], BoxObserver(), ["paper"], context_from=context_from
    )
    report = results["paper"][0]
    assert report["context_from"] == {"n_scenes": 12, "n_groups": 6}
    assert report["folds"][0]["accuracy_before"] > 0.5
    with pytest.raises(ValueError, match="takes the context from the training scenes"):
        run_evaluation(
            desk_folds(scenes),
            BoxObserver(),
            ["paper"],
            detector="true:0.8",
            calibrate=True,
            context_from=context_from,
        )


def test_many_desks_share_a_bounded_number_of_inner_perceptions(monkeypatch, observations):
    import pqsr.models.base as base

    monkeypatch.setattr(base, "INNER_FOLDS", 3)
    many = [BoxObserver()(s) for s in synthetic_desks(7, 1, seed=2)]
    fitted_without: list[set[str]] = []

    def make(items):
        fitted_without.append({o.group for o in many} - {o.group for o in items})
        return len(fitted_without) - 1

    inner = make_model("paper")._inner_perceptions(many, make)
    assert len(fitted_without) == 3
    assert sorted(inner) == sorted({o.group for o in many})
    for group, index in inner.items():
        assert group in fitted_without[index]  # every desk perceived by one fitted without it


def _perception_of(log_p):
    """A perception that gives every object the log-probabilities ``log_p`` (C,)."""
    from types import SimpleNamespace

    log_p = np.asarray(log_p, dtype=float)

    def logs(X):
        return np.tile(log_p - np.logaddexp.reduce(log_p), (len(X), 1))

    return SimpleNamespace(
        classes_=np.arange(len(log_p)),
        predict_log_proba=logs,
        predict_proba=lambda X: np.exp(logs(X)),
    )


def test_perception_is_tempered_before_the_uniform_share_is_mixed_in():
    from pqsr.models.fitting import perceive_with

    perception = _perception_of(np.log([0.9, 0.1]))
    X = np.zeros((2, 1))
    # sqrt(0.9) : sqrt(0.1) = 3 : 1, then a fifth of (1/2, 1/2) mixed in.
    np.testing.assert_allclose(perceive_with(perception, X, 2, 0.2, 2.0)[0], [0.7, 0.3])
    np.testing.assert_allclose(perceive_with(perception, X, 2, 0.0, 1.0)[0], [0.9, 0.1])
    # 0.9^2 : 0.1^2 = 81 : 1 below 1.
    np.testing.assert_allclose(perceive_with(perception, X, 2, 0.0, 0.5)[0], [81 / 82, 1 / 82])


def test_the_temperature_and_uniform_share_of_a_perception_fitted_apart():
    from types import SimpleNamespace

    from pqsr.models.base import UNIFORM_GRID, _tempering_for

    def item(labels, group="a"):
        n = len(labels)
        return SimpleNamespace(
            scored=np.ones(n, bool), labels=np.array(labels), features=np.zeros((n, 1)), group=group
        )

    certain = {"a": _perception_of([0.0, -np.inf])}
    # Always right and certain: tempering changes nothing and a share only costs, so (1, floor).
    assert _tempering_for(certain, [item([0, 0])], 2, 0.01) == (1.0, 0.01)
    # Certain and wrong: a share raises the truth from 0, as much as the grid allows.
    assert _tempering_for(certain, [item([1])], 2, 0.01) == (1.0, max(UNIFORM_GRID))
    # Sure of itself at (0.998, 0.0015, 0.0005), right on 9 of 10, the one wrong a class 1.
    # At T = 2, (0.94238, 0.03653, 0.02109) with 0.05 of a uniform mixed in is (0.91193,
    # 0.05137, 0.03670): log-loss -(9 log 0.91193 + log 0.05137) / 10 = 0.3798, the least of
    # the grids; the best untempered is 0.3995 (u = 0.2), as a share raises class 2 as much
    # as the class the perception put second. The prior on log T (sd 1) costs T = 2
    # log(2)^2 / 2 = 0.2402: on these 10 objects 3.798 + 0.240 = 4.038 is more than T = 1's
    # 3.995, so the data are too few to leave 1; on 30 such objects 11.394 + 0.240 = 11.634
    # is less than 11.984, and T = 2 is taken.
    sure = {"a": _perception_of(np.log([0.998, 0.0015, 0.0005]))}
    ten, thirty = [item([0] * 9 + [1])], [item([0] * 9 + [1])] * 3
    assert _tempering_for(sure, ten, 3, 0.01) == (1.0, 0.2)
    assert _tempering_for(sure, thirty, 3, 0.01) == (2.0, 0.05)
    assert _tempering_for(sure, thirty, 3, 0.1) == (2.0, 0.1)  # the floor holds
    assert _tempering_for(sure, [], 3, 0.03) == (1.0, 0.03)
    # One temperature given: it is the one taken, the share still chosen.
    assert _tempering_for(sure, ten, 3, 0.01, (5.0,))[0] == 5.0
    # A wider prior (sd 2) costs T = 2 log(2)^2 / 8 = 0.0601: 3.798 + 0.060 = 3.858 < 3.995,
    # and the ten objects now leave 1; a narrower one (sd 0.5, 0.961) keeps even the thirty.
    assert _tempering_for(sure, ten, 3, 0.01, prior_sd=2.0) == (2.0, 0.05)
    assert _tempering_for(sure, thirty, 3, 0.01, prior_sd=0.5) == (1.0, 0.2)
