"""The simulator run loop: plant + actuators + MAVLink over UDP, real time or lockstep.

Timing (docs/DESIGN.md): sample k is at t_k = k / rate and reports x(t_k); the plant then
integrates [t_k, t_k+1) in ``physics_substeps`` exact ZOH sub-steps of h = T / substeps.

* **Real time**: paced by the wall clock (``loop.time()``); sim time = wall time since start.
  Period k is integrated when its end is due; a command (or an injected fault) that arrived at sim
  time a applies from the first sub-step starting at or after a, the previous one holding until
  then. Lateness of every sample against its deadline is measured; a sample sent more than one
  period late is an *overrun*. If the loop falls more than max(1 s, 50 periods) behind it
  re-anchors its clock (a *slip*, logged) instead of bursting.
* **Lockstep**: after sending sample k the simulator waits for the HIL_ACTUATOR_CONTROLS (or
  SET_ACTUATOR_CONTROL_TARGET) stamped with sample k's time_usec, then integrates period k with it.
  While it waits it heartbeats, re-sends sample k at each heartbeat (so a late-starting peer can
  pick it up) and logs that it waits every ``sim.lockstep_wait_log_s``.

Reported with each sample k (SERVO_OUTPUT_RAW, INTERFACES.md): the command applied over the
period just flown, [t_k-1, t_k) -- the one in effect (after failsafe) throughout it, or, when a
command took effect inside it (real time: it arrived after the period began), the mean over the
period's physics sub-steps. It is the command, not the deflection: a surface fault is not in it.

Command timeout: no fresh command for ``sim.command_timeout_s`` of sim time -> failsafe
(``neutral``: command 0; ``hold``: keep the last command), logged at engage and release.
"""
from __future__ import annotations

import asyncio
import bisect
import collections
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from aerosonde.plant import Plant, wrap_pi_scalar
from ftc_mavlink import addressed_to, servo_us, stamp32

from .actuators import EPS, Actuators, Fault, fault_from_spec
from .link import UdpLink, parse_url
from .mav import Codec, mavlink
from .recording import TlogWriter, TruthWriter

__all__ = ["SimOptions", "Simulator", "run_simulator", "new_event_loop"]

log = logging.getLogger("sim_bridge.sim")
flog = logging.getLogger("sim_bridge.faults")
clog = logging.getLogger("sim_bridge.commands")

ACT_NAMES = ("aileron", "rudder")
MAV_CMD_INJECT_FAILURE = 420
FAILURE_UNIT_SYSTEM_SERVO = 102
# FAILURE_TYPE -> fault kind (None = clear); DRIFT (8) is newer than some pymavlink enums
FAILURE_TYPES = {0: None, 1: "float", 2: "stuck", 4: "abrupt", 7: "intermittent", 8: "incipient"}
LATENCY_WINDOW = 200_000
# untargeted commands taken only from our own system id (see Simulator.on_datagram)
OWN_SYSTEM_ONLY = frozenset({"HIL_ACTUATOR_CONTROLS"})
# ATTITUDE and AOA_SSA of one sample travel in one UDP datagram (two MAVLink frames): half the
# syscalls and wake-ups on both sides; pymavlink, MAVProxy and ftc_service parse every frame of a
# datagram. Each frame is still its own tlog record.
BUNDLE_SAMPLE = True


@dataclass
class SimOptions:
    mavlink: str = "udpout:127.0.0.1:14540"
    rate_hz: float = 100.0
    duration: float | None = None
    seed: int = 0
    lockstep: bool = False
    noise: bool = True
    faults: Sequence = ()          # config.FaultSpec, in addition to cfg.sim.faults
    tlog: str | None = None
    truth: str | None = None


