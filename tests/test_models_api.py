"""One model interface: the abstract base, its constraints, and a model added in one file.

scikit-learn's API checks that apply to the scene models (clone, get/set params, repr, no work
in ``__init__``) are run here; its data checks are not, because ``fit`` takes observations of
scenes, not an ``(X, y)`` matrix (see :class:`pqsr.models.base.SceneModel`).
"""

from __future__ import annotations

import inspect
import json

import numpy as np
import pytest
from conftest import synthetic_desks
from sklearn.base import clone
from sklearn.utils.estimator_checks import (
    check_get_params_invariance,
    check_no_attributes_set_in_init,
    check_parameters_default_constructible,
    check_set_params,
)
from tiny_model import CooccurrenceModel
from typer.testing import CliRunner

from pqsr.cli import app
from pqsr.models import registry
from pqsr.models.base import SceneModel
from pqsr.perception.front_ends import BoxObserver

runner = CliRunner()
NAMES = list(registry.MODELS)


@pytest.mark.parametrize("name", NAMES)
def test_scene_models_pass_the_estimator_api_checks(name):
    model = registry.make_model(name)
    kind = type(model).__name__
    check_no_attributes_set_in_init(kind, model)
    check_parameters_default_constructible(kind, model)
    check_get_params_invariance(kind, model)
    check_set_params(kind, model)
    copy = clone(model)
    assert copy.get_params() == model.get_params() and copy is not model
    assert repr(model).startswith(kind + "(")


def test_the_base_is_abstract_and_a_missing_hook_is_refused_at_once():
    with pytest.raises(TypeError, match="abstract"):
        SceneModel()  # type: ignore[abstract]

    hooks = {k: v for k, v in vars(CooccurrenceModel).items() if k != "field_grid"}
    incomplete = type("Incomplete", (SceneModel,), hooks)  # every hook but one
    with pytest.raises(TypeError, match="field_grid"):
        incomplete()


@pytest.mark.parametrize(
    ("name", "param", "value", "message"),
    [
        ("learned", "alpha", 2, "alpha must be 'auto' or a number in [0, 1]; got 2"),
        ("learned", "trees", 1.5, "trees must be a whole number in [0, 10000]; got 1.5"),
        ("learned", "C_grid", [], "C_grid must be a non-empty list of numbers in [0, 1e+06]"),
        ("metric", "background", 1, "background must be a number in [1e-06, 1); got 1"),
        ("metric", "perception", "naive", "perception must be one of 'mixture', 'multivariate'"),
        ("paper", "knowledge", "all", "knowledge must be a SpatialKnowledge or None"),
        (
            "paper",
            "unknown_quantile",
            True,
            "unknown_quantile must be a number in [0, 1); got True",
        ),
        ("paper", "joint", "gibbs", "joint must be one of 'none', 'icm', 'anneal', 'exact'"),
    ],
)
def test_parameter_constraints_are_declared_once_and_name_the_parameter(
    name, param, value, message
):
    model = registry.make_model(name, **{param: value})
    with pytest.raises(ValueError) as caught:
        model.fit([])
    assert str(caught.value).startswith(message)


def test_the_paper_model_composes_the_knowledge_and_its_constraints():
    from pqsr.models.paper import PaperModel
    from pqsr.relations.knowledge import SpatialKnowledge

    model = PaperModel(knowledge=SpatialKnowledge(denominator="all"))
    with pytest.raises(ValueError, match="denominator must be one of 'targets', 'pairs'"):
        model.fit([BoxObserver()(s) for s in synthetic_desks(2, 1)])
    assert (
        PaperModel(knowledge=SpatialKnowledge(smoothing=0.1)).get_params()["knowledge__smoothing"]
        == 0.1
    )


@pytest.mark.parametrize("kind", ["SpatialKnowledge", "BoostedTrees"])
def test_the_knowledge_and_the_trees_are_estimators(kind):
    from pqsr.context.trees import BoostedTrees
    from pqsr.relations.knowledge import SpatialKnowledge

    model = {"SpatialKnowledge": SpatialKnowledge, "BoostedTrees": BoostedTrees}[kind]()
    check_no_attributes_set_in_init(kind, model)
    check_parameters_default_constructible(kind, model)
    check_get_params_invariance(kind, model)
    check_set_params(kind, model)
    assert repr(clone(model)) == f"{kind}()"


def test_a_paper_model_file_of_before_keeps_loading(tmp_path):
    """Model files written before the paper model took a knowledge held its parameters flat."""
    from pqsr.models.files import load_model, save

    observer = BoxObserver()
    model = registry.make_model("paper").fit([observer(s) for s in synthetic_desks(3, 2)])
    data = model.to_dict()
    knowledge = data["params"].pop("knowledge")
    assert knowledge is None
    data["params"].update(
        relation_params=None, denominator="pairs", smoothing=0.01, reference="soft", fi_floor=0.01
    )
    data["knowledge"]["denominator"], data["knowledge"]["smoothing"] = "pairs", 0.01
    data["knowledge"]["f"] = {
        r: v.tolist()
        for r, v in zip(
            data["knowledge"]["relations"],
            model.knowledge_.set_params(denominator="pairs", smoothing=0.01)._smoothed(),
            strict=True,
        )
    }
    old = tmp_path / "old.json"
    old.write_text(json.dumps(data))
    loaded = load_model(old)
    assert loaded.knowledge.denominator == "pairs" and loaded.knowledge.smoothing == 0.01
    assert loaded.describe()["relation_params"] == model.describe()["relation_params"]
    again = tmp_path / "again.json"
    save(loaded, again)
    assert load_model(again).get_params()["knowledge__denominator"] == "pairs"


