"""The supervision logic of one vehicle, sans-IO: samples and times in, actions out.

In the style of h11: no clock, no socket, no event loop. The caller (``service.py``'s asyncio
glue, or a test) hands every telemetry sample with the loop time it is handled at, and gets back
what to do, as typed actions::

    sup = Supervisor(cfg, "uav1", core_api)
    for act in sup.start():                    # StartDesign when the rate is configured
        ...
    acts = sup.on_sample(sample, now)          # [Command, alerts..., StatusText...]
    sup.on_sent(sent_at, now, tick_us)         # the command left at sent_at: loop bookkeeping
    sup.on_design_ready(design, core, now)     # the design asked for by StartDesign is built
    sup.on_watchdog(due, now)                  # [LinkLost, ResetPairer] after a silence
    sup.on_heartbeat(now)                      # the vehicle's HEARTBEAT (lockstep: it lives)
    sup.on_probe(due, now)                     # the loop-lag probe ran (woke at now, due at due)
    sup.on_repeat(time_usec)                   # a lockstep vehicle re-sent the last sample
    sup.on_setpoint(payload, now)              # a Zenoh setpoint put: [StatusText | refusal]
    sup.on_heading_command(p1, p2, now)        # MAVLink MAV_CMD_GUIDED_CHANGE_HEADING
    sup.on_attitude_target(mask, q, now)       # MAVLink SET_ATTITUDE_TARGET: a roll setpoint
    sup.on_stop(now)                           # the service stops: the last alerts held
    status = sup.status(now)                   # a frozen Status of copies (records.py)

Actions: :class:`Command` (answer a sample: normalised aileron, rudder), alert records
(``records.Alert``: publish), :class:`StatusText` (MAVLink STATUSTEXT), :class:`StartDesign`
(design at a rate in a worker, then ``on_design_ready``), :class:`SetPeriod` (the pairer's
period), :class:`ResetPairer` (forget the timeline), :class:`Stop` (``--duration`` reached, or
a fatal error naming its flag or config key).

What it owns (the service's module docstring explains each): rate inference and checking, the
gap policy (``service.max_predicted_periods`` samples predicted, a longer gap resynchronises the
estimators, ``Core.resync``), half-sample filling from ``core.y_pred``, the applied input, the
settle window after every estimator restart (:class:`Settle`), lateness and stall handling
(``JITTER_PERIODS``, the lag probe), the loop statistics, the events-to-alerts mapping and
STATUSTEXT, link lost / restored, setpoints (``setpoint.py`` checks them; a refused one is a
``setpoint_refused`` alert and a log line, never acted on, the alerts at most one per source and
reason per ``tracking.refusal_alert_interval_s`` with their count (``setpoint.RefusalAlerts``;
the watchdog sends what a flood left over, ``on_stop`` what is still held when the service
stops); an accepted one goes to the core, and to every core
designed later; the same setpoint again (a ground station streaming it) changes nothing).
Logging goes through the process's ``QueueHandler``.
"""
from __future__ import annotations

import array
import collections
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

import config
from ftc_mavlink import SERVO_HALF_RANGE_US
from ftc_mavlink import mavlink as mavlink2

from .records import (
    Alert,
    ControllerSwitched,
    FaultCleared,
    FaultDetected,
    FaultInfo,
    FaultRecord,
    FaultUnrecoverable,
    LinkLost,
    LinkRestored,
    LoopStats,
    SetpointRefused,
    Status,
)
from .setpoint import (
    Refusal,
    RefusalAlerts,
    Setpoint,
    from_attitude_target,
    from_command,
    parse_json,
)
from .telemetry import RateLimitedLog, Sample

if TYPE_CHECKING:
    from .core.heading import HeadingKinematics, SetpointSlew, TurnKinematics

__all__ = ["Supervisor", "Settle", "infer_rate", "Command", "StatusText", "StartDesign",
           "SetPeriod", "ResetPairer", "Stop", "Action", "ACTUATOR_NAMES", "default_core"]

log = logging.getLogger("ftc_service.service")

ACTUATOR_NAMES = ("aileron", "rudder")
INFER_SAMPLES = 5          # telemetry samples used to infer the rate when service.rate_hz = 0
_F64 = np.dtype(np.float64)   # the builtin descriptor (an identity test, not a dtype comparison)
TICK_WINDOW = 2000         # ticks in the sliding window of the loop statistics
LAT_BIN_US = 5.0           # the run's sample-to-command latency histogram: bin width (us) ...
LAT_BINS = 20_000          # ... and bins (the last one holds every latency beyond 100 ms)
LATE_REANCHOR = 100        # consecutive late ticks after which the vehicle clock is re-anchored
LAG_PROBE_S = 0.005        # loop-lag probe interval (tells a stalled loop from network delay)
JITTER_PERIODS = 4         # network lateness tolerated as jitter (beyond: handled as a stall)


# ----------------------------------------------------------------------------------- actions
@dataclass(frozen=True)
class Command:
    """Answer sample ``time_usec`` with these surface commands, normalised to [-1, 1] of the
    limits (HIL_ACTUATOR_CONTROLS ``controls[0]``, ``controls[2]``)."""
    time_usec: int
    aileron: float
    rudder: float


@dataclass(frozen=True)
class StatusText:
    """A MAVLink STATUSTEXT for ground stations (severity ``MAV_SEVERITY_*``)."""
    severity: int
    text: str


@dataclass(frozen=True)
class StartDesign:
    """Design the core at ``rate_hz`` (a worker thread), then call ``on_design_ready``."""
    rate_hz: float


@dataclass(frozen=True)
class SetPeriod:
    """The telemetry period is known (s): the pairer joins halves within half of it."""
    period_s: float


@dataclass(frozen=True)
class ResetPairer:
    """Forget the telemetry timeline (the vehicle's clock may restart)."""


@dataclass(frozen=True)
class Stop:
    """Stop the service: ``fatal`` None at the end of ``--duration``, else the one-line cause
    (exit 2)."""
    fatal: str | None = None


Action = Command | StatusText | StartDesign | SetPeriod | ResetPairer | Stop | Alert


