"""MAVLink endpoint of the service: an asyncio ``DatagramProtocol`` over UDP.

The MAVLink conventions shared with the simulator -- dialect, sans-IO codec with robust
per-datagram decoding and drop reasons, URL forms, MAVLink 2 signing -- are in
:mod:`ftc_mavlink`. Bytes are decoded one datagram at a time in ``datagram_received`` by one
:class:`ftc_mavlink.Codec` for every peer (one parser state and one signing state: a replay from
another address is still a replay), and packed messages are handed to the transport. There is
no blocking ``recv_match``.

Telemetry arrives as two messages per sample (INTERFACES.md): ATTITUDE (``time_boot_ms``; roll,
rollspeed, yaw, yawspeed) and AOA_SSA (``time_usec``; SSA in degrees). :class:`Pairer` joins them
by timestamp into one :class:`Sample` ``y = [beta, p, r, phi, psi_unwrapped]``. When one half is
missing or late the sample is still emitted (the other half's entries are NaN and flagged), so the
loop can fill them from the core's prediction instead of stalling. SERVO_OUTPUT_RAW of the same
stamp (the command the vehicle applied over the period just flown) is attached to the sample as
:attr:`Sample.applied` when it comes in time, never waited for (see :class:`Sample`).

Sources (INTERFACES.md, MAVLink). Telemetry and the vehicle's HEARTBEAT and STATUSTEXT are taken
only from the vehicle -- system ``system_id``, component ``vehicle_component`` -- from whatever
address they come (directly, or through a ground station routing for us, e.g. MAVProxy
``--out``); telemetry from another system is ``foreign_system``, from another component of ours
``foreign_component``. Another system's HEARTBEAT (a GCS: 255, MAV_TYPE_GCS) is never taken for
the vehicle's (``heartbeat_other``, unused reason ``other_heartbeat``). A message with target
fields must be addressed to us (:func:`ftc_mavlink.addressed_to`: 0 = broadcast), from any
system, else ``not_for_us`` (e.g. the vehicle's COMMAND_ACK to a GCS, routed to us too). The
peer we send to is the address of the vehicle's telemetry (with signing on: signed telemetry).

Every rejected part of a datagram is counted by reason (``drop_<reason>`` in
:attr:`MavlinkLink.counters`; a datagram from which nothing decodes counts once, see
:class:`ftc_mavlink.Codec`) and logged through a rate-limited logger, so a hostile or broken
stream cannot flood the log. Every datagram is also accounted once: ``datagrams_in`` =
``datagrams_used`` (something in it was used) + the sum of ``unused_<reason>`` (nothing was; the
reason of its first rejected part, else ``ignored`` / ``own_heartbeat`` / ``other_heartbeat``
for valid messages we have no use for). With signing
on (``[mavlink] signing_key_file``) the reasons include ``unsigned``, ``bad_signature``,
``replayed`` and ``stale_timestamp``, and only a signed message may choose our peer.
"""
from __future__ import annotations

import asyncio
import logging
import math
import socket
import struct
import time
from collections import Counter, deque
from collections.abc import Callable
from typing import Any

import numpy as np

from ftc_mavlink import (
    Codec,
    Endpoint,
    SigningSettings,
    addressed_to,
    servo_norm,
    servo_us,
    stamp32,
    wrap_diff32,
)
from ftc_mavlink import mavlink as mavlink2
from ftc_mavlink import parse_url as _parse_url
from ftc_mavlink.fast import TICK_TELEMETRY, FastEncoder
from ftc_mavlink.rxtime import rx_age_ns

from .telemetry import Y_NAMES, RateLimitedLog, Sample

__all__ = ["LinkURL", "parse_url", "Sample", "Pairer", "MavlinkLink", "RateLimitedLog",
           "open_link", "Y_NAMES", "mavlink2"]

log = logging.getLogger("ftc_service.link")

I_BETA, I_P, I_R, I_PHI, I_PSI = range(5)
ATT_IDX = (I_P, I_R, I_PHI, I_PSI)          # entries carried by ATTITUDE
AOA_IDX = (I_BETA,)                          # entries carried by AOA_SSA

# Plausibility bounds on telemetry (beyond them the value is physically meaningless).
MAX_RATE_RAD_S = 100.0
MAX_SSA_DEG = 180.0
ANGLE_SLACK = 1e-3                           # float32 rounding of +/-pi
# A vehicle's clock cannot run ahead of ours by more than this plus twice the wall time since
# its last sample (real time: 1x; lockstep advances one period per answer): a half stamped
# further ahead is dropped as ``time_jump`` (it would make every genuine sample after it stale).
MAX_TIME_JUMP_S = 1.0
_MAX_TIME_JUMP_US = MAX_TIME_JUMP_S * 1e6
# messages taken only from the vehicle (system_id, vehicle_component), whatever address they
# come from (directly, or through a ground station routing for us)
TELEMETRY = frozenset(TICK_TELEMETRY)   # the messages the fast path decodes (ftc_mavlink.fast)
# messages handed to on_command (the service: setpoints), with their traffic counter
COMMANDS = {"COMMAND_LONG": "command_long", "SET_ATTITUDE_TARGET": "set_attitude_target"}
# applied commands kept for samples not begun yet; commands we sent kept for matching them
APPLIED_AHEAD = 4
SENT_HISTORY = 64
SERVO_MIN_US, SERVO_MAX_US = 1000, 2000
_ANGLE_MAX = math.pi + ANGLE_SLACK
isfinite = math.isfinite
# the telemetry has no target fields: addressed to nobody in particular (addressed_to: None)
assert not any("target_system" in getattr(mavlink2, f"MAVLink_{t.lower()}_message").fieldnames
               for t in TELEMETRY)
