"""The vehicle side of the simulator, sans-IO: physics, faults, failsafe and command holding.

No socket, no clock, no MAVLink: the caller (``sim_bridge.adapter`` turns MAVLink into these
calls; ``sim_bridge.sim`` drives them in real time or lockstep; tests call them directly) passes
simulated time in and gets typed, frozen records back.

* :meth:`Vehicle.start` returns sample 0; :meth:`Vehicle.fly_period` integrates period k,
  [t_k, t_k+1), and returns sample k+1 (t_k = k / rate).
* :meth:`Vehicle.apply_command` (normalised surfaces, the sample stamp it answers, the sim time
  it arrived) -> :class:`CommandResult`; the command takes effect from the first physics sub-step
  starting at or after its arrival, the previous one holding until then.
* :meth:`Vehicle.inject` (MAV_CMD_INJECT_FAILURE's unit, type, instance, params) ->
  :class:`InjectResult`; a surface fault starts at the first sub-step at or after its arrival,
  a sensor fault at the first sample measured after it arrived (its onset: that sample's time).
* :meth:`Vehicle.notices` drains what a ground station should be told (fault onsets and clears,
  failsafe engage / release) as :class:`Notice` records.

Timing (docs/DESIGN.md): surface, fault and failsafe logic run at every physics sub-step start
(h = T / substeps), the plant (:class:`VehiclePlant`: the linear ``thesis`` plant or a JSBSim
aircraft, ``sim_bridge.plants``) integrates the period with the sub-step deflections.

Sensor faults (``config.SENSORS``: bias, drift, stuck; ``aerosonde.sensors``) change the
measurement the vehicle reports, never the plant's state: every sample's healthy reading (the
plant's output plus its sensor noise) goes through ``sim_bridge.sensors.Sensors``. Faults may
overlap in time, on both surfaces and on any sensors (one active fault per surface and per
sensor; a new one replaces it).

Command timeout: no fresh command for ``command_timeout_s`` of sim time -> failsafe (``neutral``:
command 0; ``hold``: keep the last command), told at engage and release.

The command applied over a period (reported in SERVO_OUTPUT_RAW with the next sample) is the one
in effect throughout it, or the mean over its sub-steps when one took effect inside it.
"""
from __future__ import annotations

import collections
import dataclasses
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol, TypeVar

import numpy as np

import config

from .actuators import EPS, Actuators, Fault, FaultRecord, fault_from_spec
from .sensors import SensorFault, Sensors, sensor_fault_from_spec

__all__ = [
    "ACT_NAMES",
    "FAILURE_TYPES",
    "FAILURE_UNIT_SENSORS",
    "FAILURE_UNIT_SYSTEM_SERVO",
    "SENSOR_FAILURE_TYPES",
    "CommandResult",
    "InjectResult",
    "NavSample",
    "Notice",
    "PlantSample",
    "TelemetrySample",
    "Vehicle",
    "VehicleOptions",
    "VehiclePlant",
]

log = logging.getLogger("sim_bridge.sim")
flog = logging.getLogger("sim_bridge.faults")

ACT_NAMES = ("aileron", "rudder")
FAILURE_UNIT_SYSTEM_SERVO = 102
# servo FAILURE_TYPE -> fault kind (None = clear); DRIFT (8) is newer than some pymavlink enums;
# SLOW (5): the servo moves its surface less than commanded, loss of effectiveness with
# param5 = the factor in [0, 1]
FAILURE_TYPES = {0: None, 1: "float", 2: "stuck", 4: "abrupt", 5: "loss", 7: "intermittent",
                 8: "incipient"}
# sensor FAILURE_UNIT -> {instance: the sensors (config.SENSORS) it names} (INTERFACES.md):
# GYRO (0) by axis, 1 x = p, 3 z = r, 0 both (the y axis, q, is not a lateral sensor);
# ACCEL (1) the gravity reference of the roll angle phi; MAG (2) the heading psi;
# AIRSPEED (8) the air-data sideslip beta; instance 0 or 1 for the single-sensor units
FAILURE_UNIT_SENSORS: dict[int, dict[int, tuple[str, ...]]] = {
    0: {0: ("p", "r"), 1: ("p",), 3: ("r",)},
    1: {0: ("phi",), 1: ("phi",)},
    2: {0: ("psi",), 1: ("psi",)},
    8: {0: ("beta",), 1: ("beta",)}}