# ------------------------------------------------------------------------------------ helpers
class Settle:
    """The start-up window after every (re)start of the estimators (service module docstring):
    a detection inside it re-initialises the core instead of becoming an alert."""

    def __init__(self, samples: int):
        self.samples = max(0, int(samples))
        self.left = 0
        self.resets = 0
        self.blind = False

    def restart(self) -> None:
        self.left = self.samples
        self.blind = False

    def filter(self, core: Any, events: int, detected_bit: int, reported: bool = False) -> int:
        """The events of this step to act on (0 if the detection was the transient).

        ``reported``: this sample carried the vehicle's applied input. While every sample of the
        window did, the core knew how the first command really acted, so a detection is not
        that transient and stands."""
        if self.left <= 0:
            return events
        self.left -= 1
        self.blind = self.blind or not reported
        # a declaration whose alert still waits for the sensor/surface decision
        # (``[isolation] sensors``) is one too: it would go out after the window
        pending = bool(core.alert_pending[0])
        if (events & detected_bit or pending) and self.blind:
            core.reset()
            self.resets += 1
            return 0
        return events


def infer_rate(times_us: list[int]) -> float:
    """Telemetry rate (Hz) from consecutive sample timestamps (us), robust to a lost sample."""
    dts = np.diff(np.asarray(times_us, dtype=float))
    dts = dts[dts > 0]
    if dts.size == 0:
        raise ValueError("no increasing timestamps")
    base = float(np.min(dts))
    ok = dts[np.abs(dts / base - np.round(dts / base)) < 0.2]
    periods = ok / np.round(ok / base)         # a lost sample shows as a double period
    rate = 1e6 / float(np.median(periods))
    for nice in (round(rate), round(rate, 1)):
        if nice > 0 and abs(rate - nice) / nice < 2e-3:
            return float(nice)
    return rate


CoreApi = tuple[Callable[..., Any], Callable[[Any], Any], dict]


def default_core() -> CoreApi:
    """The numerical core: (design_fn, core_factory, constants)."""
    from . import core as core_mod
    from .core.design import design
    consts = {
        "KINDS": tuple(core_mod.KINDS),
        "EVENT_DETECTED": core_mod.EVENT_DETECTED,
        "EVENT_CLEARED": core_mod.EVENT_CLEARED,
        "EVENT_SWITCHED": core_mod.EVENT_SWITCHED,
        "EVENT_UNRECOVERABLE": core_mod.EVENT_UNRECOVERABLE,
    }
    # the applied input comes in SERVO_OUTPUT_RAW µs: one µs is the report's resolution
    def make(d):
        c = core_mod.Core(d, batch=1,
                          applied_resolution_rad=d.model.limit_rad / SERVO_HALF_RANGE_US)
        if c.kernel_refused:        # a design the compiled kernel does not implement: say so
            log.info("core kernel: %s", c.kernel_refused)
        for note in d.notes:        # what the design left out of the configuration
            log.warning("core design at %g Hz: %s", d.rate_hz, note)
        return c
    return design, make, consts


