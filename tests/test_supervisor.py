"""The supervisor sans-IO (``ftc_service.supervisor``): samples and loop times in, actions out.

No sockets, no event loop, no clock: every test hands the real core's supervisor
:class:`~ftc_service.telemetry.Sample` records with the loop time they are handled at (chosen by the
test) and checks the actions and counters. Covered: one command per sample, gaps predicted or
resynchronised (a declared fault and its controller survive a resync), half samples filled,
a stall of the loop (missed ticks, prediction through the unreported samples, re-initialisation
once caught up), network jitter, link lost / restored, rate inference with a held lockstep
sample, a repeated lockstep sample, --duration, the events-to-alerts mapping with its STATUSTEXT
and JSON, status snapshots of copies.
"""
from __future__ import annotations

import logging
import math

import numpy as np
import pytest

import config
from ftc_mavlink import mavlink as mavlink2
from ftc_service.core.design import design
from ftc_service.evaluation.scenario import fault_rows, vehicle
from ftc_service.records import (
    ControllerSwitched,
    FaultCleared,
    FaultDetected,
    LinkLost,
    LinkRestored,
    Status,
)
from ftc_service.supervisor import (
    Command,
    ResetPairer,
    SetPeriod,
    StartDesign,
    StatusText,
    Stop,
    Supervisor,
    default_core,
)
from ftc_service.telemetry import Sample

RATE = 100.0
T = 1.0 / RATE


@pytest.fixture(scope="module")
def d100():
    return design(config.load(), RATE)


def make(d, lockstep=False, duration_s=None, **service) -> Supervisor:
    """A supervisor with the real core at 100 Hz, designed (as the glue does on StartDesign)."""
    cfg = config.load(overrides={"service": {"rate_hz": RATE, **service}})
    _, factory, consts = default_core()
    sup = Supervisor(cfg, "uavS", consts, lockstep=lockstep, duration_s=duration_s)
    assert sup.start() == [StartDesign(RATE)]
    assert sup.on_design_ready(d, factory(d), 0.0) == []
    return sup


def sample(k: int, y=None, att=True, aoa=True, applied=None, arrived=None) -> Sample:
    """Sample k of a 100 Hz stream (y = [beta, p, r, phi, psi], zeros: the aircraft at trim);
    ``att`` / ``aoa`` False: that half missing."""
    y = np.zeros(5) if y is None else np.array(y, float)
    if not att:
        y[1:] = np.nan
    if not aoa:
        y[0] = np.nan
    return Sample(round(k * T * 1e6), y, att, aoa, k * T if arrived is None else arrived,
                  None if applied is None else np.asarray(applied, float))


def tick(sup: Supervisor, s: Sample, now: float | None = None, late_s: float = 0.0) -> list:
    """What the glue does with one sample: on_sample at ``now`` (default: on time), the command
    leaving ``late_s`` later, on_sent. Returns every action."""
    now = s.t if now is None else now
    acts = sup.on_sample(s, now)
    if any(isinstance(a, Command) for a in acts):
        acts += sup.on_sent(now + late_s, now + late_s, 50.0)
    return acts


def commands(acts) -> list[Command]:
    return [a for a in acts if isinstance(a, Command)]


def test_one_command_per_sample_stamped_with_its_time(d100):
    sup = make(d100)
    for k in range(30):
        acts = tick(sup, sample(k))
        cmd = commands(acts)
        assert len(cmd) == 1 and cmd[0].time_usec == round(k * T * 1e6)
        assert abs(cmd[0].aileron) <= 1 and abs(cmd[0].rudder) <= 1
        if k == 4:                                   # the telemetry confirmed the rate
            assert SetPeriod(T) in acts
    assert sup.n_ticks == 30 and not sup.alerts
    assert sup.counters["predicted"] == 0 and sup.counters["missed"] == 0


def test_pending_is_the_sample_awaiting_on_sent(d100):
    """``Supervisor.pending`` (the glue's loop trace reads it): the answered sample from
    on_sample until on_sent, None otherwise; read-only."""
    sup = make(d100)
    assert sup.pending is None
    s = sample(0)
    assert commands(sup.on_sample(s, 0.0))
    assert sup.pending is s
    sup.on_sent(0.001, 0.001, 50.0)
    assert sup.pending is None
    with pytest.raises(AttributeError):
        sup.pending = s                              # read-only: no setter


