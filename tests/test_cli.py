"""The command line: the README's commands, outputs, and one-line errors with exit status 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from test_io import write_xml
from typer.testing import CliRunner

import pqsr
from pqsr import KnowledgeFileError, SpatialKnowledge, load_scenes, relation_values
from pqsr.cli import app

runner = CliRunner()


def run(*args: str):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture
def desk(tmp_path):
    return write_xml(tmp_path)


@pytest.fixture
def knowledge(tmp_path, desk):
    out = tmp_path / "k.json"
    result = run("learn", desk, "--out", out, "--min-count", "1")
    assert result.exit_code == 0, result.output
    return out


def test_learn_writes_knowledge_and_prints_a_summary(knowledge, tmp_path):
    model = SpatialKnowledge.load(knowledge)
    assert model.classes_ == ("Monitor", "Mouse", "Table")
    result = run(
        "learn", tmp_path / "desk.xml", "--out", knowledge, "--min-count", "1", "--with-table"
    )
    assert "What the data says" in result.output and "behind" in result.output
    assert "learned from 1 scenes" in result.output


def test_learn_options(tmp_path, desk):
    out = tmp_path / "paper.json"
    result = run(
        "learn",
        desk,
        "--out",
        out,
        "--paper",
        "--denominator",
        "pairs",
        "--classes",
        "Mouse,Monitor",
    )
    assert result.exit_code == 0, result.output
    model = SpatialKnowledge.load(out)
    assert model.classes_ == ("Mouse", "Monitor") and model.denominator == "pairs"
    assert model.relation_params_.projective_scale == "reference"
    refused = run("learn", desk, "--out", tmp_path / "other.json", "--top", "-1")
    assert refused.exit_code == 2 and "error: --top: must be 0 or more; got -1" in refused.output
    assert not (tmp_path / "other.json").exists()


def test_relations_prints_the_values_of_each_pair(desk):
    result = run("relations", desk)
    assert result.exit_code == 0, result.output
    (scene,) = load_scenes(desk)
    rv = relation_values(scene)
    header = next(line for line in result.output.splitlines() if "┃ target" in line)
    columns = [c.strip() for c in header.strip("┃│ ").split("┃")]
    assert columns == ["target", "reference", *rv.names]
    t, s = scene.ids.index("Mouse"), scene.ids.index("Monitor_1")
    lines = result.output.splitlines()
    row = next(x for x in lines if x.strip("│ ").startswith("Mouse ") and "Monitor_1" in x)
    cells = [c.strip() for c in row.strip("│ ").split("│")][2:]
    expected = [f"{v:.2f}" if v > 0 else "·" for v in rv.values[:, t, s]]
    assert cells == expected


def test_rerank_round_trip(tmp_path, desk, knowledge):
    probs = tmp_path / "p.json"
    probs.write_text(
        json.dumps(
            {
                "Table": {"Table": 1.0},
                "Mouse": {"Mouse": 0.5, "Monitor": 0.5},
                "Monitor_1": {"Monitor": 0.6, "Mouse": 0.4},
            }
        )
    )
    out = tmp_path / "o.json"
    result = run(
        "rerank", "--knowledge", knowledge, "--scene", desk, "--probs", probs, "--out", out
    )
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    mouse = data["objects"]["Mouse"]
    assert set(mouse) == {"perception", "field_intensity", "reranked", "label_before", "label"}
    assert sum(mouse["reranked"].values()) == pytest.approx(1.0)
    assert mouse["perception"]["Table"] == 0.0
    assert data["classes"] == ["Monitor", "Mouse", "Table"]


@pytest.mark.parametrize(
    ("probs", "message"),
    [
        (
            {"Table": {"Table": 1}, "Mouse": {"Teapot": 1}, "Monitor_1": {"Monitor": 1}},
            "object 'Mouse': no probability for any known class",
        ),
        ({"Table": {"Table": 1}, "Mouse": {"Mouse": 1}}, r"no probabilities for object\(s\)"),
        (
            {"Table": {"Table": 1}, "Mouse": {"Mouse": -1}, "Monitor_1": {"Monitor": 1}},
            "must be a number >= 0",
        ),
    ],
)
def test_rerank_bad_probabilities_leave_the_output_alone(tmp_path, desk, knowledge, probs, message):
    path = tmp_path / "p.json"
    path.write_text(json.dumps(probs))
    out = tmp_path / "o.json"
    out.write_text("precious")
    result = run("rerank", "--knowledge", knowledge, "--scene", desk, "--probs", path, "--out", out)
    assert result.exit_code == 2
    assert message.replace("\\", "").split("(")[0] in result.stderr
    assert str(path) in result.stderr
    assert out.read_text() == "precious"


def test_rerank_leaves_out_unknown_classes_with_a_warning_and_the_table_may_be_omitted(
    tmp_path, desk, knowledge
):
    probs = tmp_path / "p.json"
    probs.write_text(
        json.dumps({"Mouse": {"Mouse": 0.5, "Teapot": 0.5}, "Monitor_1": {"Monitor": 1}})
    )
    out = tmp_path / "o.json"
    result = run(
        "rerank", "--knowledge", knowledge, "--scene", desk, "--probs", probs, "--out", out
    )
    assert result.exit_code == 0, result.output
    assert "warning:" in result.stderr and "Teapot" in result.stderr
    assert "np.str_" not in result.stderr
    data = json.loads(out.read_text())
    assert data["objects"]["Table"]["perception"]["Table"] == 1.0  # the omitted table row
    assert data["objects"]["Mouse"]["perception"]["Mouse"] == 1.0  # Teapot's mass left out


def test_knowledge_of_another_version_is_refused(tmp_path, desk, knowledge):
    data = json.loads(knowledge.read_text())
    data["format_version"] = 99
    knowledge.write_text(json.dumps(data))
    result = run(
        "rerank",
        "--knowledge",
        knowledge,
        "--scene",
        desk,
        "--probs",
        knowledge,
        "--out",
        tmp_path / "o.json",
    )
    assert result.exit_code == 2
    assert "format version 99 is not supported" in result.stderr
    assert not (tmp_path / "o.json").exists()


def test_bundle_needs_a_scene_id(tmp_path):
    bundle = tmp_path / "b.json"
    row = {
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
    bundle.write_text(
        json.dumps([{"file": "a.xml", "objects": [row]}, {"file": "b.xml", "objects": [row]}])
    )
    result = run("relations", bundle)
    assert result.exit_code == 2 and "choose one with --scene-id" in result.stderr
    assert run("relations", bundle, "--scene-id", "b").exit_code == 0
    assert "no scene 'c'" in run("relations", bundle, "--scene-id", "c").stderr


def test_console_script_errors_are_one_line_without_traceback(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<scenario>")
    completed = subprocess.run(
        [sys.executable, "-m", "pqsr", "relations", str(bad)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert completed.returncode == 2
    assert "Traceback" not in completed.stderr
    assert completed.stderr.strip().startswith(f"error: {bad}: not well-formed XML")


def test_readme_learn_command_on_real_data(kth_json, tmp_path):
    out = tmp_path / "knowledge.json"
    result = run("learn", kth_json, "--out", out)
    assert result.exit_code == 0, result.output
    assert "left out 8 annotation row(s)" in result.stderr  # counted, not hidden
    assert result.stderr.count("warning") == 1  # one line, not eight
    verbose = runner.invoke(app, ["--verbose", "learn", str(kth_json), "--out", str(out)])
    assert verbose.stderr.count("dropped object") == 8  # --verbose names every row
    model = SpatialKnowledge.load(out)
    assert model.value("behind", "Monitor", "Keyboard") > 10 * model.value(
        "inFrontOf", "Monitor", "Keyboard"
    )
    assert model.value("rightOf", "Mouse", "Keyboard") > 5 * model.value(
        "leftOf", "Mouse", "Keyboard"
    )


def test_readme_relations_command_on_real_xml(kth_xml):
    result = run("relations", kth_xml)
    assert result.exit_code == 0
    assert "Akshaya_Table_131023_Aft_seg" in result.output and "Keyboard" in result.output


def test_cli_defaults_are_the_librarys():
    """The CLI and the library read their shared defaults from one dependency-free module."""
    from pqsr import defaults
    from pqsr.cli import models
    from pqsr.core import scene
    from pqsr.models import registry
    from pqsr.perception import features

    assert scene.DEFAULT_GROUP is defaults.DEFAULT_GROUP == models.DEFAULT_GROUP
    assert features.DEFAULT_NOISE is defaults.DEFAULT_NOISE
    assert registry.DEFAULT_MODEL is defaults.DEFAULT_MODEL


def test_version_and_help_by_task():
    result = run("--version")
    assert result.exit_code == 0 and result.output.strip() == f"pqsr {pqsr.__version__}"
    shown = run("--help").output
    panels = ["Recognise objects", "Experiments", "The paper's workflow"]
    assert all(p in shown for p in panels)
    assert [shown.index(p) for p in panels] == sorted(shown.index(p) for p in panels)
    assert shown.index("train ") < shown.index("detect ") < shown.index("segment ")


def test_help_imports_no_numerical_library():
    code = "import sys, pqsr.cli; print(sorted({'numpy', 'sklearn', 'scipy'} & set(sys.modules)))"
    completed = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert completed.stdout.strip() == "[]"


def test_outputs_are_checked_before_any_work_and_never_replace_an_input(tmp_path, desk):
    before = desk.read_bytes()
    result = run("learn", desk, "--out", desk)
    assert result.exit_code == 2 and "is also an input" in result.stderr
    assert desk.read_bytes() == before
    link = tmp_path / "alias.xml"
    link.symlink_to(desk)
    assert "is also an input" in run("learn", desk, "--out", link).stderr  # the same inode
    result = run("learn", desk, "--out", tmp_path / "missing" / "k.json")
    assert result.exit_code == 2 and "folder" in result.stderr and "does not exist" in result.stderr


def test_console_script_exit_codes_and_internal_errors(tmp_path, desk):
    bad = subprocess.run(
        [sys.executable, "-m", "pqsr", "nope"], capture_output=True, text=True, check=False
    )
    assert bad.returncode == 2 and "No such command" in bad.stderr and "Traceback" not in bad.stderr
    code = (
        "import sys, pqsr.cli.application as c, pqsr.relations.knowledge as k\n"
        "def boom(*a, **kw): raise RuntimeError('a bug')\n"
        "k.SpatialKnowledge.fit = boom\n"
        f"sys.argv = ['pqsr', 'learn', {str(desk)!r}, '--out', 'y.json']\n"
        "c.main()\n"
    )
    crashed = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=False, cwd=tmp_path
    )
    assert crashed.returncode == 70 and "internal error: RuntimeError: a bug" in crashed.stderr
    assert "Traceback" not in crashed.stderr
    debug = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=False,
        cwd=tmp_path,
        env={**__import__("os").environ, "PQSR_DEBUG": "1"},
    )
    assert "Traceback" in debug.stderr


@pytest.mark.parametrize(
    ("name", "content", "command", "message"),
    [
        (
            "deep.json",
            "[" * 100000 + "]" * 100000,
            ["learn", "{f}", "--out", "{o}"],
            "nested too deep",
        ),
        (
            "enc.xml",
            '<?xml version="1.0" encoding="x-nonsense"?><scenario/>',
            ["relations", "{f}"],
            "cannot decode the XML",
        ),
        (
            "big.xml",
            "<scenario><allObjects><object><name>Mug</name><pose><x>0</x><y>0</y><z>0"
            "</z><roll>0</roll><pitch>0</pitch><yaw>0</yaw></pose><dimensions><length>0.1"
            "</length><width>0.1</width><height>0.1</height></dimensions><indices>1 "
            "99999999999999999999999</indices></object></allObjects></scenario>",
            ["relations", "{f}"],
            "below 2^63",
        ),
        ("afile", "", ["generate", "--scenes", "1", "--out", "{f}"], "is a file, not a folder"),
        (
            "bool.json",
            '[{"file": "a.xml", "objects": [{"name": "Mug", "x": true, "y": 0, "z": 0,'
            ' "roll": 0, "pitch": 0, "yaw": 0, "length": 0.1, "width": 0.1, "height": 0.1}]}]',
            ["relations", "{f}"],
            "'x' is not a number (True)",
        ),
        (
            "underscore.xml",
            "<scenario><allObjects><object><name>Mug</name><pose><x>1_000</x>"
            "<y>0</y><z>0</z><roll>0</roll><pitch>0</pitch><yaw>0</yaw></pose><dimensions><length>"
            "0.1</length><width>0.1</width><height>0.1</height></dimensions></object></allObjects>"
            "</scenario>",
            ["relations", "{f}"],
            "'x' is not a number ('1_000')",
        ),
        (
            "two.json",
            json.dumps(
                [
                    {
                        "file": f"D{i}_Table_{j}.xml",
                        "objects": [
                            {
                                "name": n,
                                "x": x,
                                "y": 0.3,
                                "z": 0,
                                "roll": 0,
                                "pitch": 0,
                                "yaw": 0,
                                "length": 0.1,
                                "width": 0.1,
                                "height": 0.1,
                            }
                            for n, x in (("Mug", 0.2), ("Mouse", 0.6))
                        ],
                    }
                    for i in range(3)
                    for j in range(2)
                ]
            ),
            ["evaluate", "{f}", "--classes", "Mug,Unicorn", "--model", "paper"],
            "no object of class Unicorn in these scenes (classes: Mouse, Mug, Table)",
        ),
    ],
    ids=[
        "deep-json",
        "unknown-encoding",
        "huge-index",
        "out-is-a-file",
        "boolean-number",
        "underscore-number",
        "unseen-class",
    ],
)
def test_hostile_files_get_one_line_and_status_2(tmp_path, name, content, command, message):
    path = tmp_path / name
    path.write_text(content)
    args = [a.format(f=path, o=tmp_path / "out.json") for a in command]
    completed = subprocess.run(
        [sys.executable, "-m", "pqsr", *args], capture_output=True, text=True, check=False
    )
    assert completed.returncode == 2, completed.stderr
    assert message in completed.stderr and "Traceback" not in completed.stderr
    assert completed.stderr.count("\n") == 1


def test_numbers_too_large_and_booleans_as_versions_are_refused(tmp_path, knowledge):
    data = json.loads(knowledge.read_text())
    for edit, message in (
        ({"format_version": True}, "format version True"),
        ({"n_scenes": 10**400}, "'n_scenes' must be"),
    ):
        changed = tmp_path / "changed.json"
        changed.write_text(json.dumps({**data, **edit}))
        with pytest.raises(KnowledgeFileError, match=message):
            SpatialKnowledge.load(changed)


def test_command_modules_carry_annotations_as_objects() -> None:
    """Postponed (string) annotations would be compiled anew for every option at each start."""
    import __future__

    import importlib

    commands = ("application", "clouds", "detect", "experiments", "models", "paper")
    for name in (*commands, "simulation", "studies"):
        module = importlib.import_module(f"pqsr.cli.{name}")
        assert getattr(module, "annotations", None) is not __future__.annotations, name


LIMITED = """
import resource, sys
limit = int(sys.argv[1]) << 20
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
sys.argv = ["pqsr", *sys.argv[2:]]
from pqsr.cli import main
main()
"""


def test_commands_work_under_a_two_gib_address_space_limit(tmp_path):
    """Clusters and containers cap the address space: no bound on what may be read (4 GiB
    by default) may be an allocation of that size."""
    from cloudgen import desk_cloud
    from conftest import synthetic_desks
    from test_evaluation import write_bundle

    from pqsr.io.clouds import write_pcd

    bundle = write_bundle(tmp_path / "b.json", synthetic_desks(3, 1))
    write_pcd(tmp_path / "c.pcd", desk_cloud()[0])
    commands = [
        ["relations", str(bundle), "--scene-id", "Desk0_Table_0"],
        ["learn", str(bundle), "--out", str(tmp_path / "kb.json")],
        ["train", str(bundle), "--model", "paper", "--out", str(tmp_path / "m.json")],
        ["segment", str(tmp_path / "c.pcd"), "--json", str(tmp_path / "s.json")],
        [
            "detect",
            str(tmp_path / "c.pcd"),
            "--model",
            str(tmp_path / "m.json"),
            "--json",
            str(tmp_path / "d.json"),
        ],
        ["evaluate", str(bundle), "--model", "learned,paper", "--json", str(tmp_path / "e.json")],
        ["study", str(bundle), "--model", "paper", "--out", str(tmp_path / "study")],
        [
            "where",
            str(bundle),
            "--scene-id",
            "Desk0_Table_0",
            "--model",
            str(tmp_path / "m.json"),
            "--class",
            "Mug",
            "--json",
            str(tmp_path / "w.json"),
        ],
    ]
    for command in commands:
        done = subprocess.run(
            [sys.executable, "-c", LIMITED, "2048", *command], capture_output=True, text=True
        )
        assert done.returncode == 0, (command, done.stderr[-2000:])


@pytest.mark.slow
def test_the_demo_runs_under_a_two_gib_address_space_limit(tmp_path):
    """The first command a newcomer runs, on a machine that caps the address space."""
    done = subprocess.run(
        [sys.executable, "-c", LIMITED, "2048", "demo", "--out", str(tmp_path / "demo")],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert (tmp_path / "demo" / "report.html").is_file()
