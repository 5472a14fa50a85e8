"""A Zenoh observer of the service, shared by the tests and the benchmarks.

:class:`ZenohObserver` is a client-mode session on one endpoint (loopback) subscribed to one
vehicle's alerts and status and to its liveliness token (``../shared/INTERFACES.md``: keys
``<prefix>/<vehicle>/alert``, ``/status``, ``/alive``; queryable ``/state``). It records what it
sees with arrival times under a lock (the callbacks run on Zenoh's threads); every wait on it is
bounded. Close it (``close``) when done.
"""
from __future__ import annotations

import json
import threading
import time
from typing import Any

from . import STARTUP_TIMEOUT_S, Proc

__all__ = ["ZenohObserver"]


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

    def _on_alert(self, s: Any) -> None:
        d = json.loads(s.payload.to_string())
        with self.lock:
            self.alerts.append(d)
            self.alert_rx.append(time.monotonic())

    def _on_status(self, s: Any) -> None:
        d = json.loads(s.payload.to_string())
        with self.lock:
            self.status.append(d)
            if len(self.status) > 5000:
                del self.status[:1000]

    def _on_alive(self, s: Any) -> None:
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

    def close(self) -> None:
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:
                pass
        self.session.close()
