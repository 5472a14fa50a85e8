"""Process and port harness shared by the test suite and the benchmarks (not installed).

Free loopback ports, a child process whose output goes to a log file, a context that stops every
child it collected, and a bounded poll. ``tests/`` and ``benchmarks/`` both import it from the
repository root (pytest's ``pythonpath = ["."]``; ``python -m benchmarks`` runs from the root).
Loopback only; every wait is bounded in time.
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TypeVar

ROOT = Path(__file__).resolve().parents[1]
"""The repository root: the working directory of every child process."""

STARTUP_TIMEOUT_S = 120.0
"""Bound (s) for a started service to come up: imports, the core kernel from numba's cache
(scripts/setup.sh fills it; ~1 s of CPU when warm, a cold cache compiles ~30 s of CPU, more wall
time on a loaded machine), Zenoh. A readiness deadline, not a sleep: waits on it end as soon as
the service answers, and fail at once if the process has exited."""

T = TypeVar("T")

__all__ = ["ROOT", "STARTUP_TIMEOUT_S", "Proc", "free_tcp_port", "free_udp_port", "processes",
           "py", "wait_for", "wait_ready"]


# ------------------------------------------------------------------------------ ports
def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago (the kernel's choice)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (the kernel's choice)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# ------------------------------------------------------------------------------ processes
def py(*args: str) -> list[str]:
    """argv running this interpreter with ``args`` (``py("-m", "ftc_service", ...)``)."""
    return [sys.executable, *args]


class Proc:
    """A child process in its own session, stdout+stderr to a log file (no pipe to fill up).

    Runs in :data:`ROOT` with ``PYTHONUNBUFFERED=1`` (its log is read while it runs) laid under
    ``env``; ``preexec_fn`` runs in the child before exec (e.g. a scheduling policy every thread
    inherits).
    """

    def __init__(self, args: list[str], log_path: str | Path, env: dict[str, str] | None = None,
                 preexec_fn: Callable[[], object] | None = None):
        self.args = args
        self.log_path = Path(log_path)
        self._fh = open(self.log_path, "wb")     # closed by stop()
        e = dict(os.environ)
        e["PYTHONUNBUFFERED"] = "1"
        if env:
            e.update(env)
        self.p = subprocess.Popen(args, stdout=self._fh, stderr=subprocess.STDOUT, cwd=ROOT,
                                  env=e, start_new_session=True, preexec_fn=preexec_fn)
        self.stopped = False          # SIGSTOPped by sigstop()

    @property
    def pid(self) -> int:
        return self.p.pid

    def poll(self) -> int | None:
        return self.p.poll()

    def wait(self, timeout: float) -> int:
        """Exit status, waiting at most ``timeout`` s (``subprocess.TimeoutExpired`` past it)."""
        return self.p.wait(timeout=timeout)

    def log(self) -> str:
        """Everything the process has written so far."""
        try:
            self._fh.flush()
        except ValueError:            # closed by stop()
            pass
        try:
            return self.log_path.read_text(errors="replace")
        except FileNotFoundError:
            return ""

    def wait_log(self, text: str, timeout: float) -> bool:
        """True once ``text`` is in the log; False after ``timeout`` s or if the process ends
        without writing it."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if text in self.log():
                return True
            if self.poll() is not None:
                return text in self.log()
            time.sleep(0.05)
        return False

    def sigstop(self) -> None:
        if self.poll() is None:
            os.kill(self.pid, signal.SIGSTOP)
            self.stopped = True

    def sigcont(self) -> None:
        if self.stopped and self.poll() is None:
            os.kill(self.pid, signal.SIGCONT)
        self.stopped = False

    def kill(self) -> None:
        """SIGKILL and reap (at most 5 s)."""
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(timeout=5)

    def stop(self, timeout: float = 5.0) -> int | None:
        """SIGCONT if we stopped it, SIGTERM, then SIGKILL after ``timeout`` s; always closes the
        log. Returns the exit status."""
        try:
            if self.p.poll() is None:
                self.sigcont()
                self.p.terminate()
                try:
                    self.p.wait(timeout=timeout)
                except subprocess.TimeoutExpired:
                    self.p.kill()
                    self.p.wait(timeout=timeout)
            return self.p.returncode
        finally:
            self._fh.close()


@contextmanager
def processes(stop_timeout: float = 5.0) -> Iterator[list[Proc]]:
    """Collect :class:`Proc` objects; on exit stop every one, last started first, each given
    ``stop_timeout`` s after SIGTERM. A child that cannot be stopped is reported on stderr and
    the others are still stopped."""
    procs: list[Proc] = []
    try:
        yield procs
    finally:
        for p in reversed(procs):
            try:
                p.stop(stop_timeout)
            except Exception as exc:   # keep stopping the others
                print(f"# could not stop {p.args[:4]}: {exc!r}", file=sys.stderr)


def wait_for(pred: Callable[[], T | None], timeout: float, interval: float = 0.02,
             what: str = "condition") -> T:
    """Poll ``pred`` until truthy or ``timeout`` s; returns its value or raises AssertionError."""
    deadline = time.monotonic() + timeout
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(interval)


def wait_ready(pred: Callable[[], T | None], proc: Proc | None, what: str,
               timeout: float = STARTUP_TIMEOUT_S) -> T:
    """:func:`wait_for` a started process's readiness (``pred``) within ``timeout`` s, failing
    at once with its log tail if it has exited meanwhile."""
    def ready() -> T | None:
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"process exited (rc {proc.poll()}) before {what}:\n"
                                 f"{proc.log()[-2000:]}")
        return pred()
    return wait_for(ready, timeout, interval=0.05, what=what)
