"""Unit tests of the simulator's surfaces wrapper (sim_bridge.actuators): fault records, replace
and clear, the period's sub-step queue, is_static. The deflection arithmetic itself is
aerosonde's (tests/test_vehicle_surfaces.py)."""
from __future__ import annotations

import numpy as np
import pytest

from sim_bridge.actuators import Actuators, Fault

H = 1e-3


def make(rate_limits=(0.0, 0.0)):
    return Actuators((0.35, 0.35), rate_limits, H)


def test_step_returns_the_deflections_and_keeps_them():
    a = make()
    assert a.step(0.0, (0.1, -0.2)) == (0.1, -0.2)
    assert a.step(0.001, (1.0, -1.0)) == (0.35, -0.35)
    assert a.delta.tolist() == [0.35, -0.35]


def test_clear_and_replace():
    a = make()
    a.set_fault(0, Fault("abrupt", 0.0))
    old = a.set_fault(0, Fault("loss", 0.0, {"factor": 0.5}))
    assert old.kind == "abrupt" and a.step(0.0, (0.2, 0.0))[0] == pytest.approx(0.1)
    assert a.active_kinds() == ("loss", "")
    assert a.clear_fault(0).kind == "loss" and a.step(0.001, (0.2, 0.0))[0] == 0.2
    assert a.clear_fault(1) is None and a.active_kinds() == ("", "")


def test_logged_frozen_value_is_what_the_model_freezes():
    a = make()
    a.step(0.0, (0.12, 0.0))
    f = Fault("stuck", 0.001)
    a.set_fault(0, f)
    assert f.frozen == 0.12 and a.step(0.001, (-0.3, 0.0))[0] == 0.12


def test_queued_period_equals_stepping_each_sub_step():
    """begin/queue/period_deltas (one call per period) = step per sub-step, also when a fault
    changes inside the period (the queue is evaluated first)."""
    rng = np.random.default_rng(4)
    u = rng.uniform(-0.35, 0.35, (40, 2))
    t = np.arange(40) / 1000.0

    def faults_at(i, act):
        if i == 13:
            act.set_fault(0, Fault("intermittent", t[i], {"amplitude": 0.2, "period": 0.007,
                                                          "width": 0.002}))
        if i == 22:
            act.set_fault(1, Fault("stuck", t[i]))
        if i == 31:
            act.clear_fault(0)

    for rl in ((0.0, 0.0), (3.0, 1.0)):
        ref, got = make(rl), make(rl)
        want = []
        for i in range(40):
            faults_at(i, ref)
            want.append(ref.step(t[i], tuple(u[i])))
        rows = []
        for p in range(4):                      # 4 periods of 10 sub-steps
            for i in range(10 * p, 10 * p + 10):
                faults_at(i, got)
                if i % 10 == 0:
                    got.begin(t[i], tuple(u[i]))
                else:
                    got.queue(t[i], tuple(u[i]))
            rows.append(got.period_deltas())
        np.testing.assert_array_equal(np.concatenate(rows), np.array(want))
        assert got.delta.tolist() == list(want[-1])


def test_is_static():
    a = make()
    a.begin(0.0, (0.1, 0.1))
    assert a.is_static()
    a.set_fault(1, Fault("incipient", 0.0))
    a.begin(0.001, (0.1, 0.1))
    assert not a.is_static()
    a.set_fault(1, Fault("stuck", 0.001))
    assert a.is_static()
    b = make(rate_limits=(1.0, 1.0))
    b.begin(0.0, (0.3, 0.0))
    assert not b.is_static()                    # slewing toward 0.3
    b.surfaces.delta[:] = [[0.3, 0.0]]
    b.begin(0.001, (0.3, 0.0))
    assert b.is_static()                        # at the target: nothing moves


def test_peek_changes_nothing():
    a = make()
    a.step(0.0, (0.1, 0.0))
    a.set_fault(0, Fault("stuck", 0.001))
    assert a.peek(0.001, (0.3, 0.3)) == (0.1, 0.3)
    assert np.isnan(a.surfaces.frozen[0, 0]) and a.delta.tolist() == [0.1, 0.0]


def test_defaults_filled():
    f = Fault("intermittent", 1.0)
    assert f.params == {"amplitude": 1.0, "period": 2.0, "width": 0.08}
    with pytest.raises(ValueError):
        Fault("bogus", 0.0)
