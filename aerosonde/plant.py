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

Every function takes states with any leading batch shape ``(..., n)``. ``A`` and ``B`` may also
carry one matrix per row, shapes (R, n, n) and (R, n, k) (a batch of R different flown plants,
``aerosonde.dispersion``): states are then (R, n) and every product is taken row by row.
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
    """Exact ZOH discretisation of (A, [B E]) at step h: (Ad, Bd, Ed).

    A (R, n, n) with B (R, n, k) (one plant per row; E shared) gives (R, ...) results."""
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    E = np.asarray(E, float)
    if A.ndim == 3:
        parts = [zoh(A[i], B[i], E, h) for i in range(A.shape[0])]
        Ad, Bd, Ed = (np.stack([p[j] for p in parts]) for j in range(3))
        return Ad, Bd, Ed
    n, m, q = A.shape[0], B.shape[1], E.shape[1]
    M = np.zeros((n + m + q, n + m + q))
    M[:n, :n] = A
    M[:n, n:n + m] = B
    M[:n, n + m:] = E
    Phi = expm(M * h)
    return Phi[:n, :n].copy(), Phi[:n, n:n + m].copy(), Phi[:n, n + m:].copy()


def _mv(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """M x for states x (..., k): M (n, k) shared, or (R, n, k) one per row of x (R, k)."""
    if M.ndim == 2:
        return x @ M.T
    return np.matmul(M, x[..., None])[..., 0]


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
        if self.A.ndim == 3 or self.B.ndim == 3:     # one plant per row: both per row
            R = self.A.shape[0] if self.A.ndim == 3 else self.B.shape[0]
            if self.A.ndim == 2:
                self.A = np.broadcast_to(self.A, (R,) + self.A.shape).copy()
            if self.B.ndim == 2:
                self.B = np.broadcast_to(self.B, (R,) + self.B.shape).copy()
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
        n = self.A.shape[-1]
        powers = [np.broadcast_to(np.eye(n), self.Ad.shape)]
        for _ in range(N):
            powers.append(self.Ad @ powers[-1])
        self.AdN = powers[N]
        self.Mcat = np.concatenate([powers[N - 1 - i] @ self.Bd for i in range(N)], axis=-1)
        self.BdN = sum(powers[j] for j in range(N)) @ self.Bd
        self.EdN = sum(powers[j] for j in range(N)) @ self.Ed

    @classmethod
    def from_config(cls, cfg, rate_hz: float, seed: int, noise: bool = True,
                    dispersion: float = 0.0) -> Plant:
        """The ``[model]`` plant; ``dispersion`` > 0: A and B dispersed for ``seed``
        (``aerosonde.dispersion.disperse_linear`` on ``dispersion_rng(seed)``)."""
        A, B, C, D, E = cfg.model.arrays()
        if dispersion > 0:
            from .dispersion import disperse_linear, dispersion_rng
            A, B = disperse_linear(A, B, dispersion, dispersion_rng(seed))
        psd = cfg.disturbance.psd if noise else np.zeros(E.shape[1])
        std = np.array(cfg.sensor_noise.std, float) if noise else np.zeros(C.shape[0])
        return cls(A, B, C, D, E, rate_hz, cfg.sim.physics_substeps, psd, std, seed)

    @property
    def n(self) -> int:
        return self.A.shape[-1]

    @property
    def per_row(self) -> bool:
        """True when every row flies its own (A, B) (shapes (R, n, n), (R, n, k))."""
        return self.A.ndim == 3

    def rows(self, idx) -> Plant:
        """A view of the plant restricted to rows ``idx`` (itself if shared)."""
        if not self.per_row:
            return self
        sub = object.__new__(Plant)
        sub.__dict__.update(self.__dict__)
        for k in ("A", "B", "Ad", "Bd", "Ed", "AdN", "Mcat", "BdN", "EdN"):
            v = getattr(self, k)
            if v.ndim == 3:
                setattr(sub, k, v[idx])
        return sub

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
        return _mv(self.Ad, x) + _mv(self.Bd, delta) + _mv(self.Ed, d)

    def advance_period(self, x: np.ndarray, deltas: np.ndarray, d: np.ndarray) -> np.ndarray:
        """One telemetry period: ``deltas`` shape batch + (N, m) (one row per sub-step), or
        batch + (m,) when constant over the period; d shape batch + (q,)."""
        deltas = np.asarray(deltas, float)
        if deltas.shape[-1:] == (self.B.shape[-1],) and (deltas.ndim == x.ndim):
            forced = _mv(self.BdN, deltas)
        else:
            flat = deltas.reshape(deltas.shape[:-2] + (-1,))
            forced = _mv(self.Mcat, flat)
        return _mv(self.AdN, x) + forced + _mv(self.EdN, d)

    def output(self, x: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """Noise-free output C x + D delta."""
        return x @ self.C.T + delta @ self.D.T

    def measure(self, x: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """Measured output y = C x + D delta + v (draws sensor noise)."""
        y = self.output(x, delta)
        return y + self.draw_sensor_noise(y.shape[:-1])