def test_lag_probe_is_wanted_only_for_samples_without_a_kernel_receive_time(d100):
    """``probe_wanted`` (the glue's timer runs the lag probe only then): real time, once a
    sample came without the kernel's receive time, until one comes with it; never before the
    first tick nor in lockstep."""
    from dataclasses import replace
    sup = make(d100)
    assert not sup.probe_wanted()
    tick(sup, sample(0))                             # no kernel receive time
    assert sup.probe_wanted()
    tick(sup, replace(sample(1), arrived_kernel=True))
    assert not sup.probe_wanted()
    tick(sup, sample(2))
    assert sup.probe_wanted()
    lock = make(d100, lockstep=True)
    tick(lock, sample(0))
    assert not lock.probe_wanted()


def test_short_gap_is_predicted_long_gap_resynchronises(d100):
    sup = make(d100, max_predicted_periods=5)
    for k in range(20):
        tick(sup, sample(k))
    assert commands(tick(sup, sample(23)))           # 20..22 lost: predicted, then answered
    assert sup.counters["predicted"] == 3 and sup.counters["resyncs"] == 0
    tick(sup, sample(24))
    tick(sup, sample(40))                            # 15 lost > 5: resynchronised
    assert sup.counters["resyncs"] == 1 and sup.counters["predicted"] == 3
    for k in range(41, 60):
        tick(sup, sample(k))
    assert not sup.alerts, sup.alerts


def test_half_sample_is_filled_from_the_prediction(d100):
    sup = make(d100)
    for k in range(10):
        tick(sup, sample(k))
    pred = np.asarray(sup.core.y_pred, float)[0].copy()
    acts = tick(sup, sample(10, aoa=False))
    assert commands(acts) and sup.counters["filled"] == 1
    assert all(math.isfinite(c.aileron) and math.isfinite(c.rudder) for c in commands(acts))
    assert np.isfinite(pred).all()
    tick(sup, sample(11, att=False))
    assert sup.counters["filled"] == 2 and sup.n_ticks == 12


def test_stall_is_missed_predicted_through_and_reinitialised_once_caught_up(d100):
    """Real time: samples 30..49 handled 200 ms late (queued while the loop was blocked),
    without the applied input: missed, predicted through (not tested against commands the
    vehicle did not fly), then the estimators re-initialised once on time again."""
    sup = make(d100)
    for k in range(30):
        tick(sup, sample(k))
    for k in range(30, 50):
        tick(sup, sample(k), now=k * T + max(0.0, 0.2 - (k - 30) * 0.011))     # catching up
    for k in range(50, 80):
        tick(sup, sample(k))
    c = sup.counters
    assert c["stalls"] == 1 and c["missed"] >= 5, c
    assert c["predicted_late"] >= 1 and c["resyncs"] == 1, c
    assert not sup.alerts, sup.alerts


def test_stall_with_the_applied_input_keeps_testing(d100):
    sup = make(d100)
    for k in range(30):
        tick(sup, sample(k, applied=[0.0, 0.0]))
    for k in range(30, 50):
        tick(sup, sample(k, applied=[0.0, 0.0]), now=k * T + max(0.0, 0.2 - (k - 30) * 0.011))
    for k in range(50, 80):
        tick(sup, sample(k, applied=[0.0, 0.0]))
    c = sup.counters
    assert c["stalls"] == 1 and c["late_reported"] >= 1, c
    assert c["predicted_late"] == 0 and c["resyncs"] == 0 and c["applied"] == 80, c


def test_repeated_stalls_log_one_line_per_reason_and_period_but_count_every_one(d100, caplog):
    """A loaded host stalls the loop many times a second: every stall is counted, but the log
    gets one line per reason per 5 s of loop time (with the count), not one per stall."""
    sup = make(d100)
    k = 0
    for _ in range(30):
        tick(sup, sample(k))
        k += 1
    with caplog.at_level(logging.WARNING, logger="ftc_service.service"):
        for _ in range(8):                              # 8 stalls of 5 samples in 1.6 s
            for j in range(5):
                tick(sup, sample(k), now=k * T + 0.05 - j * 0.011)
                k += 1
            for _ in range(15):
                tick(sup, sample(k))
                k += 1
    c = sup.counters
    assert c["stalls"] == 8 and c["resyncs"] == 8, c
    stalled = [r for r in caplog.records if "loop_stalled" in r.getMessage()]
    caught = [r for r in caplog.records if "caught_up" in r.getMessage()]
    assert len(stalled) == 1 and len(caught) == 1, [r.getMessage() for r in caplog.records]
    assert "left 50.0 ms late" in stalled[0].getMessage()


