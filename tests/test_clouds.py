"""Point clouds: files, the support plane, segmentation, boxes and features (Section 3)."""

from __future__ import annotations

import json

import numpy as np
import plyfile
import pytest
from cloudgen import BOXES, TABLE_HEIGHT, TABLE_SIZE, desk_cloud
from conftest import TOOL_DIR, need
from typer.testing import CliRunner

import pqsr
from pqsr.cli import app
from pqsr.core.geometry import minimum_area_rectangle
from pqsr.errors import DataFileError
from pqsr.io.clouds import PointCloud, read_cloud, write_pcd
from pqsr.perception.cloud_training import match_segments, match_with_reasons
from pqsr.perception.features import CLOUD_FEATURES
from pqsr.perception.segmented_cloud import scene_from_segmentation
from pqsr.segmentation.objects import segment_cloud
from pqsr.segmentation.plane import SegmentationError, SegmentationParams

runner = CliRunner()


@pytest.fixture(scope="module")
def desk():
    return desk_cloud()


@pytest.fixture(scope="module")
def segmented(desk):
    cloud, _ = desk
    segmentation = segment_cloud(cloud, seed=0)
    return segmentation, scene_from_segmentation(cloud, segmentation, "desk")


@pytest.mark.parametrize("encoding", ["binary", "ascii", "binary_compressed"])
def test_pcd_round_trip_keeps_points_colours_and_file_indices(tmp_path, encoding):
    points = np.array([[0.0, 0.0, 0.0], [np.nan, 1.0, 1.0], [1.0, 2.0, 3.0], [0.5, 0.25, 1.0]])
    colours = np.array([[255, 0, 0], [1, 2, 3], [0, 255, 0], [10, 20, 30]], dtype=np.uint8)
    cloud = PointCloud.from_points(points, colours)
    assert cloud.indices.tolist() == [0, 2, 3] and cloud.n_input == 4
    path = tmp_path / "c.pcd"
    write_pcd(path, PointCloud(points[[0, 2, 3]], colours[[0, 2, 3]], np.arange(3), 3, 3), encoding)
    back = read_cloud(path)
    np.testing.assert_allclose(back.points, points[[0, 2, 3]], atol=1e-6)
    np.testing.assert_array_equal(back.colours, colours[[0, 2, 3]])


def test_nan_points_are_dropped_with_their_file_positions_kept(tmp_path):
    path = tmp_path / "nan.pcd"
    path.write_text(
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 2\n"
        "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 4\nDATA ascii\n"
        "nan nan nan\n1 2 3\n4 5 6\nnan 0 0\n"
    )
    cloud = read_cloud(path)
    assert cloud.indices.tolist() == [1, 2] and (cloud.width, cloud.height) == (2, 2)
    assert cloud.colours is None


