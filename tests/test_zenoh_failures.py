"""Faults of the bus, with real processes: the Zenoh peer the service should connect to is
absent at start; the only subscriber (an ``ftc-monitor`` process) is stalled with SIGSTOP while
alerts are published to it; the subscriber is SIGKILLed mid-flight (both with the absent peer
too). In every case the loop's timing is unchanged (no missed tick beyond machine noise, tick p99
within a generous bound of flights with no bus fault before and after, the floor measured in the
same test) and the
alerts published while nobody (or only a stalled subscriber) listened are available afterwards
through the ``state`` queryable (the last N alerts).

Each run is a 20-simulated-second lockstep flight with an abrupt aileron fault at 10 s (alerts:
fault_detected, controller_switched, ...); the tick figures come from the service's own status
(its 2000-tick window covers the whole flight).
"""
from __future__ import annotations

import json
import signal
import socket

import pytest

from harness import Proc, free_tcp_port, free_udp_port, processes, py, wait_for, wait_ready

from nettools import ZenohObserver

pytestmark = pytest.mark.e2e      # processes, sockets, Zenoh (tests/conftest.py)

FLIGHT_S = 20
ONSET = 10.0


def flight(tmp_path, name: str, subscriber: str | None, absent_peer: bool = True) -> dict:
    """One lockstep flight; ``subscriber``: None, "stalled" or "killed"; ``absent_peer``: the
    service also connects to a Zenoh endpoint where nobody listens. Returns the state reply
    queried after the flight, with the subscriber gone."""
    udp, zport = free_udp_port(), free_tcp_port()
    zep = f"tcp/127.0.0.1:{zport}"
    # nobody listens there: the port is held bound but not listening (connects are refused),
    # so no other process on the machine can take it while the service keeps retrying
    hold = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    hold.bind(("127.0.0.1", 0))
    absent = f"tcp/127.0.0.1:{hold.getsockname()[1]}"
    # in lockstep the link is found lost after 3 s of the vehicle's silence
    # (Supervisor.loss_timeout_s): a stalled simulator process (0.34 s at load 14 here) is the
    # machine's, not the bus's; a loop blocked by the bus is seen in its ticks (its own
    # watchdog does not call its own stall a lost link)
    obs = None
    mon = None
    with processes() as procs:
        try:
            svc = Proc(py("-m", "ftc_service", "--mavlink", f"udpin:127.0.0.1:{udp}",
                          "--zenoh-listen", zep,
                          *(("--zenoh-connect", absent) if absent_peer else ()),
                          "--vehicle", "uav1", "--lockstep"),
                       tmp_path / f"{name}-service.log")
            procs.append(svc)
            if subscriber:
                mon = Proc(py("-m", "ftc_monitor.monitor", "--zenoh-connect", zep, "--json",
                              "--duration", "120"), tmp_path / f"{name}-monitor.log")
                procs.append(mon)
                wait_ready(lambda: '"service_alive"' in mon.log(), svc, "monitor subscribed")
                if subscriber == "stalled":
                    mon.p.send_signal(signal.SIGSTOP)
            else:
                wait_ready(lambda: "design" in svc.log() or "service uav1" in svc.log(), svc,
                           "service up")
            sim = Proc(py("-m", "sim_bridge", "--mavlink", f"udpout:127.0.0.1:{udp}",
                          "--lockstep", "--duration", str(FLIGHT_S), "--seed", "3", "--fault",
                          f"aileron:abrupt@{ONSET}"), tmp_path / f"{name}-sim.log")
            procs.append(sim)
            if subscriber == "killed":
                assert mon is not None
                wait_for(lambda: '"fault_detected"' in mon.log(), 60, what="monitor saw alert")
                mon.kill()
            assert sim.wait(timeout=120) == 0, sim.log()[-2000:]
            if mon is not None and subscriber == "stalled":
                # still stopped: it must have received nothing of the alerts meanwhile
                assert '"fault_detected"' not in mon.log()
                mon.kill()
            assert svc.poll() is None, svc.log()[-2000:]
            obs = ZenohObserver(zep, vehicle="uav1")          # a late ground station
            st = wait_for(lambda: _after_flight(obs), 20, interval=0.1, what="state")
            svc.stop()
            return st
        finally:
            if obs is not None:
                obs.close()
            hold.close()


