"""The supervisory loop: one tick per telemetry sample.

    telemetry sample --(link.Pairer)--> Service._on_sample --> core.step --> HIL_ACTUATOR_CONTROLS
                                                     |--> alerts (bus queue), STATUSTEXT
    status task (status_hz) ---------------------------> bus (latest-value slot)
    watchdog task -------------------------------------> link_lost / link_restored

The tick runs synchronously inside the datagram callback that completes the sample, so the
command leaves as soon as the maths is done. The tick never waits on Zenoh, logging or disk: the
bus only queues (see ``bus.py``) and the process logs through a ``QueueHandler`` (``cli.py``).

Timing. The telemetry timestamps define the grid: a sample ``k`` periods after the previous one
means ``k - 1`` samples were lost. Up to ``service.max_predicted_periods`` of them are bridged by
``core.step(y, valid=False)`` (prediction only); a longer gap re-initialises the estimators
(``core.reset``). A half-sample (ATTITUDE or AOA_SSA missing) is completed from ``core.y_pred``.

Loop figures (status ``loop``): ``tick_us_p99`` is the compute time of a tick (sample in to
command out) over a sliding window; a tick is ``missed`` when its command left more than one
period after its sample arrived or, in real time, more than one period later than the best offset
seen between our clock and the vehicle's (a stalled loop reads queued datagrams late, which the
arrival time alone would hide). Lateness counts as a stall when the loop itself was blocked (a
probe task wakes every ``LAG_PROBE_S``; if it has not run for a while, or woke late, the loop was
stalled) or when it exceeds ``JITTER_PERIODS`` periods whatever the cause (the vehicle then held
one command that long). A sample up to ``JITTER_PERIODS`` late while the loop ran freely was
delayed by the network (jitter): it is counted as ``late_network``, not missed, and does not
trigger the stall handling.

Start-up transient. When the estimators (re)start -- first design, a resync, a link return, the
end of a stall -- the core's first command is a step from the one the vehicle holds (after a
failsafe on neutral surfaces it can be 0.15 rad), and in real time it reaches the vehicle part
of a period late: the core, which assumes it acted from the sample's time, sees the very
signature of an abrupt surface fault. A detection within ``service.settle_s`` of such a restart
is therefore taken for that transient (:class:`Settle`: estimators re-initialised, counted
``settle_resets``, no alert); a real fault present meanwhile is declared once the window is over.
When every sample of the window carries the vehicle's applied input (below), the core knew how
that command really acted and a detection stands.

Applied input. The vehicle reports with each sample the command it applied over the period just
flown (SERVO_OUTPUT_RAW, ``Sample.applied``, rad): after a lost, late or reordered command it
held an older one. The tick hands it to the core (``core.step(..., u_applied=...)``), which uses
it in place of the command it assumed applied; a sample without it keeps that assumption, and
so does a report within one µs (the report's resolution) of it. The same report makes a stall
of our loop harmless to the detector: the commands of a stalled stretch reached the vehicle
late, but the samples that say what it held meanwhile are tested as usual (counted
``late_reported``); only samples without a report are predicted through (``predicted_late``),
and the estimators re-initialised when the loop has caught up.

Fault alerts. ``actuator`` always names a surface for a fault (the core names the more likely
one at the declaration); ``isolated`` says whether the residual evidence is decisive for it
(false: the more likely surface, which status ``fault`` may still change).

Rate. ``service.rate_hz = 0`` infers the period from the first telemetry timestamps (those first
samples are answered with neutral commands), then designs in a worker thread; in lockstep the
sample that arrives meanwhile is held and answered by the core once the design is ready.

Airframe (``--airframe``, INTERFACES.md "Airframes"). ``thesis`` designs on the configuration as
it is. Any other airframe is trimmed and linearised in a worker thread from the start
(:func:`aerosonde.linearise.airframe_config`: the ``[model]``, command limits and disturbance
presets replaced), while the first samples are answered with neutral commands; the design waits
for it. An airframe that does not trim or a linearisation that is not controllable / observable
stops the service with the one-line cause (``FatalError``, exit 2).
"""
from __future__ import annotations

import asyncio
import collections
import dataclasses
import logging
import math
import signal
import time
from typing import Any, Callable