_HIL_CONTROLS = FastEncoder(mavlink2.MAVLink_hil_actuator_controls_message)
# codec reasons -> the service's counter names (framing errors are all "bad_data")
_CODEC_REASONS = {"truncated": "truncated", "malformed": "bad_frame",
                  "unknown_msgid": "unknown_msgid", "unsigned": "unsigned",
                  "bad_signature": "bad_signature", "replayed": "replayed",
                  "stale_timestamp": "stale_timestamp"}


_F32 = struct.Struct("<f")


def _float32(x: float) -> float:
    """``float(np.float32(x))``: x rounded to float32 as the wire carries it (a struct round
    trip, a third of the numpy scalar's cost; beyond float32's range numpy's +/-inf)."""
    try:
        return _F32.unpack(_F32.pack(x))[0]
    except OverflowError:
        return math.copysign(math.inf, x)


def _not_servo(typed: tuple[str, Any]) -> bool:
    """Sort key of a (type, message) pair: SERVO_OUTPUT_RAW first."""
    return typed[0] != "SERVO_OUTPUT_RAW"


# ------------------------------------------------------------------------------------- URLs
LinkURL = Endpoint     # mode "udpin" (bind, reply to the sender) or "udpout"; host; port


def parse_url(url: str) -> LinkURL:
    """Parse ``udpin:HOST:PORT`` / ``udpout:HOST:PORT`` (pymavlink URL forms); ValueError if bad."""
    return _parse_url(url)


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


_NAN5 = np.full(5, np.nan)
# the halves a sample was emitted with, by (have_att, have_aoa)
_HALVES = {(False, False): (), (True, False): ("att",), (False, True): ("aoa",),
           (True, True): ("att", "aoa")}


class _Pending:
    """A sample being paired: its stamp, y so far (NaN: not yet), which halves it has."""

    __slots__ = ("time_usec", "y", "have_att", "have_aoa", "arrived", "timer", "applied",
                 "theta_rad", "q_rad_s", "arrived_kernel")

    def __init__(self, time_usec: int, arrived: float = 0.0) -> None:
        self.time_usec = time_usec
        self.y: np.ndarray = _NAN5.copy()
        self.have_att = False
        self.have_aoa = False
        self.arrived = arrived
        self.arrived_kernel = False     # arrived: the kernel's receive time (link._arrival)
        self.timer: asyncio.TimerHandle | None = None
        self.applied: tuple[np.ndarray, bool] | None = None
        self.theta_rad = math.nan       # ATTITUDE pitch, pitchspeed (ftc_service.core.heading)
        self.q_rad_s = math.nan


