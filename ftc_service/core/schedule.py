"""Turbulence scheduling of the Kalman residual (``[disturbance] schedule``; pure, arrays in/out).

The JSBSim designs' Kalman residual (``design._kalman``) models the turbulence of one preset
(moderate by default): in calmer air its gust states explain part of a small fault, which it then
finds late (``ftc-eval robustness``: a 0.05 rad aileron step 675 ms in calm air against a
full-information bound of 15 ms). The schedule runs a second steady-state Kalman predictor beside
it, designed for calm air (``[disturbance] schedule_preset``, "none" by default: the kinematic
model error only), on the same augmented model (A_o, B_o, C_o) with its own gain L_c and
whitening W_c, and a second SPRT on its normalised innovations, which may raise an alarm only
while the innovations have shown, for long enough, that the air is calm.

The choice is a multiple-model likelihood test between the two predictors (Magill 1965; the
steady-state innovations e_k of predictor i are N(0, S_i) when its model holds). Per sample
the log-likelihood ratio of the calm model against the rough one,

    c_k = 1/2 (|W_r e_r,k|^2 - |W_c e_c,k|^2) + 1/2 (ln det S_r - ln det S_c) - b T,

(W_i = S_i^{-1/2}, b ``schedule_bias_nats_s`` a bias toward the rough model, nats/s) is summed
with forgetting, lambda = exp(-T / ``schedule_memory_s``): l_k = min(lambda l_(k-1) + c_k,
``schedule_cap_nats``). The calm test is armed once l_k >= ``schedule_enter_nats`` and disarmed
at once when l_k < ``schedule_leave_nats`` (hysteresis: to the rough design at once, to the
calm one only after the discounted evidence has grown from the leave level to the enter level;
switching toward calm too early is where false alarms come from). A fault, like turbulence,
drives l_k down; the cap bounds how long a rough spell takes to disarm the calm test.

The likelihood ratio tells turbulence from calm air, not model error from a fault: both
predictors share the trim linearisation, so a bias both see (the nonlinear kinematics of a
banked turn) leaves l_k high while the calm test, expecting nothing but sensor noise, alarms
on it (the JSBSim Aerosonde's heading changes: ~50 calm-test alarms in 300 s per aircraft
without the gate below). So the calm test is armed only in level flight near the trim: the
measured bank |phi| (``y`` through C^+, state 3 of the lateral model) within
``schedule_level_bank_rad`` for ``schedule_level_hold_s`` since the last bank beyond it (a
new core has seen none: the JSBSim cases' faults come 2 s after the start); a bank beyond it
disarms at once. Measured with 4 aircraft flying the heading changes for 300 s in calm air
(+60, -120, +60 deg every 10 s): a 1 s hold still let ~37 calm-test alarms per aircraft
through in the level spells after the turns, 5 s none (the calm test never armed there).

Hand-over: the calm predictor runs at every sample whether armed or not (its innovations
are what the likelihood ratio rates), carried as its difference from the rough one,
dc = xhat_c - xhat (every change the core makes to xhat outside the prediction -- a seed,
the applied-input correction, a turn's kinematics -- is made to both, so dc needs nothing but
its own prediction and a zero at a seed); it is never restarted from the rough one's
estimate (whose error is far above the calm design's steady state: doing so at each arming
raised 541 false alarms in 1 h of calm air). The calm SPRT's evidence is held at 0 while
disarmed and restarts from 0 when armed: a switch never carries evidence across designs, so
it never raises an alarm by itself. The rough design's SPRT and GLR run unchanged: the
schedule can only add alarms (earlier detections, or false alarms where the arming was
wrong).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import sprt

__all__ = ["ScheduleParams", "make_params", "seed", "test", "predict"]


@dataclass(frozen=True)
class ScheduleParams:
    """The calm predictor and the arming rule (module docstring).

    ``L`` (n_o, m) its gain, ``W`` (p, m) its whitening S_c^{-1/2} (p = m), ``W_rough`` (p, m)
    the rough predictor's, ``logdet`` = 1/2 (ln det S_r - ln det S_c) (nats), ``margin`` (p,)
    the innovation margin both SPRTs divide by (``design.innovation_margin``), ``decay``
    lambda, ``bias`` b T (nats per sample), ``enter``, ``leave``, ``cap`` (nats), ``sprt`` the
    calm test's parameters (the rough one's), ``preset`` the calm design's preset name,
    ``phi_row`` (m,) the bank from a measurement (phi = phi_row . y), ``level_bank`` (rad) and
    ``level_hold`` (samples) the level-flight gate."""
    L: np.ndarray
    W: np.ndarray
    W_rough: np.ndarray
    logdet: float
    margin: np.ndarray
    decay: float
    bias: float
    enter: float
    leave: float
    cap: float
    sprt: sprt.SprtParams
    preset: str
    phi_row: np.ndarray
    level_bank: float
    level_hold: int


def make_params(L_c: np.ndarray, W_c: np.ndarray, W_r: np.ndarray, margin: np.ndarray,
                T_s: float, memory_s: float, bias_nats_s: float, enter_nats: float,
                leave_nats: float, cap_nats: float, sp: sprt.SprtParams, preset: str,
                phi_row: np.ndarray, level_bank_rad: float, level_hold_s: float
                ) -> ScheduleParams:
    """:class:`ScheduleParams` from the two predictors' gains and whitenings (``W_i`` =
    S_i^{-1/2}, so 1/2 ln det S_i = -ln |det W_i|)."""
    logdet = float(np.linalg.slogdet(W_c)[1] - np.linalg.slogdet(W_r)[1])
    return ScheduleParams(L=np.asarray(L_c, float), W=np.asarray(W_c, float),
                          W_rough=np.asarray(W_r, float), logdet=logdet,
                          margin=np.asarray(margin, float), decay=math.exp(-T_s / memory_s),
                          bias=float(bias_nats_s) * T_s, enter=float(enter_nats),
                          leave=float(leave_nats), cap=float(cap_nats), sprt=sp, preset=preset,
                          phi_row=np.asarray(phi_row, float), level_bank=float(level_bank_rad),
                          level_hold=max(0, int(round(level_hold_s / T_s))))


def seed(dc: np.ndarray, sprt_c: np.ndarray, rows: np.ndarray) -> None:
    """Rows (re)seeded with the rough predictor (``xhat = C_o^+ y``): the calm one too (dc = 0),
    its test from 0. In place."""
    dc[rows] = 0.0
    sprt_c[rows] = 0.0


def test(par: ScheduleParams, C_o: np.ndarray, dc: np.ndarray, ll: np.ndarray,
         armed: np.ndarray, level_n: np.ndarray, sprt_c: np.ndarray, y: np.ndarray,
         innov: np.ndarray, run: np.ndarray, allow: np.ndarray
         ) -> tuple[np.ndarray, ...]:
    """One sample: the calm predictor's innovations, the arming rule, the calm SPRT.

    ``dc`` (B, n_o) xhat_c - xhat, ``ll`` (B,) the discounted log-likelihood ratio l,
    ``armed`` (B,) bool, ``level_n`` (B,) int tested samples in a row within the level gate,
    ``sprt_c`` (B, p, S, 2) the calm test's state, ``y`` (B, m) the measurement, ``innov``
    (B, m) the rough predictor's innovations y - C_o xhat, ``run`` (B,) the tested rows,
    ``allow`` (B,) rows where the calm test may alarm (no fault declared). Returns (dc,
    innov_c, ll, armed, level_n, sprt_c, alarm (B, p)): innov_c = innov - C_o dc (for
    :func:`predict`; dc unchanged). Rows not tested keep ll,
    armed and level_n; a disarmed row's test is held at 0."""
    innov_c = innov - dc @ C_o.T
    level = np.abs(y @ par.phi_row) <= par.level_bank
    level_n = np.where(run, np.where(level, level_n + 1, 0), level_n)
    e_c = innov_c @ par.W.T
    e_r = innov @ par.W_rough.T
    c = 0.5 * (np.einsum("bi,bi->b", e_r, e_r) - np.einsum("bi,bi->b", e_c, e_c)) \
        + par.logdet - par.bias
    ll_new = np.minimum(par.decay * ll + c, par.cap)
    ll = np.where(run, ll_new, ll)
    armed_new = np.where(armed, ll >= par.leave, ll >= par.enter) & (level_n > par.level_hold)
    # to rough: at once; to calm: from a test at rest (held at 0 while disarmed), on the calm
    # predictor's own estimate (restarting it from the rough one's at the switch raised 541
    # false alarms in 1 h of calm air: that estimate's error is far above the calm design's
    # steady state, which its small gain then takes seconds to work off)
    armed = np.where(run, armed_new, armed)
    active = run & armed & allow
    eta_c = np.where(active[:, None], e_c / par.margin, 0.0)
    state, alarm, _, _ = sprt.update(par.sprt, sprt_c, eta_c, active)
    state = np.where(active[:, None, None, None], state, 0.0)
    return dc, innov_c, ll, armed, level_n, state, alarm & active[:, None]


def predict(par: ScheduleParams, A_o: np.ndarray, L_r: np.ndarray, dc: np.ndarray,
            innov: np.ndarray, innov_c: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """dc for the next sample: xhat_c' - xhat' = A_o dc + L_c innov_c - L_r innov (the inputs
    cancel), on the valid rows (the others keep theirs; they re-seed at their next sample)."""
    nxt = dc @ A_o.T + innov_c @ par.L.T - innov @ L_r.T
    return np.where(valid[:, None], nxt, dc)
