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

Start-up (:func:`startup`): a seed sets both estimates to C_o^+ y, whose error (the beta
sensor's noise on the side velocity) is far above the calm design's steady state, so with
the steady-state S_c the first second of a calm flight read as rough air (ll down to -490
nats; the JSBSim Aerosonde, calm, 16 no-fault rows, ``Core.schedule_armed`` sampled: armed
at 0.5-5.8 s, 11 of 16 by the 2 s fault onset). The calm predictor therefore runs the
time-varying Kalman gain from the seed's covariance, and the ratio and the calm SPRT use
both predictors' innovation covariances at the age since the seed (tables, the same for
every row): the same 16 rows arm at 0.37-0.53 s.
``ftc-eval --config FILE robustness --quick --rates 100 --hours 1 --jobs 1 --case
aerosonde-calm`` (FILE ``[disturbance]`` ``schedule = true``): 0 false alarms in 1 h, the
0.05 rad aileron step 10 ms (bound 10), the 0.05 rad/s drift 120 ms (bound 110), the 0.1 rad/s
rudder drift 130 ms (bound 130); the cost is the isolation of the earlier declarations (the
surface is named on the rough residual's windows: the drift right in 2 of 4 runs, the stuck
aileron, now found in 3 of 4, in 1 of 3).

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

import itertools
import math
from dataclasses import dataclass

import numpy as np

from . import isolation, observer, sprt

__all__ = ["ScheduleParams", "make_params", "startup", "seed", "test", "name", "predict"]


@dataclass(frozen=True)
class ScheduleParams:
    """The calm predictor and the arming rule (module docstring).

    ``L`` (K + 1, n_o, m) its gain by age (samples tested since a seed; the last entry, the
    steady state, from age K on), ``W`` (K + 1, p, m) its whitening S_c,k^{-1/2} (p = m),
    ``W_rough`` (K + 1, p, m) the rough predictor's S_r,k^{-1/2}, ``logdet`` (K + 1,)
    1/2 (ln det S_r,k - ln det S_c,k) (nats) (:func:`startup`), ``margin`` (p,) the innovation
    margin both SPRTs divide by (``design.innovation_margin``), ``decay`` lambda, ``bias`` b T
    (nats per sample), ``enter``, ``leave``, ``cap`` (nats), ``sprt`` the calm test's
    parameters (the rough one's), ``preset`` the calm design's preset name, ``phi_row`` (m,)
    the bank from a measurement (phi = phi_row . y), ``level_bank`` (rad) and ``level_hold``
    (samples) the level-flight gate, ``iso`` the isolation on the calm residual (:func:`name`:
    its surface directions G_c, white unit-variance increments)."""
    L: np.ndarray
    W: np.ndarray
    W_rough: np.ndarray
    logdet: np.ndarray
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
    iso: isolation.IsolationParams

    @property
    def settle(self) -> int:
        """K: the age (tested samples since a seed) from which the steady state is used."""
        return self.L.shape[0] - 1


def _inv_sqrt(S: np.ndarray) -> np.ndarray:
    """The symmetric S^{-1/2} of a covariance (``observer.kalman_design``'s W)."""
    S = 0.5 * (S + S.T)
    mu, U = np.linalg.eigh(S)
    W = (U / np.sqrt(mu)) @ U.T
    return 0.5 * (W + W.T)


