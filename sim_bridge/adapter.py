"""The simulator's MAVLink adapter, sans-IO: datagrams in -> vehicle calls, vehicle records ->
MAVLink messages out (INTERFACES.md "MAVLink").

No socket and no clock: the driver (``sim_bridge.sim``) hands each received datagram in with the
sim time it arrived, and gives the adapter a :class:`Port` to send datagrams, record packets
(tlog) and learn the peer. Every message of every datagram is handled or counted once, by reason
(``Stats.dropped`` / ``Stats.ignored`` / the command and heartbeat counters).

Each telemetry sample is one datagram of SERVO_OUTPUT_RAW, ATTITUDE, AOA_SSA (in that order; each
frame is its own tlog record); a JSBSim aircraft adds VFR_HUD and GLOBAL_POSITION_INT at
``NAV_HZ`` in a datagram of their own, for ground stations.
"""
from __future__ import annotations

import collections
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from aerosonde.plant import wrap_pi_scalar
from ftc_mavlink import addressed_to, servo_us, stamp32

from .mav import Codec, mavlink
from .vehicle import Notice, TelemetrySample, Vehicle

__all__ = [
    "BUNDLE_SAMPLE",
    "LATENCY_WINDOW",
    "MAV_CMD_INJECT_FAILURE",
    "NAV_HZ",
    "OWN_SYSTEM_ONLY",
    "MavlinkAdapter",
    "Port",
    "Stats",
]

clog = logging.getLogger("sim_bridge.commands")
flog = logging.getLogger("sim_bridge.faults")
log = logging.getLogger("sim_bridge.sim")

MAV_CMD_INJECT_FAILURE = 420
LATENCY_WINDOW = 200_000
# untargeted commands taken only from our own system id (see MavlinkAdapter.on_datagram)
OWN_SYSTEM_ONLY = frozenset({"HIL_ACTUATOR_CONTROLS"})
# the frames of one sample travel in one UDP datagram: fewer syscalls and wake-ups on both
# sides; pymavlink, MAVProxy and ftc_service parse every frame of a datagram
BUNDLE_SAMPLE = True
NAV_HZ = 10.0            # VFR_HUD and GLOBAL_POSITION_INT rate (JSBSim airframes), Hz
_SEVERITY = {"warning": mavlink.MAV_SEVERITY_WARNING, "notice": mavlink.MAV_SEVERITY_NOTICE}
_RESULT = {"ACCEPTED": mavlink.MAV_RESULT_ACCEPTED, "DENIED": mavlink.MAV_RESULT_DENIED,
           "UNSUPPORTED": mavlink.MAV_RESULT_UNSUPPORTED}


@dataclass
class Stats:
    samples_sent: int = 0
    commands: dict = field(default_factory=lambda: {"hil": 0, "sact": 0, "rc": 0})
    dropped: dict = field(default_factory=dict)
    ignored: dict = field(default_factory=dict)   # valid messages not used, by type
    heartbeats: int = 0
    overruns: int = 0
    slips: int = 0
    injections: dict = field(default_factory=dict)
    lateness: collections.deque = field(
        default_factory=lambda: collections.deque(maxlen=LATENCY_WINDOW))
    cmd_latency: collections.deque = field(
        default_factory=lambda: collections.deque(maxlen=LATENCY_WINDOW))

    def drop(self, why: str, n: int = 1) -> None:
        self.dropped[why] = self.dropped.get(why, 0) + n


class Port(Protocol):
    """Where the adapter's bytes go: ``send`` one datagram, ``record`` one packet (in or out;
    the tlog), ``set_peer`` (udpin: reply to this address; True when it changed)."""

    def send(self, datagram: bytes) -> None: ...

    def record(self, packet: bytes) -> None: ...

    def set_peer(self, addr) -> bool: ...


