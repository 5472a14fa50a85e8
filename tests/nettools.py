"""Test tools for the service: a tiny MAVLink vehicle, a Zenoh observer, tlog reading.
Ports, processes and readiness waits are the shared ``harness`` package. Loopback only; every
wait is bounded in time."""
from __future__ import annotations

import json
import os
import socket
import threading
import time

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from harness import STARTUP_TIMEOUT_S, Proc  # noqa: E402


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


# ------------------------------------------------------------------------------ Zenoh observer
class ZenohObserver:
    """A client-mode Zenoh session subscribed to one vehicle's status, alerts and liveliness."""

    def __init__(self, endpoint: str, vehicle: str = "*", prefix: str = "ftc",
                 open_timeout: float = STARTUP_TIMEOUT_S, proc: Proc | None = None):
        """Connect to ``endpoint``, retrying until its listener is up (within
        ``open_timeout``; at once an error if ``proc``, the process that listens, exited)."""
        import zenoh

        from ftc_service.bus import zenoh_config
        self.zenoh = zenoh
        self.prefix = prefix
        self.vehicle = vehicle
        self.lock = threading.Lock()
        self.alerts: list[dict] = []
        self.alert_rx: list[float] = []                      # monotonic arrival time per alert
        self.status: list[dict] = []
        self.alive: list[tuple[str, str, float]] = []     # (key, PUT/DELETE, monotonic time)
        deadline = time.monotonic() + open_timeout
        while True:   # client mode needs the service's listener up: retry, bounded
            try:
                self.session = zenoh.open(zenoh_config("client", connect=[endpoint]))
                break
            except zenoh.ZError:
                if proc is not None and proc.poll() is not None:
                    raise AssertionError(f"process exited (rc {proc.poll()}) before its Zenoh "
                                         f"listener {endpoint} was up:\n{proc.log()[-2000:]}"
                                         ) from None
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        try:
            self._subs = [
                self.session.declare_subscriber(f"{prefix}/{vehicle}/alert", self._on_alert),
                self.session.declare_subscriber(f"{prefix}/{vehicle}/status", self._on_status),
                self.session.liveliness().declare_subscriber(f"{prefix}/{vehicle}/alive",
                                                             self._on_alive, history=True),
            ]
        except Exception:
            self.session.close()
            raise

    def _on_alert(self, s):
        d = json.loads(s.payload.to_string())
        with self.lock:
            self.alerts.append(d)
            self.alert_rx.append(time.monotonic())

    def _on_status(self, s):
        d = json.loads(s.payload.to_string())
        with self.lock:
            self.status.append(d)
            if len(self.status) > 5000:
                del self.status[:1000]

    def _on_alive(self, s):
        kind = "PUT" if s.kind == self.zenoh.SampleKind.PUT else "DELETE"
        with self.lock:
            self.alive.append((str(s.key_expr), kind, time.monotonic()))

    def get_alerts(self, event: str | None = None) -> list[dict]:
        with self.lock:
            return [a for a in self.alerts if event is None or a["event"] == event]

    def wait_alert(self, event: str, timeout: float, after: int = 0) -> tuple[dict, float]:
        """The first ``event`` alert among alerts[after:], with its arrival time (bounded wait)."""
        deadline = time.monotonic() + timeout
        while True:
            with self.lock:
                for a, t in zip(self.alerts[after:], self.alert_rx[after:], strict=True):
                    if a["event"] == event:
                        return a, t
            if time.monotonic() > deadline:
                raise AssertionError(f"no {event} alert within {timeout:g} s; got "
                                     f"{[a['event'] for a in self.get_alerts()]}")
            time.sleep(0.01)

    def last_status(self) -> dict | None:
        with self.lock:
            return self.status[-1] if self.status else None

    def is_alive(self, vehicle: str) -> bool | None:
        key = f"{self.prefix}/{vehicle}/alive"
        with self.lock:
            ev = [k for (kk, k, _) in self.alive if kk == key]
        return None if not ev else ev[-1] == "PUT"

    def query_state(self, vehicle: str, timeout: float = 2.0) -> dict | None:
        for r in self.session.get(f"{self.prefix}/{vehicle}/state", timeout=timeout):
            if r.ok is not None:
                return json.loads(r.ok.payload.to_string())
        return None

    def close(self):
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:
                pass
        self.session.close()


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
