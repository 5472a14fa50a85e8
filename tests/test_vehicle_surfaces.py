"""Unit tests of the shared surface / fault model (aerosonde.surfaces): limits, rate limit, every
fault shape, the one definition of stuck, batching and call splitting."""
from __future__ import annotations

import numpy as np
import pytest

from aerosonde.surfaces import (
    ABRUPT,
    FLOAT,
    INCIPIENT,
    INTERMITTENT,
    KIND_CODE,
    LOSS,
    NONE,
    STUCK,
    Surfaces,
    fault_params,
    pulse_on,
    substep_times,
)

H = 1e-3
LIM = 0.35


def make(rate_limits=(0.0, 0.0), batch=1):
    return Surfaces((LIM, LIM), rate_limits, H, batch)


def grid(t0, t1):
    """Sub-step start times k / 1000 for k in [t0, t1) * 1000."""
    return np.arange(int(round(t0 / H)), int(round(t1 / H))) / 1000.0


def one_by_one(s: Surfaces, t, u):
    """Deflections (S, B, 2), one sub-step per call; u callable(t) -> (B, 2) or fixed."""
    out = [s.deflect([ti], u(ti) if callable(u) else u)[0] for ti in t]
    return np.array(out)


def test_codes_follow_the_config_kinds():
    assert (ABRUPT, INCIPIENT, INTERMITTENT, STUCK, FLOAT, LOSS) == (0, 1, 2, 3, 4, 5)
    assert KIND_CODE["loss"] == LOSS and NONE == -1
    assert fault_params("intermittent", {}) == (1.0, 2.0, 0.08)
    assert fault_params("loss", {"factor": 0.4}) == (0.4, 1.0, 0.0)
    assert fault_params("stuck", {}) == (0.0, 1.0, 0.0)


def test_mechanical_limit_and_no_fault():
    s = make()
    d = s.deflect([0.0], [[0.1, -0.2]])
    assert d.shape == (1, 1, 2) and d[0, 0].tolist() == [0.1, -0.2]
    assert s.deflect([0.001], [[1.0, -1.0]])[0, 0].tolist() == [LIM, -LIM]
    assert s.delta[0].tolist() == [LIM, -LIM]


def test_abrupt_bias_is_exact_then_limited():
    s = make()
    s.set_fault(0, ABRUPT, 0.0, 0.3)
    assert s.deflect([0.0], [[0.0, 0.0]])[0, 0, 0] == pytest.approx(0.3, abs=1e-15)
    assert s.deflect([0.001], [[0.2, 0.0]])[0, 0, 0] == LIM       # 0.5 clipped to the limit
    assert s.deflect([0.002], [[-0.1, 0.0]])[0, 0, 0] == pytest.approx(0.2)


def test_onset_on_the_sub_step_grid_with_tolerance():
    s = make()
    s.set_fault(0, ABRUPT, 0.0025, 0.1)
    d = s.deflect(grid(0.0, 0.005), [[0.0, 0.0]])[:, 0, 0]
    np.testing.assert_array_equal(d, [0, 0, 0, 0.1, 0.1])          # first sub-step >= 2.5 ms
    s = make()
    s.set_fault(0, ABRUPT, 0.003 - 1e-12, 0.1)                     # round-off below a grid point
    d = s.deflect(grid(0.0, 0.005), [[0.0, 0.0]])[:, 0, 0]
    np.testing.assert_array_equal(d, [0, 0, 0, 0.1, 0.1])
    s.set_fault(0, ABRUPT, 0.003 + 1e-12, 0.1)                     # ... and above it
    s.delta[:] = 0.0
    np.testing.assert_array_equal(s.deflect(grid(0.0, 0.005), [[0.0, 0.0]])[:, 0, 0],
                                  [0, 0, 0, 0.1, 0.1])


def test_incipient_ramp_slope_until_limit():
    s = make()
    s.set_fault(1, INCIPIENT, 0.5, 0.5)
    t = grid(0.0, 1.5)
    d = s.deflect(t, [[0.0, 0.0]])[:, 0, 1]
    np.testing.assert_allclose(d, np.clip(0.5 * (t - 0.5), 0.0, LIM), atol=1e-12)


