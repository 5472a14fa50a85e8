"""Lateral trim linearisation of a JSBSim airframe, and the ``[model]`` TOML it designs on.

State x = [v (m/s, body side velocity), p, r (rad/s), phi, psi (rad)], input u = [aileron,
rudder] (rad, deflections from trim; positive aileron rolls right, positive rudder is trailing
edge left), around a level-flight trim (``aerosonde.trim``), with the longitudinal state (u, w, q,
theta, h) and controls (elevator, throttle) held at trim: the simulator's longitudinal autopilot
loops are frozen.

A and B are central finite differences of the held aircraft's derivatives
(``aerosonde.trim.hold_at``: each evaluation re-initialises JSBSim at the perturbed state, the
models evaluated without integrating):

    vdot, pdot, rdot   JSBSim's body accelerations (m/s^2, rad/s^2)
    phidot = p + (q sin phi + r cos phi) tan theta,   psidot = (q sin phi + r cos phi) / cos theta

(Euler kinematics, Beard & McLain 2012 ch. 3), column j = (f(x* + h_j e_j) - f(x* - h_j e_j)) /
(2 h_j) with steps h = ``STEPS`` (0.05 m/s for v; 0.005 rad/s, rad for the rates, angles and
deflections). The models are linear in these variables except for trigonometric terms and
alpha/beta, so the O(h^2) truncation error is below 1e-6 relative; round-off in JSBSim's doubles
is ~1e-13 / h.

JSBSim's own ``FGLinearization`` (Python bindings of 1.3.3) is not used: it linearises in its
own state set [Vt, alpha, theta, q, Rpm, beta, phi, p, psi, r, ...] with normalised inputs, and on
this machine it killed the process (SIGSEGV) for the engine-less Aerosonde and did not return
within 10 minutes for the c172p held at our trim (it does return after JSBSim's own trim); neither
can be caught in-process, so the finite differences are the one path.

:func:`check_design` refuses (one line, :class:`LinearisationError`) a model that is not
controllable from [aileron, rudder] or not observable with C = I (the service measures all five
states), by python-control's rank tests. :func:`model_toml` writes the ``[model]`` section.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .airframe import Airframe, AirframeError, load_fdm

if TYPE_CHECKING:
    import config
from .trim import (
    Controls,
    FlightState,
    TrimPoint,
    derivatives,
    hold_at,
    surface_maps,
    trim,
)

__all__ = ["LinearisationError", "LateralModel", "linearise", "lateral_derivatives", "body_inertia",
           "check_design", "model_toml", "beard_mclain_lateral", "BMAircraft", "STEPS",
           "STATE_NAMES", "INPUT_NAMES", "disturbance_matrix", "dryden_psd", "DEFAULT_TURBULENCE",
           "dryden_bandwidths", "KINEMATIC_PSD", "rate_gusts",
           "RATE_GUST_HIGHPASS", "turn_yaw_gust",
           "AirframeConfig", "airframe_config"]

STATE_NAMES = ("v", "p", "r", "phi", "psi")
INPUT_NAMES = ("aileron", "rudder")
STEPS = (0.05, 0.005, 0.005, 0.005, 0.005)      # v m/s, p r rad/s, phi psi rad
INPUT_STEP_RAD = 0.005
G0 = 9.80665


class LinearisationError(AirframeError):
    """A linearisation the service cannot design on (one line naming the airframe and cause)."""


@dataclass(frozen=True)
class LateralModel:
    """xdot = A x + B u (+ E n1) about a trim; state order [v, p, r, phi, psi] (m/s, rad/s, rad),
    inputs [aileron, rudder] (rad, from trim). ``method``: how A, B were obtained;
    ``inertia_kg_m2`` the aircraft's (Jx, Jy, Jz, Jxz) (:func:`body_inertia`; () unknown)."""
    airframe: str
    trim: TrimPoint
    A: np.ndarray
    B: np.ndarray
    method: str
    inertia_kg_m2: tuple = ()

    @property
    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)


def _perturbed(tp: TrimPoint, x: np.ndarray) -> FlightState:
    s = tp.state
    return FlightState(u_m_s=s.u_m_s, v_m_s=s.v_m_s + x[0], w_m_s=s.w_m_s,
                       p_rad_s=s.p_rad_s + x[1], q_rad_s=s.q_rad_s, r_rad_s=s.r_rad_s + x[2],
                       phi_rad=s.phi_rad + x[3], theta_rad=s.theta_rad, psi_rad=s.psi_rad + x[4],
                       altitude_m=s.altitude_m, lat_deg=s.lat_deg, lon_deg=s.lon_deg)


