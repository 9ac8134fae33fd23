"""The package's layers: no subpackage imports one above it (docs/architecture.md)."""

from __future__ import annotations

import ast
from pathlib import Path

import pqsr

PACKAGE = Path(pqsr.__file__).parent

LAYERS: tuple[tuple[str, ...], ...] = (
    ("_version", "errors", "defaults"),
    ("core",),
    ("io",),
    ("segmentation", "relations", "search"),
    ("perception",),
    ("context",),
    ("models",),
    ("pipeline", "evaluation"),
    ("report",),
    ("sim",),
    ("cli",),
    ("__main__",),
)
"""Bottom to top: the flow cloud -> segments -> features -> distributions -> context -> labels.

A module may import modules of its own package and of lower layers only; packages of one layer
do not import each other.
"""

TOP_LEVEL_LIMIT = 8
"""At most this many modules stand at the package's top, the rest in subpackages."""


def _module(path: Path) -> str:
    parts = path.relative_to(PACKAGE).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _unit(module: str) -> str:
    """The layered unit of a module: its subpackage, or the module itself at the top."""
    return module.split(".")[0]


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
        if id(node) in checking:
            continue
        if isinstance(node, ast.Import):
            found.update(
                a.name.removeprefix("pqsr.") for a in node.names if a.name.startswith("pqsr.")
            )
        if not isinstance(node, ast.ImportFrom):
            continue
        if not node.level:
            if node.module and node.module.startswith("pqsr."):
                found.add(node.module.removeprefix("pqsr."))
            continue
        base = package[: len(package) - (node.level - 1)] if node.level > 1 else package
        target = ".".join([*base, *(node.module.split(".") if node.module else [])])
        names = [target] if node.module else [f"{target}.{a.name}".strip(".") for a in node.names]
        found.update(n.strip(".") for n in names)
    return found


def _modules() -> list[tuple[Path, str]]:
    return [(p, _module(p)) for p in PACKAGE.rglob("*.py") if _module(p)]


def test_every_package_has_a_layer():
    units = {_unit(m) for _, m in _modules()}
    layered = {u for layer in LAYERS for u in layer}
    assert units == layered


def test_no_module_imports_upward():
    rank = {u: i for i, layer in enumerate(LAYERS) for u in layer}
    upward = []
    for path, module in _modules():
        for imported in _imports(path):
            if not imported or _unit(imported) == _unit(module):
                continue
            if rank[_unit(imported)] >= rank[_unit(module)]:
                upward.append(f"{module} imports {imported}")
    assert upward == []


def test_the_top_of_the_package_holds_few_modules():
    top = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert len(top) <= TOP_LEVEL_LIMIT, top


EXPORTED_BEFORE = """DEFAULT_CLASS_MAP MODELS PAPER_CLASSES RELATIONS RELATION_NAMES TABLE_CLASS
AnnotationWarning BoxObserver CloudObserver ContextClassifier DataFileError FeatureClassifier
KnowledgeFileError LearnedModel NotFittedError Observation PaperModel PointCloud PqsrError
Recognizer Relation RelationParams RelationValues Scene SceneObject SpatialKnowledge Viewpoint
__version__ class_of default_viewpoint desk_folds explicit_fold load_model load_scenes
make_model paper_folds read_cloud relation_values run_evaluation save_model scene_group
segment_file train_model""".split()
"""Every name ``pqsr`` exported before its modules moved into subpackages."""


def test_every_name_exported_before_the_move_is_still_importable():
    missing = [name for name in EXPORTED_BEFORE if not hasattr(pqsr, name)]
    assert missing == [] and set(EXPORTED_BEFORE) <= set(pqsr.__all__)