def test_intermittent_period_and_width_on_the_grid():
    s = make()
    s.set_fault(0, INTERMITTENT, 1.0, 0.2, 0.25, 0.05)
    t = grid(0.9, 2.0)
    d = s.deflect(t, [[0.0, 0.0]])[:, 0, 0]
    k = np.rint((t - 1.0) * 1000).astype(int)
    np.testing.assert_array_equal(d, np.where((k >= 0) & (k % 250 < 50), 0.2, 0.0))
    assert pulse_on(0.0, 0.25, 0.05) and not pulse_on(-0.01, 0.25, 0.05)
    assert pulse_on(0.25 - 1e-12, 0.25, 0.05)      # round-off before a pulse edge: on
    assert not pulse_on(0.05, 0.25, 0.05)          # the width is half-open


def test_stuck_freezes_the_deflection_held_before_onset():
    """The definition: the value held over the sub-step before the first active sub-step."""
    s = make()
    s.set_fault(0, STUCK, 0.5)
    ramp = lambda t: [[0.2 * t, 0.1]]  # noqa: E731
    d = one_by_one(s, grid(0.0, 1.0), ramp)[:, 0, 0]
    k = int(round(0.5 / H))
    np.testing.assert_allclose(d[:k], 0.2 * grid(0.0, 0.5))
    assert np.all(d[k:] == d[k - 1]) and d[k] == pytest.approx(0.2 * 0.499)
    assert s.frozen[0, 0] == d[k - 1]


def test_stuck_at_onset_zero_freezes_the_initial_deflection():
    s = make()
    s.set_fault(1, STUCK, 0.0)
    d = s.deflect(grid(0.0, 0.01), [[0.3, 0.3]])[:, 0]
    assert np.all(d[:, 0] == 0.3) and np.all(d[:, 1] == 0.0)


def test_stuck_replacing_stuck_keeps_the_value_and_clear_releases():
    s = make()
    s.deflect([0.0], [[0.2, 0.0]])
    s.set_fault(0, STUCK, 0.001)
    assert s.deflect([0.001], [[-0.3, 0.0]])[0, 0, 0] == 0.2
    s.set_fault(0, STUCK, 0.002)
    assert s.deflect([0.002], [[-0.3, 0.0]])[0, 0, 0] == 0.2
    s.clear_fault(0)
    assert s.deflect([0.003], [[-0.3, 0.0]])[0, 0, 0] == -0.3


def test_float_gives_zero_deflection():
    s = make()
    s.set_fault(1, FLOAT, 0.0)
    assert s.deflect([0.0], [[0.3, 0.3]])[0, 0].tolist() == [0.3, 0.0]


def test_loss_scales_the_command():
    s = make()
    s.set_fault(0, LOSS, 0.0, 0.4)
    assert s.deflect([0.0], [[0.3, 0.0]])[0, 0, 0] == pytest.approx(0.12)


def test_rate_limit_slope_and_slewing_flag():
    s = make(rate_limits=(2.0, 0.0))
    t = grid(0.0, 0.3)
    d = s.deflect(t, [[0.3, 0.3]])[:, 0]
    np.testing.assert_allclose(d[:, 0], np.minimum(2.0 * H * np.arange(1, len(t) + 1), 0.3),
                               atol=1e-12)
    assert np.all(d[:, 1] == 0.3) and not s.slewing[0]
    s.deflect([0.3], [[-0.3, 0.3]])
    assert s.slewing[0]
    # an abrupt bias is also slewed by the rate limit
    s = make(rate_limits=(2.0, 0.0))
    s.delta[:] = 0.3
    s.set_fault(0, ABRUPT, 0.3, -0.3)
    d = s.deflect(grid(0.3, 0.4), [[0.3, 0.0]])[:, 0, 0]
    assert d[0] == pytest.approx(0.3 - 2.0 * H) and d[-1] == pytest.approx(0.3 - 0.2)


def test_rate_limit_toward_a_target_beyond_the_limit():
    """Clip then slew equals slew then clip (the deflection is always in range)."""
    s = make(rate_limits=(1.0, 1.0))
    d = s.deflect(grid(0.0, 0.5), [[2.0, -2.0]])[:, 0]
    want = np.minimum(np.arange(1, 501) * H, LIM)
    np.testing.assert_allclose(d[:, 0], want, atol=1e-12)
    np.testing.assert_allclose(d[:, 1], -want, atol=1e-12)


