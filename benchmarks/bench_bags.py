"""Throughput of ``pqsr detect`` on a recording: a bag of simulated Kinect V2 frames, labelled
serially, on 2 processes and on a local Dask cluster of 2 workers (issue 13's targets: 2
workers at least 1.7x one; per-frame cost in a long run close to the in-process pipeline's),
and serially into a recording of ROS detection messages (``--out results.mcap``; issue 30's
target: within 10 % of the JSON Lines throughput).

Run: python benchmarks/bench_bags.py [--frames 200] [--scenes 20]

``pqsr generate`` makes ``--scenes`` desks (512 x 424 organised, NaN for missing depth);
they are turned into their camera's optical frame, as a robot records them, and written
round-robin as ``--frames`` PointCloud2 messages into a ROS 1 bag. A model is
trained on the real KTH desks when ``../shared/data`` is there, else on the simulated desks'
annotations. Each run is the whole command in a fresh process (start-up included), so the
figures are what a user sees; the in-process figure times ``Recogniser.detect_cloud`` alone.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
KTH = ROOT.parent / "shared" / "data" / "kth3d_total" / "scenes.json"


def pqsr(*args: str) -> float:
    """Run a pqsr command; return its wall time."""
    began = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "pqsr", *args],
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "CI": "1"},
    )
    return time.perf_counter() - began


def in_camera_frame(cloud):
    """The cloud in its sensor's optical frame (x right, y down, z ahead), from its
    VIEWPOINT, with no VIEWPOINT of its own (as a PointCloud2 message gives it)."""
    import numpy as np

    from pqsr.core.geometry import quaternion_matrix
    from pqsr.io.clouds import PointCloud

    rotation = quaternion_matrix(cloud.sensor_orientation)
    points = (cloud.points - np.asarray(cloud.sensor)) @ rotation
    return PointCloud(
        points, cloud.colours, cloud.indices, cloud.n_input, cloud.width, cloud.height, cloud.source
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--scenes", type=int, default=20)
    args = parser.parse_args()
    import numpy as np

    from pqsr.io.bags import write_bag
    from pqsr.io.clouds import read_cloud
    from pqsr.models.registry import load_model
    from pqsr.pipeline.recogniser import Recogniser

    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        pqsr("generate", "--scenes", str(args.scenes), "--out", str(folder / "desks"))
        clouds = sorted((folder / "desks").glob("*.pcd"))
        source = str(KTH) if KTH.exists() else str(folder / "desks")
        pqsr("train", source, "--out", str(folder / "model.json"))
        loaded = [read_cloud(p) for p in clouds]
        # A recording holds each frame in its camera's optical frame: the generated clouds
        # are in the table frame, with the camera's pose as their VIEWPOINT.
        loaded = [in_camera_frame(cloud) for cloud in loaded]

        def frames():
            for number in range(args.frames):
                cloud = loaded[number % len(loaded)]
                points = cloud.file_points()
                colours = np.zeros((cloud.n_input, 3), dtype=np.uint8)
                colours[cloud.indices] = cloud.colours
                yield points, colours, cloud.width, cloud.height

        bag = folder / "desks.bag"
        write_bag(bag, frames(), ros=1)
        size = bag.stat().st_size / 2**20
        print(
            f"{args.frames} frames of {loaded[0].width} x {loaded[0].height} in {bag.name} "
            f"({size:.0f} MB); model trained on {Path(source).name}"
        )
        recogniser = Recogniser(load_model(folder / "model.json"))
        recogniser.detect_cloud(loaded[0])
        began = time.perf_counter()
        for cloud in loaded:
            recogniser.detect_cloud(cloud)
        in_process = (time.perf_counter() - began) / len(loaded)
        print(
            f"in-process pipeline (Recogniser.detect_cloud): {in_process:.3f} s a frame, "
            f"{1 / in_process:.2f} frames/s"
        )
        rates: dict[str, float] = {}
        dask = ["--workers", "2", "--scheduler", "local"]
        runs = {
            "1 worker": [],
            "2 workers": ["--workers", "2"],
            "Dask LocalCluster, 2 workers": dask,
        }
        for label, extra in runs.items():
            out = folder / f"{label.split()[0]}{len(extra)}.jsonl"
            seconds = pqsr(
                "detect", str(bag), "--model", str(folder / "model.json"), "--out", str(out), *extra
            )
            rates[label] = args.frames / seconds
            lines = out.read_text().splitlines()
            print(
                f"{label:>30}: {seconds:6.1f} s, {rates[label]:5.2f} frames/s, "
                f"{seconds / args.frames:.3f} s a frame ({len(lines)} lines)"
            )
        outputs = {(folder / f"{k.split()[0]}{len(v)}.jsonl").read_text() for k, v in runs.items()}
        print(f"outputs identical: {len(outputs) == 1}")
        # After the JSON Lines runs, so that both read the bag from a warm page cache.
        recording = folder / "results.mcap"
        seconds = pqsr(
            "detect", str(bag), "--model", str(folder / "model.json"), "--out", str(recording)
        )
        rates["recording"] = args.frames / seconds
        print(
            f"{'1 worker, --out results.mcap':>30}: {seconds:6.1f} s, "
            f"{rates['recording']:5.2f} frames/s ({recording.stat().st_size / 2**20:.1f} MB)"
        )
        base = rates["1 worker"]
        print(
            f"2 workers / 1 worker: {rates['2 workers'] / base:.2f}x (target 1.7x); "
            f"Dask / 1 worker: {rates['Dask LocalCluster, 2 workers'] / base:.2f}x; "
            f"serial per frame / in-process: {(1 / base) / in_process:.2f}; "
            f"recording / JSON Lines: {rates['recording'] / base:.2f} (target at least 0.9)"
        )


if __name__ == "__main__":
    main()
