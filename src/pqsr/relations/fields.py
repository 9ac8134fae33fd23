"""Spatial potential fields, field intensity and re-ranking (Eq. 6-7, Definition 9).

``SPF(r, t, s) = f(r, class(t), class(s)) * r(t, s)``. At test time classes are unknown, so
for a hypothesis ``class(t) = k`` each reference ``s`` contributes its *expected* SPF under its
own perceived distribution (``docs/method.md``; this "soft" reading is ours, the paper does not say;
"hard" takes the argmax class of each reference instead)::

    FI[t, k] = sum_r sum_{s != t} sum_k' P[s, k'] f[r, k, k'] r(t, s) / R

with ``R = |R_beta| + |R_tau|`` the number of relations used. The re-ranked score is
``P[t, k] * FI[t, k]`` (unnormalised, as the paper's Table 3) or that score normalised per
object. Two guards, both ours:

* floor: ``FI`` is raised to at least ``fi_floor`` times the object's largest ``FI``, so that
  context can shrink a class's probability relative to the best one by at most that factor
  and one missing relation never rules a class out;
* fallback: an object whose ``FI`` is 0 for every class (no neighbour in any relation) keeps
  its perception distribution after normalisation, and scores 0 unnormalised (as the paper's
  product would).

A field can also be looked at (:class:`FieldGrid`): a reference of its class's typical size at
the origin, a target of its class's typical size placed at every point of a top-down grid
(:func:`grid_targets`), and the field's value there. The models compute their grids
(:meth:`pqsr.relations.knowledge.SpatialKnowledge.field_grid`,
:meth:`pqsr.models.learned.LearnedModel.field_grid`); :mod:`pqsr.report.plots` draws them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, cast

import numpy as np

from ..core.geometry import yaw_rotation
from ..core.scene import Viewpoint
from ..errors import ParameterError
from .qualitative import Boxes

ReferenceMode = Literal["soft", "hard"]

DEFAULT_FI_FLOOR = 0.01


def check_probabilities(probabilities: np.ndarray, n_objects: int, n_classes: int) -> np.ndarray:
    """Validate a perception matrix and normalise its rows.

    Parameters
    ----------
    probabilities : array_like of shape (k, C)
        Non-negative, finite, every row with a positive sum.
    n_objects, n_classes : int
        Expected ``k`` and ``C``.

    Returns
    -------
    ndarray of shape (k, C)
        Rows summing to 1.

    Raises
    ------
    ValueError
        On a wrong shape, a negative or non-finite entry, or an all-zero row.
    """
    P = np.asarray(probabilities, dtype=float)
    if P.shape != (n_objects, n_classes):
        raise ValueError(
            f"probabilities must have shape (objects, classes) = ({n_objects}, {n_classes}); "
            f"got {P.shape}"
        )
    if not np.all(np.isfinite(P)) or np.any(P < 0):
        raise ValueError("probabilities must be finite and non-negative")
    totals = P.sum(axis=1, keepdims=True)
    if np.any(totals <= 0):
        rows = np.flatnonzero(totals[:, 0] <= 0).tolist()
        raise ValueError(f"probability rows {rows} sum to 0; every object needs a distribution")
    return cast("np.ndarray", P / totals)


def reference_distribution(P: np.ndarray, mode: ReferenceMode = "soft") -> np.ndarray:
    """How each object counts as a reference: its distribution ("soft") or argmax ("hard").

    Returns
    -------
    ndarray of shape (k, C)
    """
    if mode == "soft":
        return P
    if mode == "hard":
        hard = np.zeros_like(P)
        hard[np.arange(len(P)), np.argmax(P, axis=1)] = 1.0
        return hard
    raise ValueError(f"reference mode must be 'soft' or 'hard'; got {mode!r}")


def field_intensity(
    relation_values: np.ndarray,
    probabilities: np.ndarray,
    f: np.ndarray,
    reference: ReferenceMode = "soft",
) -> np.ndarray:
    """Field intensity of every object for every class hypothesis (Definition 9).

    Parameters
    ----------
    relation_values : ndarray of shape (R, k, k)
        ``[r, t, s]``: relation r of target t to reference s (zero diagonal).
    probabilities : ndarray of shape (k, C)
        Perceived class distribution of every object (rows sum to 1).
    f : ndarray of shape (R, C, C)
        Learned knowledge ``f[r, a, b]`` for target class a and reference class b.
    reference : {"soft", "hard"}

    Returns
    -------
    ndarray of shape (k, C)
        ``FI[t, k]``.

    Examples
    --------
    One relation, two objects; the reference (object 1) is surely class 0:

    >>> rv = np.array([[[0.0, 0.5], [0.5, 0.0]]])
    >>> P = np.array([[0.5, 0.5], [1.0, 0.0]])
    >>> f = np.array([[[0.2, 0.0], [0.8, 0.0]]])
    >>> field_intensity(rv, P, f)[0].tolist()
    [0.1, 0.4]
    """
    references = reference_distribution(probabilities, reference)
    return field_intensity_from_expected(relation_values @ references, f)


def field_intensity_from_expected(expected: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Definition 9 from ``expected[r, t, k'] = sum_s r(t, s) P[s, k']``.

    Parameters
    ----------
    expected : ndarray of shape (R, k, C)
    f : ndarray of shape (R, C, C)

    Returns
    -------
    ndarray of shape (k, C)
    """
    return cast("np.ndarray", np.einsum("rtj,rkj->tk", expected, f) / expected.shape[0])


