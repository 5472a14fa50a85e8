"""Bank of discrete LQG regulators, one per fault hypothesis (thesis section 8.4, redone in
discrete time at the loop rate).

Each model augments the sampled plant with the dynamics of its fault so the fault is estimated
and compensated:

| model           | extra states | fault dynamics (per sample T)             | control            |
|-----------------|--------------|-------------------------------------------|--------------------|
| ``nominal``     | none         |                                           | u = -K x           |
| ``<act>_bias``  | f            | f+ = f + w,  var bias_psd T               | u = -K x - e_j f   |
| ``<act>_drift`` | f, fdot      | f+ = f + T fdot, fdot+ = fdot + w         | u = -K x - e_j f   |
| ``<act>_pulse`` | f            | f+ = f + w,  var pulse_psd T (fast)       | u = -K x - e_j f   |
| ``<act>_stuck`` | delta_s      | surface j frozen at delta_s (random walk) | other surface only |
| ``aileron_rudder_bias`` | f_a, f_r | both surfaces biased (random walks)    | u = -K x - f       |
| ``<sensor>_sensor`` | none | reading i distrusted (variance x ``sensor_distrust``) | u = -K x |

with f the additive fault on surface j (rad), ``x+ = A_d x + B_d (u + e_j f) + E_d n1``. The
Kalman filter of each model is the steady-state discrete filter (DARE, ``lti.dare_filter``) in
*current estimate* form; the LQR is ``lti.dlqr`` (python-control's ``dlqr``) on the sampled plant
with Bryson weights (``[lqr]``), so every loop is designed at the rate it runs at. The thesis's
weights (Q = 1e10 I, R = 0.2 I) in a continuous LQR put closed-loop poles out to ~2.5e7 rad/s,
and that gain applied through a 100 Hz zero-order hold diverges (spectral radius ~2e5); the
same weights designed with ``dlqr`` at 100 Hz close a stable loop (spectral radius 0.9958).
``tests/test_lqg.py`` shows all three.

Stuck models regulate with the remaining surface only, commanding the stuck one to its
estimated position (so nothing jumps if it frees).

Tracking
--------
A heading or roll setpoint (``Core.set_setpoint``) is followed by every bank model's law with
integral action (regulation to zero is the setpoint absent: the law above, unchanged). With
``c_t`` the tracked state (``x[3] = phi`` or ``x[4] = psi``), ``x_t^ref`` its reference (rad),
the error ``e[k] = c_t x[k] - x_t^ref`` and its integral ``z[k+1] = z[k] + T e[k]`` (rad s),
the augmented sampled plant

    [x; z][k+1] = [[A_d, 0], [T c_t, 1]] [x; z][k] + [B_d; 0] u[k]

is designed with ``dlqr`` (``lti``) at the loop rate with the Bryson weights of ``[tracking]``
(``state_max`` on x; ``1 / (max_t * integral_time_s)^2`` on z; ``[lqr] input_max`` on u), which
gives ``u = -K_t x - k_z z``. A heading mode uses all of x; a roll mode leaves the heading free
(a steady bank is a steady turn: psi ramps), so its design drops psi (``K_t[:, 4] = 0``). About
the reference equilibrium ``(N_x, N_u) x_t^ref`` of the continuous plant (``A x + B u = 0`` with
``c_t x = x_t^ref``, p = 0; heading: N_x = e_psi, N_u = 0; roll: v, r and u of the steady turn
with the least Bryson-weighted norm) each model's tracking law is

    u = N_u x_t^ref - K_t (x_hat - N_x x_t^ref) - k_z z + (its fault term, as above)
      = -G_t x_hat + F_t x_t^ref - k_z z,          F_t = K_t N_x + N_u,

with ``G_t`` the regulator's G with K replaced by K_t. Stuck models track with the remaining
surface (their own single-input design), the stuck one still commanded to where it is. The
integral removes the steady error a fault estimate, a trim or a model error leaves. The engine
(``Core._bank``) runs the integrator on the active model's estimate, flies heading errors
larger than ``heading_error_limit_rad`` as that limit and stops integrating while the error is
limited or a surface saturates (conditional integration: no wind-up). A controller switch is
bumpless through the same blended offset as in regulation. The shell (service and
evaluator) hands a new setpoint to the core through a prefilter that moves the reference from
the measured heading / roll toward it at ``[tracking] heading_slew_rad_s`` / ``roll_slew_rad_s``
(``core.heading.SetpointSlew``): no step in the commands. ``tracking_closed_loop_matrix``
gives each law's sampled loop for the stability test (``tests/test_lqg.py``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import config

from .lti import dare_filter, dlqr
from .model import DiscreteModel

__all__ = ["BankModel", "design_bank", "lqr_gain", "closed_loop_matrix", "tracking_gain",
           "tracking_closed_loop_matrix", "tracking_spectral_radius", "TRACK_MODES",
           "TRACK_STATE", "I_PHI", "I_PSI", "HEADING_NEUTRAL"]

I_PHI, I_PSI = 3, 4                       # roll and heading in the state [v, p, r, phi, psi]
TRACK_MODES = ("heading", "roll")         # tracking law index 0, 1 (``Core`` mode 1, 2)
TRACK_STATE = (I_PSI, I_PHI)              # the state each mode tracks
HEADING_NEUTRAL = 1e-6                    # |lambda - 1| of the roll law's free heading, per sample


@dataclass(frozen=True)
class BankModel:
    """One hypothesis: augmented model, its filter and its control law ``u = -G x_hat``."""
    name: str
    actuator: int            # -1 nominal or a sensor model, 0 aileron, 1 rudder, 2 both
    kind: str                # nominal | bias | drift | pulse | stuck | pair | sensor
    A: np.ndarray            # (na, na) augmented transition
    Bu: np.ndarray           # (na, 2) effect of the applied command
    C: np.ndarray            # (m, na)
    Qw: np.ndarray           # (na, na) process-noise covariance
    M: np.ndarray            # (na, m) measurement-update gain: x += M (y - C x)
    P: np.ndarray            # (na, na) steady-state prior covariance
    S: np.ndarray            # (m, m) innovation covariance
    G: np.ndarray            # (2, na) control law u = -G x_hat
    K: np.ndarray            # (2, n) LQR gain on the plant states
    # tracking laws, index 0 heading, 1 roll (module docstring "Tracking")
    Kt: np.ndarray           # (2, 2, n) K_t on the plant states
    kz: np.ndarray           # (2, 2) integral gain k_z, rad per (rad s)
    Ft: np.ndarray           # (2, 2) reference feedforward F_t, rad per rad
    sensor: int = -1         # the distrusted output of a sensor model, else -1

    def G_track(self, mode: int) -> np.ndarray:
        """(2, na) ``G_t`` of tracking law ``mode`` (0 heading, 1 roll)."""
        G = self.G.copy()
        G[:, :self.K.shape[1]] = self.Kt[mode]
        return G

    @property
    def na(self) -> int:
        return self.A.shape[0]

    @property
    def fault_index(self) -> int | None:
        """Index in the augmented state of the fault (or stuck-position) estimate; None for the
        models without one (nominal, sensor) and the pair (two: its last two states)."""
        if self.kind in ("nominal", "sensor", "pair"):
            return None
        return self.A.shape[0] - (2 if self.kind == "drift" else 1)


def lqr_gain(A_d: np.ndarray, B_d: np.ndarray, state_max, input_max) -> np.ndarray:
    """Discrete LQR gain (``lti.dlqr``, python-control's ``dlqr``) with Bryson weights
    1 / max^2."""
    Q = np.diag(1.0 / np.asarray(state_max, float) ** 2)
    R = np.diag(1.0 / np.asarray(input_max, float) ** 2)
    return dlqr(A_d, B_d, Q, R)


def tracking_gain(A_d: np.ndarray, B_d: np.ndarray, T: float, mode: int, state_max,
                  input_max, integral_time_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(K_t (k, n), k_z (k,)) of tracking law ``mode`` (0 heading, 1 roll) for the k inputs of
    ``B_d`` (module docstring "Tracking"): ``dlqr`` on the plant augmented with the integral of
    the tracked state's error, Bryson weights; the roll law's design leaves psi out (K_t column 0).
    """
    n = A_d.shape[0]
    t = TRACK_STATE[mode]
    keep = list(range(n)) if mode == 0 else [i for i in range(n) if i != I_PSI]
    nk = len(keep)
    sm = np.asarray(state_max, float)
    Aa = np.zeros((nk + 1, nk + 1))
    Aa[:nk, :nk] = A_d[np.ix_(keep, keep)]
    Aa[nk, keep.index(t)] = T
    Aa[nk, nk] = 1.0
    Ba = np.vstack([B_d[keep], np.zeros((1, B_d.shape[1]))])
    Q = np.diag(np.r_[1.0 / sm[keep] ** 2, 1.0 / (sm[t] * integral_time_s) ** 2])
    R = np.diag(1.0 / np.asarray(input_max, float) ** 2)
    Ka = np.asarray(dlqr(Aa, Ba, Q, R))
    K = np.zeros((B_d.shape[1], n))
    K[:, keep] = Ka[:, :nk]
    return K, Ka[:, nk].copy()


def _reference_equilibrium(A: np.ndarray, B: np.ndarray, mode: int, inputs: list[int],
                           state_max, input_max) -> tuple[np.ndarray, np.ndarray]:
    """(N_x (n,), N_u (2,)) the continuous equilibrium per unit reference of the tracked state
    (module docstring "Tracking"), flown with ``inputs`` only."""
    n = A.shape[0]
    Nx = np.zeros(n)
    Nu = np.zeros(B.shape[1])
    if mode == 0:                       # a steady heading: everything else at rest
        Nx[I_PSI] = 1.0
        return Nx, Nu
    Nx[I_PHI] = 1.0                     # a steady bank: p = 0, v and r of the steady turn
    free = [i for i in range(n) if i not in (1, I_PHI, I_PSI)]
    rows = [i for i in range(n) if i not in (I_PHI, I_PSI)]
    scale = np.r_[np.asarray(state_max, float)[free], np.asarray(input_max, float)[inputs]]
    Mx = np.hstack([A[np.ix_(rows, free)], B[np.ix_(rows, inputs)]]) * scale
    w = np.linalg.lstsq(Mx, -A[rows, I_PHI], rcond=None)[0] * scale
    Nx[free] = w[:len(free)]
    Nu[inputs] = w[len(free):]
    return Nx, Nu


def _kalman(A, C, Qw, R):
    """Steady-state prior covariance P (``lti.dare_filter``: the same under every BLAS
    kernel), innovation cov S and update gain M = P C' S^-1."""
    P = dare_filter(A, C, Qw, R)
    S = C @ P @ C.T + R
    M = np.linalg.solve(S, C @ P).T
    return P, S, M


def design_bank(model: DiscreteModel, cfg: config.Config) -> list[BankModel]:
    """Design every model named in ``cfg.mmst.models`` at the model's sample period."""
    n, m, T = model.n, model.m, model.T_s
    A_d, B_d, C = model.A_d, model.B_d, model.C
    R = model.R
    Qx = model.Q_d + 1e-12 * np.eye(n)
    lq = cfg.lqr
    K_full = lqr_gain(A_d, B_d, lq.state_max, lq.input_max)
    tc = cfg.tracking
    tracking: dict[tuple[int, ...], tuple] = {}

    def track(inputs: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Kt, kz, Ft) of both modes flown with ``inputs`` (cached per surface set)."""
        if inputs not in tracking:
            Kt = np.zeros((2, 2, n))
            kz = np.zeros((2, 2))
            Ft = np.zeros((2, 2))
            im = [lq.input_max[j] for j in inputs]
            for mode in range(len(TRACK_MODES)):
                K_m, kz_m = tracking_gain(A_d, B_d[:, list(inputs)], T, mode, tc.state_max, im,
                                          tc.integral_time_s)
                Kt[mode][list(inputs)] = K_m
                kz[mode][list(inputs)] = kz_m
                Nx, Nu = _reference_equilibrium(model.A, model.B, mode, list(inputs),
                                                tc.state_max, lq.input_max)
                Ft[mode] = Kt[mode] @ Nx + Nu
            tracking[inputs] = (Kt, kz, Ft)
        return tracking[inputs]
    kal = cfg.kalman
    out = []
    for name in cfg.mmst.models:
        sens = -1
        if name == "nominal":
            act, kind, extra = -1, "nominal", 0
        elif name == "aileron_rudder_bias":
            act, kind, extra = 2, "pair", 2
        elif name.endswith("_sensor"):
            act, kind, extra = -1, "sensor", 0
            sens = config.OUTPUT_NAMES.index(name[:-len("_sensor")])
        else:
            act_name, kind = name.split("_")
            act = config.ACTUATORS.index(act_name)
            extra = 2 if kind == "drift" else 1
        na = n + extra
        A = np.zeros((na, na))
        A[:n, :n] = A_d
        Bu = np.zeros((na, 2))
        Bu[:n] = B_d
        Qw = np.zeros((na, na))
        Qw[:n, :n] = Qx
        Ca = np.zeros((m, na))
        Ca[:, :n] = C
        G = np.zeros((2, na))
        K = K_full
        Rm = R
        if kind == "pair":
            A[:n, n:] = B_d
            A[n:, n:] = np.eye(2)
            Qw[n:, n:] = kal.bias_psd * T * np.eye(2)
            G[:, :n] = K
            G[:, n:] = np.eye(2)                 # cancel both estimated additive faults
        elif kind == "sensor":
            Rm = R.copy()
            Rm[sens, sens] *= kal.sensor_distrust
            G[:, :n] = K
        elif kind in ("bias", "pulse", "drift"):
            A[:n, n] = B_d[:, act]
            A[n, n] = 1.0
            if kind == "drift":
                A[n, n + 1] = T
                A[n + 1, n + 1] = 1.0
                Qw[n + 1, n + 1] = kal.drift_psd * T
                Qw[n, n] = 1e-9 * T
            else:
                Qw[n, n] = (kal.bias_psd if kind == "bias" else kal.pulse_psd) * T
            G[:, :n] = K
            G[act, n] = 1.0                      # cancel the estimated additive fault
        elif kind == "stuck":
            other = 1 - act
            A[:n, n] = B_d[:, act]
            A[n, n] = 1.0
            Bu[:n, act] = 0.0                    # the stuck surface ignores its command
            Qw[n, n] = kal.bias_psd * T
            Ko = lqr_gain(A_d, B_d[:, [other]], lq.state_max, [lq.input_max[other]])
            K = np.zeros((2, n))
            K[other] = Ko[0]
            G[:, :n] = K
            G[act, n] = -1.0                     # command the stuck surface to where it is
        else:
            G[:, :n] = K
        P, S, M = _kalman(A, Ca, Qw, Rm)
        Kt, kz, Ft = track((1 - act,) if kind == "stuck" else (0, 1))
        out.append(BankModel(name=name, actuator=act, kind=kind, A=A, Bu=Bu, C=Ca, Qw=Qw,
                             M=M, P=P, S=S, G=G, K=K, Kt=Kt, kz=kz, Ft=Ft, sensor=sens))
    return out


def closed_loop_matrix(model: DiscreteModel, bm: BankModel, true_B: np.ndarray | None = None
                       ) -> np.ndarray:
    """Linear closed loop [plant; estimator] of one bank controller on the sampled plant.

    State [x; x_hat_prior]; the plant input is ``true_B`` (default B_d; pass a B with a column
    zeroed for a stuck or floating surface). Spectral radius < 1 means the sampled loop is stable
    (without saturation).
    """
    n, na = model.n, bm.na
    Bt = model.B_d if true_B is None else true_B
    # x_hat_post = (I - M C) x_prior + M C_plant x ; u = -G x_hat_post
    Cp = np.zeros((model.m, n))
    Cp[:] = model.C
    I_MC = np.eye(na) - bm.M @ bm.C
    Ux = -bm.G @ bm.M @ Cp              # u dependence on x
    Uh = -bm.G @ I_MC                   # u dependence on x_prior
    top = np.hstack([model.A_d + Bt @ Ux, Bt @ Uh])
    bot = np.hstack([bm.A @ bm.M @ Cp + bm.Bu @ Ux, bm.A @ I_MC + bm.Bu @ Uh])
    return np.vstack([top, bot])


def tracking_closed_loop_matrix(model: DiscreteModel, bm: BankModel, mode: int,
                                true_B: np.ndarray | None = None) -> np.ndarray:
    """Linear closed loop [plant; estimator; integral] of tracking law ``mode`` (0 heading,
    1 roll) of one bank controller on the sampled plant (reference 0, no limits): as
    :func:`closed_loop_matrix` with ``u = -G_t x_hat_post - k_z z`` and
    ``z+ = z + T c_t x_hat_post``. The roll law leaves the heading free: its loop has one
    eigenvalue at exactly 1, the heading integrator (eigenvector: plant and estimate of psi 1,
    all else 0); every other eigenvalue inside the unit circle means the loop is stable.
    """
    na = bm.na
    Bt = model.B_d if true_B is None else true_B
    Cp = np.asarray(model.C)
    I_MC = np.eye(na) - bm.M @ bm.C
    Gt = bm.G_track(mode)
    t = TRACK_STATE[mode]
    Ux = -Gt @ bm.M @ Cp                # u dependence on x
    Uh = -Gt @ I_MC                     # ... on x_prior
    Uz = -bm.kz[mode][:, None]          # ... on z
    Zx = model.T_s * (bm.M @ Cp)[t][None, :]     # z+ - z: T x_hat_post[t]
    Zh = model.T_s * I_MC[t][None, :]
    top = np.hstack([model.A_d + Bt @ Ux, Bt @ Uh, Bt @ Uz])
    mid = np.hstack([bm.A @ bm.M @ Cp + bm.Bu @ Ux, bm.A @ I_MC + bm.Bu @ Uh, bm.Bu @ Uz])
    bot = np.hstack([Zx, Zh, np.ones((1, 1))])
    return np.vstack([top, mid, bot])


def tracking_spectral_radius(model: DiscreteModel, bm: BankModel, mode: int,
                             true_B: np.ndarray | None = None) -> float:
    """Spectral radius of :func:`tracking_closed_loop_matrix` without the roll law's free
    heading: for ``mode`` 1 the eigenvalue nearest 1, the heading integrator, is left out when
    it is within ``HEADING_NEUTRAL`` of 1 (exactly 1 when psi feeds nothing back, as in the
    thesis model; a JSBSim trim linearisation carries ~1e-5 of numerical psi coupling); < 1
    means a stable sampled loop."""
    M = tracking_closed_loop_matrix(model, bm, mode, true_B)
    lam = np.linalg.eigvals(M)
    if mode == 1:
        i = int(np.argmin(np.abs(lam - 1.0)))
        if abs(lam[i] - 1.0) > HEADING_NEUTRAL:
            return float("inf")                  # the heading is not free: not this law
        lam = np.delete(lam, i)
    return float(np.max(np.abs(lam)))