def _lateral_f(fdm, tp: TrimPoint, maps, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """[vdot, pdot, rdot, phidot, psidot] at trim + (x, u)."""
    s = _perturbed(tp, x)
    c = tp.controls
    cc = Controls(elevator_norm=c.elevator_norm, throttle_norm=c.throttle_norm,
                  aileron_norm=maps["aileron"].to_norm(tp.aileron_rad + u[0]),
                  rudder_norm=maps["rudder"].to_norm(tp.rudder_rad + u[1]))
    hold_at(fdm, s, cc)
    d = derivatives(fdm)
    phi, th = s.phi_rad, s.theta_rad
    q, r, p = s.q_rad_s, s.r_rad_s, s.p_rad_s
    phidot = p + (q * math.sin(phi) + r * math.cos(phi)) * math.tan(th)
    psidot = (q * math.sin(phi) + r * math.cos(phi)) / math.cos(th)
    return np.array([d[1], d[3], d[5], phidot, psidot])


def lateral_derivatives(fdm, tp: TrimPoint, maps) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) by central differences at ``tp`` (see the module docstring for the steps)."""
    n = 5
    A = np.zeros((n, n))
    B = np.zeros((n, 2))
    z, zu = np.zeros(n), np.zeros(2)
    for j in range(n):
        e = np.zeros(n)
        e[j] = STEPS[j]
        A[:, j] = (_lateral_f(fdm, tp, maps, e, zu) - _lateral_f(fdm, tp, maps, -e, zu)) / (
            2 * STEPS[j])
    for j in range(2):
        e = np.zeros(2)
        e[j] = INPUT_STEP_RAD
        B[:, j] = (_lateral_f(fdm, tp, maps, z, e) - _lateral_f(fdm, tp, maps, z, -e)) / (
            2 * INPUT_STEP_RAD)
    hold_at(fdm, tp.state, tp.controls)
    return A, B


def body_inertia(fdm) -> tuple[float, float, float, float]:
    """(Jx, Jy, Jz, Jxz) kg m^2 of the loaded aircraft (JSBSim's mass balance, after its
    initial conditions ran), in Beard & McLain's signs: the inertia tensor
    [[Jx, 0, -Jxz], [0, Jy, 0], [-Jxz, 0, Jz]]. JSBSim's ``inertia/ixz-slugs_ft2`` is the
    tensor's J_13 itself (FGMassBalance), so Jxz = -ixz. The Aerosonde: 0.824, 1.135, 1.759,
    0.120 (its aircraft file, from Beard & McLain 2012)."""
    from .airframe import SLUG_FT2
    ixx, iyy, izz, ixz = (float(fdm[f"inertia/{k}-slugs_ft2"]) * SLUG_FT2
                          for k in ("ixx", "iyy", "izz", "ixz"))
    return ixx, iyy, izz, -ixz


def linearise(af: Airframe, airspeed_m_s: float | None = None, altitude_m: float | None = None,
              fdm=None, check: bool = True) -> LateralModel:
    """Trim ``af`` level at ``airspeed_m_s`` (default: cruise) and linearise its lateral axis
    (finite differences, see the module docstring). With ``check`` the model must pass
    :func:`check_design`. Raises TrimError / LinearisationError (one line)."""
    if fdm is None:
        fdm, _ = load_fdm(af, 1.0 / 120.0)
    maps = surface_maps(fdm, af.name)
    tp = trim(af, airspeed_m_s, altitude_m, fdm=fdm, maps=maps)
    A, B = lateral_derivatives(fdm, tp, maps)
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise LinearisationError(f"airframe {af.name}: the lateral linearisation at "
                                 f"{tp.airspeed_m_s:g} m/s is not finite")
    J = body_inertia(fdm)
    ok = min(J[:3]) > 0 and J[0] * J[2] > J[3] ** 2 and all(map(math.isfinite, J))
    model = LateralModel(af.name, tp, A, B, "finite-differences", J if ok else ())
    if check:
        check_design(model)
    return model


def check_design(m: LateralModel, C: np.ndarray | None = None) -> None:
    """Refuse (LinearisationError) a model not controllable from [aileron, rudder] or not
    observable through C (default I: all five states measured); python-control's ``ctrb`` /
    ``obsv`` with a rank tolerance of 1e-9 of the largest singular value."""
    import control
    A, B = m.A, m.B
    C = np.eye(A.shape[0]) if C is None else np.asarray(C, float)
    at = f"airframe {m.airframe}: the lateral linearisation at {m.trim.airspeed_m_s:g} m/s"
    for what, M in (("controllable from [aileron, rudder]", control.ctrb(A, B)),
                    ("observable with C = I" if C.shape[0] == A.shape[0] and np.allclose(
                        C, np.eye(A.shape[0])) else "observable", control.obsv(A, C))):
        sv = np.linalg.svd(M, compute_uv=False)
        rank = int(np.sum(sv > 1e-9 * sv[0])) if sv.size and sv[0] > 0 else 0
        if rank < A.shape[0]:
            raise LinearisationError(f"{at} is not {what} (rank {rank} of {A.shape[0]})")


def disturbance_matrix(m: LateralModel) -> np.ndarray:
    """E (5, 3) of the JSBSim airframes: where atmospheric turbulence enters the lateral model.

    JSBSim's aerodynamics see the air-relative velocities and rates: v_air = v - v_g,
    p_air = p - p_g, r_air = r - r_g (MIL-F-8785C Dryden gusts, FGWinds). With the state's v
    air-relative (the measured sideslip, beta = v / V) and p, r, phi, psi inertial:

    * column 0, the side gust: vdot_air = ... - vdot_g, so E[:, 0] = e_v with n1_0 = -vdot_g
      (m/s^2);
    * column 1, the roll gust: the aerodynamic moments of p_air, E[:, 1] = [A_vp - w*, A_pp,
      A_rp, 0, 0] (the roll-rate derivatives of A without the kinematic w* of vdot) with
      n1_1 = -p_g (rad/s);
    * column 2, the yaw gust: E[:, 2] = [A_vr + u*, A_pr, A_rr, 0, 0] (the yaw-rate
      derivatives without the kinematic -u* of vdot) with n1_2 = -r_g (rad/s).

    Measured on the JSBSim Aerosonde in moderate turbulence (one-step equation error of the
    trim model, 0.67 h): outside span of the first two columns the turbulence's residue is
    one direction, 0.999 e_r, the yaw gust.

    The left-EA residual is decoupled from span(E) (``W C E = 0``), so E must not contain a
    surface direction: E = B would blind it to both surfaces' faults; with three columns it
    keeps two channels. The Kalman residual (``observer.residual = "kalman"``, the JSBSim
    default) models the three gusts instead (``[disturbance] bandwidth_rad_s``,
    :func:`dryden_bandwidths`).
    """
    s = m.trim.state
    E = np.zeros((5, 3))
    E[0, 0] = 1.0
    E[0, 1] = m.A[0, 1] - s.w_m_s
    E[1, 1] = m.A[1, 1]
    E[2, 1] = m.A[2, 1]
    E[0, 2] = m.A[0, 2] + s.u_m_s
    E[1, 2] = m.A[1, 2]
    E[2, 2] = m.A[2, 2]
    return E


# MIL-F-8785C reference intensities, wind at 20 ft AGL in ft/s (as aerosonde.jsbsim_plant)
_W20_FPS = {"none": 0.0, "light": 25.0, "moderate": 50.0, "severe": 75.0}
# The turbulence a JSBSim design expects unless [disturbance] preset names another: the Kalman
# residual holds in it (measured, Aerosonde and c172p moderate + 5 m/s crosswind, dispersed:
# 0 false alarms where a design for "light" raised 95-1,500 / h); in calmer air it costs delay
# on the smallest faults (a design for less turbulence finds them sooner).
DEFAULT_TURBULENCE = "moderate"


def dryden_psd(level: str, airspeed_m_s: float, altitude_m: float, span_m: float
               ) -> tuple[float, float, float]:
    """Intensities q (white noise of autocorrelation q delta(tau), unit^2 s, as
    ``[disturbance] psd``) of the three columns of :func:`disturbance_matrix` for MIL-F-8785C
    turbulence ``level`` at low altitude (JSBSim's FGWinds formulas, h in ft clipped to
    [10, 1000]). The milspec gives one-sided spectra Phi(omega) (integral over omega > 0 =
    variance); white noise of intensity q has Phi = q / pi:

        sigma_w = 0.1 W20,   sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4,
        L_v = h / (0.177 + 0.000823 h)^1.2,   L_w = h
        side gust  Phi_v = sigma_v^2 L_v / (pi V) (1 + 3 (L_v w / V)^2) / (1 + (L_v w / V)^2)^2
                   -> vdot_g: Phi = 3 sigma_v^2 V / (pi L_v) above V / L_v,
                      q_v = 3 sigma_v^2 V / L_v
        roll gust  Phi_p = sigma_w^2 0.8 / (V L_w) (pi L_w / (4 b))^(1/3) / (1 + (4 b w / (pi V))^2)
                   -> q_p = pi Phi_p(0), low-passed at pi V / (4 b)
        yaw gust   r_g = (s / V) v_g / (1 + 3 b s / (pi V)): vdot_g / V low-passed at pi V / (3 b),
                   q_r = q_v / V^2

    (a previous version took Phi for q, 4 pi and pi too small: measured on the JSBSim Aerosonde,
    moderate, the side gust's one-step variance is 9-13 times and the roll gust's 2-3 times
    those.) The bandwidths are :func:`dryden_bandwidths`."""
    w20 = _W20_FPS[level]
    V = airspeed_m_s / 0.3048
    h = min(max(altitude_m / 0.3048, 10.0), 1000.0)
    b = span_m / 0.3048
    sw = 0.1 * w20
    k = 0.177 + 0.000823 * h
    sv = sw / k ** 0.4
    Lv = h / k ** 1.2
    q_v = 3.0 * sv ** 2 * V / Lv * 0.3048 ** 2                          # (m/s^2)^2 s
    q_p = math.pi * sw ** 2 * 0.8 / (V * h) * (math.pi * h / (4.0 * b)) ** (1.0 / 3.0)
    q_r = q_v / airspeed_m_s ** 2                                        # (rad/s)^2 s
    return float(q_v), float(q_p), float(q_r)


def dryden_bandwidths(airspeed_m_s: float, span_m: float) -> tuple[float, float, float]:
    """Shaping-filter bandwidths (rad/s) of the three columns of :func:`disturbance_matrix`:
    the side gust's vdot_g is white (0), the roll gust p_g is low-passed at pi V / (4 b), the
    yaw gust r_g at pi V / (3 b) (MIL-F-8785C Dryden, :func:`dryden_psd`)."""
    V, b = float(airspeed_m_s), float(span_m)
    return 0.0, math.pi * V / (4.0 * b), math.pi * V / (3.0 * b)


# the rate gusts' high-pass corner in units of the Dryden corner V / L (``rate_gusts``)
RATE_GUST_HIGHPASS = 0.4
# with rate gusts, the low-passed white roll gust kept beside them at this fraction of
# dryden_psd's intensity (airframe_config: a fourth column of E, the roll gust's direction):
# without it the dispersed plant's slow model error shows in the roll-rate innovations --
# measured, ftc-eval robustness --quick --rates 100 --hours 0.5 --jobs 1 --case
# aerosonde-moderate-dispersion-0.1: 5 false alarms in 0.5 h without, 1 with 0.1, as the
# low-pass model's 1 on the same rows; it costs the design's own delays in moderate air
# 130 / 1220 -> 230 / 1300 ms (0.05 rad step / 0.05 rad/s drift;
# docs/results/detection.md "The JSBSim design's gust model")
ROLL_GUST_DC = 0.1


def rate_gusts(level: str, airspeed_m_s: float, altitude_m: float, span_m: float
               ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(psd, highpass_rad_s) of the three columns of :func:`disturbance_matrix` as JSBSim's
    turbulence moves the aircraft flown by the ``ftc-eval robustness`` cases: the roll and yaw
    gusts as *rate* gusts (``[disturbance] highpass_rad_s``, ``observer.augment_gusts``).

    JSBSim's MIL-F-8785C model (FGWinds, ttMilspec: the MIL-STD-1797A discrete forms of Yeager
    1998) draws first-order velocity gusts xi_u (corner V / L_u), xi_v (2 V / L_u), xi_w
    (2 V / L_w) in axes along the steady wind's azimuth psi_w, the roll gust xi_p (its own,
    low-pass), and the rates xi_q = (s / V) xi_w / (1 + 4 b s / (pi V)), xi_r = (s / V) xi_v
    / (1 + 3 b s / (pi V)); then it rotates (xi_p, xi_q) by psi_w as a horizontal vector. So
    the rotary gusts an aircraft feels depend on its heading against the wind. The cases fly
    north in a wind from the west (psi_w = 90 deg): body p_g = xi_q, the rate of the vertical
    gust, and r_g = xi_r, the rate of the gust along the body x axis (xi_v) -- measured on the
    Aerosonde, 55 s each (``python -m aerosonde.gust_axes``): corr(r_g, d xi_v / dt) 0.40,
    corr(r_g, d v_g / dt) 0.005 (with the wind along the heading: 0.38 with the side gust's
    rate, and p_g = xi_p, std 0.16 instead of 0.11 rad/s). Neither rotary gust is then seen in
    the lateral measurements (unlike the milspec's r_g from the side gust, which sideslip
    measures), and neither has power at zero
    frequency (unlike :func:`dryden_psd`'s low-passed white roll and yaw gusts, which explain
    a slow aileron drift):

        roll: psd_p = 2 sigma_w^2 (2 V / L_w) / V^2, high-pass at h_p, low-pass pi V / (4 b)
        yaw:  psd_r = 2 sigma_u^2 (2 V / L_u) / V^2, high-pass at h_r, low-pass pi V / (3 b)

    psd: the flat band of the rate of a first-order gust of variance sigma^2 and corner
    2 V / L. The high-pass corners h = :data:`RATE_GUST_HIGHPASS` V / L, a fifth of JSBSim's
    2 V / L, leave room for the slow part of what the model misses (measured by replaying
    recorded no-fault flights, 4 rows x 450 s, seed 11, through the designs: at 2 V / L the
    roll innovations' 3 s means had 1.6 times the white std in moderate air and the step GLR
    and SPRT alarmed 8 + 13 times on the dispersed plant; at 0.4 V / L 0.86 and 1.24 times,
    1 GLR alarm on the dispersed plant as the low-pass model's 1, 0 in moderate air; the
    design's own delays 120 / 1180 -> 130 / 1220 ms). The side gust is :func:`dryden_psd`'s
    (white vdot_g). Flying along the wind the roll gust is stronger and low-pass (xi_p): a
    design for that heading must model it (not done: every case flies across the wind)."""
    w20 = _W20_FPS[level]
    V = airspeed_m_s / 0.3048
    h = min(max(altitude_m / 0.3048, 10.0), 1000.0)
    sw = 0.1 * w20
    k = 0.177 + 0.000823 * h
    su = sw / k ** 0.4
    Lu = h / k ** 1.2
    Lw = h
    q_v = dryden_psd(level, airspeed_m_s, altitude_m, span_m)[0]
    q_p = 2.0 * sw ** 2 * (2.0 * V / Lw) / V ** 2
    q_r = 2.0 * su ** 2 * (2.0 * V / Lu) / V ** 2
    hp = RATE_GUST_HIGHPASS
    return (float(q_v), float(q_p), float(q_r)), (0.0, float(hp * V / Lw), float(hp * V / Lu))