# sensor FAILURE_TYPE -> sensor fault kind (None = clear): WRONG (4) bias param5, DRIFT (8) param5
SENSOR_FAILURE_TYPES = {0: None, 2: "stuck", 4: "bias", 8: "drift"}


def _param(v: float, default: float) -> float:
    """An injection parameter: ``v``, or ``default`` when not finite (NaN: not given)."""
    return float(v) if math.isfinite(v) else default


# ====================================================================== records
@dataclass(frozen=True)
class NavSample:
    """What a ground station shows of a real aircraft (JSBSim airframes), SI units: airspeed,
    ground speed m/s; heading deg [0, 360); throttle [0, 1]; altitude m above mean sea level and
    above the home; climb m/s (up); latitude, longitude deg; velocity north, east, down m/s."""
    airspeed_m_s: float
    groundspeed_m_s: float
    heading_deg: float
    throttle: float
    alt_msl_m: float
    alt_rel_m: float
    climb_m_s: float
    lat_deg: float
    lon_deg: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float


@dataclass(frozen=True)
class PlantSample:
    """One measurement of the plant: the lateral outputs [beta rad, p rad/s, r rad/s, phi rad,
    psi rad (unwrapped)] with sensor noise, the longitudinal attitude (theta rad, q rad/s, alpha
    rad; 0 on the linear plant) and, for a real aircraft, the navigation data."""
    beta_rad: float
    p_rad_s: float
    r_rad_s: float
    phi_rad: float
    psi_rad: float
    theta_rad: float = 0.0
    q_rad_s: float = 0.0
    alpha_rad: float = 0.0
    nav: NavSample | None = None


@dataclass(frozen=True)
class TelemetrySample:
    """Sample k at t_s = k / rate: the measurement and the command applied over the period just
    flown, [t_k-1, t_k) (rad; sample 0: the initial command)."""
    k: int
    t_s: float
    time_usec: int
    meas: PlantSample
    applied_rad: tuple[float, float]
    failsafe: bool


@dataclass(frozen=True)
class Notice:
    """Something a ground station should be told: ``severity`` ``"warning"`` or ``"notice"``."""
    t_s: float
    severity: str
    text: str


@dataclass(frozen=True)
class CommandResult:
    """``accepted``; else ``reason`` (a drop reason: ``bad_value``, ``stale``, ``future_stamp``).
    ``answers``: the command answers the pending sample (lockstep: the period may be flown)."""
    accepted: bool
    reason: str = ""
    answers: bool = False


@dataclass(frozen=True)
class InjectResult:
    """``result`` ``"ACCEPTED"``, ``"DENIED"`` or ``"UNSUPPORTED"``; ``why`` for the log."""
    result: str
    why: str = ""


_R = TypeVar("_R", bound=FaultRecord)


def _next_due(schedule: list, events: collections.deque, t: float) -> tuple[bool, tuple] | None:
    """Pop the earliest of a time-sorted schedule and an arrival queue (both of tuples whose
    first item is a time, s) if it is due at t: (True, scheduled item) or (False, arrival); a
    tie goes to the schedule. None when neither is due."""
    ts = schedule[0][0] if schedule else math.inf
    te = events[0][0] if events else math.inf
    if min(ts, te) > t + EPS:
        return None
    if ts <= te:
        return True, schedule.pop(0)
    return False, events.popleft()


def _frozen_note(f: Fault) -> str:
    """A surface fault's onset log: where a stuck surface froze (set when it took effect)."""
    return f" frozen at {f.frozen:.4f} rad" if f.kind == "stuck" else ""


class _FaultTable(Protocol[_R]):
    """The faults of a set of parts (:class:`~.actuators.Actuators`, :class:`~.sensors.Sensors`):
    each set or clear returns the record it replaced."""

    def set_fault(self, i: int, fault: _R, /) -> _R | None: ...

    def clear_fault(self, i: int, /) -> _R | None: ...


class VehiclePlant(Protocol):
    """What the vehicle flies (``sim_bridge.plants``): deflections are rad [aileron, rudder].

    ``state_names`` / ``disturbance_names`` name the truth CSV columns of :meth:`truth_state` and
    of the disturbance returned by :meth:`begin_period`.
    """
    state_names: tuple[str, ...]
    disturbance_names: tuple[str, ...]

    def begin_period(self) -> np.ndarray:
        """Start a period: draw (and return) its disturbance."""

    def fly(self, deltas: np.ndarray) -> None:
        """Fly the period: ``deltas`` (2,) held over every sub-step, or (N, 2) one per sub-step."""

    def measure(self, delta: np.ndarray) -> PlantSample:
        """The sample at the current state with the deflection ``delta`` held (draws noise)."""

    def truth_state(self) -> np.ndarray:
        """The true state for the truth CSV (``state_names``)."""