def test_network_jitter_is_not_a_stall(d100):
    """A sample up to JITTER_PERIODS late while the loop ran freely (the lag probe on time)
    was delayed on the way: counted late_network, not missed."""
    sup = make(d100)
    for k in range(30):
        sup.on_probe(k * T, k * T)
        tick(sup, sample(k))
    sup.on_probe(30 * T + 0.02, 30 * T + 0.02)
    s = sample(30, arrived=30 * T + 0.025)
    tick(sup, s, now=30 * T + 0.025)                 # 2.5 periods late, loop free
    assert sup.counters["late_network"] == 1 and sup.counters["stalls"] == 0
    assert sup.counters["missed"] == 0


def test_link_lost_and_restored(d100):
    sup = make(d100, link_loss_periods=10)
    for k in range(20):
        tick(sup, sample(k))
    last = 19 * T
    assert sup.on_watchdog(last + 0.05, last + 0.05) == []        # 5 periods: not yet
    acts = sup.on_watchdog(last + 0.11, last + 0.11)
    assert [type(a) for a in acts] == [LinkLost, ResetPairer]
    lost = acts[0]
    assert isinstance(lost, LinkLost)
    assert lost.t == pytest.approx(last) and lost.silence_s == pytest.approx(0.11)
    assert sup.mode() == "link_lost"
    assert sup.on_watchdog(last + 0.2, last + 0.2) == []           # once
    # the vehicle comes back with its clock restarted at 0
    acts = tick(sup, sample(0, arrived=5.0), now=5.0)
    assert isinstance(acts[0], LinkRestored) and acts[0].outage_s == pytest.approx(5.0 - last)
    assert commands(acts)
    for k in range(1, 20):
        tick(sup, sample(k, arrived=5.0 + k * T), now=5.0 + k * T)
    assert [a.event for a in sup.alerts] == ["link_lost", "link_restored"]
    assert [a.seq for a in sup.alerts] == [1, 2]
    assert sup.mode() == "nominal"


def test_watchdog_quiet_until_is_the_first_moment_the_link_can_be_found_lost(d100):
    """What the service's lockstep watchdog sleeps until (Service._timer): before it the
    watchdog cannot find the link lost, just after it (silence beyond the timeout) it does;
    None while it cannot say (no telemetry yet, lost, a sample held)."""
    sup = make(d100, lockstep=True, lockstep_link_loss_s=0.1)
    assert sup.watchdog_quiet_until() is None                     # no telemetry yet
    for k in range(20):
        tick(sup, sample(k))
    quiet = sup.watchdog_quiet_until()
    assert quiet is not None and sup.last_rx is not None
    assert quiet == pytest.approx(max(sup.last_rx, sup.last_tx) + 0.1)
    assert sup.on_watchdog(quiet - 1e-3, quiet - 1e-3) == []
    assert sup.watchdog_quiet_until() == quiet                    # nothing moved it
    acts = sup.on_watchdog(quiet + 1e-3, quiet + 1e-3)
    assert [type(a) for a in acts] == [LinkLost, ResetPairer]
    assert sup.watchdog_quiet_until() is None                     # lost