import numpy as np

import config
from ftc_mavlink import SERVO_HALF_RANGE_US
from .link import LinkURL, MavlinkLink, RateLimitedLog, Sample, mavlink2, open_link

__all__ = ["Service", "FatalError", "ACTUATOR_NAMES", "infer_rate"]

log = logging.getLogger("ftc_service.service")

ACTUATOR_NAMES = ("aileron", "rudder")
INFER_SAMPLES = 5          # telemetry samples used to infer the rate when service.rate_hz = 0
TICK_WINDOW = 2000         # ticks in the sliding window of the loop statistics
LATE_REANCHOR = 100        # consecutive late ticks after which the vehicle clock is re-anchored
LAG_PROBE_S = 0.005        # loop-lag probe interval (tells a stalled loop from network delay)
JITTER_PERIODS = 4         # network lateness tolerated as jitter (beyond: handled as a stall)


class FatalError(RuntimeError):
    """Stops the service with a one-line message naming the flag or config key."""


class Settle:
    """The start-up window after every (re)start of the estimators (module docstring): a
    detection inside it re-initialises the core instead of becoming an alert."""

    def __init__(self, samples: int):
        self.samples = max(0, int(samples))
        self.left = 0
        self.resets = 0
        self.blind = False

    def restart(self) -> None:
        self.left = self.samples
        self.blind = False

    def filter(self, core, events: int, detected_bit: int, reported: bool = False) -> int:
        """The events of this step to act on (0 if the detection was the transient).

        ``reported``: this sample carried the vehicle's applied input. While every sample of the
        window did, the core knew how the first command really acted, so a detection is not
        that transient and stands."""
        if self.left <= 0:
            return events
        self.left -= 1
        self.blind = self.blind or not reported
        if events & detected_bit and self.blind:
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


def _default_core() -> tuple[Callable, Callable, dict]:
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
    return design, (lambda d: core_mod.Core(
        d, batch=1, applied_resolution_rad=d.model.limit_rad / SERVO_HALF_RANGE_US)), consts


