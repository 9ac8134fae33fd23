"""Loading KTH annotations (JSON bundle, XML, folders) and the scene model's validation."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import pqsr
from pqsr import AnnotationWarning, DataFileError, Scene, SceneObject, Viewpoint, class_of
from pqsr.io.annotations import estimate_table

XML_TEMPLATE = """<?xml version="1.0" encoding="utf-8"?>
<scenario>
   <type>Table</type>
   <annotatedFrom>/somewhere/desk.pcd</annotatedFrom>
   {dimensions}
   <allObjects>
      <numberOfObjects>2</numberOfObjects>
      <object>
         <name>Mouse</name>
         <color>red</color>
         <pose><x>1.0</x><y>0.2</y><z>0</z><roll>0</roll><pitch>0</pitch><yaw>0.5</yaw></pose>
         <dimensions><length>0.1</length><width>0.06</width><height>0.04</height></dimensions>
         <indices>3 4 5</indices>
      </object>
      <object>
         <name>Monitor_1</name>
         <color>blue</color>
         <pose><x>0.4</x><y>0.5</y><z>0</z><roll>0</roll><pitch>0</pitch><yaw>0</yaw></pose>
         <dimensions><length>0.5</length><width>{monitor_width}</width><height>0.4</height></dimensions>
      </object>
   </allObjects>
