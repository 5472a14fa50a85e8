"""Wald's two-sided SPRT: thresholds, decisions, error rates on synthetic data."""
import math

import numpy as np
import pytest

from ftc_service.core import sprt


def test_wald_thresholds():
    lo, hi = sprt.thresholds(0.01, 0.05)
    assert lo == pytest.approx(math.log(0.05 / 0.99))
    assert hi == pytest.approx(math.log(0.95 / 0.01))
    with pytest.raises(ValueError):
        sprt.thresholds(0.6, 0.5)


def test_decides_h1_at_upper_and_restarts():
    p = sprt.SprtParams(alpha=0.01, beta=0.01, shift=np.array([1.0]))
    st = sprt.init(1, 1)
    fired_at = None
    for k in range(50):
        st, alarm, _, _ = sprt.update(p, st, np.array([[2.0]]))
        if alarm[0, 0]:
            fired_at = k
            break
    # each sample adds 1*(2-0.5) = 1.5; ln(0.99/0.01) = 4.595 -> fires on the 4th sample
    assert fired_at == 3
    assert np.all(st == 0.0)                     # restart after the alarm


def test_negative_shift_fires_two_sided():
    p = sprt.SprtParams(alpha=0.01, beta=0.01, shift=np.array([1.0]))
    st = sprt.init(1, 1)
    alarms = 0
    for _ in range(10):
        st, alarm, _, _ = sprt.update(p, st, np.array([[-2.0]]))
        alarms += int(alarm[0, 0])
    assert alarms >= 2


def test_accepts_h0_at_lower_and_restarts():
    p = sprt.SprtParams(alpha=0.01, beta=0.01, shift=np.array([10.0]))
    st = sprt.init(1, 1) + 1.0
    st, alarm, accept, _ = sprt.update(p, st, np.array([[0.0]]))   # both sides drop by 50
    assert not alarm[0, 0]
    assert accept[0, 0]
    assert np.all(st == 0.0)


@pytest.mark.parametrize("alpha,beta,M", [(0.05, 0.05, 1.0), (0.01, 0.1, 1.5)])
def test_error_rates_on_synthetic_data(alpha, beta, M):
    """Run many independent one-shot tests (stop at the first decision): Wald's bounds hold."""
    rng = np.random.default_rng(1)
    lo, hi = sprt.thresholds(alpha, beta)
    n = 20000

    def run(mean):
        S = np.zeros(n)
        decided = np.zeros(n, bool)
        h1 = np.zeros(n, bool)
        for _ in range(400):
            x = rng.normal(mean, 1.0, n)
            S = np.where(decided, S, S + M * (x - M / 2))
            up = ~decided & (S >= hi)
            dn = ~decided & (S <= lo)
            h1 |= up
            decided |= up | dn
        assert decided.mean() > 0.999
        return h1.mean()
    false_alarm = run(0.0)          # H0 true
    miss = 1 - run(M)               # H1 true
    # Wald: alpha' <= alpha / (1 - beta), beta' <= beta / (1 - alpha)
    assert false_alarm <= alpha / (1 - beta) * 1.15
    assert miss <= beta / (1 - alpha) * 1.15
    assert false_alarm > alpha * 0.2           # not trivially zero: the test is live


def test_update_matches_pure_formula_per_side():
    rng = np.random.default_rng(2)
    p = sprt.SprtParams(alpha=1e-6, beta=1e-3, shift=np.array([[3.0], [3.0]]))  # per channel
    st = sprt.init(4, 2)
    eta = rng.normal(size=(4, 2)) * 0.5
    new, alarm, _, llr = sprt.update(p, st, eta)
    pos = 3.0 * (eta - 1.5)
    neg = 3.0 * (-eta - 1.5)
    lo, hi = sprt.thresholds(1e-6, 1e-3)
    exp_pos = np.where((pos <= lo) | (pos >= hi), 0.0, pos)
    exp_neg = np.where((neg <= lo) | (neg >= hi), 0.0, neg)
    assert np.allclose(new[..., 0, 0], exp_pos) and np.allclose(new[..., 0, 1], exp_neg)
    assert np.allclose(llr, np.maximum(pos, neg))          # reported before the restart
    inactive = np.array([True, False, True, False])
    new2, alarm2, _, _ = sprt.update(p, st + 1.0, np.full((4, 2), 50.0), inactive)
    assert np.all(new2[~inactive] == 1.0) and not alarm2[~inactive].any()
    assert alarm2[inactive].all()


def test_several_shifts_run_side_by_side():
    """A small shift accumulates a small mean change the large one never sees."""
    p = sprt.SprtParams(alpha=1e-9, beta=1e-3, shift=np.array([8.0, 1.0]))
    big_only = sprt.SprtParams(alpha=1e-9, beta=1e-3, shift=np.array([8.0]))
    assert p.n_shifts == 2
    st = sprt.init(1, 1, 2)
    st1 = sprt.init(1, 1, 1)
    fired = fired_big = None
    for k in range(200):
        eta = np.array([[2.0]])                  # a steady 2-sigma shift
        st, a, _, _ = sprt.update(p, st, eta)
        st1, a1, _, _ = sprt.update(big_only, st1, eta)
        if a[0, 0] and fired is None:
            fired = k
        if a1[0, 0] and fired_big is None:
            fired_big = k
    # M = 1: each sample adds 1 * (2 - 0.5) = 1.5 nats; ln((1-1e-3)/1e-9) = 20.7 -> 14th sample
    assert fired == 13
    assert fired_big is None                     # M = 8: 8 * (2 - 4) < 0, never
