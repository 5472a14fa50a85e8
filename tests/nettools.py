"""Test tools for the service: a tiny MAVLink vehicle, tlog reading. Ports, processes, readiness
waits and the Zenoh observer (:class:`harness.observer.ZenohObserver`, re-exported here) are the
shared ``harness`` package. Loopback only; every wait is bounded in time."""
from __future__ import annotations

import os
import socket
import time

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from harness.observer import ZenohObserver  # noqa: E402, F401  (the tests import it from here)


# ------------------------------------------------------------------------------ MAVLink vehicle
class Vehicle:
    """A minimal MAVLink 'vehicle' on a UDP socket: sends telemetry, collects what comes back."""

    def __init__(self, target: tuple[str, int] | None = None,
                 bind: tuple[str, int] = ("127.0.0.1", 0), system_id: int = 1,
                 component_id: int = 1):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(bind)
        self.sock.settimeout(0.05)
        self.target = target
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.rx = mavlink2.MAVLink(None, srcSystem=255, srcComponent=0)
        self.rx.robust_parsing = True
        self.received: list = []
        self.peer: tuple | None = None

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def codec(self, system_id: int, component_id: int = 1):
        return mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)

    def send_raw(self, data: bytes, to: tuple | None = None) -> None:
        dest = to or self.target or self.peer
        if dest is None:
            raise ValueError("no destination: no target given and no peer heard from yet")
        self.sock.sendto(data, dest)

    def send(self, msg, codec=None, to: tuple | None = None) -> None:
        self.send_raw(msg.pack(codec or self.mav), to)

    def attitude(self, t_s: float, phi=0.0, p=0.0, r=0.0, psi=0.0, codec=None, time_ms=None):
        c = codec or self.mav
        ms = round(t_s * 1e3) if time_ms is None else time_ms
        self.send(c.attitude_encode(ms, phi, 0.0, psi, p, 0.0, r), c)

    def aoa(self, t_s: float, beta_rad=0.0, codec=None, ssa_deg=None, time_us=None):
        c = codec or self.mav
        us = round(t_s * 1e6) if time_us is None else time_us
        ssa = (beta_rad * 180.0 / 3.141592653589793) if ssa_deg is None else ssa_deg
        self.send(c.aoa_ssa_encode(us, 0.0, ssa), c)

    def sample(self, t_s: float, beta=0.0, p=0.0, r=0.0, phi=0.0, psi=0.0):
        self.attitude(t_s, phi=phi, p=p, r=r, psi=psi)
        self.aoa(t_s, beta_rad=beta)

    def heartbeat(self):
        self.send(self.mav.heartbeat_encode(mavlink2.MAV_TYPE_FIXED_WING,
                                            mavlink2.MAV_AUTOPILOT_GENERIC, 0, 0, 4))

    def poll(self, duration: float = 0.05) -> list:
        """Receive for up to ``duration`` s, returning as soon as something has arrived (then
        draining what is already queued); returns the new messages."""
        out: list = []
        deadline = time.monotonic() + duration
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            self.sock.settimeout(left if not out else 0.0)
            try:
                data, addr = self.sock.recvfrom(65536)
            except (TimeoutError, BlockingIOError):
                break
            self.peer = addr
            for m in self.rx.parse_buffer(data) or ():
                if m.get_type() != "BAD_DATA":
                    out.append(m)
        self.received.extend(out)
        return out

    def wait_message(self, mtype: str, timeout: float, pred=None):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for m in self.poll(0.02):
                if m.get_type() == mtype and (pred is None or pred(m)):
                    return m
        raise AssertionError(f"no {mtype} within {timeout} s")

    def close(self):
        self.sock.close()


def tlog_statustexts(path, component: int) -> list[tuple[int, str]]:
    """(severity, text) of every STATUSTEXT from ``component`` in a tlog."""
    from pymavlink import mavutil
    os.environ["MAVLINK20"] = "1"
    mlog = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    out = []
    try:
        while True:
            m = mlog.recv_match(type="STATUSTEXT")
            if m is None:
                break
            if m.get_srcComponent() == component:
                out.append((m.severity, m.text))
    finally:
        mlog.close()
    return out


def link_port(link) -> int:
    """The local UDP port of an open service link (``ftc_service.link.open_link``)."""
    assert link.transport is not None, "the link is open"
    return int(link.transport.get_extra_info("sockname")[1])
