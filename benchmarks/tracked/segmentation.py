"""Segmentation of an organised Kinect V2 frame in its camera's optical frame."""

from __future__ import annotations

import tempfile
from pathlib import Path

from pqsr.io.clouds import read_cloud, write_pcd_arrays
from pqsr.segmentation.objects import segment_cloud

from .common import camera_frame


class SegmentFrame:
    """``segment_cloud`` of a simulated 512 x 424 frame (no up given), after reading."""

    number = 1
    repeat = (3, 20, 20.0)
    timeout = 300

    def setup_cache(self) -> str:
        points, colours = camera_frame()
        path = Path(tempfile.mkdtemp(prefix="pqsr-bench-")) / "camera.pcd"
        write_pcd_arrays(path, points, colours, 512, 424)
        return str(path)

    def setup(self, path: str) -> None:
        self.cloud = read_cloud(path)

    def time_segment(self, path: str) -> None:
        segment_cloud(self.cloud, seed=0)