# --------------------------------------------------------------------------------- supervisor
class Supervisor:
    """One vehicle's supervision logic (module docstring). ``consts``: the core's ``KINDS`` and
    event bits (``default_core()[2]``)."""

    def __init__(self, cfg: config.Config, vehicle: str, consts: dict, *,
                 lockstep: bool = False, duration_s: float | None = None,
                 heading_kinematics: bool = False):
        self.cfg = cfg
        self.vehicle = vehicle
        self.lockstep = lockstep
        self.duration_s = duration_s
        self.scfg = cfg.service
        self.set_limits(cfg.actuators.limit_rad)
        self.KINDS: tuple[str, ...] = tuple(consts["KINDS"])
        self.EV_DET = int(consts["EVENT_DETECTED"])
        self.EV_CLR = int(consts["EVENT_CLEARED"])
        self.EV_SW = int(consts["EVENT_SWITCHED"])
        self.EV_UNR = int(consts["EVENT_UNRECOVERABLE"])
        self._now = 0.0                         # loop time of the input being handled
        self.errors = RateLimitedLog(log, 5.0, clock=lambda: self._now)
        # stalls, gaps and catch-ups: a loaded host meets them many times a second (one line
        # per reason per 5 s of loop time, with the count; the counters keep every one)
        self.timing = RateLimitedLog(log, 5.0, clock=lambda: self._now, what="timing")

        # core
        self.design: Any = None
        self.core: Any = None
        self.model_names: tuple[str, ...] = ()
        self.rate_hz: float | None = cfg.service.rate_hz or None
        self.rate_source = "config" if self.rate_hz else "telemetry"
        self.period_us: float | None = 1e6 / self.rate_hz if self.rate_hz else None
        self._infer_times: list[int] = []
        self._verify_times: list[int] = []
        self._verifying = self.rate_source == "config"
        self.designing = False
        self.held: Sample | None = None         # lockstep: the sample waiting for the design
        self._invalid = np.zeros(1, dtype=bool)

        # loop state
        self.last_t_us: int | None = None       # last sample flown by the core
        self._last_seen_us: int | None = None   # last sample accepted at all
        self.last_rx: float | None = None       # loop time of the last accepted sample
        self.last_tx = 0.0                      # loop time of the last command sent
        self.last_hb: float | None = None       # loop time of the vehicle's last HEARTBEAT
        self._last_cmd: Command | None = None
        self.lost = False
        self.lost_at: float | None = None
        self.last_res: Any = None
        self._last_uf = (0.0, 0.0)                # the last command (rad): see last_u
        self.vehicle_elapsed = 0.0
        self.fault: FaultRecord | None = None
        self.faults: dict[str, FaultRecord] = {}    # every active fault by part, oldest first
        self.alert_seq = 0
        self.status_seq = 0
        self.alerts: collections.deque[Alert] = collections.deque(maxlen=10_000)  # bounded
        self.counters: collections.Counter[str] = collections.Counter()
        # sliding windows (µs): array.array, whose item store is a C store of a Python float
        # (a numpy item store is several times dearer; loop_stats copies them into arrays)
        self._tick_us = array.array("d", bytes(8 * TICK_WINDOW))
        self._lat_us = array.array("d", bytes(8 * TICK_WINDOW))
        self._late_us = array.array("d", bytes(8 * TICK_WINDOW))
        self._lat_hist = array.array("q", bytes(8 * LAT_BINS))     # over the whole run
        self._off_base: float | None = None
        self._late_run = 0
        self._behind = False                    # real time: the loop stalled, catching up
        self._stall_blind = False               # ... and met a sample without the applied input
        self._probe_t: float | None = None      # loop time the lag probe last ran
        self._kernel_rx: bool | None = None     # the last tick's sample had a kernel receive time
        self._stall_seen = -math.inf            # loop time a blocked loop was last noticed
        self._settle = Settle(0)                # start-up window, sized once the rate is known
        self.n_ticks = 0
        self._rate_marks: collections.deque[tuple[float, int]] = collections.deque(maxlen=64)
        self._pending: Sample | None = None     # the sample whose command awaits on_sent
        self.stopped: Stop | None = None
        self.setpoint: Setpoint | None = None   # tracked (None: regulation to zero)
        self._refusals = RefusalAlerts(cfg.tracking.refusal_alert_interval_s)
        # the heading kinematics taken out of psi (core/heading.py): on for a JSBSim airframe
        self._hk_on = bool(heading_kinematics)
        self._hk: HeadingKinematics | None = None   # the design's, once it is ready
        self._hk_sent = 0.0                     # the offset the core's heading setpoint has
        # ... the turn kinematics fed to the core's predictions (heading.TurnKinematics), and
        # the setpoint prefilter (heading.SetpointSlew), built with the design
        self._tk: TurnKinematics | None = None
        self._slew: SetpointSlew | None = None
        self._slewing = False                   # the core's setpoint is the slewed reference
        self._last_y: np.ndarray | None = None  # the last measured y (before the transform)

    @property
    def pending(self) -> Sample | None:
        """The sample whose command :meth:`on_sample` returned and :meth:`on_sent` has not yet
        been told of (read-only; None between ticks)."""
        return self._pending

    @property
    def last_u(self) -> np.ndarray:
        """The last command computed, [aileron, rudder] (rad; a new array)."""
        return np.array(self._last_uf)

    # ================================================================== inputs
    def start(self) -> list[Action]:
        """At start: a configured rate designs at once (the pairer learns the period only once
        the telemetry has confirmed it: a wrong configured rate must not merge samples)."""
        return self._start_design(self.rate_hz) if self.rate_hz else []

    def set_limits(self, limits_rad: Any) -> None:
        """The command limits (rad) of the airframe flown (its configuration, once trimmed)."""
        self.limits = np.asarray(limits_rad, dtype=float)
        self._limits = (float(self.limits[0]), float(self.limits[1]))   # (the tick's floats)

    def on_sample(self, s: Sample, now: float) -> list[Action]:
        """One telemetry sample, handled at loop time ``now`` (s): the actions, a
        :class:`Command` first when the sample is answered (then call :meth:`on_sent`)."""
        self._now = now
        out: list[Action] = []
        if self.stopped is not None:
            return out                  # stopping (e.g. --duration reached): answer nothing
        if self.lost:
            self._restored(s, now, out)
        self.last_rx = now
        if self._last_seen_us is not None and s.time_usec > self._last_seen_us:
            self.vehicle_elapsed += (s.time_usec - self._last_seen_us) * 1e-6
        self._last_seen_us = s.time_usec
        if self.core is None:
            self._startup_sample(s, now, out)
            return out
        if self._verifying:
            self._verify_times.append(s.time_usec)
            if len(self._verify_times) >= INFER_SAMPLES:
                self._check_rate(out)
                if self.core is None:           # re-designing at the vehicle's new rate
                    self._startup_sample(s, now, out)
                    return out
        self._tick(s, now, out)
        return out

    def on_sent(self, sent_at: float, now: float, tick_us: float) -> list[Action]:
        """The command of the last :meth:`on_sample` left at loop time ``sent_at``; the tick
        took ``tick_us`` (µs of compute, measured by the caller) and ends at ``now``: latency,
        lateness, missed ticks and stalls (service module docstring), ``--duration``."""
        self._now = now
        self.last_tx = sent_at
        s, self._pending = self._pending, None
        out: list[Action] = []
        if s is None:
            return out
        assert self.period_us is not None
        i = self.n_ticks % TICK_WINDOW
        self._tick_us[i] = tick_us
        lat = (now - s.arrived) * 1e6 if s.arrived else tick_us
        self._lat_us[i] = lat
        j = int(lat * (1.0 / LAT_BIN_US))
        self._lat_hist[j if j < LAT_BINS else LAT_BINS - 1] += 1
        late = self._lateness_us(s)
        self._late_us[i] = late
        if s.arrived_kernel is not self._kernel_rx:
            self._kernel_rx = s.arrived_kernel
            self._probe_t = None                # (the probe ran while wanted: probe_wanted)
        self.n_ticks += 1
        period = self.period_us
        # ours: we answered more than a period after the sample reached this host (its kernel
        # receive time: a blocked loop that read it late shows here); else it came late
        ours = lat > period
        if period < late:
            if s.arrived_kernel and not ours:
                self.counters["late_network"] += 1      # late before it reached us
                if late <= JITTER_PERIODS * period:
                    late = 0.0                          # jitter: no stall handling
            elif late <= JITTER_PERIODS * period and not s.arrived_kernel \
                    and not self._loop_stalled(late, now):
                self.counters["late_network"] += 1      # (no kernel time: the lag probe says)
                late = 0.0
        if ours or (late > period and not s.arrived_kernel):
            self.counters["missed"] += 1
        if late > period and not self._behind:
            self._behind = True
            self.counters["stalls"] += 1
            stalled = ours or not s.arrived_kernel
            self.timing("loop_stalled" if stalled else "sample_late",
                        f"tick at t={s.t:.3f}s left {late * 1e-3:.1f} ms late (vehicle clock)")
        self._check_duration(out)
        return out

    def on_repeat(self, time_usec: int) -> list[Action] | None:
        """The vehicle sent the sample we last answered again: in lockstep it is still waiting
        for that answer (lost on the way), so repeat it; the core is not stepped again.
        The actions (the command again) if taken; also taken (no action) if it is the sample
        held for the design under way (answered when the design is ready): the re-sent copy is
        used, not a duplicate. None: not taken (a duplicate)."""
        if self.lockstep and self.held is not None and self.held.time_usec == time_usec:
            self.counters["repeat_while_designing"] += 1
            return []
        if self.lockstep and self._last_cmd is not None \
                and self._last_cmd.time_usec == time_usec and not self.lost:
            self.counters["reanswered"] += 1
            return [self._last_cmd]
        return None

    def on_setpoint(self, payload: bytes, now: float) -> list[Action]:
        """A put on ``<prefix>/<id>/setpoint`` (its payload bytes): acted on, or refused."""
        return self._setpoint(parse_json(payload, self.cfg.tracking.max_roll_rad), now)

    def on_heading_command(self, param1: float, param2: float, now: float
                           ) -> tuple[list[Action], bool]:
        """A COMMAND_LONG MAV_CMD_GUIDED_CHANGE_HEADING: (actions, accepted)."""
        sp = from_command(param1, param2, self.cfg.tracking.max_roll_rad)
        return self._setpoint(sp, now), isinstance(sp, Setpoint)

    def on_attitude_target(self, type_mask: int, q: Any, now: float) -> list[Action]:
        """A SET_ATTITUDE_TARGET (``type_mask``, ``q`` = w, x, y, z): a roll setpoint, or
        refused (``setpoint.from_attitude_target``)."""
        return self._setpoint(from_attitude_target(type_mask, q, self.cfg.tracking.max_roll_rad),
                              now)

    def _setpoint(self, sp: Setpoint | Refusal, now: float) -> list[Action]:
        self._now = now
        out: list[Action] = []
        t = (self.last_t_us or 0) * 1e-6
        if isinstance(sp, Refusal):
            self.counters["setpoints_refused"] += 1
            self.errors(f"setpoint_refused_{sp.code}",
                        f"setpoint refused ({sp.source}): {sp.reason}", logging.WARNING)
            n = self._refusals.refuse(sp, now)
            if n:
                self._refusal_alert(out, sp, n, t)
            return out
        self.counters["setpoints"] += 1
        new = sp if sp.mode is not None else None
        if new == self.setpoint:        # the same again (a GCS streaming it): nothing changes
            self.counters["setpoints_repeated"] += 1
            return out
        self.setpoint = new
        st = sp.as_status()
        what = ("none (regulation to zero)" if st is None else
                f"{sp.mode} {st[f'{sp.mode}_deg']:.1f} deg")
        log.info("setpoint from %s at t=%.3fs: %s", sp.source, t, what)
        self._apply_setpoint(start=True)
        out.append(StatusText(mavlink2.MAV_SEVERITY_NOTICE, f"FTC setpoint {what}"[:50]))
        return out

    def _refusal_alert(self, out: list[Action], r: Refusal, count: int, t: float) -> None:
        """The ``setpoint_refused`` alert of ``count`` refusals (the latest ``r``); a MAVLink
        one also as STATUSTEXT (SET_ATTITUDE_TARGET has no ACK)."""
        self._alert(out, SetpointRefused, t, reason=r.reason, source=r.source, code=r.code,
                    count=count)
        if r.source == "mavlink":
            more = f" x{count}" if count > 1 else ""
            out.append(StatusText(mavlink2.MAV_SEVERITY_WARNING,
                                  f"FTC setpoint refused{more}: {r.code}"[:50]))

    def _refusals_due(self, now: float) -> list[Action]:
        """The refusal alerts a flood left held once their interval has passed."""
        out: list[Action] = []
        if self._refusals.pending:
            t = (self.last_t_us or 0) * 1e-6
            for r, n in self._refusals.due(now):
                self._refusal_alert(out, r, n, t)
        return out

    def on_stop(self, now: float) -> list[Action]:
        """The service stops (``--duration`` reached, a signal, a fatal error): the alerts still
        held (the refusal counts of a flood whose interval has not passed), so that every
        refusal is counted in an alert; call it while the bus and the link are still open."""
        self._now = now
        out: list[Action] = []
        if self._refusals.pending:
            t = (self.last_t_us or 0) * 1e-6
            for r, n in self._refusals.flush():
                self._refusal_alert(out, r, n, t)
        return out

    def _apply_setpoint(self, start: bool = False) -> None:
        """Hand the setpoint to the core (kept across resets; a new core gets it too); with
        ``start`` (a new setpoint, a new design) through the prefilter from the last measured
        heading / roll (``heading.SetpointSlew``; the tick moves it on)."""
        core = self.core
        fn = getattr(core, "set_setpoint", None)
        if fn is None:
            return
        sp = self.setpoint
        if start:
            y = self._last_y
            self._slewing = False
            if sp is not None and self._slew is not None and y is not None:
                cur = float(y[4] if sp.mode == "heading" else y[3])
                self._slew.start(sp.mode, sp.value_rad, np.array([cur]))
                self._slewing = bool(self._slew.active[0])
        c = 0.0 if self._hk is None else float(self._hk.offset_rad[0])
        self._hk_sent = c
        ref = 0.0 if sp is None else (float(self._slew.ref[0]) if self._slewing and
                                      self._slew is not None else sp.value_rad)
        value = 0.0 if sp is None else ref - (c if sp.mode == "heading" else 0.0)
        try:
            fn(None if sp is None else sp.mode, value)
        except ValueError as exc:       # setpoint.py checked it: the core's limits differ
            self.errors("setpoint_core", f"setpoint not taken by the core: {exc}")

    def on_design_ready(self, design: Any, core: Any, now: float) -> list[Action]:
        """The design asked for by :class:`StartDesign` is built: install it; a sample held
        meanwhile (lockstep) is answered now."""
        self._now = now
        self.designing = False
        self.design, self.core = design, core
        from .core.heading import HeadingKinematics, SetpointSlew, TurnKinematics
        A = getattr(getattr(design, "model", None), "A", None)
        self._hk = HeadingKinematics(1, float(np.asarray(A)[4, 2]) if A is not None else 1.0,
                                     enabled=self._hk_on and A is not None)
        T_s = getattr(getattr(design, "model", None), "T_s", None)
        J = design.cfg.model.inertia_kg_m2      # () on an airframe without them: coupling off
        self._tk = (TurnKinematics(np.asarray(A, float), float(T_s), inertia_kg_m2=J)
                    if self._hk_on and A is not None and T_s is not None else None)
        tc = self.cfg.tracking
        self._slew = SetpointSlew(1, tc.heading_slew_rad_s, tc.roll_slew_rad_s, tc.max_roll_rad)
        self._apply_setpoint(start=True)
        names = getattr(design, "model_names", None)
        self.model_names = tuple(names) if names is not None else tuple(self.cfg.mmst.models)
        assert self.rate_hz is not None
        log.info("design ready at %g Hz: %d models %s", self.rate_hz, len(self.model_names),
                 ",".join(self.model_names))
        self._settle = Settle(round(self.scfg.settle_s * self.rate_hz))
        self._settle.restart()
        self.last_tx = now                  # the vehicle may have waited on us: restart the clock
        held, self.held = self.held, None
        if held is None:
            return []
        # startup, not a loop overrun: measure its latency from now
        held.arrived = 0.0
        self.last_t_us = None
        self._last_seen_us = None
        return self.on_sample(held, now)

    def on_design_failed(self, message: str) -> list[Action]:
        """The design could not be built: stop with the cause."""
        self.designing = False
        return [self._fail(message)]

    def on_probe(self, due: float, now: float) -> None:
        """The loop-lag probe, due at ``due``, ran at ``now``: late by more than a period, the
        loop was blocked."""
        if self.period_us is not None and now - due > self.period_us * 1e-6:
            self._stall_seen = now
        self._probe_t = now

    def probe_wanted(self) -> bool:
        """Does the loop-lag probe (:meth:`on_probe`) tell anything now? Only in real time
        when the last sample came without the kernel's receive time: with it a blocked loop
        shows in the sample's own latency, and in lockstep no sample is late (the vehicle's
        clock waits for us); nor before the first tick."""
        return not self.lockstep and self._kernel_rx is False

    def on_heartbeat(self, now: float) -> None:
        """The vehicle's HEARTBEAT was received at loop time ``now`` (s). In lockstep it shows
        the vehicle alive while its clock stands still (:meth:`loss_timeout_s`)."""
        self.last_hb = now

    def loss_timeout_s(self) -> float:
        """Silence (wall clock, s) after which the link is lost.

        Real time: ``service.link_loss_periods`` telemetry periods (the vehicle's clock is the
        wall clock). Lockstep: ``service.lockstep_link_loss_s``, of silence from the vehicle
        -- no telemetry and no HEARTBEAT (:meth:`on_heartbeat`). A lockstep vehicle's period
        is of its own time, which stands still while it waits for us or is itself slow (a
        loaded machine stalls a simulator for a third of a second), so periods of wall-clock
        silence say nothing about the link; what a live vehicle does say on the wall clock
        is its HEARTBEAT, 1 Hz (INTERFACES.md), which a lockstep simulator keeps sending, and
        re-sends its pending sample with, while it waits. The default 3 s is 3 heartbeat
        periods (MAVLink's heartbeat protocol: a peer is disconnected after a few missed
        heartbeats; 4-5 on RF links). Vehicle time cannot time it: none passes in a silence."""
        if self.lockstep:
            return float(self.scfg.lockstep_link_loss_s)
        period = (self.period_us or 1e4) * 1e-6
        return float(self.scfg.link_loss_periods * period)

    def _last_heard(self) -> float:
        """Loop time of the last sign of the link: telemetry, our command, and in lockstep the
        vehicle's HEARTBEAT (:meth:`loss_timeout_s`). Only with ``last_rx`` set."""
        assert self.last_rx is not None
        t = max(self.last_rx, self.last_tx)
        if self.lockstep and self.last_hb is not None and self.last_hb > t:
            t = self.last_hb
        return t

    def watchdog_quiet_until(self) -> float | None:
        """The loop time before which :meth:`on_watchdog` cannot find the link lost: the last
        sign of the link (telemetry, command, lockstep: HEARTBEAT) plus :meth:`loss_timeout_s`.
        None when it may at any time, is not watching now (no telemetry yet, lost, designing,
        a sample held) or holds setpoint refusal alerts to send once their interval has
        passed."""
        if self.lost or self.last_rx is None or self.designing or self.held is not None \
                or self._refusals.pending:
            return None
        return self._last_heard() + self.loss_timeout_s()

    def on_watchdog(self, due: float, now: float) -> list[Action]:
        """The link watchdog, due at ``due``, runs at ``now``: link lost after a silence of
        :meth:`loss_timeout_s` (not while we were stalled ourselves, nor while we hold a sample
        or design: that silence is ours, not the link's)."""
        self._now = now
        out = self._refusals_due(now)       # (setpoint refusal alerts held by a flood)
        timeout = self.loss_timeout_s()
        if now - due > timeout / 2:
            return out          # we were stalled ourselves: let the queued datagrams in first
        if self.lost or self.last_rx is None or self.designing or self.held is not None:
            return out
        silence = now - self._last_heard()
        if silence <= timeout:
            return out
        return out + self._lost(silence)

    # ================================================================== the tick
    def _tick(self, s: Sample, now: float, out: list[Action]) -> None:
        core = self.core
        assert self.period_us is not None
        if self.last_t_us is not None:
            k = round((s.time_usec - self.last_t_us) / self.period_us)
            if k <= 0:
                # closer than half a period to the last one: answer it as the next sample
                self.errors("off_grid", f"sample t={s.t:.6f}s only "
                                        f"{(s.time_usec - self.last_t_us) * 1e-3:.3f} ms after "
                                        f"the last", logging.INFO)
                self.counters["off_grid"] += 1
                k = 1
            missing = k - 1
            if missing:
                if missing <= self.scfg.max_predicted_periods:
                    try:
                        for _ in range(missing):
                            core.step(np.array(core.y_pred, dtype=float), self._invalid)
                    except Exception as exc:
                        self._core_error(exc)
                        return
                    self.counters["predicted"] += missing
                else:
                    self.counters["resyncs"] += 1
                    self.timing("gap", f"gap of {missing} samples at t={s.t:.3f}s (> service."
                                f"max_predicted_periods={self.scfg.max_predicted_periods}): "
                                "re-initialising the estimators")
                    core.resync()       # estimators only: a declared fault stays declared
                    self._settle.restart()
                    self._heading_restart()
        applied = self._applied_input(s)
        # None: every row valid (Core.step's default; the kernel path then skips a mask)
        valid: np.ndarray | None = None
        if self._behind:
            # the commands of a stalled stretch reached the vehicle late (it held the previous
            # one meanwhile). A sample that reports what the vehicle applied is tested as usual
            # (the core corrects its assumption); one that does not cannot be matched with the
            # core's assumption: predict only until we are on time again, and then (only if
            # such a sample was met) re-initialise the estimators
            if self._pre_lateness_us(s, now) <= 0.5 * self.period_us:     # hysteresis
                self._behind = False
                if self._stall_blind:
                    self.counters["resyncs"] += 1
                    self.timing("caught_up", f"loop caught up at t={s.t:.3f}s after a stall: "
                                "re-initialising the estimators")
                    core.resync()
                    self._settle.restart()
                    self._heading_restart()
                self._stall_blind = False
            elif applied is None:
                valid = self._invalid
                self._stall_blind = True
                self.counters["predicted_late"] += 1
            else:
                self.counters["late_reported"] += 1
        y = s.y
        if not (s.have_att and s.have_aoa):
            y = y.copy()
            m = np.isnan(y)
            y[m] = np.asarray(core.y_pred, dtype=float)[0, m]
            self.counters["filled"] += 1
        self._last_y = y
        if self._slewing and self._slew is not None:      # the prefiltered setpoint moves on
            self._slew.update(self.period_us * 1e-6)
            self._slewing = bool(self._slew.active[0])
            self._apply_setpoint()
        if self._hk is not None and self._hk.enabled:
            y = self._heading_transform(s, y)
        try:
            # applied_valid: by default its finite rows (_applied_input checked it is finite)
            if applied is None:
                res = core.step(y[None, :], valid)
            else:
                res = core.step(y[None, :], valid, u_applied=applied)
            shift = getattr(core, "shift_prediction", None)
            if self._tk is not None and shift is not None and s.have_att:
                shift(self._tk.increment(np.array([s.q_rad_s]), y[2:3], y[3:4],
                                         np.array([s.theta_rad]), y[1:2]), valid)
        except Exception as exc:
            self._core_error(exc)
            return
        u0, u1 = res.u[0].tolist()      # (Python floats: one call rather than four)
        if not (math.isfinite(u0) and math.isfinite(u1)):
            self.errors("core_nonfinite", f"command {[u0, u1]} at t={s.t:.3f}s; sending "
                                          "neutral")
            u0 = u1 = 0.0
        la, lr = self._limits
        out.append(self._command(s.time_usec, min(max(u0 / la, -1.0), 1.0),
                                 min(max(u1 / lr, -1.0), 1.0), now))
        self._pending = s
        self._last_uf = (u0, u1)
        self.last_res = res
        self.last_t_us = s.time_usec
        ev = int(res.events[0])
        if self._settle.left:
            ev = self._settle.filter(core, ev, self.EV_DET, reported=applied is not None)
            if self._settle.resets != self.counters["settle_resets"]:
                self.counters["settle_resets"] = self._settle.resets
                self._heading_restart()
                log.warning("detection at t=%.3fs within service.settle_s of an estimator "
                            "restart: start-up transient, estimators re-initialised", s.t)
        if ev:
            self._events(res, s, ev, out)

    def _heading_transform(self, s: Sample, y: np.ndarray) -> np.ndarray:
        """The psi the core sees and its heading setpoint: the measured psi minus the
        integrated heading kinematics (``ftc_service.core.heading`` eq. 3), the setpoint shifted
        by the same offset. A psi filled from the core's prediction is in the core's frame
        already (not shifted again)."""
        assert self.period_us is not None and self._hk is not None
        dt = (self.period_us if self.last_t_us is None
              else max(0.0, float(s.time_usec - self.last_t_us))) * 1e-6
        c = float(self._hk.update(np.array([s.q_rad_s]), y[2:3], y[3:4],
                                  np.array([s.theta_rad]), dt)[0])
        if s.have_att and c != 0.0:
            y = y.copy()
            y[4] -= c
        if c != self._hk_sent and self.setpoint is not None and self.setpoint.mode == "heading":
            self._apply_setpoint()
        return y

    def _heading_restart(self) -> None:
        """The estimators restarted: the heading offset restarts at 0 (and the setpoint)."""
        if self._hk is not None:
            self._hk.reset()
        if self._hk_sent != 0.0:
            self._apply_setpoint()

    def _command(self, time_usec: int, a: float, r: float, now: float) -> Command:
        cmd = Command(time_usec, a, r)
        self._last_cmd = cmd
        self.last_tx = now
        return cmd

    def _applied_input(self, s: Sample) -> np.ndarray | None:
        """(1, 2) rad: the input the vehicle reports it applied over the period that ended at
        ``s`` (None when the sample does not carry one, or carries a bad one: the core then
        keeps assuming the command it sent). (Checked on Python floats: numpy calls on two
        values cost ~50 us a tick with the caches cold between ticks, issue 13.)"""
        a = getattr(s, "applied", None)
        if a is None:
            return None
        if type(a) is not np.ndarray or a.dtype is not _F64 or a.ndim != 1:
            a = np.asarray(a, dtype=float).reshape(-1)     # (the link's is already this)
        la, lr = self._limits
        ok = a.shape == (2,)
        if ok:
            a0, a1 = a.tolist()
            ok = (math.isfinite(a0) and math.isfinite(a1)
                  and abs(a0) <= la * (1.0 + 1e-6) + 1e-9 and abs(a1) <= lr * (1.0 + 1e-6) + 1e-9)
        if not ok:
            self.errors("bad_applied", f"applied input {a} at t={s.t:.3f}s ignored")
            self.counters["bad_applied"] += 1
            return None
        self.counters["applied"] += 1
        u0, u1 = self._last_uf
        if abs(a0 - u0) > la / SERVO_HALF_RANGE_US or abs(a1 - u1) > lr / SERVO_HALF_RANGE_US:
            self.counters["applied_held"] += 1      # not what we sent last: lost or late
        return a[None, :]

    def _loop_stalled(self, late_us: float, now: float) -> bool:
        """Was our loop blocked recently enough to explain ``late_us`` of lateness? (Else the
        sample came late through the network.)"""
        assert self.period_us is not None
        period = self.period_us * 1e-6
        if self._probe_t is not None and now - self._probe_t > LAG_PROBE_S + period:
            self._stall_seen = now              # the probe has not run: we are blocked right now
        return now - self._stall_seen <= late_us * 1e-6 + 2 * period

    def _pre_lateness_us(self, s: Sample, now: float) -> float:
        """Lateness of a sample as it starts its tick (real time; see _lateness_us)."""
        if self.lockstep or self._off_base is None:
            return 0.0
        return (now - s.t - self._off_base) * 1e6

    def _lateness_us(self, s: Sample) -> float:
        """Real time: how much later than the best seen this command left, against the vehicle
        clock. A stalled loop reads its queued datagrams late, which the arrival-based latency
        cannot see; this can. (Lockstep: 0, the vehicle clock waits for us.)"""
        if self.lockstep:
            return 0.0
        assert self.period_us is not None
        off = self.last_tx - s.t
        if self._off_base is not None:
            # follow a slow drift between the two clocks (up to 100 ppm) without forgetting a stall
            self._off_base += 1e-4 * self.period_us * 1e-6
        if self._off_base is None or off < self._off_base:
            self._off_base = off
            self._late_run = 0
            return 0.0
        late = (off - self._off_base) * 1e6
        if late > self.period_us:
            self._late_run += 1
            if self._late_run > LATE_REANCHOR:   # the vehicle re-anchored its clock
                self._off_base = off
                self._late_run = 0
        else:
            self._late_run = 0
        return late

    def _check_duration(self, out: list[Action]) -> None:
        if self.stopped is None and self.duration_s is not None \
                and self.vehicle_elapsed >= self.duration_s - 1e-9:
            self.stopped = Stop()
            out.append(self.stopped)

    def _fail(self, msg: str) -> Stop:
        log.error("%s", msg)
        if self.stopped is None or self.stopped.fatal is None:
            self.stopped = Stop(msg)
        return self.stopped

    def _core_error(self, exc: Exception) -> None:
        self.counters["core_errors"] += 1
        self.errors("core_error", repr(exc), logging.ERROR)

    # ================================================================== rate and design
    def _startup_sample(self, s: Sample, now: float, out: list[Action]) -> None:
        """Before the core exists: answer with neutral commands, infer the rate, design."""
        if self.designing:
            if self.lockstep:
                self.held = s       # answered by the core once the design is ready
            else:
                out.append(self._command(s.time_usec, 0.0, 0.0, now))
            return
        out.append(self._command(s.time_usec, 0.0, 0.0, now))
        self._check_duration(out)
        self._infer_times.append(s.time_usec)
        if len(self._infer_times) >= INFER_SAMPLES:
            try:
                rate = infer_rate(self._infer_times)
            except ValueError:
                self._infer_times = self._infer_times[-1:]
                return
            out.extend(self._start_design(rate))

    def _start_design(self, rate_hz: float) -> list[Action]:
        out: list[Action] = []
        self.rate_hz = rate_hz
        self.period_us = 1e6 / rate_hz
        if self.rate_source == "telemetry":
            out.append(SetPeriod(1.0 / rate_hz))
        self.designing = True
        if self.rate_source == "telemetry":
            log.info("telemetry at %g Hz (from %d timestamps); designing", rate_hz,
                     len(self._infer_times))
        out.append(StartDesign(rate_hz))
        return out

    def _check_rate(self, out: list[Action]) -> None:
        """Compare the telemetry's rate with the design's (at start with a configured rate, and
        after every link return: the vehicle may have restarted at another rate)."""
        times, self._verify_times = self._verify_times, []
        self._verifying = False
        assert self.rate_hz is not None
        try:
            seen = infer_rate(times)
        except ValueError:
            return
        if abs(seen - self.rate_hz) <= 0.01 * self.rate_hz:
            out.append(SetPeriod(1.0 / self.rate_hz))
            return
        if self.rate_source == "config":
            out.append(self._fail(
                f"config key service.rate_hz: configured {self.rate_hz:g} Hz but the "
                f"telemetry arrives at {seen:g} Hz (set 0 to follow the telemetry)"))
            return
        log.warning("telemetry rate changed from %g Hz to %g Hz: re-designing", self.rate_hz,
                    seen)
        self.counters["redesigns"] += 1
        self.core = None
        self.design = None
        self.last_res = None
        self._infer_times = times
        out.extend(self._start_design(seen))

    # ================================================================== events -> alerts
    def _alert(self, out: list[Action], cls: type[Alert], t: float, **fields: Any) -> Alert:
        self.alert_seq += 1
        a = cls(vehicle=self.vehicle, t=round(t, 6), seq=self.alert_seq, **fields)
        self.alerts.append(a)
        out.append(a)
        return a

    def _fault_info(self, res: Any) -> FaultInfo:
        act = int(res.actuator[0])
        kind = int(res.kind[0])
        sens = getattr(res, "sensor", None)
        si = -1 if sens is None else int(np.asarray(sens)[0])
        return FaultInfo(
            actuator=ACTUATOR_NAMES[act] if 0 <= act < len(ACTUATOR_NAMES) else None,
            sensor=config.OUTPUT_NAMES[si] if 0 <= si < len(config.OUTPUT_NAMES) else None,
            kind=self.KINDS[kind] if 0 <= kind < len(self.KINDS) else "unknown",
            isolated=bool(np.asarray(getattr(res, "isolated", res.actuator >= 0))[0]),
            channels=tuple(int(i) for i in np.flatnonzero(np.asarray(res.channels)[0])),
            estimate=tuple(float(v) for v in np.asarray(res.fault_estimate)[0]))

    def _name(self, i: int) -> str | None:
        return self.model_names[i] if 0 <= i < len(self.model_names) else None

    def _events(self, res: Any, s: Sample, ev: int, out: list[Action]) -> None:
        t = s.t
        if ev & self.EV_CLR:
            f = self.fault
            self._alert(out, FaultCleared, t, actuator=f.info.actuator if f else None,
                        kind=f.info.kind if f else None, channels=f.info.channels if f else (),
                        sensor=f.info.sensor if f else None)
            if f is not None:
                self.fault = replace(f, active=False, cleared_t=round(t, 6))
            self.faults = {}                    # the core clears a fault episode as one
            out.append(StatusText(mavlink2.MAV_SEVERITY_NOTICE, f"FTC fault cleared t={t:.2f}"))
        if ev & self.EV_DET:
            info = self._fault_info(res)
            self.fault = FaultRecord(info, t=round(t, 6))
            self.faults[info.name] = self.fault
            self._alert(out, FaultDetected, t, fault=info)
            out.append(StatusText(mavlink2.MAV_SEVERITY_CRITICAL,
                                  f"FTC FAULT {info.name} {info.kind} t={t:.2f}"))
        if ev & self.EV_SW:
            a, b = self._name(int(res.switched_from[0])), self._name(int(res.controller[0]))
            self._alert(out, ControllerSwitched, t, from_model=a, to_model=b)
            out.append(StatusText(mavlink2.MAV_SEVERITY_NOTICE, f"FTC ctrl {a}->{b} t={t:.2f}"))
        if ev & self.EV_UNR:
            info = self._fault_info(res)
            self._alert(out, FaultUnrecoverable, t, fault=info)
            out.append(StatusText(
                mavlink2.MAV_SEVERITY_CRITICAL,
                f"FTC UNRECOVERABLE {info.name} {info.kind} t={t:.2f}"))

    # ================================================================== link loss
    def _lost(self, silence: float) -> list[Action]:
        out: list[Action] = []
        self.lost = True
        self.lost_at = self.last_rx
        self.counters["link_lost"] += 1
        t = (self.last_t_us or 0) * 1e-6
        if self.lockstep:
            log.warning("link lost: nothing from the lockstep vehicle (telemetry, HEARTBEAT) "
                        "for %.3f s (service.lockstep_link_loss_s=%g); commands stopped",
                        silence, self.scfg.lockstep_link_loss_s)
        else:
            log.warning("link lost: no telemetry for %.3f s (service.link_loss_periods=%d); "
                        "commands stopped", silence, self.scfg.link_loss_periods)
        self._alert(out, LinkLost, t, silence_s=round(silence, 4))
        out.append(ResetPairer())           # the vehicle's clock may restart
        if self.core is None:
            self._infer_times = []
        return out

    def _restored(self, s: Sample, now: float, out: list[Action]) -> None:
        """Telemetry is back. A vehicle whose clock went on flies the same flight: only the
        estimators restart (``Core.resync``: a declared fault and its controller stay, so the
        fault is not declared a second time); one whose clock went back restarted: the core
        starts anew (``Core.reset``), and the service's record of a fault it had declared is
        closed (status ``fault.active`` false, no ``cleared_t``: nothing was seen to clear it;
        ``faults`` empty) and said so after ``link_restored``: a ``fault_cleared`` alert naming
        it with ``reason: vehicle_restarted`` and a STATUSTEXT, so a ground station that keeps
        faults from the alerts does not keep this one. Either way the rate is checked again."""
        self.lost = False
        outage = now - (self.lost_at or now)
        same_flight = self.last_t_us is not None and s.time_usec > self.last_t_us
        self._verifying = self.core is not None
        self._verify_times = []
        self._off_base = None
        self._behind = False
        self._stall_blind = False
        self.last_t_us = None
        self._last_seen_us = None
        if self.core is not None:
            if same_flight:
                self.core.resync()
            else:
                self.core.reset()
            self._heading_restart()
            self._settle.restart()
        log.warning("link restored at t=%.3f s after %.3f s; estimators re-initialised%s", s.t,
                    outage, "" if same_flight else " (the vehicle restarted: core reset)")
        self._alert(out, LinkRestored, s.t, outage_s=round(outage, 4))
        f = self.fault
        if self.core is not None and not same_flight and f is not None and f.active:
            self.fault = replace(f, active=False)
            self.faults = {}
            log.warning("the vehicle restarted: the record of the fault declared at t=%.3f s "
                        "(%s %s) is closed", f.t, f.info.name, f.info.kind)
            self._alert(out, FaultCleared, s.t, actuator=f.info.actuator, kind=f.info.kind,
                        channels=f.info.channels, sensor=f.info.sensor,
                        reason="vehicle_restarted")
            out.append(StatusText(mavlink2.MAV_SEVERITY_NOTICE,
                                  f"FTC fault record closed: vehicle restarted t={s.t:.2f}"))

    # ================================================================== status
    def mode(self) -> str:
        if self.lost:
            return "link_lost"
        r = self.last_res
        if r is not None and bool(np.asarray(r.fault)[0]):
            return "fault"
        return "nominal"

    def loop_stats(self, now: float) -> LoopStats:
        """The loop figures as copies (percentiles: ``LoopStats.to_dict``, off the loop);
        the tick rate over the last second up to ``now`` (loop time, s)."""
        n = min(self.n_ticks, TICK_WINDOW)
        self._rate_marks.append((now, self.n_ticks))
        while len(self._rate_marks) > 2 and now - self._rate_marks[0][0] > 1.0:
            self._rate_marks.popleft()
        t_a, n_a = self._rate_marks[0]
        rate = (self.n_ticks - n_a) / (now - t_a) if now > t_a else 0.0
        counters = dict(self.counters)
        counters["ticks"] = self.n_ticks
        def window(a: array.array) -> np.ndarray:
            return np.frombuffer(a, dtype=float, count=n).copy()
        return LoopStats(rate_hz=rate, design_hz=self.rate_hz, tick_us=window(self._tick_us),
                         lat_us=window(self._lat_us), late_us=window(self._late_us),
                         counters=counters)

    def run_latency_us(self, q: float) -> float | None:
        """The ``q``-th percentile (0-100) of the sample-to-command latency (us: kernel receive
        time to command sent, as ``missed`` counts it) over every tick of the run, to
        :data:`LAT_BIN_US` (the upper edge of its bin); None before the first tick."""
        n = sum(self._lat_hist)
        if not n:
            return None
        want, acc = q / 100.0 * n, 0
        for j, c in enumerate(self._lat_hist):
            acc += c
            if acc >= want and c:
                return (j + 1) * LAT_BIN_US
        return LAT_BINS * LAT_BIN_US

    def has_status(self) -> bool:
        """Something to report (the core has stepped, or the link is lost)."""
        return self.last_res is not None or self.lost

    def status(self, now: float, link: dict | None = None) -> Status:
        """A status snapshot of copies (``records.Status``) at loop time ``now``; ``link``: the
        MAVLink link's counters (a copy)."""
        r = self.last_res
        self.status_seq += 1
        f = self.fault
        if r is not None and f is not None and f.active:
            # classification firms up after the declaration: report the core's latest view
            cur = self._fault_info(r)
            info = replace(f.info, kind=cur.kind, estimate=cur.estimate, isolated=cur.isolated,
                           actuator=cur.actuator if cur.actuator is not None
                           else f.info.actuator)
            old = f.info.name
            self.fault = f = replace(f, info=info)
            if self.faults.get(old) is not None:      # the latest fault's view, under its part
                self.faults.pop(old)
                self.faults[info.name] = f
        return Status(
            vehicle=self.vehicle,
            t=round((self.last_t_us or 0) * 1e-6, 6),
            seq=self.status_seq,
            mode=self.mode(),
            controller=self._name(int(r.controller[0])) if r is not None else None,
            residual=tuple(np.asarray(r.residual)[0].tolist()) if r is not None else (),
            sprt=tuple(np.asarray(r.sprt)[0].tolist()) if r is not None else (),
            fault=f,
            faults=tuple(self.faults.values()),
            loop=self.loop_stats(now),
            commands=(float(self.last_u[0]), float(self.last_u[1])),
            link=link,
            setpoint=None if self.setpoint is None else self.setpoint.as_status(),
            tracking_error_deg=self._tracking_error_deg(r))

    def _tracking_error_deg(self, r: Any) -> float | None:
        if self.setpoint is None or r is None or not hasattr(r, "tracking_error"):
            return None
        v = float(np.asarray(r.tracking_error)[0])
        return round(math.degrees(v), 4) if math.isfinite(v) else None
