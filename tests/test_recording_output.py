"""Detections as ROS messages in a recording (``detect --out results.mcap`` or ``.bag``): read
back with rosbags and, for MCAP, with the ``mcap`` package's reader as a second, independent
reader; every frame has its Detection3DArray and MarkerArray at the input's stamp and in its
frame id, and each holds the JSON Lines row's boxes and probabilities."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_bags import _camera_frame, model_file  # noqa: F401  (the fixture)
from typer.testing import CliRunner

from pqsr.cli import app
from pqsr.core.geometry import matrix_quaternion, quaternion_matrix, yaw_rotation
from pqsr.io.bags import read_bag, write_bag
from pqsr.io.recording_output import (
    DETECTIONS_TOPIC,
    MARKERS_TOPIC,
    VISION_MSGS,
    box_in_sensor_frame,
    frame_messages,
    typestore_for,
)

runner = CliRunner()

DOCUMENTED = {  # https://docs.ros.org/en/humble/p/vision_msgs/__message_definitions.html
    "vision_msgs/msg/Detection3DArray": [("std_msgs/Header", "header"),
                                         ("vision_msgs/Detection3D[]", "detections")],
    "vision_msgs/msg/Detection3D": [("std_msgs/Header", "header"),
                                    ("vision_msgs/ObjectHypothesisWithPose[]", "results"),
                                    ("vision_msgs/BoundingBox3D", "bbox"), ("string", "id")],
    "vision_msgs/msg/ObjectHypothesisWithPose": [("vision_msgs/ObjectHypothesis", "hypothesis"),
                                                 ("geometry_msgs/PoseWithCovariance", "pose")],
    "vision_msgs/msg/ObjectHypothesis": [("string", "class_id"), ("float64", "score")],
    "vision_msgs/msg/BoundingBox3D": [("geometry_msgs/Pose", "center"),
                                      ("geometry_msgs/Vector3", "size")],
}  # fmt: skip


def test_the_message_definitions_are_the_ones_ros2_publishes():
    for name, fields in DOCUMENTED.items():
        written = [tuple(line.split()) for line in VISION_MSGS[name].splitlines()]
        assert written == fields, name


def test_a_box_goes_back_to_the_sensor_frame_by_hand():
    # The table frame is the sensor frame turned 90 degrees about z and moved 1 m along x.
    T = np.eye(4)
    T[:3, :3] = yaw_rotation(np.pi / 2)
    T[:3, 3] = [1.0, 0.0, 0.0]
    centre, q = box_in_sensor_frame({"centre": [1.0, 2.0, 0.5], "yaw": np.pi / 2}, T)
    np.testing.assert_allclose(centre, [2.0, 0.0, 0.5], atol=1e-12)  # R^T (c - t)
    np.testing.assert_allclose(q, [0, 0, 0, 1], atol=1e-12)  # the yaw undoes the turn
    rng = np.random.default_rng(0)
    for _ in range(50):
        w, x, y, z = rng.normal(size=4)
        R = quaternion_matrix((w, x, y, z))
        np.testing.assert_allclose(quaternion_matrix(matrix_quaternion(R)), R, atol=1e-9)


def _recorded(tmp_path, model, name):
    frames = [_camera_frame(seed) for seed in range(2)]
    write_bag(tmp_path / "desks", frames, ros=2)
    out = tmp_path / name
    done = runner.invoke(
        app, ["detect", str(tmp_path / "desks"), "--model", str(model), "--out", str(out)]
    )
    assert done.exit_code == 0, done.output
    assert f"wrote {out} (from its rows, {name}.jsonl" in done.output
    rows = [json.loads(line) for line in (tmp_path / f"{name}.jsonl").read_text().splitlines()]
    return out, rows, list(read_bag(tmp_path / "desks"))


@pytest.mark.parametrize("name", ["results.mcap", "results.bag"])
def test_a_recording_holds_each_frame_as_its_json_line_says(tmp_path, model_file, name):  # noqa: F811
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out, rows, inputs = _recorded(tmp_path, model_file, name)
    plain = get_typestore(Stores.ROS1_NOETIC if name.endswith(".bag") else Stores.ROS2_HUMBLE)
    seen: dict[str, list] = {DETECTIONS_TOPIC: [], MARKERS_TOPIC: []}
    # A store without vision_msgs: the definitions travel in the recording itself.
    with AnyReader([out], default_typestore=plain) as reader:
        for connection, stamp, raw in reader.messages():
            seen[connection.topic].append((stamp, reader.deserialize(raw, connection.msgtype)))
    assert len(seen[DETECTIONS_TOPIC]) == len(seen[MARKERS_TOPIC]) == len(rows) == 2
    for (stamp, found), row, frame in zip(seen[DETECTIONS_TOPIC], rows, inputs, strict=True):
        assert stamp == frame.stamp == row["stamp"]
        assert found.header.frame_id == frame.frame_id == row["frame_id"]
        assert [d.id for d in found.detections] == [o["id"] for o in row["objects"]]
        T = np.array(row["table"]["T_table_cloud"])
        for detection, obj in zip(found.detections, row["objects"], strict=True):
            c = detection.bbox.center.position
            back = T @ np.array([c.x, c.y, c.z, 1.0])
            np.testing.assert_allclose(back[:3], obj["box"]["centre"], atol=1e-9)
            size = detection.bbox.size
            np.testing.assert_allclose([size.x, size.y, size.z], obj["box"]["extents"])
            scores = {h.hypothesis.class_id: h.hypothesis.score for h in detection.results}
            if obj["label"] == "Unknown":
                assert scores == {}
            else:
                assert scores == pytest.approx(obj["distribution"])
    markers = seen[MARKERS_TOPIC][0][1].markers
    assert markers[0].action == 3 and len(markers) == 1 + 2 * len(rows[0]["objects"])
    texts = [m.text for m in markers if m.type == 9]
    assert all(t == "Unknown" or t.split()[0] in rows[0]["classes"] for t in texts)


def test_an_mcap_recording_reads_with_the_mcap_packages_own_reader(tmp_path, model_file):  # noqa: F811
    from mcap.reader import make_reader

    out, _, inputs = _recorded(tmp_path, model_file, "results.mcap")
    store = typestore_for("mcap")
    with open(out, "rb") as stream:
        reader = make_reader(stream)
        schemas = {s.name: s for s in reader.get_summary().schemas.values()}
        assert {"vision_msgs/msg/Detection3DArray", "visualization_msgs/msg/MarkerArray"} <= set(
            schemas
        )
        text = schemas["vision_msgs/msg/Detection3DArray"].data.decode()
        assert "vision_msgs/ObjectHypothesisWithPose[] results" in text  # nested defs carried
        stamps = []
        for schema, _, message in reader.iter_messages(topics=[DETECTIONS_TOPIC]):
            found = store.deserialize_cdr(message.data, schema.name)
            stamps.append(message.log_time)
            assert found.header.frame_id == inputs[0].frame_id
        assert stamps == [f.stamp for f in inputs]


def test_a_recording_is_never_replaced_unless_resumed(tmp_path, model_file):  # noqa: F811
    out, _, _ = _recorded(tmp_path, model_file, "results.mcap")
    before = out.read_bytes()
    again = runner.invoke(
        app, ["detect", str(tmp_path / "desks"), "--model", str(model_file), "--out", str(out)]
    )
    assert again.exit_code == 2 and "exists; give --resume" in again.output
    resumed = runner.invoke(
        app,
        ["detect", str(tmp_path / "desks"), "--model", str(model_file), "--out", str(out),
         "--resume"],
    )  # fmt: skip
    assert resumed.exit_code == 0 and "2 already in" in resumed.output
    assert out.read_bytes() == before  # made again from the same rows: the same recording


def test_an_unknown_object_has_no_hypothesis_and_a_grey_unknown_marker():
    store = typestore_for("mcap")
    row = {
        "frame_id": "cam",
        "table": {"T_table_cloud": np.eye(4).tolist()},
        "objects": [
            {"id": "segment_0", "box": {"centre": [0, 0, 0.05], "extents": [0.1, 0.1, 0.1],
             "yaw": 0.0}, "distribution": {"Mug": 0.7, "Mouse": 0.3}, "label": "Unknown"},
        ],
    }  # fmt: skip
    detections, markers = frame_messages(store, row, 5)
    assert detections.detections[0].results == []
    assert markers.markers[2].text == "Unknown" and markers.markers[2].color.r == 0.6
    assert detections.header.stamp.sec == 0 and detections.header.stamp.nanosec == 5


def test_with_cloud_the_recording_carries_each_frame_with_its_segments(tmp_path, model_file):  # noqa: F811
    from rosbags.highlevel import AnyReader

    frames = [_camera_frame(seed) for seed in range(2)]
    write_bag(tmp_path / "desks", frames, ros=2)
    out = tmp_path / "r.mcap"
    arguments = ["detect", str(tmp_path / "desks"), "--model", str(model_file)]
    done = runner.invoke(app, [*arguments, "--out", str(out), "--with-cloud"])
    assert done.exit_code == 0, done.output
    rows = [json.loads(line) for line in (tmp_path / "r.mcap.jsonl").read_text().splitlines()]
    layout = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<f4"),
                       ("segment", "<i4")])  # fmt: skip
    clouds = []
    with AnyReader([out], default_typestore=typestore_for("mcap")) as reader:
        for connection, stamp, raw in reader.messages():
            if connection.topic == "/pqsr/cloud":
                clouds.append((stamp, reader.deserialize(raw, connection.msgtype)))
    assert len(clouds) == 2
    for (stamp, message), row, (points, _, width, height) in zip(clouds, rows, frames, strict=True):
        assert stamp == row["stamp"] and (message.width, message.height) == (width, height)
        assert [f.name for f in message.fields] == ["x", "y", "z", "rgb", "segment"]
        data = np.frombuffer(message.data.tobytes(), dtype=layout)
        counts = np.bincount(data["segment"] + 1)[1:]
        assert counts.tolist() == [o["n_points"] for o in row["objects"]]
        xyz = np.column_stack([data["x"], data["y"], data["z"]])
        np.testing.assert_allclose(xyz, points.astype(np.float32), equal_nan=True)
    jsonl = runner.invoke(app, [*arguments, "--out", str(tmp_path / "r.jsonl"), "--with-cloud"])
    assert jsonl.exit_code == 2
    assert jsonl.output.startswith("error: --with-cloud: needs a recording")
