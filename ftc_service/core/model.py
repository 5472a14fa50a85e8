"""Discrete-time plant model at the loop rate (pure).

The continuous model (thesis eqs. 3.13-3.14) is

    xdot = A x + B (u + f_a) + E n1,      y = C x + v

with u the surface commands (rad), f_a the additive actuator fault (rad), n1 the disturbance and v
the sensor noise. With u, f_a and n1 held over each sample period T (zero-order hold), the exact
sampled model is

    x[k+1] = A_d x[k] + B_d (u[k] + f[k]) + E_d n1[k],     y[k] = C x[k] + v[k]

with [A_d | B_d | E_d] taken from one matrix exponential (``lti.c2d_zoh``: python-control's
``c2d`` 'zoh').

The disturbance is band-limited white noise: n1[k] ~ N(0, diag(psd) / T), so its continuous
intensity is ``psd`` at every rate, and the sampled disturbance lies exactly in span(E_d).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

import config

from .lti import c2d_zoh

__all__ = ["DiscreteModel", "discretise"]


@dataclass(frozen=True)
class DiscreteModel:
    """Exact ZOH model at sample period ``T_s`` (s). Arrays are read-only."""
    T_s: float
    A: np.ndarray          # (n, n) continuous
    B: np.ndarray          # (n, 2) continuous, columns [aileron, rudder]
    C: np.ndarray          # (m, n)
    E: np.ndarray          # (n, d) continuous disturbance input
    A_d: np.ndarray        # (n, n)
    B_d: np.ndarray        # (n, 2)
    E_d: np.ndarray        # (n, d)
    limit_rad: np.ndarray  # (2,) surface deflection limits
    noise_std: np.ndarray  # (m,) sensor noise std the detector assumes (with floor)
    dist_cov: np.ndarray   # (d, d) covariance of the held disturbance n1[k], diag(psd) / T

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def m(self) -> int:
        return self.C.shape[0]

    @property
    def R(self) -> np.ndarray:
        """Sensor-noise covariance (m, m)."""
        return np.diag(self.noise_std ** 2)

    @property
    def Q_d(self) -> np.ndarray:
        """Covariance of the sampled disturbance E_d n1[k] (n, n)."""
        return self.E_d @ self.dist_cov @ self.E_d.T


def _frozen(a: ArrayLike) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def discretise(cfg: config.Config, rate_hz: float) -> DiscreteModel:
    """Exact ZOH discretisation of ``[B E]`` at ``rate_hz`` (Hz) (``lti.c2d_zoh``)."""
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"loop rate must be a positive number of Hz, got {rate_hz!r}")
    A, B, C, D, E = cfg.model.arrays()
    T = 1.0 / rate_hz
    A_d, Bd_all = c2d_zoh(A, np.hstack([B, E]), T)
    return DiscreteModel(
        T_s=T, A=_frozen(A), B=_frozen(B), C=_frozen(C), E=_frozen(E),
        A_d=_frozen(A_d), B_d=_frozen(Bd_all[:, :2]), E_d=_frozen(Bd_all[:, 2:]),
        limit_rad=_frozen(cfg.actuators.limit_rad),
        noise_std=_frozen(cfg.sensor_noise.design_std()),
        dist_cov=_frozen(np.diag(cfg.disturbance.psd / T)),
    )
