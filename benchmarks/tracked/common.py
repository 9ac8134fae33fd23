"""Inputs the tracked benchmarks share: scenes drawn from a seed, and the real data if present."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

try:
    from pqsr.core.scene import Scene, SceneObject, Viewpoint
except ImportError:  # the flat layout before b3879fa (benchmarks/bench_relations.py times it)
    from pqsr.scene import Scene, SceneObject, Viewpoint  # type: ignore[no-redef]

CLASSES = ("Keyboard", "Monitor", "Mouse", "Mug", "Phone", "Table")


def table_scene(seed: int, k: int, labels: tuple[str, ...] = ("A", "B", "C")) -> Scene:
    """A random desk-like scene: k - 1 boxes on one 1.6 m x 0.8 m table, some stacked on
    others, a random viewer (every pair near: nothing can be skipped). The tests' random
    scene (``tests/conftest.py``) too."""
    rng = np.random.default_rng(seed)
    objects = [SceneObject("table", "Table", [0.0, 0.0, 0.0], np.eye(3), [1.6, 0.8, 0.0])]
    for i in range(k - 1):
        extents = rng.uniform([0.03, 0.03, 0.01], [0.6, 0.4, 0.5])
        yaw = rng.uniform(-np.pi, np.pi)
        if i > 0 and rng.random() < 0.3:
            base = objects[rng.integers(1, len(objects))]
            xy = base.centre[:2] + rng.normal(0, 0.05, 2)
            z = base.centre[2] + base.extents[2] / 2 + extents[2] / 2 + rng.uniform(-0.02, 0.1)
        else:
            xy = rng.uniform([-0.8, -0.4], [0.8, 0.4])
            z = extents[2] / 2 + rng.uniform(-0.01, 0.05)
        label = labels[rng.integers(len(labels))]
        objects.append(SceneObject.from_yaw(f"o{i}", label, [*xy, z], yaw, extents))
    position = [*rng.uniform(-2, 2, 2), rng.uniform(0.8, 1.8)]
    direction = [*rng.normal(size=2), -rng.uniform(0, 1)]
    return Scene(f"random{seed}", tuple(objects), Viewpoint(position, direction))


def floor_scene(seed: int, k: int) -> Scene:
    """benchmarks/bench_scale.py's map: k boxes over 0.16 m^2 of floor each."""
    rng = np.random.default_rng(seed)
    side = np.sqrt(k) * 0.4
    objects = []
    for i in range(k):
        extents = rng.uniform([0.05, 0.05, 0.02], [0.5, 0.3, 0.4])
        x, y = rng.uniform(0, side, 2)
        yaw = float(rng.uniform(-np.pi, np.pi))
        label = CLASSES[i % len(CLASSES)]
        objects.append(SceneObject.from_yaw(f"o{i}", label, [x, y, extents[2] / 2], yaw, extents))
    return Scene(f"floor{seed}", tuple(objects), Viewpoint([side / 2, -0.6, 1.3], [0, 1, -0.3]))


def camera_frame() -> tuple[np.ndarray, np.ndarray]:
    """A simulated Kinect V2 frame in its camera's optical frame, as a robot records it:
    points (NaN kept) and colours, 424 rows of 512."""
    from pqsr.sim.desks import dataset_scene

    _, frame, _ = dataset_scene(0, 0)
    return (frame.points - frame.camera.position) @ frame.camera.rotation, frame.colours


def data_folder() -> Path | None:
    """The real data sets (``PQSR_DATA``, ``data/`` in the clone, or ``../shared/data``)."""
    root = Path(__file__).resolve().parents[2]
    for candidate in (os.environ.get("PQSR_DATA"), root / "data", root.parent / "shared" / "data"):
        if candidate and (Path(candidate) / "kth3d_total" / "scenes.json").exists():
            return Path(candidate)
    return None