@dataclass(frozen=True)
class VehicleOptions:
    """``rate_hz`` telemetry rate, ``substeps`` physics sub-steps per period, ``limits_rad``
    command normalisation and mechanical limits (aileron, rudder), ``rate_limits_rad_s`` (0 =
    none), ``command_timeout_s`` and ``failsafe`` (``neutral`` | ``hold``), ``allow_injection``
    (MAV_CMD_INJECT_FAILURE), ``lockstep`` (commands must answer the pending sample exactly)."""
    rate_hz: float = 100.0
    substeps: int = 10
    limits_rad: tuple[float, float] = (0.35, 0.35)
    rate_limits_rad_s: tuple[float, float] = (0.0, 0.0)
    command_timeout_s: float = 0.5
    failsafe: str = "neutral"
    allow_injection: bool = True
    lockstep: bool = False

    @classmethod
    def from_config(cls, cfg, rate_hz: float, lockstep: bool,
                    limits_rad: Sequence[float] | None = None) -> VehicleOptions:
        lim = cfg.actuators.limit_rad if limits_rad is None else limits_rad
        return cls(rate_hz=float(rate_hz), substeps=int(cfg.sim.physics_substeps),
                   limits_rad=tuple(float(v) for v in lim),   # type: ignore[arg-type]
                   rate_limits_rad_s=tuple(float(v) for v in cfg.actuators.rate_limit_rad_s),  # type: ignore[arg-type]
                   command_timeout_s=float(cfg.sim.command_timeout_s),
                   failsafe=str(cfg.sim.failsafe),
                   allow_injection=bool(cfg.sim.allow_fault_injection), lockstep=bool(lockstep))


class TruthSink(Protocol):
    def write(self, t, x, cmd, delta, faults, failsafe: bool, d) -> None: ...


