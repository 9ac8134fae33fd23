"""Simulated Kinect V2 desks (pqsr.sim.desks), pqsr generate and a short pqsr demo."""

from __future__ import annotations

import json
import re

import jsonschema
import numpy as np
import pytest
from typer.testing import CliRunner

import pqsr
from pqsr.cli import app
from pqsr.io.clouds import read_cloud
from pqsr.report.evaluation_report import evaluation_schema
from pqsr.sim.desks import (
    GRAZING,
    Camera,
    Desk,
    Owner,
    Primitive,
    _shape,
    annotated_desks,
    camera_rays,
    dataset_scene,
    generate_dataset,
    ray_cast,
    scan,
    simulate_scene,
    simulated_depth_noise,
)

runner = CliRunner()
LOOK_ALONG_Y = np.column_stack([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # right, down, ahead


def test_ray_cast_against_one_box_gives_exact_depths():
    box = Primitive("box", (0.0, 2.0, 0.0), 0.3, (1.0, 1.0, 1.0), (0, 0, 0))
    c, s = np.cos(0.3), np.sin(0.3)
    # The face nearest the camera is at local y = -0.5: along the box's own axes, the ray
    # along world +y meets it at 2 - 0.5 / cos(0.3) (the face is turned by the yaw).
    rays = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    distance, which, normal = ray_cast([box], np.zeros(3), rays)
    assert distance[0] == pytest.approx(2.0 - 0.5 / c)
    np.testing.assert_allclose(normal[0], [s, -c, 0.0], atol=1e-12)
    assert which.tolist() == [0, -1] and np.isinf(distance[1])
    cylinder = Primitive("cylinder", (0.0, 3.0, 0.0), 0.0, (0.5, 0.5, 2.0), (0, 0, 0))
    assert ray_cast([cylinder], np.zeros(3), rays[:1])[0][0] == pytest.approx(2.5)
    dome = Primitive("ellipsoid", (0.0, 0.0, 0.0), 0.0, (0.1, 0.05, 0.04), (0, 0, 0))
    down = ray_cast([dome], np.array([0.0, 0.0, 1.0]), np.array([[0.0, 0.0, -1.0]]))
    assert down[0][0] == pytest.approx(1.0 - 0.04)


def test_camera_has_the_kinect_v2_geometry():
    camera = Camera(np.zeros(3), LOOK_ALONG_Y)
    rays = camera_rays(camera).reshape(424, 512, 3)
    horizontal = np.degrees(np.arctan2(rays[212, -1, 0], rays[212, -1, 1]) * 2)
    vertical = np.degrees(np.arctan2(-rays[-1, 256, 2], rays[-1, 256, 1]) * 2)
    assert horizontal == pytest.approx(70.6, abs=0.3) and vertical == pytest.approx(60.0, abs=0.3)


def _bare_desk() -> Desk:
    return Desk(length=1.6, width=0.8, table_height=0.72)


def test_depth_noise_is_fankhauser_s_kinect_v2_model():
    # sigma_z = 1.5 - 0.5 z + 0.3 z^2 + 0.1 z^1.5 theta^2 / (pi/2 - theta)^2 mm, by hand:
    assert simulated_depth_noise(1.0) == pytest.approx(1.3e-3)
    assert simulated_depth_noise(2.0) == pytest.approx(1.7e-3)
    # 60 degrees: theta^2 / (pi/2 - theta)^2 = (pi/3)^2 / (pi/6)^2 = 4
    assert simulated_depth_noise(1.0, np.pi / 3) == pytest.approx(1.7e-3)
    assert simulated_depth_noise(4.0, np.pi / 3) == pytest.approx(1e-3 * (1.5 - 2 + 4.8 + 3.2))
    # 45 degrees: the ratio is 1; broadcast over depths
    got = simulated_depth_noise(np.array([[1.0], [2.0]]), np.array([0.0, np.pi / 4]))
    expected = 1e-3 * np.array([[1.3, 1.4], [1.7, 1.7 + 0.1 * 2**1.5]])
    np.testing.assert_allclose(got, expected)
    grazing = np.arccos(GRAZING)
    assert simulated_depth_noise(1.0, grazing) > 5 * simulated_depth_noise(1.0, np.pi / 4)


def test_depth_noise_has_the_documented_spread():
    desk = _bare_desk()
    camera = Camera(
        np.array([0.8, -0.6, 0.7]), np.column_stack([[1.0, 0, 0], [0, -0.6, -0.8], [0, 0.8, -0.6]])
    )
    frame = scan(desk, camera, np.random.default_rng(0))
    rays = camera_rays(camera)
    on_table = np.isfinite(frame.points[:, 2]) & (np.abs(frame.points[:, 2]) < 0.05)
    on_table &= (frame.points[:, 0] > 0.05) & (frame.points[:, 0] < 1.55)
    on_table &= (frame.points[:, 1] > 0.05) & (frame.points[:, 1] < 0.75)
    points, directions = frame.points[on_table], rays[on_table]
    distance = np.linalg.norm(points - camera.position, axis=1)
    depth = distance * (directions @ camera.rotation[:, 2])
    incidence = np.arccos(np.abs(directions[:, 2]))  # the table's normal is +z
    spread = simulated_depth_noise(depth, incidence) * np.abs(directions[:, 2])
    standardised = points[:, 2] / spread
    assert len(standardised) > 10000
    assert np.std(standardised) == pytest.approx(1.0, rel=0.1)


def test_objects_at_the_desk_s_ends_are_cut_by_the_image_border():
    # The camera frames the desk's middle: an object at an end keeps its pixels inside the
    # frame and loses the rest, as a real one does (scene 1 of seed 0: a monitor, a mug and
    # a lamp run off the image).
    desk, frame, _ = dataset_scene(0, 1)
    grid = frame.object_of.reshape(424, 512)
    border = np.concatenate([grid[0], grid[-1], grid[:, 0], grid[:, -1]])
    cut = sorted({desk.objects[i][0] for i in border[border >= 0]})
    assert cut == ["Lamp", "Monitor", "Mug"]
    assert all(np.sum(grid == i) > 500 for i in set(border[border >= 0].tolist()))


def test_occluded_objects_get_no_points():
    desk = _bare_desk()
    camera = Camera(np.array([0.8, -0.6, 0.10]), LOOK_ALONG_Y)  # low, looking along +y
    wall = np.array([0.5, 0.05, 0.4])
    desk.add("Book", [0.8, 0.2, 0.2], 0.0, wall, _shape("Book", [0.8, 0.2, 0.2], 0.0, wall))
    small = np.array([0.05, 0.05, 0.05])
    desk.add("Mug", [0.8, 0.5, 0.025], 0.0, small, _shape("Book", [0.8, 0.5], 0.0, small))
    frame = scan(desk, camera, np.random.default_rng(0))
    assert np.sum(frame.object_of == 0) > 1000
    assert np.sum(frame.object_of == 1) == 0


def test_same_seed_same_scene():
    owner = Owner.draw(np.random.default_rng(3))
    a = simulate_scene(7, owner, "Owner00_Table_0")
    b = simulate_scene(7, owner, "Owner00_Table_0")
    np.testing.assert_array_equal(a[1].points, b[1].points)
    np.testing.assert_array_equal(a[1].colours, b[1].colours)
    assert all(x == y for x, y in zip(a[2].objects, b[2].objects, strict=True))
    c = simulate_scene(8, owner, "Owner00_Table_0")
    assert not np.array_equal(a[1].points, c[1].points, equal_nan=True)


def test_annotated_desks_are_boxes_of_owners_drawn_under_a_seed():
    desks = annotated_desks(6, seed=4, scenes_per_owner=3)
    assert [d.id for d in desks] == [f"Annotated00{k}_Table_{j}" for k in (0, 1) for j in (0, 1, 2)]

    def boxes(scenes):
        return [(o.id, o.centre.tolist(), o.extents.tolist()) for s in scenes for o in s.objects]

    assert boxes(desks) == boxes(annotated_desks(6, seed=4, scenes_per_owner=3))  # seeded
    assert boxes(desks) != boxes(annotated_desks(6, seed=5, scenes_per_owner=3))
    assert boxes(desks[:3]) == boxes(annotated_desks(3, seed=4, scenes_per_owner=3))  # a prefix
    for desk in desks:
        assert desk.labels[0] == "Table" and {"Keyboard", "Monitor"} <= set(desk.labels)
        assert all(o.indices is None for o in desk.objects)  # no cloud, no pixels
        assert desk.viewpoint.position[1] < 0  # seen from in front of the desk
    with pytest.raises(ValueError, match="at least 1"):
        annotated_desks(0, seed=0)


def test_written_scenes_load_back_to_the_same_objects(tmp_path):
    files = generate_dataset(2, 5, tmp_path, scenes_per_owner=2)
    assert [f.name for f in files] == ["Owner00_Table_0.xml", "Owner00_Table_1.xml"]
    _, frame, truth = dataset_scene(5, 0)
    (loaded,) = pqsr.load_scenes(files[0])
    assert loaded.ids == truth.ids and loaded.labels == truth.labels
    for a, b in zip(loaded.objects, truth.objects, strict=True):
        np.testing.assert_allclose(a.centre, b.centre, atol=1e-6)
        np.testing.assert_allclose(a.extents, b.extents, atol=1e-6)
        assert a.yaw == pytest.approx(b.yaw, abs=1e-6)
        if b.indices is not None:
            np.testing.assert_array_equal(a.indices, b.indices)
    cloud = read_cloud(files[0].with_suffix(".pcd"))
    assert (cloud.width, cloud.height, cloud.n_input) == (512, 424, 512 * 424)
    np.testing.assert_allclose(cloud.points, frame.points[cloud.indices], atol=1e-6)
    viewpoint = json.loads(files[0].with_suffix("").with_suffix(".viewpoint.json").read_text())
    assert set(viewpoint) == {"position", "direction", "R_world_camera"}


def test_generate_and_a_short_demo_with_its_report(tmp_path):
    result = runner.invoke(app, ["generate", "--scenes", "2", "--out", str(tmp_path / "g")])
    assert result.exit_code == 0, result.output
    assert len(list((tmp_path / "g").glob("*.pcd"))) == 2
    out = tmp_path / "demo"
    result = runner.invoke(
        app, ["demo", "--out", str(out), "--scenes", "5", "--train", "4", "--annotated", "24"]
    )
    assert result.exit_code == 0, result.output
    assert "Models side by side" in result.output
    document = json.loads((out / "results.json").read_text())
    jsonschema.validate(document, evaluation_schema())
    assert document["split"]["kind"] == "demo" and document["n_scenes"] == 1
    html = (out / "report.html").read_text()
    for section in (
        "summary",
        "changes",
        "tables-learned",
        "tables-paper",
        "fields-paper",
        "scene",
    ):
        assert f'id="{section}"' in html
    images = re.findall(r'<img alt="([^"]+)" src="data:image/png;base64,', html)
    assert "scene_1" in images
    assert sum(name.startswith("field_") for name in images) >= 4


@pytest.mark.slow
def test_a_second_demo_reuses_its_scenes_and_repeats_its_figures(tmp_path):
    out = tmp_path / "demo"
    first = runner.invoke(
        app, ["demo", "--out", str(out), "--scenes", "5", "--train", "4", "--annotated", "24"]
    )
    assert first.exit_code == 0, first.output
    document = json.loads((out / "results.json").read_text())
    stamp = (out / "scenes" / "Owner00_Table_0.pcd").stat().st_mtime_ns
    pictures = {p.name: p.stat().st_mtime_ns for p in (out / "report_files").glob("*.png")}
    page = (out / "report.html").read_bytes()
    again = runner.invoke(
        app, ["demo", "--out", str(out), "--scenes", "5", "--train", "4", "--annotated", "24"]
    )
    assert again.exit_code == 0, again.output
    assert (out / "scenes" / "Owner00_Table_0.pcd").stat().st_mtime_ns == stamp  # reused
    assert json.loads((out / "results.json").read_text()) == document
    assert {p.name for p in (out / "models").iterdir()} == {
        "manifest.json",
        "paper.json",
        "learned.json",
    }  # the second run read the models back (same figures), as test_model_cache checks
    assert (
        pictures
        and {p.name: p.stat().st_mtime_ns for p in (out / "report_files").glob("*.png")} == pictures
    )  # the same pictures kept, not drawn again
    assert (out / "report.html").read_bytes() == page


def test_fitted_models_are_read_back_only_under_the_same_key(tmp_path):
    from conftest import synthetic_desks

    from pqsr.models.registry import make_model
    from pqsr.perception.front_ends import BoxObserver
    from pqsr.sim.model_cache import MANIFEST, cache_key, cached_models

    items = [BoxObserver()(s) for s in synthetic_desks(3, 1)]
    fits: list[list[str]] = []

    def fit(names):
        fits.append(list(names))
        return {name: make_model(name).fit(items) for name in names}

    key = cache_key(seed=0)
    first = cached_models(tmp_path, ["paper"], key, fit)
    again = cached_models(tmp_path, ["paper"], key, fit)
    assert fits == [["paper"]]  # read back, not fitted
    np.testing.assert_allclose(
        again["paper"].recognise(items[0]).after, first["paper"].recognise(items[0]).after
    )
    cached_models(tmp_path, ["paper"], cache_key(seed=1), fit)  # other settings: fitted anew
    assert fits[-1] == ["paper"] and len(fits) == 2
    (tmp_path / "paper.json").write_text("{}")  # changed since it was recorded
    cached_models(tmp_path, ["paper"], cache_key(seed=1), fit)
    assert len(fits) == 3
    (tmp_path / MANIFEST).write_text("{not json")
    cached_models(tmp_path, ["paper"], cache_key(seed=1), fit)
    assert len(fits) == 4
    assert cache_key(seed=0)["code"] == key["code"] and len(key["code"]) == 64


def test_demo_scenes_are_reused_only_when_every_file_is_the_one_recorded(tmp_path):
    from pqsr.sim.demo import MANIFEST, ensure_scenes

    files = ensure_scenes(tmp_path, 2, seed=3)
    recorded = json.loads((tmp_path / MANIFEST).read_text())
    assert recorded["seed"] == 3 and len(recorded["sha256"]) == 6  # xml, pcd, viewpoint each
    stamp = files[0].with_suffix(".pcd").stat().st_mtime_ns
    assert ensure_scenes(tmp_path, 2, seed=3) == files  # reused: nothing written
    assert files[0].with_suffix(".pcd").stat().st_mtime_ns == stamp
    cloud = files[1].with_suffix(".pcd")
    original = cloud.read_bytes()
    cloud.write_bytes(original[:-10] + bytes(10))  # a file changed since (or half-written)
    ensure_scenes(tmp_path, 2, seed=3)
    assert cloud.read_bytes() == original  # made again
    ensure_scenes(tmp_path, 2, seed=4)  # another seed: another set, never a mixture
    assert json.loads((tmp_path / MANIFEST).read_text())["seed"] == 4
    assert cloud.read_bytes() != original
    (tmp_path / MANIFEST).write_text("{not json")
    assert ensure_scenes(tmp_path, 2, seed=4) == files


def test_a_demo_folder_is_held_by_one_run_at_a_time(tmp_path):
    from pqsr.sim.demo import folder_lock, run_demo

    with folder_lock(tmp_path):
        with pytest.raises(pqsr.DataFileError, match="another pqsr demo is writing"):
            run_demo(tmp_path, n_scenes=3, n_train=1)
    with folder_lock(tmp_path):  # released when the first run ends
        pass


@pytest.mark.slow
def test_the_demo_shows_context_putting_perception_right(tmp_path):
    """Issue 26's targets for the default demo (seed 0, six classes)."""
    out = tmp_path / "demo"
    result = runner.invoke(app, ["demo", "--out", str(out)])
    assert result.exit_code == 0, result.output
    document = json.loads((out / "results.json").read_text())
    for name, report in document["models"].items():
        assert 0.88 <= report["accuracy_before"] <= 0.96, name  # as hard as real desks
        assert report["accuracy_after"] >= report["accuracy_before"], name
        assert report["log_loss_after"] < report["log_loss_before"], name
    learned = document["models"]["learned"]["context_changes"]
    errors = sum(learned["errors_before_per_class"].values())
    assert learned["corrected"] >= errors / 3
    assert learned["overruled"] <= learned["corrected"] / 4
    html = (out / "report.html").read_text()
    for section in ("changes", "scene", "missed"):
        assert f'id="{section}"' in html