class Pairer:
    """Join ATTITUDE and AOA_SSA halves into samples by timestamp.

    Two halves belong together when their timestamps differ by at most half a telemetry period
    (``set_period``; before that 500 us, the resolution of ``time_boot_ms``). A pending half is
    emitted alone when a newer half arrives or when its partner has not come within
    ``timeout_s`` of wall time. Halves at or before the last emitted sample (stale or duplicate)
    are dropped and counted, except a re-sent copy of the last sample that :attr:`on_repeat`
    takes (a lockstep vehicle waiting on our answer re-sends it each heartbeat period): its
    parts are used, counted in :attr:`repeated` (``repeated_<part>``). ``psi`` is unwrapped
    across samples.

    A half stamped further ahead of the last sample than the vehicle could have advanced
    (:data:`MAX_TIME_JUMP_S` plus twice the wall time since) is dropped as ``time_jump``; after
    :meth:`reset` the last timeline still bounds the next one from above (a restarted vehicle
    goes back, which is accepted), so one broken stamp cannot capture a link that was lost.

    The applied command (:meth:`add_applied`, from SERVO_OUTPUT_RAW, uint32 stamp) is attached
    to the sample of the same stamp when it arrives before that sample is emitted: a sample
    still completes with ATTITUDE + AOA_SSA alone and never waits for it. One that comes for a
    sample already emitted is dropped (``late_applied``; ``duplicate`` if it had one; ``stale``
    if older); one stamped ahead of every half is kept (at most :data:`APPLIED_AHEAD` of them)
    for its sample; kept ones whose sample never came are counted in ``applied_unmatched``.
    """

    def __init__(self, emit: Callable[[Sample], None], drop: Callable[..., None],
                 loop: asyncio.AbstractEventLoop | None = None, timeout_s: float = 0.005):
        self.emit = emit
        self.drop = drop
        self.loop = loop
        self.tolerance_us = 500.0
        self.period_us: float | None = None
        self.timeout_s = timeout_s
        self.pending: _Pending | None = None
        self.last_emitted_us: int | None = None
        self._last_emit_wall: float = 0.0         # loop clock of the last emission
        self._ref: tuple[int, float] | None = None  # (last sample, its loop time) before reset
        self._last_halves: tuple[str, ...] = ()
        self._psi_prev: float | None = None       # last wrapped psi
        self._psi_unwrapped: float = 0.0
        self._pitch: tuple[float, float] = (0.0, 0.0)   # ATTITUDE theta, q being added
        self.partial: Counter[str] = Counter()    # emitted without "att" / "aoa" / "applied"
        self._ahead: deque = deque(maxlen=APPLIED_AHEAD)   # (time_us, applied, exact)
        self._last_had_applied = False
        self._applied_seen = False
        self.applied_unmatched = 0
        # called with the sample's time when the last emitted sample comes again (a lockstep
        # vehicle re-sends the sample it waits on, e.g. when our answer was lost), once per
        # re-sent copy; True if the repeat was taken (answered again), else it is a duplicate
        self.on_repeat: Callable[[int], bool] | None = None
        self.repeated: Counter[str] = Counter()   # parts of re-sent samples taken (not drops)
        self._repeat_parts: set[str] = set()      # parts of the last sample seen again so far
        self._repeat_taken = False
        # inside one datagram (the link's begin_datagram / end_datagram) the partner-timeout
        # timer of a new pending sample is armed only at the datagram's end, if the sample is
        # still pending then: its two halves usually come in the same datagram, and a timer
        # armed and cancelled every tick costs the loop (issue 13, service CPU per tick)
        self._in_datagram = False
        self._rx_at: float | None = None          # the datagram's arrival (begin_datagram)

    def set_period(self, period_s: float) -> None:
        self.period_us = period_s * 1e6
        self.tolerance_us = 0.5 * self.period_us
        self.timeout_s = min(0.5 * period_s, 0.02)

    def reset(self) -> None:
        """Forget the timeline (after a link loss the vehicle's clock may have restarted)."""
        self._cancel_timer()
        self.pending = None
        if self.last_emitted_us is not None:
            self._ref = (self.last_emitted_us, self._last_emit_wall)
        self.last_emitted_us = None
        self._psi_prev = None
        self._last_emit_wall = 0.0
        self.applied_unmatched += len(self._ahead)
        self._ahead.clear()

    def _repeat(self, part: str) -> bool:
        """A part (``att`` / ``aoa`` / ``applied``) of the last emitted sample came again: True
        if it is taken as part of a re-sent copy (counted in :attr:`repeated`), else the
        caller drops it as ``duplicate``. :attr:`on_repeat` is asked once per copy: a part
        already seen again starts the next copy."""
        if self.on_repeat is None or self.last_emitted_us is None:
            return False
        if not self._repeat_parts or part in self._repeat_parts:
            self._repeat_parts.clear()
            self._repeat_taken = bool(self.on_repeat(self.last_emitted_us))
        self._repeat_parts.add(part)
        if self._repeat_taken:
            self.repeated[part] += 1
        return self._repeat_taken

    def _cancel_timer(self) -> None:
        if self.pending is not None and self.pending.timer is not None:
            self.pending.timer.cancel()
            self.pending.timer = None

    def _now(self) -> float:
        return self.loop.time() if self.loop is not None else time.monotonic()

    def _unwrap(self, psi: float) -> float:
        if self._psi_prev is None:
            self._psi_unwrapped = psi
        else:
            self._psi_unwrapped += wrap_pi(psi - self._psi_prev)
        self._psi_prev = psi
        return self._psi_unwrapped

    def _reference(self) -> tuple[int, float] | None:
        """(last sample's time_us, its loop time), or the timeline before the last reset."""
        if self.last_emitted_us is not None:
            return (self.last_emitted_us, self._last_emit_wall)
        return self._ref

    def _time_jump(self, what: str, time_us: int) -> bool:
        """Drop (``time_jump``) and return True if ``time_us`` is further ahead of the last
        sample than the vehicle could have advanced."""
        ref = self._reference()
        if ref is None:
            return False
        ahead = (time_us - ref[0]) * 1e-6
        if ahead <= MAX_TIME_JUMP_S:        # within the bound whatever the wall time since
            return False
        if ahead > MAX_TIME_JUMP_S + 2.0 * max(0.0, self._now() - ref[1]):
            self.drop("time_jump", f"{what} t={time_us * 1e-6:.6f}s is {ahead:.3f} s after "
                                   f"the last sample t={ref[0] * 1e-6:.6f}s")
            return True
        return False

    # half: "att" or "aoa"; time_us the half's own timestamp (ATTITUDE ms converted to us);
    # values: the half's entries of y in the order of ATT_IDX / AOA_IDX
    def _add(self, half: str, time_us: int, values: tuple[float, ...]) -> None:
        if self.last_emitted_us is not None and time_us <= self.last_emitted_us + self.tolerance_us:
            if abs(time_us - self.last_emitted_us) > self.tolerance_us:
                reason = "stale"
            elif half in self._last_halves:
                if self._repeat(half):
                    return
                reason = "duplicate"
            else:
                reason = "late_half"        # its sample already went out without it
            self.drop(reason, f"{half} t={time_us * 1e-6:.6f}s, last sample "
                              f"t={self.last_emitted_us * 1e-6:.6f}s")
            return
        last = self.last_emitted_us     # (the usual case, within the bound, without a call)
        if (last is None or time_us - last > _MAX_TIME_JUMP_US) and self._time_jump(half, time_us):
            return
        p = self.pending
        if p is not None:
            dt = time_us - p.time_usec
            if abs(dt) <= self.tolerance_us:
                if p.have_att if half == "att" else p.have_aoa:
                    self.drop("duplicate", f"{half} t={time_us * 1e-6:.6f}s twice")
                    return
                self._fill(p, half, time_us, values)
                self._emit_pending()
                return
            if dt < 0:
                # older than the pending sample but newer than the last emitted: reordered and
                # already superseded.
                self.drop("late", f"{half} t={time_us * 1e-6:.6f}s after "
                                  f"t={p.time_usec * 1e-6:.6f}s")
                return
            self._emit_pending()        # partner never came: emit the half we have
        if self._rx_at is None:
            p = _Pending(time_usec=time_us, arrived=self._now())
        else:
            p = _Pending(time_usec=time_us, arrived=self._rx_at)
            p.arrived_kernel = True
        self._fill(p, half, time_us, values)
        self.pending = p
        if not self._in_datagram:
            self._arm(p)

    def _arm(self, p: _Pending) -> None:
        if self.loop is not None and p.timer is None:
            p.timer = self.loop.call_later(self.timeout_s, self._timeout, p)

    def begin_datagram(self, arrived: float | None = None) -> None:
        """The halves added until :meth:`end_datagram` came in one datagram, which reached
        this host at loop time ``arrived`` (the kernel's receive time; None: not known, the
        samples begun in it arrived when they are read)."""
        self._in_datagram = True
        self._rx_at = arrived

    def end_datagram(self) -> None:
        """Arm the partner timeout of the sample left pending by this datagram, if any."""
        self._in_datagram = False
        self._rx_at = None
        if self.pending is not None:
            self._arm(self.pending)

    def _fill(self, p: _Pending, half: str, time_us: int, values: tuple[float, ...]) -> None:
        y = p.y
        if half == "att":
            y[I_P], y[I_R], y[I_PHI], psi = values
            y[I_PSI] = self._unwrap(psi)
            p.have_att = True
            p.theta_rad, p.q_rad_s = self._pitch
        else:
            y[I_BETA] = values[0]
            p.have_aoa = True
            p.time_usec = time_us           # AOA_SSA carries the finer (us) timestamp

    def _timeout(self, p: _Pending) -> None:
        if self.pending is p:
            p.timer = None
            self._emit_pending()

    def _emit_pending(self) -> None:
        p = self.pending
        if p is None:
            return
        self._cancel_timer()
        self.pending = None
        t = p.time_usec
        if not p.have_aoa and self.period_us:
            # ATTITUDE alone has ms resolution: snap onto the telemetry grid t_k = k / rate
            # (DESIGN.md) so the command answering it carries the vehicle's exact time_usec.
            grid = round(round(t / self.period_us) * self.period_us)
            if abs(grid - t) <= 500:
                t = int(grid)
        if not p.have_att:
            self.partial["att"] += 1
        if not p.have_aoa:
            self.partial["aoa"] += 1
        applied = p.applied
        if self._ahead:
            keep: deque = deque(maxlen=APPLIED_AHEAD)
            for entry in self._ahead:
                if applied is None and abs(entry[0] - t) <= self.tolerance_us:
                    applied = (entry[1], entry[2])
                elif entry[0] > t + self.tolerance_us:
                    keep.append(entry)
                else:
                    self.applied_unmatched += 1     # its sample never came
            self._ahead = keep
        if applied is None and self._applied_seen:
            self.partial["applied"] += 1
        self.last_emitted_us = t
        self._last_emit_wall = self._now()
        self._ref = None
        self._last_halves = _HALVES[(p.have_att, p.have_aoa)]
        self._last_had_applied = applied is not None
        self._repeat_parts.clear()
        self.emit(Sample(t, p.y, p.have_att, p.have_aoa, p.arrived,
                         None if applied is None else applied[0],
                         False if applied is None else applied[1], p.theta_rad, p.q_rad_s,
                         p.arrived_kernel))

    def add_applied(self, time_usec32: int, applied: np.ndarray, exact: bool) -> None:
        """The applied command (rad, shape (2,)) reported for the sample stamped
        ``time_usec32`` (mod 2^32; unwrapped against the pending or last sample)."""
        self._applied_seen = True
        p = self.pending
        ref = (p.time_usec if p is not None else
               self.last_emitted_us if self.last_emitted_us is not None else
               self._ref[0] if self._ref is not None else None)
        time_us = int(time_usec32) if ref is None else ref + wrap_diff32(time_usec32, ref)
        last = self.last_emitted_us
        tol = self.tolerance_us
        if last is not None and time_us <= last + tol:
            if abs(time_us - last) > tol:
                reason = "stale"
            elif self._last_had_applied:
                if self._repeat("applied"):
                    return
                reason = "duplicate"
            else:
                reason = "late_applied"     # its sample already went out without it
            self.drop(reason, f"applied t={time_us * 1e-6:.6f}s, last sample "
                              f"t={last * 1e-6:.6f}s")
            return
        if (last is None or time_us - last > _MAX_TIME_JUMP_US) \
                and self._time_jump("applied", time_us):
            return
        if p is not None:
            dt = time_us - p.time_usec
            if abs(dt) <= tol:
                if p.applied is not None:
                    self.drop("duplicate", f"applied t={time_us * 1e-6:.6f}s twice")
                    return
                p.applied = (applied, exact)
                return
            if dt < 0:
                self.drop("late", f"applied t={time_us * 1e-6:.6f}s after "
                                  f"t={p.time_usec * 1e-6:.6f}s")
                return
        if len(self._ahead) == self._ahead.maxlen:
            self.applied_unmatched += 1             # the oldest kept one goes
        self._ahead.append((time_us, applied, exact))

    def add_attitude(self, time_boot_ms: int, phi: float, p: float, r: float, psi: float,
                     theta: float = 0.0, q: float = 0.0) -> None:
        """ATTITUDE's roll ``phi``, roll rate ``p``, yaw rate ``r``, yaw ``psi`` (rad, rad/s)
        and pitch ``theta``, pitch rate ``q`` (for the heading kinematics; a non-finite one
        only turns that correction off for the sample, ``ftc_service.core.heading``)."""
        self._pitch = (float(theta), float(q))
        self._add("att", int(time_boot_ms) * 1000, (p, r, phi, psi))     # order of ATT_IDX

    def add_aoa(self, time_usec: int, beta_rad: float) -> None:
        self._add("aoa", int(time_usec), (beta_rad,))


