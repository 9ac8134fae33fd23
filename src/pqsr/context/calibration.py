"""How far context re-weighs one detector: the choice of ``(tau, beta)`` for re-ranking.

Re-ranking (:meth:`pqsr.models.base.SceneModel.rerank`) gives ``softmax(tau log P + beta L)``,
``L`` the context's log-ratio, capped so that no class the detector all but rules out rises
above its answer (:func:`pqsr.context.robust.keep_ruled_out_below`). Calibration chooses the
pair on labelled objects with the detector's outputs, in two steps:

The reference
    The uncalibrated default, ``(1, default weight)``. Scaling both terms by ``c``,
    ``(c, c * beta)``, changes how sharp the answer is and none of the answers; these pairs
    always qualify.
A different answer
    A pair of the grid that answers otherwise (the detector alone, ``(1, 0)``, among them)
    qualifies only when, on these objects, it puts right more of the reference's errors than
    it gets wrong of its right answers by more than ``z`` standard errors of that difference
    (``wins - losses > z sqrt(wins + losses)``, the paired sign test's normal form), ``z`` the
    one-sided normal quantile of :data:`FAMILY_ERROR` shared among the grid's pairs
    (Bonferroni: with the 63 pairs of the default grids, ``z = 3.16``). The best of 63 pairs
    beats the reference on the calibration objects by chance alone, and calibration objects
    are rarely the scenes the model will meet (the study of a family of detectors calibrates
    on the training desks, their context cross-fitted by models of half the desks, which
    trust context less than the full model and so ask for too much of it, or for none); a
    pair that wins by that much holds on the next desk more often than not. Where the
    objects' desks are known, the choice is also cross-validated: made without each desk in
    turn and judged on that desk, it must put right more than it overrules there by more than
    1.64 standard errors (one test, 5 %), or the answers stay the reference's. A pair that
    wins on the pooled desks because a few of them are alike, and loses on the others, is
    then seen for what it is.

Among the qualifying pairs, the one of smallest log-loss, measured against targets that leave
``1 / (n + 2)`` of each of the ``n`` objects' weight to the other classes (Laplace's rule of
succession for an error rate: a few objects all answered right do not make the answers
certain). So on the calibration objects the choice never gets fewer right than the default,
and where it keeps the default's answers it keeps them on every scene.

``L`` must be what the model will say on scenes it was not trained on. A user calibrates on
held-out scenes; :func:`pqsr.evaluation.runs.calibrate_cross_fitted` gets such ``L`` on the
training desks themselves, each half's from a model fitted on the other half.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import numpy as np

from .robust import keep_ruled_out_below

TAU_GRID = (0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0, 10.0, 20.0)
"""Candidate exponents of the detector's distribution."""
BETA_GRID = (0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0)
"""Candidate weights of the context."""
FAMILY_ERROR = 0.05
"""The chance, over the whole grid, of taking a pair that answers otherwise for one that is no
better than the reference (:func:`significance`)."""


def significance(n_pairs: int, family_error: float = FAMILY_ERROR) -> float:
    """Standard errors by which one of ``n_pairs`` pairs must beat the reference: the
    one-sided normal quantile of ``family_error / n_pairs`` (Bonferroni).

    Examples
    --------
    >>> round(significance(63), 2)
    3.16
    """
    from scipy.stats import norm

    return float(norm.isf(family_error / max(1, n_pairs)))