def test_lockstep_link_loss_is_timed_by_the_vehicle_s_silence_not_its_periods(d100):
    """Lockstep: periods of wall-clock silence are not a loss (the vehicle's clock stands
    still while it is slow); service.lockstep_link_loss_s of silence from it, telemetry and
    HEARTBEAT, is. Real time keeps link_loss_periods."""
    sup = make(d100, lockstep=True, link_loss_periods=10, lockstep_link_loss_s=3.0)
    assert sup.loss_timeout_s() == 3.0
    for k in range(20):
        tick(sup, sample(k))
    last = 19 * T
    assert sup.on_watchdog(last + 1.0, last + 1.0) == []          # 100 periods: slow, not lost
    sup.on_heartbeat(last + 2.5)                                  # paused, alive
    assert sup.watchdog_quiet_until() == pytest.approx(last + 5.5)
    assert sup.on_watchdog(last + 5.4, last + 5.4) == []
    acts = sup.on_watchdog(last + 5.6, last + 5.6)                # 3.1 s since its heartbeat
    assert [type(a) for a in acts] == [LinkLost, ResetPairer]
    lost = acts[0]
    assert isinstance(lost, LinkLost) and lost.silence_s == pytest.approx(3.1)
    rt = make(d100, link_loss_periods=10, lockstep_link_loss_s=3.0)
    assert rt.loss_timeout_s() == pytest.approx(10 * T)
    for k in range(20):
        tick(rt, sample(k))
    rt.on_heartbeat(last + 0.1)                     # real time: a heartbeat is no telemetry
    assert [type(a) for a in rt.on_watchdog(last + 0.12, last + 0.12)] == [LinkLost,
                                                                           ResetPairer]


def test_watchdog_ignores_our_own_stall(d100):
    sup = make(d100, link_loss_periods=10)
    for k in range(20):
        tick(sup, sample(k))
    # the watchdog itself woke 1 s late: the loop was blocked, the datagrams are queued
    assert sup.on_watchdog(19 * T + 0.02, 19 * T + 1.0) == []
    assert not sup.lost


def test_rate_inferred_with_the_lockstep_sample_held_during_the_design(d100):
    cfg = config.load(overrides={"service": {"rate_hz": 0.0}})
    _, factory, consts = default_core()
    sup = Supervisor(cfg, "uavS", consts, lockstep=True)
    assert sup.start() == []
    acts = []
    for k in range(5):                               # neutral answers while inferring
        a = tick(sup, sample(k))
        assert commands(a) == [Command(round(k * T * 1e6), 0.0, 0.0)]
        acts += a
    assert StartDesign(RATE) in acts and SetPeriod(T) in acts
    assert sup.rate_hz == RATE and sup.rate_source == "telemetry"
    assert tick(sup, sample(5)) == []                # held while the design is under way
    assert sup.on_watchdog(1.0, 1.0) == []           # ... which is not a link loss
    assert sup.on_repeat(round(5 * T * 1e6)) == []   # its re-sent copy: taken, still held
    acts = sup.on_design_ready(d100, factory(d100), 0.06)
    assert [c.time_usec for c in commands(acts)] == [round(5 * T * 1e6)]
    sup.on_sent(0.06, 0.06, 50.0)
    assert sup.n_ticks == 1 and sup.model_names[0] == "nominal"


def test_configured_rate_the_telemetry_contradicts_stops_with_the_key(d100):
    sup = make(d100)
    acts = []
    for k in range(5):
        acts += tick(sup, sample(2 * k))             # 50 Hz on the wire
    stops = [a for a in acts if isinstance(a, Stop)]
    assert len(stops) == 1 and "service.rate_hz" in (stops[0].fatal or "")


def test_lockstep_repeat_is_answered_again_without_stepping(d100):
    sup = make(d100, lockstep=True)
    for k in range(10):
        last = commands(tick(sup, sample(k)))[0]
    assert sup.on_repeat(last.time_usec) == [last]
    assert sup.n_ticks == 10 and sup.counters["reanswered"] == 1
    assert sup.on_repeat(last.time_usec - 10_000) is None            # an old one: a duplicate


def test_duration_is_vehicle_time(d100):
    sup = make(d100, duration_s=0.5)
    stop_at = None
    for k in range(60):
        if any(isinstance(a, Stop) for a in tick(sup, sample(k))):
            stop_at = k
            break
    assert stop_at == 50
    assert sup.on_sample(sample(51), 0.51) == []     # stopping: nothing more


