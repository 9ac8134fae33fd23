"""Calibration of context to a detector: the choice of (tau, beta), and cross-fitting it."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from conftest import synthetic_desks

from pqsr.context.calibration import choose_weights, significance
from pqsr.context.robust import keep_ruled_out_below
from pqsr.evaluation.runs import calibrate_cross_fitted, calibration_halves
from pqsr.evaluation.simulated_detectors import make_detector
from pqsr.models.registry import make_model
from pqsr.perception.front_ends import BoxObserver

# Two objects, two classes. Context pushes the first, rightly Class 0, towards Class 1.
LOG_P = np.log([[0.6, 0.4], [0.3, 0.7]])
RATIO = np.array([[0.0, math.log(2.0)], [0.0, 0.0]])
Y = np.array([0, 1])


def test_the_choice_by_hand():
    # Ten copies of each object: the default (1, 1) loses the ten first ones, the detector
    # alone has all right; 10 wins and no loss beat the 2.24 standard errors (sqrt 10) that
    # four pairs ask for, so the pairs that answer as the detector does qualify.
    log_p, ratio, y = np.repeat(LOG_P, 10, axis=0), np.repeat(RATIO, 10, axis=0), np.repeat(Y, 10)
    chosen = choose_weights(log_p, ratio, y, 1.0, tau_grid=(1.0, 2.0), beta_grid=(0.0, 1.0))
    # (1, 0): p = 0.6 and 0.7; (2, 0): 0.36 / 0.52 and 0.49 / 0.58; (2, 1): 0.36 / 0.68 and
    # 0.49 / 0.58. The choice's loss keeps 1/22 of each object's weight for the other class.
    right = {(1.0, 0.0): (0.6, 0.7), (2.0, 0.0): (0.36 / 0.52, 0.49 / 0.58)}
    right[2.0, 1.0] = (0.36 / 0.68, 0.49 / 0.58)
    e = 1 / 22

    def smoothed(p: tuple[float, float]) -> float:
        return -sum((1 - e) * math.log(q) + e * math.log(1 - q) for q in p) / 2

    best = min(right, key=lambda pair: smoothed(right[pair]))
    assert best == (2.0, 0.0) and (chosen["tau"], chosen["beta"]) == best
    plain = -(math.log(0.36 / 0.52) + math.log(0.49 / 0.58)) / 2
    assert chosen["log_loss"] == pytest.approx(plain, abs=1e-12)
    assert chosen["log_loss_detector"] == pytest.approx(-(math.log(0.6) + math.log(0.7)) / 2)
    default = -(math.log(0.6 / 1.4) + math.log(0.7)) / 2
    assert chosen["log_loss_uncalibrated"] == pytest.approx(default, abs=1e-12)
    assert chosen["n_objects"] == 20
    # The two objects alone: one win is no evidence, and the default is kept.
    alone = choose_weights(LOG_P, RATIO, Y, 1.0, tau_grid=(1.0, 2.0), beta_grid=(0.0, 1.0))
    assert (alone["tau"], alone["beta"]) == (1.0, 1.0)


def test_the_default_is_kept_when_it_is_best():
    # Context now pushes the first object the right way: the default gains, nothing beats it.
    towards = np.array([[math.log(2.0), 0.0], [0.0, 0.0]])
    chosen = choose_weights(LOG_P, towards, Y, 1.0, tau_grid=(1.0,), beta_grid=(0.0, 1.0))
    assert (chosen["tau"], chosen["beta"]) == (1.0, 1.0)
    assert chosen["log_loss"] == pytest.approx(chosen["log_loss_uncalibrated"], abs=1e-15)
    assert chosen["log_loss"] < chosen["log_loss_detector"]


def test_a_pair_that_answers_otherwise_must_win_clearly():
    # Both are Class 1; context puts the first right. The default is the detector alone.
    y = np.array([1, 1])
    grids = {"tau_grid": (1.0, 2.0), "beta_grid": (0.0, 1.0)}
    loss = {
        (1.0, 1.0): -(math.log(0.8 / 1.4) + math.log(0.7)) / 2,  # the first put right
        (2.0, 1.0): -(math.log(0.32 / 0.68) + math.log(0.49 / 0.58)) / 2,  # answers as (1, 0)
    }
    # One win and no loss is one standard error, short of the 2.24 that four pairs ask for
    # (0.05 / 4 one-sided), so (1, 1) does not qualify, and the sharper pair that keeps the
    # reference's answers is the best of the rest.
    chosen = choose_weights(LOG_P, RATIO, y, 0.0, **grids)
    assert (chosen["tau"], chosen["beta"]) == (2.0, 1.0)
    assert chosen["log_loss"] == pytest.approx(loss[2.0, 1.0], abs=1e-12)
    looser = choose_weights(LOG_P, RATIO, y, 0.0, z=0.5, **grids)
    assert (looser["tau"], looser["beta"]) == (1.0, 1.0)
    assert looser["log_loss"] == pytest.approx(loss[1.0, 1.0], abs=1e-12)


def test_a_change_of_answers_must_hold_on_the_desk_left_out():
    """Calibration cross-validated over desks: the choice made without each desk, judged on
    it. Copies of two objects, both Class 0: context pushes the first wrong (the detector
    alone, (1, 0), puts it right: a win over the default (1, 1)) and the second right (the
    detector alone loses it)."""
    log_p_one = np.log([[0.6, 0.4], [0.45, 0.55]])
    ratio_one = np.array([[0.0, math.log(2.0)], [math.log(2.0), 0.0]])
    grids = {"tau_grid": (1.0,), "beta_grid": (0.0, 1.0)}  # z = 1.96 for two pairs

    def choice(counts: list[tuple[int, int]]) -> tuple[float, float]:
        """Desk d holds counts[d] = (wins, losses) copies; the pair chosen by desk."""
        which = [i for won, lost in counts for i in [0] * won + [1] * lost]
        desks = np.array([d for d, (won, lost) in enumerate(counts) for _ in range(won + lost)])
        chosen = choose_weights(
            log_p_one[which],
            ratio_one[which],
            np.zeros(len(which), int),
            1.0,
            groups=desks,
            **grids,
        )
        return chosen["tau"], chosen["beta"]

    # Pooled, 10 wins and 1 loss: 9 > 1.96 sqrt(11) = 6.5, and (1, 0) is chosen.
    pooled = choose_weights(
        log_p_one[[0] * 10 + [1]], ratio_one[[0] * 10 + [1]], np.zeros(11, int), 1.0, **grids
    )
    assert (pooled["tau"], pooled["beta"]) == (1.0, 0.0)
    # The wins all on one desk, the loss on another: without desk 0 nothing qualifies and
    # desk 0 sees the default; without desk 1, (1, 0), which loses desk 1's one object.
    # Cross-validated, 0 wins and 1 loss: the default is kept.
    assert choice([(10, 0), (0, 1)]) == (1.0, 1.0)
    # Ten wins on each of two desks, the loss on a third: each desk left out sees (1, 0),
    # 20 wins and 1 loss, 19 > 1.645 sqrt(21) = 7.5: kept.
    assert choice([(10, 0), (10, 0), (0, 1)]) == (1.0, 0.0)
    with pytest.raises(ValueError, match="one per object"):
        choose_weights(LOG_P, RATIO, Y, 1.0, groups=np.zeros(3, int))


def test_the_bar_is_shared_among_the_pairs():
    # The one-sided normal quantiles of 0.05 / 4 and 0.05 / 63, from a normal table.
    assert significance(4) == pytest.approx(2.2414, abs=1e-4)
    assert significance(63) == pytest.approx(3.1582, abs=1e-4)
    assert significance(1) == pytest.approx(1.6449, abs=1e-4)


def test_sharpening_the_reference_keeps_every_answer():
    """``(c, c * beta)`` answers as ``(1, beta)`` does, the cap on ruled-out classes included."""
    rng = np.random.default_rng(4)
    P = rng.dirichlet(np.full(5, 0.3), size=300)  # many classes under 1 %
    ratio = rng.normal(0, 3, (300, 5))
    beta = 0.75

    def answers(tau: float, weight: float) -> np.ndarray:
        unary = tau * np.log(P)
        return np.argmax(unary + keep_ruled_out_below(unary, weight * ratio, P), axis=1)

    assert np.mean(P < 0.01) > 0.2
    for c in (0.5, 2.0, 20.0):
        np.testing.assert_array_equal(answers(c, c * beta), answers(1.0, beta))


def test_a_few_objects_all_right_do_not_make_the_answers_certain():
    # Five objects at 0.7 on the right one of three classes. The plain log-loss falls for ever
    # with tau; against targets of 1 - 1/7 (Laplace, five objects) it is least at tau = 1.5:
    # 0.7^1.5 / (0.7^1.5 + 2 * 0.15^1.5) = 0.834, the nearest of the grid to 6/7.
    log_p = np.log(np.tile([0.7, 0.15, 0.15], (5, 1)))
    chosen = choose_weights(log_p, np.zeros((5, 3)), np.zeros(5, int), 0.0, beta_grid=(0.0,))
    assert (chosen["tau"], chosen["beta"]) == (1.5, 0.0)
    p = 0.7**1.5 / (0.7**1.5 + 2 * 0.15**1.5)
    assert chosen["log_loss"] == pytest.approx(-math.log(p), abs=1e-12)  # the plain one, reported


def test_the_choice_refuses_what_it_cannot_use():
    with pytest.raises(ValueError, match="tau = 1 and beta = 0"):
        choose_weights(LOG_P, RATIO, Y, 1.0, tau_grid=(2.0,))
    with pytest.raises(ValueError, match="outside the classes"):
        choose_weights(LOG_P, RATIO, np.array([0, 2]), 1.0)
    with pytest.raises(ValueError, match=r"\(n, C\)"):
        choose_weights(LOG_P, RATIO[:1], Y, 1.0)
    with pytest.raises(ValueError, match="no labelled objects"):
        choose_weights(LOG_P[:0], RATIO[:0], Y[:0], 1.0)


@pytest.fixture(scope="module")
def desks():
    observer = BoxObserver()
    return [observer(s) for s in synthetic_desks(4, 2)]


@pytest.mark.parametrize("name", ["learned", "paper"])
def test_cross_fitted_calibration_reads_each_desk_from_a_model_without_it(desks, name):
    model = make_model(name).fit(desks)
    halves = calibration_halves(name, desks)
    assert len(halves) == 2
    groups = [{o.group for o in held} for _, held in halves]
    assert groups[0].isdisjoint(groups[1]) and groups[0] | groups[1] == {o.group for o in desks}
    detector = make_detector("a=0.6,p=0.6", desks)
    calibrated = copy.copy(model)
    chosen = calibrate_cross_fitted(calibrated, halves, detector, seed=3)
    assert chosen is calibrated.calibration_ and model.calibration_ is None
    assert chosen is not None
    assert chosen["n_objects"] == sum(int(o.scored.sum()) for o in desks)
    # The same as calibrating by hand on the halves' context, with the full model's default.
    by_hand = copy.copy(model)
    scenes, given, labels, context = [], [], [], []
    for half, held in halves:
        for o in held:
            scenes.append(o.scene)
            given.append(detector(o, 3))
            labels.append(np.where(o.scored, o.labels, -1))
            context.append(half.context_log_ratio(o.scene, given[-1]))
    owners = [o.group for _, held in halves for o in held]
    by_hand.calibrate(scenes, given, labels, context=context, desks=owners)
    assert by_hand.calibration_ == chosen
    own = copy.copy(model).calibrate(scenes, given, labels)  # the full model's own context
    assert own.calibration_ is not None
    assert own.calibration_["n_objects"] == chosen["n_objects"]
    with pytest.raises(ValueError, match="one desk per scene"):
        copy.copy(model).calibrate(scenes, given, labels, desks=owners[:-1])
    with pytest.raises(ValueError, match="one context log-ratio per scene"):
        copy.copy(model).calibrate(scenes, given, labels, context=context[:-1])
    with pytest.raises(ValueError, match="context log-ratio is not"):
        copy.copy(model).calibrate(scenes, given, labels, context=[c[:1] for c in context])
    assert calibrate_cross_fitted(copy.copy(model), [], detector) is None
    assert calibration_halves(name, [o for o in desks if o.group == desks[0].group]) == []