@dataclass
class Stats:
    samples_sent: int = 0
    commands: dict = field(default_factory=lambda: {"hil": 0, "sact": 0, "rc": 0})
    dropped: dict = field(default_factory=dict)
    ignored: dict = field(default_factory=dict)   # valid messages not used, by type
    heartbeats: int = 0
    overruns: int = 0
    slips: int = 0
    failsafe_engaged: int = 0
    fault_onsets: int = 0
    fault_clears: int = 0
    injections: dict = field(default_factory=dict)
    lateness: collections.deque = field(
        default_factory=lambda: collections.deque(maxlen=LATENCY_WINDOW))
    cmd_latency: collections.deque = field(
        default_factory=lambda: collections.deque(maxlen=LATENCY_WINDOW))

    def drop(self, why: str, n: int = 1) -> None:
        self.dropped[why] = self.dropped.get(why, 0) + n


def _pct(values, q) -> float:
    if not values:
        return float("nan")
    return float(np.percentile(np.fromiter(values, float, len(values)), q))


def new_event_loop() -> asyncio.AbstractEventLoop:
    """An event loop with microsecond timer resolution.

    The default epoll selector rounds timeouts up to whole milliseconds, which makes pacing above
    ~500 Hz jittery; ``select()`` takes microseconds (fine for our one or two sockets).
    """
    import selectors
    return asyncio.SelectorEventLoop(selectors.SelectSelector())


