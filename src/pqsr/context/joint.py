"""Labelling a whole scene at once: the labels that maximise a joint score.

A scene's score for labels ``L`` (one class per object) is

    S(L) = sum_i u_i(L_i) + sum_{i<j} W_ij(L_i, L_j)

with ``u`` each object's own log-score (its perception) and ``W`` a symmetric pairwise score
(what the model's spatial knowledge says of two objects of these classes standing as they
stand). Labelling each object alone takes ``argmax u_i``; labelling jointly searches ``L``:

``icm``
    Iterated conditional modes: from each object's own best class, every object in turn takes
    the class that is best given the others' current labels, until none changes. Each step
    raises ``S``; it stops at a local maximum.
``anneal``
    Simulated annealing (as Kunze et al. label a scene): single-object changes accepted with
    probability ``min(1, exp(dS / T))`` while the temperature ``T`` falls geometrically from
    ``T0`` to ``T1``; seeded; the best labels seen are polished by ``icm``.
``exact``
    Every labelling, for scenes of at most ``EXACT_LIMIT`` labellings (``C^k``); larger scenes
    are annealed (and :func:`label_scene` says so).

The local conditional ``softmax_c(u_i(c) + sum_j W_ij(c, L_j))`` at the labels found is each
object's distribution (its argmax is the joint label at a local maximum), for log-loss.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal, cast

import numpy as np

JointMethod = Literal["none", "icm", "anneal", "exact"]
JOINT_METHODS: tuple[str, ...] = ("none", "icm", "anneal", "exact")

EXACT_LIMIT = 200_000
"""Most labellings :func:`exact` enumerates (``C^k``; 6 classes: up to 6 objects)."""

T0, T1 = 2.0, 0.02
"""Start and end temperature of :func:`anneal`, in units of the score (log-probability)."""

SWEEPS = 200
"""Proposals per object in :func:`anneal`."""


def symmetric(pairwise: np.ndarray) -> np.ndarray:
    """``W_ij(a, b) + W_ji(b, a)`` with a zero diagonal: the score of each unordered pair once
    in each of its two cells. ``pairwise`` (k, k, C, C) holds ``[i, j, a, b]``."""
    both = pairwise + pairwise.transpose(1, 0, 3, 2)
    k = len(pairwise)
    both[np.arange(k), np.arange(k)] = 0.0
    return cast("np.ndarray", both)


def scene_score(labels: np.ndarray, unary: np.ndarray, pairwise: np.ndarray) -> float:
    """``S(L)`` of the module docstring, with ``pairwise`` as :func:`symmetric` returns it.

    Examples
    --------
    >>> u = np.log([[0.6, 0.4], [0.5, 0.5]])
    >>> W = np.zeros((2, 2, 2, 2)); W[0, 1, 1, 1] = W[1, 0, 1, 1] = 1.0
    >>> round(scene_score(np.array([1, 1]), u, W), 4)  # log 0.4 + log 0.5 + 1
    -0.6094
    """
    k = len(labels)
    rows = np.arange(k)
    pair = pairwise[rows[:, None], rows[None, :], labels[:, None], labels[None, :]]
    return float(unary[rows, labels].sum() + pair.sum() / 2)


def _field(labels: np.ndarray, pairwise: np.ndarray) -> np.ndarray:
    """``F[i, c] = sum_j W_ij(c, L_j)``: shape (k, C)."""
    k = len(labels)
    return pairwise[:, np.arange(k), :, labels].sum(axis=0) if k else np.zeros((0, 0))


def conditionals(labels: np.ndarray, unary: np.ndarray, pairwise: np.ndarray) -> np.ndarray:
    """Each object's local conditional distribution given the others' labels: (k, C)."""
    logits = unary + _field(labels, pairwise)
    logits -= logits.max(axis=1, keepdims=True)
    out = np.exp(logits)
    return cast("np.ndarray", out / out.sum(axis=1, keepdims=True))


def icm(unary: np.ndarray, pairwise: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
    """Iterated conditional modes (see the module docstring): labels, shape (k,)."""
    labels = np.argmax(unary, axis=1) if start is None else np.array(start, dtype=np.int64)
    k = len(labels)
    if k < 2:
        return labels
    field = _field(labels, pairwise)
    for _ in range(100 * k):  # every change raises S, so this ends; a bound all the same
        changed = False
        for i in range(k):
            best = int(np.argmax(unary[i] + field[i]))
            if best != labels[i] and unary[i, best] + field[i, best] > (
                unary[i, labels[i]] + field[i, labels[i]] + 1e-12
            ):
                field += pairwise[:, i, :, best] - pairwise[:, i, :, labels[i]]
                labels[i] = best
                changed = True
        if not changed:
            break
    return labels


def anneal(
    unary: np.ndarray,
    pairwise: np.ndarray,
    seed: int = 0,
    sweeps: int = SWEEPS,
    t0: float = T0,
    t1: float = T1,
) -> np.ndarray:
    """Simulated annealing (see the module docstring): labels, shape (k,)."""
    k, n_classes = unary.shape
    labels = np.argmax(unary, axis=1)
    if k < 2 or n_classes < 2:
        return cast("np.ndarray", labels)
    rng = np.random.default_rng(seed)
    steps = sweeps * k
    sites = rng.integers(0, k, steps)
    shifts = rng.integers(1, n_classes, steps)  # another class: (L + shift) mod C
    draws = np.log(rng.random(steps))
    temperatures = t0 * (t1 / t0) ** (np.arange(steps) / max(steps - 1, 1))
    field = _field(labels, pairwise)
    score = scene_score(labels, unary, pairwise)
    best_score, best = score, labels.copy()
    local = unary + field
    for step in range(steps):
        i = int(sites[step])
        old = int(labels[i])
        new = (old + int(shifts[step])) % n_classes
        gain = float(local[i, new] - local[i, old])
        if gain >= 0 or draws[step] < gain / temperatures[step]:
            change = pairwise[:, i, :, new] - pairwise[:, i, :, old]
            field += change
            local += change
            labels[i] = new
            score += gain
            if score > best_score + 1e-12:
                best_score, best = score, labels.copy()
    return icm(unary, pairwise, best)


def exact(unary: np.ndarray, pairwise: np.ndarray, chunk: int = 20_000) -> np.ndarray:
    """The best of every labelling (``C^k`` at most :data:`EXACT_LIMIT`): labels, (k,).

    Raises
    ------
    ValueError
        When the scene has more labellings than :data:`EXACT_LIMIT`.
    """
    k, n_classes = unary.shape
    total = n_classes**k
    if total > EXACT_LIMIT:
        raise ValueError(f"{total} labellings of {k} objects: more than {EXACT_LIMIT}")
    rows = np.arange(k)
    upper = np.triu(np.ones((k, k), dtype=bool), 1)
    first, second = np.nonzero(upper)
    best_score, best = -np.inf, np.argmax(unary, axis=1)
    for start in range(0, total, chunk):
        codes = np.arange(start, min(start + chunk, total))
        labels = (codes[:, None] // n_classes ** rows[None, ::-1]) % n_classes  # (m, k)
        score = unary[rows[None, :], labels].sum(axis=1)
        if len(first):
            score = score + pairwise[first, second, labels[:, first], labels[:, second]].sum(axis=1)
        top = int(np.argmax(score))
        if score[top] > best_score:
            best_score, best = float(score[top]), labels[top].copy()
    return cast("np.ndarray", best)


def label_scene(
    unary: np.ndarray, pairwise: np.ndarray, method: str, seed: int = 0
) -> tuple[np.ndarray, str]:
    """Joint labels of one scene by ``method`` (``none``, ``icm``, ``anneal``, ``exact``).

    Parameters
    ----------
    unary : ndarray of shape (k, C)
        Each object's own log-score.
    pairwise : ndarray of shape (k, k, C, C)
        ``[i, j, a, b]``, as :func:`symmetric` returns it.
    method : str
    seed : int
        Seeds ``anneal``.

    Returns
    -------
    labels : ndarray of int, shape (k,)
    used : str
        The method that ran (``exact`` anneals a scene with too many labellings).
    """
    if method not in JOINT_METHODS:
        raise ValueError(f"unknown joint labelling {method!r}; choose from {JOINT_METHODS}")
    if method == "none" or len(unary) == 0:
        return np.argmax(unary, axis=1) if len(unary) else np.zeros(0, np.int64), "none"
    if method == "exact" and unary.shape[1] ** len(unary) <= EXACT_LIMIT:
        return exact(unary, pairwise), "exact"
    if method == "icm":
        return icm(unary, pairwise), "icm"
    return anneal(unary, pairwise, seed), "anneal"


LOCAL_SWEEPS = 20
"""Proposals per object of :func:`anneal_local`, and most sweeps of :func:`icm_local`."""

LOCAL_EXACT_LIMIT = 1296
"""Most labellings :func:`label_scene_local` enumerates (each costs one context call)."""


def icm_local(
    unary: np.ndarray,
    local: Callable[[np.ndarray], np.ndarray],
    start: np.ndarray | None = None,
) -> np.ndarray:
    """ICM for a model whose context is a function of the others' labels: ``local(L)`` gives
    every object's context (k, C) given the labels of the others (an object's own label does
    not enter its own row). From ``start`` (each object's own best class), each object in
    turn takes its best class given the others, for at most :data:`LOCAL_SWEEPS` sweeps."""
    labels = np.argmax(unary, axis=1) if start is None else np.array(start, dtype=np.int64)
    scores = unary + local(labels)
    for _ in range(LOCAL_SWEEPS):
        changed = False
        for i in range(len(labels)):
            best = int(np.argmax(scores[i]))
            if best != labels[i] and scores[i, best] > scores[i, labels[i]] + 1e-12:
                labels[i] = best
                scores = unary + local(labels)
                changed = True
        if not changed:
            break
    return labels


def anneal_local(
    unary: np.ndarray, local: Callable[[np.ndarray], np.ndarray], seed: int = 0
) -> np.ndarray:
    """Annealed Gibbs sampling for such a model: each proposal draws an object's class from
    its conditional at temperature ``T`` (falling from ``T0`` to ``T1``); the labels of the
    best score seen (:func:`local_score`) are polished by :func:`icm_local`."""
    k, n_classes = unary.shape
    labels = np.argmax(unary, axis=1)
    if k < 2:
        return cast("np.ndarray", labels)
    rng = np.random.default_rng(seed)
    steps = LOCAL_SWEEPS * k
    temperatures = T0 * (T1 / T0) ** (np.arange(steps) / max(steps - 1, 1))
    context = local(labels)
    scores = unary + context
    best_score, best = local_score(labels, unary, context), labels.copy()
    for step in range(steps):
        i = int(rng.integers(k))
        logits = scores[i] / temperatures[step]
        p = np.exp(logits - logits.max())
        new = int(rng.choice(n_classes, p=p / p.sum()))
        if new != labels[i]:
            labels[i] = new
            context = local(labels)
            scores = unary + context
            score = local_score(labels, unary, context)
            if score > best_score + 1e-12:
                best_score, best = score, labels.copy()
    return icm_local(unary, local, best)


def local_score(labels: np.ndarray, unary: np.ndarray, context: np.ndarray) -> float:
    """``sum_i u_i(L_i) + 1/2 sum_i c_i(L)(L_i)``, the context ``c = local(L)`` at the labels:
    for a context that sums symmetric pair terms, :func:`scene_score` (each pair is in two
    objects' contexts)."""
    rows = np.arange(len(labels))
    return float(unary[rows, labels].sum() + 0.5 * context[rows, labels].sum())


def label_scene_local(
    unary: np.ndarray, local: Callable[[np.ndarray], np.ndarray], method: str, seed: int = 0
) -> tuple[np.ndarray, str]:
    """:func:`label_scene` for a model whose context is a function of the others' labels
    (see :func:`icm_local`); ``exact`` maximises :func:`local_score` over every labelling of
    scenes of at most :data:`LOCAL_EXACT_LIMIT` labellings, larger ones are annealed."""
    if method not in JOINT_METHODS:
        raise ValueError(f"unknown joint labelling {method!r}; choose from {JOINT_METHODS}")
    k = len(unary)
    if method == "none" or k == 0:
        return np.argmax(unary, axis=1) if k else np.zeros(0, np.int64), "none"
    n_classes = unary.shape[1]
    if method == "exact" and n_classes**k <= LOCAL_EXACT_LIMIT:
        rows = np.arange(k)
        every = (np.arange(n_classes**k)[:, None] // n_classes ** rows[None, ::-1]) % n_classes
        scores = [local_score(labels, unary, local(labels)) for labels in every]
        return every[int(np.argmax(scores))].copy(), "exact"
    if method == "icm":
        return icm_local(unary, local), "icm"
    return anneal_local(unary, local, seed), "anneal"
