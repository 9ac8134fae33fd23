"""The relation hot path: the paper's re-ranking (seven relations, field intensity)."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from pqsr.relations.knowledge import SpatialKnowledge

from .common import CLASSES, floor_scene, table_scene


class Rerank:
    """``SpatialKnowledge.rerank`` of random distributions, on one table (every pair near)
    and, at 10,000 objects, on a robot's map of a floor."""

    params = ([100, 1000, 10_000], ["table", "map"])
    param_names: ClassVar[list[str]] = ["objects", "layout"]
    number = 1
    repeat = (1, 10, 20.0)
    timeout = 600

    def setup(self, objects: int, layout: str) -> None:
        if layout == "map" and objects < 10_000:
            raise NotImplementedError("the map layout is timed at 10,000 objects only")
        self.knowledge = SpatialKnowledge(classes=CLASSES).fit(
            [table_scene(s, 30, CLASSES) for s in range(4)]
        )
        if layout == "table":
            self.scene = table_scene(objects, objects, CLASSES)
        else:
            self.scene = floor_scene(objects, objects)
        rng = np.random.default_rng(objects)
        self.P = rng.dirichlet(np.ones(len(CLASSES)), size=objects)

    def time_rerank(self, objects: int, layout: str) -> None:
        self.knowledge.rerank(self.scene, self.P)