class Simulator:
    def __init__(self, cfg, opts: SimOptions) -> None:
        self.cfg = cfg
        self.opts = opts
        self.endpoint = parse_url(opts.mavlink)
        self.rate = float(opts.rate_hz)
        self.T = 1.0 / self.rate
        self.N = int(cfg.sim.physics_substeps)
        self.denom = self.rate * self.N
        self.K = None if opts.duration is None else int(round(opts.duration * self.rate))
        self.plant = Plant.from_config(cfg, self.rate, opts.seed, noise=opts.noise)
        self.h = self.plant.h
        self.act = Actuators(cfg.actuators.limit_rad, cfg.actuators.rate_limit_rad_s, self.h)
        self.limits = tuple(float(v) for v in cfg.actuators.limit_rad)
        n = self.plant.n
        x0 = cfg.model.initial_state
        self.x = np.array(x0, float) if len(x0) == n else np.zeros(n)
        self.sysid = cfg.mavlink.system_id
        self.compid = cfg.mavlink.vehicle_component
        self.codec = Codec.from_config(cfg.mavlink, self.compid)   # signing per [mavlink]
        self.timeout = float(cfg.sim.command_timeout_s)
        self.failsafe_mode = cfg.sim.failsafe
        self.allow_injection = bool(cfg.sim.allow_fault_injection)
        self.wait_log_s = float(cfg.sim.lockstep_wait_log_s)
        self.hb_period = 1.0 / float(cfg.mavlink.heartbeat_hz)
        self.stats = Stats()

        from config import parse_fault_spec
        specs = [parse_fault_spec(s) for s in cfg.sim.faults] + list(opts.faults)
        self.schedule: list[tuple[float, int, int, Fault]] = []
        for i, sp in enumerate(specs):
            f = fault_from_spec(sp)
            self.schedule.append((f.onset, i, sp.actuator_index, f))
            if f.kind == "intermittent" and f.params["width"] < self.h:
                log.warning("fault %s:%s width %.4g s is below the physics step %.4g s; "
                            "pulses will be missed", sp.actuator, f.kind, f.params["width"],
                            self.h)
        self.schedule.sort(key=lambda e: (e[0], e[1]))

        # command / event state
        self.events: collections.deque = collections.deque()  # (t_arr, kind, payload)
        self.u_latest = [0.0, 0.0]       # latest command received (rad)
        self.u_applied = (0.0, 0.0)      # command in effect in the plant (rad)
        self.u_period = (0.0, 0.0)       # command applied over the last period (rad, see below)
        self.t_last_cmd = 0.0            # sim time the command in effect arrived
        self.failsafe = False
        self.last_stamp = {"hil": -1, "sact": -1}
        self.peers_seen: set = set()
        self._flag_warned = False

        # loop state
        self.k = 0
        self.t0 = 0.0
        self.loop: asyncio.AbstractEventLoop | None = None
        self.link: UdpLink | None = None
        self.tlog: TlogWriter | None = None
        self.truth: TruthWriter | None = None
        self._stop = False
        self._answered = False
        self._answer_fut: asyncio.Future | None = None
        self._last_sample_msgs: tuple = ()
        self._advances = 0
        self.wall_start = 0.0
        self.wall_elapsed = 0.0
        self.cpu_start = 0.0
        self.cpu_elapsed = 0.0

    # ================================================================== helpers
    def stamp_usec(self, k: int) -> int:
        return int(round(k * 1e6 / self.rate))

    def t_of(self, k: int) -> float:
        return k / self.rate

    def sim_now(self, t_loop: float) -> float:
        """Sim time of a loop-clock instant (lockstep: sim time is frozen at t_k while waiting)."""
        if self.opts.lockstep:
            return self.t_of(self.k)
        return t_loop - self.t0

    def request_stop(self) -> None:
        self._stop = True
        fut = self._answer_fut
        if fut is not None and not fut.done():
            fut.set_result(False)

    # ================================================================== sending
    def _send(self, *msgs) -> None:
        """Encode ``msgs`` and send them in one datagram (each is a separate tlog record)."""
        bufs = [self.codec.encode(m) for m in msgs]
        if self.link is not None:
            self.link.send(bufs[0] if len(bufs) == 1 else b"".join(bufs))
        if self.tlog is not None:
            for buf in bufs:
                self.tlog.write(buf)

    def _send_pending_sample(self) -> None:
        if self._last_sample_msgs:
            self._send_sample_msgs(self._last_sample_msgs)

    def _send_sample_msgs(self, msgs) -> None:
        if BUNDLE_SAMPLE:
            self._send(*msgs)
        else:
            for m in msgs:
                self._send(m)

    def _send_heartbeat(self) -> None:
        status = mavlink.MAV_STATE_CRITICAL if self.failsafe else mavlink.MAV_STATE_ACTIVE
        self._send(mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_GENERIC,
            mavlink.MAV_MODE_FLAG_HIL_ENABLED, 0, status, 3))

    def _statustext(self, severity: int, text: str) -> None:
        self._send(mavlink.MAVLink_statustext_message(severity, text.encode()[:50]))

    def _send_sample(self, k: int) -> None:
        t = self.t_of(k)
        delta = np.array(self.act.delta, float)
        y = self.plant.measure(self.x, delta).tolist()
        att = mavlink.MAVLink_attitude_message(
            int(round(t * 1e3)) & 0xFFFFFFFF, y[3], 0.0, wrap_pi_scalar(y[4]), y[1], 0.0, y[2])
        ssa = mavlink.MAVLink_aoa_ssa_message(self.stamp_usec(k), 0.0, math.degrees(y[0]))
        # what the vehicle applied over [t_k-1, t_k) (u_period), first: a receiver has it when
        # the sample completes (ftc_mavlink.servo: 1500 +/- 500 us over +/-limit)
        ua, ur = self.u_period
        servo = mavlink.MAVLink_servo_output_raw_message(
            stamp32(self.stamp_usec(k)), 0, servo_us(ua / self.limits[0]), 0, 0,
            servo_us(ur / self.limits[1]), 0, 0, 0, 0)
        self._last_sample_msgs = (servo, att, ssa)
        self._send_sample_msgs(self._last_sample_msgs)
        self.stats.samples_sent += 1

    def _ack(self, m, result: int) -> None:
        self._send(mavlink.MAVLink_command_ack_message(
            m.command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()))

    # ================================================================== receiving
    def on_datagram(self, data: bytes, addr, t_recv: float) -> None:
        """Decode one datagram; every message is handled or counted once by reason.

        Addressing (INTERFACES.md; :func:`ftc_mavlink.addressed_to`): a message from any system
        is taken when it is addressed to us (``target_system`` 0 or ours, ``target_component``
        0 or ours; else ``not_for_us``), so a ground station with its own system id (MAVProxy:
        255) can override RC or inject a failure. HIL_ACTUATOR_CONTROLS carries no target: it is
        our own system's command stream (the onboard computer's), taken only from our system id
        (else ``foreign_sysid``). Our own system/component looped back: ``own_component``. With
        signing on, the codec has refused every unsigned message (``unsigned``) before this.
        """
        msgs, bad = self.codec.decode_datagram(data)
        for why in bad:
            self.stats.drop(why)
        for m in msgs:
            if self.tlog is not None:
                self.tlog.write(m.get_msgbuf())
            src = m.get_srcSystem()
            if src == self.sysid and m.get_srcComponent() == self.compid:
                self.stats.drop("own_component")
                continue
            to_us = addressed_to(m, self.sysid, self.compid)
            if to_us is False:
                self.stats.drop("not_for_us")
                continue
            if to_us is None and src != self.sysid and m.get_type() in OWN_SYSTEM_ONLY:
                self.stats.drop("foreign_sysid")
                continue
            # with signing on, only a signed message may redirect our telemetry
            if self.codec.trusted(m) and self.link.set_peer(addr) and self.opts.lockstep:
                self._send_pending_sample()  # a new peer: give it the pending sample
            self._handle(m, t_recv)

    def _handle(self, m, t_recv: float) -> None:
        typ = m.get_type()
        if typ == "HIL_ACTUATOR_CONTROLS":
            c = m.controls
            if bool(m.flags & 1) != self.opts.lockstep and not self._flag_warned:
                self._flag_warned = True
                clog.warning("HIL_ACTUATOR_CONTROLS flags bit 0 (lockstep) is %s but the "
                             "simulator runs in %s", "set" if m.flags & 1 else "clear",
                             "lockstep" if self.opts.lockstep else "real time")
            self._command("hil", (c[0], c[2]), m.time_usec, t_recv)
        elif typ == "SET_ACTUATOR_CONTROL_TARGET":
            if m.group_mlx != 0:
                self.stats.drop("unsupported_group")
                return
            c = m.controls
            self._command("sact", (c[0], c[2]), m.time_usec, t_recv)
        elif typ == "RC_CHANNELS_OVERRIDE":
            vals = []
            for pwm in (m.chan1_raw, m.chan4_raw):
                vals.append(None if pwm in (0, 65535) else (pwm - 1500) / 500.0)
            if vals[0] is None and vals[1] is None:
                self.stats.drop("rc_no_channels")
                return
            self._command("rc", tuple(vals), None, t_recv)
        elif typ == "COMMAND_LONG":
            self._command_long(m, t_recv)
        elif typ == "HEARTBEAT":
            self.stats.heartbeats += 1
            key = (m.get_srcSystem(), m.get_srcComponent())
            if key not in self.peers_seen:
                self.peers_seen.add(key)
                log.info("heartbeat from %d/%d (type %d)", key[0], key[1], m.type)
        else:
            self.stats.ignored[typ] = self.stats.ignored.get(typ, 0) + 1

    def _command(self, source: str, norm, stamp, t_recv: float) -> None:
        """A surface command; ``norm`` = (aileron, rudder) normalised, None = keep that one."""
        vals = []
        for v in norm:
            if v is None:
                vals.append(None)
                continue
            if not math.isfinite(v):
                self.stats.drop("bad_value")
                return
            vals.append(min(max(float(v), -1.0), 1.0))
        lockstep = self.opts.lockstep
        want = self.stamp_usec(self.k)
        if stamp is not None:
            if lockstep:
                if stamp < want:
                    self.stats.drop("stale")
                    return
                if stamp > want:
                    self.stats.drop("future_stamp")
                    return
            else:
                if stamp < self.last_stamp[source]:
                    self.stats.drop("stale")
                    return
                self.last_stamp[source] = stamp
                self.stats.cmd_latency.append(self.sim_now(t_recv) - stamp * 1e-6)
        self.stats.commands[source] += 1
        for j in (0, 1):
            if vals[j] is not None:
                self.u_latest[j] = vals[j] * self.limits[j]
        t_arr = self.sim_now(t_recv)
        self.events.append((t_arr, "cmd", (self.u_latest[0], self.u_latest[1])))
        if lockstep and stamp is not None and stamp == want:
            self._answered = True
            fut = self._answer_fut
            if fut is not None and not fut.done():
                fut.set_result(True)

    def _command_long(self, m, t_recv: float) -> None:
        if m.command != MAV_CMD_INJECT_FAILURE:
            clog.info("COMMAND_LONG %d from %d/%d unsupported", m.command, m.get_srcSystem(),
                      m.get_srcComponent())
            self.stats.ignored["COMMAND_LONG"] = self.stats.ignored.get("COMMAND_LONG", 0) + 1
            self._ack(m, mavlink.MAV_RESULT_UNSUPPORTED)
            return
        unit, ftype, inst = m.param1, m.param2, m.param3

        def answer(result: int, why: str) -> None:
            name = {mavlink.MAV_RESULT_ACCEPTED: "ACCEPTED", mavlink.MAV_RESULT_DENIED: "DENIED",
                    mavlink.MAV_RESULT_UNSUPPORTED: "UNSUPPORTED"}.get(result, str(result))
            self.stats.injections[name] = self.stats.injections.get(name, 0) + 1
            flog.info("MAV_CMD_INJECT_FAILURE unit=%g type=%g instance=%g -> %s%s",
                      unit, ftype, inst, name, f" ({why})" if why else "")
            self._ack(m, result)

        if not self.allow_injection:
            return answer(mavlink.MAV_RESULT_DENIED, "sim.allow_fault_injection is false")
        if not (math.isfinite(unit) and int(unit) == FAILURE_UNIT_SYSTEM_SERVO):
            return answer(mavlink.MAV_RESULT_UNSUPPORTED, "only FAILURE_UNIT_SYSTEM_SERVO")
        if not (math.isfinite(ftype) and int(ftype) in FAILURE_TYPES):
            return answer(mavlink.MAV_RESULT_UNSUPPORTED, "failure type not simulated")
        if not (math.isfinite(inst) and int(inst) in (0, 1, 2)):
            return answer(mavlink.MAV_RESULT_DENIED, "instance must be 1 aileron, 2 rudder, 0 all")
        kind = FAILURE_TYPES[int(ftype)]
        surfaces = (0, 1) if int(inst) == 0 else (int(inst) - 1,)

        def p(v, default):
            return float(v) if math.isfinite(v) else default

        params: dict = {}
        if kind == "abrupt":
            params = {"magnitude": p(m.param5, 0.3)}
        elif kind == "incipient":
            params = {"rate": p(m.param5, 1.0)}
        elif kind == "intermittent":
            params = {"amplitude": p(m.param5, 1.0), "period": p(m.param6, 2.0),
                      "width": p(m.param7, 0.08)}
            if not (0 < params["width"] < params["period"]):
                return answer(mavlink.MAV_RESULT_DENIED, "need 0 < width (param7) < period")
        t_arr = self.sim_now(t_recv)
        for j in surfaces:
            f = None if kind is None else Fault(kind, t_arr, dict(params), "inject")
            self.events.append((t_arr, "fault", (j, f)))
        answer(mavlink.MAV_RESULT_ACCEPTED, "")

    # ================================================================== physics
    def _activate_fault(self, j: int, f: Fault | None, s: float) -> None:
        name = ACT_NAMES[j]
        if f is None:
            old = self.act.clear_fault(j)
            if old is None:
                flog.info("t=%.4f s %s: clear requested, no fault active", s, name)
                return
            self.stats.fault_clears += 1
            flog.warning("t=%.4f s %s fault cleared (was %s)", s, name, old.describe())
            self._statustext(mavlink.MAV_SEVERITY_NOTICE, f"t={s:.3f} {name} fault cleared")
            return
        if f.source == "inject":
            f.onset = s
        old = self.act.set_fault(j, f)
        if old is not None:
            self.stats.fault_clears += 1
            flog.warning("t=%.4f s %s fault cleared (replaced: was %s)", s, name, old.describe())
        self.stats.fault_onsets += 1
        extra = f" frozen at {f.frozen:.4f} rad" if f.kind == "stuck" else ""
        flog.warning("t=%.4f s %s fault onset (%s): %s%s", s, name, f.source, f.describe(),
                     extra)
        self._statustext(mavlink.MAV_SEVERITY_WARNING, f"t={s:.3f} {name} {f.describe()}")

    def _process_due(self, s: float) -> None:
        ev = self.events
        sc = self.schedule
        while True:
            te = ev[0][0] if ev else math.inf
            ts = sc[0][0] if sc else math.inf
            if min(te, ts) > s + EPS:
                return
            if ts <= te:
                _, _, j, f = sc.pop(0)
                self._activate_fault(j, f, s)
                continue
            t_arr, kind, payload = ev.popleft()
            if kind == "cmd":
                self.u_applied = payload
                self.t_last_cmd = t_arr
                if self.failsafe:
                    self.failsafe = False
                    log.warning("t=%.4f s failsafe released: command received", s)
                    self._statustext(mavlink.MAV_SEVERITY_NOTICE, f"t={s:.3f} failsafe released")
            else:
                self._activate_fault(payload[0], payload[1], s)

    def _update_failsafe(self, s: float) -> None:
        if not self.failsafe and s - self.t_last_cmd > self.timeout + EPS:
            self.failsafe = True
            self.stats.failsafe_engaged += 1
            log.warning("t=%.4f s failsafe engaged (%s): no command for %.3f s", s,
                        self.failsafe_mode, s - self.t_last_cmd)
            self._statustext(mavlink.MAV_SEVERITY_WARNING,
                             f"t={s:.3f} failsafe {self.failsafe_mode}: no command")

    def _u_effective(self):
        if self.failsafe and self.failsafe_mode == "neutral":
            return (0.0, 0.0)
        return self.u_applied

    def _integrate_period(self, k: int) -> None:
        """Integrate [t_k, t_k+1): actuator/fault/failsafe logic at every sub-step start, then
        the exact closed-form propagation of the N sub-steps (Plant.advance_period)."""
        plant = self.plant
        N = self.N
        base = k * N
        denom = self.denom
        d = plant.draw_disturbance()
        x = self.x
        s = base / denom
        if self.events or (self.schedule and self.schedule[0][0] <= s + EPS):
            self._process_due(s)
        self._update_failsafe(s)
        u = self._u_effective()
        self.act.begin(s, u)
        if self.truth is not None:
            self.truth.write(s, x, u, self.act.delta, self.act.active_kinds(), self.failsafe, d)
        s_last = (base + N - 1) / denom
        quiet = (self.act.is_static()
                 and not (self.events and self.events[0][0] <= s_last + EPS)
                 and not (self.schedule and self.schedule[0][0] <= s_last + EPS)
                 and (self.failsafe or s_last - self.t_last_cmd <= self.timeout + EPS))
        if quiet:  # nothing can change inside the period: constant deflection
            self.x = plant.advance_period(x, self.act.delta, d)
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
            self.x = plant.advance_period(x, self.act.period_deltas(), d)
            # the command applied over the period: the one held throughout (a lost or late
            # command: the previous one), or the sub-step mean when one arrived within it
            self.u_period = (acc[0] / N, acc[1] / N) if changed else u
        self._advances += 1

    def _final_truth_row(self, k: int) -> None:
        if self.truth is None:
            return
        s = self.t_of(k)
        u = self._u_effective()
        self.truth.write(s, self.x, u, self.act.peek(s, u), self.act.active_kinds(),
                         self.failsafe, np.zeros(self.plant.E.shape[1]))

    # ================================================================== loops
    async def _heartbeat_loop(self) -> None:
        seen = -1
        while True:
            self._send_heartbeat()
            if self.opts.lockstep and self._advances == seen:
                self._send_pending_sample()  # re-send sample k for a late peer
            seen = self._advances
            await asyncio.sleep(self.hb_period)

    async def _run_realtime(self) -> None:
        loop = self.loop
        T = self.T
        self.t0 = loop.time()
        self._send_sample(0)
        self.stats.lateness.append(0.0)
        k = 0
        busy = 0
        max_lag = max(1.0, 50 * T)
        while not self._stop and (self.K is None or k < self.K):
            deadline = self.t0 + (k + 1) * T
            now = loop.time()
            if now < deadline:
                await asyncio.sleep(deadline - now)
                busy = 0
            else:
                busy += 1
                if busy >= 8:  # behind: still let datagrams in now and then
                    await asyncio.sleep(0)
                    busy = 0
            if self._stop:
                break
            lag = loop.time() - deadline
            if lag > max_lag:
                self.stats.slips += 1
                log.warning("real time: %.3f s behind at t=%.3f s; re-anchoring the clock "
                            "(sim time no longer equals wall time)", lag, self.t_of(k + 1))
                self.t0 += lag
                self.events = collections.deque(
                    (max(t - lag, self.t_of(k)), kind, p) for t, kind, p in self.events)
            self._integrate_period(k)
            k += 1
            self.k = k
            self._send_sample(k)
            late = loop.time() - (self.t0 + k * T)
            self.stats.lateness.append(late)
            if late > T:
                self.stats.overruns += 1
        self._final_truth_row(k)

    async def _run_lockstep(self) -> None:
        loop = self.loop
        self.t0 = loop.time()
        k = 0
        self.k = 0
        self._answered = False
        self._send_sample(0)
        while not self._stop and (self.K is None or k < self.K):
            waited = 0.0
            while not self._answered and not self._stop:
                fut = loop.create_future()
                self._answer_fut = fut
                handle = loop.call_later(self.wait_log_s,
                                         lambda f=fut: f.done() or f.set_result(False))
                await fut
                handle.cancel()
                self._answer_fut = None
                if not self._answered and not self._stop:
                    waited += self.wait_log_s
                    log.info("lockstep: waiting %.1f s for HIL_ACTUATOR_CONTROLS with "
                             "time_usec=%d (sample %d, t=%.4f s)", waited, self.stamp_usec(k),
                             k, self.t_of(k))
            if self._stop:
                break
            self._integrate_period(k)
            k += 1
            self.k = k
            self._answered = False
            self._send_sample(k)
        self._final_truth_row(k)

    async def run(self) -> dict:
        self.loop = asyncio.get_running_loop()
        self.link = UdpLink(self.endpoint, self.on_datagram)
        await self.link.open()
        if self.opts.tlog:
            self.tlog = TlogWriter(self.opts.tlog)
        if self.opts.truth:
            self.truth = TruthWriter(self.opts.truth, self.plant.n, self.plant.E.shape[1])
        log.info("ftc-sim: %s, %g Hz telemetry, %d physics sub-steps (h = %.6g s), seed %d, "
                 "noise %s, duration %s, %d scheduled fault(s)",
                 "lockstep" if self.opts.lockstep else "real time", self.rate, self.N, self.h,
                 self.opts.seed, "on" if self.opts.noise else "off",
                 "unbounded" if self.K is None else f"{self.K / self.rate:g} s",
                 len(self.schedule))
        self.wall_start = time.perf_counter()
        self.cpu_start = time.thread_time()
        hb = asyncio.ensure_future(self._heartbeat_loop())
        try:
            if self.opts.lockstep:
                await self._run_lockstep()
            else:
                await self._run_realtime()
        finally:
            self.wall_elapsed = time.perf_counter() - self.wall_start
            self.cpu_elapsed = time.thread_time() - self.cpu_start
            hb.cancel()
            try:
                await hb
            except asyncio.CancelledError:
                pass
            await asyncio.sleep(0)  # let the last sends go out
            self.link.close()
            self.codec.close()            # last save of the signing timestamps
            if self.tlog is not None:
                self.tlog.close()
            if self.truth is not None:
                self.truth.close()
        return self.summary()

    # ================================================================== reporting
    def summary(self) -> dict:
        st = self.stats
        sim_t = self.t_of(self.k)
        tx = dict(self.link.tx_dropped) if self.link else {}
        return {
            "mode": "lockstep" if self.opts.lockstep else "realtime",
            "rate_hz": self.rate,
            "sim_time_s": sim_t,
            "wall_time_s": self.wall_elapsed,
            "speedup": sim_t / self.wall_elapsed if self.wall_elapsed > 0 else float("nan"),
            "cpu_time_s": self.cpu_elapsed,
            "cpu_us_per_sample": 1e6 * self.cpu_elapsed / max(st.samples_sent, 1),
            "samples_sent": st.samples_sent,
            "commands": dict(st.commands),
            "dropped": dict(st.dropped),
            "ignored": dict(st.ignored),
            "heartbeats_in": st.heartbeats,
            "rx_datagrams": self.link.rx_datagrams if self.link else 0,
            "tx_dropped": tx,
            "overruns": st.overruns,
            "slips": st.slips,
            "lateness_p50_ms": _pct(st.lateness, 50) * 1e3,
            "lateness_p99_ms": _pct(st.lateness, 99) * 1e3,
            "lateness_max_ms": (max(st.lateness) * 1e3) if st.lateness else float("nan"),
            "cmd_latency_p50_ms": _pct(st.cmd_latency, 50) * 1e3,
            "failsafe_engaged": st.failsafe_engaged,
            "fault_onsets": st.fault_onsets,
            "fault_clears": st.fault_clears,
            "injections": dict(st.injections),
        }


