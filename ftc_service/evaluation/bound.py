"""The full-information detection-delay bound (issue 12 "Targets").

An omniscient detector knows the plant's linear model, the turbulence model, the sensor noise
and the fault's signature; it runs the steady-state Kalman predictor of the lateral model
augmented with the MIL-F-8785C Dryden gust states and the optimal (Neyman-Pearson) sequential
test for the known signature. Its *mean* evidence reaching a threshold h (ln 1e9 = 20.7 nats)
is the delay no detector of the same measurements can beat on average: the physical limit the
measured delays are set beside.

Plant (state order [v, p, r, phi, psi], v the air-relative side velocity as the linearisation's,
inputs [aileron, rudder] rad). With the inertial side velocity v_i = v + v_g as the state, the
aerodynamics see the air-relative v_i - v_g, p - p_g, r - r_g, the kinematics the inertial
values, and the sideslip vane measures the air-relative beta (Etkin & Reid 1996 sec. 13; Beard
& McLain 2012 sec. 4.4)::

    x' = A x + B (u + f) - a_v v_g - a_p p_g - a_r r_g + E n        (x = [v_i, p, r, phi, psi])
    y  = C x - c_v v_g + e,                  e ~ N(0, R), R = diag(sensor_noise.std^2)

with a_v = A[:, 0] (only aerodynamic terms depend on v), a_p = [0, A11, A21, 0, 0] and
a_r = [0, A12, A22, 0, 0] (the roll and yaw damping and cross derivatives; the side force of p
and r, zero for the Aerosonde, and the kinematic -u0 r, g phi terms are not gust terms),
c_v = C[:, 0]. ``E n`` is the configured modelled disturbance (the linear plants; JSBSim's only
disturbance is its atmosphere).

Gusts (MIL-F-8785C, low altitude h < 1000 ft, SI units; :func:`dryden_lateral`)::

    sigma_w = 0.1 W20,  sigma_v = sigma_w / (0.177 + 0.000823 h_ft)^0.4
    L_v = h / (0.177 + 0.000823 h_ft)^1.2,  L_w = h
    v_g = H_v w_v,  H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) L_v s / V) / (1 + L_v s / V)^2
    p_g = H_p w_p,  H_p(s) = sigma_w sqrt(0.8 / V) (pi / (4 b))^(1/6)
                              / (L_w^(1/3) (1 + 4 b s / (pi V)))
    r_g = H_r v_g,  H_r(s) = (s / V) / (1 + 3 b s / (pi V))

driven by independent white noises w_v, w_p of two-sided intensity pi (the convention of the
milspec's spectra, sigma^2 = integral_0^inf Phi(Omega) dOmega; :func:`dryden_lateral` checks
var(v_g) = sigma_v^2). W20 = 15 / 30 / 45 kt (light / moderate / severe; JSBSim's 25 / 50 /
75 ft/s), b the wing span.

Gust axes (:class:`GustAxes`; one predictor, the gust model a parameter). ``milspec`` is the
model above, MIL-F-8785C as written (W20 in kt). ``jsbsim`` is what JSBSim's ttMilspec
turbulence flies (FGWinds::Turbulence, the MIL-STD-1797A first-order forms as cited by Yeager
1998, JSBSim 1.3.3; W20 25 / 50 / 75 ft/s): gusts drawn in axes along the wind, continuous
equivalents of its Euler recursions at 1 kHz (L_u = L_v above, tau_u = L_u / V,
tau_w = L_w / V)::

    xi_u = sigma_u sqrt(2 tau_u / pi) / (1 + tau_u s) w_u
    xi_v = sigma_u sqrt(tau_u / pi) / (1 + tau_u s / 2) w_v
    xi_w = sigma_w sqrt(tau_w / pi) / (1 + tau_w s / 2) w_w
    xi_p = sigma_p sqrt(2 tau_p / pi) / (1 + tau_p s) w_p,
           sigma_p = 1.9 sigma_w / sqrt(L_w b),  tau_p = sqrt(L_w b) / (2.6 V)
    xi_q = (s / V) / (1 + 4 b s / (pi V)) xi_w,   xi_r = (s / V) / (1 + 3 b s / (pi V)) xi_v

(w_* independent, intensity pi as above: var(xi_u) = var(xi_v) = sigma_u^2, var(xi_w) =
sigma_w^2, var(xi_p) = sigma_p^2), rotated into the body by chi = psi_w + psi (psi_w the
azimuth the wind blows to, ``atmosphere/psiw-rad``, psi the heading: FGWinds rotates by
psi_w, then the local-to-body matrix by psi)::

    v_g = -sin(chi) xi_u + cos(chi) xi_v     u_g = cos(chi) xi_u + sin(chi) xi_v    w_g = xi_w
    p_g =  cos(chi) xi_p + sin(chi) xi_q     r_g = xi_r

Along the wind (chi = 0) that is the milspec's structure (r_g from the side gust, which beta
measures); across it (chi = 90 deg, the ``ftc-eval robustness`` cases: wind to the east,
heading north) p_g is the vertical gust's rate and r_g the longitudinal gust's rate, neither
seen by the lateral sensors (``python -m aerosonde.gust_axes`` measures it). The
measured-output variant (:class:`AirData`) adds y = [u_g, w_g / V] + e (airspeed and angle of
attack minus their inertial values, white noise of std ``airspeed_std_m_s``,
``alpha_std_rad``): an idealisation (the longitudinal inertial velocities known exactly), so its
bound is what such air data could at best give.

The augmented continuous system z = [x, gust states] is discretised exactly at T (ZOH for u,
Van Loan for the noise: Q_d = int_0^T e^(F s) G W G' e^(F' s) ds; the modelled disturbance held
per sample with variance psd / T as the simulator draws it). The steady-state predictor
(:func:`kalman_predictor`, DARE) has gain K = F_d P C_z' S^-1, S = C_z P C_z' + R. An additive
surface fault f_k (rad, held over period k) leaves the innovations white with covariance S and
mean mu_k = C_z s_k, where the signature obeys s_{k+1} = (F_d - K C_z) s_k + G_u f_k,
s_0 = 0 (G_u = [B_d; 0]). In the whitened innovations nu_j = S^-1/2 e_j (white, unit
covariance; the fault shifts their mean by m_j = S^-1/2 mu_j) the log-likelihood ratio of the
known signature (Neyman-Pearson; Basseville & Nikiforov 1993, ch. 7 for the known-signature
GLR/SPRT on innovations) is

    Lambda_k = sum_{j <= k} (m_j' nu_j - |m_j|^2 / 2)
             = sum_{j <= k} (mu_j' S^-1 e_j - mu_j' S^-1 mu_j / 2),

with mean under the fault (nats)

    D_k = 1/2 sum_{j <= k} mu_j' S^-1 mu_j

(half the cumulative signal-to-noise ratio). The bound is k T at the first k with D_k >= h
(:func:`delay_bound`; a fault at onset shows in the next sample, so T is a hard floor). It is
the crossing of the *mean* evidence: the LLR itself is D_k + N(0, 2 D_k) (a Gaussian random
walk whose increments have mean dD_j and variance 2 dD_j), so the optimal test that knows the
onset stops with median delay :func:`median_passage`, somewhat before the bound (its std at
h = 20.7 nats is 6.4 nats). For
additive faults (abrupt bias, drift = ``incipient`` ramp) the signature is known in advance
(:func:`fault_input`, the mean of f over each period); for stuck / float / loss it depends on
the flown command, so it is computed per run, online (:class:`InfoBound`).

``python -m ftc_service.evaluation.bound`` (or ``ftc-eval robustness --bound``) prints the table
of issue 12 (turbulence none / light / moderate / severe x aileron abrupt 0.05, 0.1, drift 0.05,
rudder abrupt 0.1) on the JSBSim Aerosonde's linearisation at V = 23 m/s, h = 100 m.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

import config

__all__ = ["TURBULENCE_W20_KT", "JSBSIM_W20_FPS", "THRESHOLD_NATS", "Gusts", "GustAxes",
           "MILSPEC", "AirData", "Predictor", "dryden_lateral", "jsbsim_gusts", "gust_model",
           "lateral_predictor", "design_predictor", "kalman_predictor", "fault_input",
           "delay_bound", "median_passage", "bound_table", "issue_table", "VARIANTS",
           "ISSUE_TARGETS_S", "InfoBound"]

KT = 0.514444                 # m/s per knot
FT = 0.3048                   # m per ft
TURBULENCE_W20_KT = {"none": 0.0, "light": 15.0, "moderate": 30.0, "severe": 45.0}
THRESHOLD_NATS = math.log(1e9)          # the issue's threshold
ISSUE_FAULTS = ("aileron:abrupt@0:magnitude=0.05", "aileron:abrupt@0:magnitude=0.1",
                "aileron:incipient@0:rate=0.05", "rudder:abrupt@0:magnitude=0.1")
# issue 12's table (ms, 100 Hz), rows none/light/moderate/severe, columns ISSUE_FAULTS
ISSUE_TABLE_MS = {"none": (10, 10, 120, 20), "light": (20, 10, 480, 20),
                  "moderate": (50, 10, 490, 20), "severe": (60, 20, 500, 20)}
# issue 12's absolute delay targets (median, s) of ISSUE_FAULTS, in every case
ISSUE_TARGETS_S = (0.075, 0.020, 0.750, 0.060)
# JSBSim's MIL-F-8785C reference winds at 20 ft (ft/s; aerosonde.jsbsim_plant.TURBULENCE)
JSBSIM_W20_FPS = {"none": 0.0, "light": 25.0, "moderate": 50.0, "severe": 75.0}
GUST_KINDS = ("milspec", "jsbsim")


@dataclass(frozen=True)
class GustAxes:
    """Which gusts the lateral axes feel (module docstring "Gust axes"): ``kind`` ``milspec``
    (MIL-F-8785C as written, W20 :data:`TURBULENCE_W20_KT`) or ``jsbsim`` (JSBSim's
    ttMilspec, W20 :data:`JSBSIM_W20_FPS`, rotated into the body by ``chi_rad`` = wind
    azimuth (to) + heading, rad; ignored by ``milspec``)."""
    kind: str = "milspec"
    chi_rad: float = 0.0

    def __post_init__(self):
        if self.kind not in GUST_KINDS:
            raise ValueError(f"gust axes {self.kind!r}: expected one of {GUST_KINDS}")
        if not math.isfinite(self.chi_rad):
            raise ValueError(f"gust axes chi_rad {self.chi_rad!r}: expected a finite angle")

    def w20_m_s(self, level: str) -> float:
        """The wind at 20 ft (m/s) of turbulence ``level`` for this model."""
        if self.kind == "milspec":
            return TURBULENCE_W20_KT[level] * KT
        return JSBSIM_W20_FPS[level] * FT

    @property
    def label(self) -> str:
        if self.kind == "milspec":
            return "MIL-F-8785C as written"
        return f"JSBSim's gusts, chi {math.degrees(self.chi_rad):.0f} deg"


MILSPEC = GustAxes()


@dataclass(frozen=True)
class AirData:
    """The measured-output variant's extra sensors (module docstring): airspeed minus its
    inertial value (std ``airspeed_std_m_s``, m/s) and angle of attack likewise (std
    ``alpha_std_rad``, rad), white per sample; None: that one not measured."""
    airspeed_std_m_s: float | None = None
    alpha_std_rad: float | None = None

    def __post_init__(self):
        for k in ("airspeed_std_m_s", "alpha_std_rad"):
            v = getattr(self, k)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"air data {k} {v!r}: expected > 0 or None")

    @property
    def label(self) -> str:
        parts = []
        if self.alpha_std_rad is not None:
            parts.append(f"alpha (std {self.alpha_std_rad:g} rad)")
        if self.airspeed_std_m_s is not None:
            parts.append(f"airspeed (std {self.airspeed_std_m_s:g} m/s)")
        return " + ".join(parts) or "no air data"


@dataclass(frozen=True)
class Gusts:
    """A continuous gust model: g' = Ag g + Bg w, [v_g, p_g, r_g, u_g, w_g] = Cg g (m/s, rad/s,
    rad/s, m/s, m/s; body axes, the air's velocity and rotation), w white with two-sided
    intensity matrix W. ``sigma_v_m_s``, ``sigma_w_m_s``, ``L_v_m``, ``L_w_m`` the milspec's
    intensities and scales (side / longitudinal and vertical)."""
    Ag: np.ndarray
    Bg: np.ndarray
    Cg: np.ndarray
    W: np.ndarray
    sigma_v_m_s: float
    sigma_w_m_s: float
    L_v_m: float
    L_w_m: float


def _low_altitude(w20_m_s: float, altitude_m: float) -> tuple[float, float, float, float]:
    """(sigma_u, sigma_w m/s, L_u, L_w m) of MIL-F-8785C below 1000 ft (h clipped to
    [10, 1000] ft, as FGWinds)."""
    h_ft = min(max(altitude_m / FT, 10.0), 1000.0)
    k = 0.177 + 0.000823 * h_ft
    sw = 0.1 * w20_m_s
    return sw / k ** 0.4, sw, h_ft / k ** 1.2 * FT, h_ft * FT


def dryden_lateral(w20_kt: float, airspeed_m_s: float, altitude_m: float, span_m: float
                   ) -> Gusts:
    """The lateral Dryden gusts of MIL-F-8785C at low altitude (module docstring) as a state
    model with states [v_g filter (2), p_g, r_g high-pass]. ``w20_kt`` the wind at 20 ft (kt).
    u_g and w_g are not modelled (rows 3, 4 of Cg zero): as written they are independent of
    these three, so measuring them tells the lateral predictor nothing."""
    V, b = float(airspeed_m_s), float(span_m)
    sv, sw, Lv, Lw = _low_altitude(w20_kt * KT, altitude_m)
    a = Lv / V
    # H_v = K (1 + sqrt(3) a s) / (1 + a s)^2 in controllable canonical form
    K = sv * math.sqrt(Lv / (math.pi * V))
    Av = np.array([[0.0, 1.0], [-1.0 / a ** 2, -2.0 / a]])
    Bv = np.array([0.0, 1.0])
    Cv = K / a ** 2 * np.array([1.0, math.sqrt(3.0) * a])
    tp = 4.0 * b / (math.pi * V)                          # p_g lag, s
    Kp = sw * math.sqrt(0.8 / V) * (math.pi / (4.0 * b)) ** (1.0 / 6.0) / Lw ** (1.0 / 3.0)
    tr = 3.0 * b / (math.pi * V)                          # r_g high-pass, s
    # states [g1, g2, p_g, q] with q' = (v_g - q) / tr, r_g = (v_g - q) / (V tr)
    Ag = np.zeros((4, 4))
    Ag[:2, :2] = Av
    Ag[2, 2] = -1.0 / tp
    Ag[3, :2] = Cv / tr
    Ag[3, 3] = -1.0 / tr
    Bg = np.zeros((4, 2))
    Bg[:2, 0] = Bv
    Bg[2, 1] = Kp / tp
    Cg = np.zeros((5, 4))
    Cg[0, :2] = Cv
    Cg[1, 2] = 1.0
    Cg[2, :2] = Cv / (V * tr)
    Cg[2, 3] = -1.0 / (V * tr)
    W = math.pi * np.eye(2)
    g = Gusts(Ag, Bg, Cg, W, sv, sw, Lv, Lw)
    if sw > 0:
        P = sla.solve_continuous_lyapunov(Ag, -Bg @ W @ Bg.T)
        var_v = float(Cg[0] @ P @ Cg[0])
        if not math.isclose(var_v, sv ** 2, rel_tol=1e-6):
            raise AssertionError(f"Dryden v_g variance {var_v:.6g} != sigma_v^2 {sv ** 2:.6g}")
    return g


def jsbsim_gusts(w20_m_s: float, airspeed_m_s: float, altitude_m: float, span_m: float,
                 chi_rad: float) -> Gusts:
    """JSBSim's ttMilspec gusts in the body at mixing angle ``chi_rad`` (module docstring
    "Gust axes"), states [xi_u, xi_v, xi_w, xi_p, m_q, m_r] with the rate filters
    m' = (xi - m) / tau, rate = (xi - m) / (V tau).

    Parameters
    ----------
    w20_m_s : float
        Wind at 20 ft AGL, m/s (JSBSim's ``windspeed_at_20ft_AGL-fps`` x 0.3048).
    airspeed_m_s, altitude_m, span_m : float
        True airspeed V (m/s), altitude h (m, clipped to [10, 1000] ft as FGWinds), span b (m).
    chi_rad : float
        Wind azimuth (the direction it blows to) + heading, rad.

    Returns
    -------
    Gusts
        Cg maps the six states to body [v_g, p_g, r_g, u_g, w_g] (m/s, rad/s, rad/s, m/s, m/s);
        white inputs [w_u, w_v, w_w, w_p] of intensity pi.
    """
    V, b = float(airspeed_m_s), float(span_m)
    su, sw, Lu, Lw = _low_altitude(w20_m_s, altitude_m)
    tu, tw = Lu / V, Lw / V
    sp = 1.9 * sw / math.sqrt(Lw * b)
    tp = math.sqrt(Lw * b) / 2.6 / V
    tq, tr = 4.0 * b / (math.pi * V), 3.0 * b / (math.pi * V)
    Ag = np.zeros((6, 6))
    Bg = np.zeros((6, 4))
    # first-order x' = -a x + beta w, var = pi beta^2 / (2 a) = sigma^2
    for i, (a, sig) in enumerate(((1.0 / tu, su), (2.0 / tu, su), (2.0 / tw, sw),
                                  (1.0 / tp, sp))):
        Ag[i, i] = -a
        Bg[i, i] = sig * math.sqrt(2.0 * a / math.pi)
    Ag[4, 2], Ag[4, 4] = 1.0 / tq, -1.0 / tq              # m_q' = (xi_w - m_q) / tau_q
    Ag[5, 1], Ag[5, 5] = 1.0 / tr, -1.0 / tr              # m_r' = (xi_v - m_r) / tau_r
    xi_q = np.zeros(6)
    xi_q[2], xi_q[4] = 1.0 / (V * tq), -1.0 / (V * tq)
    xi_r = np.zeros(6)
    xi_r[1], xi_r[5] = 1.0 / (V * tr), -1.0 / (V * tr)
    c, s = math.cos(chi_rad), math.sin(chi_rad)
    Cg = np.zeros((5, 6))
    Cg[0, 0], Cg[0, 1] = -s, c                            # v_g
    Cg[1, 3] = c                                          # p_g
    Cg[1] += s * xi_q
    Cg[2] = xi_r                                          # r_g
    Cg[3, 0], Cg[3, 1] = c, s                             # u_g
    Cg[4, 2] = 1.0                                        # w_g
    return Gusts(Ag, Bg, Cg, math.pi * np.eye(4), su, sw, Lu, Lw)


def gust_model(axes: GustAxes, level: str, airspeed_m_s: float, altitude_m: float,
               span_m: float) -> Gusts | None:
    """The gusts of turbulence ``level`` (a key of :data:`TURBULENCE_W20_KT`) in ``axes``;
    None without turbulence."""
    w20 = axes.w20_m_s(level)
    if w20 <= 0:
        return None
    if axes.kind == "milspec":
        return dryden_lateral(w20 / KT, airspeed_m_s, altitude_m, span_m)
    return jsbsim_gusts(w20, airspeed_m_s, altitude_m, span_m, axes.chi_rad)


@dataclass(frozen=True)
class Predictor:
    """A steady-state Kalman predictor's fault-signature dynamics: s' = Phi s + Gu f,
    mu = C s, innovation covariance S (``Sinv`` its inverse), sample period T_s, state
    dimension n; ``what`` says what it models."""
    Phi: np.ndarray
    Gu: np.ndarray
    C: np.ndarray
    Sinv: np.ndarray
    T_s: float
    what: str

    @property
    def n(self) -> int:
        return self.Phi.shape[0]


def kalman_predictor(F: np.ndarray, Q: np.ndarray, Cz: np.ndarray, R: np.ndarray,
                     Gu: np.ndarray, T_s: float, what: str) -> Predictor:
    """The steady-state predictor of x_{k+1} = F x_k + w_k (cov Q), y_k = Cz x_k + e_k (cov R)
    (DARE for the prediction covariance P; K = F P Cz' S^-1, Phi = F - K Cz)."""
    n = F.shape[0]
    Qr = 0.5 * (Q + Q.T) + 1e-14 * np.eye(n)           # a floor for modes with no noise
    P = sla.solve_discrete_are(F.T, Cz.T, Qr, R)
    S = Cz @ P @ Cz.T + R
    Sinv = np.linalg.inv(S)
    K = F @ P @ Cz.T @ Sinv
    return Predictor(F - K @ Cz, Gu, Cz, 0.5 * (Sinv + Sinv.T), float(T_s), what)


def _van_loan(F: np.ndarray, GWG: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^(F T), int_0^T e^(F s) GWG e^(F' s) ds)."""
    n = F.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -F
    M[:n, n:] = GWG
    M[n:, n:] = F.T
    E = sla.expm(M * T)
    Fd = E[n:, n:].T
    return Fd, Fd @ E[:n, n:]


def lateral_predictor(A, B, C, sensor_std, rate_hz: float, turbulence: str = "none",
                      airspeed_m_s: float = 23.0, altitude_m: float = 100.0,
                      span_m: float = 2.8956, E=None, psd=None, axes: GustAxes = MILSPEC,
                      air_data: AirData | None = None) -> Predictor:
    """The full-information predictor of the lateral model with gusts (module docstring).

    Parameters
    ----------
    A, B, C : array_like
        Lateral model, state [v, p, r, phi, psi] (m/s, rad/s, rad), inputs [aileron, rudder]
        (rad), outputs as C maps them (the JSBSim airframes: [beta, p, r, phi, psi]).
    sensor_std : array_like
        White sensor noise std per output, per sample (output units).
    rate_hz : float
        Sample rate 1 / T.
    turbulence : str
        A key of :data:`TURBULENCE_W20_KT` (none, light, moderate, severe).
    airspeed_m_s, altitude_m, span_m : float
        V, h and b of the gust model.
    E, psd : array_like, optional
        A modelled disturbance (n, q) of two-sided intensity psd (q,), held per sample.
    axes : GustAxes
        Which gusts (MIL-F-8785C as written, or JSBSim's at a mixing angle).
    air_data : AirData, optional
        Airspeed and / or angle of attack measured too (outputs appended after C's).

    Returns
    -------
    Predictor
        Phi = F_d - K C_z, G_u, C_z, S^-1 of the steady-state predictor.
    """
    A, B, C = (np.asarray(M, float) for M in (A, B, C))
    n = A.shape[0]
    T = 1.0 / float(rate_hz)
    g = gust_model(axes, turbulence, airspeed_m_s, altitude_m, span_m)
    std = list(np.asarray(sensor_std, float))
    if g is not None:
        ng = g.Ag.shape[0]
        a_v = A[:, 0]
        a_p = np.zeros(n)
        a_p[1:3] = A[1:3, 1]
        a_r = np.zeros(n)
        a_r[1:3] = A[1:3, 2]
        Gx = -np.column_stack([a_v, a_p, a_r])          # (n, 3) on [v_g, p_g, r_g]
        F = np.zeros((n + ng, n + ng))
        F[:n, :n] = A
        F[:n, n:] = Gx @ g.Cg[:3]
        F[n:, n:] = g.Ag
        Gw = np.vstack([np.zeros((n, g.Bg.shape[1])), g.Bg])
        Cz = np.hstack([C, -np.outer(C[:, 0], g.Cg[0])])
        GWG = Gw @ g.W @ Gw.T
    else:
        ng = 0
        F, Cz, GWG = A, C, np.zeros((n, n))
    N = n + ng
    what = (f"lateral model + {turbulence} gusts, {axes.label}" if g is not None
            else "lateral model, no gusts")
    if air_data is not None:
        for row, sd in ((3, air_data.airspeed_std_m_s), (4, air_data.alpha_std_rad)):
            if sd is None:
                continue
            extra = np.zeros(N)
            if g is not None:                      # u_g (m/s), w_g / V (rad)
                extra[n:] = g.Cg[row] / (1.0 if row == 3 else float(airspeed_m_s))
            Cz = np.vstack([Cz, extra])
            std.append(sd)
        what += " + " + air_data.label
    Fd, Qd = _van_loan(F, GWG, T)
    # ZOH of the surfaces (and of the modelled disturbance)
    Bz = np.vstack([B, np.zeros((ng, B.shape[1]))])
    Mz = np.zeros((N + 2, N + 2))
    Mz[:N, :N] = F
    Mz[:N, N:] = Bz
    Gu = sla.expm(Mz * T)[:N, N:]
    if E is not None and psd is not None and np.any(np.asarray(psd) > 0):
        E = np.asarray(E, float)
        Ez = np.vstack([E, np.zeros((ng, E.shape[1]))])
        Me = np.zeros((N + E.shape[1],) * 2)
        Me[:N, :N] = F
        Me[:N, N:] = Ez
        Ed = sla.expm(Me * T)[:N, N:]
        Qd = Qd + Ed @ np.diag(np.asarray(psd, float) / T) @ Ed.T
        what += " + modelled disturbance"
    R = np.diag(np.asarray(std, float) ** 2)
    return kalman_predictor(Fd, Qd, Cz, R, Gu, T, what)


def design_predictor(design) -> Predictor:
    """The predictor of a design's nominal Kalman filter (``design.bank[0]``: A_d, M, C, S; it
    sees the configured disturbance as process noise): Phi = A_d (I - M C)."""
    b0 = design.bank[0]
    n = design.model.n
    Phi = b0.A[:n, :n] @ (np.eye(n) - b0.M[:n] @ b0.C[:, :n])
    return Predictor(Phi, design.model.B_d, b0.C[:, :n], np.linalg.inv(b0.S), design.T_s,
                     "the design's nominal Kalman filter")


def fault_input(spec: config.FaultSpec, T_s: float, periods: int) -> np.ndarray | None:
    """(periods, 2) the additive surface fault f_k (rad) over the periods after onset (the
    period mean of a ramp) for ``abrupt`` and ``incipient``; None for the kinds whose effect
    depends on the flown command. Surface limits are not applied (a bound)."""
    f = np.zeros((periods, 2))
    j = spec.actuator_index
    if spec.kind == "abrupt":
        f[:, j] = spec.param("magnitude")
    elif spec.kind == "incipient":
        f[:, j] = spec.param("rate") * (np.arange(periods) + 0.5) * T_s
    else:
        return None
    return f


def _evidence(pred: Predictor, f: np.ndarray):
    """Yield dD_k = mu_k' S^-1 mu_k / 2 for k = 1 .. len(f) (module docstring)."""
    s = np.zeros(pred.n)
    for k in range(f.shape[0]):
        s = pred.Phi @ s + pred.Gu @ f[k]
        mu = pred.C @ s
        yield 0.5 * float(mu @ pred.Sinv @ mu)


def delay_bound(pred: Predictor, f: np.ndarray, threshold: float = THRESHOLD_NATS
                ) -> float | None:
    """k T at the first sample k >= 1 after onset with D_k >= threshold (module docstring), for
    the fault input f (periods, 2) starting at sample 0; None if not reached within it."""
    D = 0.0
    for k, dD in enumerate(_evidence(pred, f), start=1):
        D += dD
        if D >= threshold:
            return k * pred.T_s
    return None


def median_passage(pred: Predictor, f: np.ndarray, threshold: float = THRESHOLD_NATS,
                   paths: int = 2001, seed: int = 0) -> float | None:
    """The median delay (s) of the optimal test that knows the onset and the signature: the
    first k with Lambda_k >= threshold, Lambda_k = sum_j (dD_j + sqrt(2 dD_j) z_j), z white
    N(0, 1) (module docstring), over ``paths`` draws of ``default_rng(seed)``; None if half
    the paths do not cross within f. Never after :func:`delay_bound`: once D_k >= h,
    P(max_{j<=k} Lambda_j >= h) >= P(Lambda_k >= h) = Phi((D_k - h) / sqrt(2 D_k)) >= 1/2, so
    the Monte Carlo estimate (one sample late at most, where D_k just reaches h) is capped
    there. A figure beside the bound, not a bound itself."""
    rng = np.random.default_rng(seed)
    lam = np.zeros(int(paths))
    done = np.zeros(int(paths), bool)
    D = 0.0
    for k, dD in enumerate(_evidence(pred, f), start=1):
        D += dD
        lam += dD + math.sqrt(2.0 * dD) * rng.standard_normal(lam.shape[0])
        done |= lam >= threshold
        if 2 * int(done.sum()) > lam.shape[0] or D >= threshold:
            return k * pred.T_s
    return None


def bound_table(pred_by_level: dict, specs, horizon_s: float = 5.0,
                threshold: float = THRESHOLD_NATS, median: bool = False) -> dict:
    """{level: {spec: bound s or None}} for the additive fault SPECs ``specs``; ``median``:
    {level: {spec: (bound, median_passage)}}."""
    out = {}
    for lvl, pred in pred_by_level.items():
        K = int(round(horizon_s / pred.T_s))
        row: dict = {}
        for s in specs:
            f = fault_input(config.parse_fault_spec(s), pred.T_s, K)
            b = None if f is None else delay_bound(pred, f, threshold)
            if median:
                row[s] = (b, None if f is None else median_passage(pred, f, threshold))
            else:
                row[s] = b
        out[lvl] = row
    return out


def aerosonde_model(cfg: config.Config, airspeed_m_s: float):
    """(A, B, C, span m, trim) of the JSBSim Aerosonde's lateral linearisation at
    ``airspeed_m_s``, C = diag(1/V, 1, 1, 1, 1) (``aerosonde.linearise.airframe_config``)."""
    from aerosonde.airframe import load_fdm, resolve
    from aerosonde.linearise import linearise
    af = resolve("aerosonde")
    fdm, _ = load_fdm(af, 1.0 / 120.0)
    m = linearise(af, airspeed_m_s, fdm=fdm)
    C = np.eye(5)
    C[0, 0] = 1.0 / m.trim.airspeed_m_s
    return m.A, m.B, C, float(fdm["metrics/bw-ft"]) * FT, m.trim


# The variants ``ftc-eval robustness --bound`` prints: (name, gust axes, air data). Across the
# wind = the robustness cases (wind to the east, heading north: chi = 90 deg). The air-data
# variants measure alpha as well as the sideslip vane measures beta (std 0.005 rad) and the
# airspeed to 0.2 m/s (module docstring: an idealisation).
VARIANTS = (
    ("milspec", MILSPEC, None),
    ("jsbsim-across", GustAxes("jsbsim", math.pi / 2), None),
    ("jsbsim-along", GustAxes("jsbsim", 0.0), None),
    ("jsbsim-across+airspeed", GustAxes("jsbsim", math.pi / 2), AirData(airspeed_std_m_s=0.2)),
    ("jsbsim-across+alpha", GustAxes("jsbsim", math.pi / 2), AirData(alpha_std_rad=0.005)),
    ("jsbsim-across+alpha+airspeed", GustAxes("jsbsim", math.pi / 2),
     AirData(airspeed_std_m_s=0.2, alpha_std_rad=0.005)),
)


def issue_table(cfg: config.Config, rate_hz: float = 100.0, airspeed_m_s: float = 23.0,
                altitude_m: float = 100.0, threshold: float = THRESHOLD_NATS,
                rates_hz=None, variants=VARIANTS) -> dict:
    """Issue 12's bound table recomputed for every variant of ``variants`` ((name, GustAxes,
    AirData or None)) at every rate of ``rates_hz`` (default ``rate_hz`` only): the JSBSim
    Aerosonde's lateral linearisation at ``airspeed_m_s`` (trim altitude 100 m, the default),
    sensor noise as configured, turbulence none / light / moderate / severe at
    ``altitude_m``, threshold ln 1e9; the issue's own figures beside. ``bound_s``: the first
    variant at the first rate (the milspec's, as before); ``variants`` [{``name``, ``gusts``,
    ``air_data``, ``bound_s`` {rate: {level: [per fault]}}, ``median_s`` likewise
    (:func:`median_passage`)}]; ``targets_s`` the issue's absolute targets per fault."""
    A, B, C, span, tp = aerosonde_model(cfg, airspeed_m_s)
    rates = [float(r) for r in (rates_hz or [rate_hz])]
    out_v = []
    for name, axes, ad in variants:
        b_by: dict = {}
        m_by: dict = {}
        for r in rates:
            preds = {lvl: lateral_predictor(A, B, C, cfg.sensor_noise.std, r, lvl,
                                            tp.airspeed_m_s, altitude_m, span, axes=axes,
                                            air_data=ad)
                     for lvl in TURBULENCE_W20_KT}
            tab = bound_table(preds, ISSUE_FAULTS, threshold=threshold, median=True)
            key = f"{r:g}"
            b_by[key] = {lvl: [tab[lvl][s][0] for s in ISSUE_FAULTS] for lvl in tab}
            m_by[key] = {lvl: [tab[lvl][s][1] for s in ISSUE_FAULTS] for lvl in tab}
        out_v.append({"name": name, "gusts": axes.label,
                      "air_data": None if ad is None else ad.label,
                      "bound_s": b_by, "median_s": m_by})
    return {"rate_hz": rates[0], "rates_hz": rates, "airspeed_m_s": tp.airspeed_m_s,
            "altitude_m": altitude_m, "span_m": span, "threshold_nats": threshold,
            "sensor_noise_std": list(cfg.sensor_noise.std), "faults": list(ISSUE_FAULTS),
            "bound_s": out_v[0]["bound_s"][f"{rates[0]:g}"],
            "issue_ms": {lvl: list(v) for lvl, v in ISSUE_TABLE_MS.items()},
            "targets_s": list(ISSUE_TARGETS_S), "variants": out_v}


def _fault_name(spec: str) -> str:
    """'aileron:abrupt@0:magnitude=0.05' -> 'aileron abrupt 0.05'."""
    return (spec.split("@")[0].replace(":", " ").replace("incipient", "drift") + " "
            + spec.split("=")[-1])


def issue_table_lines(t: dict) -> list[str]:
    """Markdown: ours (the issue's) in ms per level and fault, the first variant at the first
    rate (the milspec's)."""
    def ms(v):
        return "not reached" if v is None else f"{1e3 * v:.0f}"
    names = [_fault_name(s) for s in t["faults"]]
    lines = ["| turbulence | " + " | ".join(names) + " |",
             "|---|" + "---|" * len(names)]
    for lvl, row in t["bound_s"].items():
        lines.append(f"| {lvl} | " + " | ".join(f"{ms(v)} ({i})" for v, i
                                                  in zip(row, t["issue_ms"][lvl], strict=True))
                     + " |")
    return lines


def variant_lines(t: dict) -> list[str]:
    """Markdown: one row per rate, variant and turbulence level; per fault the bound / the
    optimal test's median (ms), a * where the bound is above the issue's target (the target
    is out of reach with these measurements)."""
    def ms(v):
        return "-" if v is None else f"{1e3 * v:.0f}"
    tg = t["targets_s"]
    names = [f"{_fault_name(s)} (target {1e3 * g:.0f})" for s, g in zip(t["faults"], tg,
                                                                       strict=True)]
    lines = ["| rate Hz | gusts | measured | turbulence | " + " | ".join(names) + " |",
             "|---|---|---|---|" + "---|" * len(names)]
    for r in t["rates_hz"]:
        key = f"{r:g}"
        for v in t["variants"]:
            for lvl, row in v["bound_s"][key].items():
                med = v["median_s"][key][lvl]
                cells = [f"{ms(b)} / {ms(m)}" + ("*" if b is None or b > g + 1e-9 else "")
                         for b, m, g in zip(row, med, tg, strict=True)]
                lines.append(f"| {key} | {v['gusts']} | beta, p, r, phi, psi"
                             + (f" + {v['air_data']}" if v["air_data"] else "")
                             + f" | {lvl} | " + " | ".join(cells) + " |")
    return lines


def print_issue_table(t: dict, out=None) -> None:
    """The milspec table beside the issue's, then every variant (``ftc-eval robustness
    --bound``, ``python -m ftc_service.evaluation.bound``)."""
    import sys
    out = out or sys.stdout
    print(f"Full-information bound, ms (issue 12's in brackets), MIL-F-8785C as written: JSBSim "
          f"Aerosonde linearised at {t['airspeed_m_s']:g} m/s, Dryden at {t['altitude_m']:g} m, "
          f"span {t['span_m']:.3f} m, {t['rate_hz']:g} Hz, sensor noise "
          f"{t['sensor_noise_std']}, threshold {t['threshold_nats']:.1f} nats", file=out)
    for line in issue_table_lines(t):
        print(line, file=out)
    print("", file=out)
    print("Per gust model and measurement: bound / median of the optimal known-onset test, ms; "
          "* = the bound is above the issue's target (out of reach with those measurements)",
          file=out)
    for line in variant_lines(t):
        print(line, file=out)


class InfoBound:
    """Full-information delay bound per row of a batch, computed online (``run_batch``
    monitor): the fault's actual input f_k = (mean deflection - command) over each period, from
    the surfaces of the vehicle ``run_batch`` flies (same faults, same commands), drives the
    predictor's signature (module docstring). ``predictor``: default the design's nominal
    Kalman filter (:func:`design_predictor`); ``others`` {name: Predictor} more predictors fed
    the same input (``bounds_s`` {name: (B,)}); ``threshold`` default the service's SPRT upper
    threshold. ``bound_s`` (B,): ``predictor``'s delay, nan if not reached."""

    def __init__(self, design, faults, substeps: int = 10, threshold: float | None = None,
                 predictor: Predictor | None = None, others: dict | None = None):
        from .scenario import vehicle
        self.pred = predictor or design_predictor(design)
        self.preds = {"": self.pred, **(others or {})}
        self.T = design.T_s
        self.h = design.sprt.upper if threshold is None else threshold
        self.faults = faults
        self.vehicle = vehicle(design, faults, substeps)
        B = faults.actuator.shape[0]
        self.sig = {k: np.zeros((B, p.n)) for k, p in self.preds.items()}
        self.D = {k: np.zeros(B) for k in self.preds}
        self.bounds_s = {k: np.full(B, np.nan) for k in self.preds}
        self.bound_s = self.bounds_s[""]

    def update(self, t, res, y, x):
        fr = self.faults
        u = res.u
        first, rows, seq = self.vehicle.surfaces.period(self.vehicle.times(int(round(t / self.T))),
                                                        u)
        f = first - u
        if rows.size:
            f[rows] = seq.mean(axis=0) - u[rows]
        for k, p in self.preds.items():
            mu = self.sig[k] @ p.C.T
            self.D[k] += 0.5 * np.einsum("bi,ij,bj->b", mu, p.Sinv, mu)
            bs = self.bounds_s[k]
            new = np.isnan(bs) & (self.D[k] >= self.h) & (t > fr.onset_s)
            bs[new] = t - fr.onset_s[new]
            self.sig[k] = self.sig[k] @ p.Phi.T + f @ p.Gu.T
        return np.zeros(fr.actuator.shape[0], bool)


def main(argv=None) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="python -m ftc_service.evaluation.bound",
                                 description="issue 12's full-information bound table, per "
                                             "gust model and measurement")
    ap.add_argument("--config")
    ap.add_argument("--rates", type=float, nargs="+", default=[100.0])
    ap.add_argument("--airspeed", type=float, default=23.0)
    a = ap.parse_args(argv)
    print_issue_table(issue_table(config.load(a.config), airspeed_m_s=a.airspeed,
                                  rates_hz=a.rates))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
