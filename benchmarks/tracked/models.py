"""The learned model after load: one scene's recognition, and reading its file."""

from __future__ import annotations

from pathlib import Path

from pqsr.models.registry import load_model, save_model
from pqsr.perception.front_ends import BoxObserver

from .common import data_folder, table_scene


class LearnedModel:
    """The default model, trained on the real KTH desks when they are at hand (as
    ``pqsr train data/kth3d_total/scenes.json`` makes it), else on simulated annotated desks."""

    timeout = 900

    def setup_cache(self) -> str:
        folder = data_folder()
        if folder is not None:
            from pqsr.pipeline.training import train_model

            model, _ = train_model([folder / "kth3d_total" / "scenes.json"])
        else:
            from pqsr.models.registry import LearnedModel as Learned
            from pqsr.sim.desks import annotated_desks

            observer = BoxObserver()
            model = Learned().fit([observer(s) for s in annotated_desks(60, 0)])
        path = Path("learned.json").resolve()
        save_model(model, path)
        return str(path)

    def setup(self, path: str) -> None:
        self.model = load_model(path)
        scene = table_scene(30, 30, tuple(self.model.classes_))
        self.item = BoxObserver(classes=self.model.classes_)(scene)

    def time_recognise_30_objects(self, path: str) -> None:
        self.model.recognise(self.item)

    def time_load_model(self, path: str) -> None:
        load_model(path)