def fly_fault(d, spec: str, seconds: float, gap: tuple[int, int] | None = None, seed=2,
              watchdog: bool = False):
    """Closed loop through the supervisor (lockstep) with the scenario plant and a fault; the
    samples of ``gap`` [start, stop) are lost (the plant holds the command; ``watchdog``: the
    link watchdog runs at the end of the gap). Returns the supervisor and every action with
    its sample index."""
    # (loop time is vehicle time here: a 250 ms silence is an outage)
    sup = make(d, lockstep=True, lockstep_link_loss_s=0.25)
    veh = vehicle(d, fault_rows([config.parse_fault_spec(spec)]))
    lim = d.model.limit_rad
    rng = np.random.default_rng(seed)
    std_v = np.asarray(d.cfg.sensor_noise.std, float)
    std_d = np.sqrt(np.asarray(d.cfg.disturbance.psd, float) * RATE)
    flown = np.zeros((1, 2))
    log: list[tuple[int, object, int]] = []
    for k in range(int(seconds * RATE)):
        y = (veh.output() + rng.standard_normal((1, 5)) * std_v)[0]
        if gap is None or not gap[0] <= k < gap[1]:
            acts = tick(sup, sample(k, y))
            cmd = commands(acts)[0]
            flown = np.array([[cmd.aileron * lim[0], cmd.rudder * lim[1]]])
            log += [(k, a, int(sup.last_res.controller[0])) for a in acts]
        elif watchdog and k == gap[1] - 1:
            log += [(k, a, -1) for a in sup.on_watchdog(k * T, k * T)]
        veh.advance(k, flown, rng.standard_normal((1, 2)) * std_d)
    return sup, log


def test_events_become_typed_alerts_statustext_and_the_interfaces_json(d100):
    sup, log = fly_fault(d100, "aileron:abrupt@1:magnitude=0.3", 2.0)
    alerts = [a for _, a, _ in log if isinstance(a, FaultDetected | ControllerSwitched)]
    det = [a for a in alerts if isinstance(a, FaultDetected)]
    assert len(det) == 1 and det[0].fault.actuator == "aileron"
    j = det[0].to_dict()
    assert list(j) == ["event", "vehicle", "t", "seq", "actuator", "sensor", "kind", "isolated",
                       "channels", "estimate"]
    assert j["sensor"] is None                       # a surface fault names no sensor
    assert j["event"] == "fault_detected" and j["vehicle"] == "uavS" and 1.0 < j["t"] < 1.2
    assert isinstance(j["channels"], list) and j["channels"] and len(j["estimate"]) == 2
    texts = [a for _, a, _ in log if isinstance(a, StatusText)]
    crit = [x for x in texts if x.severity == mavlink2.MAV_SEVERITY_CRITICAL]
    assert crit and crit[0].text.startswith("FTC FAULT aileron ")
    sw = [a for a in alerts if isinstance(a, ControllerSwitched)]
    assert sw and sw[0].from_model == "nominal" and sw[0].to_model != "nominal"
    assert sw[0].to_dict()["from"] == "nominal" and "to" in sw[0].to_dict()
    assert any(x.text.startswith("FTC ctrl nominal->") for x in texts)
    assert [a.seq for a in sup.alerts] == list(range(1, len(sup.alerts) + 1))
    assert sup.mode() == "fault"


def test_fault_cleared_alert_names_the_fault():
    a = FaultCleared(vehicle="v", t=1.5, seq=3, actuator="rudder", kind="abrupt", channels=(1,))
    assert a.to_dict() == {"event": "fault_cleared", "vehicle": "v", "t": 1.5, "seq": 3,
                           "actuator": "rudder", "kind": "abrupt", "channels": [1]}


def test_resync_keeps_the_declared_fault_and_the_controller(d100):
    """A persistent fault declared, then 10 samples lost (> max_predicted_periods): one
    fault_detected, no fault_cleared, the controller flying the fault unchanged."""
    sup, log = fly_fault(d100, "aileron:abrupt@1:magnitude=0.3", 6.0, gap=(300, 310))
    assert sup.counters["resyncs"] == 1
    events = [a.event for a in sup.alerts]
    assert events.count("fault_detected") == 1 and "fault_cleared" not in events, events
    ctrl = {k: c for k, _, c in log}
    assert ctrl[299] != 0 and all(ctrl[k] == ctrl[299] for k in ctrl if k >= 310)
    assert sup.fault is not None and sup.fault.active


