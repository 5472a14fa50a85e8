"""The programs of the product on free loopback ports, for end-to-end tests and benchmarks.

:class:`Stack` launches ``python -m ftc_service`` (``udpin`` on one free UDP port, Zenoh listening
on one free TCP port, vehicle ``uav1``), ``python -m sim_bridge`` (``udpout`` to it) and
``python -m ftc_monitor.monitor`` as :class:`harness.Proc` children collected in the ``procs`` of
a :func:`harness.processes` context (which stops them all), each logging to ``tmp/<name>.log``;
:meth:`Stack.observe` connects a :class:`harness.observer.ZenohObserver` and waits until the
service is fully routed. tests/conftest.py's ``stack`` fixture is one per test.
"""
from __future__ import annotations

from pathlib import Path

from . import Proc, free_tcp_port, free_udp_port, py, wait_ready
from .observer import ZenohObserver

__all__ = ["Stack", "VEHICLE"]

VEHICLE = "uav1"


class Stack:
    """Ports and process launchers of one test."""

    def __init__(self, tmp_path: Path, procs: list):
        self.tmp = Path(tmp_path)
        self.procs = procs
        self.udp = free_udp_port()                   # the service's MAVLink (udpin) port
        self.zport = free_tcp_port()
        self.zep = f"tcp/127.0.0.1:{self.zport}"
        self.obs: ZenohObserver | None = None
        self.svc: Proc | None = None                 # the last service started

    def _start(self, argv: list[str], name: str) -> Proc:
        p = Proc(argv, self.tmp / f"{name}.log")
        self.procs.append(p)
        return p

    def service(self, *extra: str, name: str = "service") -> Proc:
        self.svc = self._start(py("-m", "ftc_service", "--mavlink", f"udpin:127.0.0.1:{self.udp}",
                                  "--zenoh-listen", self.zep, "--vehicle", VEHICLE, *extra),
                               name)
        return self.svc

    def sim(self, *extra: str, name: str = "sim") -> Proc:
        return self._start(py("-m", "sim_bridge", "--mavlink", f"udpout:127.0.0.1:{self.udp}",
                              *extra), name)

    def monitor(self, *extra: str) -> Proc:
        return self._start(py("-m", "ftc_monitor.monitor", "--zenoh-connect", self.zep, *extra),
                           "monitor")

    def observe(self) -> ZenohObserver:
        """Connect a Zenoh subscriber to the service and wait until it is fully routed (its
        liveliness token seen, its state queryable answering)."""
        obs = self.obs = ZenohObserver(self.zep, vehicle=VEHICLE, proc=self.svc)
        wait_ready(lambda: obs.is_alive(VEHICLE), self.svc, "liveliness token")
        wait_ready(lambda: (obs.query_state(VEHICLE) or {}).get("config"), self.svc,
                   "state queryable")
        return obs

    def close(self) -> None:
        if self.obs is not None:
            self.obs.close()
