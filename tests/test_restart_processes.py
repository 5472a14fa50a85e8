"""Crashes and restarts with real processes on loopback (free ports, bounded waits, every process
stopped): the service SIGKILLed mid-flight and restarted; the simulator restarted under a running
service in lockstep (the real-time case is in test_e2e_service.py)."""
from __future__ import annotations

import csv
import re
import time

import numpy as np
import pytest

from harness import Proc, free_tcp_port, free_udp_port, processes, py, wait_for, wait_ready

from nettools import ZenohObserver, tlog_statustexts

pytestmark = pytest.mark.e2e      # processes, sockets, Zenoh (tests/conftest.py)

RATE = 100.0


def sim_time_of(log: str, pattern: str) -> float | None:
    """Simulated time ``t=X s`` of the first simulator log line matching ``pattern``."""
    m = re.search(r"t=([0-9.]+) s " + pattern, log)
    return float(m.group(1)) if m else None


def test_service_sigkilled_failsafe_then_restarted_resumes_control_without_fault(tmp_path):
    udp, zport = free_udp_port(), free_tcp_port()
    zep = f"tcp/127.0.0.1:{zport}"
    svc_args = py("-m", "ftc_service", "--mavlink", f"udpin:127.0.0.1:{udp}",
                  "--zenoh-listen", zep, "--vehicle", "uav1")
    observers: list[ZenohObserver] = []          # closed at the end
    with processes() as procs:
        try:
            svc1 = Proc(svc_args, tmp_path / "service1.log")
            procs.append(svc1)
            obs1 = ZenohObserver(zep, vehicle="uav1", proc=svc1)
            observers.append(obs1)
            wait_ready(lambda: obs1.is_alive("uav1"), svc1, "first service")
            sim = Proc(py("-m", "sim_bridge", "--mavlink", f"udpout:127.0.0.1:{udp}",
                          "--duration", "60", "--seed", "9", "--tlog", str(tmp_path / "sim.tlog"),
                          "--truth", str(tmp_path / "truth.csv")), tmp_path / "sim.log")
            procs.append(sim)
            wait_for(lambda: (obs1.last_status() or {}).get("t", 0) > 2.0, 30,
                     what="2 s of flight")

            # SIGKILL: no goodbye; the simulator's command timeout (0.5 s) must take over
            assert "failsafe engaged" not in sim.log()
            st_kill = obs1.last_status()
            assert st_kill is not None
            t_flown = st_kill["t"]                  # vehicle time the service had answered
            svc1.kill()
            t_kill = time.monotonic()
            wait_for(lambda: "failsafe engaged (neutral)" in sim.log(), 10,
                     what="simulator failsafe")
            t_fs = time.monotonic()
            obs1.close()
            observers.remove(obs1)
            time.sleep(0.5)                              # flying on neutral surfaces meanwhile

            # restart: control resumes once the new service is up (how fast a service starts
            # flying is benchmarks/bench_startup's: start to the first core command, beside a
            # bare responder's floor in the same run; a wall-clock bound here only measured
            # the machine's load: 1.34-1.78 s at load 13-17)
            svc2 = Proc(svc_args, tmp_path / "service2.log")
            procs.append(svc2)
            obs2 = ZenohObserver(zep, vehicle="uav1", proc=svc2)
            observers.append(obs2)
            wait_ready(lambda: obs2.is_alive("uav1"), svc2, "restarted service")
            t_up = time.monotonic()
            wait_for(lambda: "failsafe released" in sim.log(), 30, what="failsafe released")
            st = wait_for(lambda: (lambda s: s if s and s.get("controller") else None)(
                obs2.last_status()), 30, what="the core flying again")
            t_ctrl = time.monotonic()
            t_restart_sim = st["t"]
            # estimators re-converge, no spurious fault: 4 s of nominal flight
            wait_for(lambda: (obs2.last_status() or {}).get("t", 0) > t_restart_sim + 4.0, 20,
                     what="4 s after the restart")
            settled = obs2.last_status()
            assert settled is not None
            assert obs2.get_alerts() == [], obs2.get_alerts()
            assert settled["mode"] == "nominal" and settled["fault"] is None, settled
            sim_log = sim.log()
            sim.stop()
        finally:
            for o in observers:
                o.close()

    # the simulator said so: log lines and STATUSTEXT to the ground
    t_engaged = sim_time_of(sim_log, r"failsafe engaged \(neutral\)")
    t_released = sim_time_of(sim_log, "failsafe released")
    assert t_engaged is not None and t_released is not None and t_released > t_engaged
    # the timeout in simulated time (it was "0.3 < wall s from the kill to the log line < 1.5",
    # which measured the load as much: the simulator's real-time clock slips on a loaded box):
    # engaged 0.5 s (at most a physics sub-step more) after the last command arrived, and that
    # was the killed service's: it was answering until the kill (no command for 0.5 s before)
    m = re.search(r"failsafe engaged \(neutral\): no command for ([0-9.]+) s", sim_log)
    assert m is not None, sim_log[-2000:]
    quiet_s = float(m.group(1))
    assert 0.5 - 5e-4 <= quiet_s <= 0.5 + 1.0 / RATE + 5e-4, quiet_s     # (logged to 1 ms)
    assert t_engaged - quiet_s >= t_flown - 1.0 / RATE, (t_engaged, quiet_s, t_flown)
    texts = [t for _, t in tlog_statustexts(tmp_path / "sim.tlog", component=1)]
    assert any("failsafe neutral" in t for t in texts), texts
    assert any("failsafe released" in t for t in texts), texts
    # the surfaces went to neutral during the outage, the roll stayed bounded after it
    with open(tmp_path / "truth.csv") as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["t"]) for r in rows])
    phi = np.array([float(r["phi"]) for r in rows])
    fs = np.array([r["failsafe"] in ("1", "True", "true") for r in rows])
    delta = np.array([[float(r["delta_aileron"]), float(r["delta_rudder"])] for r in rows])
    assert fs.sum() > 0.8 * (t_released - t_engaged) * RATE, fs.sum()      # ~one row / period
    assert np.all(delta[fs] == 0.0), delta[fs][:5]
    # a second after the restarted core flies (vehicle time of its first status with a
    # controller: the neutral commands of its start-up, as long as the machine makes them,
    # fly like the failsafe), the roll is back within the nominal flight's band
    after = t > t_restart_sim + 1.0
    assert after.sum() > 200 and np.max(np.abs(phi[after])) < 0.1, np.max(np.abs(phi[after]))
    print(f"\nservice SIGKILL: failsafe {1e3 * (t_fs - t_kill):.0f} ms after the kill (sim "
          f"t={t_engaged:.3f}..{t_released:.3f} s on neutral surfaces); restarted service "
          f"flying {1e3 * (t_ctrl - t_up):.0f} ms after its token appeared; 0 alerts")


