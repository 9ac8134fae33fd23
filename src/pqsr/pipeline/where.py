"""``pqsr where``: where an object of a class would be, from the other objects of a scene.

The scene's own objects of the class are taken out first, so that the map says where one
would be rather than where one is; their true positions are kept to be marked.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..core.scene import Scene, SceneObject
from ..models.base import SceneModel
from ..search.maps import SearchMap


@dataclass(frozen=True)
class SceneSearch:
    """A search map over a scene's table with the sought class taken out.

    Attributes
    ----------
    scene : Scene
        The scene as given.
    rest : Scene
        The scene without its objects of the class: what the map was made from.
    hidden : tuple of SceneObject
        The objects of the class that were taken out.
    found : SearchMap
    """

    scene: Scene
    rest: Scene
    hidden: tuple[SceneObject, ...]
    found: SearchMap

    def to_document(self, model: str) -> dict[str, Any]:
        """The JSON document ``pqsr where --json`` writes (``model`` names the model file)."""
        return {
            "scene": self.scene.id,
            "model": model,
            **self.found.to_dict(),
            "true_positions": [o.centre[:2].tolist() for o in self.hidden],
        }


def search_scene(
    model: SceneModel, scene: Scene, class_name: str, resolution: float = 0.02
) -> SceneSearch:
    """Where ``model`` says an object of ``class_name`` is, from the scene's other objects."""
    hidden = tuple(o for o in scene.objects if o.label == class_name)
    rest = scene.replace(objects=[o for o in scene.objects if o.label != class_name])
    return SceneSearch(scene, rest, hidden, model.where(rest, class_name, resolution))
