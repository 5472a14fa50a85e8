"""The supervisory loop: one tick per telemetry sample; asyncio glue around the supervisor.

    telemetry sample --(link.Pairer)--> Supervisor.on_sample --> core.step --> HIL_ACTUATOR_CONTROLS
                                                         |--> alerts (bus queue), STATUSTEXT
    status task (status_hz) -- Supervisor.status (copies) --> bus thread (percentiles, JSON)
    watchdog timer -- Supervisor.on_watchdog --------------> link_lost (link_restored: a sample)
    the vehicle's HEARTBEAT -- Supervisor.on_heartbeat (lockstep: the vehicle lives)

The supervision logic is :class:`~ftc_service.supervisor.Supervisor`, sans-IO (no clock, no
socket: samples and loop times in, typed actions out); :class:`Service` is the glue: it opens the
MAVLink link and the Zenoh bus, feeds the supervisor the samples and the loop time, sends the
commands and STATUSTEXTs it returns, hands its alert and status records to the bus, runs the
designs it asks for in a worker thread, and runs the status task, the watchdog and the lag
probe. What follows describes the behaviour, which lives in the supervisor.

The tick runs synchronously inside the datagram callback that completes the sample, so the
command leaves as soon as the maths is done. The tick never waits on Zenoh, logging or disk: the
bus only queues (see ``bus.py``) and the process logs through a ``QueueHandler`` (``cli.py``).
A status snapshot on the loop thread only copies (``records.Status``); the bus thread computes
the loop percentiles and the JSON.

Timing. The telemetry timestamps define the grid: a sample ``k`` periods after the previous one
means ``k - 1`` samples were lost. Up to ``service.max_predicted_periods`` of them are bridged by
``core.step(y, valid=False)`` (prediction only); a longer gap re-initialises the estimators
(``core.resync``: the observer, whitening, SPRT and Kalman filters restart from the next sample;
a declared fault, its isolation episode and the active controller stay). A half-sample
(ATTITUDE or AOA_SSA missing) is completed from ``core.y_pred``.

Threads. The control path -- receive, pair, ``core.step``, send -- runs on the event loop's
thread, as do Zenoh's hand-offs, the status task, the timer, heartbeats and setpoints; the bus
thread serialises and publishes (``bus.py``), designs run in a worker thread. (A control path on
a thread of its own, waiting in a blocking ``poll``, was measured against this, runs
interleaved, and missed more ticks: the GIL hand-over between the two threads costs what the
event loop's wake-up saves; docs/results/performance.md.) The interpreter's switch interval
(``[service] switch_interval_us``, 200 us by default, set by ``ftc-service`` for its process:
``cli._switch_interval``) bounds how long the tick waits for the GIL the bus thread holds while
it serialises a status.

Loop figures (status ``loop``): ``tick_us_p99`` is the compute time of a tick (sample in to
command out) over a sliding window; a tick is ``missed`` when its command left more than one
period after its sample reached this host -- the kernel's receive time of its datagram
(``MavlinkLink._arrival``), so a loop that was blocked or woke late and read it late counts it,
and a sample the vehicle sent late or the network delayed does not. Lateness is measured on
the vehicle's clock, against the best offset seen between our clock and the vehicle's: a
sample more than a period late that we answered within a period is counted ``late_network``
(late before it reached us); beyond ``JITTER_PERIODS`` periods (the vehicle then held one
command that long), or more than a period by our doing, it triggers the stall handling below.
Without a kernel receive time (a system that gives none) the arrival is the time the loop read
the datagram, which hides a blocked loop; a tick is then also missed when its command left more
than one period late on the vehicle's clock, unless the lag probe (it wakes every
``LAG_PROBE_S`` while samples come without a kernel receive time, and only then; if it has not
run for a while, or woke late, the loop was stalled) says that the loop ran freely and it is at
most ``JITTER_PERIODS`` late (network jitter, ``late_network``).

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

Setpoints (INTERFACES.md "Setpoints"). A put on ``<prefix>/<id>/setpoint`` (the bus hands its
bytes over from Zenoh's thread; the loop runs :meth:`Supervisor.on_setpoint`) and a COMMAND_LONG
``MAV_CMD_GUIDED_CHANGE_HEADING`` addressed to us (answered with COMMAND_ACK: ACCEPTED, or
DENIED for a refused one) and a SET_ATTITUDE_TARGET addressed to us (its roll; no ACK) set the
heading or roll the core tracks; a malformed or out-of-range one is refused (log line,
``setpoint_refused`` alert, at most one per source and reason per
``tracking.refusal_alert_interval_s`` with the count; the counts still held when the service
stops are alerted before the bus closes), never acted on. Who may put one over
Zenoh is the bus's access control (``[zenoh] acl``, ``commanders``).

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
import concurrent.futures
import dataclasses
import gc
import logging
import math
import signal
import time
from typing import Any

import config
from config.errors import FtcError

from .link import LinkURL, MavlinkLink, open_link
from .looptrace import from_env as _loop_trace
from .records import Alert, Status
from .setpoint import MAV_CMD_GUIDED_CHANGE_HEADING
from .supervisor import (
    ACTUATOR_NAMES,
    LAG_PROBE_S,
    Action,
    Command,
    CoreApi,
    ResetPairer,
    SetPeriod,
    StartDesign,
    StatusText,
    Stop,
    Supervisor,
    default_core,
    infer_rate,
)
from .telemetry import RateLimitedLog, Sample

__all__ = ["Service", "FatalError", "ACTUATOR_NAMES", "infer_rate"]

log = logging.getLogger("ftc_service.service")

WATCH_S = 0.025             # the longest the watchdog alone sleeps while telemetry flows


class FatalError(FtcError, RuntimeError):
    """Stops the service with a one-line message naming the flag or config key."""


class Service:
    """One vehicle's supervisor process: asyncio glue around :class:`Supervisor`.
    ``await run()`` returns the exit code."""

    def __init__(self, cfg: config.Config, url: LinkURL, vehicle: str, *,
                 lockstep: bool = False, duration_s: float | None = None, bus: Any = None,
                 core_api: CoreApi | None = None, airframe: str = "thesis"):
        self.cfg = cfg
        self.airframe = airframe
        self._af_job: concurrent.futures.Future | None = None   # the airframe's config
        self.url = url
        self.vehicle = vehicle
        self.lockstep = lockstep
        self.bus = bus
        self._design_fn, self._core_factory, consts = core_api or default_core()
        self.sup = Supervisor(cfg, vehicle, consts, lockstep=lockstep, duration_s=duration_s,
                              heading_kinematics=airframe != "thesis")
        self.link: MavlinkLink | None = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self.errors = RateLimitedLog(log, 5.0, clock=time.monotonic)
        self._stop: asyncio.Event | None = None
        self.fatal: str | None = None
        self._timer_handle: asyncio.TimerHandle | None = None    # lag probe + watchdog
        self._timer_on = False
        self.trace = _loop_trace()          # FTC_LOOP_TRACE (looptrace.py): off by default
        self._began = 0.0                   # loop time the tick being answered began
        self._status_due = math.inf         # loop time the next status snapshot is due
        # the status snapshots taken by a tick (after its command) and by the status task
        self.status_taken: collections.Counter[str] = collections.Counter()

    # ================================================================== life cycle
    async def run(self) -> int:
        self.loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self.loop.add_signal_handler(sig, self._on_signal, sig)
            except (NotImplementedError, RuntimeError, ValueError):
                pass  # not the main thread (tests) or not supported
        if self.airframe != "thesis":
            self._start_airframe()
        mc = self.cfg.mavlink
        try:
            self.link = await open_link(self.url, system_id=mc.system_id,
                                        on_sample=self._on_sample,
                                        component_id=mc.service_component,
                                        vehicle_component=mc.vehicle_component,
                                        heartbeat_hz=mc.heartbeat_hz, mavlink_cfg=mc,
                                        limits_rad=tuple(self.sup.limits),
                                        on_command=self._on_command)
        except OSError as exc:
            raise FatalError(f"--mavlink {self.url}: cannot open the UDP endpoint: "
                             f"{exc.strerror or exc}") from None
        self.link.pairer.on_repeat = self._on_repeat
        self.link.on_heartbeat = self.sup.on_heartbeat      # lockstep: the vehicle lives
        if self.bus is not None and self.trace is not None:
            self.bus.trace = self.trace
        if self.bus is not None and hasattr(self.bus, "on_setpoint"):
            self.bus.on_setpoint = self._on_setpoint_payload    # called on Zenoh's thread
        if self.bus is not None and not self.bus.is_open:
            if getattr(self.bus, "security", False) is None:
                self.bus.configure(self.cfg.zenoh)      # TLS / access control from [zenoh]
            try:
                self.bus.open()             # after the UDP endpoint: fail fast on a busy port
            except BaseException:
                self.link.close()
                raise
        self._dispatch(self.sup.start())    # a configured rate designs now (worker thread)
        self._publish_summary()
        rate = self.sup.rate_hz
        log.info("service %s: MAVLink %s (system %d), %s, rate %s", self.vehicle, self.url,
                 mc.system_id, "lockstep" if self.lockstep else "real time",
                 f"{rate:g} Hz (config)" if rate else "from telemetry")
        tasks = [self.loop.create_task(self._status_task(), name="status")]
        self._timer_on = True
        self._timer()                           # first wake-up one probe interval from now
        try:
            await self._stop.wait()
        finally:
            self._timer_on = False
            if self._timer_handle is not None:
                self._timer_handle.cancel()
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            try:        # no await from here to the link's close: nothing is handled after it
                self._dispatch(self.sup.on_stop(self._now()))   # the alerts still held
            except Exception as exc:    # stopping must go on
                log.error("last alerts at stop: %r", exc)
            self.link.close()
            self._publish_status()              # last word on the bus
            log.info("service %s stopped: %s", self.vehicle, self.summary_line())
            if self.trace is not None:
                self.trace.close(rate_hz=self.sup.rate_hz, summary=self.summary_line())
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
        self.stop()

    def _now(self) -> float:
        assert self.loop is not None
        return self.loop.time()

    # ================================================================== actions
    def _dispatch(self, actions: list[Action]) -> None:
        """Carry out the supervisor's actions, in order."""
        for a in actions:
            if isinstance(a, Command):
                self._send(a)
            elif isinstance(a, Alert):
                if self.bus is not None:
                    self.bus.publish_alert(a)       # serialised by the bus thread
                log.info("alert %s", a.to_dict())
            elif isinstance(a, StatusText):
                if self.link is not None:
                    self.link.send_statustext(a.severity, a.text)
            elif isinstance(a, StartDesign):
                self._start_design(a.rate_hz)
            elif isinstance(a, SetPeriod):
                if self.link is not None:
                    self.link.pairer.set_period(a.period_s)
            elif isinstance(a, ResetPairer):
                if self.link is not None:
                    self.link.pairer.reset()
            elif isinstance(a, Stop):
                if a.fatal is not None:
                    self._fail(a.fatal)
                else:
                    self.stop()

    def _send(self, cmd: Command) -> None:
        if self.link is not None:
            self.link.send_command(cmd.time_usec, cmd.aileron, cmd.rudder, self.lockstep)

    # ================================================================== the tick
    def _on_sample(self, s: Sample) -> None:
        assert self._stop is not None
        if self._stop.is_set():
            return                  # stopping (e.g. --duration reached): answer nothing more
        t0 = time.perf_counter_ns()
        self._began = now = self._now()
        self._answer(self.sup.on_sample(s, now), t0)

    def _answer(self, actions: list[Action], t0: int) -> None:
        """Carry out a sample's actions; once its command has left, tell the supervisor when
        (and the tick's compute time since ``t0``, perf_counter ns)."""
        sent_at = None
        for a in actions:
            if isinstance(a, Command) and sent_at is None:
                self._send(a)
                sent_at = self._now()
            else:
                self._dispatch([a])
        if sent_at is not None:
            tick_us = (time.perf_counter_ns() - t0) * 1e-3
            if self.trace is not None:
                s = self.sup.pending
                if s is not None:
                    self.trace.tick(s.arrived, self._began, sent_at, tick_us)
            self._dispatch(self.sup.on_sent(sent_at, self._now(), tick_us))
            if sent_at >= self._status_due:
                self._status_now("tick")    # in the idle gap after the command (status task)

    def _on_setpoint_payload(self, payload: bytes) -> None:
        """A setpoint put (Zenoh's thread): to the loop thread."""
        loop = self.loop
        if loop is None or loop.is_closed():
            return
        try:
            loop.call_soon_threadsafe(self._setpoint_payload, bytes(payload))
        except RuntimeError:                # the loop closed meanwhile: we are stopping
            pass

    def _setpoint_payload(self, payload: bytes) -> None:
        self._dispatch(self.sup.on_setpoint(payload, self._now()))

    def _on_command(self, m: Any, addr: tuple) -> None:
        """A COMMAND_LONG addressed to us: MAV_CMD_GUIDED_CHANGE_HEADING sets the heading
        setpoint (ACK ACCEPTED / DENIED); any other command is UNSUPPORTED. A
        SET_ATTITUDE_TARGET sets the roll setpoint (no ACK in MAVLink: a refusal is an alert
        and a STATUSTEXT)."""
        from .link import mavlink2
        if m.get_type() == "SET_ATTITUDE_TARGET":
            self._dispatch(self.sup.on_attitude_target(int(m.type_mask), list(m.q),
                                                       self._now()))
            return
        if m.command == MAV_CMD_GUIDED_CHANGE_HEADING:
            actions, ok = self.sup.on_heading_command(float(m.param1), float(m.param2),
                                                      self._now())
            self._dispatch(actions)
            result = mavlink2.MAV_RESULT_ACCEPTED if ok else mavlink2.MAV_RESULT_DENIED
        else:
            result = mavlink2.MAV_RESULT_UNSUPPORTED
        if self.link is not None:
            self.link.send_ack(int(m.command), result, m.get_srcSystem(), m.get_srcComponent(),
                               addr)

    def _on_repeat(self, time_usec: int) -> bool:
        """A re-sent copy of the last sample (link.Pairer.on_repeat): True if taken."""
        actions = self.sup.on_repeat(time_usec)
        if actions is None:
            return False
        self._dispatch(actions)
        return True

    # The lag probe and the link watchdog: one timer callback (loop.call_at) serves both,
    # rather than two tasks sleeping in a loop, which cost a future, a timer and a task step per
    # wake-up, and every wake-up costs (issue 13: the service's CPU per tick; ~100 us of CPU
    # each on a loaded machine, and the loop thread busy with it when a sample comes). The lag
    # probe runs only when it tells something (Supervisor.probe_wanted: real time, samples
    # without the kernel's receive time): then every LAG_PROBE_S, the watchdog every ``m``-th
    # time, ``m`` = the watchdog interval min(20 ms, link loss / 5) in probe intervals, rounded
    # (1 at 1 kHz, 4 at 100 and 250 Hz). Otherwise (lockstep, or the kernel's receive times:
    # the usual case) the watchdog alone, which while telemetry flows sleeps until the link
    # could first be found lost (Supervisor.watchdog_quiet_until) plus at most 1 ms, at most
    # WATCH_S, rather than one interval: the link is found lost within [timeout, timeout +
    # interval] of the last sample, as before (at 1 kHz: ~40 wake-ups/s instead of 200).
    # ``due``: the loop time it was meant to run at.
    def _timer(self, due: float | None = None, n: int = 0) -> None:
        """The loop-lag probe (Supervisor.on_probe) and the link watchdog
        (Supervisor.on_watchdog); schedules the next wake-up even if the supervisor raised."""
        interval = min(0.02, self.sup.loss_timeout_s() / 5)
        probe = self.sup.probe_wanted()
        m = max(1, round(interval / LAG_PROBE_S)) if probe else 1
        now = 0.0
        try:
            if due is not None:
                now = self._now()
                if probe:
                    self.sup.on_probe(due, now)
                if n % m == 0:
                    self._dispatch(self.sup.on_watchdog(due, now))
        finally:
            if self.trace is not None and due is not None:
                self.trace.event("timer", now, self._now())
            loop = self.loop
            if self._timer_on and loop is not None and not loop.is_closed():
                if probe:
                    nxt = loop.time() + LAG_PROBE_S
                else:
                    nxt = loop.time() + interval
                    quiet = self.sup.watchdog_quiet_until()
                    if quiet is not None:
                        nxt = max(nxt, min(quiet + min(1e-3, interval), loop.time() + WATCH_S))
                self._timer_handle = loop.call_at(nxt, self._timer, nxt, (n + 1) % m)

    # ================================================================== design
    def _start_airframe(self) -> None:
        """Trim and linearise the airframe in a worker thread (module docstring)."""
        from aerosonde.linearise import airframe_config
        assert self.loop is not None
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
        assert self._af_job is not None
        try:
            ac = self._af_job.result()
        except Exception as exc:
            from aerosonde.airframe import AirframeError
            msg = (str(exc) if isinstance(exc, AirframeError)
                   else f"airframe {self.airframe}: {type(exc).__name__}: {exc}")
            log.error("%s", msg)
            self._fail(msg)
            return
        self.cfg = ac.cfg
        self.sup.cfg = ac.cfg
        self.sup.set_limits(ac.limits_rad)
        if self.link is not None and getattr(self.link, "limits_rad", None) is not None:
            self.link.limits_rad = tuple(ac.limits_rad)     # SERVO_OUTPUT_RAW decoding
        log.info("%s (%.2f s)", ac.line, ac.seconds)
        self._publish_summary()

    def _build(self, rate_hz: float) -> tuple[Any, Any]:
        d = self._design_fn(self._airframe_cfg(), rate_hz)
        return d, self._core_factory(d)

    def _start_design(self, rate_hz: float) -> None:
        assert self.loop is not None
        fut = self.loop.run_in_executor(None, self._build, rate_hz)
        fut.add_done_callback(self._design_done)

    def _design_done(self, fut: asyncio.Future) -> None:
        try:
            built = fut.result()
        except (config.ConfigError, FatalError) as exc:
            self._dispatch(self.sup.on_design_failed(str(exc)))
            return
        except Exception as exc:
            self._dispatch(self.sup.on_design_failed(
                f"design at {self.sup.rate_hz:g} Hz failed: {exc!r}"))
            return
        assert self._stop is not None
        if self._stop.is_set():
            return
        # everything alive now (modules, the kernel, the design: ~126 000 objects) lives as
        # long as the process: out of the collector's sight, a full collection in flight walks
        # only what was allocated since (a full walk took 82-101 ms at start-up at load 5-8,
        # i.e. ~100 missed ticks at 1 kHz when one falls in flight; issue 13). gc.freeze is
        # O(1): nothing is collected here.
        gc.freeze()
        t0 = time.perf_counter_ns()
        design, core = built
        actions = self.sup.on_design_ready(design, core, self._now())
        self._publish_summary()
        self._answer(actions, t0)          # the sample held meanwhile, if any

    # ================================================================== status
    def mode(self) -> str:
        return self.sup.mode()

    def status(self) -> Status:
        """A status snapshot (copies; ``Status.to_dict`` serialises it, on the bus thread)."""
        link = dict(self.link.counters) if self.link is not None else None
        return self.sup.status(self._now() if self.loop is not None else time.monotonic(),
                               link=link)

    def _publish_status(self) -> None:
        if self.bus is not None and self.sup.has_status():
            self.bus.publish_status(self.status())

    # The status snapshot, every 1 / status_hz: taken by the first tick past its due time, in
    # the idle gap right after that tick's command has left (_answer), so it never stands
    # between a sample and its command; by the status task only when no tick took it within
    # half a status period (no telemetry: before the design, the link lost, lockstep waiting).
    def _status_now(self, by: str) -> None:
        """Take and publish the status snapshot that is due (``by``: "tick" or "task", counted
        in :attr:`status_taken`); the next one is due a status period later (a period from now
        after a longer gap)."""
        self.status_taken[by] += 1
        t_s = self._now()
        period = 1.0 / self.sup.scfg.status_hz
        self._status_due += period
        if self._status_due <= t_s:
            self._status_due = t_s + period
        try:
            self._publish_status()
        except Exception as exc:
            self.errors("status_error", repr(exc), logging.ERROR)
        if self.trace is not None:
            self.trace.event("status", t_s, self._now())

    async def _status_task(self) -> None:
        period = 1.0 / self.sup.scfg.status_hz
        self._status_due = self._now() + period
        while True:
            late = self._status_due + 0.5 * period      # no tick took it by then
            await asyncio.sleep(max(0.0, late - self._now()))
            if self._now() >= self._status_due + 0.5 * period:
                self._status_now("task")

    def summary(self) -> dict:
        c = self.cfg
        return {
            "vehicle": self.vehicle,
            "mavlink": str(self.url),
            "system_id": c.mavlink.system_id,
            "lockstep": self.lockstep,
            "airframe": self.airframe,
            "rate_hz": self.sup.rate_hz,
            "rate_source": self.sup.rate_source,
            "models": list(self.sup.model_names),
            "limit_rad": list(c.actuators.limit_rad),
            "service": dataclasses.asdict(c.service),
            "sprt": dataclasses.asdict(c.sprt),
            "config_source": c.source,
            "design": self._design_summary(),
        }

    def _design_summary(self) -> dict | None:
        fn = getattr(self.sup.design, "summary", None)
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
        sup = self.sup
        ls = sup.loop_stats(self._now() if self.loop is not None else 0.0).to_dict()
        return (f"{ls['ticks']} ticks, vehicle time {sup.vehicle_elapsed:.2f} s, tick p99 "
                f"{ls['tick_us_p99']} us, missed {ls['missed']}, predicted {ls['predicted']}, "
                f"alerts {sup.alert_seq}, late_network {sup.counters['late_network']}, "
                f"stalls {sup.counters['stalls']}, latency p50 {sup.run_latency_us(50)} p99 "
                f"{sup.run_latency_us(99)} us (run)")
