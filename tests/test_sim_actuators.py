"""Unit tests of the pure actuator model: limits, rate limit and every fault shape."""
from __future__ import annotations

import numpy as np
import pytest

from aerosonde.surfaces import pulse_on
from sim_bridge.actuators import Actuators, Fault

H = 1e-3


def run(act: Actuators, t0: float, t1: float, u, j: int = 0):
    """Step the actuators on the sub-step grid over [t0, t1); returns (times, deflection j)."""
    k0, k1 = int(round(t0 / H)), int(round(t1 / H))
    ts, ds = [], []
    for k in range(k0, k1):
        t = k / 1000.0
        d = act.step(t, u(t) if callable(u) else u)
        ts.append(t)
        ds.append(d[j])
    return np.array(ts), np.array(ds)


def make(rate_limits=(0.0, 0.0)):
    return Actuators((0.35, 0.35), rate_limits, H)


def test_mechanical_limit_and_no_fault():
    a = make()
    assert a.step(0.0, (0.1, -0.2)) == (0.1, -0.2)
    assert a.step(0.001, (1.0, -1.0)) == (0.35, -0.35)


def test_abrupt_bias_is_exact_then_limited():
    a = make()
    a.set_fault(0, Fault("abrupt", 0.0, {"magnitude": 0.3}))
    assert a.step(0.0, (0.0, 0.0))[0] == pytest.approx(0.3, abs=1e-15)
    assert a.step(0.001, (0.2, 0.0))[0] == 0.35      # 0.5 clipped to the limit
    assert a.step(0.002, (-0.1, 0.0))[0] == pytest.approx(0.2)


def test_incipient_ramp_slope_until_limit():
    a = make()
    a.set_fault(1, Fault("incipient", 0.5, {"rate": 0.5}))
    t, d = run(a, 0.5, 1.5, (0.0, 0.0), j=1)
    np.testing.assert_allclose(d, np.minimum(0.5 * (t - 0.5), 0.35), atol=1e-12)


def test_intermittent_period_and_width_on_the_grid():
    a = make()
    a.set_fault(0, Fault("intermittent", 1.0, {"amplitude": 0.2, "period": 0.25,
                                                "width": 0.05}))
    t, d = run(a, 1.0, 2.0, (0.0, 0.0))
    k = np.rint((t - 1.0) * 1000).astype(int)
    want = np.where(k % 250 < 50, 0.2, 0.0)
    np.testing.assert_array_equal(d, want)
    assert pulse_on(0.0, 0.25, 0.05) and not pulse_on(-0.01, 0.25, 0.05)


def test_stuck_freezes_the_deflection_at_onset():
    a = make()
    ramp = lambda t: (0.2 * t, 0.0)  # noqa: E731
    t, d = run(a, 0.0, 0.5, ramp)
    frozen = d[-1]
    a.set_fault(0, Fault("stuck", 0.5))
    t, d = run(a, 0.5, 1.0, ramp)
    assert np.all(d == frozen) and frozen == pytest.approx(0.2 * 0.499)


def test_float_gives_zero_deflection():
    a = make()
    a.set_fault(1, Fault("float", 0.0))
    assert a.step(0.0, (0.3, 0.3)) == (0.3, 0.0)


def test_loss_scales_the_command():
    a = make()
    a.set_fault(0, Fault("loss", 0.0, {"factor": 0.4}))
    assert a.step(0.0, (0.3, 0.0))[0] == pytest.approx(0.12)


def test_clear_and_replace():
    a = make()
    a.set_fault(0, Fault("abrupt", 0.0))
    old = a.set_fault(0, Fault("loss", 0.0, {"factor": 0.5}))
    assert old.kind == "abrupt" and a.step(0.0, (0.2, 0.0))[0] == pytest.approx(0.1)
    assert a.clear_fault(0).kind == "loss" and a.step(0.001, (0.2, 0.0))[0] == 0.2


def test_rate_limit_slope():
    a = make(rate_limits=(2.0, 0.0))
    t, d = run(a, 0.0, 0.3, (0.3, 0.0))
    np.testing.assert_allclose(d, np.minimum(2.0 * H * np.arange(1, len(t) + 1), 0.3),
                               atol=1e-12)
    # an abrupt bias is also slewed by the rate limit
    a.set_fault(0, Fault("abrupt", 0.3, {"magnitude": -0.3}))
    t, d = run(a, 0.3, 0.4, (0.3, 0.0))
    assert d[0] == pytest.approx(0.3 - 2.0 * H) and d[-1] == pytest.approx(0.3 - 0.2)


def test_defaults_filled():
    f = Fault("intermittent", 1.0)
    assert f.params == {"amplitude": 1.0, "period": 2.0, "width": 0.08}
    with pytest.raises(ValueError):
        Fault("bogus", 0.0)
