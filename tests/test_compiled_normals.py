"""The closed-form normals as two compiled loops (pqsr.segmentation.compiled_normals): numpy's
least eigenvectors bit for bit, in plain Python and compiled, numpy's eigh's directions, and
the rule that takes the loops."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import fresh_rule

from pqsr.core.compiled import _jit
from pqsr.segmentation import compiled_normals
from pqsr.segmentation.compiled_normals import (
    CUBIC_TERMS,
    LEAST_VECTORS,
    cubic_terms,
    least_vectors,
)
from pqsr.segmentation.surfaces import symmetric_least_eigenvectors


def with_loops(monkeypatch: pytest.MonkeyPatch, cubic, vectors) -> None:
    """symmetric_least_eigenvectors takes the loops given (None: numpy's passes)."""
    monkeypatch.delenv("PQSR_COMPILED", raising=False)
    if cubic is None:
        monkeypatch.setenv("PQSR_COMPILED", "0")
    monkeypatch.setattr(CUBIC_TERMS, "_compiled", [cubic])
    monkeypatch.setattr(LEAST_VECTORS, "_compiled", [vectors])


def covariances(seed: int, n: int = 2000) -> list[np.ndarray]:
    """The six entries of windows' covariances: flat, edge-like (two small eigenvalues),
    round, exactly diagonal, isotropic (p = 0) and NaN ones."""
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(n, 12, 3)) * rng.choice(
        [[0.02, 0.02, 0.001], [0.02, 0.001, 0.001], [0.01, 0.01, 0.01]], size=(n, 1)
    )
    centred = points - points.mean(axis=1, keepdims=True)
    matrices = np.einsum("nki,nkj->nij", centred, centred) / 12
    matrices[0] = np.diag([3.0, 1e-9, 2.0])
    matrices[1] = np.eye(3)
    matrices[2] = np.nan
    return [
        np.ascontiguousarray(matrices[:, i, j])
        for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
    ]


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.all((a == b) | (np.isnan(a) & np.isnan(b))))


def test_the_plain_loops_give_numpys_normals_bit_for_bit(monkeypatch):
    for seed in range(3):
        entries = covariances(seed, 300)
        with_loops(monkeypatch, None, None)
        expected = symmetric_least_eigenvectors(*entries)
        with_loops(monkeypatch, cubic_terms, least_vectors)
        with np.errstate(invalid="ignore", divide="ignore"):  # Python's scalars warn, too
            plain = symmetric_least_eigenvectors(*entries)
        assert same_bits(plain, expected)
        assert np.isnan(plain[:, 2]).all() and not np.isnan(plain[:, 3:]).any()
        np.testing.assert_allclose(np.abs(plain[:, 0]), [0.0, 1.0, 0.0], atol=1e-12)


def test_the_normals_are_eighs_least_eigenvectors(monkeypatch):
    entries = covariances(5, 500)
    a00, a11, a22, a01, a02, a12 = entries
    matrices = np.stack([[a00, a01, a02], [a01, a11, a12], [a02, a12, a22]]).transpose(2, 0, 1)
    usable = np.arange(len(a00)) >= 3  # the diagonal, isotropic and NaN ones apart
    theirs = np.linalg.eigh(matrices[usable])[1][:, :, 0]
    for loops in ((None, None), (cubic_terms, least_vectors)):
        with_loops(monkeypatch, *loops)
        with np.errstate(invalid="ignore", divide="ignore"):
            ours = symmetric_least_eigenvectors(*entries)[:, usable].T
        np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", ours, theirs)), 1.0, atol=1e-6)


@pytest.mark.skipif(_jit(cubic_terms) is None, reason="numba is not installed (the fast extra)")
def test_the_compiled_loops_give_numpys_normals_bit_for_bit(monkeypatch):
    for seed in range(3, 6):
        entries = covariances(seed)
        with_loops(monkeypatch, None, None)
        expected = symmetric_least_eigenvectors(*entries)
        with_loops(monkeypatch, _jit(cubic_terms), _jit(least_vectors))
        assert same_bits(symmetric_least_eigenvectors(*entries), expected)


def test_the_loops_are_taken_once_numpy_has_solved_their_break_even(monkeypatch):
    entries = covariances(9, 100)
    for loop in (CUBIC_TERMS, LEAST_VECTORS):
        fresh_rule(monkeypatch, loop, 200)
    first = symmetric_least_eigenvectors(*entries)
    assert CUBIC_TERMS._numpy_work == LEAST_VECTORS._numpy_work == 100
    assert CUBIC_TERMS.chosen() is None and LEAST_VECTORS.chosen() is None
    symmetric_least_eigenvectors(*entries)
    installed = _jit(cubic_terms) is not None
    assert (CUBIC_TERMS.chosen() is not None) == (LEAST_VECTORS.chosen() is not None) == installed
    assert same_bits(symmetric_least_eigenvectors(*entries), first)
    monkeypatch.setenv("PQSR_COMPILED", "0")
    assert CUBIC_TERMS.chosen() is None and LEAST_VECTORS.compiled() is None
    assert compiled_normals.BREAK_EVEN_WINDOWS > 0