def test_float_and_stuck_ignore_the_rate_limit():
    s = make(rate_limits=(0.1, 0.1))
    s.delta[:] = [[0.3, 0.3]]
    s.set_fault(0, FLOAT, 0.0)
    s.set_fault(1, STUCK, 0.0)
    d = s.deflect(grid(0.0, 0.01), [[-0.3, -0.3]])[:, 0]
    assert np.all(d[:, 0] == 0.0) and np.all(d[:, 1] == 0.3) and not s.slewing[0]


@pytest.mark.parametrize("rate_limits", [(0.0, 0.0), (1.5, 0.7)])
def test_one_call_equals_one_sub_step_per_call(rate_limits):
    """S sub-steps in one call, or one per call, or split anywhere: the same numbers."""
    specs = [(0, ABRUPT, 0.0123, 0.2, 1, 0), (1, INCIPIENT, 0.02, 3.0, 1, 0),
             (0, INTERMITTENT, 0.011, 0.3, 0.01, 0.003), (1, STUCK, 0.0305, 0, 1, 0),
             (0, FLOAT, 0.025, 0, 1, 0), (1, LOSS, 0.015, 0.3, 1, 0), (-1, NONE, np.inf, 0, 1, 0)]
    B = len(specs)
    t = grid(0.0, 0.05)
    rng = np.random.default_rng(0)
    u = rng.uniform(-LIM, LIM, (len(t), B, 2))
    runs = []
    for split in (None, 1, 7):
        s = make(rate_limits, B)
        s.set_rows(*(np.array(c) for c in zip(*specs, strict=True)))
        if split is None:
            runs.append(s.deflect(t, u))
        else:
            runs.append(np.concatenate([s.deflect(t[i:i + split], u[i:i + split])
                                        for i in range(0, len(t), split)]))
    np.testing.assert_array_equal(runs[0], runs[1])
    np.testing.assert_array_equal(runs[0], runs[2])


def test_batch_rows_are_independent_and_subsets_update_only_their_rows():
    kinds = [ABRUPT, INCIPIENT, STUCK, LOSS]
    B = len(kinds)
    t = grid(0.0, 0.02)
    u = np.tile([[0.1, -0.05]], (B, 1))
    s = make(batch=B)
    s.set_rows(np.zeros(B, int), kinds, np.full(B, 0.01), np.full(B, 0.5), np.ones(B),
               np.zeros(B))
    d = s.deflect(t, u)
    for i, k in enumerate(kinds):
        one = make()
        one.set_fault(0, k, 0.01, 0.5)
        np.testing.assert_array_equal(d[:, i], one.deflect(t, u[i:i + 1])[:, 0])
    before = s.delta.copy()
    s.deflect([0.02], u[[1, 3]], rows=np.array([1, 3]))
    assert np.array_equal(s.delta[[0, 2]], before[[0, 2]])


def test_stuck_onset_inside_a_multi_sub_step_call():
    s = make()
    s.set_fault(0, STUCK, 0.0045)
    t = grid(0.0, 0.01)
    u = np.array([[[0.01 * i, 0.0]] for i in range(len(t))])
    d = s.deflect(t, u)[:, 0, 0]
    np.testing.assert_allclose(d[:5], 0.01 * np.arange(5))
    assert np.all(d[5:] == d[4])


def test_varying_and_period_split():
    B = 5
    s = make(batch=B)
    # none | abrupt from 0 | abrupt starting inside | ramp | pulse train not yet started
    s.set_rows([-1, 0, 0, 1, 0], [NONE, ABRUPT, ABRUPT, INCIPIENT, INTERMITTENT],
               [np.inf, 0.0, 0.0155, 0.0, 0.5], [0, 0.1, 0.1, 1.0, 0.2], np.ones(B),
               np.full(B, 0.1))
    t = substep_times(1, 100.0, 10)
    np.testing.assert_allclose(t, 0.01 + 0.001 * np.arange(10))
    assert s.varying(t[0], t[-1]).tolist() == [False, False, True, True, False]
    u = np.full((B, 2), 0.05)
    first, rows, seq = s.period(t, u)
    assert rows.tolist() == [2, 3] and seq.shape == (10, 2, 2)
    np.testing.assert_allclose(first[:, 0], [0.05, 0.15, 0.05, 0.05, 0.05])
    np.testing.assert_allclose(seq[:, 0, 0], np.where(t >= 0.0155, 0.15, 0.05))
    np.testing.assert_allclose(seq[:, 1, 1], 0.05 + t)
