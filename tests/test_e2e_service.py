"""End to end: real processes (``python -m sim_bridge``, ``python -m ftc_service``,
``python -m ftc_monitor.monitor``), real UDP and a real Zenoh subscriber, loopback only.

Each test picks free ports (so tests can run in parallel), bounds every wait, and stops every
process it starts (terminate, then kill)."""
from __future__ import annotations

import csv
import json
import signal
import time

import numpy as np
import pytest

from harness import wait_for, wait_ready

from nettools import mavlink2, tlog_statustexts

pytestmark = pytest.mark.e2e      # processes, sockets, Zenoh (tests/conftest.py)

RATE = 100.0
T = 1.0 / RATE


def read_truth(path):
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["t"]) for r in rows])
    phi = np.array([float(r["phi"]) for r in rows])
    return t, phi


def test_abrupt_aileron_fault_detected_isolated_switched_and_regulated(stack):
    onset = 4.373                                    # picked by the test, off the sample grid
    svc = stack.service("--lockstep", "--duration", "8")
    obs = stack.observe()
    mon = stack.monitor("--json", "--alerts-only", "--duration", "120")
    wait_for(lambda: '"service_alive"' in mon.log(), 20, what="monitor connected")
    sim = stack.sim("--lockstep", "--duration", "9", "--seed", "7",
                    "--fault", f"aileron:abrupt@{onset}:magnitude=0.3",
                    "--truth", str(stack.tmp / "truth.csv"), "--tlog", str(stack.tmp / "sim.tlog"))
    assert svc.wait(timeout=120) == 0, svc.log()[-3000:]
    sim.stop()              # a lockstep sim waits for the next command forever: SIGTERM it
    time.sleep(0.3)                                  # last samples in flight
    alerts = obs.get_alerts()
    assert [a["seq"] for a in alerts] == sorted(a["seq"] for a in alerts)

    # no alert before the onset
    assert all(a["t"] >= onset for a in alerts), alerts
    det = [a for a in alerts if a["event"] == "fault_detected"]
    assert len(det) == 1, alerts
    d = det[0]
    assert d["actuator"] == "aileron" and d["vehicle"] == "uav1" and d["channels"]
    delay = d["t"] - onset
    assert 0 < delay <= 2 * T + 1e-9, delay
    sw = [a for a in alerts if a["event"] == "controller_switched"]
    assert sw and sw[0]["from"] == "nominal" and sw[0]["to"].startswith("aileron")
    assert sw[0]["t"] >= d["t"]
    assert not [a for a in alerts if a["event"] in ("link_lost", "fault_cleared")]

    # roll stays bounded once the controller has switched
    t, phi = read_truth(stack.tmp / "truth.csv")
    after = t >= sw[-1]["t"]
    assert after.sum() > 200
    assert np.max(np.abs(phi[after])) < 0.1, np.max(np.abs(phi[after]))
    assert np.max(np.abs(phi[t < onset])) < 0.1

    # STATUSTEXT to the vehicle: CRITICAL on the declaration, NOTICE on the switch
    texts = tlog_statustexts(stack.tmp / "sim.tlog", component=191)
    sev = [s for s, _ in texts]
    assert mavlink2.MAV_SEVERITY_CRITICAL in sev and mavlink2.MAV_SEVERITY_NOTICE in sev, texts

    # the monitor printed the same alerts as JSON lines and saw the service go
    wait_for(lambda: '"service_lost"' in mon.log(), 10, what="monitor to see the service go")
    lines = [json.loads(ln) for ln in mon.log().splitlines() if ln.startswith("{")]
    assert [x["seq"] for x in lines if x.get("event") == "fault_detected"] == [d["seq"]]

    # the loop figures travel in the status
    st = obs.last_status()
    lp = st["loop"]
    assert lp["tick_us_p99"] > 0 and lp["ticks"] > 700 and "missed" in lp
    print(f"\nE2E abrupt aileron 0.3 rad @ {onset}s: detected t={d['t']} (delay "
          f"{delay * 1e3:.1f} ms), kind at declaration {d['kind']}, switched "
          f"{[(s['from'], s['to'], s['t']) for s in sw]}, max|phi| after switch "
          f"{np.max(np.abs(phi[after])):.4f} rad; loop p99 {lp['tick_us_p99']} us, "
          f"missed {lp['missed']} of {lp['ticks']}")


def test_no_fault_lockstep_run_of_60_simulated_seconds_raises_no_fault_alert(stack):
    svc = stack.service("--lockstep", "--duration", "60")
    obs = stack.observe()
    sim = stack.sim("--lockstep", "--duration", "61", "--seed", "3")
    assert svc.wait(timeout=280) == 0, svc.log()[-3000:]
    sim.stop()
    time.sleep(0.3)
    alerts = obs.get_alerts()
    assert alerts == [], alerts
    st = obs.last_status()
    assert st["t"] >= 59.9 and st["mode"] == "nominal" and st["controller"] == "nominal"
    assert st["fault"] is None
    print(f"\nE2E no-fault 60 s lockstep: 0 alerts; loop p99 {st['loop']['tick_us_p99']} us, "
          f"missed {st['loop']['missed']} of {st['loop']['ticks']}")