def format_summary(s: dict) -> str:
    def kv(d):
        return " ".join(f"{k}={v}" for k, v in sorted(d.items())) if d else "none"
    line = (f"ftc-sim summary: {s['mode']} {s['rate_hz']:g} Hz, sim {s['sim_time_s']:.3f} s in "
            f"{s['wall_time_s']:.3f} s wall (x{s['speedup']:.2f}); samples sent "
            f"{s['samples_sent']}; commands received {sum(s['commands'].values())} "
            f"({kv(s['commands'])}); dropped packets: {kv(s['dropped'])}")
    if s["mode"] == "realtime":
        line += (f"; overruns {s['overruns']} (lateness p50 {s['lateness_p50_ms']:.3f} ms, "
                 f"p99 {s['lateness_p99_ms']:.3f} ms, max {s['lateness_max_ms']:.3f} ms), "
                 f"slips {s['slips']}; command latency p50 "
                 + ("n/a" if math.isnan(s["cmd_latency_p50_ms"])
                    else f"{s['cmd_latency_p50_ms']:.3f} ms"))
    else:
        line += "; overruns n/a (lockstep)"
    line += (f"; cpu {s['cpu_us_per_sample']:.0f} us/sample"
             f"; tx dropped: {kv(s['tx_dropped'])}; failsafe engaged {s['failsafe_engaged']}x; "
             f"fault onsets {s['fault_onsets']}, clears {s['fault_clears']}")
    return line


def run_simulator(cfg, opts: SimOptions, *, install_signals: bool = False,
                  started=None, stopper=None) -> dict:
    """Run to completion on a fresh microsecond-resolution event loop; returns the summary.

    ``started(sim)`` is called once the link is open (tests use it to learn the port);
    ``stopper`` receives a thread-safe callable that stops the run.
    """
    sim = Simulator(cfg, opts)
    loop = new_event_loop()
    try:
        asyncio.set_event_loop(loop)
        if install_signals:
            import signal
            for sig in (signal.SIGINT, signal.SIGTERM):
                try:
                    loop.add_signal_handler(sig, sim.request_stop)
                except (NotImplementedError, RuntimeError, ValueError):
                    pass
        if stopper is not None:
            stopper(lambda: loop.call_soon_threadsafe(sim.request_stop))

        async def main():
            task = asyncio.ensure_future(sim.run())
            if started is not None:
                while sim.link is None or sim.link.transport is None:
                    if task.done():
                        break
                    await asyncio.sleep(0.001)
                if not task.done():
                    started(sim)
            return await task

        return loop.run_until_complete(main())
    finally:
        try:
            loop.run_until_complete(loop.shutdown_asyncgens())
        finally:
            asyncio.set_event_loop(None)
            loop.close()
