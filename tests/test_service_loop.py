"""The supervisory loop in-process with the real core, driven by a scripted MAVLink vehicle over
loopback UDP: one command per sample, gaps bridged by prediction or resynchronised, half samples
filled, rate inference and checking, link loss and return, --duration."""
from __future__ import annotations

import asyncio
import threading
import time

import pytest

import config
from ftc_mavlink import SERVO_NEUTRAL_US, stamp32
from ftc_service.link import LinkURL
from ftc_service.service import FatalError, Service
from harness import free_udp_port, wait_for

from nettools import Vehicle

pytestmark = pytest.mark.e2e      # processes, sockets, Zenoh (tests/conftest.py)

RATE = 100.0


def service(**keys) -> dict:
    """Config overrides: these [service] keys."""
    return {"service": keys}


class Running:
    """A Service on its own event loop in a thread; always stopped by ``close``."""

    def __init__(self, overrides: dict | None = None, **kw):
        self.cfg = config.load(overrides=overrides or {})
        self.port = free_udp_port()
        self.svc = Service(self.cfg, LinkURL("udpin", "127.0.0.1", self.port), "uavT", **kw)
        self.rc: int | None = None
        self.exc: BaseException | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        wait_for(lambda: self.svc.link is not None and self.svc.link.transport is not None
                 or self.exc, 20, what="service link open")
        if self.cfg.service.rate_hz:
            wait_for(lambda: self.svc.sup.core is not None or self.exc, 20, what="design")
        self.v = Vehicle(("127.0.0.1", self.port))

    def _run(self):
        try:
            self.rc = asyncio.run(self.svc.run())
        except BaseException as exc:  # noqa: BLE001 - reported by the test
            self.exc = exc

    def step(self, k: int, timeout: float = 2.0, attitude=True, aoa=True, servo=False):
        """Send sample k (zeros: the aircraft at trim) and return the command answering it;
        ``servo``: with SERVO_OUTPUT_RAW first, reporting neutral surfaces applied."""
        t = k / RATE
        if servo:
            self.v.send(self.v.mav.servo_output_raw_encode(
                stamp32(round(t * 1e6)), 0, SERVO_NEUTRAL_US, 0, 0, SERVO_NEUTRAL_US, 0, 0, 0, 0))
        if attitude:
            self.v.attitude(t)
        if aoa:
            self.v.aoa(t)
        want = round(t * 1e6)
        return self.v.wait_message("HIL_ACTUATOR_CONTROLS", timeout, lambda m: m.time_usec == want)

    def close(self):
        if self.svc.loop is not None and self.thread.is_alive():
            self.svc.loop.call_soon_threadsafe(self.svc.stop)
        self.thread.join(10)
        self.v.close()
        assert not self.thread.is_alive()


@pytest.fixture
def running():
    made = []

    def make(overrides=None, **kw):
        r = Running(overrides, **kw)
        made.append(r)
        return r
    yield make
    for r in made:
        r.close()


def test_one_command_per_sample_with_its_time_and_lockstep_flag(running):
    r = running(service(rate_hz=RATE), lockstep=True)
    for k in range(30):
        cmd = r.step(k)
        assert cmd.flags & 1
        assert -1.0 <= cmd.controls[0] <= 1.0 and -1.0 <= cmd.controls[2] <= 1.0
    # the command leaves before the tick's bookkeeping ends: allow the service thread a moment
    wait_for(lambda: r.svc.sup.n_ticks == 30, 1.0, what="30 ticks")
    assert r.svc.sup.counters["predicted"] == 0 and r.svc.sup.counters["resyncs"] == 0
    assert not r.svc.sup.alerts, r.svc.sup.alerts            # the aircraft at trim is fault-free


def paced_ticks(r, n: int = 20) -> tuple[int, float]:
    """Samples 0 .. n-1 sent paced like the vehicle's clock (RATE) from now, all answered;
    returns the service's missed counter then (the floor: a loaded machine may make some of
    them late) and the clock's start (time.monotonic, s: sample k is due at t_start + k / RATE)."""
    t_start = time.monotonic()
    for k in range(n):
        time.sleep(max(0.0, t_start + k / RATE - time.monotonic()))
        r.step(k)
    wait_for(lambda: r.svc.sup.n_ticks == n, 10.0, what=f"{n} ticks")
    return int(r.svc.sup.counters["missed"]), t_start