def test_simulator_killed_gives_link_lost_within_a_second_and_restart_link_restored(stack):
    svc = stack.service()
    obs = stack.observe()
    sim = stack.sim("--duration", "60", name="sim1")            # real time
    wait_for(lambda: (obs.last_status() or {}).get("t", 0) > 2.0, 30, what="2 s of flight")
    n0 = len(obs.get_alerts())
    sim.kill()
    t_kill = time.monotonic()
    lost, t_rx = obs.wait_alert("link_lost", 3.0, after=n0)
    assert t_rx - t_kill < 1.0, t_rx - t_kill
    wait_for(lambda: (obs.last_status() or {}).get("mode") == "link_lost", 2, what="mode")
    ticks_lost = obs.last_status()["loop"]["ticks"]

    stack.sim("--duration", "60", "--seed", "5", name="sim2")   # clock restarts at 0
    restored, _ = obs.wait_alert("link_restored", 20, after=n0)
    assert restored["seq"] > lost["seq"]
    assert restored["t"] < 0.5                                 # the new vehicle clock
    # the loop flies again: 2 s of ticks on the new clock, mode nominal
    wait_for(lambda: (obs.last_status() or {})["loop"]["ticks"] > ticks_lost + 200, 20,
             what="flight after restore")
    st = obs.last_status()
    assert st["mode"] == "nominal" and 1.5 < st["t"] < 10
    ev = [a["event"] for a in obs.get_alerts()[n0:]]
    assert ev == ["link_lost", "link_restored"], ev            # no spurious fault alert
    print(f"\nE2E link: link_lost {1e3 * (t_rx - t_kill):.0f} ms after SIGKILL of the sim")
    svc.stop()


def test_state_queryable_and_liveliness(stack):
    svc = stack.service("--lockstep", "--duration", "3")
    obs = stack.observe()
    st = obs.query_state("uav1")
    assert st["vehicle"] == "uav1" and st["status"] is None and st["alerts"] == []
    assert st["config"]["mavlink"] == f"udpin:127.0.0.1:{stack.udp}"
    assert st["config"]["lockstep"] is True
    sim = stack.sim("--lockstep", "--duration", "10", "--fault", "aileron:abrupt@1.5")
    wait_for(lambda: any(a["event"] == "fault_detected" for a in obs.get_alerts()), 60,
             what="fault alert")
    st = wait_for(lambda: (lambda s: s if s and s.get("status") else None)(
        obs.query_state("uav1")), 10, what="state with status")
    assert st["status"]["vehicle"] == "uav1"
    assert st["config"]["rate_hz"] == RATE and "nominal" in st["config"]["models"]
    # the service ends by itself (--duration): its token goes, the exit code is 0
    assert svc.wait(timeout=60) == 0
    wait_for(lambda: obs.is_alive("uav1") is False, 5, what="liveliness token to disappear")
    sim.stop()

    # a second service, stopped by SIGTERM: token gone too; alerts published before anyone
    # queried are in the state reply (history)
    svc2 = stack.service(name="service2")
    wait_ready(lambda: obs.is_alive("uav1"), svc2, "second service token")
    wait_ready(lambda: (obs.query_state("uav1") or {}).get("config"), svc2,
               "second service state")
    svc2.p.send_signal(signal.SIGTERM)
    assert svc2.wait(timeout=20) == 0
    wait_for(lambda: obs.is_alive("uav1") is False, 5, what="token gone after SIGTERM")


def test_state_reply_keeps_the_alert_history(stack):
    svc = stack.service("--lockstep")
    sim = stack.sim("--lockstep", "--duration", "4", "--fault", "aileron:abrupt@1.0")
    # nobody subscribed while this flew: the alerts must still be in the history
    assert sim.wait(timeout=60) == 0
    obs = stack.observe()
    st = obs.query_state("uav1")
    events = [a["event"] for a in st["alerts"]]
    assert "fault_detected" in events and "controller_switched" in events, events
    assert [a["seq"] for a in st["alerts"]] == list(range(1, len(events) + 1))
    svc.stop()


def test_real_time_service_stall_raises_no_false_alert_and_a_later_fault_is_still_caught(stack):
    """SIGSTOP the service for 150 ms in a real-time flight: the simulator holds the previous
    command meanwhile. No fault or link alert may follow; a fault injected later is detected.
    The queued samples report what the simulator applied meanwhile (SERVO_OUTPUT_RAW), so the
    service tests them as usual (``late_reported``) rather than predicting through them."""
    onset = 5.0
    svc = stack.service("--duration", "8")
    obs = stack.observe()
    stack.sim("--duration", "9", "--seed", "2", "--fault", f"aileron:abrupt@{onset}")
    wait_for(lambda: (obs.last_status() or {}).get("t", 0) > 3.0, 30, what="3 s of flight")
    svc.p.send_signal(signal.SIGSTOP)
    try:
        time.sleep(0.15)
    finally:
        svc.p.send_signal(signal.SIGCONT)
    assert svc.wait(timeout=60) == 0
    time.sleep(0.3)
    alerts = obs.get_alerts()
    assert all(a["t"] >= onset for a in alerts), alerts
    det = [a for a in alerts if a["event"] == "fault_detected"]
    assert len(det) == 1 and det[0]["actuator"] == "aileron"
    assert 0 < det[0]["t"] - onset <= 2 * T + 1e-9
    lp = obs.last_status()["loop"]
    assert lp["missed"] >= 5 and lp["late_us_max"] > 100_000 and lp["late_reported"] >= 1