class Service:
    """One vehicle's supervisor. ``await run()`` returns the exit code."""

    def __init__(self, cfg: config.Config, url: LinkURL, vehicle: str, *,
                 lockstep: bool = False, duration_s: float | None = None, bus=None,
                 core_api: tuple[Callable, Callable, dict] | None = None,
                 airframe: str = "thesis"):
        self.cfg = cfg
        self.airframe = airframe
        self._af_job = None                     # concurrent Future of the airframe's config
        self.url = url
        self.vehicle = vehicle
        self.lockstep = lockstep
        self.duration_s = duration_s
        self.bus = bus
        self._core_api = core_api
        self.scfg = cfg.service
        self.limits = np.asarray(cfg.actuators.limit_rad, dtype=float)
        self.link: MavlinkLink | None = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self.errors = RateLimitedLog(log, 5.0)

        # core
        self.design = None
        self.core = None
        self.model_names: tuple[str, ...] = ()
        self.rate_hz: float | None = cfg.service.rate_hz or None
        self.rate_source = "config" if self.rate_hz else "telemetry"
        self.period_us: float | None = 1e6 / self.rate_hz if self.rate_hz else None
        self._infer_times: list[int] = []
        self._verify_times: list[int] = []
        self._verifying = self.rate_source == "config"
        self._designing = False
        self._held: Sample | None = None
        self._valid = np.ones(1, dtype=bool)
        self._invalid = np.zeros(1, dtype=bool)

        # loop state
        self.last_t_us: int | None = None       # last sample flown by the core
        self._last_seen_us: int | None = None   # last sample accepted at all
        self.last_rx: float | None = None       # loop time of the last accepted sample
        self._last_tx = 0.0                     # loop time of the last command sent
        self._last_cmd: tuple[int, float, float] | None = None
        self.lost = False
        self.lost_at: float | None = None
        self.last_res = None
        self.last_u = np.zeros(2)
        self.vehicle_elapsed = 0.0
        self.fault: dict | None = None
        self.alert_seq = 0
        self.status_seq = 0
        self.alerts: collections.deque = collections.deque(maxlen=10_000)  # this run's (bounded)
        self.counters = collections.Counter()
        self._tick_us = np.zeros(TICK_WINDOW)
        self._lat_us = np.zeros(TICK_WINDOW)
        self._late_us = np.zeros(TICK_WINDOW)
        self._off_base: float | None = None
        self._late_run = 0
        self._behind = False                    # real time: the loop stalled, catching up
        self._stall_blind = False               # ... and met a sample without the applied input
        self._probe_t: float | None = None      # loop time the lag probe last ran
        self._stall_seen = -math.inf            # loop time a blocked loop was last noticed
        self._settle = Settle(0)                # start-up window, sized once the rate is known
        self._n_ticks = 0
        self._rate_marks: collections.deque = collections.deque(maxlen=64)
        self._stop: asyncio.Event | None = None
        self.fatal: str | None = None

    # ================================================================== life cycle
    async def run(self) -> int:
        self.loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self.loop.add_signal_handler(sig, self._on_signal, sig)
            except (NotImplementedError, RuntimeError, ValueError):
                pass  # not the main thread (tests) or not supported
        design_fn, core_factory, consts = self._core_api or _default_core()
        self._design_fn, self._core_factory = design_fn, core_factory
        self.KINDS = consts["KINDS"]
        self.EV_DET = consts["EVENT_DETECTED"]
        self.EV_CLR = consts["EVENT_CLEARED"]
        self.EV_SW = consts["EVENT_SWITCHED"]
        self.EV_UNR = consts["EVENT_UNRECOVERABLE"]
        if self.airframe != "thesis":
            self._start_airframe()
        mc = self.cfg.mavlink
        try:
            self.link = await open_link(self.url, system_id=mc.system_id,
                                        on_sample=self._on_sample,
                                        component_id=mc.service_component,
                                        vehicle_component=mc.vehicle_component,
                                        heartbeat_hz=mc.heartbeat_hz, mavlink_cfg=mc,
                                        limits_rad=tuple(self.limits))
        except OSError as exc:
            raise FatalError(f"--mavlink {self.url}: cannot open the UDP endpoint: "
                             f"{exc.strerror or exc}") from None
        self.link.pairer.on_repeat = self._on_repeat
        if self.bus is not None and not self.bus.is_open:
            if getattr(self.bus, "security", False) is None:
                self.bus.configure(self.cfg.zenoh)      # TLS / access control from [zenoh]
            try:
                self.bus.open()             # after the UDP endpoint: fail fast on a busy port
            except BaseException:
                self.link.close()
                raise
        if self.rate_hz:
            # configured rate: design now (in a worker thread) rather than after inference
            self._start_design(self.rate_hz)
        # the pairer learns the period only once the telemetry has confirmed it (_check_rate):
        # a wrong configured rate must not make it merge distinct samples
        self._publish_summary()
        log.info("service %s: MAVLink %s (system %d), %s, rate %s", self.vehicle, self.url,
                 mc.system_id, "lockstep" if self.lockstep else "real time",
                 f"{self.rate_hz:g} Hz (config)" if self.rate_hz else "from telemetry")
        tasks = [self.loop.create_task(self._status_task(), name="status"),
                 self.loop.create_task(self._watchdog_task(), name="watchdog"),
                 self.loop.create_task(self._lag_probe_task(), name="lag_probe")]
        try:
            await self._stop.wait()
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            self.link.close()
            self._publish_status()              # last word on the bus
            log.info("service %s stopped: %s", self.vehicle, self.summary_line())
        if self.fatal:
            raise FatalError(self.fatal)
        return 0

    def stop(self) -> None:
        if self._stop is not None:
            self._stop.set()

    def _on_signal(self, sig: int) -> None:
        log.info("signal %s: stopping", signal.Signals(sig).name)
        self.stop()

    def _fail(self, msg: str) -> None:
        if self.fatal is None:
            self.fatal = msg
        log.error("%s", msg)
        self.stop()

    # ================================================================== design
    def _start_airframe(self) -> None:
        """Trim and linearise the airframe in a worker thread (module docstring)."""
        import concurrent.futures

        from aerosonde.linearise import airframe_config
        ex = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="airframe")
        self._af_job = ex.submit(airframe_config, self.cfg, self.airframe)
        ex.shutdown(wait=False)
        asyncio.wrap_future(self._af_job, loop=self.loop).add_done_callback(
            self._airframe_done)

    def _airframe_cfg(self) -> config.Config:
        """The configuration the design uses (waits for the airframe's; FatalError if refused)."""
        if self._af_job is None:
            return self.cfg
        from aerosonde.airframe import AirframeError
        try:
            return self._af_job.result().cfg
        except AirframeError as exc:
            raise FatalError(str(exc)) from None

    def _airframe_done(self, fut: asyncio.Future) -> None:
        try:
            ac = self._af_job.result()
        except Exception as exc:
            from aerosonde.airframe import AirframeError
            self._fail(str(exc) if isinstance(exc, AirframeError)
                       else f"airframe {self.airframe}: {type(exc).__name__}: {exc}")
            return
        self.cfg = ac.cfg
        self.limits = np.asarray(ac.limits_rad, dtype=float)
        if self.link is not None and getattr(self.link, "limits_rad", None) is not None:
            self.link.limits_rad = tuple(ac.limits_rad)     # SERVO_OUTPUT_RAW decoding
        log.info("%s (%.2f s)", ac.line, ac.seconds)
        self._publish_summary()

    def _build(self, rate_hz: float):
        d = self._design_fn(self._airframe_cfg(), rate_hz)
        return d, self._core_factory(d)

    def _install(self, built) -> None:
        self.design, self.core = built
        names = getattr(self.design, "model_names", None)
        self.model_names = tuple(names) if names is not None else tuple(self.cfg.mmst.models)
        log.info("design ready at %g Hz: %d models %s", self.rate_hz, len(self.model_names),
                 ",".join(self.model_names))
        self._settle = Settle(round(self.scfg.settle_s * self.rate_hz))
        self._settle.restart()

    def _start_design(self, rate_hz: float) -> None:
        self.rate_hz = rate_hz
        self.period_us = 1e6 / rate_hz
        if self.link is not None and self.rate_source == "telemetry":
            self.link.pairer.set_period(1.0 / rate_hz)
        self._designing = True
        if self.rate_source == "telemetry":
            log.info("telemetry at %g Hz (from %d timestamps); designing", rate_hz,
                     len(self._infer_times))
        fut = self.loop.run_in_executor(None, self._build, rate_hz)
        fut.add_done_callback(self._design_done)

    def _design_done(self, fut: asyncio.Future) -> None:
        self._designing = False
        try:
            built = fut.result()
        except (config.ConfigError, FatalError) as exc:
            self._fail(str(exc))
            return
        except Exception as exc:
            self._fail(f"design at {self.rate_hz:g} Hz failed: {exc!r}")
            return
        self._install(built)
        self._last_tx = self.loop.time()     # the vehicle may have waited on us: restart the clock
        self._publish_summary()
        held, self._held = self._held, None
        if held is not None:
            # startup, not a loop overrun: measure its latency from now
            held.arrived = 0.0
            self.last_t_us = None
            self._last_seen_us = None
            self._on_sample(held)

    # ================================================================== the tick
    def _on_sample(self, s: Sample) -> None:
        if self._stop.is_set():
            return                  # stopping (e.g. --duration reached): answer nothing more
        now = self.loop.time()
        if self.lost:
            self._restored(s, now)
        self.last_rx = now
        if self._last_seen_us is not None and s.time_usec > self._last_seen_us:
            self.vehicle_elapsed += (s.time_usec - self._last_seen_us) * 1e-6
        self._last_seen_us = s.time_usec
        if self.core is None:
            self._startup_sample(s)
            return
        t0 = time.perf_counter_ns()
        core = self.core
        if self._verifying:
            self._verify_times.append(s.time_usec)
            if len(self._verify_times) >= INFER_SAMPLES:
                self._check_rate()
                if self.core is None:           # re-designing at the vehicle's new rate
                    self._startup_sample(s)
                    return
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
                    log.warning("gap of %d samples at t=%.3fs (> service.max_predicted_periods="
                                "%d): re-initialising the estimators", missing, s.t,
                                self.scfg.max_predicted_periods)
                    core.resync()       # estimators only: a declared fault stays declared
                    self._settle.restart()
        applied = self._applied_input(s)
        valid = self._valid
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
                    log.warning("loop caught up at t=%.3fs after a stall: re-initialising the "
                                "estimators", s.t)
                    core.resync()
                    self._settle.restart()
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
        try:
            if applied is None:
                res = core.step(y[None, :], valid)
            else:
                res = core.step(y[None, :], valid, u_applied=applied, applied_valid=self._valid)
        except Exception as exc:
            self._core_error(exc)
            return
        u = np.asarray(res.u, dtype=float)[0]
        if not np.all(np.isfinite(u)):
            self.errors("core_nonfinite", f"command {u} at t={s.t:.3f}s; sending neutral")
            u = np.zeros(2)
        norm = np.clip(u / self.limits, -1.0, 1.0)
        self._send_command(s.time_usec, float(norm[0]), float(norm[1]))
        self.last_u = u
        self.last_res = res
        self.last_t_us = s.time_usec
        ev = int(res.events[0])
        if self._settle.left:
            ev = self._settle.filter(core, ev, self.EV_DET, reported=applied is not None)
            if self._settle.resets != self.counters["settle_resets"]:
                self.counters["settle_resets"] = self._settle.resets
                log.warning("detection at t=%.3fs within service.settle_s of an estimator "
                            "restart: start-up transient, estimators re-initialised", s.t)
        if ev:
            self._events(res, s)
        t1 = time.perf_counter_ns()
        i = self._n_ticks % TICK_WINDOW
        self._tick_us[i] = (t1 - t0) * 1e-3
        lat = (self.loop.time() - s.arrived) * 1e6 if s.arrived else self._tick_us[i]
        self._lat_us[i] = lat
        late = self._lateness_us(s)
        self._late_us[i] = late
        self._n_ticks += 1
        if self.period_us < late <= JITTER_PERIODS * self.period_us \
                and not self._loop_stalled(late):
            self.counters["late_network"] += 1      # delayed on the way, not by us
            late = 0.0
        if lat > self.period_us or late > self.period_us:
            self.counters["missed"] += 1
            if late > self.period_us and not self._behind:
                self._behind = True
                self.counters["stalls"] += 1
                log.warning("tick at t=%.3fs left %.1f ms late (vehicle clock): loop stalled",
                            s.t, late * 1e-3)
        self._check_duration()

    def _applied_input(self, s: Sample) -> np.ndarray | None:
        """(1, 2) rad: the input the vehicle reports it applied over the period that ended at
        ``s`` (None when the sample does not carry one, or carries a bad one: the core then
        keeps assuming the command it sent)."""
        a = getattr(s, "applied", None)
        if a is None:
            return None
        a = np.asarray(a, dtype=float).reshape(-1)
        if a.shape != (2,) or not np.all(np.isfinite(a)) \
                or np.any(np.abs(a) > self.limits * (1.0 + 1e-6) + 1e-9):
            self.errors("bad_applied", f"applied input {a} at t={s.t:.3f}s ignored")
            self.counters["bad_applied"] += 1
            return None
        self.counters["applied"] += 1
        if np.any(np.abs(a - self.last_u) > self.limits / SERVO_HALF_RANGE_US):
            self.counters["applied_held"] += 1      # not what we sent last: lost or late
        return a[None, :]

    def _loop_stalled(self, late_us: float) -> bool:
        """Was our loop blocked recently enough to explain ``late_us`` of lateness? (Else the
        sample came late through the network.)"""
        now = self.loop.time()
        period = self.period_us * 1e-6
        if self._probe_t is not None and now - self._probe_t > LAG_PROBE_S + period:
            self._stall_seen = now              # the probe has not run: we are blocked right now
        return now - self._stall_seen <= late_us * 1e-6 + 2 * period

    async def _lag_probe_task(self) -> None:
        while True:
            due = self.loop.time() + LAG_PROBE_S
            await asyncio.sleep(LAG_PROBE_S)
            now = self.loop.time()
            if self.period_us is not None and now - due > self.period_us * 1e-6:
                self._stall_seen = now
            self._probe_t = now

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
        off = self._last_tx - s.t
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

    def _send_command(self, time_usec: int, a: float, r: float) -> None:
        self.link.send_command(time_usec, a, r, self.lockstep)
        self._last_cmd = (time_usec, a, r)
        self._last_tx = self.loop.time()

    def _on_repeat(self, time_usec: int) -> bool:
        """The vehicle sent the sample we last answered again: in lockstep it is still waiting
        for that answer (lost on the way), so repeat it; the core is not stepped again.
        True if answered again, or if it is the sample held for the design under way (answered
        when the design is ready): the re-sent copy is used, not a duplicate."""
        if self.lockstep and self._held is not None and self._held.time_usec == time_usec:
            self.counters["repeat_while_designing"] += 1
            return True
        if self.lockstep and self._last_cmd is not None and self._last_cmd[0] == time_usec \
                and not self.lost:
            self.counters["reanswered"] += 1
            self.link.send_command(*self._last_cmd, self.lockstep)
            return True
        return False

    def _check_duration(self) -> None:
        if self.duration_s is not None and self.vehicle_elapsed >= self.duration_s - 1e-9:
            self.stop()

    def _startup_sample(self, s: Sample) -> None:
        """Before the core exists: answer with neutral commands, infer the rate, design."""
        if self._designing:
            if self.lockstep:
                self._held = s      # answered by the core once the design is ready
            else:
                self._send_command(s.time_usec, 0.0, 0.0)
            return
        self._send_command(s.time_usec, 0.0, 0.0)
        self._check_duration()
        self._infer_times.append(s.time_usec)
        if len(self._infer_times) >= INFER_SAMPLES:
            try:
                rate = infer_rate(self._infer_times)
            except ValueError:
                self._infer_times = self._infer_times[-1:]
                return
            self._start_design(rate)

    def _check_rate(self) -> None:
        """Compare the telemetry's rate with the design's (at start with a configured rate, and
        after every link return: the vehicle may have restarted at another rate)."""
        times, self._verify_times = self._verify_times, []
        self._verifying = False
        try:
            seen = infer_rate(times)
        except ValueError:
            return
        if abs(seen - self.rate_hz) <= 0.01 * self.rate_hz:
            if self.link is not None:
                self.link.pairer.set_period(1.0 / self.rate_hz)
            return
        if self.rate_source == "config":
            self._fail(f"config key service.rate_hz: configured {self.rate_hz:g} Hz but the "
                       f"telemetry arrives at {seen:g} Hz (set 0 to follow the telemetry)")
            return
        log.warning("telemetry rate changed from %g Hz to %g Hz: re-designing", self.rate_hz,
                    seen)
        self.counters["redesigns"] += 1
        self.core = None
        self.design = None
        self.last_res = None
        self._infer_times = times
        self._start_design(seen)

    def _core_error(self, exc: Exception) -> None:
        self.counters["core_errors"] += 1
        self.errors("core_error", repr(exc), logging.ERROR)

    # ================================================================== events -> alerts
    def _alert(self, event: str, t: float, **fields: Any) -> dict:
        self.alert_seq += 1
        a = {"event": event, "vehicle": self.vehicle, "t": round(t, 6), "seq": self.alert_seq}
        a.update(fields)
        self.alerts.append(a)
        if self.bus is not None:
            self.bus.publish_alert(a)
        log.info("alert %s", a)
        return a

    def _fault_fields(self, res) -> dict:
        act = int(res.actuator[0])
        kind = int(res.kind[0])
        return {
            "actuator": ACTUATOR_NAMES[act] if 0 <= act < len(ACTUATOR_NAMES) else None,
            "kind": self.KINDS[kind] if 0 <= kind < len(self.KINDS) else "unknown",
            "isolated": bool(np.asarray(getattr(res, "isolated", res.actuator >= 0))[0]),
            "channels": [int(i) for i in np.flatnonzero(np.asarray(res.channels)[0])],
            "estimate": [float(v) for v in np.asarray(res.fault_estimate)[0]],
        }

    def _name(self, i: int) -> str | None:
        return self.model_names[i] if 0 <= i < len(self.model_names) else None

    def _events(self, res, s: Sample) -> None:
        ev = int(res.events[0])
        t = s.t
        if ev & self.EV_CLR:
            f = dict(self.fault or {})
            self._alert("fault_cleared", t, actuator=f.get("actuator"), kind=f.get("kind"),
                        channels=f.get("channels", []))
            if self.fault is not None:
                self.fault["active"] = False
                self.fault["cleared_t"] = round(t, 6)
            self._statustext(mavlink2.MAV_SEVERITY_NOTICE, f"FTC fault cleared t={t:.2f}")
        if ev & self.EV_DET:
            f = self._fault_fields(res)
            self.fault = dict(f, t=round(t, 6), active=True)
            self._alert("fault_detected", t, **f)
            self._statustext(mavlink2.MAV_SEVERITY_CRITICAL,
                             f"FTC FAULT {f['actuator'] or '?'} {f['kind']} t={t:.2f}")
        if ev & self.EV_SW:
            a, b = self._name(int(res.switched_from[0])), self._name(int(res.controller[0]))
            self._alert("controller_switched", t, **{"from": a, "to": b})
            self._statustext(mavlink2.MAV_SEVERITY_NOTICE, f"FTC ctrl {a}->{b} t={t:.2f}")
        if ev & self.EV_UNR:
            f = self._fault_fields(res)
            self._alert("fault_unrecoverable", t, **f)
            self._statustext(mavlink2.MAV_SEVERITY_CRITICAL,
                             f"FTC UNRECOVERABLE {f['actuator'] or '?'} {f['kind']} t={t:.2f}")

    def _statustext(self, severity: int, text: str) -> None:
        if self.link is not None:
            self.link.send_statustext(severity, text)

    # ================================================================== link loss
    def _loss_timeout_s(self) -> float:
        period = (self.period_us or 1e4) * 1e-6
        return self.scfg.link_loss_periods * period

    async def _watchdog_task(self) -> None:
        while True:
            timeout = self._loss_timeout_s()
            interval = min(0.02, timeout / 5)
            due = self.loop.time() + interval
            await asyncio.sleep(interval)
            if self.loop.time() - due > timeout / 2:
                continue        # we were stalled ourselves: let the queued datagrams in first
            if self.lost or self.last_rx is None or self._designing or self._held is not None:
                continue        # while we hold a sample the silence is ours, not the link's
            silence = self.loop.time() - max(self.last_rx, self._last_tx)
            if silence > timeout:
                self._lost(silence)

    def _lost(self, silence: float) -> None:
        self.lost = True
        self.lost_at = self.last_rx
        self.counters["link_lost"] += 1
        t = (self.last_t_us or 0) * 1e-6
        log.warning("link lost: no telemetry for %.3f s (service.link_loss_periods=%d); "
                    "commands stopped", silence, self.scfg.link_loss_periods)
        self._alert("link_lost", t, silence_s=round(silence, 4))
        if self.link is not None:
            self.link.pairer.reset()        # the vehicle's clock may restart
        if self.core is None:
            self._infer_times = []

    def _restored(self, s: Sample, now: float) -> None:
        self.lost = False
        outage = now - (self.lost_at or now)
        self._verifying = self.core is not None
        self._verify_times = []
        self._off_base = None
        self._behind = False
        self._stall_blind = False
        self.last_t_us = None
        self._last_seen_us = None
        if self.core is not None:
            self.core.reset()
            self._settle.restart()
        log.warning("link restored at t=%.3f s after %.3f s; estimators re-initialised", s.t,
                    outage)
        self._alert("link_restored", s.t, outage_s=round(outage, 4))

    # ================================================================== status
    def mode(self) -> str:
        if self.lost:
            return "link_lost"
        r = self.last_res
        if r is not None and bool(np.asarray(r.fault)[0]):
            return "fault"
        return "nominal"

    def loop_stats(self) -> dict:
        n = min(self._n_ticks, TICK_WINDOW)
        now = time.monotonic()
        self._rate_marks.append((now, self._n_ticks))
        while len(self._rate_marks) > 2 and now - self._rate_marks[0][0] > 1.0:
            self._rate_marks.popleft()
        t_a, n_a = self._rate_marks[0]
        rate = (self._n_ticks - n_a) / (now - t_a) if now > t_a else 0.0
        ticks = self._tick_us[:n]
        lats = self._lat_us[:n]
        return {
            "rate_hz": round(rate, 2),
            "design_hz": self.rate_hz,
            "tick_us_p99": round(float(np.percentile(ticks, 99)), 1) if n else None,
            "tick_us_max": round(float(ticks.max()), 1) if n else None,
            "latency_us_p99": round(float(np.percentile(lats, 99)), 1) if n else None,
            "late_us_max": round(float(self._late_us[:n].max()), 1) if n else None,
            "missed": self.counters["missed"],
            "late_network": self.counters["late_network"],
            "ticks": self._n_ticks,
            "predicted": self.counters["predicted"],
            "filled": self.counters["filled"],
            "resyncs": self.counters["resyncs"],
            "settle_resets": self.counters["settle_resets"],
            "applied": self.counters["applied"],        # samples carrying the applied input
            "applied_held": self.counters["applied_held"],   # ... that was not our last command
            "predicted_late": self.counters["predicted_late"],
            "late_reported": self.counters["late_reported"],
        }

    def status(self) -> dict:
        r = self.last_res
        self.status_seq += 1
        if r is not None and self.fault is not None and self.fault.get("active"):
            # classification firms up after the declaration: report the core's latest view
            cur = self._fault_fields(r)
            self.fault.update(kind=cur["kind"], estimate=cur["estimate"],
                              isolated=cur["isolated"])
            if cur["actuator"] is not None:
                self.fault["actuator"] = cur["actuator"]
        st = {
            "vehicle": self.vehicle,
            "t": round((self.last_t_us or 0) * 1e-6, 6),
            "seq": self.status_seq,
            "mode": self.mode(),
            "controller": self._name(int(r.controller[0])) if r is not None else None,
            "residual": np.asarray(r.residual)[0].tolist() if r is not None else [],
            "sprt": np.asarray(r.sprt)[0].tolist() if r is not None else [],
            # copies: the bus thread serialises this while the loop thread goes on (issue 10)
            "fault": None if self.fault is None else {
                k: list(v) if isinstance(v, list) else v for k, v in self.fault.items()},
            "loop": self.loop_stats(),
            "commands": {"aileron": float(self.last_u[0]), "rudder": float(self.last_u[1])},
        }
        if self.link is not None:
            st["link"] = dict(self.link.counters)
        return st

    def _publish_status(self) -> None:
        if self.bus is not None and (self.last_res is not None or self.lost):
            self.bus.publish_status(self.status())

    async def _status_task(self) -> None:
        period = 1.0 / self.scfg.status_hz
        next_t = self.loop.time()
        while True:
            next_t += period
            await asyncio.sleep(max(0.0, next_t - self.loop.time()))
            try:
                self._publish_status()
            except Exception as exc:
                self.errors("status_error", repr(exc), logging.ERROR)

    def summary(self) -> dict:
        c = self.cfg
        return {
            "vehicle": self.vehicle,
            "mavlink": str(self.url),
            "system_id": c.mavlink.system_id,
            "lockstep": self.lockstep,
            "airframe": self.airframe,
            "rate_hz": self.rate_hz,
            "rate_source": self.rate_source,
            "models": list(self.model_names),
            "limit_rad": list(c.actuators.limit_rad),
            "service": dataclasses.asdict(c.service),
            "sprt": dataclasses.asdict(c.sprt),
            "config_source": c.source,
            "design": self._design_summary(),
        }

    def _design_summary(self) -> dict | None:
        fn = getattr(self.design, "summary", None)
        if fn is None:
            return None
        try:
            return fn()
        except Exception as exc:  # a summary must never stop the service
            return {"error": repr(exc)}

    def _publish_summary(self) -> None:
        if self.bus is not None:
            self.bus.set_summary(self.summary())

    def summary_line(self) -> str:
        ls = self.loop_stats()
        return (f"{ls['ticks']} ticks, vehicle time {self.vehicle_elapsed:.2f} s, tick p99 "
                f"{ls['tick_us_p99']} us, missed {ls['missed']}, predicted {ls['predicted']}, "
                f"alerts {self.alert_seq}")