def rerank_scores(
    probabilities: np.ndarray,
    intensity: np.ndarray,
    fi_floor: float = DEFAULT_FI_FLOOR,
) -> np.ndarray:
    """Unnormalised re-ranked scores ``P * max(FI, fi_floor * max_k FI)`` (Table 3's values).

    Parameters
    ----------
    probabilities, intensity : ndarray of shape (k, C)
    fi_floor : float in [0, 1]

    Returns
    -------
    ndarray of shape (k, C)
        Zero rows for objects without context.
    """
    if not 0.0 <= fi_floor <= 1.0:
        raise ValueError(f"fi_floor must be in [0, 1]; got {fi_floor!r}")
    floor = fi_floor * intensity.max(axis=1, keepdims=True)
    return cast("np.ndarray", probabilities * np.maximum(intensity, floor))


def normalise_scores(scores: np.ndarray, probabilities: np.ndarray) -> np.ndarray:
    """Normalise scores per object; an all-zero row falls back to its perception row."""
    totals = scores.sum(axis=1, keepdims=True)
    safe = np.where(totals > 0, totals, 1.0)
    return np.where(totals > 0, scores / safe, probabilities)


VIEWER = Viewpoint(np.array([0.0, -1.5, 1.3]), np.array([0.0, 1.0, -0.8]))
"""The viewer of every field grid: at y = -1.5 m, looking along +y (its right is +x)."""


@dataclass(frozen=True)
class FieldGrid:
    """A field on a top-down grid around a reference at the origin.

    Attributes
    ----------
    x, y : ndarray of shape (n,)
        Grid coordinates, metres (+x the viewer's right, +y away from the viewer).
    values : ndarray of shape (n, n)
        ``values[iy, ix]``.
    reference_extents : ndarray of shape (3,)
        The reference box drawn at the origin, axis-aligned.
    """

    x: np.ndarray
    y: np.ndarray
    values: np.ndarray
    reference_extents: np.ndarray


def reference_at_origin(extents: np.ndarray, elevation: float) -> Boxes:
    """One axis-aligned box of the given extents (3,) at the origin, its centre at ``elevation``."""
    centre = np.array([[0.0, 0.0, elevation]])
    return Boxes(centre, yaw_rotation(0.0)[None], np.asarray(extents, dtype=float)[None])


def grid_targets(
    extents: np.ndarray, elevation: float, half_width: float, resolution: int
) -> tuple[np.ndarray, Boxes]:
    """Axis-aligned boxes of the given extents at every point of a square top-down grid.

    Returns
    -------
    xs : ndarray of shape (resolution,)
        The grid's coordinates along x and along y.
    boxes : Boxes of resolution**2 boxes
        Row-major over ``(y, x)``.
    """
    if not (np.isfinite(half_width) and half_width > 0):
        raise ParameterError(
            "half_width", f"must be a positive number of metres; got {half_width!r}"
        )
    if not (isinstance(resolution, int) and 2 <= resolution <= 2001):
        raise ParameterError("resolution", f"must be an integer from 2 to 2001; got {resolution!r}")
    xs = np.linspace(-half_width, half_width, resolution)
    gx, gy = np.meshgrid(xs, xs)
    count = gx.size
    centres = np.column_stack([gx.ravel(), gy.ravel(), np.full(count, elevation)])
    boxes = Boxes(
        centres, np.broadcast_to(np.eye(3), (count, 3, 3)), np.tile(np.asarray(extents), (count, 1))
    )
    return xs, boxes
