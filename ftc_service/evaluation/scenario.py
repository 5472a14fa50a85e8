"""Batch closed-loop Monte Carlo runs of the core against a sampled Aerosonde plant (offline).

The evaluator flies the simulator's vehicle: ``aerosonde.Vehicle`` (the plant and the surface /
fault model of ``aerosonde``, the same code ``sim_bridge`` runs as a batch of one), exact ZOH at
``substeps`` sub-steps per sample, surfaces evaluated at every sub-step start, mechanical and
rate limits (docs/DESIGN.md). Rows whose surfaces are constant over a period take one exact
closed-form step; rows with a fault starting inside it, a ramp, a pulse train or a slewing rate
limit are sub-stepped. The disturbance is held per sample with variance psd / T and the sensor
noise is white; both are drawn here from one ``default_rng(seed)`` stream (sensor noise, then
disturbance, each sample). Every row is one run; all rows step together through one
:class:`~ftc_service.core.Core`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

import config
from aerosonde import KIND_CODE, Plant, Vehicle, fault_params
from ..core.engine import EVENT_DETECTED, Core
from ..core.design import Design

__all__ = ["FaultRows", "Trace", "run_batch", "fault_rows", "vehicle"]

@dataclass(frozen=True)
class FaultRows:
    """One fault per row (or none): arrays of shape (B,)."""
    actuator: np.ndarray        # -1 none, 0 aileron, 1 rudder
    kind: np.ndarray            # index into config.FAULT_KINDS, -1 none
    onset_s: np.ndarray
    p1: np.ndarray              # magnitude | rate | amplitude | - | - | factor
    p2: np.ndarray              # period (intermittent)
    p3: np.ndarray              # width (intermittent)


def fault_rows(specs: list[config.FaultSpec | None]) -> FaultRows:
    """FaultRows from one parsed spec (or None) per row."""
    B = len(specs)
    a = np.full(B, -1)
    k = np.full(B, -1)
    t0 = np.full(B, np.inf)
    p1, p2, p3 = np.zeros(B), np.ones(B), np.zeros(B)
    for i, s in enumerate(specs):
        if s is None:
            continue
        a[i], k[i], t0[i] = s.actuator_index, KIND_CODE[s.kind], s.onset_s
        p1[i], p2[i], p3[i] = fault_params(s.kind, dict(s.params))
    return FaultRows(a, k, t0, p1, p2, p3)


@dataclass
class Trace:
    """Per-sample records (T_steps, B, ...) when ``record`` is on, plus per-row summaries."""
    t: np.ndarray
    first_detection_s: np.ndarray        # (B,) first detection at or after onset, nan if none
    false_alarms: np.ndarray             # (B,) detections before onset
    detections: np.ndarray               # (B,) all detections
    actuator_at_detection: np.ndarray    # (B,) isolation at the end of the detection window
    actuator_at_declaration: np.ndarray  # (B,) surface named by the first detection (-2 none)
    kind_final: np.ndarray               # (B,) kind at the end of the first window
    ise_phi: np.ndarray                  # (B,) integral of phi^2 after onset, rad^2 s
    ise_beta: np.ndarray                 # (B,) integral of beta^2 after onset
    saturated_frac: np.ndarray           # (B, 2) fraction of samples with a surface at its limit
    unrecoverable: np.ndarray            # (B,) a fault_unrecoverable was raised
    pulse_flags: list = field(default_factory=list)   # per row: detection times (s)
    rec: dict = field(default_factory=dict)
    # one dict per entry of ``monitors``: first_alarm_s (B,) first alarm after onset (nan if
    # none), alarms_before_onset (B,) alarms at t <= onset, alarms (B,) all alarms
    monitors: list = field(default_factory=list)


def vehicle(design: Design, faults: FaultRows, substeps: int = 10) -> Vehicle:
    """The noise-free batch of vehicles ``run_batch`` flies (B = rows of ``faults``), at the
    design's sample period with ``substeps`` sub-steps, faults set, at the initial state."""
    cfg = design.cfg
    A, Bc, C, D, E = cfg.model.arrays()
    plant = Plant(A, Bc, C, D, E, 1.0 / design.model.T_s, substeps, np.zeros(E.shape[1]),
                  np.zeros(C.shape[0]))
    veh = Vehicle(plant, design.model.limit_rad, cfg.actuators.rate_limit_rad_s,
                  faults.actuator.shape[0], cfg.model.initial_state)
    veh.set_rows(faults.actuator, faults.kind, faults.onset_s, faults.p1, faults.p2, faults.p3)
    return veh