def test_short_gap_is_predicted_long_gap_resynchronises(running):
    r = running(service(rate_hz=RATE, max_predicted_periods=5))
    for k in range(20):
        assert not r.step(k).flags & 1               # not lockstep: bit 0 clear
    r.step(23)                                       # samples 20..22 lost: 3 predicted
    assert r.svc.sup.counters["predicted"] == 3 and r.svc.sup.counters["resyncs"] == 0
    r.step(24)
    r.step(40)                                       # 15 lost > 5: estimators re-initialised
    assert r.svc.sup.counters["resyncs"] == 1 and r.svc.sup.counters["predicted"] == 3
    for k in range(41, 60):
        r.step(k)
    assert not [a for a in r.svc.sup.alerts if a.event.startswith("fault")], r.svc.sup.alerts


def test_half_sample_is_filled_from_the_prediction_and_answered(running):
    r = running(service(rate_hz=RATE))
    for k in range(10):
        r.step(k)
    t0 = time.monotonic()
    r.step(10, aoa=False)                            # AOA_SSA lost: answered after T/2
    assert time.monotonic() - t0 < 0.5
    r.step(11, attitude=False)
    assert r.svc.sup.counters["filled"] == 2
    r.step(12)
    assert r.svc.link.counters["partial_no_aoa"] == 1
    assert r.svc.link.counters["partial_no_att"] == 1


def test_rate_is_inferred_from_the_telemetry(running):
    r = running(service(rate_hz=0.0), lockstep=True)
    for k in range(12):
        r.step(k)                                    # first samples answered with neutral
    wait_for(lambda: r.svc.sup.core is not None, 10, what="design")
    assert r.svc.sup.rate_hz == RATE and r.svc.sup.rate_source == "telemetry"
    assert r.svc.summary()["models"][0] == "nominal"
    assert r.svc.sup.n_ticks >= 6


def test_configured_rate_that_the_telemetry_contradicts_is_refused(running):
    r = running(service(rate_hz=50.0))
    for k in range(8):
        try:
            r.v.sample(k / RATE)
        except OSError:
            break
        time.sleep(0.01)
    wait_for(lambda: not r.thread.is_alive(), 10, what="service to stop")
    assert isinstance(r.exc, FatalError)
    assert "service.rate_hz" in str(r.exc)


def test_link_loss_stops_commands_and_return_reinitialises(running):
    r = running(service(rate_hz=RATE, link_loss_periods=10))
    for k in range(20):
        r.step(k)
    t_silent = time.monotonic()
    wait_for(lambda: any(a.event == "link_lost" for a in r.svc.sup.alerts), 2.0,
             what="link_lost")
    assert time.monotonic() - t_silent < 1.0
    assert r.svc.mode() == "link_lost"
    lost = [a for a in r.svc.sup.alerts if a.event == "link_lost"][0]
    assert lost.t == pytest.approx(19 / RATE) and lost.vehicle == "uavT"
    # the vehicle comes back with its clock restarted at 0: accepted, estimators re-initialised
    for k in range(0, 20):
        r.step(k)
    ev = [a.event for a in r.svc.sup.alerts]
    assert ev == ["link_lost", "link_restored"], ev
    assert [a.seq for a in r.svc.sup.alerts] == [1, 2]
    assert r.svc.mode() == "nominal"


def test_lockstep_slow_or_paused_vehicle_is_not_lost_a_silent_one_is(running):
    """Lockstep link loss is the vehicle's silence on the wall clock, not periods of it
    (Supervisor.loss_timeout_s): a vehicle slowed to one sample per 0.6 s (as a loaded machine
    stalls a lockstep simulator) and one paused 4 s that heartbeats raise no link_lost (the
    rule before, 25 periods = 250 ms of wall-clock silence, raised one at the first slow
    sample); one that falls silent raises it after service.lockstep_link_loss_s (3 s)."""
    r = running({"service": {"rate_hz": RATE}}, lockstep=True)      # the defaults otherwise
    for k in range(10):
        r.step(k)
    for k in range(10, 14):                          # slowed: 0.6 s of wall clock per sample
        time.sleep(0.6)
        r.step(k)
    for _ in range(4):                               # paused 4 s, heartbeating at 1 Hz
        r.v.heartbeat()
        time.sleep(1.0)
    r.step(14)
    wait_for(lambda: r.svc.sup.n_ticks == 15, 2.0, what="15 ticks")
    assert not r.svc.sup.alerts, r.svc.sup.alerts
    assert r.svc.link.counters["heartbeat_in"] >= 4
    # silent for good: found lost once 3 s have passed since its last sample, within a bound
    wait_for(lambda: r.svc.sup.lost, 10.0, what="link_lost")
    lost = [a for a in r.svc.sup.alerts if a.event == "link_lost"]
    assert len(lost) == 1 and lost[0].silence_s >= 3.0, lost
    assert lost[0].t == pytest.approx(14 / RATE)
    assert r.svc.mode() == "link_lost"


