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

import numpy as np

from .airframe import Airframe, AirframeError, load_fdm
from .trim import (
    Controls,
    FlightState,
    TrimPoint,
    derivatives,
    hold_at,
    surface_maps,
    trim,
)

__all__ = ["LinearisationError", "LateralModel", "linearise", "lateral_derivatives",
           "check_design", "model_toml", "beard_mclain_lateral", "BMAircraft", "STEPS", "STATE_NAMES", "INPUT_NAMES", "disturbance_matrix"]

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
    inputs [aileron, rudder] (rad, from trim). ``method``: how A, B were obtained."""
    airframe: str
    trim: TrimPoint
    A: np.ndarray
    B: np.ndarray
    method: str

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
    model = LateralModel(af.name, tp, A, B, "finite-differences")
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


def disturbance_matrix(B: np.ndarray) -> np.ndarray:
    """E of the JSBSim airframes: the columns of B (a disturbance enters where an aileron or
    rudder deflection would: a gust rolling / yawing moment in the surfaces' directions). A first
    choice, documented in ``model_toml``; the robust-FDI issue revisits it."""
    return np.array(B, float).copy()


def _fmt_matrix(M: np.ndarray) -> str:
    rows = ",\n".join("  [" + ", ".join(f"{v:.10g}" for v in row) + "]" for row in M)
    return "[\n" + rows + ",\n]"


def model_toml(m: LateralModel) -> str:
    """The ``[model]`` section (A, B, C, E, initial_state) of ``m``, as TOML text with comments
    naming the airframe, trim point, method and poles. C = diag(1/V, 1, 1, 1, 1) measures
    beta = v / V (rad) as the service expects (config/default.toml: y = [beta, p, r, phi, psi]);
    E = B (:func:`disturbance_matrix`)."""
    tp = m.trim
    V = tp.airspeed_m_s
    C = np.eye(5)
    C[0, 0] = 1.0 / V
    E = disturbance_matrix(m.B)
    poles = ", ".join(f"{z.real:.4g}{z.imag:+.4g}j" if abs(z.imag) > 1e-9 else f"{z.real:.4g}"
                      for z in sorted(m.poles, key=lambda z: (z.real, z.imag)))
    lines = [
        f"# Lateral trim linearisation of airframe {m.airframe} ({m.method}), generated by",
        "# aerosonde.linearise.model_toml.",
        f"# Trim: level flight at {V:g} m/s, {tp.altitude_m:g} m; alpha = theta = "
        f"{tp.alpha_rad:.5f} rad, elevator {tp.elevator_rad:.5f} rad, throttle "
        f"{tp.throttle_norm:.4f}, aileron {tp.aileron_rad:.5f} rad, rudder {tp.rudder_rad:.5f} rad.",
        "# Longitudinal autopilot loops frozen (elevator, throttle held at trim).",
        f"# Poles of A: {poles}",
        "# state  x = [v (m/s), p (rad/s), r (rad/s), phi (rad), psi (rad)]",
        "# input  u = [delta_a, delta_r] (rad, from trim; positive aileron rolls right)",
        f"# output y = [beta (rad), p, r, phi, psi]   (beta = v / V, V = {V:g} m/s)",
        "# E = B: a disturbance enters in the directions of the two surfaces (gust rolling and",
        "# yawing moments); a first choice, to be revisited by the robust-FDI work.",
        "[model]",
        f"A = {_fmt_matrix(m.A)}",
        f"B = {_fmt_matrix(m.B)}",
        f"C = {_fmt_matrix(C)}",
        f"E = {_fmt_matrix(E)}",
        "initial_state = [0.0, 0.0, 0.0, 0.0, 0.0]",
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
        phi row [0, 1, tan theta*, 0, 0],  psi row [0, 0, sec theta*, 0, 0],  vdot_phi = g cos theta*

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