class MavlinkAdapter:
    """MAVLink for one :class:`~sim_bridge.vehicle.Vehicle`: ``codec`` (signing per config),
    our ``sysid`` / ``compid``, ``port``. ``on_answer`` is called when a command answers the
    pending sample (lockstep)."""

    def __init__(self, vehicle: Vehicle, codec: Codec, sysid: int, compid: int, port: Port,
                 lockstep: bool, nav: bool = False,
                 on_answer: Callable[[], None] | None = None) -> None:
        self.v = vehicle
        self.codec = codec
        self.sysid = sysid
        self.compid = compid
        self.port = port
        self.lockstep = lockstep
        self.nav = nav
        self.nav_every = max(1, int(round(vehicle.rate / NAV_HZ)))
        self.on_answer = on_answer
        self.stats = Stats()
        self.peers_seen: set = set()
        self._flag_warned = False
        self._last_sample_msgs: tuple = ()

    # ================================================================== sending
    def _send(self, *msgs) -> None:
        """Encode ``msgs`` and send them in one datagram (each is a separate tlog record)."""
        bufs = [self.codec.encode(m) for m in msgs]
        self.port.send(bufs[0] if len(bufs) == 1 else b"".join(bufs))
        for buf in bufs:
            self.port.record(buf)

    def send_pending_sample(self) -> None:
        if self._last_sample_msgs:
            self._send_sample_msgs(self._last_sample_msgs)

    def _send_sample_msgs(self, msgs) -> None:
        if BUNDLE_SAMPLE:
            self._send(*msgs)
        else:
            for m in msgs:
                self._send(m)

    def send_heartbeat(self) -> None:
        status = mavlink.MAV_STATE_CRITICAL if self.v.failsafe else mavlink.MAV_STATE_ACTIVE
        self._send(mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_GENERIC,
            mavlink.MAV_MODE_FLAG_HIL_ENABLED, 0, status, 3))

    def send_notices(self) -> None:
        for n in self.v.notices():
            self.statustext(n)

    def statustext(self, n: Notice) -> None:
        self._send(mavlink.MAVLink_statustext_message(_SEVERITY[n.severity],
                                                      n.text.encode()[:50]))

    def sample_messages(self, s: TelemetrySample) -> tuple:
        """SERVO_OUTPUT_RAW (the command applied over the period just flown, 1500 +/- 500 us
        over +/-limit), ATTITUDE, AOA_SSA (degrees) of sample ``s``."""
        m = s.meas
        lim = self.v.limits
        ua, ur = s.applied_rad
        servo = mavlink.MAVLink_servo_output_raw_message(
            stamp32(s.time_usec), 0, servo_us(ua / lim[0]), 0, 0, servo_us(ur / lim[1]),
            0, 0, 0, 0)
        att = mavlink.MAVLink_attitude_message(
            int(round(s.t_s * 1e3)) & 0xFFFFFFFF, m.phi_rad, m.theta_rad,
            wrap_pi_scalar(m.psi_rad), m.p_rad_s, m.q_rad_s, m.r_rad_s)
        ssa = mavlink.MAVLink_aoa_ssa_message(s.time_usec, math.degrees(m.alpha_rad),
                                              math.degrees(m.beta_rad))
        return servo, att, ssa

    def nav_messages(self, s: TelemetrySample) -> tuple:
        """VFR_HUD and GLOBAL_POSITION_INT of sample ``s`` (none without navigation data)."""
        n = s.meas.nav
        if n is None:
            return ()
        hud = mavlink.MAVLink_vfr_hud_message(
            n.airspeed_m_s, n.groundspeed_m_s, int(round(n.heading_deg)) % 360,
            int(round(100.0 * n.throttle)), n.alt_msl_m, n.climb_m_s)
        pos = mavlink.MAVLink_global_position_int_message(
            int(round(s.t_s * 1e3)) & 0xFFFFFFFF, int(round(n.lat_deg * 1e7)),
            int(round(n.lon_deg * 1e7)), int(round(n.alt_msl_m * 1e3)),
            int(round(n.alt_rel_m * 1e3)), _cm(n.vn_m_s), _cm(n.ve_m_s), _cm(n.vd_m_s),
            int(round(100.0 * n.heading_deg)) % 36000)
        return hud, pos

    def send_sample(self, s: TelemetrySample) -> None:
        self._last_sample_msgs = self.sample_messages(s)
        self._send_sample_msgs(self._last_sample_msgs)
        self.stats.samples_sent += 1
        if self.nav and s.k % self.nav_every == 0:
            msgs = self.nav_messages(s)
            if msgs:
                self._send(*msgs)

    def _ack(self, m, result: int) -> None:
        self._send(mavlink.MAVLink_command_ack_message(
            m.command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()))

    # ================================================================== receiving
    def on_datagram(self, data: bytes, addr, t: float) -> None:
        """Decode one datagram that arrived at sim time ``t``; every message is handled or
        counted once by reason.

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
            self.port.record(m.get_msgbuf())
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
            if self.codec.trusted(m) and self.port.set_peer(addr) and self.lockstep:
                self.send_pending_sample()  # a new peer: give it the pending sample
            self._handle(m, t)

    def _handle(self, m, t: float) -> None:
        typ = m.get_type()
        if typ == "HIL_ACTUATOR_CONTROLS":
            c = m.controls
            if bool(m.flags & 1) != self.lockstep and not self._flag_warned:
                self._flag_warned = True
                clog.warning("HIL_ACTUATOR_CONTROLS flags bit 0 (lockstep) is %s but the "
                             "simulator runs in %s", "set" if m.flags & 1 else "clear",
                             "lockstep" if self.lockstep else "real time")
            self.command("hil", (c[0], c[2]), m.time_usec, t)
        elif typ == "SET_ACTUATOR_CONTROL_TARGET":
            if m.group_mlx != 0:
                self.stats.drop("unsupported_group")
                return
            c = m.controls
            self.command("sact", (c[0], c[2]), m.time_usec, t)
        elif typ == "RC_CHANNELS_OVERRIDE":
            vals = []
            for pwm in (m.chan1_raw, m.chan4_raw):
                vals.append(None if pwm in (0, 65535) else (pwm - 1500) / 500.0)
            if vals[0] is None and vals[1] is None:
                self.stats.drop("rc_no_channels")
                return
            self.command("rc", tuple(vals), None, t)
        elif typ == "COMMAND_LONG":
            self._command_long(m, t)
        elif typ == "HEARTBEAT":
            self.stats.heartbeats += 1
            key = (m.get_srcSystem(), m.get_srcComponent())
            if key not in self.peers_seen:
                self.peers_seen.add(key)
                log.info("heartbeat from %d/%d (type %d)", key[0], key[1], m.type)
        else:
            self.stats.ignored[typ] = self.stats.ignored.get(typ, 0) + 1

    def command(self, source: str, norm, stamp, t: float) -> None:
        """A surface command (``norm`` normalised, None = keep that surface) at sim time t."""
        r = self.v.apply_command(norm, stamp, t, source)
        if not r.accepted:
            self.stats.drop(r.reason)
            return
        if stamp is not None and not self.lockstep:
            self.stats.cmd_latency.append(t - stamp * 1e-6)
        self.stats.commands[source] += 1
        if r.answers and self.on_answer is not None:
            self.on_answer()

    def _command_long(self, m, t: float) -> None:
        if m.command != MAV_CMD_INJECT_FAILURE:
            clog.info("COMMAND_LONG %d from %d/%d unsupported", m.command, m.get_srcSystem(),
                      m.get_srcComponent())
            self.stats.ignored["COMMAND_LONG"] = self.stats.ignored.get("COMMAND_LONG", 0) + 1
            self._ack(m, mavlink.MAV_RESULT_UNSUPPORTED)
            return
        r = self.v.inject(m.param1, m.param2, m.param3, (m.param5, m.param6, m.param7), t)
        st = self.stats.injections
        st[r.result] = st.get(r.result, 0) + 1
        flog.info("MAV_CMD_INJECT_FAILURE unit=%g type=%g instance=%g -> %s%s",
                  m.param1, m.param2, m.param3, r.result, f" ({r.why})" if r.why else "")
        self._ack(m, _RESULT[r.result])


def _cm(v_m_s: float) -> int:
    """m/s -> cm/s as int16 (saturated)."""
    return max(-32768, min(32767, int(round(100.0 * v_m_s))))