def test_coordinates_no_frame_has_are_dropped_or_ignored(tmp_path):
    import warnings

    from pqsr.io.clouds import write_pcd_arrays

    path = tmp_path / "far.pcd"
    path.write_text(
        "VERSION 0.7\nFIELDS x y z\nSIZE 8 8 8\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\n"
        "VIEWPOINT 1e308 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n1e300 0 0\n1 2 3\n0 -2e9 0\n"
    )
    cloud = read_cloud(path)
    assert cloud.indices.tolist() == [1]
    assert cloud.sensor is None and cloud.sensor_orientation is None
    points = desk_cloud(0)[0].points
    sane, mad = tmp_path / "sane.pcd", tmp_path / "mad.pcd"
    write_pcd_arrays(sane, points, viewpoint=(0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0))
    write_pcd_arrays(mad, points, viewpoint=(1e308, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow on the way
        found = [segment_cloud(read_cloud(p)).n_segments for p in (sane, mad)]
    assert found[1] == found[0] == len(BOXES)


def test_separate_rgb_fields_and_ply_files(tmp_path):
    path = tmp_path / "rgb.pcd"
    path.write_text(
        "VERSION 0.7\nFIELDS x y z r g b\nSIZE 4 4 4 1 1 1\nTYPE F F F U U U\nCOUNT 1 1 1 1 1 1\n"
        "WIDTH 1\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1\nDATA ascii\n1 2 3 10 20 30\n"
    )
    assert read_cloud(path).colours.tolist() == [[10, 20, 30]]
    vertices = np.array(
        [(0.0, 0.0, 0.0, 1, 2, 3), (np.nan, 0, 0, 0, 0, 0), (1.0, 1.0, 1.0, 4, 5, 6)],
        dtype=[
            ("x", "f4"),
            ("y", "f4"),
            ("z", "f4"),
            ("red", "u1"),
            ("green", "u1"),
            ("blue", "u1"),
        ],
    )
    for text in (True, False):
        ply = tmp_path / f"c{text}.ply"
        plyfile.PlyData([plyfile.PlyElement.describe(vertices, "vertex")], text=text).write(ply)
        cloud = read_cloud(ply)
        assert cloud.indices.tolist() == [0, 2]
        assert cloud.colours.tolist() == [[1, 2, 3], [4, 5, 6]]


def test_bad_cloud_files_name_the_file_and_problem(tmp_path):
    garbage = tmp_path / "garbage.pcd"
    garbage.write_text("this is not a point cloud\n")
    with pytest.raises(DataFileError, match="not a readable PCD file") as caught:
        read_cloud(garbage)
    assert str(garbage) in str(caught.value)
    good = tmp_path / "good.pcd"
    write_pcd(good, PointCloud.from_points(np.random.default_rng(0).random((100, 3))))
    truncated = tmp_path / "truncated.pcd"
    truncated.write_bytes(good.read_bytes()[:-200])
    with pytest.raises(DataFileError, match=r"truncated|not a readable"):
        read_cloud(truncated)
    bad_ply = tmp_path / "bad.ply"
    bad_ply.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\n1\n")
    with pytest.raises(DataFileError, match="PLY"):
        read_cloud(bad_ply)
    with pytest.raises(DataFileError, match="no such file"):
        read_cloud(tmp_path / "absent.xyz")
    with pytest.raises(DataFileError, match="cannot read"):
        read_cloud(tmp_path / "absent.pcd")


def test_minimum_area_rectangle_of_a_rotated_box():
    rng = np.random.default_rng(0)
    local = rng.uniform([-0.3, -0.1], [0.3, 0.1], size=(500, 2))
    local = np.vstack([local, [[0.3, 0.1], [-0.3, -0.1], [0.3, -0.1], [-0.3, 0.1]]])
    c, s = np.cos(0.4), np.sin(0.4)
    points = local @ np.array([[c, s], [-s, c]]) + [1.0, 2.0]
    centre, size, angle = minimum_area_rectangle(points)
    np.testing.assert_allclose(centre, [1.0, 2.0], atol=1e-9)
    np.testing.assert_allclose(size, [0.6, 0.2], atol=1e-9)
    assert np.isclose(np.mod(angle - 0.4, np.pi), 0, atol=1e-9) or np.isclose(
        np.mod(angle - 0.4, np.pi), np.pi, atol=1e-9
    )


@pytest.mark.parametrize("seed", range(6))
def test_a_planes_outline_holds_its_hull_and_gives_its_rectangle(seed):
    """The table's rectangle is measured on the outline of its patch (the points in border
    cells): every vertex of the patch's convex hull is among them, and the rectangle is the
    one of every inlier, on a tilted plane with holes (objects' shadows), ragged edges and a
    second patch at the same height that is not the table."""
    from scipy.spatial import ConvexHull

    from pqsr.segmentation.plane import Plane, _largest_patch, _plane_axes, _plane_rectangle

    rng = np.random.default_rng(seed)
    local = rng.uniform([0.0, 0.0], [1.2, 0.8], size=(20000, 2))
    holes = rng.uniform([0.1, 0.1], [1.1, 0.7], size=(6, 2))
    kept = np.all(np.linalg.norm(local[:, None] - holes[None], axis=2) > 0.06, axis=1)
    local = np.vstack([local[kept], rng.uniform([1.5, 0.0], [1.7, 0.3], size=(500, 2))])
    tilt = rng.uniform(-0.3, 0.3, size=3)
    normal = np.array([tilt[0], tilt[1], 1.0]) / np.linalg.norm([tilt[0], tilt[1], 1.0])
    e1, e2 = _plane_axes(normal)
    points = local[:, :1] * e1 + local[:, 1:] * e2 + 0.7 * normal
    points += rng.normal(0.0, 0.002, size=(len(points), 1)) * normal
    inliers = np.arange(len(points))
    patch, outline = _largest_patch(points, normal, inliers, 0.02)
    assert outline is not None and len(patch) == int(kept.sum())  # the far patch left out
    assert len(outline) < len(patch) / 3
    projected = (np.stack([e1, e2]) @ points[patch].T).T
    vertices = patch[ConvexHull(projected).vertices]
    assert set(vertices.tolist()) <= set(outline.tolist())
    offset = -0.7
    measured = _plane_rectangle(points, Plane(normal, offset, patch, outline))
    every = _plane_rectangle(points, Plane(normal, offset, patch))
    for a, b in zip(measured, every, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_least_squares_plane_hand_computed_and_as_an_svd_gives_it():
    """Points of z = 0.5 x - 0.25 y + 2 fit to that plane exactly: normal (0.5, -0.25, -1)
    normalised, offset 2 / |(0.5, -0.25, -1)| (the sign as the eigenvector falls); noisy
    points give the SVD's least right singular vector of the centred points."""
    from pqsr.segmentation.plane import _fit_plane

    x, y = np.meshgrid(np.linspace(-1, 1, 7), np.linspace(0, 2, 5))
    points = np.stack([x.ravel(), y.ravel(), 0.5 * x.ravel() - 0.25 * y.ravel() + 2], axis=1)
    normal, offset = _fit_plane(points)
    expected = np.array([0.5, -0.25, -1.0]) / np.linalg.norm([0.5, -0.25, -1.0])
    sign = np.sign(normal @ expected)
    np.testing.assert_allclose(sign * normal, expected, atol=1e-12)
    assert sign * offset == pytest.approx(2.0 / np.linalg.norm([0.5, -0.25, -1.0]), abs=1e-12)
    noisy = points + np.random.default_rng(0).normal(0, 0.05, size=points.shape)
    normal, offset = _fit_plane(noisy)
    centred = noisy - noisy.mean(axis=0)
    least = np.linalg.svd(centred)[2][-1]
    np.testing.assert_allclose(np.sign(normal @ least) * normal, least, atol=1e-9)
    assert normal @ noisy.mean(axis=0) + offset == pytest.approx(0.0, abs=1e-12)


def test_cross_products_are_numpys():
    """x cross y is z by hand; rows of random vectors give np.cross's numbers bit for bit."""
    from pqsr.segmentation.plane import _cross

    np.testing.assert_array_equal(_cross(np.array([1.0, 0, 0]), np.array([0, 1.0, 0])), [0, 0, 1])
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    np.testing.assert_array_equal(_cross(a, b), np.cross(a, b))
    np.testing.assert_array_equal(_cross(a[0], b), np.cross(a[0], b))


def test_extreme_octagon_of_a_square_and_its_area():
    """Hand-computed: the eight extremes of a square with its centre and a point on an edge
    are its four corners (repeats removed), area 4; a diamond's are its four tips, area 2."""
    from pqsr.core.geometry import extreme_octagon, polygon_area

    square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0], [0, 0], [0.3, 1]])
    octagon = extreme_octagon(square)
    assert {tuple(v) for v in octagon} == {(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)}
    assert polygon_area(octagon) == 4.0
    diamond = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [0.1, 0.2]])
    assert polygon_area(extreme_octagon(diamond)) == pytest.approx(2.0)
    assert len(extreme_octagon(np.array([[0.5, 0.5]]))) == 1


