"""ROS bags in (rosbags' own writer makes them), labelled frames out: serial, on two processes
and on a local Dask cluster, the same lines."""

from __future__ import annotations

import json
import os
import signal

import numpy as np
import pytest
from cloudgen import desk_cloud
from conftest import synthetic_desks
from typer.testing import CliRunner

from pqsr.cli import app
from pqsr.errors import DataFileError, PqsrWarning
from pqsr.io.bags import BagFrame, read_bag, write_bag
from pqsr.models.registry import make_model, save_model
from pqsr.perception.front_ends import BoxObserver

runner = CliRunner()


def _organised(seed: int = 0):
    """A desk cloud laid out as a 64-wide grid (NaN kept; its rows are not a sensor's image):
    points, colours, width, height."""
    cloud, _ = desk_cloud(seed, spacing=0.01)
    n = len(cloud.points) - len(cloud.points) % 64
    points = cloud.points[:n].copy()
    points[::37] = np.nan  # a sensor's missing depths
    return points, cloud.colours[:n], 64, n // 64


@pytest.mark.parametrize(
    ("name", "ros", "big_endian", "organised"),
    [("r1.bag", 1, False, True), ("r2", 2, False, False), ("r2.mcap", 2, True, True)],
    ids=["ros1-bag", "ros2-sqlite-unorganised", "ros2-mcap-big-endian"],
)
def test_bag_frames_decode_to_the_clouds_written(tmp_path, name, ros, big_endian, organised):
    points, colours, width, height = _organised()
    if not organised:
        width, height = len(points), 1
    write_bag(
        tmp_path / name,
        [(points, colours, width, height), (points[:100], None, 100, 1)],
        ros=ros,
        big_endian=big_endian,
    )
    frames = list(read_bag(tmp_path / name))
    assert [type(f) for f in frames] == [BagFrame, BagFrame]
    first = frames[0]
    finite = np.flatnonzero(np.all(np.isfinite(points), axis=1))
    np.testing.assert_array_equal(first.cloud.indices, finite)  # NaN dropped, positions kept
    np.testing.assert_allclose(first.cloud.points, points[finite].astype(np.float32))
    np.testing.assert_array_equal(first.cloud.colours, colours[finite])
    shape = (first.cloud.width, first.cloud.height, first.cloud.n_input)
    assert shape == (width, height, len(points))
    assert first.frame_id == "camera_depth_optical_frame" and first.stamp == 1_700_000_000 * 10**9
    assert frames[1].cloud.colours is None and frames[1].index == 1
    assert [f.index for f in read_bag(tmp_path / name, every=2)] == [0]
    assert [f.index for f in read_bag(tmp_path / name, start=0.05)] == [1]  # 0.1 s apart


