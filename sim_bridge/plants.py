"""The plants a :class:`sim_bridge.vehicle.Vehicle` flies (``VehiclePlant``): deflections in rad.

* :class:`LinearPlant` -- the ``thesis`` airframe (or a TOML ``[model]``):
  ``aerosonde.plant.Plant``, the exact ZOH period (one closed-form product per period), the
  disturbance n1 through E drawn per period and sensor noise per sample (both seeded, as before
  the vehicle was cut out).
* :class:`JSBSimVehiclePlant` -- a JSBSim aircraft (``aerosonde``, ``jsbsim:MODEL``, an airframe
  file): ``aerosonde.jsbsim_plant.JSBSimPlant`` stepped once per physics sub-step with that
  sub-step's deflection (from trim), its own longitudinal autopilot holding airspeed and
  altitude; Dryden turbulence and steady wind in the atmosphere; sensor noise
  (``[sensor_noise] std``) on the lateral outputs. The lateral state reported is the aircraft's:
  beta from the air-relative velocity, p, r, phi, psi.

The home (where the JSBSim aircraft starts, heading north, trimmed level at its cruise airspeed
and ``altitude_m`` above the sea-level terrain) is PX4 SITL's default home, 47.397742 N,
8.545594 E (Zurich, ``aerosonde.trim.HOME_LAT_DEG`` / ``HOME_LON_DEG``).
"""
from __future__ import annotations

import math

import numpy as np

from aerosonde.plant import Plant

from .recording import STATE_NAMES_5
from .vehicle import NavSample, PlantSample

__all__ = ["JSBSIM_EXTRA_STATES", "STATE_NAMES_5", "JSBSimVehiclePlant", "LinearPlant"]

# truth CSV columns of a JSBSim aircraft beyond the lateral five (SI: rad, rad/s, m/s, m)
JSBSIM_EXTRA_STATES = ("theta", "q", "alpha", "beta", "airspeed", "altitude", "north", "east",
                       "throttle", "elevator")
FT = 0.3048


class LinearPlant:
    """The linear lateral plant ``plant`` from state ``x0``."""

    def __init__(self, plant: Plant, x0=None) -> None:
        self.p = plant
        n = plant.n
        self.x = np.array(x0, float) if x0 is not None and len(x0) == n else np.zeros(n)
        self.state_names = STATE_NAMES_5 if n == 5 else tuple(f"x{i}" for i in range(n))
        q = plant.E.shape[-1]
        self.disturbance_names = tuple(f"n1_{i}" for i in range(q))
        self._d = np.zeros(q)

    @classmethod
    def from_config(cls, cfg, rate_hz: float, seed: int, noise: bool = True,
                    dispersion: float = 0.0) -> LinearPlant:
        return cls(Plant.from_config(cfg, rate_hz, seed, noise=noise, dispersion=dispersion),
                   cfg.model.initial_state)

    def begin_period(self) -> np.ndarray:
        self._d = self.p.draw_disturbance()
        return self._d

    def fly(self, deltas: np.ndarray) -> None:
        self.x = self.p.advance_period(self.x, deltas, self._d)

    def measure(self, delta: np.ndarray) -> PlantSample:
        y = self.p.measure(self.x, delta).tolist()
        return PlantSample(y[0], y[1], y[2], y[3], y[4]) if len(y) >= 5 else \
            PlantSample(*(y + [0.0] * (5 - len(y))))

    def truth_state(self) -> np.ndarray:
        return self.x


class JSBSimVehiclePlant:
    """A JSBSim aircraft (``jsbsim``: a built ``JSBSimPlant`` whose physics step is the
    vehicle's sub-step, ``substeps`` per telemetry period);
    ``sensor_std`` (5,) the noise on [beta, p, r, phi, psi] (zeros: none), drawn from ``seed``."""

    def __init__(self, jsbsim, substeps: int, sensor_std=None, seed: int = 0) -> None:
        self.jp = jsbsim
        self.substeps = int(substeps)
        self.state_names: tuple[str, ...] = STATE_NAMES_5 + JSBSIM_EXTRA_STATES
        self.disturbance_names: tuple[str, ...] = ()
        self._none = np.zeros(0)
        std = np.zeros(5) if sensor_std is None else np.asarray(sensor_std, float).reshape(-1)[:5]
        self.std = std
        self._noise_on = bool(np.any(std > 0))
        # an independent stream of the seed (JSBSim's own generators take the seed itself)
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5E5]))
        fdm = jsbsim.fdm
        node = fdm.get_property_manager().get_node
        self._nodes = [node(p) for p in (
            "velocities/v-aero-fps", "velocities/p-rad_sec", "velocities/r-rad_sec",
            "attitude/phi-rad", "attitude/psi-rad", "attitude/theta-rad", "velocities/q-rad_sec",
            "aero/alpha-rad", "aero/beta-rad", "velocities/vt-fps", "position/h-sl-meters",
            "fcs/throttle-pos-norm", "fcs/elevator-pos-rad", "velocities/v-north-fps",
            "velocities/v-east-fps", "velocities/v-down-fps", "position/lat-geod-deg",
            "position/long-gc-deg")]
        s0 = jsbsim.trim.state
        self.home = (s0.lat_deg, s0.lon_deg)
        self.home_alt_m = 0.0          # the terrain (home) is at sea level

    def begin_period(self) -> np.ndarray:
        return self._none

    def fly(self, deltas: np.ndarray) -> None:
        step = self.jp.step
        d = np.asarray(deltas, float)
        if d.ndim == 1:
            a, r = float(d[0]), float(d[1])
            for _ in range(self.substeps):
                step(a, r)
        else:
            for a, r in d.tolist():
                step(a, r)

    def _vals(self) -> list[float]:
        return [n.get_double_value() for n in self._nodes]

    def measure(self, delta: np.ndarray) -> PlantSample:
        (v, p, r, phi, psi, th, q, al, be, vt, h, thr, _el, vn, ve, vd, lat, lon) = self._vals()
        y = [be, p, r, phi, psi]
        if self._noise_on:
            y = (np.asarray(y) + self.rng.standard_normal(5) * self.std).tolist()
        vn, ve, vd = vn * FT, ve * FT, vd * FT
        nav = NavSample(airspeed_m_s=vt * FT, groundspeed_m_s=math.hypot(vn, ve),
                        heading_deg=math.degrees(psi) % 360.0, throttle=thr, alt_msl_m=h,
                        alt_rel_m=h - self.home_alt_m, climb_m_s=-vd, lat_deg=lat, lon_deg=lon,
                        vn_m_s=vn, ve_m_s=ve, vd_m_s=vd)
        return PlantSample(y[0], y[1], y[2], y[3], y[4], th, q, al, nav)

    def truth_state(self) -> np.ndarray:
        (v, p, r, phi, psi, th, q, al, be, vt, h, thr, el, _vn, _ve, _vd, lat, lon) = self._vals()
        lat0, lon0 = self.home
        north = math.radians(lat - lat0) * 6378137.0
        east = math.radians(lon - lon0) * 6378137.0 * math.cos(math.radians(lat0))
        return np.array([v * FT, p, r, phi, psi, th, q, al, be, vt * FT, h, north, east, thr, el])

    @property
    def crashed(self) -> bool:
        return self.jp.crashed
