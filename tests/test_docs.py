"""Every bash and Python block of the README and of docs/ runs as written.

The blocks of one page run in order in one folder, so a later block may use what an earlier
one wrote. ``data/`` is the real data, laid out as ``pqsr data`` lists: a block that reads
it skips without it, and one that also trains on it is ``slow``; ``pqsr data get`` lines are
left out (they would download: ``tests/test_data.py`` runs them against a local mirror).
The README's first block (install, demo, tests) is what CI itself runs; the demo's desks are
made for the quick start by ``pqsr generate``, as ``pqsr demo`` makes them.
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import DATA, need

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"^```(bash|python)\n(.*?)^```", re.S | re.M)
REAL_DATA = re.compile(r"(?<![\w./-])data/(kth3d_total|kth_annotation_tool|mosd)")
"""A path into the real data, laid out in ``data/`` as ``pqsr data`` lists; the blocks run in
a folder where ``data`` is a link to the tests' data folder, so they run as written."""


def _blocks() -> list[tuple[Path, int, str, str]]:
    found = []
    for page in PAGES:
        for number, match in enumerate(BLOCK.finditer(page.read_text())):
            if page.name == "README.md" and number == 0:
                continue  # install, demo, tests: what CI runs
            found.append((page, number, match.group(1), match.group(2)))
    return found


BLOCKS = _blocks()


def _marks(code: str) -> list[pytest.MarkDecorator]:
    trains = "pqsr train" in code or ".fit(" in code
    return [pytest.mark.slow] if REAL_DATA.search(code) and trains else []


@pytest.fixture(scope="module")
def folders(tmp_path_factory: pytest.TempPathFactory) -> dict[Path, Path]:
    """One working folder per page, shared by its blocks in order."""
    made: dict[Path, Path] = {}
    for page in PAGES:
        made[page] = tmp_path_factory.mktemp(page.stem)
    return made


def _run_bash(code: str, cwd: Path) -> None:
    for line in code.splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        words = shlex.split(line, comments=True)
        if words[:3] == ["pqsr", "data", "get"]:
            continue  # a download: tested against a local mirror (tests/test_data.py)
        if words[0] == "pqsr":
            words = [sys.executable, "-m", "pqsr", *words[1:]]
        completed = subprocess.run(words, cwd=cwd, capture_output=True, text=True, check=False)
        assert completed.returncode == 0, f"{line}\n{completed.stdout}\n{completed.stderr}"


def test_every_page_holds_its_blocks():
    assert {p.name for p, *_ in BLOCKS} >= {"README.md", "models.md", "search.md"}
    assert len(PAGES) >= 9


@pytest.mark.parametrize(
    ("page", "number", "language", "code"),
    [pytest.param(*b, id=f"{b[0].name}-{b[1]}", marks=_marks(b[3])) for b in BLOCKS],
)
def test_block_runs(page, number, language, code, folders, monkeypatch):
    cwd = folders[page]
    if REAL_DATA.search(code):
        for data_set in {m.group(1) for m in REAL_DATA.finditer(code)}:
            need(DATA / data_set)
        if not (cwd / "data").exists():
            (cwd / "data").symlink_to(DATA.resolve(), target_is_directory=True)
    if page.name == "README.md" and "demo/scenes" in code and not (cwd / "demo").exists():
        from pqsr.sim.desks import generate_dataset

        generate_dataset(6, 0, cwd / "demo" / "scenes")  # what `pqsr demo` reuses
    if language == "bash":
        _run_bash(code, cwd)
        if (cwd / "real.json").is_file() and "real.json" in code:  # the real desk cloud
            import json

            # Context makes no new hypotheses: no segment leaves it as a class its
            # perception gave under 1 % (issue 25).
            segments = json.loads((cwd / "real.json").read_text())["segments"]
            for segment in segments:
                after = max(segment["reranked"], key=segment["reranked"].get)
                assert segment["perception"][after] >= 0.01, segment["id"]
            # docs/models.md and docs/results.md: 5 of 17 segments are Unknown.
            assert (len(segments), sum(s["unknown"] for s in segments)) == (17, 5)
        if (cwd / "eval.json").is_file() and "eval.json" in code:  # the README's figures
            import json

            run = json.loads((cwd / "eval.json").read_text())
            assert (run["n_objects"], round(run["accuracy_before"], 3)) == (1872, 0.896)
            assert round(run["accuracy_after"], 3) == 0.908
        return
    monkeypatch.chdir(cwd)
    namespace: dict = {}
    exec(compile(code, str(page), "exec"), namespace)
    if page.name == "README.md":  # the Python example's promises
        assert (cwd / "knowledge.json").is_file()
        np.testing.assert_allclose(namespace["P2"].sum(axis=1), 1.0)
        assert namespace["labels"].shape == (len(namespace["seen"][300].scene),)
        assert namespace["grid"].values.shape == (161, 161)
        assert 0.8 < namespace["report"]["accuracy_after"] <= 1.0
