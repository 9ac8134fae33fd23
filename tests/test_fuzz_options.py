"""Fuzzing the command line's options: any value of any option ends in a result (status 0)
or in the project's own refusal (status 2, one ``error:`` line), never an internal error.

Values are drawn from what a hostile or careless user types: extreme numbers (NaN,
infinities, 1e300, negative, zero), whole numbers where fractions go and back, empty and
junk strings; for ``calibrate``, whose input is a detector's outputs, the probabilities file.
A refusal must take the promised form, ``error: <option or file>: <problem>``.
``PQSR_OPTION_EXAMPLES`` sets the examples a command (50 in the quick suite; ``.ci/run``
runs 1,000 for each of the ten, 10,000 in all).
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import pytest
from conftest import synthetic_desks
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_evaluation import write_bundle
from typer.testing import CliRunner

from pqsr.cli import app
from pqsr.io.clouds import write_pcd
from pqsr.models.registry import make_model, save_model
from pqsr.perception.front_ends import BoxObserver

EXAMPLES = int(os.environ.get("PQSR_OPTION_EXAMPLES", 50))
OPTIONS = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
NUMBERS = st.sampled_from(
    ["nan", "inf", "-inf", "1e300", "-1e300", "0", "-0", "-1", "1", "2", "0.5", "1e-9", "5e-5",
     "7", "100000", "1.5", "", "x", "1,2", "0x10", "9" * 30]
)  # fmt: skip
runner = CliRunner()
NAMED = re.compile(r"error: (--[a-z][a-z-]*|\S*[/.]\S*): \S")
"""The promised form of a refusal: ``error: <option or file>: <problem>``."""


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    from cloudgen import desk_cloud

    folder = tmp_path_factory.mktemp("options")
    scenes = synthetic_desks(4, 1)
    bundle = write_bundle(folder / "b.json", scenes)
    model = make_model("paper").fit([BoxObserver()(s) for s in scenes])
    save_model(model, folder / "m.json")
    write_pcd(folder / "c.pcd", desk_cloud(0)[0])
    return folder, bundle, scenes[0].id


def _ends_well(arguments: list[str], out: Path) -> None:
    done = runner.invoke(app, arguments)
    text = done.output
    assert done.exit_code in (0, 2), (arguments, text[-600:])
    assert "internal error" not in text and "Traceback" not in text, (arguments, text[-600:])
    if done.exit_code == 2:
        assert "error" in text.lower(), (arguments, text)  # ours, or the parser's usage error
        ours = [line for line in text.splitlines() if line.startswith("error:")]
        assert all(NAMED.match(line) for line in ours), (arguments, ours)
    for written in out.parent.glob(out.name + "*"):
        shutil.rmtree(written) if written.is_dir() else written.unlink()


DETECTORS = st.one_of(
    st.builds(
        lambda a, p, extra: f"a={a},p={p}{extra}",
        NUMBERS,
        NUMBERS,
        st.sampled_from(["", ",errors=uniform", ",errors=confusion", ",errors=no.csv",
                         ",others=similar", ",spread=0", ",spread=1e300", ",x=1", ",a=1", ","]),
    ),
    st.sampled_from(["true:0.5", "true:2", "true:nan", "confusion", "nonsense", "", "a=,p="]),
)  # fmt: skip
"""Detector specs as a user writes them, well or badly."""
WORDS = st.sampled_from(
    ["", "x", "none", "auto", "0,0,1", "0,0,0", "nan,0,1", "1,2", "learned", "paper", "all",
     "Mug,Mouse", "Mug,Unicorn", "icm", "drop", "reference"]
)  # fmt: skip
"""Words where options take words: up vectors, class lists, models, joint methods."""
VALUES = {"--detector": DETECTORS, "--up": WORDS, "--classes": WORDS, "--joint": WORDS,
          "--others": WORDS}  # fmt: skip


def _pairs(names: list[str]) -> st.SearchStrategy[list[str]]:
    """Some of ``names``, each given a drawn value (a number, or what the option takes),
    flattened to arguments."""
    pair = st.sampled_from(names).flatmap(
        lambda name: st.tuples(st.just(name), VALUES.get(name, NUMBERS))
    )
    return st.lists(pair, max_size=4).map(
        lambda chosen: [word for name, value in chosen for word in (name, value)]
    )


COMMANDS = {
    # command: (its arguments before the options, {where} filled in; the output; its options)
    "detect": (
        ["detect", "{folder}/c.pcd", "--model", "{folder}/m.json", "--out", "{out}"],
        "r.jsonl",
        ["--every", "--start", "--end", "--workers", "--seed", "--min-table-area",
         "--colour-tolerance"],
    ),
    "where": (
        ["where", "{bundle}", "--scene-id", "{scene}", "--model", "{folder}/m.json",
         "--class", "Mug", "--json", "{out}"],
        "w.json",
        ["--resolution", "--class"],
    ),
    "evaluate": (
        ["evaluate", "{bundle}", "--model", "paper", "--json", "{out}"],
        "e.json",
        ["--workers", "--min-count", "--seed", "--unknown-quantile", "--noise"],
    ),
    "study": (
        ["study", "{bundle}", "--model", "paper", "--out", "{out}"],
        "study",
        ["--desks", "--noise", "--workers", "--seed"],
    ),
    "learn": (
        ["learn", "{bundle}", "--out", "{out}"],
        "kb.json",
        ["--top", "--min-count", "--smoothing", "--denominator"],
    ),
    "train": (
        ["train", "{bundle}", "--model", "paper", "--out", "{out}"],
        "t.json",
        ["--min-count", "--noise", "--seed", "--unknown-quantile", "--classes", "--others",
         "--joint"],
    ),
    "study-detectors": (
        ["study-detectors", "{bundle}", "--model", "paper", "--json", "{out}"],
        "sd.json",
        ["--detector", "--seed", "--workers", "--min-count", "--joint"],
    ),
    "segment": (
        ["segment", "{folder}/c.pcd", "--json", "{out}"],
        "s.json",
        ["--min-table-area", "--colour-tolerance", "--seed", "--up"],
    ),
    "relations": (
        ["relations", "{bundle}", "--scene-id", "{scene}"],
        "none.json",
        ["--max-rows"],
    ),
}  # fmt: skip


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_option_value_ends_in_a_result_or_a_refusal(inputs, command):
    folder, bundle, scene = inputs
    words, output, names = COMMANDS[command]
    out = folder / output
    fill = {"folder": folder, "bundle": bundle, "scene": scene, "out": out}
    arguments = [word.format(**fill) for word in words]

    @OPTIONS
    @given(_pairs(names))
    def run(options: list[str]) -> None:
        _ends_well([*arguments, *options], out)

    run()


CLASS_NAMES = st.sampled_from(["Mug", "Mouse", "Keyboard", "Monitor", "Cup", "", "Mug "])


@pytest.mark.parametrize("command", ["calibrate"])
def test_every_probability_file_ends_in_a_calibration_or_a_refusal(inputs, command):
    """``calibrate`` has no numeric option; what a user gives it is the detector's outputs, so
    those are drawn: numbers as typed (written raw, so ``nan`` and ``1,2`` are bad JSON),
    classes the model knows and does not, objects left out."""
    folder, bundle, scene = inputs
    out = folder / "calibrated.json"
    probs = folder / "p.json"
    objects = ["Keyboard", "Mouse", "Mug", "Phone", "NoSuchObject"]
    arguments = [command, str(bundle), "--model", f"{folder}/m.json", "--probs", str(probs)]

    @OPTIONS
    @given(st.lists(st.tuples(st.sampled_from(objects), CLASS_NAMES, NUMBERS), max_size=6))
    def run(rows: list[tuple[str, str, str]]) -> None:
        by_object: dict[str, list[str]] = {}
        for name, label, value in rows:
            by_object.setdefault(name, []).append(f'"{label}": {value}')
        body = ", ".join(f'"{name}": {{{", ".join(v)}}}' for name, v in by_object.items())
        probs.write_text(f'{{"{scene}": {{{body}}}}}')
        _ends_well([*arguments, "--out", str(out)], out)

    run()