@pytest.mark.parametrize("seed", range(8))
def test_octagon_area_bounds_the_rectangle_and_spans_decides_as_it(seed):
    """The octagon lies in the hull, which lies in the minimum-area rectangle, so its area is
    at most the hull's, at most the rectangle's; and _spans (the octagon first, the rectangle
    when that does not settle it) decides every threshold as the rectangle alone does."""
    from scipy.spatial import ConvexHull

    from pqsr.core.geometry import extreme_octagon, polygon_area
    from pqsr.segmentation.plane import Plane, _plane_axes, _plane_rectangle, _spans

    rng = np.random.default_rng(seed)
    local = rng.uniform([0.0, 0.0], rng.uniform(0.05, 1.5, size=2), size=(rng.integers(3, 3000), 2))
    turn = rng.uniform(0, np.pi)
    local = local @ np.array([[np.cos(turn), np.sin(turn)], [-np.sin(turn), np.cos(turn)]])
    octagon = polygon_area(extreme_octagon(local))
    hull = ConvexHull(local).volume
    rectangle = float(np.prod(minimum_area_rectangle(local)[1]))
    assert octagon <= hull * (1 + 1e-12) and hull <= rectangle * (1 + 1e-12)
    normal = np.array([0.0, 0.0, 1.0])
    e1, e2 = _plane_axes(normal)
    points = local[:, :1] * e1 + local[:, 1:] * e2
    plane = Plane(normal, 0.0, np.arange(len(points)))
    area = float(np.prod(_plane_rectangle(points, plane)[1]))
    for threshold in (0.5 * octagon, octagon, 0.5 * (octagon + area), area, 1.01 * area):
        assert _spans(points, plane, threshold) == (area >= threshold)


