"""Tracking through a fault, end to end (issue 14): the real service and simulator (lockstep, the
``thesis`` airframe, ``--no-noise``) over UDP, the setpoint put on real Zenoh.

One flight of ``DURATION_S`` simulated seconds per fault of :data:`FAULTS`:

1. ``{"heading_deg": 30}`` put on ``ftc/uav1/setpoint`` at t = ``PUT_S``;
2. the fault at ``ONSET_S`` (the heading settled on 30 by then): the service declares it
   (``fault_detected`` naming the surface) and switches to that fault's model
   (``controller_switched``), the status shows the setpoint still tracked by the new model;
3. the true heading (the simulator's truth CSV) stays within ``TOL_DEG`` of the setpoint from
   ``SETTLE_S`` after the put to the end, through the fault, its detection and the switch;
4. no other fault alert.

On the nonlinear JSBSim Aerosonde (``--airframe aerosonde`` on both processes, calm air,
default sensor noise; :data:`JSBSIM_FAULTS`) the same flight, with the tolerance asked of the
reconfigured loop: within ``TOL_DEG`` from ``SETTLE_S`` after the put to the onset, and from
``RECOVER_S`` after the declaration to the end (the bias turns the aircraft until the bank
compensates it), one ``fault_detected`` (aileron) and no alert before it.

Measured (``python tests/test_e2e_tracking_fault.py``, 2026-12-15, load ~8): see the README's
"Reference tracking" section, which quotes the lines it prints.
"""
from __future__ import annotations

import csv
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
import zenoh

from ftc_service.bus import zenoh_config

pytestmark = pytest.mark.e2e      # processes, sockets, Zenoh (tests/conftest.py)

DURATION_S = 30.0
PUT_S = 3.0                       # heading setpoint put at this vehicle time, s
ONSET_S = 15.0                    # fault onset, s
SETTLE_S = 5.0                    # the heading is within TOL_DEG from this long after the put, s
TOL_DEG = 3.0
HEADING_DEG = 30.0
# additive faults: with no noise the commands of a settled heading are constant, so a stuck,
# floating or weakened surface changes nothing there (nothing to track through nor to detect)
FAULTS = ("aileron:abrupt@15:magnitude=0.1", "aileron:abrupt@15:magnitude=0.3",
          "rudder:abrupt@15:magnitude=0.1")
JSBSIM_FAULTS = ("aileron:abrupt@15:magnitude=0.1",)
RECOVER_S = 3.0                   # JSBSim: within TOL_DEG from this long after the declaration


