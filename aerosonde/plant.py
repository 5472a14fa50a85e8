"""The Aerosonde lateral plant: exact zero-order-hold discretisation, pure and batchable.

Shared by the simulator and the offline evaluator (``aerosonde``; formerly ``sim_bridge.plant``).

Continuous model (from ``[model]``)::

    xdot = A x + B delta + E n1,     y = C x + D delta + v

Between physics sub-steps (h = T / physics_substeps, T the telemetry period) the surface
deflection ``delta`` and the disturbance ``n1`` are constant, so the exact solution is

    x(t + h) = Ad x(t) + Bd delta + Ed n1,   [Ad Bd Ed] = top rows of expm([[A B E], [0 0 0]] h)

The disturbance is band-limited white noise of two-sided intensity ``psd``: held constant over
each telemetry period and drawn N(0, psd / T) per component (docs/DESIGN.md). Sensor noise
v ~ N(0, diag(std^2)) is added per sample. The seed feeds a ``numpy.random.SeedSequence``
spawning two independent ``Generator`` streams, one for the disturbance and one for the sensor
noise, each drawn in blocks and consumed in order, so a run is bit-for-bit reproducible for a seed
(and the disturbance sequence does not depend on whether sensor noise is drawn).

Every function takes states with any leading batch shape ``(..., n)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

__all__ = ["zoh", "Plant", "wrap_pi", "wrap_pi_scalar"]

BLOCK = 1024  # random draws are made this many periods/samples at a time


def zoh(A: np.ndarray, B: np.ndarray, E: np.ndarray, h: float
        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact ZOH discretisation of (A, [B E]) at step h: (Ad, Bd, Ed)."""
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    E = np.asarray(E, float)
    n, m, q = A.shape[0], B.shape[1], E.shape[1]
    M = np.zeros((n + m + q, n + m + q))
    M[:n, :n] = A
    M[:n, n:n + m] = B
    M[:n, n + m:] = E
    Phi = expm(M * h)
    return Phi[:n, :n].copy(), Phi[:n, n:n + m].copy(), Phi[:n, n + m:].copy()


def wrap_pi(a):
    """Wrap an angle (array or float) to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def wrap_pi_scalar(a: float) -> float:
    """wrap_pi for one Python float (same formula, no numpy overhead)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass
class Plant:
    """Discretised plant plus its noise sources.

    ``rate_hz`` is the telemetry rate (disturbance hold period T = 1 / rate_hz) and ``substeps``
    the number of physics steps per period.
    """
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    E: np.ndarray
    rate_hz: float
    substeps: int
    psd: np.ndarray
    sensor_std: np.ndarray
    seed: int = 0

    def __post_init__(self) -> None:
        self.A, self.B, self.C, self.D, self.E = (np.asarray(m, float) for m in
                                                  (self.A, self.B, self.C, self.D, self.E))
        self.psd = np.asarray(self.psd, float)
        self.sensor_std = np.asarray(self.sensor_std, float)
        self.T = 1.0 / float(self.rate_hz)
        self.h = self.T / int(self.substeps)
        self.Ad, self.Bd, self.Ed = zoh(self.A, self.B, self.E, self.h)
        self._period_matrices()
        self.dist_std = np.sqrt(self.psd / self.T)
        ss_dist, ss_noise = np.random.SeedSequence(int(self.seed)).spawn(2)
        self.rng_dist = np.random.default_rng(ss_dist)
        self.rng_noise = np.random.default_rng(ss_noise)
        self._dist_on = bool(np.any(self.dist_std > 0))
        self._noise_on = bool(np.any(self.sensor_std > 0))
        self._dbuf = np.empty((0, self.E.shape[1]))
        self._di = 0
        self._vbuf = np.empty((0, self.C.shape[0]))
        self._vi = 0

    def _period_matrices(self) -> None:
        """One telemetry period of N exact sub-steps in closed form.

        With delta_i held over sub-step i and n1 held over the period,
        x(t_k+1) = Ad^N x + sum_i Ad^(N-1-i) Bd delta_i + (sum_j Ad^j) Ed n1. ``Mcat`` stacks the
        Ad^(N-1-i) Bd side by side (n x mN) so the sum is one product with the (N, m) deltas.
        """
        N = int(self.substeps)
        n, m = self.B.shape
        powers = [np.eye(n)]
        for _ in range(N):
            powers.append(self.Ad @ powers[-1])
        self.AdN = powers[N]
        self.Mcat = np.hstack([powers[N - 1 - i] @ self.Bd for i in range(N)])
        self.BdN = sum(powers[j] for j in range(N)) @ self.Bd
        self.EdN = sum(powers[j] for j in range(N)) @ self.Ed

    @classmethod
    def from_config(cls, cfg, rate_hz: float, seed: int, noise: bool = True) -> Plant:
        A, B, C, D, E = cfg.model.arrays()
        psd = cfg.disturbance.psd if noise else np.zeros(E.shape[1])
        std = np.array(cfg.sensor_noise.std, float) if noise else np.zeros(C.shape[0])
        return cls(A, B, C, D, E, rate_hz, cfg.sim.physics_substeps, psd, std, seed)

    @property
    def n(self) -> int:
        return self.A.shape[0]

    # ------------------------------------------------------------------------ randomness
    def draw_disturbance(self, batch: tuple[int, ...] = ()) -> np.ndarray:
        """n1 for one telemetry period, shape batch + (q,), variance psd / T."""
        q = self.E.shape[1]
        if not self._dist_on:
            return np.zeros(batch + (q,))
        if batch:
            return self.rng_dist.standard_normal(batch + (q,)) * self.dist_std
        if self._di >= len(self._dbuf):
            self._dbuf = self.rng_dist.standard_normal((BLOCK, q)) * self.dist_std
            self._di = 0
        self._di += 1
        return self._dbuf[self._di - 1]

    def draw_sensor_noise(self, batch: tuple[int, ...] = ()) -> np.ndarray:
        """v for one sample, shape batch + (p,), std ``sensor_std``."""
        p = self.C.shape[0]
        if not self._noise_on:
            return np.zeros(batch + (p,))
        if batch:
            return self.rng_noise.standard_normal(batch + (p,)) * self.sensor_std
        if self._vi >= len(self._vbuf):
            self._vbuf = self.rng_noise.standard_normal((BLOCK, p)) * self.sensor_std
            self._vi = 0
        self._vi += 1
        return self._vbuf[self._vi - 1]

    # ------------------------------------------------------------------------ dynamics
    def step(self, x: np.ndarray, delta: np.ndarray, d: np.ndarray) -> np.ndarray:
        """One physics sub-step of length h: x, delta, d with leading batch shape."""
        return x @ self.Ad.T + delta @ self.Bd.T + d @ self.Ed.T

    def advance_period(self, x: np.ndarray, deltas: np.ndarray, d: np.ndarray) -> np.ndarray:
        """One telemetry period: ``deltas`` shape batch + (N, m) (one row per sub-step), or
        batch + (m,) when constant over the period; d shape batch + (q,)."""
        deltas = np.asarray(deltas, float)
        if deltas.shape[-1:] == (self.B.shape[1],) and (deltas.ndim == x.ndim):
            forced = deltas @ self.BdN.T
        else:
            flat = deltas.reshape(deltas.shape[:-2] + (-1,))
            forced = flat @ self.Mcat.T
        return x @ self.AdN.T + forced + d @ self.EdN.T

    def output(self, x: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """Noise-free output C x + D delta."""
        return x @ self.C.T + delta @ self.D.T

    def measure(self, x: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """Measured output y = C x + D delta + v (draws sensor noise)."""
        y = self.output(x, delta)
        return y + self.draw_sensor_noise(y.shape[:-1])