def test_generated_desk_is_segmented_and_measured(desk, segmented):
    cloud, truth = desk
    segmentation, result = segmented
    # The table, not the larger floor, is the support; the wall never is.
    assert abs(segmentation.plane.normal @ [0, 0, 1]) > 0.999
    assert -segmentation.plane.offset == pytest.approx(TABLE_HEIGHT, abs=0.005)
    np.testing.assert_allclose(segmentation.table_size, TABLE_SIZE, atol=0.02)
    assert segmentation.n_segments == len(BOXES)
    truth_of_file = np.full(cloud.n_input, -2)
    truth_of_file[cloud.indices] = truth[cloud.indices] if len(truth) == cloud.n_input else truth
    for s, obj in enumerate(result.scene.objects[1:]):
        members = truth_of_file[result.indices[s]]
        box = int(np.bincount(members[members >= 0]).argmax())
        x, y, yaw, size, _ = BOXES[box]
        assert np.mean(members == box) > 0.98
        np.testing.assert_allclose(obj.centre[:2], [x, y], atol=0.01)
        np.testing.assert_allclose(
            obj.extents, [*sorted(size[:2], reverse=True), size[2]], atol=0.012
        )
        long_axis = yaw if size[0] >= size[1] else yaw + np.pi / 2
        assert abs(np.sin(obj.yaw - long_axis)) < np.sin(np.deg2rad(4))


def test_same_seed_same_labels(desk, segmented):
    cloud, _ = desk
    again = segment_cloud(cloud, seed=0)
    np.testing.assert_array_equal(again.labels, segmented[0].labels)


def test_features_are_invariant_under_a_rigid_motion_of_the_cloud(desk, segmented):
    cloud, _ = desk
    angle = 0.7
    c, s = np.cos(angle), np.sin(angle)
    rotation = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    moved = PointCloud(
        cloud.points @ rotation.T + [3.0, -2.0, 0.5],
        cloud.colours,
        cloud.indices,
        cloud.n_input,
        cloud.width,
    )
    segmentation = segment_cloud(moved, seed=0)
    result = scene_from_segmentation(moved, segmentation)
    before = segmented[1].features[np.argsort(segmented[1].features[:, 6])]
    after = result.features[np.argsort(result.features[:, 6])]
    assert after.shape == before.shape
    np.testing.assert_allclose(after[:, :6], before[:, :6], atol=0.01)  # sizes: within 1 cm
    np.testing.assert_allclose(after[:, 6:], before[:, 6:], rtol=0.05, atol=0.02)


def test_clouds_without_a_table_empty_or_all_nan_get_clear_errors():
    rng = np.random.default_rng(0)
    with pytest.raises(SegmentationError, match=r"no plane with at least 500 points to find up"):
        segment_cloud(PointCloud.from_points(rng.uniform(-1, 1, (20000, 3))))
    with pytest.raises(SegmentationError, match=r"no horizontal support plane"):
        segment_cloud(
            PointCloud.from_points(rng.uniform(-1, 1, (20000, 3))), SegmentationParams(up=(0, 0, 1))
        )
    with pytest.raises(SegmentationError, match="no finite points"):
        segment_cloud(PointCloud.from_points(np.zeros((0, 3))))
    with pytest.raises(SegmentationError, match=r"no finite points \(50 in the file\)"):
        segment_cloud(PointCloud.from_points(np.full((50, 3), np.nan)))
    with pytest.raises(ValueError, match="up must be"):
        SegmentationParams(up=(0, 0, 0))


def test_cli_segment_train_detect_on_a_labelled_cloud(tmp_path, desk):
    cloud, truth = desk
    write_pcd(tmp_path / "desk.pcd", cloud)
    names = ["Keyboard", "Mug", "Phone"]
    objects = "".join(
        f"<object><name>{names[i]}</name><pose><x>0</x><y>0</y><z>0</z><roll>0</roll>"
        f"<pitch>0</pitch><yaw>0</yaw></pose><dimensions><length>0.1</length><width>0.1</width>"
        f"<height>0.1</height></dimensions><indices>"
        + " ".join(map(str, np.flatnonzero(truth[cloud.indices] == i)))
        + "</indices></object>"
        for i in range(3)
    )
    (tmp_path / "desk.xml").write_text(
        f"<scenario><annotatedFrom>/elsewhere/desk.pcd</annotatedFrom><allObjects>{objects}"
        "</allObjects></scenario>"
    )
    result = runner.invoke(
        app,
        [
            "segment",
            str(tmp_path / "desk.pcd"),
            "--json",
            str(tmp_path / "s.json"),
            "--png",
            str(tmp_path / "s.png"),
        ],
    )
    assert result.exit_code == 0, result.output
    document = json.loads((tmp_path / "s.json").read_text())
    assert len(document["segments"]) == 3 and set(document["segments"][0]["features"]) == set(
        CLOUD_FEATURES
    )
    indices = document["segments"][0]["indices"]
    assert indices == sorted(indices) and max(indices) < cloud.n_input
    result = runner.invoke(
        app, ["train-perception", str(tmp_path / "desk.xml"), "--out", str(tmp_path / "p.json")]
    )
    assert result.exit_code == 0, result.output
    assert "trained on 3 segments of 3 classes" in result.output
    kb = pqsr.SpatialKnowledge(classes=["Table", *names]).fit(
        [pqsr.load_scenes(tmp_path / "desk.xml")[0]]
    )
    kb.save(tmp_path / "k.json")
    # Detect on another capture of the desk (other noise and missing points), moved and turned.
    other, _ = desk_cloud(seed=1)
    turn = np.array([[np.cos(0.5), -np.sin(0.5), 0], [np.sin(0.5), np.cos(0.5), 0], [0, 0, 1]])
    moved = PointCloud(
        other.points @ turn.T + [2.0, -1.0, 0.3],
        other.colours,
        other.indices,
        other.n_input,
        other.width,
    )
    write_pcd(tmp_path / "other.pcd", moved)
    result = runner.invoke(
        app,
        [
            "detect",
            str(tmp_path / "other.pcd"),
            "--perception",
            str(tmp_path / "p.json"),
            "--knowledge",
            str(tmp_path / "k.json"),
            "--json",
            str(tmp_path / "d.json"),
            "--png",
            str(tmp_path / "d.png"),
        ],
    )
    assert result.exit_code == 0, result.output
    detected = json.loads((tmp_path / "d.json").read_text())["segments"]
    assert all(abs(sum(d["reranked"].values()) - 1) < 1e-9 for d in detected)
    assert sorted(d["label"] for d in detected) == sorted(names)
    assert (tmp_path / "d.png").stat().st_size > 5000
    result = runner.invoke(app, ["segment", str(tmp_path / "absent.pcd"), "--json", "x.json"])
    assert result.exit_code == 2 and "no such file or folder" in result.stderr


