"""The start-up transient after a restart, deterministic (plant + the service's supervisor,
:class:`ftc_service.supervisor.Supervisor` with the real core, sans-IO: no sockets, no clock).

Found in the SIGKILL/restart test on a loaded machine: after ~5 s on neutral failsafe surfaces the
aircraft has drifted (phi -0.13 rad), the restarted core's first command is a 0.14 rad step, and
it reached the vehicle part of a period late. The core assumes its command acted from the
sample's time, so the lag is an aileron input step: a false ``fault_detected`` at the second
sample. The service's settle window (``service.settle_s``) takes a detection that soon after an
estimator restart for that transient (re-initialise, no alert); a real fault is still declared.
"""
from __future__ import annotations

import numpy as np

import config
from aerosonde.plant import Plant
from ftc_service.core import EVENT_DETECTED
from ftc_service.core.design import design
from ftc_service.records import FaultDetected
from ftc_service.supervisor import Command, Supervisor, default_core
from ftc_service.telemetry import Sample

RATE = 100.0
SUBSTEPS = 10
# state of the simulator 5 s into a failsafe on neutral surfaces (from the failing run's truth)
DRIFTED = [-0.0721, -0.0175, -0.0580, -0.1332, -0.1752]


# the detector without its model-error allowance ([robust], issue 12), which (measured) already
# absorbs this transient on its own: the mechanism is shown on the plain one
PLAIN = {"robust": {"uncertainty": 0.0, "bound_gain": 0.0, "process_psd": [0.0] * 5}}


def restart(first_delay: int, settle: int | None, onset=None, seconds=2.0, seed=1,
            overrides=PLAIN):
    """Fly from DRIFTED with a freshly started supervisor (``settle`` samples of settle window,
    None: none); its first command acts ``first_delay`` sub-steps (ms) late, later ones 1 ms
    late. Returns the sample indices of the ``fault_detected`` alerts (the detections acted
    on, after the settle window), the number of settle resets and the indices of the core's
    raw detections (its ``fault_detected`` events, and the declarations the settle window
    absorbed: with sensor naming, ``[isolation] sensors``, a declaration still waiting for the
    sensor / surface decision raises no event, the window resets the core on it)."""
    over = dict(overrides, service={"rate_hz": RATE, "settle_s": (settle or 0) / RATE})
    cfg = config.load(overrides=over)
    plant = Plant.from_config(cfg, RATE, seed)
    _, factory, consts = default_core()
    sup = Supervisor(cfg, "uavR", consts)
    sup.start()
    d = design(cfg, RATE)
    sup.on_design_ready(d, factory(d), 0.0)
    lim = np.asarray(cfg.actuators.limit_rad, float)
    x = np.array(DRIFTED)
    applied = np.zeros(2)
    acted, raw = [], []
    for k in range(int(round(seconds * RATE))):
        t = k / RATE
        s = Sample(round(t * 1e6), plant.measure(x, applied), True, True, t)
        resets = sup.counters["settle_resets"]
        acts = sup.on_sample(s, t)
        sup.on_sent(t, t, 0.0)
        if int(sup.last_res.events[0]) & EVENT_DETECTED or sup.counters["settle_resets"] > resets:
            raw.append(k)
        if any(isinstance(a, FaultDetected) for a in acts):
            acted.append(k)
        cmd = [a for a in acts if isinstance(a, Command)][0]
        u = np.array([cmd.aileron, cmd.rudder]) * lim
        delay = first_delay if k == 0 else 1
        dist = plant.draw_disturbance()
        deltas = np.empty((SUBSTEPS, 2))
        for i in range(SUBSTEPS):
            if i == delay:
                applied = u
            dd = applied.copy()
            if onset is not None and t + i / (RATE * SUBSTEPS) >= onset:
                dd[0] = np.clip(dd[0] + 0.3, -lim[0], lim[0])
            deltas[i] = dd
        x = plant.advance_period(x, deltas, dist)
    return acted, sup.counters["settle_resets"], raw


def test_late_first_command_after_a_drift_looks_like_a_fault_without_the_settle_window():
    # the mechanism: every seed, declared at the second sample; its alert then, or with sensor
    # naming on ([isolation] sensors) once the sensor/surface decision is made (at most
    # sensor_wait_s later: measured at the wait, 41)
    wait = round(config.load().isolation.sensor_wait_s * RATE) if config.load(
    ).isolation.sensors else 0
    hits = [restart(8, None, seed=s)[0][:1] for s in range(4)]
    assert all(len(h) == 1 and 1 <= h[0] <= 1 + wait for h in hits), hits
    hits = [restart(0, None, seed=s)[0] for s in range(4)]
    assert hits == [[]] * 4, hits           # on time, nothing


def test_default_robust_detector_takes_the_late_first_command_without_settling():
    """The default detector's model-error bound grows with the 0.14 rad command step: no
    detection even without the settle window (measured, 8 seeds); a real fault still is."""
    hits = [restart(8, None, seed=s, overrides={})[0] for s in range(8)]
    assert hits == [[]] * 8, hits
    acted, _, _ = restart(8, None, onset=1.0, seed=0, overrides={})
    assert acted and 1.0 * RATE < acted[0] <= 1.0 * RATE + 5, acted


def test_settle_window_absorbs_the_transient_and_still_declares_real_faults():
    n = round(config.load().service.settle_s * RATE)
    assert n == 20
    for s in range(4):
        acted, resets, raw = restart(8, n, seed=s)
        assert acted == [] and resets >= 1 and raw, (s, acted, resets, raw)
    # a fault present from 0.053 s (inside the window) is declared once the window is over
    acted, _, _ = restart(8, n, onset=0.053, seed=2)
    assert acted and n <= acted[0] <= n + 3, acted
    # a fault well after the window: detected as usual, within two samples of the onset
    acted, _, _ = restart(8, n, onset=1.0037, seed=3)
    assert acted and 101 <= acted[0] <= 102, acted
