"""One JSBSim aircraft flying at a fixed physics rate, held level by its own autopilot, with the
lateral surfaces (aileron, rudder) commanded from outside.

The simulator's plant for the JSBSim airframes (``aerosonde``, ``jsbsim:MODEL``): the surfaces
model (:class:`aerosonde.surfaces.Surfaces`, faults and limits) sits in front of it and hands it a
deflection per physics sub-step; :meth:`JSBSimPlant.step` flies one sub-step with it held.

* **Trim.** The flown aircraft (dispersed, if asked) is trimmed level at the given airspeed and
  altitude (:func:`aerosonde.trim.trim`) and starts there, heading north, at the fixed home.
* **Lateral inputs** are deflections in rad *from the trim deflections* (zero for the symmetric
  Aerosonde): positive aileron rolls right, positive rudder is trailing edge left (nose left), the
  JSBSim/PX4 convention. Each is converted to JSBSim's normalised command through the FCS's
  measured map (:class:`aerosonde.airframe.SurfaceMap`: ``fcs/aileron-cmd-norm`` ->
  ``fcs/left-aileron-pos-rad``, ``fcs/rudder-cmd-norm`` -> ``fcs/rudder-pos-rad``); the FCS clips
  at the aircraft's own travel (``surface_limits_rad``; the Aerosonde +/- 0.5236 rad, the c172p
  aileron +0.262 / -0.349 rad), so the project's ``[actuators]`` limit should not exceed it.
* **Autopilot** (:class:`Autopilot`, at ``autopilot_rate_hz``): altitude -> pitch attitude ->
  elevator (PI on altitude, PD on attitude) and airspeed -> throttle (PI), the successive loop
  closure of Beard & McLain 2012 ch. 6 with gains computed from the aircraft's own longitudinal
  derivatives at trim (:func:`design_autopilot`), so any airframe is tuned without hand work.
* **Atmosphere.** Turbulence: JSBSim's MIL-F-8785C Dryden model (``atmosphere/turb-type`` = 3,
  ttMilspec) at the milspec's reference intensities (``TURBULENCE``: light 25 ft/s wind at 20 ft
  and probability-of-exceedance index 3, moderate 50 / 4, severe 75 / 6; FGWinds documentation),
  seeded through ``simulation/randomseed`` (which seeds JSBSim's generators, the atmosphere's
  included): the same seed gives the same gusts. Steady wind: NED components (m/s) of the air
  mass's velocity, ``wind_ne_m_s = (N, E)`` (the direction the air moves to).
* **Dispersion** FRAC: every aerodynamic coefficient of the flown aircraft scaled by
  1 + U(-FRAC, FRAC) (:class:`aerosonde.airframe.Dispersion`, seeded by ``seed``).

Outputs (:meth:`JSBSimPlant.lateral`, :meth:`JSBSimPlant.telemetry`): the lateral state
[v (m/s, body side velocity with respect to the air), p, r (rad/s), phi, psi (rad, wrapped to
[-pi, pi))] and beta, alpha, theta, q, airspeed, altitude, latitude/longitude and the rest a ground
station shows.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from .airframe import (
    FT,
    Airframe,
    AirframeError,
    Dispersion,
    load_fdm,
    resolve,
    travel_from_trim_rad,
)
from .trim import Controls, TrimPoint, derivatives, hold_at, surface_maps, trim

__all__ = ["PlantOptions", "AutopilotGains", "Autopilot", "JSBSimPlant", "Telemetry",
           "design_autopilot", "TURBULENCE"]

log = logging.getLogger("aerosonde.jsbsim")

# MIL-F-8785C reference intensities (JSBSim FGWinds docs): (wind at 20 ft AGL ft/s, severity index)
TURBULENCE = {"none": (0.0, 0), "light": (25.0, 3), "moderate": (50.0, 4), "severe": (75.0, 6)}
TURB_TYPE_MILSPEC = 3
EARTH_RADIUS_M = 6378137.0     # for north/east offsets from the home (local flat-Earth), m
AUTOPILOT_RATE_HZ = 100.0      # target rate of the longitudinal autopilot, Hz (at_sample_rate)


@dataclass(frozen=True)
class PlantOptions:
    """How the JSBSim plant flies.

    ``physics_rate_hz`` JSBSim's integration rate (Hz), ``autopilot_rate_hz`` the longitudinal
    autopilot's (Hz; the physics rate must be a multiple), ``airspeed_m_s`` / ``altitude_m`` the
    trim and hold targets (None: the airframe's cruise / default altitude), ``turbulence`` one of
    ``TURBULENCE``, ``wind_ne_m_s`` the steady wind (m/s, north and east components of the air's
    velocity), ``dispersion`` FRAC in [0, 1), ``seed`` for turbulence and dispersion.
    """
    physics_rate_hz: float = 1000.0
    autopilot_rate_hz: float = 100.0
    airspeed_m_s: float | None = None
    altitude_m: float | None = None
    turbulence: str = "none"
    wind_ne_m_s: tuple[float, float] = (0.0, 0.0)
    dispersion: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.turbulence not in TURBULENCE:
            raise AirframeError(f"turbulence {self.turbulence!r}: expected one of "
                                f"{', '.join(TURBULENCE)}")
        if not self.physics_rate_hz > 0 or not self.autopilot_rate_hz > 0:
            raise AirframeError("physics and autopilot rates must be > 0 Hz")
        ratio = self.physics_rate_hz / self.autopilot_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise AirframeError(f"physics rate {self.physics_rate_hz:g} Hz must be a multiple of "
                                f"the autopilot rate {self.autopilot_rate_hz:g} Hz")
        if len(self.wind_ne_m_s) != 2 or not all(math.isfinite(w) for w in self.wind_ne_m_s):
            raise AirframeError(f"wind {self.wind_ne_m_s}: expected two finite numbers N,E (m/s)")

    @classmethod
    def at_sample_rate(cls, sample_rate_hz: float, substeps: int, *, turbulence: str = "none",
                       wind_ne_m_s: tuple[float, float] = (0.0, 0.0), dispersion: float = 0.0,
                       seed: int = 0) -> PlantOptions:
        """Options for a plant flown ``substeps`` physics steps per sample period: physics at
        ``sample_rate_hz * substeps`` Hz, the autopilot every k-th physics step with k the whole
        number nearest to giving :data:`AUTOPILOT_RATE_HZ` (at least 1). The simulator
        (``sim_bridge.sim.build_vehicle``) and the evaluator (``JSBSimVehicles``) both use it."""
        phys = float(sample_rate_hz) * int(substeps)
        every = max(1, int(round(phys / AUTOPILOT_RATE_HZ)))
        return cls(physics_rate_hz=phys, autopilot_rate_hz=phys / every, turbulence=turbulence,
                   wind_ne_m_s=(float(wind_ne_m_s[0]), float(wind_ne_m_s[1])),
                   dispersion=float(dispersion), seed=int(seed))


@dataclass(frozen=True)
class AutopilotGains:
    """Longitudinal autopilot gains (Beard & McLain 2012 ch. 6, successive loop closure).

    elevator = elevator_trim + k_theta_rad_per_rad (theta_c - theta) - k_q_rad_per_rad_s q
    theta_c  = theta_trim + k_h_rad_per_m e_h + k_hi_rad_per_m_s integral(e_h), clipped to
               theta_trim +/- theta_limit_rad, e_h = h_c - h (m)
    throttle = throttle_trim + k_v_per_m_s e_V + k_vi_per_m integral(e_V), clipped to [0, 1],
               e_V = V_c - V (m/s)
    Integrators stop while their output is clipped (anti-windup). The design bandwidths
    (rad/s) and damping ratios are kept for the record.
    """
    k_theta_rad_per_rad: float
    k_q_rad_per_rad_s: float
    k_h_rad_per_m: float
    k_hi_rad_per_m_s: float
    k_v_per_m_s: float
    k_vi_per_m: float
    theta_limit_rad: float = 0.3
    omega_theta_rad_s: float = 0.0
    omega_h_rad_s: float = 0.0
    omega_v_rad_s: float = 0.0


@dataclass(frozen=True)
class Telemetry:
    """What a ground station shows, SI units: time s; attitude phi, theta, psi rad (psi wrapped
    to [-pi, pi)); body rates p, q, r rad/s; alpha, beta rad; airspeed, ground speed m/s;
    altitude m above the home (sea level); climb rate m/s (up); latitude, longitude deg;
    heading deg [0, 360); throttle in [0, 1]; elevator rad; north, east m from the home
    (local flat Earth); v m/s body side velocity w.r.t. the air."""
    t_s: float
    phi_rad: float
    theta_rad: float
    psi_rad: float
    p_rad_s: float
    q_rad_s: float
    r_rad_s: float
    alpha_rad: float
    beta_rad: float
    airspeed_m_s: float
    groundspeed_m_s: float
    altitude_m: float
    climb_m_s: float
    lat_deg: float
    lon_deg: float
    heading_deg: float
    throttle: float
    elevator_rad: float
    north_m: float
    east_m: float
    v_m_s: float


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


# ------------------------------------------------------------------------------ autopilot
def design_autopilot(fdm, tp: TrimPoint, maps, autopilot_rate_hz: float = 100.0,
                     airframe: str = "") -> AutopilotGains:
    """Autopilot gains from the longitudinal derivatives of the held aircraft at ``tp``.

    Central differences (``hold_at``) give the transfer-function coefficients of Beard & McLain
    2012 sec. 5.4:
    a_theta1 = -d qdot / d q, a_theta2 = -d qdot / d alpha (at constant V), a_theta3 =
    d qdot / d elevator (1/s^2 per rad), a_V1 = -d Vdot / d V (at constant alpha), a_V2 =
    d Vdot / d throttle. Design (ch. 6, successive loop closure): the pitch loop places
    s^2 + 2 zeta w_theta s + w_theta^2 with w_theta = 1.5 sqrt(max(a_theta2, 1)) (faster than the
    short period, at most a tenth of the autopilot rate), zeta 0.7:
    k_theta = (w_theta^2 - a_theta2) / a_theta3, k_q = (2 zeta w_theta - a_theta1) / a_theta3;
    the altitude loop w_h = w_theta / 15, zeta_h = 1 with hdot ~ V K_dc theta_c (K_dc the pitch
    loop's DC gain): k_h = 2 zeta_h w_h / (K_dc V), k_hi = w_h^2 / (K_dc V); the airspeed loop
    w_V = w_h / 2, zeta 1: k_v = (2 w_V - a_V1) / a_V2, k_vi = w_V^2 / a_V2.
    """
    from .trim import FlightState
    s0, c0 = tp.state, tp.controls
    V, a0 = tp.airspeed_m_s, tp.alpha_rad

    def acc_at(alpha=a0, Vv=V, q=0.0, de=0.0, dt=0.0):
        cb = math.cos(tp.beta_rad)
        s = FlightState(u_m_s=Vv * math.cos(alpha) * cb, v_m_s=s0.v_m_s,
                        w_m_s=Vv * math.sin(alpha) * cb, q_rad_s=q, theta_rad=s0.theta_rad,
                        altitude_m=s0.altitude_m)
        c = Controls(elevator_norm=maps["elevator"].to_norm(tp.elevator_rad + de),
                     aileron_norm=c0.aileron_norm, rudder_norm=c0.rudder_norm,
                     throttle_norm=c0.throttle_norm + dt)
        hold_at(fdm, s, c)
        d = derivatives(fdm)
        vdot = (s.u_m_s * d[0] + s.v_m_s * d[1] + s.w_m_s * d[2]) / Vv
        return d[4], vdot

    hq, ha, he, hv, ht = 0.01, 0.005, 0.005, 0.1, 0.02
    a_t1 = -(acc_at(q=hq)[0] - acc_at(q=-hq)[0]) / (2 * hq)
    a_t2 = -(acc_at(alpha=a0 + ha)[0] - acc_at(alpha=a0 - ha)[0]) / (2 * ha)
    a_t3 = (acc_at(de=he)[0] - acc_at(de=-he)[0]) / (2 * he)
    a_v1 = -(acc_at(Vv=V + hv)[1] - acc_at(Vv=V - hv)[1]) / (2 * hv)
    dt_hi = min(ht, 1.0 - c0.throttle_norm)
    dt_lo = min(ht, c0.throttle_norm)
    a_v2 = (acc_at(dt=dt_hi)[1] - acc_at(dt=-dt_lo)[1]) / (dt_hi + dt_lo) if dt_hi + dt_lo > 0 \
        else 0.0
    hold_at(fdm, tp.state, tp.controls)
    name = airframe or tp.airframe
    if not abs(a_t3) > 1e-6:
        raise AirframeError(f"airframe {name}: the elevator does not pitch the aircraft "
                            f"(d qdot/d elevator = {a_t3:.3g}); cannot design the autopilot")
    if not a_v2 > 1e-6:
        raise AirframeError(f"airframe {name}: the throttle does not accelerate the aircraft "
                            f"(d Vdot/d throttle = {a_v2:.3g}); cannot design the autopilot")
    w_t = min(1.5 * math.sqrt(max(a_t2, 1.0)), 2 * math.pi * autopilot_rate_hz / 10.0)
    zeta = 0.7
    k_t = (w_t ** 2 - a_t2) / a_t3
    k_q = (2 * zeta * w_t - a_t1) / a_t3
    k_dc = (w_t ** 2 - a_t2) / w_t ** 2
    w_h = w_t / 15.0
    k_h = 2 * 1.0 * w_h / (k_dc * V)
    k_hi = w_h ** 2 / (k_dc * V)
    w_v = w_h / 2.0
    k_v = (2 * 1.0 * w_v - a_v1) / a_v2
    k_vi = w_v ** 2 / a_v2
    k_t, k_q, k_h, k_hi, k_v, k_vi = (float(v) for v in (k_t, k_q, k_h, k_hi, k_v, k_vi))
    return AutopilotGains(k_theta_rad_per_rad=k_t, k_q_rad_per_rad_s=k_q, k_h_rad_per_m=k_h,
                          k_hi_rad_per_m_s=k_hi, k_v_per_m_s=max(k_v, 0.0), k_vi_per_m=k_vi,
                          omega_theta_rad_s=float(w_t), omega_h_rad_s=float(w_h),
                          omega_v_rad_s=float(w_v))


class Autopilot:
    """The vehicle's longitudinal autopilot (see :class:`AutopilotGains`), stepped at a fixed
    period ``dt_s``. Targets: ``altitude_m`` (m) and ``airspeed_m_s`` (m/s)."""

    def __init__(self, gains: AutopilotGains, tp: TrimPoint, elevator_map, dt_s: float) -> None:
        self.g = gains
        self.tp = tp
        self.emap = elevator_map
        self.dt = float(dt_s)
        self.altitude_m = tp.altitude_m
        self.airspeed_m_s = tp.airspeed_m_s
        self.int_h = 0.0            # integral of the altitude error, m s
        self.int_v = 0.0            # integral of the airspeed error, m
        self.elevator_rad = tp.elevator_rad
        self.throttle = tp.throttle_norm

    def update(self, h_m: float, V_m_s: float, theta_rad: float, q_rad_s: float
               ) -> tuple[float, float]:
        """One autopilot period: (elevator command normalised, throttle in [0, 1])."""
        g, tp = self.g, self.tp
        e_h = self.altitude_m - h_m
        th_c = tp.theta_rad + g.k_h_rad_per_m * e_h + g.k_hi_rad_per_m_s * self.int_h
        lim = g.theta_limit_rad
        th_cc = min(max(th_c, tp.theta_rad - lim), tp.theta_rad + lim)
        if th_cc == th_c:
            self.int_h += e_h * self.dt
        de = tp.elevator_rad + g.k_theta_rad_per_rad * (th_cc - theta_rad) \
            - g.k_q_rad_per_rad_s * q_rad_s
        de = min(max(de, self.emap.max_neg_rad), self.emap.max_pos_rad)
        self.elevator_rad = de
        e_v = self.airspeed_m_s - V_m_s
        t = tp.throttle_norm + g.k_v_per_m_s * e_v + g.k_vi_per_m * self.int_v
        tc = min(max(t, 0.0), 1.0)
        if tc == t:
            self.int_v += e_v * self.dt
        self.throttle = tc
        return self.emap.to_norm(de), tc


# ------------------------------------------------------------------------------ plant
class JSBSimPlant:
    """One JSBSim aircraft (see the module docstring). ``airframe``: an :class:`Airframe` or a
    name for :func:`aerosonde.airframe.resolve`.

    Attributes: ``h_s`` the physics step (s), ``trim`` the flown aircraft's
    :class:`~aerosonde.trim.TrimPoint`, ``gains`` its autopilot gains, ``maps`` the surface maps,
    ``surface_limits_rad`` (aileron, rudder) travel from trim both ways (rad),
    ``dispersion_factors`` {coefficient: factor} (empty when not dispersed), ``t_s`` simulated
    time (s), ``steps`` physics steps flown.
    """

    def __init__(self, airframe: Airframe | str, options: PlantOptions = PlantOptions()) -> None:
        self.af = resolve(airframe) if isinstance(airframe, str) else airframe
        self.opt = options
        self.h_s = 1.0 / float(options.physics_rate_hz)
        disp = Dispersion(options.dispersion, options.seed)
        self.fdm, self.dispersion_factors = load_fdm(self.af, self.h_s, disp)
        fdm = self.fdm
        self.maps = surface_maps(fdm, self.af.name)
        self.trim = trim(self.af, options.airspeed_m_s, options.altitude_m, fdm=fdm,
                         maps=self.maps)
        self.gains = design_autopilot(fdm, self.trim, self.maps, options.autopilot_rate_hz,
                                      self.af.name)
        self._ap_every = int(round(options.physics_rate_hz / options.autopilot_rate_hz))
        self.autopilot = Autopilot(self.gains, self.trim, self.maps["elevator"],
                                   self._ap_every * self.h_s)
        self.surface_limits_rad = travel_from_trim_rad(self.maps, self.trim.aileron_rad,
                                                       self.trim.rudder_rad)
        self._start()
        pm = fdm.get_property_manager()
        node = pm.get_node
        self._n_ail = node("fcs/aileron-cmd-norm")
        self._n_rud = node("fcs/rudder-cmd-norm")
        self._n_elev = node("fcs/elevator-cmd-norm")
        self._n_thr = node("fcs/throttle-cmd-norm")
        self._n_h = node("position/h-sl-ft")
        self._n_vt = node("velocities/vt-fps")
        self._n_theta = node("attitude/theta-rad")
        self._n_q = node("velocities/q-rad_sec")
        self._run = fdm.run
        self._last_a = self._last_r = 0.0          # the trim deflections are applied
        self._ap_countdown = 0
        self._bad_input_logged = False
        self.steps = 0

    # -------------------------------------------------------------------- start-up
    def _start(self) -> None:
        """Initialise at the trim with wind and turbulence set (air-relative state = trim)."""
        fdm, tp, o = self.fdm, self.trim, self.opt
        fdm["simulation/randomseed"] = int(o.seed) % (2 ** 31)
        w20, sev = TURBULENCE[o.turbulence]
        fdm["atmosphere/turb-type"] = TURB_TYPE_MILSPEC if sev else 0
        fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = w20
        fdm["atmosphere/turbulence/milspec/severity"] = sev
        # The initial condition carries the wind (run_ic sets the atmosphere's from it); JSBSim's
        # ic/vw-dir-deg is the direction the air moves to (checked: 90 -> wind-east-fps > 0).
        wn, we = o.wind_ne_m_s
        fdm["ic/vw-mag-fps"] = math.hypot(wn, we) / FT
        fdm["ic/vw-dir-deg"] = math.degrees(math.atan2(we, wn)) if (wn or we) else 0.0
        s = tp.state
        th = s.theta_rad
        fdm["ic/terrain-elevation-ft"] = 0.0
        fdm["ic/lat-geod-deg"] = s.lat_deg
        fdm["ic/long-gc-deg"] = s.lon_deg
        fdm["ic/h-sl-ft"] = s.altitude_m / FT
        fdm["ic/phi-rad"] = 0.0
        fdm["ic/theta-rad"] = th
        fdm["ic/psi-true-rad"] = 0.0
        # body velocity w.r.t. the ground = the trim's w.r.t. the air + the wind in body axes
        # (phi = psi = 0: wind_body = [wn cos(theta), we, wn sin(theta)])
        fdm["ic/u-fps"] = (s.u_m_s + wn * math.cos(th)) / FT
        fdm["ic/v-fps"] = (s.v_m_s + we) / FT
        fdm["ic/w-fps"] = (s.w_m_s + wn * math.sin(th)) / FT
        fdm["ic/p-rad_sec"] = 0.0
        fdm["ic/q-rad_sec"] = 0.0
        fdm["ic/r-rad_sec"] = 0.0
        c = tp.controls
        fdm["fcs/elevator-cmd-norm"] = c.elevator_norm
        fdm["fcs/aileron-cmd-norm"] = c.aileron_norm
        fdm["fcs/rudder-cmd-norm"] = c.rudder_norm
        fdm["fcs/throttle-cmd-norm"] = c.throttle_norm
        fdm["propulsion/set-running"] = -1
        if not fdm.run_ic():
            raise AirframeError(f"airframe {self.af.name}: JSBSim refused the initial condition")
        if fdm.get_propulsion().get_num_engines() > 0:
            fdm.get_propulsion().get_steady_state()
        v_air = fdm["velocities/vt-fps"] * FT
        if abs(v_air - tp.airspeed_m_s) > 1e-3 * max(1.0, tp.airspeed_m_s):
            raise AirframeError(f"airframe {self.af.name}: initial airspeed {v_air:.3f} m/s "
                                f"differs from the trim's {tp.airspeed_m_s:.3f} m/s")

    # -------------------------------------------------------------------- stepping
    def step(self, aileron_rad: float, rudder_rad: float) -> None:
        """Fly one physics sub-step (``h_s``) with the deflections (rad, from trim) held."""
        if aileron_rad != self._last_a or rudder_rad != self._last_r:
            self._set_lateral(aileron_rad, rudder_rad)
        k = self._ap_countdown
        if k == 0:
            self._autopilot_update()
            k = self._ap_every
        self._ap_countdown = k - 1
        self._run()
        self.steps += 1

    def hold(self, aileron_rad: float, rudder_rad: float, n: int) -> None:
        """Fly ``n`` physics sub-steps with the deflections (rad, from trim) held: the same
        as ``n`` calls of :meth:`step` with them (same JSBSim calls in the same order), with
        the per-call Python work done once (the evaluator's hot loop)."""
        if aileron_rad != self._last_a or rudder_rad != self._last_r:
            self._set_lateral(aileron_rad, rudder_rad)
        run, every, ap = self._run, self._ap_every, self._autopilot_update
        k = self._ap_countdown
        for _ in range(n):
            if k == 0:
                ap()
                k = every
            k -= 1
            run()
        self._ap_countdown = k
        self.steps += n

    def _set_lateral(self, aileron_rad: float, rudder_rad: float) -> None:
        self._last_a, self._last_r = aileron_rad, rudder_rad     # NaN != NaN: re-checked
        if not (math.isfinite(aileron_rad) and math.isfinite(rudder_rad)):
            if not self._bad_input_logged:
                log.warning("jsbsim plant: non-finite deflection (%r, %r) rad at t=%.3f s; "
                            "holding the surfaces at trim", aileron_rad, rudder_rad, self.t_s)
                self._bad_input_logged = True
            aileron_rad = rudder_rad = 0.0
        tp = self.trim
        self._n_ail.set_double_value(self.maps["aileron"].to_norm(tp.aileron_rad + aileron_rad))
        self._n_rud.set_double_value(self.maps["rudder"].to_norm(tp.rudder_rad + rudder_rad))

    def _autopilot_update(self) -> None:
        de, thr = self.autopilot.update(self._n_h.get_double_value() * FT,
                                        self._n_vt.get_double_value() * FT,
                                        self._n_theta.get_double_value(),
                                        self._n_q.get_double_value())
        self._n_elev.set_double_value(de)
        self._n_thr.set_double_value(thr)

    @property
    def t_s(self) -> float:
        """Simulated time flown, s."""
        return self.steps * self.h_s

    def advance(self, deflections) -> None:
        """Fly ``len(deflections)`` sub-steps, row i = (aileron, rudder) rad held over step i."""
        for a, r in np.asarray(deflections, float).reshape(-1, 2):
            self.step(float(a), float(r))

    # -------------------------------------------------------------------- outputs
    def lateral(self) -> np.ndarray:
        """[v (m/s, body side velocity w.r.t. the air), p, r (rad/s), phi, psi (rad, wrapped)]."""
        f = self.fdm
        return np.array([f["velocities/v-aero-fps"] * FT, f["velocities/p-rad_sec"],
                         f["velocities/r-rad_sec"], f["attitude/phi-rad"],
                         _wrap(f["attitude/psi-rad"])])

    def telemetry(self) -> Telemetry:
        f = self.fdm
        psi = _wrap(f["attitude/psi-rad"])
        vn, ve = f["velocities/v-north-fps"] * FT, f["velocities/v-east-fps"] * FT
        lat, lon = f["position/lat-geod-deg"], f["position/long-gc-deg"]
        s0 = self.trim.state
        north = math.radians(lat - s0.lat_deg) * EARTH_RADIUS_M
        east = math.radians(lon - s0.lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(s0.lat_deg))
        return Telemetry(
            t_s=self.t_s, phi_rad=f["attitude/phi-rad"], theta_rad=f["attitude/theta-rad"],
            psi_rad=psi, p_rad_s=f["velocities/p-rad_sec"], q_rad_s=f["velocities/q-rad_sec"],
            r_rad_s=f["velocities/r-rad_sec"], alpha_rad=f["aero/alpha-rad"],
            beta_rad=f["aero/beta-rad"], airspeed_m_s=f["velocities/vt-fps"] * FT,
            groundspeed_m_s=math.hypot(vn, ve), altitude_m=f["position/h-sl-meters"],
            climb_m_s=-f["velocities/v-down-fps"] * FT, lat_deg=lat, lon_deg=lon,
            heading_deg=math.degrees(psi) % 360.0,
            throttle=f["fcs/throttle-pos-norm"], elevator_rad=f["fcs/elevator-pos-rad"],
            north_m=north, east_m=east, v_m_s=f["velocities/v-aero-fps"] * FT)

    @property
    def crashed(self) -> bool:
        """True once the aircraft is below the terrain or its state is not finite."""
        h = self._n_h.get_double_value()
        return not (math.isfinite(h) and h > 0.0)
