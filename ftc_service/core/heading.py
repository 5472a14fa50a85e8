"""The heading kinematics the linear design model leaves out: a measurement transform in front
of the core (no change to the core or its kernel).

The design model's heading row is linear, psi_dot = a42 r (``model.A[4, 2]``: 1 on the thesis
model, 1 / cos(theta0) on a trimmed JSBSim airframe), while an aircraft flies the Euler
kinematics

    psi_dot = (q sin(phi) + r cos(phi)) / cos(theta)                                  (1)

(Stevens & Lewis, *Aircraft Control and Simulation*, eq. 1.3-22). In a 30 deg bank turn r is
only cos(30) = 0.87 of the turn rate, q carries the rest, and the detector reads the difference
as a fault on the heading channel. The difference is known from the measured attitude
(ATTITUDE carries theta and q):

    d = (q sin(phi) + r cos(phi)) / cos(theta) - a42 r                  (rad/s)        (2)

and the heading handed to the core is the measured psi minus its integral,

    psi_core = psi - c,   c_k = c_(k-1) + (d_k + d_(k-1)) dt_k / 2   (trapezoid)       (3)

so that psi_core evolves as the model says. A heading setpoint is shifted by the same c
(``ref_core = ref - c``): the core holds psi_core = ref_core, i.e. the true psi = ref. The sum c
restarts at 0 whenever the estimators do (resync / reset, a vehicle restart): they start from
the next sample, whatever its heading offset.

Bounded: cos(theta) is kept at or above :data:`MIN_COS_THETA` (|theta| <= 84 deg), d is clipped
to +-:data:`MAX_D_RAD_S`, and a non-finite input gives d = 0 for that sample (c held). The
integrated c grows by at most sin^2(phi) of the heading turned; the heading itself is unwrapped
(unbounded) the same way, both far within float precision for any flight.

Only for airframes that fly (1): the thesis airframe's linear plant flies psi_dot = r exactly
(theta = q = 0 but r cos(phi) != r), so there the transform is off (``enabled=False``).
"""
from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["MIN_COS_THETA", "MAX_D_RAD_S", "heading_rate_excess", "heading_offset_step",
           "HeadingKinematics"]

MIN_COS_THETA = 0.1       # cos(84.3 deg): (1) is singular at theta = +-90 deg
MAX_D_RAD_S = 5.0         # |d| bound (rad/s); a real excess is a fraction of the turn rate


def heading_rate_excess(q: npt.ArrayLike, r: npt.ArrayLike, phi: npt.ArrayLike,
                        theta: npt.ArrayLike, a42: float = 1.0) -> np.ndarray:
    """d of (2) (rad/s): the heading rate of (1) minus the design model's ``a42 * r``.
    ``q``, ``r`` (rad/s), ``phi``, ``theta`` (rad), broadcast together. Non-finite entries give
    0; cos(theta) is bounded below by :data:`MIN_COS_THETA`, |d| by :data:`MAX_D_RAD_S`."""
    qa, ra, pa, ta = (np.asarray(a, float) for a in (q, r, phi, theta))
    c = np.maximum(np.cos(ta), MIN_COS_THETA)
    with np.errstate(invalid="ignore", over="ignore"):
        d = (qa * np.sin(pa) + ra * np.cos(pa)) / c - a42 * ra
    d = np.where(np.isfinite(d), d, 0.0)
    return np.clip(d, -MAX_D_RAD_S, MAX_D_RAD_S)


def heading_offset_step(offset_rad: npt.ArrayLike, d_prev: npt.ArrayLike, q: npt.ArrayLike,
                        r: npt.ArrayLike, phi: npt.ArrayLike, theta: npt.ArrayLike, dt_s: float,
                        a42: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """One sample of (3): ``(c_k, d_k)`` from ``c_(k-1)`` (``offset_rad``), ``d_(k-1)``
    (``d_prev``; NaN at the first sample after a restart: c_k = c_(k-1) then) and the sample's
    q, r, phi, theta, ``dt_s`` (s) since the last sample. Pure; shapes broadcast."""
    d = heading_rate_excess(q, r, phi, theta, a42)
    prev = np.asarray(d_prev, float)
    inc = np.where(np.isfinite(prev), 0.5 * (d + np.where(np.isfinite(prev), prev, 0.0))
                   * float(dt_s), 0.0)
    return np.asarray(offset_rad, float) + inc, d


class HeadingKinematics:
    """The state of (3) for ``batch`` rows: :meth:`update` per sample, :meth:`reset` when the
    estimators restart. ``enabled=False``: c stays 0 (the thesis airframe)."""

    def __init__(self, batch: int, a42: float = 1.0, enabled: bool = True) -> None:
        self.a42 = float(a42)
        self.enabled = bool(enabled)
        self.offset_rad = np.zeros(batch)
        self._d_prev = np.full(batch, np.nan)

    def reset(self, rows: np.ndarray | None = None) -> None:
        """c = 0 and no previous d in ``rows`` (bool mask; default all)."""
        sel = np.ones(self.offset_rad.shape, bool) if rows is None else np.asarray(rows, bool)
        self.offset_rad[sel] = 0.0
        self._d_prev[sel] = np.nan

    def update(self, q: np.ndarray, r: np.ndarray, phi: np.ndarray, theta: np.ndarray,
               dt_s: float) -> np.ndarray:
        """Integrate one sample (rad/s, rad, s since the last); returns c (rad) per row."""
        if self.enabled:
            self.offset_rad, self._d_prev = heading_offset_step(
                self.offset_rad, self._d_prev, q, r, phi, theta, dt_s, self.a42)
        return self.offset_rad
