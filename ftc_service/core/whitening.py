"""Exact innovations (whitening) filter of each decoupled residual channel (pure, batch-shaped).

With rows h_i = (W C)_i left eigenvectors of F = A_d - L C (pole z_i) and the residual
r_i = h_i e + w_i v, the disturbance drops out and each channel is, under H0,

    s_{k+1} = z_i s_k + c_i v_k,        r_k = s_k + w_i v_k,        c_i = -h_i L

an ARMA(1,1) process driven by the sensor noise v ~ N(0, R): strongly coloured (lag-1 correlation
near z_i > 0.9 on the slow channels). A scalar Kalman filter with correlated process and
measurement noise turns it into its innovations eps_k = r_k - s_hat_k with variance
S_k = P_k + w_i R w_i', exactly white. With the observer started at xhat_0 = C^-1 y_0 (square,
invertible C) r_0 = 0 exactly and s_1 = (c_i - z_i w_i) v_0, which gives the exact start
P_1 = (c_i - z_i w_i) R (c_i - z_i w_i)'. For a non-square C the filter starts from the
stationary variance instead (asymptotically exact).

Without this filter an SPRT that assumes white residuals false-alarms thousands of times per hour
even at alpha = 1e-6; see ``tests/test_fdi.py``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["WhiteningParams", "make_params", "white", "init", "restart_from", "update"]


@dataclass(frozen=True)
class WhiteningParams:
    """Per channel (p,): pole ``z``, process-noise var ``q``, measurement var ``rm``, cross
    covariance ``g``; ``p_start`` prior variance of s at the first sample after (re)start;
    ``p_restart`` = (c - z w) R (c - z w)', its variance given the last residual alone
    (:func:`restart_from`; equal to ``p_start`` with the exact start)."""
    z: np.ndarray
    q: np.ndarray
    rm: np.ndarray
    g: np.ndarray
    p_start: np.ndarray
    p_stationary: np.ndarray
    p_restart: np.ndarray


def make_params(z: np.ndarray, H: np.ndarray, W: np.ndarray, L: np.ndarray, R: np.ndarray,
                exact_start: bool = True, Q_extra: np.ndarray | None = None) -> WhiteningParams:
    """Filter parameters from the observer design (z, H, W, L) and the sensor-noise cov R.

    ``Q_extra`` (n, n): covariance per sample of process noise outside span(E) the residual
    must expect (``robust.process_cov``): s_{k+1} = z s_k + c v_k + h w_k adds h Q h' to q
    (and to the start variance). None or zeros: the sensor-noise-only model above.
    """
    z = np.asarray(z, float)
    c = -(H @ L)                                  # (p, m)
    q = np.einsum("im,mn,in->i", c, R, c)
    qx = np.zeros_like(q) if Q_extra is None else np.einsum("in,nk,ik->i", H, Q_extra, H)
    q = q + qx
    rm = np.einsum("im,mn,in->i", W, R, W)
    g = np.einsum("im,mn,in->i", c, R, W)
    p_stat = q / (1.0 - z ** 2)
    d = c - z[:, None] * W
    p_restart = np.einsum("im,mn,in->i", d, R, d) + qx
    p_start = p_restart if exact_start else p_stat
    return WhiteningParams(z=z, q=q, rm=rm, g=g, p_start=p_start, p_stationary=p_stat,
                           p_restart=p_restart)


def white(p: int, std=None) -> WhiteningParams:
    """Parameters of p channels that are already white with unit variance (the Kalman
    residual, ``observer.kalman_design``): z = q = g = 0, rm = std^2 (``std`` (p,), default
    1: ``design.innovation_margin``), so ``update`` returns eta = r / std, S = std^2 and
    :func:`restart_from` forgets nothing it needs."""
    z = np.zeros(p)
    rm = np.ones(p) if std is None else np.asarray(std, float).reshape(p) ** 2
    return WhiteningParams(z=z, q=z.copy(), rm=rm, g=z.copy(), p_start=z.copy(),
                           p_stationary=z.copy(), p_restart=z.copy())


def init(params: WhiteningParams, batch: int) -> tuple[np.ndarray, np.ndarray]:
    """State (s_hat, P), each (batch, p), for the sample after a (re)start."""
    p = params.z.shape[0]
    return np.zeros((batch, p)), np.broadcast_to(params.p_start, (batch, p)).copy()


def restart_from(params: WhiteningParams, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """State (s_hat, P), each (batch, p), for the sample after ``r`` (batch, p), forgetting all
    before it: the filter conditioned on r_k alone (a diffuse prior on s_k).

    With s_k = r_k - w_i v_k, the next state s_{k+1} = z_i r_k + (c_i - z_i w_i) v_k has mean
    z_i r_k and variance ``p_restart`` (the exact-start variance above, for any C). The next
    innovation is then the residual increment r_{k+1} - z_i r_k: it sees only what entered
    after sample k.
    """
    r = np.asarray(r, float)
    return params.z * r, np.broadcast_to(params.p_restart, r.shape).copy()


def update(params: WhiteningParams, s_hat: np.ndarray, P: np.ndarray, r: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One step on residual ``r`` (batch, p).

    Returns ``(eta, s_hat_next, P_next, S)``: the normalised innovation eta = eps / sqrt(S)
    (N(0, 1), white, under H0), the predicted state and variance for the next sample, and S.
    """
    z, q, rm, g = params.z, params.q, params.rm, params.g
    S = P + rm
    eps = r - s_hat
    K = (z * P + g) / S
    s_next = z * s_hat + K * eps
    P_next = z * z * P + q - K * K * S
    return eps / np.sqrt(S), s_next, P_next, S
