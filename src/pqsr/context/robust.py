"""A detector-independent context that holds behind whoever's detector it sits behind.

Context re-ranks another detector's distribution ``P`` as independent evidence,
``softmax(log P + beta * L)`` with ``L = log Q(k | context) - log prior(k)``
(:meth:`pqsr.models.base.SceneModel.rerank`). Two things decide whether that helps a detector
the model has never seen:

How wrong the neighbours are
    ``Q`` reads each neighbour as the detector's most likely class. Fitted only on neighbours
    labelled by the model's own, good, perception, ``Q`` trusts them as much as that
    perception deserves, and one wrong neighbour behind a poorer detector moves every object
    near it. So the context is fitted on copies of the training objects: one with the
    neighbours as the model's own perception (fitted without their desk) labels them, and one
    for each rate of :data:`NEIGHBOUR_ERRORS` at which the true labels are made wrong
    (:func:`noisy_labels`), as one augments data with the noise to be met.
How far context may move an answer
    ``beta`` and the floor on ``Q`` (which bounds ``L`` from below) are chosen on the
    out-of-desk ``Q`` of those copies, re-ranking simulated detectors of a family: right on a
    share ``a`` of the objects (the copy with neighbours mislabelled at ``1 - a``), as
    confident when wrong as when right, at each confidence of :data:`CONFIDENCES`. The pair
    chosen is the one of smallest mean log-loss among those that, for *every* detector of the
    family, lose no accuracy (at most :data:`ACCURACY_SLACK`) and no log-loss; ``beta = 0``
    (the detector alone) always qualifies, so the default never does worse on the training
    desks than the detector alone.
Which classes context may raise
    None the detector all but rules out (:func:`keep_ruled_out_below`): context re-ranks a
    detector's hypotheses and makes no new ones, however sure it is.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import cast

import numpy as np

NEIGHBOUR_ERRORS = (0.2, 0.4)
"""Rates at which training neighbours are mislabelled, one copy of the training objects each,
besides the copy labelled by the model's own perception."""

PERCEPTION_ACCURACY = 0.95
"""The accuracy of the detectors paired with the copy labelled by the model's perception."""

CONFIDENCES = (0.5, 0.6, 0.8, 0.9, 0.99)
"""Confidences ``p`` of the simulated detectors the default weight must hold behind."""

ACCURACY_SLACK = 0.002
"""Accuracy a re-ranking may lose against the detector alone and still count as holding."""


RULED_OUT = 0.01
"""A class the detector gives less than this is one context may not raise above the
detector's most likely class (:func:`keep_ruled_out_below`)."""


def keep_ruled_out_below(unary: np.ndarray, context: np.ndarray, P: np.ndarray) -> np.ndarray:
    """The context term, capped so that no class ``P`` all but rules out (below
    :data:`RULED_OUT`) ends above the class ``P`` finds most likely.

    Context re-ranks the detector's hypotheses; it does not make new ones. A context model
    meets scenes unlike its training desks (a crowded real table, a segment that is half an
    object) and is then confident where it has no ground to be; a detector that gives a class
    under 1 % has looked at the object and all but excluded it.

    Parameters
    ----------
    unary : ndarray of shape (k, C)
        The detector's term (``tau * log P``).
    context : ndarray of shape (k, C)
        The context's term (``beta * L``).
    P : ndarray of shape (k, C)
        The detector's distributions, rows normalised.

    Returns
    -------
    ndarray of shape (k, C)
        ``context`` where no ruled-out class would overtake; elsewhere lowered just enough.

    Examples
    --------
    >>> P = np.array([[0.98, 0.015, 0.005]])
    >>> after = keep_ruled_out_below(np.log(P), np.array([[0.0, 5.0, 9.0]]), P)
    >>> int(np.argmax(np.log(P) + after))  # the 0.015 class may win; the 0.005 one may not
    1
    """
    if not len(P):
        return context
    rows = np.arange(len(P))
    top = np.argmax(P, axis=1)
    ceiling = (unary[rows, top] + context[rows, top])[:, None] - unary - 1e-6
    ruled_out = P < RULED_OUT
    return np.where(ruled_out, np.minimum(context, ceiling), context)


def noisy_labels(
    labels: np.ndarray, fallback: np.ndarray, error: float, n_classes: int, rng: np.random.Generator
) -> np.ndarray:
    """Neighbour labels as a detector right on a share ``1 - error`` would give them.

    Parameters
    ----------
    labels : ndarray of int, shape (k,)
        True class indices, -1 where the object is of no class of the set.
    fallback : ndarray of int, shape (k,)
        The label to use where ``labels`` is -1 (the perception's most likely class).
    error : float
        Share of the objects given a wrong class, drawn uniformly from the others.
    n_classes : int
    rng : numpy.random.Generator

    Returns
    -------
    ndarray of int, shape (k,)

    Examples
    --------
    >>> noisy_labels(np.array([0, 1, -1]), np.array([0, 0, 2]), 0.0, 3, np.random.default_rng(0))
    array([0, 1, 2])
    """
    out = np.where(labels >= 0, labels, fallback).astype(int)
    if error <= 0 or n_classes < 2:
        return out
    wrong = (rng.random(len(out)) < error) & (labels >= 0)
    shift = rng.integers(1, n_classes, len(out))  # another class, uniformly
    return np.where(wrong, (out + shift) % n_classes, out)


