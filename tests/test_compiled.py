"""The compiled tile kernel (pqsr.relations.compiled): the numpy relations' values, in plain
Python and compiled, and the tiled sums the same with it as without it."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import fresh_rule, moved, random_scene, rigid_motion
from hypothesis import given, settings
from hypothesis import strategies as st

from pqsr.core.compiled import _jit
from pqsr.relations import compiled, qualitative
from pqsr.relations.compiled import (
    COMPILED_RELATIONS,
    RELATION_TILE,
    constants,
    reference_columns,
    relation_tile,
    target_columns,
)
from pqsr.relations.qualitative import (
    RELATIONS,
    Boxes,
    PairGeometry,
    RelationParams,
    weighted_relations,
)

READINGS = {
    "pair": RelationParams(),
    "paper": RelationParams.paper(),
    "literal": RelationParams(near_variant="literal", lam=0.2, xi=3.0),
}


def scene_boxes(seed: int, k: int, tilted: bool) -> tuple[Boxes, np.ndarray]:
    scene = random_scene(seed, k)
    if tilted:  # every box and the table tilted: the general meeting of the vertical and a face
        scene = moved(scene, *rigid_motion(seed, full_3d=True), move_viewer=False)
    return Boxes.of(scene), scene.viewpoint.rotation


def tile_by(
    function: compiled.Kernel, targets: Boxes, references: Boxes, view, params, planes=7
) -> np.ndarray:
    dtype = np.asarray(targets.centres).dtype
    out = np.full((planes, len(targets.centres), len(references.centres)), np.nan, dtype)
    function(
        target_columns(targets, view),
        reference_columns(references, view),
        constants(params, dtype),
        params.near_variant == "literal",
        params.projective_scale == "pair",
        out,
    )
    return out


@pytest.mark.parametrize("reading", sorted(READINGS))
@pytest.mark.parametrize("tilted", [False, True])
def test_the_plain_python_kernel_gives_the_numpy_relations(reading, tilted):
    """relation_tile as written (no numba needed) against each relation of PairGeometry, on a
    tile of 9 targets and 14 references that straddle the thresholds of a desk."""
    params = READINGS[reading]
    boxes, view = scene_boxes(3, 23, tilted)
    targets, references = boxes.take(np.arange(9)), boxes.take(np.arange(9, 23))
    values = tile_by(relation_tile, targets, references, view, params)
    pairs = PairGeometry(targets, references, view, params)
    for r, name in enumerate(COMPILED_RELATIONS):
        expected = RELATIONS[name].compute(pairs)
        np.testing.assert_allclose(values[r], expected, rtol=0, atol=1e-12, err_msg=name)
        if not tilted and reading != "literal":  # the same arithmetic in the same order
            np.testing.assert_array_equal(values[r], expected, err_msg=name)
    assert any(values[r].any() for r in range(7))  # the tile is not all zeros
    binary = tile_by(relation_tile, targets, references, view, params, planes=3)
    np.testing.assert_array_equal(binary, values[:3])


def test_the_kernel_covers_the_registry_in_order():
    assert COMPILED_RELATIONS == tuple(RELATIONS)


numba_kernel = pytest.mark.skipif(
    RELATION_TILE.compiled() is None, reason="numba is not installed (the fast extra)"
)


@numba_kernel
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("tilted", [False, True])
def test_the_compiled_kernel_is_the_plain_one_bit_for_bit(dtype, tilted):
    kernel = RELATION_TILE.compiled()
    assert kernel is not None
    boxes, view = scene_boxes(5, 40, tilted)
    boxes, view = boxes.astype(dtype), view.astype(dtype)
    targets, references = boxes.take(np.arange(17)), boxes.take(np.arange(17, 40))
    for params in READINGS.values():
        fast = tile_by(kernel, targets, references, view, params)
        plain = tile_by(relation_tile, targets, references, view, params)
        assert fast.dtype == dtype
        np.testing.assert_allclose(fast, plain, rtol=0, atol=1e-12 if dtype == np.float64 else 0)


def test_off_in_the_environment_means_numpy(monkeypatch):
    monkeypatch.setenv("PQSR_COMPILED", "0")
    monkeypatch.setattr(compiled.RELATION_TILE, "_numpy_work", 10**15)
    assert RELATION_TILE.compiled() is None
    assert RELATION_TILE.chosen() is None


def test_the_kernel_is_taken_once_numpy_has_cost_its_load(monkeypatch):
    """Automatic: numpy's tiles until they have computed the break-even's relation values,
    then the kernel for good (where numba is installed); asked for, at once."""
    loop = compiled.RELATION_TILE
    fresh_rule(monkeypatch, loop, 2 * 16 * 16 * 7)
    monkeypatch.setattr(qualitative, "TILE", 16)
    boxes, view = scene_boxes(2, 40, tilted=False)  # three tiles a side
    assert RELATION_TILE.chosen() is None
    weighted_relations(boxes, view, np.ones((40, 2)), relations=["near"])
    counted = loop._numpy_work
    assert 0 < counted <= 6 * 16 * 16  # near on the six tiles i <= j, each computed once
    assert RELATION_TILE.chosen() is None
    weighted_relations(boxes, view, np.ones((40, 2)))  # all seven: past the break-even
    assert loop._numpy_work >= 2 * 16 * 16 * 7
    installed = _jit(relation_tile) is not None
    assert (RELATION_TILE.chosen() is not None) == installed  # and from then on
    monkeypatch.setattr(loop, "_numpy_work", 0)
    monkeypatch.setattr(loop, "_compiled", [])
    monkeypatch.setenv("PQSR_COMPILED", "1")
    assert (RELATION_TILE.chosen() is not None) == installed


@numba_kernel
@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 10**6),
    reading=st.sampled_from(sorted(READINGS)),
    tile=st.sampled_from([5, 16, 40]),
    tilted=st.booleans(),
)
def test_the_tiled_sums_are_the_same_with_the_kernel_as_without(seed, reading, tile, tilted):
    """Every tile computed by the kernel, or by numpy (``PQSR_COMPILED=0``), gives the same
    sums: to 1e-12 in float64 (bit for bit where the boxes are upright) and float32 alike."""
    params = READINGS[reading]
    boxes, view = scene_boxes(seed, 61, tilted)
    weights = np.random.default_rng(seed).random((61, 3))
    old = qualitative.TILE
    sums = {}
    try:
        qualitative.TILE = tile
        with pytest.MonkeyPatch.context() as patch:
            for switch in ("0", "1"):
                patch.setenv("PQSR_COMPILED", switch)
                for dtype in (np.float64, np.float32):
                    sums[switch, dtype] = weighted_relations(
                        boxes, view, weights, params, dtype=dtype
                    )
    finally:
        qualitative.TILE = old
    np.testing.assert_allclose(sums["1", np.float64], sums["0", np.float64], rtol=0, atol=1e-12)
    np.testing.assert_allclose(sums["1", np.float32], sums["0", np.float32], rtol=1e-5, atol=1e-5)
    if not tilted and reading != "literal":
        np.testing.assert_array_equal(sums["1", np.float64], sums["0", np.float64])


def test_chosen_for_counts_only_the_work_numpy_does(monkeypatch):
    """A loop not yet taken counts each call's work and answers None; at the break-even the
    compiled loop (where numba is installed) is answered and nothing more is counted."""
    from pqsr.core.compiled import CompiledLoop, _jit

    def loop(out: np.ndarray) -> None:
        out[0] = 1.0

    monkeypatch.delenv("PQSR_COMPILED", raising=False)
    rule = CompiledLoop(loop, break_even=10, own_share=1.0)  # the break-even whole
    assert rule.chosen_for(6) is None and rule._numpy_work == 6
    assert rule.chosen_for(6) is None and rule._numpy_work == 12
    installed = _jit(loop) is not None
    assert (rule.chosen_for(6) is not None) == installed
    assert rule._numpy_work == (12 if installed else 18)
    monkeypatch.setenv("PQSR_COMPILED", "0")
    rule.reset()
    assert rule.chosen_for(100) is None and rule.chosen_for(100) is None


def test_a_loop_is_taken_after_its_own_share_once_a_compiled_loop_has_run(monkeypatch):
    """Before the process has taken any compiled loop a loop waits for its whole break-even;
    once one has run (numba's import and its runtime's start paid), for its own share of it,
    the segmentation's loops and the relations' kernel alike; making a loop's compiled code
    marks the start."""
    from pqsr.core import compiled as rule_module
    from pqsr.core.compiled import LOADED_SHARE, CompiledLoop
    from pqsr.segmentation.compiled_folds import FOLD_TESTS

    def loop(out: np.ndarray) -> None:
        out[0] = 1.0

    monkeypatch.delenv("PQSR_COMPILED", raising=False)
    monkeypatch.setattr(rule_module, "_started", [])
    rule = CompiledLoop(loop, break_even=60, own_share=1 / 6)
    assert not rule_module.numba_started() and rule.threshold() == 60
    assert rule.chosen_for(30) is None and rule.chosen() is None  # 30 of 60: numpy still
    monkeypatch.setattr(rule_module, "numba_started", lambda: True)
    assert rule.threshold() == pytest.approx(10)
    installed = _jit(loop) is not None
    assert (rule.chosen() is not None) == installed  # 30 past the own share of 10
    monkeypatch.undo()
    monkeypatch.setattr(rule_module, "_started", [])
    monkeypatch.setenv("PQSR_COMPILED", "1")
    assert (CompiledLoop(loop, break_even=60).compiled() is not None) == installed
    assert rule_module.numba_started() == installed
    assert FOLD_TESTS.own_share == RELATION_TILE.own_share == LOADED_SHARE == pytest.approx(1 / 6)
    for share in (0.0, -0.5, 1.5):
        with pytest.raises(ValueError, match="own_share must be in"):
            CompiledLoop(loop, break_even=10, own_share=share)
