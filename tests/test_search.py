"""Where to look: search maps, their scores by hand, and both models' maps."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import box, scene_of, synthetic_desks
from test_evaluation import write_bundle
from typer.testing import CliRunner

from pqsr.cli import app
from pqsr.core.scene import SceneObject
from pqsr.evaluation.runs import desk_folds
from pqsr.evaluation.search_study import search_study
from pqsr.models.registry import make_model, save_model
from pqsr.perception.front_ends import BoxObserver
from pqsr.search.maps import (
    PositionPrior,
    log_density,
    search_area_fraction,
    search_map,
    table_grid,
    uniform_map,
)

TABLE = SceneObject("table", "Table", [0.5, 0.25, 0.0], np.eye(3), [1.0, 0.5, 0.0])


def test_grid_clears_occupied_cells_and_scores_by_hand():
    mug = box("m", "Mug", [0.25, 0.25, 0.05], [0.1, 0.1, 0.1])
    grid = table_grid(scene_of(TABLE, mug), 0.1)
    assert grid.free.shape == (5, 10) and grid.free.sum() == 50 - 1  # the mug's one cell
    scores = np.arange(grid.free.sum(), dtype=float)
    found = search_map("Phone", grid, scores, 0.1)
    assert found.density.sum() == pytest.approx(1.0) and found.density[2, 2] == 0.0
    best = found.peaks(1)[0]
    assert (best["x"], best["y"]) == pytest.approx((0.95, 0.45))  # the highest score, last cell
    assert search_area_fraction(found, [0.95, 0.45]) == pytest.approx(0.5 / 49)
    assert search_area_fraction(found, [0.25, 0.25]) == 1.0  # under the mug: never found
    flat = uniform_map(scene_of(TABLE, mug), "Phone", 0.1)
    assert search_area_fraction(flat, [0.05, 0.05]) == pytest.approx(0.5)  # all tied: half
    assert log_density(flat, [0.05, 0.05]) == pytest.approx(np.log(1 / 49 / 0.01))
    with pytest.raises(ValueError, match="resolution"):
        table_grid(scene_of(TABLE), 0.0)


def test_position_prior_peaks_where_the_class_stood():
    scenes = [scene_of(TABLE, box("p", "Phone", [0.9, 0.4, 0.05], [0.1, 0.1, 0.1]))] * 3
    found = PositionPrior().fit(scenes).where(scene_of(TABLE), "Phone")
    assert np.hypot(found.peaks(1)[0]["x"] - 0.9, found.peaks(1)[0]["y"] - 0.4) < 0.03


@pytest.fixture(scope="module")
def fitted():
    observer = BoxObserver()
    items = [observer(s) for s in synthetic_desks(4, 3)]
    small = {"learned": {"trees": 0}, "paper": {}}  # object search does not use the trees
    return {name: make_model(name, **small[name]).fit(items) for name in ("learned", "paper")}


@pytest.mark.parametrize("name", ["learned", "paper"])
def test_both_models_find_the_mouse_right_of_the_keyboard(fitted, name):
    scene = synthetic_desks(1, 1, seed=5)[0]
    mouse = next(o for o in scene.objects if o.label == "Mouse")
    rest = scene.replace(objects=[o for o in scene.objects if o.label != "Mouse"])
    found = fitted[name].where(rest, "Mouse")
    assert found.density.sum() == pytest.approx(1.0)
    assert search_area_fraction(found, mouse.centre) < 0.15  # synthetic desks are tidy
    keyboard = next(o for o in scene.objects if o.label == "Keyboard")
    assert found.peaks(1)[0]["x"] > keyboard.centre[0]  # right of it, as the desks have it
    with pytest.raises(ValueError, match="unknown class 'Teapot'"):
        fitted[name].where(rest, "Teapot")


def test_search_study_and_cli_where(tmp_path, fitted):
    scenes = synthetic_desks(4, 2)
    result = search_study(desk_folds(scenes), resolution=0.04)
    methods = result["methods"]
    assert set(methods) == {"learned", "paper", "uniform", "position prior"}
    assert methods["uniform"]["median"] == pytest.approx(0.5, abs=0.05)
    assert methods["learned"]["median"] < methods["uniform"]["median"]
    bundle = write_bundle(tmp_path / "b.json", scenes)
    model = tmp_path / "m.json"
    save_model(fitted["learned"], model)
    out = tmp_path / "w.json"
    result = CliRunner().invoke(
        app,
        [
            "where",
            str(bundle),
            "--scene-id",
            scenes[0].id,
            "--model",
            str(model),
            "--class",
            "Mug",
            "--json",
            str(out),
            "--png",
            str(tmp_path / "w.png"),
        ],
    )
    assert result.exit_code == 0, result.output
    document = json.loads(out.read_text())
    assert len(document["peaks"]) == 3 and len(document["true_positions"]) == 1
    assert np.sum(document["density"]) == pytest.approx(1.0)
    assert (tmp_path / "w.png").stat().st_size > 5000
    small = write_bundle(tmp_path / "small.json", synthetic_desks(3, 1))  # the command's path
    result = CliRunner().invoke(app, ["evaluate-where", str(small), "--resolution", "0.08"])
    assert result.exit_code == 0 and "position prior" in result.output


def test_a_30_object_scene_gives_a_sound_map(fitted):
    """(Its speed is measured by benchmarks/bench_search.py.)"""
    rng = np.random.default_rng(0)
    objects = [TABLE]
    labels = ["Keyboard", "Monitor", "Mouse", "Mug", "Phone"]
    for i in range(29):
        objects.append(
            box(f"o{i}", labels[i % 5], [*rng.uniform([0, 0], [1, 0.5]), 0.03], [0.05, 0.05, 0.06])
        )
    found = fitted["learned"].where(scene_of(*objects), "Mug")
    assert found.density.sum() == pytest.approx(1.0) and np.all(found.density >= 0)
