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

Turn kinematics as a modelled input (:class:`TurnKinematics`, issue 14)
------------------------------------------------------------------------
Two more rows of the trim linearisation are kinematics a bank breaks. The side-velocity row
carries gravity as ``A[0, 3] phi`` (= g cos(theta0) phi) where the aircraft flies
g cos(theta) sin(phi), and the roll row carries ``A[3, 2] r`` (= tan(theta0) r) where it flies
tan(theta) (q sin(phi) + r cos(phi)) (Stevens & Lewis eqs. 2.4-4 and 1.3-22). Their
differences, known from the measured attitude and rates,

    w_v   = g cos(theta) sin(phi) - A[0, 3] phi                         (m/s^2)       (4)
    w_phi = tan(theta) (q sin(phi) + r cos(phi)) - A[3, 2] r             (rad/s)       (5)

are a known input on the state derivatives, ``x' = A x + B u + w``. Over a sample period,
held like the command (zero-order hold), it moves the state by

    dx = G w,   G = int_0^T expm(A s) ds                                                (6)

(exact for the held w, one matrix exponential), which :class:`TurnKinematics` adds to the
predictions of the FDI observer and of every bank model after each step
(``Core.shift_prediction``). Measured on the JSBSim Aerosonde (calm air, the one-step
prediction error of the linear model on the true states at 25-35 deg of bank in the turn
profile, ``python tests/test_turns_jsbsim.py --mismatch``): the v row is off by
-0.28 m/s^2 x sign(phi) and (4) explains it with a fitted coefficient of 0.97, the phi row by
1.4e-3 rad/s and (5) with 0.99; without them the roll channel's innovation is biased by
~0.03-0.05 sigma in the direction of the bank, and the 0.5 sigma SPRT accumulates that into
false alarms in turns in turbulence. The heading row's own term is (2), taken out of the
measurement above. Non-finite inputs give w = 0; |w| is bounded like d.

The p and r rows carry the inertial coupling of the moment equations, which the trim
linearisation (p = q = r = 0) cannot see: with the body inertias (Jx, Jy, Jz, Jxz) of the
airframe (``[model] inertia_kg_m2``, from a JSBSim airframe's mass balance:
``aerosonde.linearise.body_inertia``) and Gamma = Jx Jz - Jxz^2 (Beard & McLain 2012 eq. 3.13),

    w_p = G1 p q - G2 q r,   w_r = G7 p q - G1 q r                       (rad/s^2)      (7)
    G1 = Jxz (Jx - Jy + Jz) / Gamma,  G2 = (Jz (Jz - Jy) + Jxz^2) / Gamma,
    G7 = ((Jx - Jy) Jx + Jxz^2) / Gamma

