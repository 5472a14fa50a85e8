"""Why lost commands made false alarms, and the applied input that ends them (no sockets).

The vehicle applies the last command it *received*. When the command answering sample k is lost
(or arrives after t_k+1), the plant flies period k with the previous one while the core assumed
its own u_k: the FDI sees an aileron input step of u_(k-1) - u_k, the very signature of an abrupt
aileron fault. With the first default LQR weights the command was noise-driven (std of
u_k - u_(k-1) about 0.02 rad per sample at 100 Hz), so one lost command looked like a 4-11 sigma
roll-rate jump and the 8-sigma SPRT fired: tens of false alarms per minute at 20 % command loss
(``[lqr] input_max`` 0.35 rad), none in 20 s with smoother commands (0.05 rad, the default since).

Smooth commands only make the mismatch small. The cure is to know it: the vehicle reports with each
sample the command it applied over the period just flown (SERVO_OUTPUT_RAW), and the core uses it in
place of the one it assumed (``Core.step(..., u_applied=...)``). ``lossy_batch`` flies a batch of
vehicles, each with the service's own supervisor (``ftc_service.supervisor``, sans-IO, on the real
core: its gap policy, resyncs, settle window and alerts) and a link of its own that loses and delays
(so reorders) datagrams both ways, the vehicle holding the newest command it received from the first
physics sub-step after it arrived; it measures false alarms per hour over an hour or more of flight,
with and without the report. Measured once over 10 h (``python
tests/test_lossy_commands.py --hours 10``: 100 rows x 360 s, 20 % loss and U(0, 20 ms) delay both
ways, 240 resyncs): 0 false alarms with the report, 346 (34.6 per hour) without; the 20 h of
flight took 40 s with the compiled kernel (130-210 s on the loaded 2-core machine), when a
batch core stood in for the service (no settle window; a long gap reset the whole core). Through
the supervisor, one per vehicle (``pytest -m slow -s tests/test_lossy_commands.py``, 72 rows x
60 s each way, 2026-12-15 at load 12-15): 1.2 h, 0 false alarms with the report, 5 (4.2 per
hour) without, 28 resyncs; the 2.4 h of flight took 80 s of CPU (283 s wall). Without the report
the supervisor raises fewer alerts than the batch core counted detections; two things differ (a
resync keeps a declared fault declared instead of resetting the core, and the settle window
takes a detection right after a resync for the restart transient); their shares were not
measured.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import config
from aerosonde.plant import Plant
from ftc_mavlink import SERVO_HALF_RANGE_US
from ftc_service.core import Core
from ftc_service.core.design import design
from ftc_service.evaluation.scenario import fault_rows, vehicle
from ftc_service.records import FaultDetected
from ftc_service.supervisor import Command, Stop, Supervisor, default_core
from ftc_service.telemetry import Sample

RATE = 100.0
SUBSTEPS = 10
SMOOTH = {"lqr": {"input_max": [0.05, 0.05]}}        # the default since the lossy-link work
AGGRESSIVE = {"lqr": {"input_max": [0.35, 0.35]}}   # the first default: noise-driven commands


def supervisor(cfg, d, max_predicted: int, resolution_rad=None) -> Supervisor:
    """The service's supervisor for one vehicle at RATE (real time), started on design ``d``
    (as the service does once its worker has built it), with a core of its own."""
    cfg = dataclasses.replace(cfg, service=dataclasses.replace(
        cfg.service, rate_hz=RATE, max_predicted_periods=max_predicted))
    _, factory, consts = default_core()
    sup = Supervisor(cfg, "uavL", consts)
    sup.start()
    core = factory(d) if resolution_rad is None else Core(d, 1, applied_resolution_rad=
                                                          resolution_rad)
    sup.on_design_ready(d, core, 0.0)
    return sup


def answer(sup: Supervisor, s: Sample, now: float) -> tuple[Command, FaultDetected | None]:
    """Hand one sample to the supervisor at loop time ``now`` (the command leaves at once);
    its command and the fault_detected alert that came with it, if any."""
    acts = sup.on_sample(s, now)
    acts += sup.on_sent(now, now, 0.0)
    assert not any(isinstance(a, Stop) for a in acts), acts
    cmd = [a for a in acts if isinstance(a, Command)]
    assert len(cmd) == 1, acts
    det = [a for a in acts if isinstance(a, FaultDetected)]
    return cmd[0], det[0] if det else None


def closed_loop(cfg, seconds: float, *, cmd_loss=0.0, cmd_delay_max=0, tm_loss=0.0,
                onset=None, magnitude=0.3, seed=1, max_predicted=5):
    """Plant + the service's supervisor at 100 Hz. Telemetry lost with ``tm_loss`` (the
    supervisor sees nothing, so no command is sent); each command lost with ``cmd_loss`` or
    delayed by U{0..cmd_delay_max} physics sub-steps (1 ms each); the plant holds the last
    command received. Returns (fault_detected times, (time, tested) of every sample the
    supervisor saw (tested: its core tested it; a sample right after a gap re-seeds the
    observer), du std)."""
    rng = np.random.default_rng(seed)
    plant = Plant.from_config(cfg, RATE, seed)
    sup = supervisor(cfg, design(cfg, RATE), max_predicted)
    lim = np.asarray(cfg.actuators.limit_rad, float)
    x = np.zeros(plant.n)
    applied = np.zeros(2)
    pending: list[tuple[int, int, np.ndarray]] = []         # (due sub-step, stamp k, u)
    last_stamp = -1
    detections, seen, us = [], [], []
    for k in range(int(round(seconds * RATE))):
        t = k / RATE
        y = plant.measure(x, applied)
        if rng.random() >= tm_loss:
            cmd, detected = answer(sup, Sample(round(t * 1e6), y, True, True, t), t)
            u = np.array([cmd.aileron, cmd.rudder]) * lim
            us.append(u)
            seen.append((t, bool(sup.last_res.tested[0])))
            if detected:
                detections.append(t)
            if rng.random() >= cmd_loss:
                dl = int(rng.integers(0, cmd_delay_max + 1)) if cmd_delay_max else 0
                pending.append((k * SUBSTEPS + dl, k, u))
        d = plant.draw_disturbance()
        deltas = np.empty((SUBSTEPS, 2))
        for i in range(SUBSTEPS):
            s = k * SUBSTEPS + i
            for item in [p for p in pending if p[0] <= s]:
                pending.remove(item)
                if item[1] > last_stamp:            # like the simulator: stale stamps dropped
                    last_stamp = item[1]
                    applied = item[2]
            dd = applied.copy()
            if onset is not None and t + i / (RATE * SUBSTEPS) >= onset:
                dd[0] = np.clip(dd[0] + magnitude, -lim[0], lim[0])
            deltas[i] = dd
        x = plant.advance_period(x, deltas, d)
    du = np.diff(np.asarray(us), axis=0)
    return detections, seen, du.std(axis=0)


def test_lossless_closed_loop_has_no_false_alarm_with_either_tuning():
    for over in (AGGRESSIVE, SMOOTH):
        det, _, _ = closed_loop(config.load(overrides=over), 20.0)
        assert det == [], (over, det)


def test_smooth_commands_tolerate_20pct_command_loss_and_2_period_delays():
    """No false alarm with 20 % telemetry loss, 20 % command loss and commands delayed up to two
    periods; an abrupt aileron fault is still caught within three delivered samples (with
    ``[isolation] sensors``, the default: three the core tested, as in
    ``test_abrupt_aileron_fault_through_the_lossy_link_found_within_three_samples``)."""
    cfg = config.load(overrides=SMOOTH)
    det, _, du_std = closed_loop(cfg, 30.0, cmd_loss=0.2, cmd_delay_max=20, tm_loss=0.2, seed=4)
    assert det == [], det
    assert du_std[0] < 0.006, du_std
    for seed in (11, 12, 13):
        onset = 6.0 + 0.0037 * seed
        det, seen, _ = closed_loop(cfg, 7.0, cmd_loss=0.2, cmd_delay_max=20, tm_loss=0.2,
                                   onset=onset, seed=seed)
        assert det and det[0] > onset, (seed, det)
        delivered = [t for t, tested in seen
                     if t > onset and (tested or not cfg.isolation.sensors)]
        assert det[0] <= delivered[2] + 1e-9, (seed, det[0], delivered[:4])


def test_default_tuning_tolerates_20pct_command_loss():
    """The default [lqr] weights are the smooth ones (input_max 0.05 rad), and a missing sample
    makes the core assume the held command: 20 % loss both ways with delays, no false alarm."""
    det, _, du_std = closed_loop(config.load(), 20.0, cmd_loss=0.2, seed=4)
    assert det == [], f"{len(det)} false alarms in 20 s (du std {du_std}): {det[:5]}"
    det, _, du_std = closed_loop(config.load(), 20.0, cmd_loss=0.2, cmd_delay_max=20,
                                 tm_loss=0.2, seed=4)
    assert det == [], f"{len(det)} false alarms in 20 s (du std {du_std}): {det[:5]}"


# ------------------------------------------------------------------ the batch lossy link
def lossy_batch(cfg, rows: int, seconds: float, *, loss=0.2, delay_max_s=0.020, report=True,
                fault: str | None = None, seed=0, max_predicted=5, quantise=True):
    """``rows`` vehicles at 100 Hz, each through its own link that drops every datagram with
    probability ``loss`` and delays it by U(0, ``delay_max_s``) s, both ways (a delay longer
    than the gap to the next datagram reorders them).

    The link as the real one behaves: the service takes a sample only if it is newer than every
    sample it has taken (the pairer drops a late older one); each vehicle's supervisor (the
    service's, sans-IO) gets it at its arrival time and answers it at once (its gap policy: up to
    ``max_predicted`` missing samples predicted, a resync after a longer gap); the vehicle applies a
    command from the first physics sub-step (1 ms) starting after it arrived, and only if it is
    newer than every command it received before (stale stamps are dropped, as the simulator does),
    else holds. With ``report`` each sample carries the mean command the vehicle applied over the
    period that ended at it (``Sample.applied``, the core's ``u_applied``); with ``quantise`` as the
    service gets it through SERVO_OUTPUT_RAW (ftc_mavlink.servo): exact when one command was held
    over the whole period (the link matches it to a command it sent), else the sub-step mean decoded
    from whole µs, and the core told the resolution (limit / 500 rad). ``fault``: a spec for every
    row (onsets then staggered over one period so they fall on different sub-steps).

    Returns dict: ``detections`` (rows,) fault_detected alerts, ``first`` (rows,) the first
    one's time after the onset (nan), ``actuator_at_first`` (rows,) its surface index,
    ``taken`` (steps, rows) bool samples the service took, ``tested`` (steps, rows) those its core
    tested (a sample right after a gap re-seeds the observer: not tested), ``hours`` flown,
    ``resyncs``.
    """
    RATE_, N = 100.0, SUBSTEPS
    T, h = 1.0 / RATE_, 1.0 / (RATE_ * N)
    steps = int(round(seconds * RATE_))
    d = design(cfg, RATE_)
    lim = d.model.limit_rad
    sups = [supervisor(cfg, d, max_predicted, lim / SERVO_HALF_RANGE_US if quantise else 0.0)
            for _ in range(rows)]
    if fault is None:
        fr = fault_rows([None] * rows)
    else:
        spec = config.parse_fault_spec(fault)
        fr = fault_rows([spec] * rows)
        fr = dataclasses.replace(fr, onset_s=fr.onset_s + (np.arange(rows) % N) * h)
    veh = vehicle(d, fr, N)
    rng = np.random.default_rng(seed)
    std_v = np.asarray(cfg.sensor_noise.std, float)
    std_d = np.sqrt(np.asarray(cfg.disturbance.psd, float) / T)
    # the link, drawn up front: sample k reaches the service at t_k + up[k] (inf = lost)
    t_k = np.arange(steps) * T
    up = np.where(rng.random((steps, rows)) < loss, np.inf,
                  rng.random((steps, rows)) * delay_max_s)
    down = np.where(rng.random((steps, rows)) < loss, np.inf,
                    rng.random((steps, rows)) * delay_max_s)
    arrive = t_k[:, None] + up
    # taken: delivered and no newer sample arrived before it
    later_first = np.full((steps, rows), np.inf)
    for j in range(1, int(np.ceil(delay_max_s / T)) + 2):
        later_first[:-j] = np.minimum(later_first[:-j], arrive[j:])
    taken = np.isfinite(arrive) & (arrive < later_first)
    # the command answering sample k reaches the vehicle at arrive + down; it acts from the
    # first sub-step starting at or after that (global sub-step index)
    cmd_sub = np.ceil((arrive + down) / h - 1e-9)
    cmd_sub = np.where(taken & np.isfinite(cmd_sub), cmd_sub, np.inf)
    ring = int(np.ceil(2 * delay_max_s / T)) + 4      # commands kept (longer than in flight)
    cols = np.arange(rows)
    pend_u = np.zeros((ring, rows, 2))
    pend_sub = np.full((ring, rows), np.inf)
    pend_stamp = np.full((ring, rows), -1)
    held = np.zeros((rows, 2))
    newest = np.full(rows, -1)                       # newest stamp the vehicle received
    assert 2 * delay_max_s + 2 * T < ring * T     # a command leaves the ring after it acted
    applied_mean = None
    detections = np.zeros(rows, int)
    first = np.full(rows, np.nan)
    act_first = np.full(rows, -2)
    u_k = np.zeros((rows, 2))
    tested = np.zeros((steps, rows), bool)
    for k in range(steps):
        y = veh.output() + rng.standard_normal((rows, 5)) * std_v
        for r in np.flatnonzero(taken[k]):
            rep = applied_mean[r].copy() if report and applied_mean is not None else None
            s = Sample(round(t_k[k] * 1e6), y[r], True, True, float(arrive[k, r]), rep)
            cmd, detected = answer(sups[r], s, float(arrive[k, r]))
            tested[k, r] = bool(sups[r].last_res.tested[0])
            u_k[r] = np.array([cmd.aileron, cmd.rudder]) * lim
            if detected:
                detections[r] += 1
                if np.isnan(first[r]) and t_k[k] > fr.onset_s[r]:
                    first[r] = t_k[k]
                    act = detected.fault.actuator       # None: a sensor named, no surface
                    act_first[r] = -1 if act is None else ("aileron", "rudder").index(act)
        slot = k % ring
        pend_u[slot] = u_k
        pend_sub[slot] = cmd_sub[k]
        pend_stamp[slot] = k
        # fly period k: at each sub-step the newest command received by then (if newer than
        # what the vehicle holds), else the held one
        s_glob = k * N + np.arange(N)
        got = np.where(pend_sub[None] <= s_glob[:, None, None], pend_stamp[None], -1)
        best_slot = np.argmax(got, axis=1)                                 # (N, rows)
        best = np.take_along_axis(got, best_slot[:, None, :], axis=1)[:, 0]
        newer = best > newest[None]
        u_sub = np.where(newer[..., None], pend_u[best_slot, cols], held[None])
        held = u_sub[-1]
        newest = np.maximum(newest, best[-1])
        applied_mean = u_sub.mean(axis=0)
        if quantise:
            us = np.floor(SERVO_HALF_RANGE_US * np.clip(applied_mean / lim, -1, 1) + 0.5)
            blend = (u_sub != u_sub[:1]).any(axis=(0, 2))
            applied_mean[blend] = (us / SERVO_HALF_RANGE_US * lim)[blend]
        deltas = veh.surfaces.deflect(veh.times(k), u_sub)            # (N, rows, 2)
        dist = rng.standard_normal((rows, 2)) * std_d
        veh.x = veh.plant.advance_period(veh.x, deltas.transpose(1, 0, 2), dist)
    resyncs = sum(sup.counters["resyncs"] for sup in sups)
    return {"detections": detections, "first": first, "actuator_at_first": act_first,
            "taken": taken, "tested": tested, "hours": rows * seconds / 3600.0,
            "resyncs": resyncs,
            "onset": fr.onset_s, "t": t_k}


@pytest.mark.slow
def test_reported_applied_input_no_false_alarm_in_an_hour_of_lossy_reordered_link():
    """20 % loss both ways, every datagram delayed U(0, 20) ms (reordered), 1.2 h of flight:
    without the report the held commands make false alarms; with it, none."""
    cfg = config.load()
    with_r = lossy_batch(cfg, 72, 60.0, report=True, seed=21)
    assert with_r["hours"] >= 1.0
    assert with_r["detections"].sum() == 0, (
        f"{with_r['detections'].sum()} false alarms in {with_r['hours']:.2f} h")
    # the link was what it says: a fifth of the samples lost, some taken out of order dropped
    frac = with_r["taken"].mean()
    assert 0.7 < frac < 0.8, frac
    assert with_r["resyncs"] > 0                     # > 5 samples lost in a row happens too
    without = lossy_batch(cfg, 72, 60.0, report=False, seed=21)
    print(f"\nlossy link 20 % / U(0, 20 ms) both ways, {with_r['hours']:.2f} h: "
          f"false alarms with the applied input {with_r['detections'].sum()}, without "
          f"{without['detections'].sum()} ({without['detections'].sum() / without['hours']:.1f}"
          f"/h); resyncs {with_r['resyncs']}")
    assert without["detections"].sum() > 0           # the mechanism is real


@pytest.mark.parametrize("sensors", [True, False])
@pytest.mark.parametrize("magnitude", [0.1, 0.3])
def test_abrupt_aileron_fault_through_the_lossy_link_found_within_three_samples(magnitude,
                                                                                sensors):
    """The same link with the report: an aileron step at 5 s (+ one period of sub-step
    offsets) is alerted named aileron (never a sensor: the isolation's evidence across the
    link's gaps, ``tests/test_isolation_gaps.py``) within three samples the service's core
    tested after it; without sensor naming (``[isolation] sensors = false``) within three
    samples the service took. A sample right after a gap re-seeds the observer and is not
    tested, and with sensor naming the alert waits for a second tested sample (the first of
    a 0.3 rad aileron step is that of a roll-gyro step, ``tests/test_fdi.py``): through this
    link the alert came at the 2nd of the tested samples after the onset in 40 / 40 runs
    (numpy reference, seed 5), the 2nd to 6th of the samples taken."""
    cfg = config.load(overrides={"isolation": {"sensors": sensors}})
    out = lossy_batch(cfg, 40, 6.0, report=True, seed=5,
                      fault=f"aileron:abrupt@5.0:magnitude={magnitude}")
    seen, t = out["tested" if sensors else "taken"], out["t"]
    for r in range(40):
        after = t[seen[:, r] & (t > out["onset"][r])]
        assert np.isfinite(out["first"][r]), r
        assert out["first"][r] <= after[2] + 1e-9, (r, out["first"][r], after[:4])
        assert out["actuator_at_first"][r] == 0, r
    pre = out["detections"] - np.isfinite(out["first"])
    assert np.all(pre == 0), pre                     # nothing before the onset


def test_applied_input_equal_to_the_assumed_one_changes_nothing():
    """Reporting exactly the command the core assumed is the same as reporting nothing (bit
    for bit); a report that differs moves the prediction by B_d (u_applied - u) in the
    observer, and only in the rows that report it."""
    cfg = config.load()
    d = design(cfg, RATE)
    fr = fault_rows([None, config.parse_fault_spec("aileron:abrupt@0.3:magnitude=0.1")] * 2)
    veh = vehicle(d, fr, SUBSTEPS)
    rng = np.random.default_rng(2)
    a, b = Core(d, batch=4), Core(d, batch=4)
    u_prev = np.zeros((4, 2))
    for k in range(80):
        y = veh.output() + rng.standard_normal((4, 5)) * 1e-3
        ra = a.step(y)
        rb = b.step(y, u_applied=u_prev, applied_valid=np.ones(4, bool))
        for f in ("u", "residual", "innovation", "sprt", "fault", "actuator", "kind",
                  "fault_estimate", "controller", "events"):
            assert np.array_equal(getattr(ra, f), getattr(rb, f)), (k, f)
        u_prev = ra.u.copy()
        veh.advance(k, ra.u, np.zeros((4, 2)))
    assert np.array_equal(a.xhat, b.xhat) and np.array_equal(a.X, b.X)
    xa, Xa = a.xhat.copy(), a.X.copy()
    du = np.array([[0.01, -0.02]] * 4)
    rep = np.array([True, False, True, False])
    a._apply_input(u_prev + du, rep)
    assert np.allclose(a.xhat[rep] - xa[rep], du[rep] @ d.model.B_d.T, rtol=0, atol=1e-15)
    assert np.array_equal(a.xhat[~rep], xa[~rep]) and np.array_equal(a.X[~rep], Xa[~rep])
    n = d.model.n
    assert np.allclose(a.X[rep, :n] - Xa[rep, :n], du[rep] @ d.model.B_d.T, rtol=0, atol=1e-15)


def test_a_report_within_its_resolution_confirms_the_assumed_input():
    """A report within ``applied_resolution_rad`` (one µs of SERVO_OUTPUT_RAW) of the assumed
    input keeps the exact assumption; beyond it the report replaces it."""
    d = design(config.load(), RATE)
    core = Core(d, batch=2, applied_resolution_rad=d.model.limit_rad / SERVO_HALF_RANGE_US)
    y = np.zeros((2, 5))
    core.step(y)
    core.step(y + 1e-4)
    x0, u0 = core.xhat.copy(), core.u_prev.copy()
    one_us = d.model.limit_rad / SERVO_HALF_RANGE_US
    near = u0[0] + 0.4 * one_us
    far = u0[1] + np.array([0.0, 3.0]) * one_us
    core._apply_input(np.vstack([near, far]), None)
    assert np.array_equal(core.xhat[0], x0[0])
    assert np.allclose(core.xhat[1] - x0[1], (far - u0[1]) @ d.model.B_d.T, rtol=0, atol=1e-15)


if __name__ == "__main__":               # the long measurement of the module docstring
    import argparse
    import time

    ap = argparse.ArgumentParser(description="false alarms per hour through the lossy link")
    ap.add_argument("--hours", type=float, default=10.0, help="flight hours per variant")
    ap.add_argument("--seed", type=int, default=100)
    a = ap.parse_args()
    rows_, secs = 100, 3600.0 * a.hours / 100
    t0 = time.perf_counter()
    for rep_ in (True, False):
        o = lossy_batch(config.load(), rows_, secs, report=rep_, seed=a.seed)
        print(f"applied input {'reported' if rep_ else 'absent  '}: {o['detections'].sum()} "
              f"false alarms in {o['hours']:.2f} h ({o['detections'].sum() / o['hours']:.2f}/h), "
              f"resyncs {o['resyncs']}, wall {time.perf_counter() - t0:.0f} s", flush=True)