def test_duration_is_vehicle_time(running):
    r = running(service(rate_hz=RATE), duration_s=0.5)
    k = 0
    while r.thread.is_alive() and k < 200:
        try:
            r.step(k, timeout=0.5)
        except AssertionError:
            break
        k += 1
    r.thread.join(5)
    assert not r.thread.is_alive() and r.rc == 0 and r.exc is None
    assert 50 <= k <= 52, k                          # stopped at t = 0.5 s of vehicle time


def test_lockstep_sample_held_during_a_slow_design_is_answered_without_link_loss(running):
    from ftc_service import core as core_mod
    from ftc_service.core.design import design

    def slow_design(cfg, rate):
        time.sleep(0.6)                              # longer than link_loss_periods * T
        return design(cfg, rate)
    consts = {k: getattr(core_mod, k) for k in ("KINDS", "EVENT_DETECTED", "EVENT_CLEARED",
                                                 "EVENT_SWITCHED", "EVENT_UNRECOVERABLE")}
    api = (slow_design, lambda d: core_mod.Core(d, batch=1), consts)
    r = running(service(rate_hz=0.0), lockstep=True, core_api=api)
    for k in range(5):
        r.step(k)                                    # neutral answers while inferring
    t0 = time.monotonic()
    r.step(5, timeout=5.0)                           # held until the design is ready
    assert time.monotonic() - t0 >= 0.5
    for k in range(6, 10):
        r.step(k)
    assert r.svc.sup.core is not None and not r.svc.sup.alerts, r.svc.sup.alerts


def test_lockstep_resent_sample_is_answered_again_without_stepping(running):
    r = running(service(rate_hz=RATE), lockstep=True)
    for k in range(10):
        first = r.step(k)
    wait_for(lambda: r.svc.sup.n_ticks == 10, 1.0, what="10 ticks")
    again = r.step(9)                                # the vehicle re-sends the pending sample
    assert again.time_usec == first.time_usec and list(again.controls) == list(first.controls)
    assert r.svc.sup.counters["reanswered"] >= 1 and r.svc.sup.n_ticks == 10
    r.step(10)
    wait_for(lambda: r.svc.sup.n_ticks == 11, 1.0, what="11 ticks")


def test_vehicle_back_at_another_rate_is_redesigned_for(running):
    r = running({"service": {"rate_hz": 0.0, "lockstep_link_loss_s": 0.1}}, lockstep=True)
    for k in range(12):
        r.step(k)
    wait_for(lambda: r.svc.sup.core is not None, 10, what="design")
    assert r.svc.sup.rate_hz == RATE
    wait_for(lambda: r.svc.sup.lost, 2.0, what="link_lost")
    # back at 50 Hz with a fresh clock: every sample is still answered, then the design follows
    for k in range(20):
        t = k / 50.0
        r.v.attitude(t)
        r.v.aoa(t)
        want = round(t * 1e6)
        r.v.wait_message("HIL_ACTUATOR_CONTROLS", 3.0, lambda m, want=want: m.time_usec == want)
    wait_for(lambda: r.svc.sup.rate_hz == 50.0 and r.svc.sup.core is not None, 5, what="re-design")
    assert r.svc.sup.counters["redesigns"] == 1
    assert [a.event for a in r.svc.sup.alerts] == ["link_lost", "link_restored"]


def test_real_time_stall_counts_as_missed_ticks(running):
    """The glue's clock: a loop blocked for 150 ms reads the samples that came meanwhile late;
    their ticks count as missed (latency from each datagram's kernel receive time) and show in
    late_us_max. Samples the vehicle itself sends 150 ms late are answered on time: counted
    late_network, not missed (before, they were missed too: the service's counter charged the
    vehicle's lateness to the loop). (That on-time ticks are not missed is the supervisor's, on
    a deterministic clock: test_supervisor. Here the paced ticks before the stall are the
    floor: a loaded machine may make some of them late too.)"""
    r = running({"service": {"rate_hz": RATE}})
    floor, t_start = paced_ticks(r)
    blocked = threading.Event()

    def block():
        blocked.set()
        time.sleep(0.15)                             # the service's loop blocked 150 ms
    assert r.svc.loop is not None
    r.svc.loop.call_soon_threadsafe(block)
    assert blocked.wait(5.0)
    for k in range(20, 25):                          # on the vehicle's clock, read late
        time.sleep(max(0.0, t_start + k / RATE - time.monotonic()))
        r.v.sample(k / RATE)
    r.v.wait_message("HIL_ACTUATOR_CONTROLS", 5.0, lambda m: m.time_usec == round(24e6 / RATE))
    wait_for(lambda: r.svc.sup.n_ticks == 25, 10.0, what="25 ticks")
    assert r.svc.sup.counters["missed"] - floor == 5
    assert r.svc.sup.loop_stats(time.monotonic()).to_dict()["late_us_max"] > 100_000
    missed, network = r.svc.sup.counters["missed"], r.svc.sup.counters["late_network"]
    time.sleep(0.15)                                 # the vehicle 150 ms behind its clock...
    for k in range(25, 30):                          # ...its late samples answered at once
        r.step(k)
    wait_for(lambda: r.svc.sup.n_ticks == 30, 10.0, what="30 ticks")
    d_missed = r.svc.sup.counters["missed"] - missed
    d_network = r.svc.sup.counters["late_network"] - network
    # each came late; unless a loaded machine delayed the tick itself too, not by us
    assert d_missed + d_network == 5 and d_network >= 1, (d_missed, d_network)