def test_lockstep_simulator_restarted_under_the_service_link_lost_restored_no_fault(tmp_path):
    udp, zport = free_udp_port(), free_tcp_port()
    zep = f"tcp/127.0.0.1:{zport}"
    # the link found lost after 1 s of the vehicle's silence (the default 3 s: three of its
    # heartbeats; a loaded machine stalls a simulator for a third of a second)
    cfg = tmp_path / "link.toml"
    cfg.write_text("[service]\nlockstep_link_loss_s = 1.0\n")
    obs = None
    with processes() as procs:
        try:
            svc = Proc(py("-m", "ftc_service", "--mavlink", f"udpin:127.0.0.1:{udp}",
                          "--zenoh-listen", zep, "--vehicle", "uav1", "--lockstep",
                          "--config", str(cfg)),
                       tmp_path / "service.log")
            procs.append(svc)
            obs = ZenohObserver(zep, vehicle="uav1", proc=svc)
            wait_ready(lambda: obs.is_alive("uav1"), svc, "service")
            sim_args = ["--mavlink", f"udpout:127.0.0.1:{udp}", "--lockstep", "--duration",
                        "600"]
            sim1 = Proc(py("-m", "sim_bridge", *sim_args, "--seed", "1"), tmp_path / "sim1.log")
            procs.append(sim1)
            wait_for(lambda: (obs.last_status() or {}).get("t", 0) > 5.0, 30, what="5 s")
            sim1.kill()
            lost, _ = obs.wait_alert("link_lost", 10)
            st = obs.last_status()
            assert st is not None
            ticks = st["loop"]["ticks"]
            procs.append(Proc(py("-m", "sim_bridge", *sim_args, "--seed", "2"),
                              tmp_path / "sim2.log"))
            restored, _ = obs.wait_alert("link_restored", 20)
            assert restored["t"] < 0.5 and restored["seq"] > lost["seq"]
            wait_for(lambda: (obs.last_status() or {})["loop"]["ticks"] > ticks + 1000, 30,
                     what="10 s of lockstep flight on the new clock")
            st = obs.last_status()
            assert st is not None
            # (no "missed == 0" here: in lockstep nothing is late for the vehicle, and a loaded
            # machine makes some ticks slow; the property is the mode, the fault and the alerts)
            assert st["mode"] == "nominal" and st["fault"] is None
            assert [a["event"] for a in obs.get_alerts()] == ["link_lost", "link_restored"]
        finally:
            if obs is not None:
                obs.close()
