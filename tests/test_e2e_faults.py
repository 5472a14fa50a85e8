"""End to end (issue 14): a gyro bias and a pair of surface faults through the real service.

Real processes (``python -m sim_bridge``, ``python -m ftc_service``), real UDP and a real Zenoh
subscriber, loopback only, lockstep; the gyro bias with the core's extensions on (``EXTENDED``:
``[isolation] sensors`` and ``second_fault``, the pair and sensor bank models), the pair with the
defaults (``second_fault`` and the pair model are on by default); the compiled kernel steps
them, as the numpy reference does. Properties:

* a 0.05 rad/s bias of the roll-rate gyro (``--fault p:bias@T``) gives one ``fault_detected``
  naming the sensor ``p`` and no surface, the controller that distrusts that reading, and the
  status lists it; no alert names a surface, the roll stays regulated;
* an aileron bias followed by a rudder bias gives two ``fault_detected``, aileron then rudder,
  both listed in the status, the pair model flies at the end and the roll stays regulated.
"""
from __future__ import annotations

import csv
import time

import numpy as np
import pytest

import config

pytestmark = pytest.mark.e2e      # processes, sockets, Zenoh (tests/conftest.py)

EXTENDED = ("[isolation]\nsensors = true\nsecond_fault = true\n[mmst]\nmodels = ["
            + ", ".join(f'"{m}"' for m in config.MODEL_NAMES) + "]\n")


def _phi(path):
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    return (np.array([float(r["t"]) for r in rows]), np.array([float(r["phi"]) for r in rows]))


def _fly(stack, write_toml, seconds: float, *faults: str, extended: bool = True):
    """``extended``: the service and the simulator with ``EXTENDED``, else the defaults."""
    cfg = ["--config", write_toml("extended.toml", EXTENDED)] if extended else []
    svc = stack.service(*cfg, "--lockstep", "--duration", str(seconds))
    obs = stack.observe()
    args = [a for f in faults for a in ("--fault", f)]
    sim = stack.sim(*cfg, "--lockstep", "--duration", str(seconds + 1), "--seed", "5",
                    "--truth", str(stack.tmp / "truth.csv"), *args)
    assert svc.wait(timeout=300) == 0, svc.log()[-3000:]
    sim.stop()             # a lockstep sim waits for the next command forever: SIGTERM it
    time.sleep(0.3)
    assert "compiled kernel lacks" not in svc.log(), svc.log()[-2000:]   # the kernel runs them
    return obs.get_alerts(), obs.last_status(), _phi(stack.tmp / "truth.csv")


def test_gyro_bias_is_reported_as_a_sensor_fault(stack, write_toml):
    onset = 4.0
    alerts, st, (t, phi) = _fly(stack, write_toml, 7.0, f"p:bias@{onset}:magnitude=0.05")
    det = [a for a in alerts if a["event"] == "fault_detected"]
    assert len(det) == 1, alerts
    d = det[0]
    assert d["sensor"] == "p" and d["actuator"] is None and d["t"] >= onset, d
    assert not [a for a in alerts if a.get("actuator")], alerts
    sw = [a for a in alerts if a["event"] == "controller_switched"]
    assert sw and sw[-1]["to"] == "p_sensor", alerts
    assert st["controller"] == "p_sensor" and st["mode"] == "fault"
    assert st["fault"]["sensor"] == "p" and st["fault"]["actuator"] is None
    assert [(f["sensor"], f["actuator"]) for f in st["faults"]] == [("p", None)]
    assert np.max(np.abs(phi)) < 0.1, np.max(np.abs(phi))
    print(f"\nE2E p gyro bias 0.05 rad/s @ {onset}s: fault_detected sensor=p t={d['t']} "
          f"(delay {(d['t'] - onset) * 1e3:.0f} ms), switched to {sw[-1]['to']}, "
          f"max|phi| {np.max(np.abs(phi)):.4f} rad")


def test_aileron_then_rudder_each_reported_in_order(stack, write_toml):
    """The default configuration (``[isolation] second_fault``, the pair's bank model)."""
    alerts, st, (t, phi) = _fly(stack, write_toml, 8.0, "aileron:abrupt@3:magnitude=0.1",
                                "rudder:abrupt@5:magnitude=0.1", extended=False)
    det = [a for a in alerts if a["event"] == "fault_detected"]
    assert [a["actuator"] for a in det] == ["aileron", "rudder"], alerts
    assert 3.0 <= det[0]["t"] < 3.3 and 5.0 <= det[1]["t"] < 5.5, det
    assert all(a["sensor"] is None for a in det)
    assert not [a for a in alerts if a["event"] == "fault_cleared"], alerts
    assert st["controller"] == "aileron_rudder_bias", st["controller"]
    assert [f["actuator"] for f in st["faults"]] == ["aileron", "rudder"], st["faults"]
    assert st["fault"]["actuator"] == "rudder"                 # the latest
    assert np.max(np.abs(phi)) < 0.2, np.max(np.abs(phi))
    print(f"\nE2E aileron 0.1 rad @3 s then rudder 0.1 rad @5 s: fault_detected "
          f"{[(a['actuator'], a['t']) for a in det]}, controller at the end "
          f"{st['controller']}, max|phi| {np.max(np.abs(phi)):.4f} rad")
