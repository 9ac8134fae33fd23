"""Scenes of 10^3 to 10^5 objects (a robot's long-term map) through every path: time and
peak memory.

Run: python benchmarks/bench_scale.py [--sizes 1000,10000,100000]

For each size it writes one scene of that many objects (random boxes of the six classes on a
table that grows with the scene, many of one name) as a KTH JSON bundle and as KTH XML, then
runs each stage in a fresh process, so that its peak memory (``ru_maxrss``) is its own:

* load: read the bundle (and the XML) into a scene;
* learn: fit spatial knowledge on it (``pqsr learn``);
* relations: ``pqsr relations`` on it, the first rows of its table;
* rerank: the paper's re-ranking of a detector's distributions for every object;
* learned context: the learned model (fitted on small desks) labels every object.

Every relation between every pair that may hold it is computed: re-ranking, learning and the
learned context take the scene a tile of :data:`pqsr.relations.qualitative.TILE` objects
against as many at a time and skip the tiles too far apart for a relation to hold; the
``relations`` table is computed for blocks of targets against all references, each block at
most :data:`pqsr.relations.qualitative.BLOCK_ELEMENTS` pairs. Memory stays bounded either way.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CLASSES = ("Keyboard", "Monitor", "Mouse", "Mug", "Phone")


def write_scene(folder: Path, n: int) -> tuple[Path, Path]:
    """One scene of ``n`` objects as a bundle and as XML; returns both paths."""
    from pqsr.core.scene import Scene, SceneObject, default_viewpoint
    from pqsr.io.annotations import kth_xml

    rng = np.random.default_rng(n)
    side = np.sqrt(n) * 0.4  # about 0.16 m^2 per object, on and around a table of 10 m at most
    top = min(side, 10.0)
    table = SceneObject("table", "Table", [top / 2, top / 2, 0], np.eye(3), [top, top, 0])
    rows, objects = [], [table]
    for i in range(n - 1):
        label = CLASSES[i % len(CLASSES)]
        extents = rng.uniform([0.05, 0.05, 0.02], [0.5, 0.3, 0.4])
        x, y = rng.uniform(0, side, 2)
        yaw = float(rng.uniform(-np.pi, np.pi))
        rows.append(
            {
                "name": label,
                "x": x,
                "y": y,
                "z": 0.0,
                "roll": 0.0,
                "pitch": 0.0,
                "yaw": yaw,
                "length": extents[0],
                "width": extents[1],
                "height": extents[2],
            }
        )
        objects.append(
            SceneObject.from_yaw(f"{label}#{i}", label, [x, y, extents[2] / 2], yaw, extents)
        )
    bundle = folder / f"scene{n}.json"
    bundle.write_text(json.dumps([{"file": f"scene{n}.xml", "objects": rows}]))
    xml = folder / f"scene{n}.xml"
    xml.write_text(kth_xml(Scene(f"scene{n}", tuple(objects), default_viewpoint(table)), "x.pcd"))
    return bundle, xml


STAGES = {
    "load": """
from pqsr.io.annotations import load_scenes
scene = load_scenes(BUNDLE)[0]
load_scenes(XML)
""",
    "learn": """
from pqsr.io.annotations import load_scenes
from pqsr.relations.knowledge import SpatialKnowledge
scene = load_scenes(BUNDLE)[0]
start()
SpatialKnowledge().fit([scene])
""",
    "relations": """
import subprocess, sys
start()
subprocess.run([sys.executable, "-m", "pqsr", "relations", str(BUNDLE)], check=True,
               stdout=subprocess.DEVNULL)
""",
    "rerank": """
import numpy as np
from pqsr.io.annotations import load_scenes
from pqsr.relations.knowledge import SpatialKnowledge
from conftest import synthetic_desks
scene = load_scenes(BUNDLE)[0]
kb = SpatialKnowledge(classes=("Table", *CLASSES)).fit(synthetic_desks(4, 3))
P = np.random.default_rng(0).dirichlet(np.ones(len(kb.classes_)), size=len(scene))
start()
kb.rerank(scene, P)
""",
    "learned context": """
from pqsr.io.annotations import load_scenes
from pqsr.models.registry import LearnedModel
from pqsr.perception.front_ends import BoxObserver
from conftest import synthetic_desks
scene = load_scenes(BUNDLE)[0]
observer = BoxObserver()
model = LearnedModel().fit([observer(s) for s in synthetic_desks(4, 3)])
item = observer(scene)
start()
model.predict_proba(item)
""",
}

PRELUDE = """
import sys, time, resource
sys.path.insert(0, {tests!r})
from pathlib import Path
BUNDLE, XML = Path({bundle!r}), Path({xml!r})
CLASSES = {classes!r}
_t = [time.perf_counter()]
def start():
    _t[0] = time.perf_counter()
"""
EPILOGUE = """
import json
children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"seconds": time.perf_counter() - _t[0], "peak_mb": max(own, children) / 1024}))
"""


def run_stage(name: str, bundle: Path, xml: Path) -> dict:
    code = (
        PRELUDE.format(tests=str(ROOT / "tests"), bundle=str(bundle), xml=str(xml), classes=CLASSES)
        + STAGES[name]
        + EPILOGUE
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if done.returncode != 0:
        return {"error": done.stderr.strip().splitlines()[-1] if done.stderr else "failed"}
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1000,10000,100000")
    parser.add_argument("--stages", default=",".join(STAGES))
    args = parser.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    stages = args.stages.split(",")
    print(f"{'objects':>8}" + "".join(f"{s + ' s':>20}{'MB':>8}" for s in stages))
    with tempfile.TemporaryDirectory() as name:
        for n in sizes:
            began = time.perf_counter()
            bundle, xml = write_scene(Path(name), n)
            line = f"{n:>8}"
            for stage in stages:
                result = run_stage(stage, bundle, xml)
                if "error" in result:
                    line += f"{'error':>20}{'':>8}"
                    print(f"  {stage} at {n}: {result['error']}", file=sys.stderr)
                else:
                    line += f"{result['seconds']:>20.2f}{result['peak_mb']:>8.0f}"
            print(line, f"  (whole size: {time.perf_counter() - began:.0f} s)", flush=True)
    print(
        f"peak memory of this process: "
        f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB"
    )


if __name__ == "__main__":
    main()