def test_bad_bags_topics_and_messages_get_one_clear_line(tmp_path):
    (tmp_path / "junk.bag").write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 4)
    with pytest.raises(DataFileError, match=r"junk\.bag: not a readable ROS bag"):
        list(read_bag(tmp_path / "junk.bag"))
    points, colours, width, height = _organised()
    write_bag(tmp_path / "one.bag", [(points, colours, width, height)] * 3, ros=1)
    with pytest.raises(
        DataFileError,
        match="topic /other is not in the bag; PointCloud2 topics: /camera/depth/points",
    ):
        list(read_bag(tmp_path / "one.bag", topic="/other"))
    data = (tmp_path / "one.bag").read_bytes()
    (tmp_path / "cut.bag").write_bytes(data[: len(data) * 2 // 3])
    try:
        items = list(read_bag(tmp_path / "cut.bag"))
    except DataFileError as error:  # an index that is gone: the bag cannot be opened
        assert "cut.bag" in str(error)
    else:
        assert all(isinstance(i, BagFrame | DataFileError) for i in items)


def test_a_message_without_xyz_is_an_error_for_that_frame_only(tmp_path):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    cls = store.types
    message = cls["sensor_msgs/msg/PointCloud2"](
        header=cls["std_msgs/msg/Header"](
            stamp=cls["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="cam"
        ),
        height=1,
        width=2,
        fields=[cls["sensor_msgs/msg/PointField"](name="intensity", offset=0, datatype=7, count=1)],
        is_bigendian=False,
        point_step=4,
        row_step=8,
        data=np.zeros(8, dtype=np.uint8),
        is_dense=True,
    )
    with Writer(tmp_path / "noxyz", version=9) as writer:
        connection = writer.add_connection("/points", message.__msgtype__, typestore=store)
        writer.write(connection, 1, store.serialize_cdr(message, message.__msgtype__))
    (item,) = list(read_bag(tmp_path / "noxyz"))
    assert isinstance(item, DataFileError) and "has no x, y, z field" in str(item)
    assert "/points #0" in str(item) and item.index == 0


def _camera_frame(seed: int):
    """A simulated Kinect V2 frame (512 x 424, NaN for missing depth) in the camera's optical
    frame, as a robot's recording holds it: points, colours, width, height."""
    from pqsr.sim.desks import HEIGHT, WIDTH, dataset_scene

    _, frame, _ = dataset_scene(seed, 0)
    points = (frame.points - frame.camera.position) @ frame.camera.rotation
    return points, frame.colours, WIDTH, HEIGHT


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    observer = BoxObserver()
    model = make_model("paper").fit([observer(s) for s in synthetic_desks(4, 2)])
    path = tmp_path_factory.mktemp("model") / "model.json"
    save_model(model, path)
    return path


def test_detect_on_bags_is_the_same_serially_on_processes_and_on_dask(tmp_path, model_file):
    frames = [_camera_frame(seed) for seed in range(2)]
    write_bag(tmp_path / "desks.bag", frames, ros=1)
    write_bag(tmp_path / "desks2", frames[1:], ros=2)
    empty = np.full((64 * 10, 3), np.nan)
    write_bag(tmp_path / "blank.bag", [(empty, None, 64, 10)], ros=1)  # a frame with no table
    inputs = [str(tmp_path / n) for n in ("desks.bag", "blank.bag", "desks2")]
    outputs = {}
    for name, extra in (
        ("serial", []),
        ("processes", ["--workers", "2"]),
        ("dask", ["--workers", "2", "--scheduler", "local"]),
    ):
        out = tmp_path / f"{name}.jsonl"
        result = runner.invoke(
            app, ["detect", *inputs, "--model", str(model_file), "--out", str(out), *extra]
        )
        assert result.exit_code == 0, result.output
        assert "3 frames labelled, 1 failed" in result.output
        outputs[name] = out.read_text()
    assert outputs["serial"] == outputs["processes"] == outputs["dask"]
    lines = [json.loads(line) for line in outputs["serial"].splitlines()]
    assert [(line["source"].rsplit("/", 1)[1], line["frame"]) for line in lines] == [
        ("desks.bag", 0),
        ("desks.bag", 1),
        ("blank.bag", 0),
        ("desks2", 0),
    ]
    assert "no finite points" in lines[2]["error"]
    assert lines[0]["objects"] and {"box", "distribution", "label"} <= set(lines[0]["objects"][0])
    # An interrupted run: the last line cut short; --resume completes it to the same file.
    cut = tmp_path / "cut.jsonl"
    text = outputs["serial"]
    cut.write_text(text[: text.index("\n", len(text) // 2) + 40])
    result = runner.invoke(
        app, ["detect", *inputs, "--model", str(model_file), "--out", str(cut), "--resume"]
    )
    assert result.exit_code == 0, result.output
    assert cut.read_text() == outputs["serial"]
    again = runner.invoke(app, ["detect", *inputs, "--model", str(model_file), "--out", str(cut)])
    assert again.exit_code == 2 and "exists; give --resume" in again.output
    blank = str(tmp_path / "blank.bag")
    none = str(tmp_path / "none.jsonl")
    nothing = runner.invoke(app, ["detect", blank, "--model", str(model_file), "--out", none])
    assert nothing.exit_code == 2  # nothing could be read


def test_detect_inputs_folders_globs_and_their_errors(tmp_path, model_file):
    from pqsr.io.clouds import write_pcd_arrays
    from pqsr.pipeline.batch import expand_inputs

    points, colours, width, height = _organised()
    for i in range(2):
        write_pcd_arrays(tmp_path / f"c{i}.pcd", points, colours, width, height)
    (tmp_path / "notes.txt").write_text("x")
    assert [p.name for p in expand_inputs([str(tmp_path)])] == ["c0.pcd", "c1.pcd"]
    assert [p.name for p in expand_inputs([str(tmp_path / "c*.pcd")])] == ["c0.pcd", "c1.pcd"]
    with pytest.raises(DataFileError, match="matches no file"):
        expand_inputs([str(tmp_path / "*.ply")])
    # Special files in a folder or a glob could block or never end: skipped, named.
    special = tmp_path / "special"
    special.mkdir()
    os.mkfifo(special / "x.pcd")
    os.mkfifo(special / "x.bag")
    (special / "zero.pcd").symlink_to("/dev/zero")
    write_pcd_arrays(special / "real.pcd", points, colours, width, height)
    for given in (special, special / "*"):
        with pytest.warns(PqsrWarning, match="not a regular file") as caught:
            assert [p.name for p in expand_inputs([str(given)])] == ["real.pcd"]
        assert sorted(str(w.message).split(":")[0].rsplit("/", 1)[1] for w in caught) == [
            "x.bag",
            "x.pcd",
            "zero.pcd",
        ]
    done = runner.invoke(
        app,
        ["detect", str(special), "--model", str(model_file), "--out", str(tmp_path / "s.jsonl")],
    )
    assert done.exit_code == 0, done.output
    assert done.output.count("skipped, not a regular file") == 3
    assert len((tmp_path / "s.jsonl").read_text().splitlines()) == 1
    with pytest.raises(DataFileError, match="neither a cloud"):
        expand_inputs([str(tmp_path / "notes.txt")])
    result = runner.invoke(
        app,
        [
            "detect",
            str(tmp_path / "c*.pcd"),
            "--model",
            str(model_file),
            "--out",
            str(tmp_path / "r.jsonl"),
        ],
    )
    assert result.exit_code == 0, result.output
    lines = [json.loads(x) for x in (tmp_path / "r.jsonl").read_text().splitlines()]
    assert [line["frame"] for line in lines] == [None, None]
    result = runner.invoke(
        app,
        [
            "detect",
            str(tmp_path / "c0.pcd"),
            "--model",
            str(model_file),
            "--out",
            str(tmp_path / "c0.pcd"),
        ],
    )
    assert result.exit_code == 2 and "is also an input" in result.output


def test_a_topic_of_another_type_is_named_with_its_type(tmp_path):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    String = store.types["std_msgs/msg/String"]
    with Writer(tmp_path / "chat", version=9) as writer:
        connection = writer.add_connection("/chatter", String.__msgtype__, typestore=store)
        writer.write(connection, 1, store.serialize_cdr(String(data="hi"), String.__msgtype__))
    with pytest.raises(
        DataFileError,
        match="topic /chatter is a std_msgs/msg/String topic; PointCloud2 topics: none",
    ):
        list(read_bag(tmp_path / "chat", topic="/chatter"))
    with pytest.raises(DataFileError, match="give --topic: PointCloud2 topics in the bag: none"):
        list(read_bag(tmp_path / "chat"))


def test_batch_options_are_checked_before_any_output_naming_the_option(tmp_path, model_file):
    write_bag(tmp_path / "one.bag", [_camera_frame(0)], ros=1)
    out = tmp_path / "r.jsonl"
    base = ["detect", str(tmp_path / "one.bag"), "--model", str(model_file), "--out", str(out)]
    refused = {
        ("--start", "5", "--end", "1"): "--start: must come before --end; got 5 and 1",
        ("--start", "nan"): "--start: must be a finite number of seconds >= 0; got nan",
        ("--end", "inf"): "--end: must be a finite number of seconds >= 0; got inf",
        ("--start", "-inf"): "--start: must be a finite number",
        ("--end", "-1"): "--end: must be a finite number",
        ("--every", "0"): "--every: must be at least 1",
        ("--workers", "0"): "--workers: must be at least 1",
        ("--workers", "100000"): "--workers: 100000 is more than",
        ("--start", "100"): "no frame to label in",  # past the recording's end
    }
    for options, message in refused.items():
        done = runner.invoke(app, [*base, *options])
        assert done.exit_code == 2 and f"error: {message}" in done.output, (options, done.output)
        assert not out.exists(), options  # nothing made by a refused run
    empty = tmp_path / "empty"
    empty.mkdir()
    done = runner.invoke(app, ["detect", str(empty), "--model", str(model_file), "--out", str(out)])
    assert done.exit_code == 2 and "holds no cloud (.pcd, .ply) and no ROS bag" in done.output
    assert not out.exists()
    fifo = tmp_path / "results.fifo"
    os.mkfifo(fifo)  # no reader: refused before any frame, not a hang
    done = runner.invoke(app, [*base[:-1], str(fifo)])
    assert done.exit_code == 2 and "cannot write (a FIFO with no reader)" in done.output
    far = runner.invoke(app, [*base, "--end", "1e300"])  # beyond any recording: all of it
    assert far.exit_code == 0, far.output
    assert len(out.read_text().splitlines()) == 1


def test_resume_keeps_every_whole_line_and_appends_only_to_its_own_run(
    tmp_path, model_file, monkeypatch
):
    import fcntl

    from pqsr.io.clouds import write_pcd_arrays

    points, colours, width, height = _organised()
    for name in ("a", "b"):
        write_pcd_arrays(tmp_path / f"{name}.pcd", points, colours, width, height)
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "r.jsonl"
    run = ["--model", str(model_file), "--out", str(out)]
    assert runner.invoke(app, ["detect", "a.pcd", *run]).exit_code == 0
    whole = out.read_text()
    assert whole.count("\n") == 1 and '"run":' in whole
    out.write_text(whole.rstrip("\n"))  # one whole line, its newline missing: nothing to drop
    done = runner.invoke(app, ["detect", "./a.pcd", str(tmp_path / "b.pcd"), *run, "--resume"])
    assert done.exit_code == 0, done.output
    assert "1 frames labelled, 0 failed, 1 already in" in done.output  # ./a.pcd is a.pcd
    lines = out.read_text().splitlines()
    assert lines[0] == whole.rstrip("\n") and len(lines) == 2
    out.write_text(out.read_text() + lines[1][:30])  # a line cut short by a killed run
    done = runner.invoke(app, ["detect", "a.pcd", "b.pcd", *run, "--resume"])
    assert done.exit_code == 0, done.output
    assert "dropped its last line, cut short by an interrupted run (30 bytes)" in done.output
    assert out.read_text().splitlines() == lines
    other = runner.invoke(app, ["detect", "a.pcd", *run, "--resume", "--seed", "1"])
    assert other.exit_code == 2 and "line 1 was made by another model or other settings" in (
        other.output
    )
    with open(out, "a") as holder:  # another run writing it
        fcntl.flock(holder.fileno(), fcntl.LOCK_EX)
        second = runner.invoke(app, ["detect", "a.pcd", *run, "--resume"])
    assert second.exit_code == 2 and "another pqsr detect is writing it" in second.output
    folder = runner.invoke(app, ["detect", "a.pcd", *run[:-1], str(tmp_path), "--resume"])
    assert folder.exit_code == 2 and "is a folder; give a results file" in folder.output
    assert out.read_text().splitlines() == lines


@pytest.mark.parametrize(
    ("sent", "to_group", "status", "said"),
    [
        (signal.SIGINT, True, 130, "interrupted\n"),  # Ctrl-C: the terminal signals the group
        (signal.SIGTERM, False, 143, "terminated\n"),
        (signal.SIGKILL, False, -9, ""),  # the workers must end by themselves
    ],
)
def test_signals_end_a_run_with_workers_in_one_line_leaving_no_process(
    tmp_path, model_file, sent, to_group, status, said
):
    import subprocess
    import sys
    import time

    from pqsr.io.clouds import write_pcd_arrays

    points, colours, width, height = _organised()
    write_pcd_arrays(tmp_path / "c.pcd", points, colours, width, height)
    folder = tmp_path / "clouds"
    folder.mkdir()
    for i in range(400):
        (folder / f"{i:03d}.pcd").symlink_to(tmp_path / "c.pcd")
    out = tmp_path / "r.jsonl"
    command = ["detect", str(folder), "--model", str(model_file), "--out", str(out)]
    run = subprocess.Popen(
        [sys.executable, "-m", "pqsr", *command, "--workers", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a terminal's job
        # with Ctrl-C at its default, as a terminal's job has it: run from a background job
        # of a shell (a CI script's `cmd &`), the test would hand down SIGINT ignored
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    for _ in range(600):  # until the workers are at work
        if out.exists() and out.stat().st_size:
            break
        time.sleep(0.05)
    if to_group:
        os.killpg(run.pid, sent)
    else:
        run.send_signal(sent)
    _, errors = run.communicate(timeout=60)
    assert run.returncode == status and errors == said, errors
    for _ in range(100):  # a killed parent's workers notice within a second
        left = subprocess.run(["pgrep", "-g", str(run.pid)], capture_output=True, text=True)
        if not left.stdout.split():
            break
        time.sleep(0.1)
    assert not left.stdout.split()
    lines = out.read_text().splitlines()
    assert 0 < len(lines) < 400 and all(line.endswith("}") for line in lines[:-1])


@pytest.mark.parametrize(
    ("name", "ros", "compression"),
    [
        ("bz2.bag", 1, "bz2"),
        ("lz4.bag", 1, "lz4"),
        ("chunks.mcap", 2, "storage"),
        ("messages", 2, "message"),
        ("file", 2, "file"),
    ],
)
def test_compressed_recordings_that_expand_too_far_are_refused_early(
    tmp_path, monkeypatch, name, ros, compression
):
    """A decompression bomb: megabytes of zeros that compress to almost nothing, refused
    once what came out passes the bound, never held whole."""
    import tracemalloc

    from pqsr.io import bag_compression
    from pqsr.io.bags import read_bag

    points, _, width, height = _organised()
    small, bomb = tmp_path / f"small{name}", tmp_path / name
    write_bag(small, [(points, None, width, height)], ros=ros, compression=compression)
    zeros = np.zeros((2_000_000, 3))  # 24 MB of points
    write_bag(bomb, [(zeros, None, len(zeros), 1)], ros=ros, compression=compression)
    files = list(bomb.rglob("*")) if bomb.is_dir() else [bomb]
    assert sum(f.stat().st_size for f in files) < 2**20
    monkeypatch.setattr(bag_compression, "MAX_CHUNK_BYTES", 4 * 2**20)
    read = list(read_bag(small))  # what is small reads as before
    assert len(read) == 1 and not isinstance(read[0], DataFileError)
    tracemalloc.start()
    try:
        got = list(read_bag(bomb))
        problem = str(got[-1]) if got and isinstance(got[-1], DataFileError) else ""
    except DataFileError as refused:  # a whole compressed file: refused when opened
        problem = str(refused)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert "expands beyond 4,194,304 bytes" in problem, problem
    assert str(bomb) in problem
    assert peak < 16 * 2**20  # not the 24 MB the bomb holds, nor its copies


def test_bounded_decompressors_by_hand():
    import bz2

    import lz4.frame

    from pqsr.io.bag_compression import (
        ExpansionError,
        _zstd,
        bounded_bz2,
        bounded_lz4,
        bounded_zstd,
    )

    zstd = _zstd()
    data = b"a" * 10 + b"b" * 5
    for compress, bounded, streams in (
        (bz2.compress, bounded_bz2, True),
        (zstd.compress, bounded_zstd, True),
        (lz4.frame.compress, bounded_lz4, False),
    ):
        packed = compress(data[:10]) + compress(data[10:]) if streams else compress(data)
        assert bounded(packed, 15) == data  # at the bound: all of it, every stream
        with pytest.raises(ExpansionError, match="expands beyond 14 bytes"):
            bounded(packed, 14)
    with pytest.raises(ValueError, match="ended before the end-of-stream"):
        bounded_bz2(bz2.compress(data)[:-4], 100)  # cut short
