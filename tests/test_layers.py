"""The package's layers: no module imports one above it (README, "Module map")."""

from __future__ import annotations

import ast
from pathlib import Path

import pqsr

PACKAGE = Path(pqsr.__file__).parent

LAYERS: tuple[tuple[str, ...], ...] = (
    ("_version", "errors", "parallel", "joint"),
    ("geometry", "io.files", "io.atomic"),
    ("scene", "trees"),
    ("classes",),
    ("io.annotations", "io.clouds", "io.probabilities", "relations", "features"),
    ("surfaces", "placement"),
    ("fields", "segmentation", "io.bags"),
    ("search",),
    ("knowledge", "perception", "context"),
    ("pipeline",),
    ("observers", "plots"),
    ("model_base",),
    ("paper_model", "learned_model", "metric_model"),
    ("detectors",),
    ("models",),
    ("recognizer", "training", "segment_score"),
    ("batch", "evaluation"),
    ("figures", "simulate", "search_study", "model_study"),
    ("report",),
    ("demo",),
    ("console",),
    ("cli",),
    ("__main__",),
)
"""Bottom to top; a module may import modules of lower layers only."""


def _module(path: Path) -> str:
    parts = path.relative_to(PACKAGE).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """The pqsr modules a file imports, at run time (not under TYPE_CHECKING)."""
    tree = ast.parse(path.read_text())
    checking = {
        id(node)
        for block in ast.walk(tree)
        if isinstance(block, ast.If) and "TYPE_CHECKING" in ast.unparse(block.test)
        for node in ast.walk(block)
    }
    here = _module(path).split(".")
    package = here[:-1] if path.name != "__init__.py" else here
    found = set()
    for node in ast.walk(tree):
        if id(node) in checking or not isinstance(node, ast.ImportFrom) or not node.level:
            continue
        base = package[: len(package) - (node.level - 1)] if node.level > 1 else package
        target = ".".join([*base, *(node.module.split(".") if node.module else [])])
        names = [target] if node.module else [f"{target}.{a.name}".strip(".") for a in node.names]
        found.update(n.strip(".") for n in names)
    return found


def test_every_module_has_a_layer():
    modules = {_module(p) for p in PACKAGE.rglob("*.py")} - {"", "io"}
    layered = {m for layer in LAYERS for m in layer}
    assert modules == layered


def test_no_module_imports_upward():
    rank = {m: i for i, layer in enumerate(LAYERS) for m in layer}
    upward = []
    for path in PACKAGE.rglob("*.py"):
        module = _module(path)
        if module in ("", "io"):
            continue
        for imported in _imports(path):
            if imported in rank and rank[imported] >= rank[module]:
                upward.append(f"{module} imports {imported}")
    assert upward == []
