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

with f the additive fault on surface j (rad), ``x+ = A_d x + B_d (u + e_j f) + E_d n1``. The
Kalman filter of each model is the steady-state discrete filter (DARE, scipy) in *current
estimate* form; the LQR is ``lti.dlqr`` (python-control's ``dlqr``) on the sampled plant with
Bryson weights (``[lqr]``), so every loop is designed at the rate it runs at. The thesis's
weights (Q = 1e10 I, R = 0.2 I) in a continuous LQR put closed-loop poles out to ~2.5e7 rad/s,
and that gain applied through a 100 Hz zero-order hold diverges (spectral radius ~2e5); the
same weights designed with ``dlqr`` at 100 Hz close a stable loop (spectral radius 0.9958).
``tests/test_lqg.py`` shows all three.

Stuck models regulate with the remaining surface only, commanding the stuck one to its
estimated position (so nothing jumps if it frees).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

import config

from .lti import dlqr
from .model import DiscreteModel

__all__ = ["BankModel", "design_bank", "lqr_gain", "closed_loop_matrix"]


@dataclass(frozen=True)
class BankModel:
    """One hypothesis: augmented model, its filter and its control law ``u = -G x_hat``."""
    name: str
    actuator: int            # -1 nominal, 0 aileron, 1 rudder
    kind: str                # nominal | bias | drift | pulse | stuck
    A: np.ndarray            # (na, na) augmented transition
    Bu: np.ndarray           # (na, 2) effect of the applied command
    C: np.ndarray            # (m, na)
    Qw: np.ndarray           # (na, na) process-noise covariance
    M: np.ndarray            # (na, m) measurement-update gain: x += M (y - C x)
    P: np.ndarray            # (na, na) steady-state prior covariance
    S: np.ndarray            # (m, m) innovation covariance
    G: np.ndarray            # (2, na) control law u = -G x_hat
    K: np.ndarray            # (2, n) LQR gain on the plant states

    @property
    def na(self) -> int:
        return self.A.shape[0]

    @property
    def fault_index(self) -> int | None:
        """Index in the augmented state of the fault (or stuck-position) estimate."""
        return None if self.kind == "nominal" else self.A.shape[0] - (2 if self.kind == "drift"
                                                                       else 1)


def lqr_gain(A_d: np.ndarray, B_d: np.ndarray, state_max, input_max) -> np.ndarray:
    """Discrete LQR gain (``lti.dlqr``, python-control's ``dlqr``) with Bryson weights
    1 / max^2."""
    Q = np.diag(1.0 / np.asarray(state_max, float) ** 2)
    R = np.diag(1.0 / np.asarray(input_max, float) ** 2)
    return dlqr(A_d, B_d, Q, R)


def _kalman(A, C, Qw, R):
    """Steady-state prior covariance P, innovation cov S and update gain M = P C' S^-1."""
    P = scipy.linalg.solve_discrete_are(A.T, C.T, Qw, R)
    P = 0.5 * (P + P.T)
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
    kal = cfg.kalman
    out = []
    for name in cfg.mmst.models:
        if name == "nominal":
            act, kind, extra = -1, "nominal", 0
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
        if kind in ("bias", "pulse", "drift"):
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
        P, S, M = _kalman(A, Ca, Qw, R)
        out.append(BankModel(name=name, actuator=act, kind=kind, A=A, Bu=Bu, C=Ca, Qw=Qw,
                             M=M, P=P, S=S, G=G, K=K))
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