def simulated_detector(
    y: np.ndarray, accuracy: float, p: float, n_classes: int, rng: np.random.Generator
) -> np.ndarray:
    """Distributions of a detector right on a share ``accuracy``, its answer at ``p`` and the
    rest spread evenly, wrong answers uniform over the other classes: shape (n, C)."""
    wrong = rng.random(len(y)) >= accuracy
    answers = np.where(wrong, (y + rng.integers(1, n_classes, len(y))) % n_classes, y)
    P = np.full((len(y), n_classes), (1.0 - p) / (n_classes - 1))
    P[np.arange(len(y)), answers] = p
    return P


def _softmax_log(log_p: np.ndarray) -> np.ndarray:
    z = log_p - log_p.max(axis=1, keepdims=True)
    e = np.exp(z)
    return cast("np.ndarray", e / e.sum(axis=1, keepdims=True))


def choose_robust_weight(
    log_ratios: Sequence[dict[float, np.ndarray]],
    labels: Sequence[np.ndarray],
    accuracies: Sequence[float],
    betas: Sequence[float],
    confidences: Sequence[float] = CONFIDENCES,
    seed: int = 0,
) -> tuple[float, float, dict[str, float]]:
    """The ``(beta, floor)`` that holds behind every detector of the family (see the module).

    Parameters
    ----------
    log_ratios : sequence of dict of floor to ndarray of shape (n_i, C)
        For each copy of the training objects (neighbours mislabelled at one rate), the
        out-of-desk context term ``L`` at each candidate floor.
    labels : sequence of ndarray of int, shape (n_i,)
        The objects' true classes, per copy.
    accuracies : sequence of float
        The accuracy of the detectors paired with each copy.
    betas : sequence of float
        Candidate weights (0 among them).
    confidences : sequence of float
    seed : int

    Returns
    -------
    beta, floor : float
    figures : dict
        ``mean_log_loss_before`` and ``mean_log_loss_after`` over the family, and
        ``worst_accuracy_change`` (the smallest accuracy gain over the family) of the choice.
    """
    if 0.0 not in betas:
        raise ValueError("the weights must include 0 (the detector alone)")
    n_classes = next(iter(log_ratios[0].values())).shape[1]
    rng = np.random.default_rng(seed)
    # The detectors' own distributions and what they score alone, drawn once, shared by
    # every candidate: (log P, P, accuracy alone, log-loss alone) for each copy and confidence.
    draws = []
    for y, a in zip(labels, accuracies, strict=True):
        rows = np.arange(len(y))
        per_copy = []
        for p in confidences:
            log_p = np.log(simulated_detector(y, a, p, n_classes, rng))
            P = np.exp(log_p)
            accuracy = float(np.mean(np.argmax(P, axis=1) == y))
            per_copy.append((log_p, P, accuracy, float(-np.mean(log_p[rows, y]))))
        draws.append(per_copy)
    mean_before = float(np.mean([d[3] for per_copy in draws for d in per_copy]))
    floors = sorted(log_ratios[0], reverse=True)  # most cautious first
    best: tuple[float, float, float, dict[str, float]] | None = None
    for floor in floors:
        for beta in sorted(betas):
            holds, losses, worst = True, [], np.inf
            for ratios, y, per_copy in zip(log_ratios, labels, draws, strict=True):
                rows = np.arange(len(y))
                L = ratios[floor]
                for log_p, P, acc_before, loss_before in per_copy:
                    after = _softmax_log(log_p + keep_ruled_out_below(log_p, beta * L, P))
                    acc_after = float(np.mean(np.argmax(after, axis=1) == y))
                    loss_after = float(-np.mean(np.log(np.maximum(after[rows, y], 1e-300))))
                    worst = min(worst, acc_after - acc_before)
                    if acc_after < acc_before - ACCURACY_SLACK or loss_after > loss_before + 1e-9:
                        holds = False
                    losses.append(loss_after)
            if not holds:
                continue
            mean = float(np.mean(losses))
            if best is None or mean < best[0] - 1e-9:
                figures = {
                    "mean_log_loss_before": mean_before,
                    "mean_log_loss_after": mean,
                    "worst_accuracy_change": float(worst),
                }
                best = (mean, beta, floor, figures)
    assert best is not None  # beta = 0 always holds
    return best[1], best[2], best[3]
