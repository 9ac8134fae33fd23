"""The README's Python example runs as written (on the real desks, when they are here)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from conftest import DATA, need

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_example_runs(tmp_path, monkeypatch):
    need(DATA / "kth3d_total" / "scenes.json")
    (block,) = re.findall(r"## Python\n\n```python\n(.*?)```", README.read_text(), re.S)
    monkeypatch.chdir(tmp_path)  # knowledge.json is written here
    namespace: dict = {}
    exec(compile(block.replace("../shared/data", str(DATA)), "README.md", "exec"), namespace)
    assert (tmp_path / "knowledge.json").is_file()
    np.testing.assert_allclose(namespace["P2"].sum(axis=1), 1.0)
    assert namespace["labels"].shape == (len(namespace["seen"][300].scene),)
    assert namespace["grid"].values.shape == (161, 161)
    assert 0.8 < namespace["report"]["accuracy_after"] <= 1.0