def run_batch(design: Design, faults: FaultRows, duration_s: float, seed: int = 0,
              noise: bool = True, substeps: int = 10, record: bool = False,
              ftc: bool = True, progress=None, monitors=None) -> Trace:
    """Run B closed-loop runs for ``duration_s`` of simulated time.

    ``ftc=False`` flies the nominal LQG only (no reconfiguration: the bank is held on model 0).
    ``progress(fraction)`` is called now and then on long batches.
    ``monitors``: optional objects with ``update(t, res, y, x) -> alarm (B,) bool``, called at
    every sample after the core step with the sample time t (s), the core's
    :class:`~ftc_service.core.StepResult`, the measurement y (B, m) and the true plant state x
    (B, n) at t (read-only views: do not modify). A True entry is one alarm event of that row;
    ``Trace.monitors`` summarises them per monitor. They observe only (the loop is unchanged).
    """
    cfg = design.cfg
    model = design.model
    T = model.T_s
    B = faults.actuator.shape[0]
    C = np.asarray(cfg.model.C, float)
    veh = vehicle(design, faults, substeps)
    ne = veh.plant.E.shape[1]
    rng = np.random.default_rng(seed)
    std_v = np.asarray(cfg.sensor_noise.std, float) if noise else np.zeros(model.m)
    std_d = np.sqrt(cfg.disturbance.psd / T) if noise else np.zeros(ne)
    lim = model.limit_rad
    core = Core(design, B, reconfigure=ftc)
    steps = int(round(duration_s / T))
    first_det = np.full(B, np.nan)
    fa = np.zeros(B, int)
    ndet = np.zeros(B, int)
    kind_final = np.full(B, -1)
    act_final = np.full(B, -2)
    act_decl = np.full(B, -2)
    ise_phi = np.zeros(B)
    ise_beta = np.zeros(B)
    sat = np.zeros((B, 2))
    unrec = np.zeros(B, bool)
    det_times: list[list[float]] = [[] for _ in range(B)]
    window_end = np.full(B, -1)
    rec: dict[str, list] = {k: [] for k in ("phi", "beta", "u", "delta", "residual", "sprt",
                                               "fault", "controller", "innovation")}
    tt = np.arange(steps) * T
    mons = list(monitors or [])
    m_first = [np.full(B, np.nan) for _ in mons]
    m_pre = [np.zeros(B, int) for _ in mons]
    m_all = [np.zeros(B, int) for _ in mons]
    for k in range(steps):
        t = k * T
        x = veh.x
        y = veh.output() + rng.standard_normal((B, model.m)) * std_v
        res = core.step(y)
        u = res.u
        for i, mon in enumerate(mons):
            al = np.asarray(mon.update(t, res, y, x), bool).reshape(B)
            if al.any():
                m_all[i] += al
                m_pre[i] += al & (t <= faults.onset_s)
                newm = al & (t > faults.onset_s) & np.isnan(m_first[i])
                m_first[i][newm] = t
        det = (res.events & EVENT_DETECTED) > 0
        if det.any():
            ndet += det
            pre = det & (t <= faults.onset_s)
            fa += pre
            post = det & (t > faults.onset_s)
            newfirst = post & np.isnan(first_det)
            first_det[newfirst] = t
            act_decl[newfirst] = res.actuator[newfirst]
            window_end[newfirst] = k + design.window * design.window_block
            for i in np.nonzero(post)[0]:
                det_times[i].append(t)
        # isolation and kind of the first episode: the last decision while it was still
        # declared, up to the end of the classification window
        track = (window_end >= k) & res.fault
        kind_final[track] = res.kind[track]
        act_final[track] = res.actuator[track]
        unrec |= (res.events & 8) > 0
        after = t >= faults.onset_s
        ise_phi += np.where(after, x[:, 3] ** 2, 0.0) * T
        ise_beta += np.where(after, (x @ C.T)[:, 0] ** 2, 0.0) * T
        dist = rng.standard_normal((B, ne)) * std_d
        delta = veh.advance(k, u, dist)        # mean deflection over the period's sub-steps
        x = veh.x
        sat += (np.abs(delta) >= lim - 1e-9)
        if record:
            rec["phi"].append(x[:, 3].copy())
            rec["beta"].append(y[:, 0].copy())
            rec["u"].append(u.copy())
            rec["delta"].append(delta)
            rec["residual"].append(res.residual.copy())
            rec["sprt"].append(res.sprt.copy())
            rec["fault"].append(res.fault.copy())
            rec["controller"].append(res.controller.copy())
            rec["innovation"].append(res.innovation.copy())
        if progress is not None and k % max(1, steps // 20) == 0:
            progress(k / steps)
    return Trace(t=tt, first_detection_s=first_det, false_alarms=fa, detections=ndet,
                 actuator_at_detection=act_final, actuator_at_declaration=act_decl,
                 kind_final=kind_final, ise_phi=ise_phi,
                 ise_beta=ise_beta, saturated_frac=sat / max(steps, 1), unrecoverable=unrec,
                 pulse_flags=det_times,
                 rec={k: np.array(v) for k, v in rec.items()} if record else {},
                 monitors=[dict(first_alarm_s=f, alarms_before_onset=p, alarms=a)
                           for f, p, a in zip(m_first, m_pre, m_all)])