def turn_yaw_gust(roll_psd: float, bank_rad: float) -> float:
    """Intensity ((rad/s)^2 s) of the yaw gust a turn at ``bank_rad`` adds to the level one
    (``[tracking] turn_gust_bank_rad``; 0 = the level design):

        q_rt = sin^2(bank) q_p                                                ((rad/s)^2 s)

    with ``roll_psd`` = q_p, :func:`dryden_psd`'s low-passed white roll gust. JSBSim's rotary
    turbulence (FGWinds, ttMilspec) is a vector in the local frame: the roll and pitch gusts
    (xi_p, xi_q) a horizontal vector along the wind's azimuth, the yaw gust xi_r about the
    vertical, turned into body axes by the attitude (Tl2b). With theta ~ 0 the body yaw rate
    then sees

        r_g = cos(phi) xi_r + sin(phi) (sin(psi - psi_w) xi_p - cos(psi - psi_w) xi_q)

    level xi_r only; banked, sin(phi) of the horizontal rotary gust across the heading, which
    the level design does not expect: across the wind (the ``ftc-eval robustness`` cases,
    psi - psi_w = -+90 deg) that is xi_p, the milspec's own low-pass roll gust (q_p, corner
    pi V / (4 b)). The design is time-invariant, so this share is expected at every attitude:
    :func:`airframe_config` adds it in the yaw gust's direction of E as low-passed white noise
    (folded into the low-pass yaw gust with ``[disturbance] rotary_gusts = "lowpass"``, a
    column of its own at the roll gust's corner with ``"rate"``, whose yaw gust has no power
    at zero frequency). Measured on the branch that first had it (replayed turns-moderate
    flights, ``python tests/test_turns_jsbsim.py --glr-stats``): the rudder step GLR's
    whitened statistic had std 1.34 in sustained turns (1.10 level; N(0, 1) if the model
    held) and raised most false alarms left in the turn cases; with the term at 30 deg, 1.00
    (0.87 level). The price: the larger yaw gust also explains part of an aileron fault's roll
    (its column carries the roll due to yaw rate), so small aileron faults are found later in
    level flight (README "Reference tracking (measured)")."""
    return float(math.sin(float(bank_rad)) ** 2 * float(roll_psd))


