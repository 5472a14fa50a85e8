"""Straight and level trim of a JSBSim airframe, by our own Newton-type solve.

JSBSim's built-in trim (``simulation/do_simple_trim``) is known to fail on small electric models,
so the trim here is a root find on the aircraft's own accelerations: the aircraft is *held* (every
evaluation re-initialises it at the candidate state, ``run_ic``, engines driven to their steady
state, the models evaluated with integration suspended) and ``scipy.optimize.least_squares``
zeroes the six body accelerations

    r(x) = [udot, vdot, wdot (m/s^2), pdot, qdot, rdot (rad/s^2)]

over the six unknowns x = [alpha, elevator, throttle, beta, aileron, rudder] (rad; normalised
JSBSim commands in [-1, 1], throttle in [0, 1]) at the given airspeed V and altitude h, with wings
level (phi = 0), heading north (psi = 0), no rotation (p = q = r = 0) and a level flight path
(theta = alpha, so hdot = V cos(beta) sin(theta - alpha) = 0). Symmetric aircraft (the Aerosonde)
trim with beta = aileron = rudder = 0; propeller aircraft (the c172p) need the lateral unknowns
for torque and p-factor. JSBSim's Earth rotates (WGS84): the Coriolis acceleration 2 Omega V
(about 3e-3 m/s^2 at 25 m/s) is balanced by a sideslip and aileron of order 1e-4 rad.

When no zero exists within the bounds (airspeed below stall, throttle or elevator saturated) the
solve stops at a bound with a residual; :class:`TrimError` then names the airframe, the airspeed
and the cause (which unknowns sit at their limits, the residual accelerations).

A flight state (:class:`FlightState`) is also how the linearisation (``aerosonde.linearise``) and
the plant (``aerosonde.jsbsim_plant``) put the aircraft at a point: :func:`hold_at`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .airframe import FT, Airframe, AirframeError, SurfaceMap, load_fdm

__all__ = ["TrimError", "TrimPoint", "FlightState", "Controls", "trim", "hold_at", "derivatives",
           "surface_maps", "HOME_LAT_DEG", "HOME_LON_DEG", "RESIDUAL_TOL"]

HOME_LAT_DEG = 47.397742     # fixed home (PX4 SITL's default home), geodetic latitude, deg
HOME_LON_DEG = 8.545594      # longitude, deg; terrain at sea level
RESIDUAL_TOL = (1e-3, 1e-3)  # trimmed when |linear acc| < 1e-3 m/s^2 and |angular| < 1e-3 rad/s^2

ALPHA_BOUNDS_RAD = (-0.3, 0.6)     # search range of alpha (covers the Aerosonde's stall, 0.47)
BETA_BOUNDS_RAD = (-0.3, 0.3)


class TrimError(AirframeError):
    """``airframe X does not trim at V m/s: <why>`` (one line)."""


@dataclass(frozen=True)
class Controls:
    """JSBSim commands: surfaces normalised to [-1, 1], throttle in [0, 1]."""
    elevator_norm: float = 0.0
    aileron_norm: float = 0.0
    rudder_norm: float = 0.0
    throttle_norm: float = 0.0


@dataclass(frozen=True)
class FlightState:
    """A rigid-body state in JSBSim's terms, SI units: body velocities u, v, w (m/s, with respect
    to the air: no wind while held), body rates p, q, r (rad/s), Euler angles phi, theta, psi
    (rad), altitude h (m above the sea-level terrain), and the position of the home."""
    u_m_s: float
    v_m_s: float
    w_m_s: float
    p_rad_s: float = 0.0
    q_rad_s: float = 0.0
    r_rad_s: float = 0.0
    phi_rad: float = 0.0
    theta_rad: float = 0.0
    psi_rad: float = 0.0
    altitude_m: float = 100.0
    lat_deg: float = HOME_LAT_DEG
    lon_deg: float = HOME_LON_DEG


@dataclass(frozen=True)
class TrimPoint:
    """A level-flight trim: the state held and the controls that hold it.

    ``residual`` are the body accelerations left at the solution, [udot, vdot, wdot] m/s^2 and
    [pdot, qdot, rdot] rad/s^2. ``aileron_rad`` / ``rudder_rad`` / ``elevator_rad`` are the trim
    deflections (the plant's lateral inputs are deflections *from* these).
    """
    airframe: str
    airspeed_m_s: float
    altitude_m: float
    alpha_rad: float
    beta_rad: float
    state: FlightState
    controls: Controls
    elevator_rad: float
    aileron_rad: float
    rudder_rad: float
    residual: tuple[float, ...]

    @property
    def theta_rad(self) -> float:
        return self.state.theta_rad

    @property
    def throttle_norm(self) -> float:
        return self.controls.throttle_norm


def surface_maps(fdm, airframe: str) -> dict[str, SurfaceMap]:
    """{"aileron", "rudder", "elevator"}: the rad <-> command maps of the loaded FCS."""
    return {
        "aileron": SurfaceMap.measure(fdm, "fcs/aileron-cmd-norm", "fcs/left-aileron-pos-rad",
                                      airframe),
        "rudder": SurfaceMap.measure(fdm, "fcs/rudder-cmd-norm", "fcs/rudder-pos-rad", airframe),
        "elevator": SurfaceMap.measure(fdm, "fcs/elevator-cmd-norm", "fcs/elevator-pos-rad",
                                       airframe),
    }


def _set_controls(fdm, c: Controls) -> None:
    fdm["fcs/elevator-cmd-norm"] = c.elevator_norm
    fdm["fcs/aileron-cmd-norm"] = c.aileron_norm
    fdm["fcs/rudder-cmd-norm"] = c.rudder_norm
    fdm["fcs/throttle-cmd-norm"] = c.throttle_norm


def hold_at(fdm, s: FlightState, c: Controls) -> None:
    """Initialise ``fdm`` at state ``s`` with controls ``c``: engines running and at their steady
    state, every model evaluated (accelerations current), time not advanced."""
    fdm["ic/terrain-elevation-ft"] = 0.0
    fdm["ic/lat-geod-deg"] = s.lat_deg
    fdm["ic/long-gc-deg"] = s.lon_deg
    fdm["ic/h-sl-ft"] = s.altitude_m / FT
    # angles first: the body velocities are then taken in the body frame they define
    fdm["ic/phi-rad"] = s.phi_rad
    fdm["ic/theta-rad"] = s.theta_rad
    fdm["ic/psi-true-rad"] = s.psi_rad
    fdm["ic/u-fps"] = s.u_m_s / FT
    fdm["ic/v-fps"] = s.v_m_s / FT
    fdm["ic/w-fps"] = s.w_m_s / FT
    fdm["ic/p-rad_sec"] = s.p_rad_s
    fdm["ic/q-rad_sec"] = s.q_rad_s
    fdm["ic/r-rad_sec"] = s.r_rad_s
    _set_controls(fdm, c)
    fdm["propulsion/set-running"] = -1
    fdm.run_ic()
    if fdm.get_propulsion().get_num_engines() > 0:
        fdm.get_propulsion().get_steady_state()
        fdm.suspend_integration()
        fdm.run()
        fdm.resume_integration()


def derivatives(fdm) -> np.ndarray:
    """Body accelerations of the held aircraft: [udot, vdot, wdot] m/s^2, [pdot, qdot, rdot]
    rad/s^2 (JSBSim's ``accelerations/*``, body-frame derivatives of the body components)."""
    return np.array([fdm["accelerations/udot-ft_sec2"] * FT,
                     fdm["accelerations/vdot-ft_sec2"] * FT,
                     fdm["accelerations/wdot-ft_sec2"] * FT,
                     fdm["accelerations/pdot-rad_sec2"],
                     fdm["accelerations/qdot-rad_sec2"],
                     fdm["accelerations/rdot-rad_sec2"]])


def _level_state(V: float, h: float, alpha: float, beta: float) -> FlightState:
    cb = math.cos(beta)
    return FlightState(u_m_s=V * math.cos(alpha) * cb, v_m_s=V * math.sin(beta),
                       w_m_s=V * math.sin(alpha) * cb, theta_rad=alpha, altitude_m=h)


def trim(af: Airframe, airspeed_m_s: float | None = None, altitude_m: float | None = None,
         fdm=None, maps: dict[str, SurfaceMap] | None = None) -> TrimPoint:
    """Trim ``af`` in straight and level flight at ``airspeed_m_s`` (default: its cruise) and
    ``altitude_m`` (default: its own). ``fdm`` (a loaded FGFDMExec of ``af``; one is built when
    None) is left initialised at the trim. Raises :class:`TrimError` when it does not trim."""
    if fdm is None:
        fdm, _ = load_fdm(af, 1.0 / 120.0)
    V = float(af.default_airspeed_m_s(fdm) if airspeed_m_s is None else airspeed_m_s)
    h = float(af.altitude_m if altitude_m is None else altitude_m)
    if not (V > 0 and math.isfinite(V)):
        raise TrimError(f"airframe {af.name} does not trim at {V:g} m/s: airspeed must be > 0")
    maps = maps or surface_maps(fdm, af.name)

    def unpack(x):
        a, de, dt, b, da, dr = x
        return _level_state(V, h, a, b), Controls(de, da, dr, dt)

    def resid(x):
        s, c = unpack(x)
        hold_at(fdm, s, c)
        return derivatives(fdm)

    lo = np.array([ALPHA_BOUNDS_RAD[0], -1.0, 0.0, BETA_BOUNDS_RAD[0], -1.0, -1.0])
    hi = np.array([ALPHA_BOUNDS_RAD[1], 1.0, 1.0, BETA_BOUNDS_RAD[1], 1.0, 1.0])
    best = None
    for a0, t0 in ((0.05, 0.5), (0.15, 0.8), (0.0, 0.2)):
        x0 = np.array([a0, 0.0, t0, 0.0, 0.0, 0.0])
        sol = least_squares(resid, x0, bounds=(lo, hi), x_scale=[0.05, 0.1, 0.1, 0.02, 0.05, 0.05],
                            xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=400)
        if best is None or sol.cost < best.cost:
            best = sol
        if _converged(sol.fun):
            break
    assert best is not None                       # the loop above ran at least once
    x = best.x
    s, c = unpack(x)
    hold_at(fdm, s, c)
    r = derivatives(fdm)
    if not _converged(r):
        raise TrimError(f"airframe {af.name} does not trim at {V:g} m/s: "
                        f"{_why(x, lo, hi, r, fdm)}")
    alpha, beta = float(x[0]), float(x[3])
    return TrimPoint(airframe=af.name, airspeed_m_s=V, altitude_m=h, alpha_rad=alpha,
                     beta_rad=beta, state=s, controls=c,
                     elevator_rad=maps["elevator"].to_rad(c.elevator_norm),
                     aileron_rad=maps["aileron"].to_rad(c.aileron_norm),
                     rudder_rad=maps["rudder"].to_rad(c.rudder_norm),
                     residual=tuple(float(v) for v in r))


def _converged(r: np.ndarray) -> bool:
    return bool(np.all(np.abs(r[:3]) < RESIDUAL_TOL[0]) and np.all(np.abs(r[3:]) < RESIDUAL_TOL[1]))


_NAMES = ("alpha", "elevator", "throttle", "beta", "aileron", "rudder")


def _why(x, lo, hi, r, fdm) -> str:
    at = []
    for i, nm in enumerate(_NAMES):
        span = hi[i] - lo[i]
        if x[i] >= hi[i] - 1e-6 * span:
            at.append(f"{nm} at its upper limit {hi[i]:g}")
        elif x[i] <= lo[i] + 1e-6 * span:
            at.append(f"{nm} at its lower limit {lo[i]:g}")
    lift_hint = ""
    if x[0] >= hi[0] - 0.05 or (abs(r[2]) > 0.1 and r[2] > 0):
        lift_hint = "not enough lift (below stall speed?); "
    acc = ", ".join(f"{n}={v:.3g}" for n, v in zip(
        ("udot", "vdot", "wdot"), r[:3], strict=True)) + " m/s^2, " + ", ".join(
        f"{n}={v:.3g}" for n, v in zip(("pdot", "qdot", "rdot"), r[3:], strict=True)) + " rad/s^2"
    lim = ("; " + ", ".join(at)) if at else ""
    return f"{lift_hint}no level-flight equilibrium, residual {acc}{lim}"