from the measured p, q, r (:func:`inertial_coupling`; the Aerosonde: G1 0.122, G2 0.775,
G7 -0.168; in a 30 deg bank turn at 23 m/s, q r ~ 0.026 rad^2/s^2: w_p ~ -0.020 rad/s^2).
Measured as (4)-(5) above (``--mismatch``): the r row's error at 25-35 deg of bank,
-0.0039 rad/s^2, is explained with a fitted coefficient of 1.02 (-0.0004 left), the p row's,
-0.0139, with 0.68 (+0.0087 left: the turn's higher lift coefficient raises the roll due to
yaw rate, aerodynamics the trim model does not have). Without inertias (the thesis airframe)
(7) is 0.
"""
from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["MIN_COS_THETA", "MAX_D_RAD_S", "G0_M_S2", "heading_rate_excess",
           "heading_offset_step", "HeadingKinematics", "turn_rate_excess", "TurnKinematics",
           "SetpointSlew", "inertial_coupling"]

MIN_COS_THETA = 0.1       # cos(84.3 deg): (1) is singular at theta = +-90 deg
MAX_D_RAD_S = 5.0         # |d| bound (rad/s); a real excess is a fraction of the turn rate
G0_M_S2 = 9.80665         # standard gravity, m/s^2 (as aerosonde.linearise)
MAX_W_V_M_S2 = 20.0       # |w_v| bound of (4), m/s^2 (2 g: beyond it the reading is wrong)
MAX_W_RATE_RAD_S2 = 20.0  # |w_p|, |w_r| bound of (7), rad/s^2 (beyond any rate a reading holds)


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


def turn_rate_excess(q: npt.ArrayLike, r: npt.ArrayLike, phi: npt.ArrayLike,
                     theta: npt.ArrayLike, A: np.ndarray) -> np.ndarray:
    """w (B, n) of (4)-(5): the state-derivative terms of a banked turn the trim linearisation
    ``A`` (n, n; state [v, p, r, phi, psi]) leaves out, from the measured q, r (rad/s), phi,
    theta (rad), broadcast over rows. Only the v and phi entries are nonzero (the heading's is
    (2), taken out of the measurement). Non-finite rows give 0; cos(theta) is bounded below by
    :data:`MIN_COS_THETA`, |w_v| by :data:`MAX_W_V_M_S2`, |w_phi| by :data:`MAX_D_RAD_S`."""
    A = np.asarray(A, float)
    qa, ra, pa, ta = np.broadcast_arrays(*(np.atleast_1d(np.asarray(a, float))
                                           for a in (q, r, phi, theta)))
    ct = np.maximum(np.cos(ta), MIN_COS_THETA)
    w = np.zeros(pa.shape + (A.shape[0],))
    with np.errstate(invalid="ignore", over="ignore"):
        wv = G0_M_S2 * np.cos(ta) * np.sin(pa) - A[0, 3] * pa
        wphi = np.sin(ta) / ct * (qa * np.sin(pa) + ra * np.cos(pa)) - A[3, 2] * ra
    w[..., 0] = np.clip(np.where(np.isfinite(wv), wv, 0.0), -MAX_W_V_M_S2, MAX_W_V_M_S2)
    w[..., 3] = np.clip(np.where(np.isfinite(wphi), wphi, 0.0), -MAX_D_RAD_S, MAX_D_RAD_S)
    ok = np.isfinite(qa) & np.isfinite(ra) & np.isfinite(pa) & np.isfinite(ta)
    w[~ok] = 0.0                   # a row with a non-finite reading: no known input
    return w


def inertial_coupling(p: npt.ArrayLike, q: npt.ArrayLike, r: npt.ArrayLike,
                      inertia_kg_m2) -> np.ndarray:
    """(w_p, w_r) (B, 2) rad/s^2 of (7): the inertial coupling of the roll and yaw moment
    equations from the measured p, q, r (rad/s, broadcast over rows) and the body inertias
    ``(Jx, Jy, Jz, Jxz)`` kg m^2 (Beard & McLain's signs). Non-finite rows give 0; each term is
    bounded by :data:`MAX_W_RATE_RAD_S2`."""
    Jx, Jy, Jz, Jxz = (float(v) for v in inertia_kg_m2)
    gam = Jx * Jz - Jxz ** 2
    g1 = Jxz * (Jx - Jy + Jz) / gam
    g2 = (Jz * (Jz - Jy) + Jxz ** 2) / gam
    g7 = ((Jx - Jy) * Jx + Jxz ** 2) / gam
    pa, qa, ra = np.broadcast_arrays(*(np.atleast_1d(np.asarray(a, float)) for a in (p, q, r)))
    with np.errstate(invalid="ignore", over="ignore"):
        w = np.stack([g1 * pa * qa - g2 * qa * ra, g7 * pa * qa - g1 * qa * ra], axis=-1)
    w = np.where(np.isfinite(w), w, 0.0)
    return np.clip(w, -MAX_W_RATE_RAD_S2, MAX_W_RATE_RAD_S2)


class TurnKinematics:
    """The known input (4)-(5) and (7) over one sample period, (6): :meth:`increment` gives dx
    (B, n) for ``Core.shift_prediction``. ``A`` (n, n) the design's continuous model, ``T_s``
    the period (s), ``inertia_kg_m2`` the airframe's (Jx, Jy, Jz, Jxz) (``[model]
    inertia_kg_m2``; empty: (7) left out); ``enabled=False`` (the thesis airframe, whose
    linear plant flies the model): dx = 0."""

    def __init__(self, A: np.ndarray, T_s: float, enabled: bool = True,
                 inertia_kg_m2=()) -> None:
        import scipy.linalg
        self.A = np.asarray(A, float)
        n = self.A.shape[0]
        M = np.zeros((2 * n, 2 * n))
        M[:n, :n] = self.A * float(T_s)
        M[:n, n:] = np.eye(n) * float(T_s)
        self.G = scipy.linalg.expm(M)[:n, n:]          # int_0^T expm(A s) ds
        self.enabled = bool(enabled)
        J = tuple(float(v) for v in inertia_kg_m2)
        self.inertia_kg_m2 = J if len(J) == 4 else ()

    def increment(self, q, r, phi, theta, p=None) -> np.ndarray:
        """dx = G w (B, n) of the sample's measured q, r, phi, theta (rad/s, rad) and roll
        rate ``p`` (rad/s; None: (7) left out)."""
        w = turn_rate_excess(q, r, phi, theta, self.A)
        if not self.enabled:
            return np.zeros_like(w)
        if self.inertia_kg_m2 and p is not None:
            wi = inertial_coupling(p, q, r, self.inertia_kg_m2)
            ok = np.isfinite(np.broadcast_to(np.asarray(phi, float), w.shape[:-1])) & \
                np.isfinite(np.broadcast_to(np.asarray(theta, float), w.shape[:-1]))
            w[..., 1] = np.where(ok, wi[..., 0], 0.0)
            w[..., 2] = np.where(ok, wi[..., 1], 0.0)
        return w @ self.G.T


class SetpointSlew:
    """Reference prefilter for ``batch`` rows: the setpoint handed to the core moves from where
    the aircraft is toward the commanded one at a bounded rate, instead of jumping.

    A setpoint step makes the tracking law step its commands in one sample (a 30 deg heading
    step: aileron and rudder by ~0.1 rad), and through any error of the model's B the
    innovations then step too, the signature the step GLR hunts (measured: most of the false
    alarms left in turns in turbulence fell within 0.1 s of a heading step). Slewed, the
    reference is ``ref_k = ref_(k-1) + clip(wrap(target - ref_(k-1)), -rate dt, rate dt)``
    from ``ref = `` the measured heading (or roll) when the setpoint arrives; the heading's
    difference wrapped to [-pi, pi) (the shorter way, as the core's error). ``rate`` (rad/s)
    per mode: ``heading_rad_s``, ``roll_rad_s``; 0 = no slew (the setpoint at once). A roll
    reference starts within +-``max_roll_rad`` (the core refuses a roll beyond it).
    """

    def __init__(self, batch: int, heading_rad_s: float, roll_rad_s: float,
                 max_roll_rad: float = np.pi / 2) -> None:
        self.rates = {"heading": float(heading_rad_s), "roll": float(roll_rad_s)}
        self.max_roll = float(max_roll_rad)
        self.mode: str | None = None
        self.target = np.zeros(batch)
        self.ref = np.zeros(batch)
        self.active = np.zeros(batch, bool)

    def start(self, mode: str | None, target_rad: float, current: np.ndarray) -> None:
        """A new setpoint ``mode`` at ``target_rad``, from the measured ``current`` (B,) angle
        of that mode (rad; heading in the measured, unwrapped frame)."""
        self.mode = mode
        self.target[:] = float(target_rad)
        cur = np.asarray(current, float)
        ok = np.isfinite(cur)
        rate = self.rates.get(mode or "", 0.0)
        self.ref = np.where(ok, cur, self.target) if rate > 0 else self.target.copy()
        if mode == "roll":
            self.ref = np.clip(self.ref, -self.max_roll, self.max_roll)
        if mode == "heading" and rate > 0:      # the target in the frame of the reference
            self.target = self.ref + _wrap(self.target - self.ref)
        self.active = (self.ref != self.target) & (rate > 0)

    def update(self, dt_s: float) -> np.ndarray:
        """One sample of ``dt_s`` s: the reference (B,) rad to hand the core."""
        rate = self.rates.get(self.mode or "", 0.0)
        if self.active.any() and rate > 0:
            step = rate * max(0.0, float(dt_s))
            self.ref = np.where(self.active,
                                self.ref + np.clip(self.target - self.ref, -step, step),
                                self.ref)
            self.active &= self.ref != self.target
        return self.ref


def _wrap(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a, float) + np.pi) % (2.0 * np.pi) - np.pi