def _truth(path) -> tuple[np.ndarray, np.ndarray]:
    """(t s, true psi deg) of the simulator's truth CSV."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return (np.array([float(r["t"]) for r in rows]),
            np.degrees(np.array([float(r["psi"]) for r in rows])))


def fly(stack, fault: str, airframe: str = "thesis") -> dict:
    """One flight (module docstring) on ``stack`` (a :class:`harness.stack.Stack`): what the
    service said and the true heading's error before and after the fault. ``airframe``
    ``thesis`` (the linear plant, no noise) or ``aerosonde`` (JSBSim, calm, sensor noise)."""
    from harness import wait_for  # (the repository's harness/, on the test path)
    af = () if airframe == "thesis" else ("--airframe", airframe)
    svc = stack.service("--lockstep", "--duration", f"{DURATION_S:g}", *af)
    obs = stack.observe()
    truth = stack.tmp / "truth.csv"
    sim = stack.sim("--lockstep", "--duration", f"{DURATION_S + 1:g}", "--seed", "3",
                    *(("--no-noise",) if airframe == "thesis" else af),
                    "--truth", str(truth), "--fault", fault)
    z = zenoh.open(zenoh_config("client", connect=[stack.zep]))
    try:
        wait_for(lambda: (lambda s: s if s and s["t"] >= PUT_S else None)(obs.last_status()),
                 120, what=f"vehicle time {PUT_S} s")
        z.put("ftc/uav1/setpoint", json.dumps({"heading_deg": HEADING_DEG}))
        st = wait_for(lambda: (lambda s: s if s and s.get("setpoint") else None)(
            obs.last_status()), 20, what="the setpoint in the status")
        t_put = float(st["t"])
        assert svc.wait(600) == 0, svc.log()[-2000:]
    finally:
        z.close()
        if airframe != "thesis":
            sim.stop()                # a lockstep sim waits for the next command forever
    last = obs.last_status()
    t, psi = _truth(truth)
    err = np.abs((psi - HEADING_DEG + 180.0) % 360.0 - 180.0)
    held = t >= t_put + SETTLE_S
    after = t >= ONSET_S
    det = obs.get_alerts("fault_detected")
    sw = obs.get_alerts("controller_switched")
    t_rec = (det[0]["t"] if det else ONSET_S) + RECOVER_S
    return {"fault": fault, "t_put": t_put, "t_end": float(t[-1]),
            "detected": det, "switched": sw, "last": last,
            "err_max_held_deg": float(err[held].max()),
            "err_max_before_deg": float(err[held & ~after].max()),
            "err_max_after_deg": float(err[after].max()),
            "err_max_recovered_deg": float(err[t >= t_rec].max()),
            "err_final_deg": float(err[-1]),
            "log": svc.log()}


@pytest.mark.parametrize("fault", FAULTS)
def test_heading_held_through_a_fault_and_the_reconfiguration(stack, fault):
    r = fly(stack, fault)
    surface = fault.split(":")[0]
    det = r["detected"]
    assert len(det) == 1, det                                   # one declaration, no false one
    assert det[0]["actuator"] == surface and det[0]["t"] >= ONSET_S, det
    assert det[0]["t"] - ONSET_S < 1.0, det
    assert r["switched"] and r["switched"][0]["from"] == "nominal", r["switched"]
    assert r["switched"][0]["t"] >= det[0]["t"] and r["switched"][-1]["to"] != "nominal"
    last = r["last"]
    assert last["controller"] == r["switched"][-1]["to"] and last["mode"] == "fault", last
    assert last["setpoint"] == {"heading_deg": pytest.approx(HEADING_DEG), "source": "zenoh"}
    assert r["t_end"] > ONSET_S + 10.0
    assert r["err_max_held_deg"] <= TOL_DEG, r                 # through the fault and switch
    assert abs(last["tracking_error_deg"]) < 1.0, last


@pytest.mark.timeout(900)
@pytest.mark.parametrize("fault", JSBSIM_FAULTS)
def test_heading_held_through_a_fault_on_the_jsbsim_aerosonde(stack, fault):
    r = fly(stack, fault, "aerosonde")
    det = r["detected"]
    assert len(det) == 1, det                                   # one declaration, no false one
    assert det[0]["actuator"] == "aileron" and ONSET_S <= det[0]["t"] < ONSET_S + 1.0, det
    assert r["switched"] and r["switched"][-1]["to"] != "nominal", r["switched"]
    assert r["last"]["mode"] == "fault", r["last"]
    assert r["last"]["setpoint"] == {"heading_deg": pytest.approx(HEADING_DEG), "source": "zenoh"}
    assert r["t_end"] > ONSET_S + RECOVER_S + 5.0
    assert r["err_max_before_deg"] <= TOL_DEG, r                # settled on the setpoint
    assert r["err_max_recovered_deg"] <= TOL_DEG, r             # the reconfigured loop holds it


if __name__ == "__main__":            # the figures of the README (module docstring)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))     # harness/
    from harness import processes
    from harness.stack import Stack
    for af, f in [("thesis", f) for f in FAULTS] + [("aerosonde", f) for f in JSBSIM_FAULTS]:
        with tempfile.TemporaryDirectory() as tmp, processes() as procs:
            st = Stack(Path(tmp), procs)
            try:
                r = fly(st, f, af)
            finally:
                st.close()
        d = r["detected"][0] if r["detected"] else None
        to = r["switched"][-1]["to"] if r["switched"] else None
        print(f"{af} {f}: heading 30 deg put at t={r['t_put']:.2f} s; "
              + (f"declared {d['actuator']} {d['kind']} {1e3 * (d['t'] - ONSET_S):.0f} ms after "
                 f"onset, switched to {to}; " if d else "not declared; ")
              + f"max |psi - 30| {r['err_max_before_deg']:.2f} deg before the fault (from "
              f"{SETTLE_S:g} s after the put), {r['err_max_after_deg']:.2f} deg after it, "
              f"{r['err_max_recovered_deg']:.2f} deg from {RECOVER_S:g} s after the "
              f"declaration, "
              f"{r['err_final_deg']:.2f} deg at t={r['t_end']:.1f} s; "
              f"{len(r['detected'])} fault alert(s)", flush=True)
    sys.exit(0)