# ------------------------------------------------------------------------------------ the link
class MavlinkLink(asyncio.DatagramProtocol):
    """The service's MAVLink/UDP endpoint.

    ``on_sample(Sample)`` is called (synchronously, from the event loop) for every accepted
    telemetry sample. ``counters`` counts every drop by reason and the traffic in and out.
    Signing: ``signing`` (an :class:`ftc_mavlink.SigningSettings`) or, if not given,
    ``mavlink_cfg`` (an ``config.MavlinkConfig``, whose signing keys decide); neither = off.

    ``limits_rad`` (``config.actuators.limit_rad``: [aileron, rudder] deflection limits, rad)
    turns on the applied command: SERVO_OUTPUT_RAW from the vehicle is decoded into
    :attr:`Sample.applied` and reconciled with the commands sent by :meth:`send_command` (see
    :class:`Sample` for the exact semantics). Without it SERVO_OUTPUT_RAW is ``ignored``.
    Counters: ``applied_exact`` / ``applied_decoded`` (SERVO_OUTPUT_RAW from the vehicle that
    matched a sent command / was decoded from µs, before pairing), ``applied_unmatched`` (kept
    for a sample that never came), ``partial_no_applied`` (samples emitted without one, once the
    vehicle has sent any).
    """

    def __init__(self, url: LinkURL, system_id: int, on_sample: Callable[[Sample], None],
                 component_id: int = 191, vehicle_component: int = 1,
                 heartbeat_hz: float = 1.0, log_interval_s: float = 5.0,
                 on_statustext: Callable[[int, str], None] | None = None,
                 on_command: Callable[[Any, tuple], None] | None = None,
                 signing: SigningSettings | None = None, mavlink_cfg=None,
                 limits_rad: tuple[float, float] | None = None):
        self.url = url
        if limits_rad is not None:
            limits_rad = (float(limits_rad[0]), float(limits_rad[1]))
            if not all(math.isfinite(v) and v > 0 for v in limits_rad):
                raise ValueError(f"limits_rad must be two positive numbers, got {limits_rad}")
        self.limits_rad = limits_rad
        # commands sent: (time_usec mod 2^32, us aileron, us rudder, rad aileron, rad rudder)
        self._sent: deque = deque(maxlen=SENT_HISTORY)
        self._sent_us: Counter[tuple[int, int]] = Counter()   # (us aileron, us rudder) in _sent
        self.system_id = system_id
        self.component_id = component_id
        self.vehicle_component = vehicle_component
        self.heartbeat_hz = heartbeat_hz
        self.on_sample = on_sample
        self.on_statustext = on_statustext
        # COMMAND_LONG or SET_ATTITUDE_TARGET addressed to us: (message, address)
        self.on_command = on_command
        if signing is None and mavlink_cfg is not None:
            signing = SigningSettings.from_config(mavlink_cfg)
        # the telemetry of a sample skips pymavlink's parser (ftc_mavlink.fast; same verdicts)
        self.codec = Codec(system_id, component_id, signing, fast=TICK_TELEMETRY)
        self.transport: asyncio.DatagramTransport | None = None
        self.peer: tuple | None = (url.host, url.port) if url.mode == "udpout" else None
        self.dropped = RateLimitedLog(log, log_interval_s, clock=time.monotonic)
        self.traffic: Counter[str] = Counter()
        self.unused: Counter[str] = Counter()        # datagrams of which nothing was used
        self.loop: asyncio.AbstractEventLoop | None = None
        self.pairer = Pairer(self._emit, self.dropped)
        self.last_heartbeat: float | None = None     # loop time of the vehicle's last HEARTBEAT
        self._rx_fd = -1                             # the socket (kernel receive timestamps)
        # called with that loop time on each of the vehicle's HEARTBEATs (the service's
        # lockstep link watchdog: Supervisor.on_heartbeat)
        self.on_heartbeat: Callable[[float], None] | None = None
        self._hb_task: asyncio.Task | None = None
        if signing is not None:
            log.info("MAVLink signing on (key %s, link id %d, unsigned HEARTBEAT %s, "
                     "timestamps %s)", signing.key_id, signing.link_id,
                     "accepted" if signing.accept_unsigned_heartbeat else "refused",
                     signing.timestamp_file or "not kept across restarts")

    # -------------------------------------------------------------- counters
    @property
    def counters(self) -> dict[str, int]:
        out = {f"drop_{k}": v for k, v in self.dropped.counts.items()}
        out.update(self.traffic)
        out.update({f"unused_{k}": v for k, v in self.unused.items()})
        out.update({f"partial_no_{k}": v for k, v in self.pairer.partial.items()})
        out.update({f"repeated_{k}": v for k, v in self.pairer.repeated.items()})
        if self.pairer.applied_unmatched:
            out["applied_unmatched"] = self.pairer.applied_unmatched
        out.update({f"signing_{k}": v for k, v in self.codec.counters.items()})
        return out

    # -------------------------------------------------------------- protocol
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]
        self.loop = asyncio.get_running_loop()
        self.pairer.loop = self.loop
        self._hb_task = self.loop.create_task(self._heartbeat())
        sock = transport.get_extra_info("socket")
        self._rx_fd = sock.fileno() if sock is not None else -1
        self._arrival()                 # (turns the kernel's receive timestamps on)

    def connection_lost(self, exc: Exception | None) -> None:
        if self._hb_task is not None:
            self._hb_task.cancel()
        self.transport = None

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable etc. (the vehicle is gone); the watchdog handles link loss
        self.dropped("socket_error", repr(exc), logging.INFO)

    def close(self) -> None:
        self.pairer.reset()
        if self._hb_task is not None:
            self._hb_task.cancel()
        if self.transport is not None:
            self.transport.close()
        self.codec.close()

    def _arrival(self) -> float | None:
        """Loop time at which the datagram just read reached this host: the kernel's receive
        timestamp of the socket's last datagram (``SIOCGSTAMPNS``), moved onto the loop's
        clock by its age on the wall clock. None where the kernel gives none (not Linux, the
        first datagram, a clock step): the sample's arrival is then the time it is read. A
        loop that was blocked reads queued datagrams late; their arrival is still when they
        came, so the tick's latency (``Sample.arrived`` to the command) shows the block."""
        if self._rx_fd < 0 or self.loop is None:
            return None
        age_ns = rx_age_ns(self._rx_fd)
        return None if age_ns is None else self.loop.time() - age_ns * 1e-9

    def datagram_received(self, data: bytes, addr: tuple) -> None:
        self.traffic["datagrams_in"] += 1
        arrived = self._arrival()
        msgs, bad = self.codec.decode_datagram(data)
        first: str | None = None                    # the first drop reason
        soft: str | None = None                     # the first "ignored" / "other_heartbeat"
        for bad_why in bad:
            name = _CODEC_REASONS.get(bad_why, "bad_data")
            self.dropped(name, f"{bad_why}: {len(data)} bytes from {addr}")
            first = first or name
        used = False
        types = [m.get_type() for m in msgs]
        if "SERVO_OUTPUT_RAW" in types[1:]:
            # the applied command first: it is attached when its sample completes (a stable
            # sort; the vehicle's bundle has it first already, and is not sorted)
            ordered = sorted(zip(types, msgs, strict=True), key=_not_servo)
            types, msgs = [t for t, _ in ordered], [m for _, m in ordered]
        self.pairer.begin_datagram(arrived)
        try:
            for m, mtype in zip(msgs, types, strict=True):
                before = self.dropped.total
                why: str | None = None
                try:
                    why = self._handle(m, addr, mtype)
                except Exception as exc:  # a bad field must never kill the endpoint
                    self.dropped("bad_message", f"{m.get_type()} from {addr}: {exc!r}")
                    why = "bad_message"
                if self.dropped.total != before:   # rejected further down (e.g. the pairer)
                    why = self.dropped.last_reason or why or "dropped"
                    first = first or why
                elif why is None:
                    used = True
                else:                               # valid, of no use: named if nothing else
                    soft = soft or why
        finally:
            self.pairer.end_datagram()
        if used:
            self.traffic["datagrams_used"] += 1
        else:
            self.unused[first or soft or "empty"] += 1

    def _handle(self, m, addr: tuple, mtype: str) -> str | None:
        """Act on one decoded message (of type ``mtype``, its ``get_type()``); None if it was
        used, else why not (a drop reason, or "ignored" / "own_heartbeat" for valid messages
        we have no use for)."""
        self.traffic["msgs_in"] += 1
        src, comp = m.get_srcSystem(), m.get_srcComponent()
        if mtype in TELEMETRY:      # no target fields (_TELEMETRY_UNTARGETED): for nobody
            if src != self.system_id or comp != self.vehicle_component:
                why = "foreign_system" if src != self.system_id else "foreign_component"
                self.dropped(why, f"{mtype} from {src}/{comp} at {addr}")
                return why
            if mtype == "ATTITUDE":
                return self._attitude(m, addr)
            if mtype == "AOA_SSA":
                return self._aoa_ssa(m, addr)
            return self._servo_output_raw(m, addr)
        if addressed_to(m, self.system_id, self.component_id) is False:
            self.dropped("not_for_us", f"{mtype} from {src}/{comp} at {addr} for "
                         f"{m.target_system}/{getattr(m, 'target_component', 0)}", logging.INFO)
            return "not_for_us"
        from_vehicle = src == self.system_id and comp == self.vehicle_component
        if mtype == "HEARTBEAT":
            if src == self.system_id and comp == self.component_id:
                self.traffic["own_heartbeat"] += 1
                return "own_heartbeat"
            if not from_vehicle:            # a ground station's (255, MAV_TYPE_GCS), a camera's
                self.traffic["heartbeat_other"] += 1
                return "other_heartbeat"
            self.last_heartbeat = self.loop.time() if self.loop else time.monotonic()
            self.traffic["heartbeat_in"] += 1
            if self.on_heartbeat is not None:
                self.on_heartbeat(self.last_heartbeat)
            if self.peer is None:
                self._accept_peer(m, addr)
            return None
        if mtype == "STATUSTEXT" and from_vehicle:
            text = m.text if isinstance(m.text, str) else bytes(m.text).decode("ascii", "replace")
            text = text.rstrip("\x00")
            log.info("vehicle STATUSTEXT [%d] %s", m.severity, text)
            if self.on_statustext is not None:
                self.on_statustext(m.severity, text)
            return None
        if mtype in COMMANDS and self.on_command is not None:
            self.traffic[COMMANDS[mtype]] += 1
            self.on_command(m, addr)
            return None
        self.traffic[f"other_{mtype}"] += 1
        return "ignored"

    # the vehicle's telemetry (from the vehicle: checked by _handle)
    def _attitude(self, m, addr: tuple) -> str | None:
        roll, p, r, yaw = m.roll, m.rollspeed, m.yawspeed, m.yaw
        if not (isfinite(roll) and isfinite(p) and isfinite(r) and isfinite(yaw)):
            self.dropped("non_finite", f"ATTITUDE {(roll, p, r, yaw)}")
            return "non_finite"
        if (abs(roll) > _ANGLE_MAX or abs(yaw) > _ANGLE_MAX or abs(p) > MAX_RATE_RAD_S
                or abs(r) > MAX_RATE_RAD_S):
            self.dropped("out_of_range", f"ATTITUDE {(roll, p, r, yaw)}")
            return "out_of_range"
        if self.peer != addr:
            self._accept_peer(m, addr)
        self.pairer.add_attitude(m.time_boot_ms, roll, p, r, yaw, m.pitch, m.pitchspeed)
        return None

    def _aoa_ssa(self, m, addr: tuple) -> str | None:
        ssa = m.SSA
        if not isfinite(ssa):
            self.dropped("non_finite", f"AOA_SSA SSA={ssa}")
            return "non_finite"
        if abs(ssa) > MAX_SSA_DEG:
            self.dropped("out_of_range", f"AOA_SSA SSA={ssa}")
            return "out_of_range"
        if self.peer != addr:
            self._accept_peer(m, addr)
        self.pairer.add_aoa(m.time_usec, math.radians(ssa))
        return None

    def _servo_output_raw(self, m, addr: tuple) -> str | None:
        if self.limits_rad is None or m.port != 0:
            self.traffic["other_SERVO_OUTPUT_RAW"] += 1
            return "ignored"
        us = (m.servo1_raw, m.servo4_raw)
        if not (SERVO_MIN_US <= us[0] <= SERVO_MAX_US and SERVO_MIN_US <= us[1] <= SERVO_MAX_US):
            self.dropped("out_of_range", f"SERVO_OUTPUT_RAW servo1/4 {us} us")
            return "out_of_range"
        applied, exact = self._applied_of(m.time_usec, us)
        self.traffic["applied_exact" if exact else "applied_decoded"] += 1
        if self.peer != addr:
            self._accept_peer(m, addr)
        self.pairer.add_applied(m.time_usec, applied, exact)
        return None

    def _applied_of(self, time_usec32: int, us: tuple[int, int]) -> tuple[np.ndarray, bool]:
        """The applied command (rad) of a SERVO_OUTPUT_RAW µs pair: exactly the newest command
        we sent for an earlier sample whose µs pair it is, else decoded from the µs. (The µs
        pairs sent are counted, so a pair we never sent is decoded without a search.)"""
        if us in self._sent_us:
            for t32, ua, ur, a, r in reversed(self._sent):
                if ua == us[0] and ur == us[1] and wrap_diff32(t32, time_usec32) < 0:
                    return np.array([a, r]), True
        assert self.limits_rad is not None      # only called with the applied command on
        la, lr = self.limits_rad
        return np.array([servo_norm(us[0]) * la, servo_norm(us[1]) * lr]), False

    def _accept_peer(self, m, addr: tuple) -> None:
        if self.url.mode == "udpin" and self.codec.trusted(m):
            if self.peer != addr:
                if self.peer is not None:
                    log.info("MAVLink peer moved from %s to %s", self.peer, addr)
                else:
                    log.info("MAVLink peer %s", addr)
                self.peer = addr

    def _emit(self, sample: Sample) -> None:
        self.traffic["samples"] += 1
        self.on_sample(sample)

    # -------------------------------------------------------------- sending
    def send(self, msg) -> bool:
        if self.transport is None or self.peer is None:
            return False
        return self._sendto(self.codec.encode(msg))

    def _sendto(self, buf: bytes) -> bool:
        """Hand one encoded frame to the transport, to our peer."""
        try:
            if self.url.mode == "udpout":
                self.transport.sendto(buf)              # type: ignore[union-attr]
            else:
                self.transport.sendto(buf, self.peer)   # type: ignore[union-attr]
        except OSError as exc:
            self.dropped("send_error", repr(exc), logging.INFO)
            return False
        self.traffic["msgs_out"] += 1
        return True

    def send_ack(self, command: int, result: int, target_system: int, target_component: int,
                 addr: tuple | None = None) -> bool:
        """COMMAND_ACK of ``command`` to its sender, at ``addr`` (default: our peer)."""
        msg = mavlink2.MAVLink_command_ack_message(command, result, 0, 0, target_system,
                                                   target_component)
        if addr is None or self.transport is None or self.url.mode == "udpout":
            return self.send(msg)
        try:
            self.transport.sendto(self.codec.encode(msg), addr)
        except OSError as exc:
            self.dropped("send_error", repr(exc), logging.INFO)
            return False
        self.traffic["msgs_out"] += 1
        return True

    def send_command(self, time_usec: int, aileron_norm: float, rudder_norm: float,
                     lockstep: bool) -> bool:
        if self.limits_rad is not None:
            # what the vehicle makes of it (float32 on the wire, clipped, times the limit) and
            # the µs it will report if it applies it unchanged (ftc_mavlink.servo)
            la, lr = self.limits_rad
            a = min(max(_float32(aileron_norm), -1.0), 1.0) * la
            r = min(max(_float32(rudder_norm), -1.0), 1.0) * lr
            if math.isfinite(a) and math.isfinite(r):
                sent = self._sent
                if len(sent) == SENT_HISTORY:           # the oldest goes
                    old = sent[0]
                    pair = (old[1], old[2])
                    if self._sent_us[pair] <= 1:
                        del self._sent_us[pair]
                    else:
                        self._sent_us[pair] -= 1
                ua, ur = servo_us(a / la), servo_us(r / lr)
                sent.append((stamp32(time_usec), ua, ur, a, r))
                self._sent_us[(ua, ur)] += 1
        if self.transport is None or self.peer is None:
            return False
        # HIL_ACTUATOR_CONTROLS packed directly (ftc_mavlink.fast: the bytes pymavlink makes of
        # MAVLink_hil_actuator_controls_message(time_usec, controls, 0, flags)); wire order
        # time_usec, flags, controls[0..15], mode
        try:
            buf = self.codec.encode_fast(_HIL_CONTROLS, (
                int(time_usec), 1 if lockstep else 0, aileron_norm, 0.0, rudder_norm, 0.0, 0.0,
                0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0))
        except struct.error as exc:
            self.dropped("send_error", f"HIL_ACTUATOR_CONTROLS t={time_usec}: {exc}",
                         logging.INFO)
            return False
        return self._sendto(buf)

    def send_statustext(self, severity: int, text: str) -> bool:
        data = text.encode("ascii", "replace")[:50]
        return self.send(mavlink2.MAVLink_statustext_message(severity, data))

    def send_heartbeat(self) -> bool:
        return self.send(mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink2.MAV_STATE_ACTIVE, 3))

    async def _heartbeat(self) -> None:
        period = 1.0 / self.heartbeat_hz
        while True:
            self.send_heartbeat()
            await asyncio.sleep(period)


async def open_link(url: LinkURL, **kwargs) -> MavlinkLink:
    """Create the UDP endpoint for ``url`` and return its protocol (started)."""
    loop = asyncio.get_running_loop()
    proto = MavlinkLink(url, **kwargs)
    try:
        if url.mode == "udpin":
            transport, _ = await loop.create_datagram_endpoint(lambda: proto,
                                                               local_addr=(url.host, url.port))
        else:
            transport, _ = await loop.create_datagram_endpoint(lambda: proto,
                                                               remote_addr=(url.host, url.port))
    except BaseException:
        proto.codec.close()
        raise
    sock = transport.get_extra_info("socket")
    try:  # room for bursts (high telemetry rates, a busy moment of the loop)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    except OSError:
        pass
    return proto