def test_link_outage_with_the_clock_going_on_keeps_the_declared_fault(d100):
    """The same flight after a link outage (the vehicle's clock went on): link_lost, then
    link_restored, and only the estimators restart; the declared fault is not declared a
    second time and its controller stays. (A vehicle that restarted, clock back at 0, starts
    the core anew: test_link_lost_and_restored.)"""
    sup, log = fly_fault(d100, "aileron:abrupt@1:magnitude=0.3", 6.0, gap=(300, 340),
                         watchdog=True)
    events = [a.event for a in sup.alerts]
    assert events.count("link_lost") == 1 and events.count("link_restored") == 1, events
    assert events.count("fault_detected") == 1 and "fault_cleared" not in events, events
    ctrl = {k: c for k, _, c in log if c >= 0}
    assert ctrl[299] != 0 and all(ctrl[k] == ctrl[299] for k in ctrl if k >= 340)
    assert sup.fault is not None and sup.fault.active and sup.mode() == "fault"


def test_vehicle_restarted_with_a_declared_fault_starts_anew_and_closes_the_record(d100):
    """After a declared fault the vehicle restarts (link lost, its clock back at 0): the core
    starts anew, the status no longer reports the old fault as active, and the ground hears
    that its record is closed: after link_restored a fault_cleared naming the fault, with
    reason vehicle_restarted (once), and a STATUSTEXT."""
    sup, _ = fly_fault(d100, "aileron:abrupt@1:magnitude=0.3", 1.5)
    assert sup.fault is not None and sup.fault.active
    declared = [a for a in sup.alerts if a.event == "fault_detected"]
    assert len(declared) == 1
    last = 149 * T
    assert LinkLost in [type(a) for a in sup.on_watchdog(last + 0.3, last + 0.3)]
    acts = tick(sup, sample(0, arrived=2.0), now=2.0)
    kinds = [type(a) for a in acts]
    assert kinds.index(LinkRestored) < kinds.index(FaultCleared), kinds
    cleared = [a for a in acts if isinstance(a, FaultCleared)]
    assert len(cleared) == 1
    c = cleared[0].to_dict()
    assert c["reason"] == "vehicle_restarted" and c["t"] == 0.0 and c["actuator"] == "aileron"
    assert c["kind"] == sup.fault.info.kind and c["channels"] == list(sup.fault.info.channels)
    assert any(isinstance(a, StatusText) and "vehicle restarted" in a.text for a in acts)
    for k in range(1, 20):
        tick(sup, sample(k, arrived=2.0 + k * T), now=2.0 + k * T)
    assert sup.mode() == "nominal" and not sup.core.fault[0]
    st = sup.status(2.5).to_dict()
    assert st["fault"]["active"] is False and "cleared_t" not in st["fault"]
    assert st["faults"] == []
    events = [a.event for a in sup.alerts]
    assert events.count("fault_detected") == 1 and events.count("fault_cleared") == 1, events


def test_status_is_a_snapshot_of_copies(d100):
    sup, _ = fly_fault(d100, "aileron:abrupt@1:magnitude=0.3", 1.5)
    st = sup.status(2.0, link={"rx": 5})
    assert isinstance(st, Status) and st.mode == "fault" and st.fault is not None
    j = st.to_dict()
    assert list(j) == ["vehicle", "t", "seq", "mode", "controller", "residual", "sprt",
                       "fault", "faults", "loop", "commands", "link", "setpoint",
                       "tracking_error_deg"]
    assert j["fault"]["actuator"] == "aileron" and j["fault"]["active"] is True
    assert [f["actuator"] for f in j["faults"]] == ["aileron"]
    assert {"rate_hz", "tick_us_p99", "missed", "ticks"} <= set(j["loop"])
    assert j["loop"]["ticks"] == 150 and j["loop"]["tick_us_p99"] == 50.0
    ticks_before = st.loop.tick_us.copy()
    # the loop goes on: the snapshot does not move
    for k in range(150, 160):
        tick(sup, sample(k))
    assert st.loop.counters["ticks"] == 150 and np.array_equal(st.loop.tick_us, ticks_before)
    assert st.to_dict() == j
    with pytest.raises(AttributeError):
        st.fault.active = False  # type: ignore[misc]  # the test: a frozen record refuses it