def test_real_time_stall_does_not_raise_a_fault_and_reinitialises_after_catching_up(running):
    """The vehicle held the previous command while the loop was stalled, so the queued samples
    do not match the commands the core assumed: predict through them, then re-initialise."""
    r = running({"service": {"rate_hz": RATE}})
    t_start = time.monotonic()
    for k in range(30):
        time.sleep(max(0.0, t_start + k / RATE - time.monotonic()))
        r.step(k)
    time.sleep(0.2)                                  # a 200 ms stall (behind the vehicle)
    t_start = time.monotonic() - 30 / RATE - 0.2
    for k in range(30, 80):
        time.sleep(max(0.0, t_start + k / RATE - time.monotonic()))
        r.step(k)
    c = r.svc.sup.counters
    # (exactly one stall and one re-initialisation on a deterministic clock: test_supervisor;
    # here a loaded machine may preempt the loop into another one)
    assert c["stalls"] >= 1 and c["resyncs"] >= 1 and c["predicted_late"] >= 1, c
    assert not r.svc.sup.alerts, r.svc.sup.alerts


def test_real_time_stall_with_the_applied_input_keeps_testing(running):
    """The same stall, the vehicle reporting what it applied with each sample: the queued
    samples say what it held, so they are tested as usual; nothing to re-initialise."""
    r = running({"service": {"rate_hz": RATE}})
    t_start = time.monotonic()
    for k in range(30):
        time.sleep(max(0.0, t_start + k / RATE - time.monotonic()))
        r.step(k, servo=True)
    time.sleep(0.2)
    t_start = time.monotonic() - 30 / RATE - 0.2
    for k in range(30, 80):
        time.sleep(max(0.0, t_start + k / RATE - time.monotonic()))
        r.step(k, servo=True)
    c = r.svc.sup.counters
    assert c["stalls"] >= 1 and c["late_reported"] >= 1, c
    assert c["predicted_late"] == 0 and c["resyncs"] == 0, c
    assert c["applied"] >= 70, c
    assert not r.svc.sup.alerts, r.svc.sup.alerts


def test_resync_keeps_a_declared_fault_and_the_active_controller(running):
    """A persistent fault declared, then a gap longer than service.max_predicted_periods (a
    resync): only the estimators restart. The fault stays declared (one fault_detected, no
    fault_cleared) and the controller flying the fault stays active. (Before, the resync reset
    the whole core, which forgot both while the service's fault record stayed open: the same
    fault was declared a second time.)"""
    import numpy as np

    from ftc_service.core.design import design
    from ftc_service.evaluation.scenario import fault_rows, vehicle
    r = running({"service": {"rate_hz": RATE, "max_predicted_periods": 5}}, lockstep=True)
    d = design(r.cfg, RATE)
    veh = vehicle(d, fault_rows([config.parse_fault_spec("aileron:abrupt@1:magnitude=0.3")]))
    lim = d.model.limit_rad
    rng = np.random.default_rng(2)
    std_v = np.asarray(d.cfg.sensor_noise.std, float)
    std_d = np.sqrt(np.asarray(d.cfg.disturbance.psd, float) * RATE)
    flown = np.zeros((1, 2))
    controllers = {}
    for k in range(600):
        y = (veh.output() + rng.standard_normal((1, d.model.m)) * std_v)[0]
        if not 300 <= k < 310:                       # 10 samples lost: a resync at k = 310
            r.v.sample(k / RATE, beta=y[0], p=y[1], r=y[2], phi=y[3], psi=y[4])
            want = round(k / RATE * 1e6)
            cmd = r.v.wait_message("HIL_ACTUATOR_CONTROLS", 2.0,
                                   lambda m, want=want: m.time_usec == want)
            flown = np.array([[cmd.controls[0] * lim[0], cmd.controls[2] * lim[1]]])

            def ticked(want: int = want) -> bool:
                return r.svc.sup.last_t_us == want
            wait_for(ticked, 1.0, what="tick")
            controllers[k] = int(r.svc.sup.last_res.controller[0])
        veh.advance(k, flown, rng.standard_normal((1, 2)) * std_d)
    assert r.svc.sup.counters["resyncs"] == 1
    events = [a.event for a in r.svc.sup.alerts]
    assert events.count("fault_detected") == 1, r.svc.sup.alerts
    assert "fault_cleared" not in events, r.svc.sup.alerts
    assert r.svc.sup.alerts[0].fault.actuator == "aileron"
    assert controllers[299] != 0                     # a fault model flies the aircraft ...
    assert all(controllers[k] == controllers[299] for k in range(310, 600)), controllers
    assert bool(r.svc.sup.last_res.fault[0]) and r.svc.sup.fault.active


