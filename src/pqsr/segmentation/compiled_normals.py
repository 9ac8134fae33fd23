"""The closed-form normals of :func:`pqsr.segmentation.surfaces.symmetric_least_eigenvectors`
as two compiled loops around numpy's arc cosine and cosine.

Each pixel's normal is the least eigenvector of its window's 3 x 3 covariance, in closed
form: the least eigenvalue from the characteristic cubic's trigonometric solution, then the
longest cross product of two rows of the matrix less that eigenvalue. numpy makes some sixty
whole-array passes of it. :func:`cubic_terms` computes the cubic's terms pixel by pixel, and
:func:`least_vectors` the eigenvector from the eigenvalue, in the same arithmetic and order,
so the same normals bit for bit; the arc cosine and cosine between them stay numpy's, whose
vector instructions a loop calling the C library's functions one pixel at a time does not
match. numba compiles both where installed (the ``fast`` extra), and :data:`CUBIC_TERMS` and
:data:`LEAST_VECTORS` take them once a process has solved about four times numba's load's
worth of windows in numpy (:mod:`pqsr.core.compiled`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..core.compiled import CompiledLoop


def cubic_terms(
    a00: np.ndarray,
    a11: np.ndarray,
    a22: np.ndarray,
    a01: np.ndarray,
    a02: np.ndarray,
    a12: np.ndarray,
    q: np.ndarray,
    p: np.ndarray,
    r: np.ndarray,
) -> None:
    """Write each matrix's mean eigenvalue ``q``, the spread ``p`` of its eigenvalues and the
    cosine ``r`` of three times the least one's angle (before clipping to [-1, 1]).

    Parameters
    ----------
    a00, a11, a22, a01, a02, a12 : ndarray of shape (n,)
        The symmetric matrices' six distinct entries.
    q, p, r : ndarray of shape (n,)
        Written.
    """
    for k in range(a00.shape[0]):
        x00, x11, x22, x01, x02, x12 = a00[k], a11[k], a22[k], a01[k], a02[k], a12[k]
        mean = (x00 + x11 + x22) / 3.0
        off = x01 * x01 + x02 * x02 + x12 * x12
        b00, b11, b22 = x00 - mean, x11 - mean, x22 - mean
        spread = np.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * off) / 6.0)
        det = (b11 * b22 - x12 * x12) * b00
        det -= (x01 * b22 - x12 * x02) * x01
        det += (x01 * x12 - b11 * x02) * x02
        q[k], p[k] = mean, spread
        r[k] = det / (spread * spread * spread * 2.0)


def least_vectors(
    a00: np.ndarray,
    a11: np.ndarray,
    a22: np.ndarray,
    a01: np.ndarray,
    a02: np.ndarray,
    a12: np.ndarray,
    q: np.ndarray,
    p: np.ndarray,
    cosine: np.ndarray,
    out: np.ndarray,
) -> None:
    """Write each matrix's least eigenvector, ``q + 2 p cosine`` its eigenvalue: the longest
    cross product of two rows of the matrix less it (the first of equal ones), unit length.

    Parameters
    ----------
    a00, a11, a22, a01, a02, a12, q, p, cosine : ndarray of shape (n,)
    out : ndarray of shape (3, n)
        Written, one component a row; NaN where the entries are.
    """
    for k in range(a00.shape[0]):
        x01, x02, x12 = a01[k], a02[k], a12[k]
        least = q[k] + cosine[k] * (2.0 * p[k])
        d0, d1, d2 = a00[k] - least, a11[k] - least, a22[k] - least
        c00, c01, c02 = x01 * x12 - x02 * d1, x02 * x01 - d0 * x12, d0 * d1 - x01 * x01
        c10, c11, c12 = x01 * d2 - x02 * x12, x02 * x02 - d0 * d2, d0 * x12 - x01 * x02
        c20, c21, c22 = d1 * d2 - x12 * x12, x12 * x02 - x01 * d2, x01 * x12 - d1 * x02
        l0 = np.sqrt(c00 * c00 + c01 * c01 + c02 * c02)
        l1 = np.sqrt(c10 * c10 + c11 * c11 + c12 * c12)
        l2 = np.sqrt(c20 * c20 + c21 * c21 + c22 * c22)
        if l0 >= l1 and l0 >= l2:
            out[0, k], out[1, k], out[2, k] = c00 / l0, c01 / l0, c02 / l0
        elif l1 >= l2:
            out[0, k], out[1, k], out[2, k] = c10 / l1, c11 / l1, c12 / l1
        else:  # NaN lengths too, as numpy's choice falls
            out[0, k], out[1, k], out[2, k] = c20 / l2, c21 / l2, c22 / l2


CubicLoop = Callable[..., None]  # nine arrays
VectorsLoop = Callable[..., None]  # ten arrays

BREAK_EVEN_WINDOWS = 2**26
"""Windows whose normal numpy solves before the compiled loops are taken: about four times
numba's import and the cached loops' load in numpy's time a window (some sixty passes, about
50 ns), several hundred Kinect frames."""

CUBIC_TERMS: CompiledLoop[CubicLoop] = CompiledLoop(cubic_terms, BREAK_EVEN_WINDOWS)
""":func:`cubic_terms` and the rule that takes it (:class:`pqsr.core.compiled.CompiledLoop`)."""

LEAST_VECTORS: CompiledLoop[VectorsLoop] = CompiledLoop(least_vectors, BREAK_EVEN_WINDOWS)
""":func:`least_vectors` and the rule that takes it, counted with :data:`CUBIC_TERMS`."""