def test_real_desk_cloud_segments_match_the_labelled_points():
    cloud_path = need(TOOL_DIR / "example_segmentated.pcd")
    annotation = need(TOOL_DIR / "example_annotation.xml")
    cloud = read_cloud(cloud_path)
    assert len(cloud) == 77108
    segmentation = segment_cloud(cloud, seed=0)
    result = scene_from_segmentation(cloud, segmentation)
    (annotated,) = pqsr.load_scenes(annotation)
    for obj in annotated.objects[1:]:
        ious = [
            len(np.intersect1d(s, obj.indices)) / len(np.union1d(s, obj.indices))
            for s in result.indices
        ]
        assert max(ious) >= 0.8, (obj.id, max(ious))
    matched = match_segments(result.indices, annotated)
    assert sorted(m for m in matched if m) == ["Book", "Laptop", "Mug", "Pencil_case"]


def test_each_missed_object_is_told_why():
    from pqsr.core.scene import Scene, SceneObject, default_viewpoint

    def obj(name: str, indices: range) -> SceneObject:
        where = [0.5, 0.5, 0.05], 0.0, [0.1, 0.1, 0.1]
        return SceneObject.from_yaw(name, name, *where, np.arange(indices.start, indices.stop))

    table = SceneObject("Table", "Table", [0.8, 0.4, 0.0], np.eye(3), [1.6, 0.8, 0.0])
    scene = Scene(
        "s",
        [
            table,
            obj("Found", range(0, 100)),
            obj("Hidden", range(0, 0)),
            obj("Flat", range(100, 150)),
            obj("Split", range(200, 300)),
            obj("Left", range(300, 340)),
            obj("Right", range(340, 400)),
            obj("Buried", range(400, 420)),
            obj("Clipped", range(500, 600)),
        ],
        default_viewpoint(table),
    )
    segments = [
        np.arange(0, 100),  # Found, exactly
        np.arange(200, 240),  # 40 % of Split
        np.arange(240, 270),
        np.arange(300, 400),  # Left and Right as one
        np.arange(400, 500),  # Buried among 80 points of nothing annotated
        np.arange(590, 600),  # 10 % of Clipped; the rest in no segment
    ]
    assert match_segments(segments, scene)[0] == "Found"
    labels, reasons = match_with_reasons(segments, scene)
    assert labels == ["Found", None, None, "Right", None, None]  # 60 of its 100 are Right's
    assert set(reasons) == {"Hidden", "Flat", "Split", "Left", "Buried", "Clipped"}
    assert reasons["Hidden"].startswith("not seen")
    assert reasons["Flat"].startswith("its 50 points are in no segment")
    assert reasons["Split"] == "split: the largest of 2 segments holds 40% of its points"
    assert reasons["Left"] == "merged with Right into one segment"  # 60 of 100 are Right's
    assert reasons["Buried"] == "its segment holds 80 points of other things"
    assert reasons["Clipped"].startswith("only 10% of its points are in a segment")