def test_field_grid_is_declared_once():
    base = list(inspect.signature(SceneModel.field_grid).parameters)
    for kind in registry.MODELS.values():
        assert list(inspect.signature(kind.field_grid).parameters) == base


@pytest.fixture(scope="module")
def fitted_metric():
    observer = BoxObserver()
    return registry.make_model("metric", weight=1.0).fit(
        [observer(s) for s in synthetic_desks(4, 3)]
    )


def test_the_metric_field_is_its_pair_term(fitted_metric):
    model = fitted_metric
    (a, b) = next(iter(model.pairs_))
    reference, target = model.classes_[a], model.classes_[b]
    grid = model.field_grid(reference, target, half_width=0.5, resolution=11)
    assert grid.values.shape == (11, 11) and np.isfinite(grid.values).all()
    dz = model.heights_[b] - model.heights_[a]
    by_hand = model._log_ratios(np.array([[grid.x[3], grid.y[7], dz]]))
    column = list(model.pairs_).index((a, b))
    np.testing.assert_allclose(grid.values[7, 3], by_hand[0, column])
    with pytest.raises(ValueError, match="no qualitative relations"):
        model.field_grid(reference, target, "leftOf")


@pytest.fixture(scope="module")
def desks(tmp_path_factory):
    from pqsr.sim.desks import generate_dataset

    folder = tmp_path_factory.mktemp("desks")
    generate_dataset(6, 0, folder)
    return folder


def test_a_model_added_in_one_file_trains_evaluates_and_detects(desks, tmp_path, monkeypatch):
    monkeypatch.setitem(registry.MODELS, "cooccurrence", CooccurrenceModel)  # the one line
    model = tmp_path / "m.json"
    trained = runner.invoke(
        app, ["train", str(desks), "--model", "cooccurrence", "--out", str(model)]
    )
    assert trained.exit_code == 0, trained.output
    assert json.loads(model.read_text())["model"] == "cooccurrence"
    out = tmp_path / "e.json"
    report = tmp_path / "report"
    evaluated = runner.invoke(
        app,
        [
            *("evaluate", str(desks), "--model", "cooccurrence,paper"),
            *("--json", str(out), "--report", str(report)),
        ],
    )
    assert evaluated.exit_code == 0, evaluated.output
    # The report draws what each model offers, and names none: the new model has no fields.
    assert (report / "tables_cooccurrence.png").exists()
    assert list(report.glob("field_paper_*.png")) and not list(report.glob("field_cooc*"))
    document = json.loads(out.read_text())
    assert document["model"]["name"] == "cooccurrence" and "paper" in document["models"]
    assert 0 < document["accuracy_after"] <= 1
    found = tmp_path / "d.json"
    cloud = desks / "Owner00_Table_0.pcd"
    detected = runner.invoke(
        app, ["detect", str(cloud), "--model", str(model), "--json", str(found)]
    )
    assert detected.exit_code == 0, detected.output
    segments = json.loads(found.read_text())["segments"]
    assert segments and all(s["label"] for s in segments)


def test_one_save_and_one_load_for_every_fitted_thing(tmp_path):
    from pqsr.errors import KnowledgeFileError
    from pqsr.models.files import load, load_model, save
    from pqsr.perception.classifier import FeatureClassifier
    from pqsr.relations.knowledge import SpatialKnowledge

    scenes = synthetic_desks(3, 2)
    items = [BoxObserver()(s) for s in scenes]
    model = registry.make_model("paper").fit(items)
    knowledge = SpatialKnowledge().fit(scenes)
    X = np.vstack([o.features[o.scored] for o in items])
    y = np.concatenate([o.labels[o.scored] for o in items])
    perception = FeatureClassifier().fit(X, y)
    names = list(items[0].feature_names)
    for name, fitted, provenance in (
        ("m.json", model, {"sources": ["desks"]}),
        ("k.json", knowledge, {}),
        ("p.json", perception, {"features": names}),
    ):
        save(fitted, tmp_path / name, **provenance)
        back = load(tmp_path / name)
        assert type(back) is type(fitted)
        save(back, tmp_path / f"again_{name}")  # what was read is what was written
        assert (tmp_path / f"again_{name}").read_text() == (tmp_path / name).read_text()
    assert load(tmp_path / "p.json").features_ == tuple(names)
    assert load(tmp_path / "m.json").provenance_ == {"sources": ["desks"]}
    # The methods of before write the same files.
    knowledge.save(tmp_path / "k2.json")
    assert (tmp_path / "k2.json").read_text() == (tmp_path / "k.json").read_text()
    with pytest.raises(KnowledgeFileError, match="not a pqsr model file"):
        load_model(tmp_path / "k.json")
    (tmp_path / "x.json").write_text('{"format": "other"}')
    with pytest.raises(KnowledgeFileError, match=r"x\.json.*not a pqsr file"):
        load(tmp_path / "x.json")
    with pytest.raises(ValueError, match="feature names"):
        save(FeatureClassifier().fit(X, y), tmp_path / "q.json")
    with pytest.raises(TypeError, match="cannot save a dict"):
        save({}, tmp_path / "d.json")  # type: ignore[arg-type]