def _after_flight(obs: ZenohObserver) -> dict | None:
    """The state reply once its status is the flight's last: the service takes a status
    snapshot right after a tick when one is due, else within 1.5 status periods of the last
    tick (``Service._status_task``); a lockstep flight runs ~30x real time here, so a state
    queried sooner after the simulator exits may still hold the snapshot of ~0.1 s of
    simulated time before the end (1892 ticks of 2000 on a fresh clone). Never returning
    the last one fails the test (``wait_for``'s 20 s)."""
    st = obs.query_state("uav1")
    if st and st["status"]["t"] >= FLIGHT_S - 0.05:
        return st
    return None


@pytest.mark.slow
def test_absent_peer_stalled_and_killed_subscribers_do_not_change_the_loop(tmp_path):
    # the floor: flights with no bus fault at all (no absent peer, no subscriber), before and
    # after the faulted ones (the machine's load moves it; the larger of the two bounds what the
    # same loop does with no bus fault)
    runs = {}
    for name, sub, absent in (("floor", None, False), ("absent", None, True),
                              ("stalled", "stalled", True), ("killed", "killed", True),
                              ("floor2", None, False)):
        runs[name] = flight(tmp_path, name, sub, absent)
    figs, missed = {}, {}
    for name, st in runs.items():
        lp = st["status"]["loop"]
        figs[name], missed[name] = lp["tick_us_p99"], lp["missed"]
        # (startup samples: neutral); the whole loop dict in the message, not pytest's
        # shortened repr: a short count says which counter took the samples
        assert lp["ticks"] >= FLIGHT_S * 100 - 20, f"{name}: {json.dumps(lp)}"
        # the alerts of the flight are in the state reply, in order
        ev = [a["event"] for a in st["alerts"]]
        assert ev[:1] == ["fault_detected"] and "controller_switched" in ev, (name, ev)
        assert [a["seq"] for a in st["alerts"]] == list(range(1, len(ev) + 1)), (name, ev)
        assert all(a["t"] >= ONSET for a in st["alerts"]), (name, st["alerts"])
    # no missed tick beyond machine noise: 5, or 0.5 % of the ticks (another process preempting
    # the loop > 10 ms on a loaded 2-CPU box), plus twice what the floor flights missed when the
    # machine was noisier than that; a loop that waited on a stalled subscriber would stall the
    # lockstep flight itself. A loop that waited on the bus would show ticks of tens of
    # milliseconds too: tick p99 against the floor's. How fast the tick is, is
    # benchmarks/bench_zenoh's (status() and the loop latency with a sleeping or SIGSTOPped
    # subscriber beside its own baseline).
    base = max(figs["floor"], figs["floor2"])
    base_missed = max(missed["floor"], missed["floor2"])
    ticks = FLIGHT_S * 100
    for name in ("absent", "stalled", "killed"):
        assert missed[name] <= max(5, ticks // 200) + 2 * base_missed, (name, missed)
        assert figs[name] < max(3.0 * base, base + 1500.0), (name, figs)
    print(f"\nZenoh faults, lockstep {FLIGHT_S} s flights, tick p99 us: {figs}, missed {missed}")


def test_state_reply_keeps_exactly_the_last_n_alerts_published_to_nobody():
    """In-process bus, nobody subscribed while 7 alerts go out: a ground station that comes
    later gets the last ``alert_history`` (3) of them, in order, from the state reply."""
    from ftc_service.bus import Bus
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    bus = Bus("uav7", listen=[ep], alert_history=3).open()
    obs = None
    try:
        for i in range(1, 8):
            assert bus.publish_alert({"event": "link_lost", "vehicle": "uav7", "t": float(i),
                                      "seq": i})
        wait_for(lambda: bus.pending_alerts() == 0, 5, what="alerts sent to nobody")
        obs = ZenohObserver(ep, vehicle="uav7")
        st = wait_for(lambda: obs.query_state("uav7"), 10, interval=0.1, what="state reply")
        assert [a["seq"] for a in st["alerts"]] == [5, 6, 7], st["alerts"]
        assert obs.get_alerts() == []                 # they were not re-published
    finally:
        if obs is not None:
            obs.close()
        bus.close()
