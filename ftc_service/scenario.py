"""Batch closed-loop Monte Carlo runs of the core against a sampled Aerosonde plant (offline).

The evaluator's vehicle: the same physics contract as the simulator (docs/DESIGN.md): exact
ZOH at ``physics_substeps`` sub-steps per sample, disturbance held per sample with variance
psd / T, white sensor noise, surface faults evaluated at every sub-step, mechanical limits.
Every row is one run; all rows step together through one :class:`~ftc_service.core.Core`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

import ftc_config
from .core import EVENT_DETECTED, Core
from .design import Design

__all__ = ["FaultRows", "Trace", "run_batch", "fault_rows"]

_KIND_CODE = {k: i for i, k in enumerate(ftc_config.FAULT_KINDS)}


@dataclass(frozen=True)
class FaultRows:
    """One fault per row (or none): arrays of shape (B,)."""
    actuator: np.ndarray        # -1 none, 0 aileron, 1 rudder
    kind: np.ndarray            # index into ftc_config.FAULT_KINDS, -1 none
    onset_s: np.ndarray
    p1: np.ndarray              # magnitude | rate | amplitude | - | - | factor
    p2: np.ndarray              # period (intermittent)
    p3: np.ndarray              # width (intermittent)


def fault_rows(specs: list[ftc_config.FaultSpec | None]) -> FaultRows:
    """FaultRows from one parsed spec (or None) per row."""
    B = len(specs)
    a = np.full(B, -1)
    k = np.full(B, -1)
    t0 = np.full(B, np.inf)
    p1, p2, p3 = np.zeros(B), np.ones(B), np.zeros(B)
    for i, s in enumerate(specs):
        if s is None:
            continue
        a[i], k[i], t0[i] = s.actuator_index, _KIND_CODE[s.kind], s.onset_s
        pr = dict(s.params)
        p1[i] = pr.get("magnitude", pr.get("rate", pr.get("amplitude", pr.get("factor", 0.0))))
        p2[i] = pr.get("period", 1.0)
        p3[i] = pr.get("width", 0.0)
    return FaultRows(a, k, t0, p1, p2, p3)


@dataclass
class Trace:
    """Per-sample records (T_steps, B, ...) when ``record`` is on, plus per-row summaries."""
    t: np.ndarray
    first_detection_s: np.ndarray        # (B,) first detection at or after onset, nan if none
    false_alarms: np.ndarray             # (B,) detections before onset
    detections: np.ndarray               # (B,) all detections
    actuator_at_detection: np.ndarray    # (B,) isolation at the end of the detection window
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


def _subset(fr: FaultRows, rows: np.ndarray) -> FaultRows:
    return FaultRows(*(getattr(fr, f)[rows] for f in ("actuator", "kind", "onset_s", "p1", "p2",
                                                       "p3")))


def _surfaces(u, t, fr: FaultRows, stuck_pos, lim):
    """Deflection (B, 2) from commands u at time t (s); updates the stuck positions."""
    delta = u.copy()
    B = u.shape[0]
    on = (fr.actuator >= 0) & (t >= fr.onset_s)
    rows = np.nonzero(on)[0]
    if rows.size:
        j = fr.actuator[rows]
        k = fr.kind[rows]
        uj = u[rows, j]
        dt = t - fr.onset_s[rows]
        add = np.where(k == 0, fr.p1[rows], 0.0)
        add = np.where(k == 1, fr.p1[rows] * dt, add)
        pulse = np.mod(dt, fr.p2[rows]) < fr.p3[rows] - 1e-12
        add = np.where(k == 2, fr.p1[rows] * pulse, add)
        val = np.clip(uj + add, -lim[j], lim[j])
        newly = (k == 3) & np.isnan(stuck_pos[rows])
        stuck_pos[rows[newly]] = np.clip(uj[newly], -lim[j[newly]], lim[j[newly]])
        val = np.where(k == 3, stuck_pos[rows], val)
        val = np.where(k == 4, 0.0, val)
        val = np.where(k == 5, np.clip(fr.p1[rows] * uj, -lim[j], lim[j]), val)
        delta[rows, j] = val
    return np.clip(delta, -lim, lim)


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
    n = model.n
    A, Bc, C, _, E = cfg.model.arrays()
    h = T / substeps
    nb, ne = Bc.shape[1], E.shape[1]
    Mx = np.zeros((n + nb + ne, n + nb + ne))
    Mx[:n, :n], Mx[:n, n:n + nb], Mx[:n, n + nb:] = A, Bc, E
    Md = scipy.linalg.expm(Mx * h)
    Ph, Gb, Ge = Md[:n, :n], Md[:n, n:n + nb], Md[:n, n + nb:]
    MT = scipy.linalg.expm(Mx * T)
    PT, GbT, GeT = MT[:n, :n], MT[:n, n:n + nb], MT[:n, n + nb:]
    rng = np.random.default_rng(seed)
    std_v = np.asarray(cfg.sensor_noise.std, float) if noise else np.zeros(model.m)
    std_d = np.sqrt(cfg.disturbance.psd / T) if noise else np.zeros(ne)
    lim = model.limit_rad
    core = Core(design, B, reconfigure=ftc)
    x = np.tile(np.asarray(cfg.model.initial_state or [0.0] * n, float), (B, 1))
    steps = int(round(duration_s / T))
    stuck_pos = np.full(B, np.nan)
    first_det = np.full(B, np.nan)
    fa = np.zeros(B, int)
    ndet = np.zeros(B, int)
    kind_final = np.full(B, -1)
    act_final = np.full(B, -2)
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
        y = x @ C.T + rng.standard_normal((B, model.m)) * std_v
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
        # Surfaces are constant over the period unless a ramp or a pulse train is active:
        # those rows take the sub-steps, the rest one exact step of length T.
        tv = (faults.kind == 1) | (faults.kind == 2)
        tv &= t + T > faults.onset_s
        delta = _surfaces(u, t, faults, stuck_pos, lim)
        dsum = delta * substeps
        x_next = x @ PT.T + delta @ GbT.T + dist @ GeT.T
        if tv.any():
            ri = np.nonzero(tv)[0]
            sub = _subset(faults, ri)
            xs, ds = x[ri], dist[ri]
            acc = np.zeros((ri.size, 2))
            for s in range(substeps):
                dl = _surfaces(u[ri], t + s * h, sub, stuck_pos[ri], lim)
                acc += dl
                xs = xs @ Ph.T + dl @ Gb.T + ds @ Ge.T
            x_next[ri] = xs
            dsum[ri] = acc
        x = x_next
        sat += (np.abs(dsum / substeps) >= lim - 1e-9)
        if record:
            rec["phi"].append(x[:, 3].copy())
            rec["beta"].append(y[:, 0].copy())
            rec["u"].append(u.copy())
            rec["delta"].append(dsum / substeps)
            rec["residual"].append(res.residual.copy())
            rec["sprt"].append(res.sprt.copy())
            rec["fault"].append(res.fault.copy())
            rec["controller"].append(res.controller.copy())
            rec["innovation"].append(res.innovation.copy())
        if progress is not None and k % max(1, steps // 20) == 0:
            progress(k / steps)
    return Trace(t=tt, first_detection_s=first_det, false_alarms=fa, detections=ndet,
                 actuator_at_detection=act_final, kind_final=kind_final, ise_phi=ise_phi,
                 ise_beta=ise_beta, saturated_frac=sat / max(steps, 1), unrecoverable=unrec,
                 pulse_flags=det_times,
                 rec={k: np.array(v) for k, v in rec.items()} if record else {},
                 monitors=[dict(first_alarm_s=f, alarms_before_onset=p, alarms=a)
                           for f, p, a in zip(m_first, m_pre, m_all)])