def test_segment_box_puts_the_longer_side_first_and_turns_with_it():
    """Percentile extents can order the sides otherwise than the hull; the box never does."""
    from pqsr.perception.features import segment_box

    rng = np.random.default_rng(4)
    # A 10 x 11 cm patch, and three stray points that make the hull (not the 0.5-99.5
    # percentiles) longest along x.
    points = np.column_stack(
        [rng.uniform(0, 0.10, 1000), rng.uniform(0, 0.11, 1000), rng.uniform(0, 0.05, 1000)]
    )
    points = np.vstack([points, [[0.3, 0.05, 0.02], [0.31, 0.06, 0.02], [0.29, 0.04, 0.02]]])
    _, yaw, extents = segment_box(points)
    assert extents[0] >= extents[1]
    assert extents[0] == pytest.approx(0.11, abs=0.005)
    axis = np.array([np.cos(yaw), np.sin(yaw)])
    assert abs(axis[1]) > 0.99  # the longer side runs along y: the box turned with it


def test_segment_percentiles_are_numpys():
    """The box's percentiles from one partition are np.percentile's numbers, bit for bit:
    one point, two, ties, both ends, and either side of an index's half."""
    from pqsr.perception.features import percentiles

    rng = np.random.default_rng(7)
    cases = [np.array([0.3]), np.array([2.0, -1.0]), np.round(rng.normal(size=500), 1)]
    cases += [rng.normal(size=n) * 10.0 ** rng.uniform(-3, 2) for n in (3, 64, 201, 4999)]
    for values in cases:
        for q in ((0.5, 99.5), (2.0, 98.0), (0.0, 100.0), (37.3, 62.5)):
            assert percentiles(values.copy(), q) == tuple(np.percentile(values, q))
    assert percentiles(np.array([3.0, 1.0, 2.0, 10.0]), (25.0, 50.0)) == (1.75, 2.5)  # by hand


def test_headers_that_promise_too_much_are_refused_before_allocating(tmp_path):
    import struct

    header = (
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT {count}\nWIDTH {w}\n"
        "HEIGHT 1\nPOINTS {n}\nDATA {data}\n"
    )
    bomb = tmp_path / "bomb.pcd"
    bomb.write_bytes(
        header.format(count="1 1 1000000000", w=1, n=1, data="binary").encode() + bytes(16)
    )
    with pytest.raises(DataFileError, match="the header promises 4,000,000,008 bytes"):
        read_cloud(bomb)
    bomb.write_bytes(
        header.format(count="1 1 1", w=10**8, n=10**8, data="binary_compressed").encode()
        + struct.pack("<II", 10, 12 * 10**8)
        + bytes(10)
    )
    with pytest.raises(DataFileError, match="compressed block sizes"):
        read_cloud(bomb)
    bomb.write_bytes(header.format(count="1 1 1", w=3, n=2, data="ascii").encode() + b"1 2 3\n")
    with pytest.raises(DataFileError, match="WIDTH x HEIGHT = 3 x 1 but POINTS 2"):
        read_cloud(bomb)


def test_an_annotation_of_another_cloud_is_refused(tmp_path, desk):
    cloud, _ = desk
    write_pcd(tmp_path / "desk.pcd", cloud)
    beyond = len(cloud) + 5  # write_pcd writes the finite points only
    (tmp_path / "desk.xml").write_text(
        "<scenario><annotatedFrom>desk.pcd</annotatedFrom><allObjects><object><name>Mug</name>"
        "<pose><x>0</x><y>0</y><z>0</z><roll>0</roll><pitch>0</pitch><yaw>0</yaw></pose>"
        "<dimensions><length>0.1</length><width>0.1</width><height>0.1</height></dimensions>"
        f"<indices>1 2 {beyond}</indices></object></allObjects></scenario>"
    )
    result = runner.invoke(
        app, ["train-perception", str(tmp_path / "desk.xml"), "--out", str(tmp_path / "p.json")]
    )
    assert result.exit_code == 2
    assert f"object 'Mug': point index {beyond} is beyond the {len(cloud)} points" in (
        result.output
    )
    assert not (tmp_path / "p.json").exists()


