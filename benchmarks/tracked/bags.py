"""Reading a recording: PointCloud2 frames decoded from a ROS 2 bag."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from .common import camera_frame

FRAMES = 5


class DecodeBag:
    """``read_bag`` of five 512 x 424 frames (x, y, z, rgb), per run."""

    number = 1
    repeat = (3, 20, 20.0)
    timeout = 300

    def setup_cache(self) -> str:
        from pqsr.io.bags import write_bag

        points, colours = camera_frame()
        bag = Path(tempfile.mkdtemp(prefix="pqsr-bench-")) / "frames"
        write_bag(bag, [(points, colours, 512, 424)] * FRAMES, ros=2)
        return str(bag)

    def setup(self, bag: str) -> None:
        try:
            import rosbags  # noqa: F401
        except ImportError:
            raise NotImplementedError("rosbags is not installed") from None

    def time_decode_five_frames(self, bag: str) -> None:
        from pqsr.io.bags import read_bag

        for frame in read_bag(bag):
            assert not isinstance(frame, Exception), frame
            np.asarray(frame.cloud.points).sum()