def test_loop_trace_records_every_tick_and_the_loop_s_other_work(running, monkeypatch, tmp_path):
    """FTC_LOOP_TRACE (ftc_service.looptrace): each tick's kernel receive, start and send on the
    loop's clock in that order, its compute time, and the status snapshots beside them; the
    service's exit line gives the run's latency percentiles (benchmarks.bench_loop reads them)."""
    path = tmp_path / "trace.json"
    monkeypatch.setenv("FTC_LOOP_TRACE", str(path))
    r = running({"service": {"rate_hz": RATE, "status_hz": 50.0}})
    for k in range(20):
        r.step(k)
    wait_for(lambda: r.svc.sup.n_ticks == 20, 10.0, what="20 ticks")
    time.sleep(0.1)                                  # a few status snapshots meanwhile
    r.close()
    import json
    tr = json.loads(path.read_text())
    assert tr["meta"]["rate_hz"] == RATE and len(tr["sent"]) == 20
    for a, b, s in zip(tr["arrived"], tr["began"], tr["sent"], strict=True):
        assert 0 < a <= b <= s
    assert all(t > 0 for t in tr["tick_us"])
    assert any(kind == "status" for kind, _, _ in tr["events"])
    assert "latency p50 " in tr["meta"]["summary"] and " us (run)" in tr["meta"]["summary"]


def test_status_snapshot_is_taken_after_a_command_while_telemetry_flows(running):
    """Every 1 / status_hz the status snapshot is taken by the first tick past its due time,
    once that tick's command has left (never between a sample and its command); the status
    task takes it only when no tick came for half a status period (here once the vehicle has
    gone silent, and in any gap that long of the test's own pacing). The bus is real and
    publishes each one (to nobody)."""
    from ftc_service.bus import Bus
    from harness import free_tcp_port
    bus = Bus("uavT", listen=[f"tcp/127.0.0.1:{free_tcp_port()}"])
    status_hz = 20.0
    try:
        r = running({"service": {"rate_hz": RATE, "status_hz": status_hz}}, bus=bus)
        r.step(0)
        wait_for(lambda: r.svc.sup.n_ticks == 1, 10.0, what="first tick")
        before = dict(r.svc.status_taken)
        sent, t_start = [], time.monotonic()
        for k in range(1, 61):                       # 0.6 s at 100 Hz: ~12 status periods
            time.sleep(max(0.0, t_start + k / RATE - time.monotonic()))
            sent.append(time.monotonic())
            r.step(k)
        wait_for(lambda: r.svc.sup.n_ticks == 61, 10.0, what="61 ticks")
        flowing = dict(r.svc.status_taken)
        # (a send gap that long: the test's pacing or the service stalled; one more at the end)
        gaps = sum(b - a >= 0.5 / status_hz for a, b in zip(sent, sent[1:], strict=False))
        assert flowing.get("tick", 0) - before.get("tick", 0) >= 4, (before, flowing)
        assert flowing.get("task", 0) - before.get("task", 0) <= gaps + 1, (before, flowing,
                                                                            gaps)
        # silence: the link is lost, the status task keeps the status going
        wait_for(lambda: r.svc.mode() == "link_lost", 10.0, what="link lost")
        task = r.svc.status_taken["task"]
        wait_for(lambda: r.svc.status_taken["task"] >= task + 3, 10.0,
                 what="status snapshots by the status task")
        assert r.svc.status_taken["tick"] == flowing.get("tick", 0)
        wait_for(lambda: bus.stats["status_sent"] >= 5, 10.0, what="status published")
        r.close()
    finally:
        bus.close()