def test_score_segments_on_a_hand_made_labelled_cloud(tmp_path, desk):
    """Labels from the desk's own truth: table 1, box i part 20 + 10 i; the segmentation finds
    each box whole, so every part is found with IoU near 1, one segment per object."""
    import pypcd4

    from pqsr.segmentation.scoring import score_segmentation, whole_objects

    cloud, truth = desk
    own = truth[cloud.indices]
    on_table = (own < 0) & (np.abs(cloud.points[:, 2] - TABLE_HEIGHT) < 0.01)
    labels = np.where(own >= 0, 20 + 10 * own, np.where(on_table, 1, 0))  # floor, wall: 0
    columns = [cloud.points[:, 0], cloud.points[:, 1], cloud.points[:, 2], labels]
    types = (np.float32, np.float32, np.float32, np.uint32)
    out = pypcd4.PointCloud.from_points(columns, ("x", "y", "z", "label"), types)
    out.save(tmp_path / "labelled.pcd")
    segments = tmp_path / "seg.json"
    result = runner.invoke(
        app, ["segment", str(tmp_path / "labelled.pcd"), "--json", str(segments)]
    )
    assert result.exit_code == 0, result.output
    labelled, scores = str(tmp_path / "labelled.pcd"), str(tmp_path / "score.json")
    result = runner.invoke(
        app, ["score-segments", labelled, "--segments", str(segments), "--json", scores]
    )
    assert result.exit_code == 0, result.output
    assert "3 of 3 parts found" in result.output and "3 of 3 whole objects" in result.output
    score = json.loads((tmp_path / "score.json").read_text())
    assert score["objects"]["segments_per_object"] == {"2": 1, "3": 1, "4": 1}
    assert all(p["best_iou"] > 0.8 for p in score["parts"]["parts"])
    assert score["parts"]["table_distance"] < 0.005
    # A segment made of two parts: its parts are scored against the labelled parts, the
    # segment against the whole object (labels 40 and 41 are one object).
    document = json.loads(segments.read_text())
    box = document["segments"][0]["indices"]
    relabelled = labels.copy()
    relabelled[box[: len(box) // 3]] = labels[box[0]] + 1  # a second part of that object
    out = pypcd4.PointCloud.from_points([*columns[:3], relabelled], ("x", "y", "z", "label"), types)
    out.save(tmp_path / "parts.pcd")
    document["segments"][0]["parts"] = [box[len(box) // 3 :], box[: len(box) // 3]]
    (tmp_path / "parts.json").write_text(json.dumps(document))
    result = runner.invoke(
        app,
        [
            "score-segments",
            str(tmp_path / "parts.pcd"),
            "--segments",
            str(tmp_path / "parts.json"),
            "--json",
            scores,
        ],
    )
    assert result.exit_code == 0, result.output
    assert "4 of 4 parts found" in result.output and "3 of 3 whole objects" in result.output
    score = json.loads((tmp_path / "score.json").read_text())
    first, second = score["parts"]["parts"][:2]  # the box's label, and its new part's
    assert second["best_iou"] == 1.0 and first["best_iou"] > 0.8 and first["object"] == 2
    # By hand: part 20 of 4 points, segment 0 holds 3 of them and 1 other: IoU 3 / (4 + 4 - 3).
    by_hand = score_segmentation(
        np.array([20, 20, 20, 20, 30, 1]), [np.array([0, 1, 2, 4])], min_points=1
    )
    found = [(p.label, p.best_iou, p.found) for p in by_hand.parts]
    assert found == [(20, 0.6, True), (30, 0.25, False)]  # 30: 1 in common of 1 + 4 - 1
    assert by_hand.segments_per_object == {2: 1, 3: 0}
    np.testing.assert_array_equal(
        whole_objects(np.array([0, 1, 5, 20, 21, 29, 30, 47])), [0, 1, 5, 20, 20, 20, 30, 40]
    )
    result = runner.invoke(
        app,
        [
            "score-segments",
            str(tmp_path / "labelled.pcd"),
            "--segments",
            str(tmp_path / "labelled.pcd"),
        ],
    )
    assert result.exit_code == 2 and "not valid JSON" in result.output
    for wrong in (1.5, True):  # an index that is no index is refused, never cut to one
        bad = json.loads(segments.read_text())
        bad["segments"][1]["indices"][0] = wrong
        (tmp_path / "bad.json").write_text(json.dumps(bad))
        given = ["score-segments", labelled, "--segments", str(tmp_path / "bad.json")]
        result = runner.invoke(app, given)
        assert result.exit_code == 2
        assert f"segment 1: point indices must be whole numbers; got {wrong!r}" in result.output


@pytest.mark.parametrize("seed", range(4))
def test_up_is_found_at_any_rotation_of_the_world_and_sensor(desk, seed):
    """A desk with a floor and a wall, turned any way with its sensor: the table, its up and
    its segments are those found when up is given."""
    from conftest import rigid_motion

    cloud, _ = desk
    given = segment_cloud(cloud, seed=0)
    rotation, translation = rigid_motion(seed, full_3d=True)
    sensor = rotation @ np.array([0.6, -1.0, 1.6]) + translation
    moved = PointCloud(
        cloud.points @ rotation.T + translation,
        cloud.colours,
        cloud.indices,
        cloud.n_input,
        cloud.width,
        1,
        None,
        tuple(sensor),
    )
    found = segment_cloud(moved, SegmentationParams(up=None), seed=0)
    up = rotation.T @ np.asarray(found.params.up)
    assert np.degrees(np.arccos(min(1.0, up @ [0, 0, 1]))) < 2.0
    assert found.n_segments == given.n_segments
    np.testing.assert_allclose(found.table_size, given.table_size, atol=0.01)


def test_up_is_found_on_a_turned_real_kinect_cloud():
    """A labelled mOSD cloud (camera frame, tilted about 40 degrees) turned at random, its
    sensor with it: the table is found, its plane within 1.5 cm of the labelled table."""
    from conftest import DATA, rigid_motion

    from pqsr.io.clouds import read_cloud
    from pqsr.segmentation.scoring import read_point_labels

    path = need(DATA / "mosd" / "learn" / "learn20.pcd")
    cloud, labels = read_cloud(path), read_point_labels(path)
    table = np.isin(np.arange(cloud.n_input), cloud.indices) & (labels >= 1) & (labels <= 9)
    rotation, translation = rigid_motion(3, full_3d=True)
    turned = cloud.points @ rotation.T + translation
    moved = PointCloud(
        turned,
        cloud.colours,
        cloud.indices,
        cloud.n_input,
        cloud.width,
        cloud.height,
        None,
        tuple(translation),
    )
    found = segment_cloud(moved, SegmentationParams(up=None), seed=0)
    position = {int(i): row for row, i in enumerate(cloud.indices)}
    on_table = moved.points[[position[i] for i in np.flatnonzero(table)]]
    plane = found.plane
    assert np.median(np.abs(on_table @ plane.normal + plane.offset)) < 0.015
    assert found.n_segments >= 2


def test_segment_by_geometry_alone_and_a_smaller_table(tmp_path, desk):
    from pqsr.io.clouds import write_pcd_arrays

    cloud, _ = desk  # a world-frame cloud: --up auto needs its sensor, the PCD's VIEWPOINT
    write_pcd_arrays(
        tmp_path / "desk.pcd",
        cloud.points,
        cloud.colours,
        viewpoint=(0.6, -1.0, 1.6, 1.0, 0.0, 0.0, 0.0),
    )
    out = tmp_path / "s.json"
    result = runner.invoke(
        app,
        [
            "segment",
            str(tmp_path / "desk.pcd"),
            "--json",
            str(out),
            "--colour-tolerance",
            "none",
            "--min-table-area",
            "0.1",
            "--up",
            "auto",
        ],
    )
    assert result.exit_code == 0, result.output
    assert len(json.loads(out.read_text())["segments"]) == 3  # three separate boxes
    bad = runner.invoke(
        app, ["segment", str(tmp_path / "desk.pcd"), "--json", str(out), "--colour-tolerance", "-1"]
    )
    assert bad.exit_code == 2 and "error: --colour-tolerance: must be in (0, 1000]" in bad.output


def test_an_ascii_pcd_promising_more_values_than_its_text_holds_is_refused(tmp_path):
    path = tmp_path / "bomb.pcd"
    path.write_bytes(
        b"# .PCD v0.7\nVERSION 0.7\nFIELDS x\nSIZE 4\nTYPE F\nCOUNT 1000000000\n"
        b"WIDTH 1\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1\n"
        b"DATA ascii\n1\n"
    )
    with pytest.raises(pqsr.DataFileError, match="promises 1,000,000,000 values"):
        pqsr.read_cloud(path)
    path.write_bytes(
        b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n"
        b"COUNT 1 1 1\nWIDTH 1\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1\n"
        b"DATA ascii\n1 2 3"
    )
    # (above: the shortest text that holds three values)
    assert pqsr.read_cloud(path).points.tolist() == [[1.0, 2.0, 3.0]]


def test_the_real_desks_ious_as_docs_clouds_states_them(tmp_path):
    """docs/clouds.md: each labelled object of the real desk cloud found, with these IoUs,
    scored through the annotation's point indices (``score-segments --labels``)."""
    cloud = need(TOOL_DIR / "example_segmentated.pcd")
    segments = tmp_path / "seg.json"
    assert runner.invoke(app, ["segment", str(cloud), "--json", str(segments)]).exit_code == 0
    scored = tmp_path / "iou.json"
    done = runner.invoke(
        app,
        ["score-segments", str(cloud), "--segments", str(segments), "--json", str(scored),
         "--labels", str(TOOL_DIR / "example_annotation.xml")],
    )  # fmt: skip
    assert done.exit_code == 0, done.output
    parts = json.loads(scored.read_text())["parts"]["parts"]
    assert [round(p["best_iou"], 2) for p in parts] == [0.89, 0.84, 0.86, 0.82]
    assert "no labelled table points" in done.output
