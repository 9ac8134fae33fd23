"""Whole jobs: ``pqsr train`` on the KTH desks, and the demo."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from .common import data_folder


class Train:
    """``pqsr train data/kth3d_total/scenes.json`` (the learned model), when the data is at hand."""

    number = 1
    repeat = 1
    timeout = 900

    def setup(self) -> None:
        self.folder = data_folder()
        if self.folder is None:
            raise NotImplementedError("the KTH desks are not at hand (see `pqsr data`)")

    def time_train(self) -> None:
        from pqsr.pipeline.training import train_model

        assert self.folder is not None
        train_model([self.folder / "kth3d_total" / "scenes.json"])


class Demo:
    """``pqsr demo`` into a new folder: the first run, scenes generated and models fitted."""

    number = 1
    repeat = 1
    timeout = 900

    def setup(self) -> None:
        self.out = Path(tempfile.mkdtemp(prefix="pqsr-demo-"))

    def teardown(self) -> None:
        shutil.rmtree(self.out, ignore_errors=True)

    def time_demo(self) -> None:
        from pqsr.sim.demo import run_demo

        run_demo(self.out / "demo")