# White model error the Kalman residual of a JSBSim airframe expects on top of the gusts, per
# state derivative ([robust] process_psd, (unit/s)^2 s): the Euler kinematics phi' and psi' of
# the trim linearisation miss the nonlinear and pitch-coupled terms (q sin phi tan theta,
# theta's excursions). Measured on the JSBSim Aerosonde, moderate + 5 m/s crosswind: without
# them the phi and psi innovations had std 1.075 and 1.028 and raised the remaining alarms.
KINEMATIC_PSD = (0.0, 0.0, 0.0, 1.0e-4, 1.0e-5)


def _fmt_matrix(M: np.ndarray) -> str:
    rows = ",\n".join("  [" + ", ".join(f"{v:.10g}" for v in row) + "]" for row in M)
    return "[\n" + rows + ",\n]"


def model_toml(m: LateralModel) -> str:
    """The ``[model]`` section (A, B, C, E, initial_state) of ``m``, as TOML text with comments
    naming the airframe, trim point, method and poles. C = diag(1/V, 1, 1, 1, 1) measures
    beta = v / V (rad) as the service expects (config/default.toml: y = [beta, p, r, phi, psi]);
    E the side and roll gusts (the first two columns of :func:`disturbance_matrix`: a linear
    airframe file designs the left-EA residual with the configuration's two-column presets)."""
    tp = m.trim
    V = tp.airspeed_m_s
    C = np.eye(5)
    C[0, 0] = 1.0 / V
    E = disturbance_matrix(m)[:, :2]    # the left-EA design of a linear airframe file, with
    #                                    the configuration's two-column [disturbance] presets
    poles = ", ".join(f"{z.real:.4g}{z.imag:+.4g}j" if abs(z.imag) > 1e-9 else f"{z.real:.4g}"
                      for z in sorted(m.poles, key=lambda z: (z.real, z.imag)))
    lines = [
        f"# Lateral trim linearisation of airframe {m.airframe} ({m.method}), generated by",
        "# aerosonde.linearise.model_toml.",
        f"# Trim: level flight at {V:g} m/s, {tp.altitude_m:g} m; alpha = theta = "
        f"{tp.alpha_rad:.5f} rad, elevator {tp.elevator_rad:.5f} rad, throttle "
        f"{tp.throttle_norm:.4f}, aileron {tp.aileron_rad:.5f} rad, rudder "
        f"{tp.rudder_rad:.5f} rad.",
        "# Longitudinal autopilot loops frozen (elevator, throttle held at trim).",
        f"# Poles of A: {poles}",
        "# state  x = [v (m/s), p (rad/s), r (rad/s), phi (rad), psi (rad)]",
        "# input  u = [delta_a, delta_r] (rad, from trim; positive aileron rolls right)",
        f"# output y = [beta (rad), p, r, phi, psi]   (beta = v / V, V = {V:g} m/s)",
        "# E = [side gust e_v, roll gust (p derivatives)]: turbulence as JSBSim's aerodynamics see",
        "# it (air-relative v and p); the left-EA residual is decoupled from it",
        "# (aerosonde.linearise; the JSBSim design adds the yaw gust and models all three).",
        "[model]",
        f"A = {_fmt_matrix(m.A)}",
        f"B = {_fmt_matrix(m.B)}",
        f"C = {_fmt_matrix(C)}",
        f"E = {_fmt_matrix(E)}",
        "initial_state = [0.0, 0.0, 0.0, 0.0, 0.0]",
        "# body inertias [Jx, Jy, Jz, Jxz] kg m^2 (aerosonde.linearise.body_inertia)",
        "inertia_kg_m2 = [" + ", ".join(f"{v:.6g}" for v in m.inertia_kg_m2) + "]",
        "",
    ]
    return "\n".join(lines)


