"""End to end on the JSBSim airframes (issue 11): ``ftc-sim --airframe A --turbulence moderate
--wind 0,5 --lockstep`` and ``ftc-service --airframe A --lockstep`` as real processes over
loopback UDP and Zenoh, for the Aerosonde and the c172p untouched (no tuning of any kind).

The service designs on its own trim linearisation of the airframe (its log says so); the plant
is JSBSim's nonlinear aircraft in Dryden turbulence, not the design model. Its detector models
that turbulence (issue 12: the Kalman residual on the model augmented with the Dryden gust
states, ``core.observer.kalman_design``; measured by ``ftc-eval thesis --airframe aerosonde
--turbulence moderate --wind 0,5 --runs 4 --fa-hours 1``: 0 false alarms in 1 h, 2828 before).
The tests assert: both processes run to the end, the aircraft stays in the air and controlled
(|phi| bound from the truth CSV), every command is finite and within the limits, no
``fault_detected`` alert in the no-fault flight nor before the onset of the fault, and an
injected abrupt aileron fault is declared naming the aileron and makes the supervisor take up an
aileron fault model within a second of its onset, declared at the end.
"""
from __future__ import annotations

import time

import numpy as np
import pytest

from simtools import read_truth

pytestmark = pytest.mark.e2e      # processes, sockets, Zenoh (tests/conftest.py)

AIRFRAMES = ["aerosonde", "jsbsim:c172p"]
PLANT = ("--turbulence", "moderate", "--wind", "0,5")
PHI_BOUND_RAD = 0.5          # "controlled": well inside a bank a regulator would allow (~29 deg)


def _fly(stack, airframe: str, duration_s: float, *fault: str):
    svc = stack.service("--lockstep", "--airframe", airframe, "--duration", str(duration_s))
    obs = stack.observe()
    truth = stack.tmp / "truth.csv"
    sim = stack.sim("--lockstep", "--airframe", airframe, *PLANT, "--seed", "5",
                    "--duration", str(duration_s + 1), "--truth", str(truth), *fault)
    assert svc.wait(timeout=600) == 0, svc.log()[-3000:]
    sim.stop()                 # a lockstep sim waits for the next command forever
    time.sleep(0.3)
    log = svc.log()
    assert f"airframe {airframe}: designing on its lateral trim linearisation" in log, log[-2000:]
    tr = read_truth(truth)
    st = obs.last_status() or {}
    return obs.get_alerts(), tr, st, log


def _common(tr, duration_s: float, limits) -> None:
    t = tr["t"]
    assert t[-1] >= duration_s - 0.05 and len(t) > 0.9 * duration_s * 100
    assert np.all(tr["altitude"] > 0.0)                           # no crash
    for k in ("cmd_aileron", "cmd_rudder", "delta_aileron", "delta_rudder"):
        assert np.all(np.isfinite(tr[k])), k
    assert np.all(np.abs(tr["delta_aileron"]) <= limits[0] + 1e-9)
    assert np.all(np.abs(tr["delta_rudder"]) <= limits[1] + 1e-9)
    assert np.max(np.abs(tr["phi"])) < PHI_BOUND_RAD, np.max(np.abs(tr["phi"]))


def _limits(airframe):
    import config
    from aerosonde.airframe import command_limits_rad
    return command_limits_rad(airframe, config.load().actuators.limit_rad)


@pytest.mark.timeout(900)
@pytest.mark.parametrize("airframe", AIRFRAMES)
def test_abrupt_aileron_fault_on_a_jsbsim_airframe_is_detected(stack, airframe):
    onset, dur = 8.013, 14.0
    alerts, tr, st, _ = _fly(stack, airframe, dur, "--fault",
                             f"aileron:abrupt@{onset}:magnitude=0.1")
    _common(tr, dur, _limits(airframe))
    det = [a for a in alerts if a["event"] == "fault_detected"]
    before = [a for a in det if a["t"] < onset]
    after = [a for a in det if a["t"] >= onset]
    print(f"\nE2E {airframe} moderate turbulence, wind 0,5, aileron abrupt 0.1 rad @ {onset} s: "
          f"{len(before)} detections before onset (false), after: "
          f"{[(round(a['t'] - onset, 3), a['actuator'], a.get('isolated')) for a in after]}; "
          f"max|phi| {np.max(np.abs(tr['phi'])):.3f} rad")
    faulted = np.asarray(tr["fault_aileron"] != "", bool) if tr["fault_aileron"].dtype == object \
        else np.ones(len(tr["t"]), bool)
    assert faulted[tr["t"] > onset + 0.05].all()                 # the fault was flown
    assert not before, before                                    # no false alert
    assert after and after[0]["actuator"] == "aileron", after[:1]
    # Detected and named aileron after the onset: the supervisor's bank takes up an aileron
    # fault model within a second, and a fault is declared at the end.
    sw = [a for a in alerts if a["event"] == "controller_switched"
          and onset <= a["t"] <= onset + 1.0 and str(a.get("to", "")).startswith("aileron")]
    assert sw, [(a["event"], a["t"], a.get("to")) for a in alerts if a["t"] >= onset - 1]
    assert st.get("fault"), st.get("fault")


@pytest.mark.timeout(900)
@pytest.mark.parametrize("airframe", AIRFRAMES)
def test_no_fault_flight_on_a_jsbsim_airframe_stays_controlled_without_false_alerts(
        stack, airframe):
    dur = 30.0
    alerts, tr, _st, _ = _fly(stack, airframe, dur)
    _common(tr, dur, _limits(airframe))
    det = [a for a in alerts if a["event"] == "fault_detected"]
    names = [a["actuator"] for a in det]
    print(f"\nE2E {airframe} no fault, moderate turbulence, wind 0,5, {dur:g} s: "
          f"{len(det)} false fault_detected alerts ({len(det) / dur * 3600:.0f} per hour; "
          f"aileron {names.count('aileron')}, rudder {names.count('rudder')}), "
          f"max|phi| {np.max(np.abs(tr['phi'])):.3f} rad")
    assert not det, det                                          # no false alert