def startup(A_o: np.ndarray, C_o: np.ndarray, R: np.ndarray, Q_c: np.ndarray,
            P0_c: np.ndarray, L_c: np.ndarray, W_c: np.ndarray, Q_r: np.ndarray,
            P0_r: np.ndarray, L_r: np.ndarray, W_r: np.ndarray, tol: float = 1e-3,
            max_samples: int = 100_000, L_r_start: np.ndarray | None = None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The two predictors' statistics from a seed until their steady state (tables by age k).

    A seed sets both estimates to C_o^+ y_s (``Core``): its error covariance is P0 (the
    sensor noise through C_o^+, and each hypothesis' stationary gust covariance on the gust
    states: ``P0_c``, ``P0_r``, ``observer.seed_prior``), far above the calm design's steady
    state (the side velocity from the beta sensor's noise, which the calm predictor needs
    ~1.5 s of flight to average: the steady-state statistics rated a calm start as rough air,
    ll down to -490 nats in the first second on the JSBSim Aerosonde, calm, 16 rows: the
    arming came at 0.5-5.8 s). The prior at age k (the k-th tested sample after the seed) has
    covariance P_k, P_0^- = A P0 A' + Q; the innovations are N(0, S_k), S_k = C P_k C' + R
    (Anderson & Moore 1979, ch. 3):

    * calm: the time-varying Kalman predictor (the optimal gain from that prior,
      ``observer.kalman_recursion``, the recursion of the Kalman residual's own start
      ``observer.kalman_start``);
    * rough: the gain the FDI observer applies, G_k = ``L_r_start[k]`` for k < N (its
      time-varying start, ``[observer] kalman_start = "exact"``, ``Design.start_L``) and its
      steady-state L_r after (from the seed with ``L_r_start`` None, ``"steady"``), so
      P_k+1 = F_k P_k F_k' + Q_r + G_k R G_k', F_k = A - G_k C (Joseph's form, any gain).

    Both are the same for every row (no data in them), so they are tables: the first age K
    >= N whose whitened S_k of both are within ``tol`` of the identity (max entry of
    W_ss S_k W_ss' - I) and the calm gain within ``tol`` of L_c (relative to its largest
    entry) ends them, entry K the steady state itself (L_c, W_c, W_r). Returns (L (K+1, n_o,
    m), W_c (K+1, m, m), W_r (K+1, m, m), logdet (K+1,) 1/2 (ln det S_r,k - ln det S_c,k)).
    """
    A, C, R = (np.asarray(x, float) for x in (A_o, C_o, R))
    m = C.shape[0]
    eye = np.eye(m)
    n_start = 0 if L_r_start is None else int(np.shape(L_r_start)[0])
    Pr = A @ np.asarray(P0_r, float) @ A.T + Q_r
    scale = max(float(np.max(np.abs(L_c))), 1e-300)
    Ls, Wc, Wr, ld = [], [], [], []
    calm = observer.kalman_recursion(A, C, Q_c, R, P0_c)
    for k, (Lk, Sc, Wck) in enumerate(itertools.islice(calm, int(max_samples))):
        Sr = C @ Pr @ C.T + R
        if (k >= n_start and np.max(np.abs(W_c @ Sc @ W_c.T - eye)) < tol
                and np.max(np.abs(W_r @ Sr @ W_r.T - eye)) < tol
                and np.max(np.abs(Lk - L_c)) < tol * scale):
            break
        Ls.append(Lk)
        Wc.append(Wck)
        Wr.append(_inv_sqrt(Sr))
        ld.append(0.5 * (np.linalg.slogdet(Sr)[1] - np.linalg.slogdet(Sc)[1]))
        G = L_r if L_r_start is None or k >= n_start else np.asarray(L_r_start[k], float)
        F = A - G @ C
        Pr = F @ Pr @ F.T + (Q_r + G @ R @ G.T)
        Pr = 0.5 * (Pr + Pr.T)
    Ls.append(np.asarray(L_c, float))
    Wc.append(np.asarray(W_c, float))
    Wr.append(np.asarray(W_r, float))
    ld.append(float(np.linalg.slogdet(W_c)[1] - np.linalg.slogdet(W_r)[1]))
    return np.array(Ls), np.array(Wc), np.array(Wr), np.array(ld)


def make_params(tables: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                G_c: np.ndarray, min_samples: int, ambiguity_nats: float, margin: np.ndarray,
                T_s: float, memory_s: float, bias_nats_s: float, enter_nats: float,
                leave_nats: float, cap_nats: float, sp: sprt.SprtParams, preset: str,
                phi_row: np.ndarray, level_bank_rad: float, level_hold_s: float
                ) -> ScheduleParams:
    """:class:`ScheduleParams` from the start-up tables of :func:`startup` (L, W_c, W_r,
    logdet by age) and the calm residual's surface directions ``G_c`` (p, 2)."""
    L, W, W_r, logdet = (np.asarray(x, float) for x in tables)
    G = np.asarray(G_c, float)
    p = G.shape[0]
    eye = np.eye(p)
    ip = isolation.IsolationParams(Z=np.zeros(p), G=G, Sigma_inv=eye,
                                   var=1.0 / np.einsum("pj,pj->j", G, G), SiG=G.copy(),
                                   min_samples=min_samples, ambiguity_nats=ambiguity_nats,
                                   Sigma=eye.copy(), lag=np.zeros((p, p)))
    return ScheduleParams(L=L, W=W, W_rough=W_r, logdet=logdet,
                          margin=np.asarray(margin, float), decay=math.exp(-T_s / memory_s),
                          bias=float(bias_nats_s) * T_s, enter=float(enter_nats),
                          leave=float(leave_nats), cap=float(cap_nats), sprt=sp, preset=preset,
                          phi_row=np.asarray(phi_row, float), level_bank=float(level_bank_rad),
                          level_hold=max(0, int(round(level_hold_s / T_s))), iso=ip)


def seed(dc: np.ndarray, sprt_c: np.ndarray, ev_S: np.ndarray, ev_n: np.ndarray,
         age: np.ndarray, rows: np.ndarray) -> None:
    """Rows (re)seeded with the rough predictor (``xhat = C_o^+ y``): the calm one too (dc = 0),
    its test and their evidence windows from 0, its age (tested samples since the seed) 0.
    In place."""
    dc[rows] = 0.0
    sprt_c[rows] = 0.0
    ev_S[rows] = 0.0
    ev_n[rows] = 0
    age[rows] = 0


def test(par: ScheduleParams, C_o: np.ndarray, dc: np.ndarray, ll: np.ndarray,
         armed: np.ndarray, level_n: np.ndarray, sprt_c: np.ndarray, ev_S: np.ndarray,
         ev_n: np.ndarray, age: np.ndarray, y: np.ndarray, innov: np.ndarray, run: np.ndarray,
         allow: np.ndarray) -> tuple[np.ndarray, ...]:
    """One sample: the calm predictor's innovations, the arming rule, the calm SPRT.

    ``dc`` (B, n_o) xhat_c - xhat, ``ll`` (B,) the discounted log-likelihood ratio l,
    ``armed`` (B,) bool, ``level_n`` (B,) int tested samples in a row within the level gate,
    ``sprt_c`` (B, p, S, 2) the calm test's state, ``ev_S`` (B, p, S, 2, p), ``ev_n``
    (B, p, S, 2) each calm test's evidence window (the sum and count of the calm residuals
    e_c since it last restarted, as ``engine``'s ``ev_S``, ``ev_n`` of the rough tests),
    ``age`` (B,) int tested samples since the seed (the tables' index, capped at K), ``y``
    (B, m) the measurement, ``innov`` (B, m) the rough predictor's innovations y - C_o xhat,
    ``run`` (B,) the tested rows, ``allow`` (B,) rows where the calm test may alarm (no fault
    declared). Returns (gain (B, n_o) the calm predictor's correction L_c,k innov_c for
    :func:`predict`, ll, armed, level_n, sprt_c, ev_S, ev_n, age, alarm (B, p), win_S, win_n)
    with innov_c = innov - C_o dc and (win_S, win_n) the windows with this sample, before the
    restarts (:func:`name`'s evidence). Rows not tested keep ll, armed, level_n and age; a
    disarmed row's test and windows are held at 0."""
    k = np.minimum(age, par.settle)
    innov_c = innov - dc @ C_o.T
    level = np.abs(y @ par.phi_row) <= par.level_bank
    level_n = np.where(run, np.where(level, level_n + 1, 0), level_n)
    e_c = np.einsum("bij,bj->bi", par.W[k], innov_c)
    e_r = np.einsum("bij,bj->bi", par.W_rough[k], innov)
    c = 0.5 * (np.einsum("bi,bi->b", e_r, e_r) - np.einsum("bi,bi->b", e_c, e_c)) \
        + par.logdet[k] - par.bias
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
    act = active[:, None, None, None]
    state = np.where(act, state, 0.0)
    win_S = np.where(act[..., None], ev_S + e_c[:, None, None, None, :], 0.0)
    win_n = np.where(act, ev_n + 1, 0)
    rest = state == 0.0
    ev_S = np.where(rest[..., None], 0.0, win_S)
    ev_n = np.where(rest, 0, win_n)
    gain = np.einsum("bij,bj->bi", par.L[k], innov_c)
    return (gain, ll, armed, level_n, state, ev_S, ev_n, age + run, alarm & active[:, None],
            win_S, win_n)


def name(par: ScheduleParams, alarm: np.ndarray, win_S: np.ndarray, win_n: np.ndarray
         ) -> np.ndarray:
    """(R,) the surface (0 aileron, 1 rudder) a declaration by the calm test names: the
    window-sum GLR (``isolation.declare``) over the windows of the calm tests of the channels
    that fired (``alarm`` (R, p); ``win_S`` (R, p, S, 2, p), ``win_n`` (R, p, S, 2) from
    :func:`test`) with the calm residual's surface directions. The rough residual's windows
    are the wrong evidence for it: at a calm alarm they hold a fault of a tenth of a second,
    which the rough predictor's gust states have partly explained (the JSBSim Aerosonde,
    calm: a 0.05 rad/s aileron drift found at 120 ms was named the rudder in 2 of 4 runs)."""
    R, p = alarm.shape
    cn = np.where(alarm[:, :, None, None], win_n, 0).reshape(R, -1)
    best, _, _ = isolation.declare(par.iso, win_S.reshape(R, -1, p), cn)
    return best


def predict(A_o: np.ndarray, L_r: np.ndarray, dc: np.ndarray, innov: np.ndarray,
            gain: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """dc for the next sample: xhat_c' - xhat' = A_o dc + L_c,k innov_c - L_r innov (the inputs
    cancel; ``gain`` = L_c,k innov_c from :func:`test`), on the valid rows (the others keep
    theirs; they re-seed at their next sample)."""
    nxt = dc @ A_o.T + gain - innov @ L_r.T
    return np.where(valid[:, None], nxt, dc)