# ------------------------------------------------------------------------------ reference
@dataclass(frozen=True)
class BMAircraft:
    """Beard & McLain's Aerosonde, SI (ref. randybeard/mavsim_public aerosonde_parameters.py):
    mass kg, inertias kg m^2, S m^2, b m, and the lateral coefficients (per rad)."""
    mass_kg: float = 11.0
    Jx: float = 0.8244
    Jy: float = 1.135
    Jz: float = 1.759
    Jxz: float = 0.1204
    S: float = 0.55
    b: float = 2.8956
    C_Y_beta: float = -0.98
    C_Y_p: float = 0.0
    C_Y_r: float = 0.0
    C_Y_da: float = 0.075
    C_Y_dr: float = 0.19
    C_l_beta: float = -0.13
    C_l_p: float = -0.51
    C_l_r: float = 0.25
    C_l_da: float = 0.17
    C_l_dr: float = 0.0024
    C_n_beta: float = 0.073
    C_n_p: float = 0.069
    C_n_r: float = -0.095
    C_n_da: float = -0.011
    C_n_dr: float = -0.069


def beard_mclain_lateral(rho: float, u: float, w: float, theta: float,
                         ac: BMAircraft = BMAircraft(), g: float = G0,
                         C_D: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Beard & McLain's analytic lateral model (2012, table 5.1) about wings-level flight with
    v* = p* = q* = r* = phi* = 0, beta* = 0 and zero trim deflections, state [v, p, r, phi, psi]:

        Y_v = rho S C_Y_beta sqrt(u*^2 + w*^2) / (2 m)     Y_p = w* + rho V S b C_Y_p / (4 m)
        Y_r = -u* + rho V S b C_Y_r / (4 m)                Y_da = rho V^2 S C_Y_da / (2 m)
        L_v = rho S b C_p_beta sqrt(u^2 + w^2) / 2         L_p = rho V S b^2 C_p_p / 4 ...
        N_* likewise with C_r_*;  C_p_x = G3 C_l_x + G4 C_n_x,  C_r_x = G4 C_l_x + G8 C_n_x,
        G = Jx Jz - Jxz^2, G3 = Jz / G, G4 = Jxz / G, G8 = Jx / G   (ch. 3, p. 36)
        phi row [0, 1, tan theta*, 0, 0],  psi row [0, 0, sec theta*, 0, 0],
        vdot_phi = g cos theta*

    ``rho`` kg/m^3, ``u``, ``w`` m/s, ``theta`` rad. With ``C_D`` given, Y_v also gets the
    body-y component of a drag evaluated in wind axes (as JSBSim does), -rho S V C_D / (2 m).
    """
    m, S, b = ac.mass_kg, ac.S, ac.b
    V = math.sqrt(u * u + w * w)
    G = ac.Jx * ac.Jz - ac.Jxz ** 2
    G3, G4, G8 = ac.Jz / G, ac.Jxz / G, ac.Jx / G

    def cp(cl, cn):
        return G3 * cl + G4 * cn

    def cr(cl, cn):
        return G4 * cl + G8 * cn
    Yv = rho * S * ac.C_Y_beta * V / (2 * m)
    if C_D is not None:
        Yv += -rho * S * V * C_D / (2 * m)
    Yp = w + rho * V * S * b * ac.C_Y_p / (4 * m)
    Yr = -u + rho * V * S * b * ac.C_Y_r / (4 * m)
    Lv = rho * S * b * cp(ac.C_l_beta, ac.C_n_beta) * V / 2
    Lp = rho * V * S * b * b * cp(ac.C_l_p, ac.C_n_p) / 4
    Lr = rho * V * S * b * b * cp(ac.C_l_r, ac.C_n_r) / 4
    Nv = rho * S * b * cr(ac.C_l_beta, ac.C_n_beta) * V / 2
    Np = rho * V * S * b * b * cr(ac.C_l_p, ac.C_n_p) / 4
    Nr = rho * V * S * b * b * cr(ac.C_l_r, ac.C_n_r) / 4
    q = rho * V * V * S / 2
    A = np.array([
        [Yv, Yp, Yr, g * math.cos(theta), 0.0],
        [Lv, Lp, Lr, 0.0, 0.0],
        [Nv, Np, Nr, 0.0, 0.0],
        [0.0, 1.0, math.tan(theta), 0.0, 0.0],
        [0.0, 0.0, 1.0 / math.cos(theta), 0.0, 0.0],
    ])
    B = np.array([
        [q * ac.C_Y_da / m, q * ac.C_Y_dr / m],
        [q * b * cp(ac.C_l_da, ac.C_n_da), q * b * cp(ac.C_l_dr, ac.C_n_dr)],
        [q * b * cr(ac.C_l_da, ac.C_n_da), q * b * cr(ac.C_l_dr, ac.C_n_dr)],
        [0.0, 0.0],
        [0.0, 0.0],
    ])
    return A, B


# ------------------------------------------------------------------------------ design config
@dataclass(frozen=True)
class AirframeConfig:
    """The configuration the service designs on for one airframe (:func:`airframe_config`).

    ``cfg`` the configuration with every airframe-dependent key replaced, ``limits_rad`` the
    command normalisation (aileron, rudder; :func:`aerosonde.airframe.command_limits_rad`, the
    simulator's), ``model`` the linearisation (None for linear airframes), ``line`` one log
    line describing it, ``seconds`` the wall time taken (trim + linearisation + checks)."""
    cfg: config.Config
    limits_rad: tuple[float, float]
    model: LateralModel | None
    line: str
    seconds: float


def airframe_config(cfg, airframe, airspeed_m_s: float | None = None) -> AirframeConfig:
    """``cfg`` for the design on ``airframe`` (name or :class:`Airframe`).

    * ``thesis``: ``cfg`` itself (today's design, bit-identical); a TOML ``[model]`` airframe:
      its model laid over ``cfg`` (:func:`aerosonde.airframe.linear_airframe_config`).
    * JSBSim airframes: the level trim at ``airspeed_m_s`` (None: cruise, as the simulator flies)
      is linearised (:func:`linearise`, refused when not controllable / observable) and replaces
      what depends on the aircraft:

      - ``[model]``: A, B of the linearisation, C = diag(1/V, 1, 1, 1, 1) (y = [beta, p, r, phi,
        psi]), E the side, roll and yaw gusts (:func:`disturbance_matrix`), D none, x0 = 0;
      - ``[actuators] limit_rad``: min(configured, the FCS travel from trim), the simulator's
        command normalisation (:func:`~aerosonde.airframe.command_limits_rad`);
      - ``[disturbance]``: presets ``none``, ``light``, ``moderate``, ``severe`` (Dryden,
        :func:`dryden_psd` at the trim airspeed, altitude and the aircraft's span) and
        ``default`` = ``DEFAULT_TURBULENCE`` (moderate), in E's units; the configured preset
        must be one of them; ``bandwidth_rad_s`` the gusts' (:func:`dryden_bandwidths`);
        the yaw gust grown by a turn's share at ``[tracking] turn_gust_bank_rad``
        (:func:`turn_yaw_gust`; 0 = the level design);
      - ``[observer] residual = "kalman"`` and ``[robust]`` = ``process_psd`` =
        :data:`KINEMATIC_PSD` and the configured ``kalman_bound[_glr]`` only: the detector
        models the turbulence of the preset (issue 12).

      What stays: sensor noise (a property of the sensors, the simulator draws the same),
      observer poles, SPRT, isolation, LQR Bryson weights, Kalman fault-state intensities,
      MMST (all in the lateral state's units, the same for every aircraft); a design that does
      not close with them is refused by ``design`` naming the key.

    Raises :class:`AirframeError` (TrimError, LinearisationError; one line naming the airframe
    and cause); a configured disturbance preset the airframe does not define is one too.
    """
    import dataclasses
    import time

    import config

    from .airframe import command_limits_rad, linear_airframe_config, resolve
    t0 = time.perf_counter()
    af = resolve(airframe) if isinstance(airframe, str) else airframe
    if not af.is_jsbsim:
        c = linear_airframe_config(cfg, af)
        lim = tuple(float(v) for v in c.actuators.limit_rad)
        return AirframeConfig(c, (lim[0], lim[1]), None, f"airframe {af.name} (linear model)",
                              time.perf_counter() - t0)
    fdm, _ = load_fdm(af, 1.0 / 120.0)
    m = linearise(af, airspeed_m_s, fdm=fdm)
    maps = surface_maps(fdm, af.name)
    lim = command_limits_rad(af, cfg.actuators.limit_rad, trim=m.trim, maps=maps)
    tp = m.trim
    span_m = float(fdm["metrics/bw-ft"]) * 0.3048
    # the roll and yaw gusts: low-passed white noise, or rate gusts
    # (docs/results/detection.md "The JSBSim design's gust model"); with rate gusts and
    # ROLL_GUST_DC > 0 a fourth column, the roll
    # gust's direction again, low-passed white at that fraction of dryden_psd's intensity.
    # A turn's yaw gust (turn_yaw_gust, [tracking] turn_gust_bank_rad > 0): low-passed white
    # in the yaw gust's direction, folded into the low-pass yaw gust, or with rate gusts a
    # last column of its own at the roll gust's corner
    rate = cfg.disturbance.rotary_gusts == "rate"
    bank = float(cfg.tracking.turn_gust_bank_rad)
    E0 = disturbance_matrix(m)
    E_gust = E0
    bw: tuple[float, ...] = dryden_bandwidths(tp.airspeed_m_s, span_m)
    hpass: tuple[float, ...] = ()
    psds: dict[str, tuple[float, ...]] = {}
    for lvl in _W20_FPS:
        low = dryden_psd(lvl, tp.airspeed_m_s, tp.altitude_m, span_m)
        turn = turn_yaw_gust(low[1], bank)
        if rate:
            psd_r, hpass = rate_gusts(lvl, tp.airspeed_m_s, tp.altitude_m, span_m)
            psds[lvl] = (psd_r + ((ROLL_GUST_DC * low[1],) if ROLL_GUST_DC > 0 else ())
                         + ((turn,) if bank > 0 else ()))
        else:
            psds[lvl] = (low[0], low[1], low[2] + turn)
    if rate and ROLL_GUST_DC > 0:
        E_gust = np.hstack([E_gust, E0[:, 1:2]])
        bw, hpass = bw + (bw[1],), hpass + (0.0,)
    if rate and bank > 0:
        E_gust = np.hstack([E_gust, E0[:, 2:3]])
        bw, hpass = bw + (bw[1],), hpass + (0.0,)
    presets = {lvl: config.DisturbancePreset(psd=v) for lvl, v in psds.items()}
    presets["default"] = presets[DEFAULT_TURBULENCE]
    preset = cfg.disturbance.preset
    if preset not in presets:
        raise AirframeError(f"airframe {af.name}: config key disturbance.preset {preset!r} is "
                            f"not defined for a JSBSim airframe (known: {', '.join(presets)})")
    C = np.eye(5)
    C[0, 0] = 1.0 / tp.airspeed_m_s
    def tup(M):
        return tuple(tuple(float(v) for v in row) for row in np.asarray(M))
    model = config.ModelConfig(A=tup(m.A), B=tup(m.B), C=tup(C), E=tup(E_gust),
                               D=None, initial_state=(0.0,) * 5,
                               inertia_kg_m2=tuple(float(v) for v in m.inertia_kg_m2))
    try:
        new = cfg.replace(model=model,
                          actuators=dataclasses.replace(cfg.actuators, limit_rad=tuple(lim)),
                          disturbance=config.DisturbanceConfig(
                              preset=preset, presets=presets,
                              bandwidth_rad_s=bw, highpass_rad_s=hpass,
                              rotary_gusts=cfg.disturbance.rotary_gusts,
                              **{f.name: getattr(cfg.disturbance, f.name)
                                 for f in dataclasses.fields(cfg.disturbance)
                                 if f.name.startswith("schedule")}),
                          # the detector models the turbulence (issue 12): the Kalman residual
                          # on the model augmented with the Dryden gust states of the
                          # configured preset, plus the kinematic model error; [robust]'s
                          # bound and second noise model (tuned on the thesis model) are off
                          observer=dataclasses.replace(cfg.observer, residual="kalman"),
                          robust=config.RobustConfig(
                              process_psd=KINEMATIC_PSD,
                              kalman_bound=cfg.robust.kalman_bound,
                              kalman_bound_glr=cfg.robust.kalman_bound_glr))
    except config.ConfigError as exc:
        raise AirframeError(f"airframe {af.name}: {exc}") from None
    new = dataclasses.replace(new, source=f"{cfg.source} + airframe {af.name}")
    line = (f"airframe {af.name}: designing on its lateral trim linearisation at "
            f"{tp.airspeed_m_s:g} m/s, {tp.altitude_m:g} m (poles "
            + ", ".join(f"{z.real:.3g}{z.imag:+.3g}j" if abs(z.imag) > 1e-9 else f"{z.real:.3g}"
                        for z in sorted(m.poles, key=lambda z: (z.real, z.imag)))
            + f"), command limits {lim[0]:.4f}, {lim[1]:.4f} rad")
    return AirframeConfig(new, (float(lim[0]), float(lim[1])), m, line, time.perf_counter() - t0)