# ====================================================================== the vehicle
class Vehicle:
    """One simulated vehicle (see the module docstring). ``faults``: ``config.FaultSpec``
    schedule; ``truth``: an optional sink of one row per period start (``TruthWriter``)."""

    def __init__(self, plant: VehiclePlant, opts: VehicleOptions, faults: Sequence = (),
                 truth: TruthSink | None = None) -> None:
        self.plant = plant
        self.opts = opts
        self.rate = float(opts.rate_hz)
        self.N = int(opts.substeps)
        self.denom = self.rate * self.N
        self.h = 1.0 / self.denom
        self.limits = tuple(float(v) for v in opts.limits_rad)
        self.act = Actuators(self.limits, opts.rate_limits_rad_s, self.h)
        self.timeout = float(opts.command_timeout_s)
        self.failsafe_mode = opts.failsafe
        self.truth = truth
        self.sens = Sensors()
        self.schedule: list[tuple[float, int, int, Fault]] = []
        self.sensor_schedule: list[tuple[float, int, int, SensorFault]] = []
        for i, sp in enumerate(faults):
            if sp.is_sensor:
                self.sensor_schedule.append((float(sp.onset_s), i, sp.sensor_index,
                                             sensor_fault_from_spec(sp)))
                continue
            f = fault_from_spec(sp)
            self.schedule.append((f.onset, i, sp.actuator_index, f))
            if f.kind == "intermittent" and f.params["width"] < self.h:
                log.warning("fault %s:%s width %.4g s is below the physics step %.4g s; "
                            "pulses will be missed", sp.actuator, f.kind, f.params["width"],
                            self.h)
        self.schedule.sort(key=lambda e: (e[0], e[1]))
        self.sensor_schedule.sort(key=lambda e: (e[0], e[1]))
        self.events: collections.deque = collections.deque()  # (t_arr, kind, payload)
        # injected sensor faults (t_arr, sensor index, fault or None = clear), in arrival order
        self.sensor_events: collections.deque = collections.deque()
        self.u_latest = [0.0, 0.0]       # latest command received (rad)
        self.u_applied = (0.0, 0.0)      # command in effect in the plant (rad)
        self.u_period = (0.0, 0.0)       # command applied over the last period (rad)
        self.t_last_cmd = 0.0            # sim time the command in effect arrived
        self.failsafe = False
        self.last_stamp = {"hil": -1, "sact": -1}
        self.k = 0
        self.failsafe_engaged = 0
        self.fault_onsets = 0
        self.fault_clears = 0
        self._notices: list[Notice] = []
        self.sample: TelemetrySample | None = None     # the latest sample (pending in lockstep)

    # ------------------------------------------------------------------ time
    def stamp_usec(self, k: int) -> int:
        return int(round(k * 1e6 / self.rate))

    def t_of(self, k: int) -> float:
        return k / self.rate

    @property
    def t_s(self) -> float:
        """Sim time of the latest sample, s."""
        return self.k / self.rate

    # ------------------------------------------------------------------ inputs
    def apply_command(self, norm, stamp: int | None, t: float, source: str = "hil"
                      ) -> CommandResult:
        """A surface command arriving at sim time ``t``: ``norm`` = (aileron, rudder) normalised
        to the limits (None keeps that surface), clipped to [-1, 1]; ``stamp`` the ``time_usec``
        of the sample it answers (None: unstamped, e.g. RC override); ``source`` its stream
        (``hil``, ``sact``, ``rc``; stale stamps are judged per stream in real time)."""
        vals: list[float | None] = []
        for v in norm:
            if v is None:
                vals.append(None)
                continue
            if not math.isfinite(v):
                return CommandResult(False, "bad_value")
            vals.append(min(max(float(v), -1.0), 1.0))
        want = self.stamp_usec(self.k)
        if stamp is not None:
            if self.opts.lockstep:
                if stamp < want:
                    return CommandResult(False, "stale")
                if stamp > want:
                    return CommandResult(False, "future_stamp")
            else:
                if stamp < self.last_stamp[source]:
                    return CommandResult(False, "stale")
                self.last_stamp[source] = stamp
        for j in (0, 1):
            vj = vals[j]
            if vj is not None:
                self.u_latest[j] = vj * self.limits[j]
        self.events.append((t, "cmd", (self.u_latest[0], self.u_latest[1])))
        return CommandResult(True, "", self.opts.lockstep and stamp is not None and stamp == want)

    def inject(self, unit: float, ftype: float, instance: float, params: Sequence[float],
               t: float) -> InjectResult:
        """MAV_CMD_INJECT_FAILURE arriving at sim time ``t`` (INTERFACES.md): ``params`` =
        (param5, param6, param7); NaN takes the default."""
        if not self.opts.allow_injection:
            return InjectResult("DENIED", "sim.allow_fault_injection is false")
        if math.isfinite(unit) and unit == int(unit) and int(unit) in FAILURE_UNIT_SENSORS:
            return self._inject_sensor(int(unit), ftype, instance, params, t)
        if not (math.isfinite(unit) and int(unit) == FAILURE_UNIT_SYSTEM_SERVO):
            return InjectResult("UNSUPPORTED", "only FAILURE_UNIT_SYSTEM_SERVO and the sensor "
                                               "units GYRO, ACCEL, MAG, AIRSPEED")
        if not (math.isfinite(ftype) and int(ftype) in FAILURE_TYPES):
            return InjectResult("UNSUPPORTED", "failure type not simulated")
        if not (math.isfinite(instance) and int(instance) in (0, 1, 2)):
            return InjectResult("DENIED", "instance must be 1 aileron, 2 rudder, 0 all")
        kind = FAILURE_TYPES[int(ftype)]
        surfaces = (0, 1) if int(instance) == 0 else (int(instance) - 1,)
        p5, p6, p7 = (list(params) + [math.nan] * 3)[:3]
        p = _param
        kp: dict = {}
        if kind == "abrupt":
            kp = {"magnitude": p(p5, 0.3)}
        elif kind == "incipient":
            kp = {"rate": p(p5, 1.0)}
        elif kind == "intermittent":
            kp = {"amplitude": p(p5, 1.0), "period": p(p6, 2.0), "width": p(p7, 0.08)}
            if not (0 < kp["width"] < kp["period"]):
                return InjectResult("DENIED", "need 0 < width (param7) < period")
        elif kind == "loss":
            kp = {"factor": p(p5, config.FAULT_DEFAULTS["loss"]["factor"])}
            if not 0.0 <= kp["factor"] <= 1.0:
                return InjectResult("DENIED", "need 0 <= effectiveness factor (param5) <= 1")
        for j in surfaces:
            f = None if kind is None else Fault(kind, t, dict(kp), "inject")
            self.events.append((t, "fault", (j, f)))
        return InjectResult("ACCEPTED")

    def _inject_sensor(self, unit: int, ftype: float, instance: float,
                       params: Sequence[float], t: float) -> InjectResult:
        """A sensor unit of MAV_CMD_INJECT_FAILURE (:data:`FAILURE_UNIT_SENSORS`)."""
        if not (math.isfinite(ftype) and int(ftype) in SENSOR_FAILURE_TYPES):
            return InjectResult("UNSUPPORTED", "sensor failure type not simulated (OK, STUCK, "
                                               "WRONG, DRIFT)")
        names = FAILURE_UNIT_SENSORS[unit]
        if not (math.isfinite(instance) and int(instance) in names):
            return InjectResult("DENIED", f"instance must be one of {sorted(names)} for unit "
                                          f"{unit}")
        kind = SENSOR_FAILURE_TYPES[int(ftype)]
        p5 = (list(params) + [math.nan])[0]
        kp: dict = {}
        if kind == "bias":
            kp = {"magnitude": _param(p5, config.SENSOR_FAULT_DEFAULTS["bias"]["magnitude"])}
        elif kind == "drift":
            kp = {"rate": _param(p5, config.SENSOR_FAULT_DEFAULTS["drift"]["rate"])}
        for name in names[int(instance)]:
            f = None if kind is None else SensorFault(kind, t, dict(kp), "inject")
            self.sensor_events.append((t, config.SENSORS.index(name), f))
        return InjectResult("ACCEPTED")

    def shift_pending(self, lag_s: float) -> None:
        """The real-time clock was re-anchored ``lag_s`` later: pending arrivals move with it
        (never before the current sample)."""
        t_k = self.t_of(self.k)
        self.events = collections.deque(
            (max(t - lag_s, t_k), kind, p) for t, kind, p in self.events)
        self.sensor_events = collections.deque(
            (max(t - lag_s, t_k), i, f) for t, i, f in self.sensor_events)

    def notices(self) -> list[Notice]:
        """Drain the notices raised since the last call, in order."""
        out, self._notices = self._notices, []
        return out

    # ------------------------------------------------------------------ flying
    def start(self) -> TelemetrySample:
        """Sample 0."""
        return self._sample(0)

    def fly_period(self) -> TelemetrySample:
        """Integrate period k, [t_k, t_k+1), and return sample k+1."""
        self._integrate_period(self.k)
        self.k += 1
        return self._sample(self.k)

    def finish(self) -> None:
        """The last truth row (at the latest sample, nothing flown after it)."""
        if self.truth is None:
            return
        s = self.t_of(self.k)
        u = self._u_effective()
        self.truth.write(s, self.plant.truth_state(), u, self.act.peek(s, u),
                         self.active_kinds(), self.failsafe,
                         np.zeros(len(self.plant.disturbance_names)))

    def active_kinds(self) -> tuple[str, ...]:
        """The active fault kind ("" none) of [aileron, rudder] then of the sensors
        ``config.SENSORS`` (the truth CSV's fault columns)."""
        return self.act.active_kinds() + self.sens.active_kinds()

    def _sample(self, k: int) -> TelemetrySample:
        meas = self.plant.measure(np.array(self.act.delta, float))
        t = self.t_of(k)
        if self.sensor_events or (self.sensor_schedule
                                  and self.sensor_schedule[0][0] <= t + EPS):
            self._sensor_due(t)
        if self.sens.any:
            y = self.sens.apply(t, (meas.beta_rad, meas.p_rad_s, meas.r_rad_s, meas.phi_rad,
                                    meas.psi_rad))
            meas = dataclasses.replace(meas, beta_rad=y[0], p_rad_s=y[1], r_rad_s=y[2],
                                       phi_rad=y[3], psi_rad=y[4])
        s = TelemetrySample(k, self.t_of(k), self.stamp_usec(k), meas, self.u_period,
                            self.failsafe)
        self.sample = s
        return s

    def _sensor_due(self, t: float) -> None:
        """Activate the sensor faults due at the sample at t: scheduled ones whose onset has
        come, injected ones that arrived by then (their onset: t), in time order."""
        while (due := _next_due(self.sensor_schedule, self.sensor_events, t)) is not None:
            scheduled, item = due
            if scheduled:
                _, _, i, f = item
            else:
                _, i, f = item
                if f is not None:
                    f.onset = t
            self._activate_sensor_fault(i, f, t)

    def _activate_sensor_fault(self, i: int, f: SensorFault | None, t: float) -> None:
        self._activate(f"{config.SENSORS[i]} sensor", self.sens, i, f, t)

    def _activate(self, part: str, faults: _FaultTable[_R], i: int, f: _R | None,
                  t: float, note: Callable[[_R], str] | None = None) -> None:
        """Set fault ``f`` (None: clear) on part ``i`` of ``faults`` at t (s), logged and
        announced (STATUSTEXT) under the name ``part``; ``note(f)``, once set, ends the onset's
        log line."""
        if f is None:
            old = faults.clear_fault(i)
            if old is None:
                flog.info("t=%.4f s %s: clear requested, no fault active", t, part)
                return
            self.fault_clears += 1
            flog.warning("t=%.4f s %s fault cleared (was %s)", t, part, old.describe())
            self._notice("notice", t, f"t={t:.3f} {part} fault cleared")
            return
        old = faults.set_fault(i, f)
        if old is not None:
            self.fault_clears += 1
            flog.warning("t=%.4f s %s fault cleared (replaced: was %s)", t, part,
                         old.describe())
        self.fault_onsets += 1
        flog.warning("t=%.4f s %s fault onset (%s): %s%s", t, part, f.source, f.describe(),
                     "" if note is None else note(f))
        self._notice("warning", t, f"t={t:.3f} {part} {f.describe()}")

    def _notice(self, severity: str, s: float, text: str) -> None:
        self._notices.append(Notice(s, severity, text))

    def _activate_fault(self, j: int, f: Fault | None, s: float) -> None:
        if f is not None and f.source == "inject":
            f.onset = s
        self._activate(ACT_NAMES[j], self.act, j, f, s, _frozen_note)

    def _process_due(self, s: float) -> None:
        while (due := _next_due(self.schedule, self.events, s)) is not None:
            scheduled, item = due
            if scheduled:
                _, _, j, f = item
                self._activate_fault(j, f, s)
                continue
            t_arr, kind, payload = item
            if kind == "cmd":
                self.u_applied = payload
                self.t_last_cmd = t_arr
                if self.failsafe:
                    self.failsafe = False
                    log.warning("t=%.4f s failsafe released: command received", s)
                    self._notice("notice", s, f"t={s:.3f} failsafe released")
            else:
                self._activate_fault(payload[0], payload[1], s)

    def _update_failsafe(self, s: float) -> None:
        if not self.failsafe and s - self.t_last_cmd > self.timeout + EPS:
            self.failsafe = True
            self.failsafe_engaged += 1
            log.warning("t=%.4f s failsafe engaged (%s): no command for %.3f s", s,
                        self.failsafe_mode, s - self.t_last_cmd)
            self._notice("warning", s, f"t={s:.3f} failsafe {self.failsafe_mode}: no command")

    def _u_effective(self):
        if self.failsafe and self.failsafe_mode == "neutral":
            return (0.0, 0.0)
        return self.u_applied

    def _integrate_period(self, k: int) -> None:
        """Integrate [t_k, t_k+1): actuator/fault/failsafe logic at every sub-step start, then
        the plant over the N sub-steps with their deflections."""
        plant = self.plant
        N = self.N
        base = k * N
        denom = self.denom
        d = plant.begin_period()
        s = base / denom
        if self.events or (self.schedule and self.schedule[0][0] <= s + EPS):
            self._process_due(s)
        self._update_failsafe(s)
        u = self._u_effective()
        self.act.begin(s, u)
        if self.truth is not None:
            self.truth.write(s, plant.truth_state(), u, self.act.delta, self.active_kinds(),
                             self.failsafe, d)
        s_last = (base + N - 1) / denom
        quiet = (self.act.is_static()
                 and not (self.events and self.events[0][0] <= s_last + EPS)
                 and not (self.schedule and self.schedule[0][0] <= s_last + EPS)
                 and (self.failsafe or s_last - self.t_last_cmd <= self.timeout + EPS))
        if quiet:  # nothing can change inside the period: constant deflection
            plant.fly(self.act.delta)
            self.u_period = u
        else:
            changed = False
            acc = [u[0], u[1]]
            for i in range(1, N):
                s = (base + i) / denom
                if self.events or (self.schedule and self.schedule[0][0] <= s + EPS):
                    self._process_due(s)
                self._update_failsafe(s)
                ui = self._u_effective()
                self.act.queue(s, ui)
                changed = changed or ui != u
                acc[0] += ui[0]
                acc[1] += ui[1]
            plant.fly(self.act.period_deltas())
            # the command applied over the period: the one held throughout (a lost or late
            # command: the previous one), or the sub-step mean when one arrived within it
            self.u_period = (acc[0] / N, acc[1] / N) if changed else u
