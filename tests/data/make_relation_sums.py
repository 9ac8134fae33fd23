"""Write relation_sums.npz: the weighted relation sums of a few scenes, as the code of commit
b3879fa (blocks of targets against all references, before the tiles) computed them.

tests/test_relations.py checks that the tiled sums still give these values to 1e-12. Run
from the repository root with that commit's code installed:
python tests/data/make_relation_sums.py
"""

import sys

import numpy as np

sys.path.insert(0, "tests")
from conftest import moved, random_scene, rigid_motion

from pqsr.relations.qualitative import Boxes, RelationParams, weighted_relations

PARAMS = {
    "pair": RelationParams(),
    "paper": RelationParams.paper(),
    "literal": RelationParams(near_variant="literal"),
}


def main() -> None:
    """Compute the sums and write them (only when run as a script: pytest's doctest
    collection imports this file, and a write then would replace the reference with the
    values of the code under test)."""
    out = {}
    for seed, k in ((0, 37), (1, 230)):
        scene = random_scene(seed, k)
        for tilted in (False, True):
            s = (
                moved(scene, *rigid_motion(seed, full_3d=True), move_viewer=False)
                if tilted
                else scene
            )
            W = np.random.default_rng(seed).random((k, 2))
            for name, params in PARAMS.items():
                if tilted and name == "literal":
                    continue
                key = f"seed{seed}_k{k}_{'tilted' if tilted else 'upright'}_{name}"
                out[key] = weighted_relations(Boxes.of(s), s.viewpoint.rotation, W, params)
    np.savez_compressed("tests/data/relation_sums.npz", **out)


if __name__ == "__main__":
    main()
