"""Shared fixtures: the real data in ../shared/data and random scenes for property tests."""

from __future__ import annotations

import os
import sys

# pytest runs two tests at a time (-n auto on two cores): one thread each, as the project's
# own workers run, or the two oversubscribe the cores. OpenMP (scikit-learn's boosted trees)
# reads this when it is loaded, which is after this file, so threadpool_limits below cannot
# reach it; a spinning OpenMP team beside another test is many times slower than one thread.
# Set before numpy is imported, it holds for every library and for the commands the tests
# start.
os.environ.setdefault("OMP_NUM_THREADS", "1")

from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings
from threadpoolctl import threadpool_limits

from pqsr.core.scene import Scene, SceneObject, Viewpoint, default_viewpoint

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from tracked.common import table_scene

threadpool_limits(limits=1)  # BLAS, loaded with numpy

# The same examples on every run: CI must not meet a case no developer has seen.
settings.register_profile("pqsr", derandomize=True, deadline=None)
settings.load_profile("pqsr")

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(
    os.environ.get("PQSR_DATA")
    or next(
        (p for p in (ROOT / "data", ROOT.parent / "shared" / "data") if p.is_dir()),
        ROOT / "data",
    )
)
"""The real data, laid out as ``pqsr data`` lists: ``PQSR_DATA``, else ``data/`` in the
clone (where ``pqsr data get`` puts it), else the development machine's ``../shared/data``."""
KTH_JSON = DATA / "kth3d_total" / "scenes.json"
KTH_XML = DATA / "kth3d_total" / "Akshaya_Table_131023_Aft_seg.xml"
TOOL_DIR = DATA / "kth_annotation_tool"


def fresh_rule(monkeypatch, loop, break_even: int) -> None:
    """A compiled loop's rule as a new process has it, in the automatic mode, with
    ``break_even`` whole (whether numba is already imported or not): no numpy work counted,
    no compiled loop made."""
    monkeypatch.delenv("PQSR_COMPILED", raising=False)
    monkeypatch.setattr(loop, "break_even", break_even)
    monkeypatch.setattr(loop, "own_share", 1.0)
    monkeypatch.setattr(loop, "_numpy_work", 0)
    monkeypatch.setattr(loop, "_compiled", [])


def need(path: Path) -> Path:
    """Skip the calling test with a message naming ``path`` when it is absent."""
    if not path.exists():
        inside = path.relative_to(DATA).parts if path.is_relative_to(DATA) else ()
        what = f"the {inside[0]} data set" if inside else "the public data sets"
        pytest.skip(
            f"real data {path} is absent: {what} (`pqsr data` says where it comes from; "
            "`pqsr data check` what a folder holds)"
        )
    return path


@pytest.fixture
def kth_json() -> Path:
    return need(KTH_JSON)


@pytest.fixture
def kth_xml() -> Path:
    return need(KTH_XML)


def box(id: str, label: str | None, centre, extents, yaw: float = 0.0) -> SceneObject:
    return SceneObject.from_yaw(id, label, centre, yaw, extents)


def scene_of(*objects: SceneObject, viewpoint: Viewpoint | None = None) -> Scene:
    return Scene("test", tuple(objects), viewpoint or default_viewpoint())


def random_scene(seed: int, k: int, labels: tuple[str, ...] = ("A", "B", "C")) -> Scene:
    """A random desk-like scene: boxes on a table, some stacked on others, random viewer (the
    benchmarks' table scene, ``benchmarks/tracked/common.py``, one definition for both)."""
    return table_scene(seed, k, labels)


def rigid_motion(seed: int, full_3d: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """A random rotation (about z, or any when ``full_3d``) and translation."""
    rng = np.random.default_rng(seed)
    if full_3d:
        q, r = np.linalg.qr(rng.normal(size=(3, 3)))
        rotation = q * np.sign(np.diag(r))
        if np.linalg.det(rotation) < 0:
            rotation[:, 0] *= -1
    else:
        angle = rng.uniform(-np.pi, np.pi)
        c, s = np.cos(angle), np.sin(angle)
        rotation = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    return rotation, rng.uniform(-5, 5, 3)


def moved(scene: Scene, rotation: np.ndarray, translation: np.ndarray, move_viewer: bool) -> Scene:
    """The scene after a rigid motion of the world (and of the viewer, when asked)."""
    objects = [
        SceneObject(
            o.id, o.label, rotation @ o.centre + translation, rotation @ o.rotation, o.extents
        )
        for o in scene.objects
    ]
    viewpoint = scene.viewpoint
    if move_viewer:
        viewpoint = Viewpoint(
            rotation @ viewpoint.position + translation, rotation @ viewpoint.direction
        )
    return scene.replace(objects=objects, viewpoint=viewpoint)


# Typical sizes (w, h, d) and places (x, y) of the paper's classes on a 1.6 x 0.8 m desk.
_LAYOUT = {
    "Keyboard": ((0.45, 0.15, 0.03), (0.8, 0.25)),
    "Monitor": ((0.55, 0.18, 0.45), (0.8, 0.6)),
    "Mouse": ((0.11, 0.07, 0.04), (1.15, 0.25)),
    "Mug": ((0.09, 0.09, 0.10), (0.35, 0.3)),
    "Phone": ((0.20, 0.18, 0.09), (1.4, 0.5)),
}


def synthetic_desks(n_desks: int = 4, scenes_per_desk: int = 3, seed: int = 0) -> list[Scene]:
    """Small labelled desks with the paper's classes in habitual places, for fast tests."""
    rng = np.random.default_rng(seed)
    scenes = []
    for desk in range(n_desks):
        shift = rng.normal(0, 0.05, 2)
        for number in range(scenes_per_desk):
            objects = [SceneObject("Table", "Table", [0.8, 0.4, 0.0], np.eye(3), [1.6, 0.8, 0.0])]
            for label, (size, place) in _LAYOUT.items():
                extents = np.array(size) * rng.uniform(0.85, 1.15, 3)
                xy = np.array(place) + shift + rng.normal(0, 0.04, 2)
                objects.append(
                    SceneObject.from_yaw(
                        label, label, [*xy, extents[2] / 2], rng.normal(0, 0.1), extents
                    )
                )
            scenes.append(
                Scene(f"Desk{desk}_Table_{number}", tuple(objects), default_viewpoint(objects[0]))
            )
    return scenes