</scenario>
"""
TABLE_DIMENSIONS = "<dimensions><length>1.5</length><width>0.8</width></dimensions>"


def write_xml(tmp_path: Path, name="desk.xml", dimensions=TABLE_DIMENSIONS, monitor_width="0.2"):
    path = tmp_path / name
    path.write_text(XML_TEMPLATE.format(dimensions=dimensions, monitor_width=monitor_width))
    return path


def test_xml_objects_table_and_centres(tmp_path):
    (scene,) = pqsr.load_scenes(write_xml(tmp_path))
    assert scene.id == "desk" and scene.source.endswith("desk.xml")
    assert scene.ids == ["Table", "Mouse", "Monitor_1"]
    assert scene.labels == ["Table", "Mouse", "Monitor"]
    table, mouse, monitor = scene.objects
    np.testing.assert_allclose(table.centre, [0.75, 0.4, 0.0])
    np.testing.assert_allclose(table.extents, [1.5, 0.8, 0.0])
    # README: centre = (x + cos(yaw) l/2 - sin(yaw) w/2, y + sin(yaw) l/2 + cos(yaw) w/2, z + h/2)
    c, s = math.cos(0.5), math.sin(0.5)
    np.testing.assert_allclose(
        mouse.centre, [1.0 + c * 0.05 - s * 0.03, 0.2 + s * 0.05 + c * 0.03, 0.02]
    )
    assert mouse.yaw == pytest.approx(0.5)
    assert mouse.indices.tolist() == [3, 4, 5] and monitor.indices is None
    # Default viewer: user's side, looking along +y, so its left is world -x.
    np.testing.assert_allclose(scene.viewpoint.rotation[1], [-1.0, 0.0, 0.0], atol=1e-12)


def test_xml_without_table_dimensions_estimates_the_table(tmp_path):
    (scene,) = pqsr.load_scenes(write_xml(tmp_path, dimensions=""))
    table = scene.objects[0]
    low = table.centre[:2] - table.extents[:2] / 2
    high = table.centre[:2] + table.extents[:2] / 2
    np.testing.assert_allclose(low, [0.0, 0.0], atol=1e-12)  # the frame's corner
    np.testing.assert_allclose(high, [1.0 + math.cos(0.5) * 0.1, 0.7])  # mouse's x, monitor's y


def test_estimate_table_holds_every_footprint():
    objects = [SceneObject.from_yaw("a", "A", [0.5, 0.5, 0.1], 0.7, [0.4, 0.2, 0.2])]
    table = estimate_table(objects)
    assert table.label == "Table" and table.extents[2] == 0
    assert estimate_table([]) is None


def test_corrupt_rows_are_dropped_with_a_warning_naming_scene_and_object(tmp_path):
    path = write_xml(tmp_path, monitor_width="4.6e35")
    with pytest.warns(AnnotationWarning, match="scene desk: dropped object 'Monitor_1'"):
        (scene,) = pqsr.load_scenes(path)
    assert scene.ids == ["Table", "Mouse"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("<scenario><allObjects>", "not well-formed XML"),
        ("<other/>", "expected a KTH <scenario>"),
        (
            "<scenario><allObjects><object><name>M</name></object></allObjects></scenario>",
            "object 'M' <pose>: missing element",
        ),
        (
            XML_TEMPLATE.format(dimensions=TABLE_DIMENSIONS, monitor_width="wide"),
            "'width' is not a number",
        ),
        (
            XML_TEMPLATE.format(dimensions=TABLE_DIMENSIONS, monitor_width="0.2").replace(
                "3 4 5", "3 four 5"
            ),
            "<indices> must be whole numbers",
        ),
        (
            XML_TEMPLATE.format(
                dimensions="<dimensions><length>0</length><width>1</width></dimensions>",
                monitor_width="0.2",
            ),
            "table <dimensions>",
        ),
    ],
)
def test_malformed_xml_names_the_file_and_problem(tmp_path, text, message):
    path = tmp_path / "bad.xml"
    path.write_text(text)
    with pytest.raises(DataFileError, match=message) as caught:
        pqsr.load_scenes(path)
    assert str(path) in str(caught.value)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("[{", "not valid JSON"),
        ('{"file": "x"}', "expected a JSON list"),
        ('[{"file": "x.xml"}]', "'objects' list"),
        ('[{"file": "x.xml", "objects": [{"name": "Mug", "x": 0}]}]', "missing 'y'"),
    ],
)
def test_malformed_json_names_the_file_and_problem(tmp_path, content, message):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(DataFileError, match=message):
        pqsr.load_scenes(path)


def test_missing_paths_and_unknown_formats(tmp_path):
    with pytest.raises(DataFileError, match="no such file"):
        pqsr.load_scenes(tmp_path / "absent.pcd")
    with pytest.raises(DataFileError, match="cannot read"):
        pqsr.load_scenes(tmp_path / "absent.xml")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(DataFileError, match="unknown annotation format"):
        pqsr.load_scenes(tmp_path / "notes.txt")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DataFileError, match=r"no \.json or \.xml"):
        pqsr.load_scenes(empty)


def test_folders_and_lists_mix_formats(tmp_path):
    write_xml(tmp_path, "b.xml")
    bundle = [
        {
            "file": "a_Table_1.xml",
            "objects": [
                {
                    "name": "Mug",
                    "x": 0.1,
                    "y": 0.2,
                    "z": 0,
                    "roll": 0,
                    "pitch": 0,
                    "yaw": 0,
                    "length": 0.1,
                    "width": 0.1,
                    "height": 0.1,
                }
            ],
        }
    ]
    (tmp_path / "a.json").write_text(json.dumps(bundle))
    scenes = pqsr.load_scenes(tmp_path)
    assert [s.id for s in scenes] == ["a_Table_1", "b"]
    assert len(pqsr.load_scenes([tmp_path / "b.xml", tmp_path / "a.json"])) == 2


def test_class_names_and_class_map():
    assert class_of("Monitor_1") == "Monitor"
    assert class_of("Monitor2") == "Monitor"
    assert class_of("mouse1") == "Mouse"
    assert class_of("Telephone") == "Phone" and class_of("Mobile_1") == "Phone"
    assert class_of("Mobile", {"Mobile": "Mobile"}) == "Mobile"
    assert class_of("Mug", {"Mug": "Cup"}) == "Cup"
    assert class_of("Pencil_case") == "Pencil_case"


def test_real_bundle(kth_json):
    with pytest.warns(AnnotationWarning) as caught:
        scenes = pqsr.load_scenes(kth_json)
    assert len(scenes) == 351
    assert len(caught) == 8  # the annotation tool's faulty rows, each named
    assert all("dropped object" in str(w.message) for w in caught)
    labels = {label for s in scenes for label in s.labels}
    assert {"Table", "Keyboard", "Monitor", "Mouse", "Mug", "Phone"} <= labels
    assert "Telephone" not in labels and "Monitor_1" not in labels
    assert all(s.objects[0].label == "Table" for s in scenes)


def test_real_xml_matches_its_bundle_entry(kth_xml, kth_json):
    (scene,) = pqsr.load_scenes(kth_xml)
    np.testing.assert_allclose(scene.objects[0].extents, [1.531951, 0.7550492, 0.0])
    assert len(scene.objects[1].indices) > 1000
    with pytest.warns(AnnotationWarning):
        bundle = {s.id: s for s in pqsr.load_scenes(kth_json)}
    twin = bundle[scene.id]
    assert sorted(scene.ids[1:]) == sorted(twin.ids[1:])
    by_id = {o.id: o for o in twin.objects}
    for obj in scene.objects[1:]:
        np.testing.assert_allclose(obj.centre, by_id[obj.id].centre, atol=1e-6)
        assert obj.label == by_id[obj.id].label


# -- the scene model ----------------------------------------------------------------------


def test_scene_object_validation_messages():
    with pytest.raises(
        ValueError, match=r"extents must be an array of shape \(3,\); got shape \(2,\)"
    ):
        SceneObject("a", "A", [0, 0, 0], np.eye(3), [1, 1])
    with pytest.raises(ValueError, match="w > 0, h > 0 and d >= 0"):
        SceneObject("a", "A", [0, 0, 0], np.eye(3), [0, 1, 1])
    with pytest.raises(ValueError, match="centre must be finite"):
        SceneObject("a", "A", [np.nan, 0, 0], np.eye(3), [1, 1, 1])
    with pytest.raises(ValueError, match="proper rotation"):
        SceneObject("a", "A", [0, 0, 0], np.diag([1, 1, -1]), [1, 1, 1])
    with pytest.raises(ValueError, match="id must be a non-empty string"):
        SceneObject("", "A", [0, 0, 0], np.eye(3), [1, 1, 1])
    with pytest.raises(ValueError, match="horizontal component"):
        Viewpoint([0, 0, 1], [0, 0, -1])


def test_scene_validation_and_frozen_arrays():
    a = SceneObject("a", "A", [0, 0, 0], np.eye(3), [1, 1, 1])
    with pytest.raises(ValueError, match=r"ids must be unique; repeated \['a'\]"):
        Scene("s", (a, a), pqsr.default_viewpoint())
    with pytest.raises(ValueError, match="read-only"):
        a.centre[0] = 5.0
    with pytest.raises(AttributeError):
        a.label = "B"  # type: ignore[misc]
    scene = Scene("s", [a], pqsr.default_viewpoint())
    assert isinstance(scene.objects, tuple) and scene.centres.shape == (1, 3)
    assert a == SceneObject("a", "A", [0, 0, 0], np.eye(3), [1, 1, 1])
    assert a != a.with_label("B")


def test_atomic_writes_keep_modes_follow_links_and_leave_devices_alone(tmp_path):
    import os
    import stat
    import threading

    from pqsr.io.atomic import write_text_atomic

    kept = tmp_path / "kept.json"
    kept.write_text("old")
    kept.chmod(0o600)
    write_text_atomic(kept, "new")
    assert kept.read_text() == "new" and stat.S_IMODE(kept.stat().st_mode) == 0o600
    target = tmp_path / "target.json"
    target.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    write_text_atomic(link, "through the link")
    assert link.is_symlink() and target.read_text() == "through the link"
    write_text_atomic("/dev/null", "nothing")  # written in place, never replaced
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(DataFileError, match="a FIFO with no reader"):
        write_text_atomic(fifo, "lost")
    received = []
    reader = threading.Thread(target=lambda: received.append(fifo.read_text()))
    reader.start()
    import time

    for _ in range(100):  # wait until the reader has opened its end
        try:
            write_text_atomic(fifo, "streamed")
            break
        except DataFileError:
            time.sleep(0.01)
    reader.join(5)
    assert received == ["streamed"] and stat.S_ISFIFO(os.stat(fifo).st_mode)
    with pytest.raises(DataFileError, match="is a folder"):
        write_text_atomic(tmp_path, "x")


def test_a_generated_folder_loads_with_its_viewpoints_and_skips_pqsr_files(tmp_path):
    from pqsr.io.annotations import kth_xml

    scene = pqsr.load_scenes(write_xml(tmp_path))[0]
    folder = tmp_path / "scenes"
    folder.mkdir()
    (folder / "Desk_1.xml").write_text(kth_xml(scene.replace(), "Desk_1.pcd"))
    (folder / "Desk_1.viewpoint.json").write_text(
        json.dumps(
            {"position": [0.2, -1.0, 1.5], "direction": [0.1, 1.0, -0.5], "R_world_camera": []}
        )
    )
    (folder / "manifest.json").write_text(json.dumps({"format": "pqsr-demo-scenes", "files": []}))
    (folder / "model.json").write_text('{"format":"pqsr-model","format_version":1}')  # compact
    (loaded,) = pqsr.load_scenes(folder)
    assert loaded.id == "Desk_1" and loaded.viewpoint.position.tolist() == [0.2, -1.0, 1.5]
    with pytest.raises(DataFileError, match=r"is a viewpoint file, not scenes"):
        pqsr.load_scenes(folder / "Desk_1.viewpoint.json")
    (folder / "Desk_1.viewpoint.json").write_text("[]")
    with pytest.raises(DataFileError, match=r"Desk_1\.viewpoint\.json: expected"):
        pqsr.load_scenes(folder)


def test_reading_is_bounded_without_allocating_the_bound(tmp_path, monkeypatch):
    import tracemalloc

    from pqsr.io import files
    from pqsr.io.files import read_bytes

    sparse = tmp_path / "sparse.json"
    with open(sparse, "wb") as stream:
        stream.truncate(2**30)  # 1 GiB that takes no disk
    tracemalloc.start()
    with pytest.raises(DataFileError, match="larger than 1,048,576 bytes"):
        read_bytes(sparse, limit=2**20)  # refused by its size: nothing read
    monkeypatch.setattr(files, "READ_STEP", 2**16)
    with pytest.raises(DataFileError, match="larger than 1,048,576 bytes"):
        read_bytes("/dev/zero", limit=2**20)  # no size to check: read a step at a time
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 4 * 2**20
    small = tmp_path / "small.json"
    small.write_bytes(b"{}")
    assert read_bytes(small, limit=2**62) == b"{}"  # a bound far beyond memory is no allocation


def test_probabilities_name_each_object_and_class_once_and_long_lists_are_cut(tmp_path):
    from pqsr.errors import PqsrWarning
    from pqsr.io.probabilities import read_probabilities

    scene = pqsr.load_scenes(write_xml(tmp_path))[0]
    classes = ["Table", *sorted({o.label for o in scene.objects[1:]})]
    path = tmp_path / "p.json"
    first = scene.ids[1]
    rows = ", ".join(f'"{i}": {{"{classes[1]}": 1}}' for i in scene.ids[1:])
    path.write_text(f'{{{rows}, "{first}": {{"{classes[1]}": 0.5}}}}')  # an object twice
    with pytest.raises(DataFileError, match=f"'{first}' is named twice in one object"):
        read_probabilities(path, scene, classes)
    twice = {i: {classes[1]: 1} for i in scene.ids[1:]}
    path.write_text(json.dumps(twice)[:-2] + f', "{classes[1]}": 0.2}}}}')  # a class twice
    with pytest.raises(DataFileError, match="named twice"):
        read_probabilities(path, scene, classes)
    many = {i: {classes[1]: 1.0, **{f"Class{n}": 0.1 for n in range(10**4)}} for i in scene.ids}
    path.write_text(json.dumps(many))
    with pytest.warns(PqsrWarning) as caught:
        read_probabilities(path, scene, classes)
    (message,) = [str(w.message) for w in caught]
    assert "and 9995 more (10000 in all)" in message and len(message) < 500
    path.write_text(json.dumps({**many, **{f"ghost{n}": {classes[1]: 1} for n in range(10**4)}}))
    with pytest.raises(DataFileError, match=r"more \(10000 in all\) are not in scene") as error:
        read_probabilities(path, scene, classes)
    assert len(str(error.value)) < 500
