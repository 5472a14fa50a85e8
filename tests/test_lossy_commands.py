"""Why lost commands make false alarms, in a deterministic closed loop (no sockets).

The vehicle applies the last command it *received*. When the command answering sample k is lost
(or arrives after t_k+1), the plant flies period k with the previous one while the core assumed
its own u_k: the FDI sees an aileron input step of u_(k-1) - u_k, the very signature of an abrupt
aileron fault. With the default LQR weights the command is noise-driven (std of u_k - u_(k-1)
about 0.02 rad per sample at 100 Hz), so one lost command looks like a 4-11 sigma roll-rate
jump and the 8-sigma SPRT fires. The service cannot know which command was lost (the vehicle does
not report what it applied), so it cannot correct the core's assumption by itself.

Measured here with the bundled plant and the real core: 20 % command loss -> tens of false
alarms per minute with the first default tuning (``[lqr] input_max`` 0.35 rad), none with smoother
commands (``input_max`` 0.05 rad: command increments about 6x smaller, roll std 0.009 -> 0.014
rad), which is therefore the default now; the core also assumes the held command for a missing
sample (no command goes out for it).
"""
from __future__ import annotations

import numpy as np
import pytest

import config
from ftc_service.core import EVENT_DETECTED, Core
from ftc_service.core.design import design
try:                                   # the plant moves from sim_bridge to its own package
    from aerosonde.plant import Plant
except ImportError:
    from sim_bridge.plant import Plant

RATE = 100.0
SUBSTEPS = 10
SMOOTH = {"lqr": {"input_max": [0.05, 0.05]}}        # the default since the lossy-link work
AGGRESSIVE = {"lqr": {"input_max": [0.35, 0.35]}}   # the first default: noise-driven commands


def closed_loop(cfg, seconds: float, *, cmd_loss=0.0, cmd_delay_max=0, tm_loss=0.0,
                onset=None, magnitude=0.3, seed=1, max_predicted=5):
    """Plant + core at 100 Hz. Telemetry lost with ``tm_loss`` (the core predicts, no command is
    sent); each command lost with ``cmd_loss`` or delayed by U{0..cmd_delay_max} physics
    sub-steps (1 ms each); the plant holds the last command received. Returns (detection times,
    sample times the core saw, du std)."""
    rng = np.random.default_rng(seed)
    plant = Plant.from_config(cfg, RATE, seed)
    core = Core(design(cfg, RATE), batch=1)
    lim = np.asarray(cfg.actuators.limit_rad, float)
    x = np.zeros(plant.n)
    applied = np.zeros(2)
    pending: list[tuple[int, int, np.ndarray]] = []         # (due sub-step, stamp k, u)
    last_stamp = -1
    detections, seen, us = [], [], []
    last_valid = None
    for k in range(int(round(seconds * RATE))):
        t = k / RATE
        y = plant.measure(x, applied)
        if rng.random() >= tm_loss:
            if last_valid is not None:
                gap = k - last_valid - 1
                if gap > max_predicted:
                    core.reset()
                else:
                    for _ in range(gap):
                        core.step(np.asarray(core.y_pred, float), np.zeros(1, bool))
            last_valid = k
            res = core.step(y[None, :], np.ones(1, bool))
            u = np.asarray(res.u, float)[0].copy()
            us.append(u)
            seen.append(t)
            if int(res.events[0]) & EVENT_DETECTED:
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
    periods; an abrupt aileron fault is still caught within three delivered samples."""
    cfg = config.load(overrides=SMOOTH)
    det, _, du_std = closed_loop(cfg, 30.0, cmd_loss=0.2, cmd_delay_max=20, tm_loss=0.2, seed=4)
    assert det == [], det
    assert du_std[0] < 0.006, du_std
    for seed in (11, 12, 13):
        onset = 6.0 + 0.0037 * seed
        det, seen, _ = closed_loop(cfg, 7.0, cmd_loss=0.2, cmd_delay_max=20, tm_loss=0.2,
                                   onset=onset, seed=seed)
        assert det and det[0] > onset, (seed, det)
        delivered = [t for t in seen if t > onset]
        assert det[0] <= delivered[2] + 1e-9, (seed, det[0], delivered[:4])


def test_default_tuning_tolerates_20pct_command_loss():
    """The default [lqr] weights are the smooth ones (input_max 0.05 rad), and a missing sample
    makes the core assume the held command: 20 % loss both ways with delays, no false alarm."""
    det, _, du_std = closed_loop(config.load(), 20.0, cmd_loss=0.2, seed=4)
    assert det == [], f"{len(det)} false alarms in 20 s (du std {du_std}): {det[:5]}"
    det, _, du_std = closed_loop(config.load(), 20.0, cmd_loss=0.2, cmd_delay_max=20,
                                 tm_loss=0.2, seed=4)
    assert det == [], f"{len(det)} false alarms in 20 s (du std {du_std}): {det[:5]}"