def choose_weights(
    log_p: np.ndarray,
    ratio: np.ndarray,
    y: np.ndarray,
    default_beta: float,
    tau_grid: Sequence[float] = TAU_GRID,
    beta_grid: Sequence[float] = BETA_GRID,
    z: float | None = None,
    groups: np.ndarray | None = None,
) -> dict[str, Any]:
    """The calibrated ``(tau, beta)`` for one detector.

    Parameters
    ----------
    log_p : ndarray of shape (n, C)
        Log of the detector's (normalised) distributions, one row per labelled object.
    ratio : ndarray of shape (n, C)
        The context's log-ratio ``L`` for each object.
    y : ndarray of int, shape (n,)
        True class indices, all in ``[0, C)``.
    default_beta : float
        The model's own context weight (the uncalibrated default, ``tau = 1``).
    tau_grid, beta_grid : sequence of float
        Must hold ``tau = 1`` and ``beta = 0``.
    z : float, optional
        Standard errors by which a pair that answers otherwise must beat the reference; by
        default :func:`significance` of the grid's pairs.
    groups : ndarray of shape (n,), optional
        Each object's desk. A choice that answers otherwise is then kept only when the
        choice made without each desk in turn, judged on that desk, puts right more of the
        reference's errors there than it gets wrong of its right answers, by more than
        :func:`significance` of one test: calibration itself cross-validated, since a change
        that the calibration desks call for and a new desk does not is what it costs.

    Returns
    -------
    dict
        ``{"tau", "beta", "log_loss", "log_loss_detector", "log_loss_uncalibrated",
        "n_objects"}``; log-losses are means in nats.

    Raises
    ------
    ValueError
        No objects, shapes that disagree, a label outside the classes, or grids without the
        detector alone.
    """
    log_p, ratio, y = np.asarray(log_p, float), np.asarray(ratio, float), np.asarray(y, int)
    if log_p.ndim != 2 or log_p.shape != ratio.shape or y.shape != (len(log_p),):
        raise ValueError("log_p and ratio must be (n, C) and y (n,)")
    if not len(y):
        raise ValueError("no labelled objects to calibrate on")
    if np.any((y < 0) | (y >= log_p.shape[1])):
        raise ValueError("a label is outside the classes")
    if 1.0 not in tau_grid or 0.0 not in beta_grid:
        raise ValueError("the grids must hold tau = 1 and beta = 0 (the detector alone)")
    if groups is not None and np.shape(groups) != y.shape:
        raise ValueError("groups must be (n,), one per object")
    rows = np.arange(len(y))
    P = np.exp(log_p)

    def logits_of(tau: float, beta: float) -> np.ndarray:
        unary = tau * log_p
        capped = keep_ruled_out_below(unary, beta * ratio, P)  # as rerank does
        return cast("np.ndarray", unary + capped)

    def log_after(tau: float, beta: float) -> np.ndarray:
        logits = logits_of(tau, beta)
        logits -= logits.max(axis=1, keepdims=True)
        return cast("np.ndarray", logits - np.log(np.exp(logits).sum(axis=1, keepdims=True)))

    # The choice's loss: the log-loss against targets that keep 1 / (n + 2) of each object's
    # weight for the other classes (Laplace's rule for an error rate seen in none of n
    # objects). On objects all answered right, the plain log-loss falls for ever as the
    # answers are sharpened, and a handful of objects would choose tau = 20. Per pair, each
    # object's log-probability of its class and the sum of the others' (the loss of any
    # subset of the objects is a sum of those), and its answers.
    n_classes = log_p.shape[1]
    reference = (1.0, float(default_beta))
    answers = np.argmax(logits_of(*reference), axis=1)
    kept = answers == y
    scaled = {(float(c), float(c) * reference[1]) for c in tau_grid}
    grid = {(float(t), float(b)) for t in tau_grid for b in beta_grid}
    pairs = sorted(grid | scaled)
    z = significance(len(grid)) if z is None else float(z)
    own, others, given = [], [], []
    for tau, beta in pairs:
        after = log_after(tau, beta)
        own.append(after[rows, y])
        others.append(after.sum(axis=1) - own[-1])
        given.append(np.argmax(after, axis=1))
    own_a, others_a, given_a = np.array(own), np.array(others), np.array(given)  # (pairs, n)
    right_a = given_a == y
    wins_a, losses_a = ~kept & right_a, kept & ~right_a
    # The sharper copies of the reference answer as it does whatever the objects.
    sharper = np.array([pair in scaled for pair in pairs])

    def choose(among: np.ndarray, keeping_only: bool = False) -> int:
        """The pair chosen on the objects ``among`` (boolean, (n,))."""
        n = int(among.sum())
        smooth = 1.0 / (n + 2)
        share = smooth / max(1, n_classes - 1)
        losses = -((1.0 - smooth) * own_a[:, among].sum(1) + share * others_a[:, among].sum(1))
        wins, lost = wins_a[:, among].sum(1), losses_a[:, among].sum(1)
        keeps = sharper | ~np.any(given_a[:, among] != answers[among], axis=1)
        qualifies = keeps | (wins - lost > z * np.sqrt(wins + lost))
        if keeping_only:
            qualifies &= keeps
        candidates = np.flatnonzero(qualifies)
        best_loss = losses[candidates].min()
        return int(candidates[np.flatnonzero(losses[candidates] <= best_loss + 1e-12 * n)[0]])

    everything = np.ones(len(y), dtype=bool)
    chosen = choose(everything)
    if groups is not None and not (sharper[chosen] or np.all(given_a[chosen] == answers)):
        # The choice made without each group in turn, judged on that group: calibration
        # itself, cross-validated. A change of answers is kept only when, so judged, it wins
        # by more than the one-sided 5 % normal quantile of standard errors.
        won = lost = 0
        for g in np.unique(groups):
            held = groups == g
            if held.all():
                continue
            j = choose(~held)
            won += int(wins_a[j, held].sum())
            lost += int(losses_a[j, held].sum())
        if won - lost <= significance(1) * np.sqrt(won + lost):
            chosen = choose(everything, keeping_only=True)
    tau, beta = pairs[chosen]
    return {  # the plain log-losses, read from the pairs' computed log-probabilities
        "tau": tau,
        "beta": beta,
        "log_loss": float(-np.mean(own_a[chosen])),
        "log_loss_detector": float(-np.mean(log_p[rows, y])),
        "log_loss_uncalibrated": float(-np.mean(own_a[pairs.index(reference)])),
        "n_objects": len(y),
    }
