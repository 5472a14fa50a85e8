"""Shared fixtures and the two kinds of test.

Markers (registered here, ``--strict-markers``):

``e2e``
    The test starts a process (``subprocess``, ``multiprocessing``, dask workers, MAVProxy),
    creates an internet socket (real UDP or TCP on 127.0.0.1, asyncio datagram endpoints) or
    opens a Zenoh session. Mark the module (``pytestmark = pytest.mark.e2e``) or the test.
    Everything else is a pure test: ``./run-tests -m "not e2e"`` runs those alone, in under a
    minute. ``./run-tests`` runs both.

``slow``
    Takes more than about 30 s on this project's shared 2-core machine, whichever kind (an hour
    of simulated flight, a full ``ftc-eval`` run). ``-m "not e2e and not slow"`` is the quickest
    check; the marker selects, it never skips on its own.

The rule is enforced, not only documented: while a test *not* marked ``e2e`` runs (setup, call
and teardown), creating an AF_INET/AF_INET6 socket, spawning or forking a process, or
``zenoh.open`` raises :class:`NotMarkedE2E` and fails the test, even if the code under test
caught the exception. Threads that were alive before the test started (a previous test's
stragglers) are not attributed to it. The check costs one Python call per socket or process
creation; ``socket.socketpair`` (asyncio's self-pipe) and AF_UNIX sockets are allowed.

Fixtures: ``cfg`` (the packaged default configuration), ``design_at(rate_hz)`` and ``d100``,
``d250``, ``d1000`` (its designs, built once per session: the arrays are made read-only, so a
test that wrote into a shared design would fail instead of leaking into the next), and
``write_toml(name, text)`` (a config file under the test's ``tmp_path``), ``stack`` (the service,
simulator and monitor on free loopback ports, :class:`harness.stack.Stack`; e2e tests).
"""
from __future__ import annotations

import os
import socket
import subprocess
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import fields, is_dataclass
from typing import Any

import numpy as np
import pytest

import config
from config.errors import FtcError
from ftc_service.core.design import Design, design
from harness import processes
from harness.stack import Stack

# ================================================================================= fixtures


@pytest.fixture(scope="session")
def cfg() -> config.Config:
    """The packaged default configuration (frozen dataclasses)."""
    return config.load()


def _freeze(obj: Any, seen: set[int]) -> None:
    """Make every ndarray reachable through dataclass fields, lists, tuples and dicts read-only."""
    if id(obj) in seen:
        return
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        obj.flags.writeable = False
    elif is_dataclass(obj) and not isinstance(obj, type):
        for f in fields(obj):
            _freeze(getattr(obj, f.name), seen)
    elif isinstance(obj, list | tuple):
        for v in obj:
            _freeze(v, seen)
    elif isinstance(obj, dict):
        for v in obj.values():
            _freeze(v, seen)


@pytest.fixture(scope="session")
def design_at(cfg: config.Config) -> Callable[[float], Design]:
    """``design_at(rate_hz)``: the default configuration's design at that rate, built once per
    session and shared (read-only arrays)."""
    cache: dict[float, Design] = {}

    def get(rate_hz: float) -> Design:
        rate_hz = float(rate_hz)
        if rate_hz not in cache:
            d = design(cfg, rate_hz)
            _freeze(d, set())
            cache[rate_hz] = d
        return cache[rate_hz]
    return get


@pytest.fixture(scope="session")
def d100(design_at: Callable[[float], Design]) -> Design:
    return design_at(100.0)


@pytest.fixture(scope="session")
def d250(design_at: Callable[[float], Design]) -> Design:
    return design_at(250.0)


@pytest.fixture(scope="session")
def d1000(design_at: Callable[[float], Design]) -> Design:
    return design_at(1000.0)


@pytest.fixture
def write_toml(tmp_path) -> Callable[..., str]:
    """``write_toml(name, text)``: writes ``text`` to ``tmp_path / name`` and returns the path
    as a string (for ``--config`` or ``config.load``); writing the same name again replaces it."""
    def write(name: str, text: str) -> str:
        p = tmp_path / name
        p.write_text(text)
        return str(p)
    return write


@pytest.fixture
def stack(tmp_path) -> Iterator[Stack]:
    """The service, simulator and monitor launchers of one e2e test on free loopback ports
    (:class:`harness.stack.Stack`); every process started through it is stopped at the end."""
    with processes() as procs:
        st = Stack(tmp_path, procs)
        try:
            yield st
        finally:
            st.close()


# =============================================================== the e2e marker, enforced
def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "e2e: starts processes, opens internet sockets or Zenoh sessions "
                   "(deselect with -m \"not e2e\" for the fast pure tests)")
    config.addinivalue_line(
        "markers", "slow: takes more than about 30 s here (long simulated flights, full CLI "
                   "runs); -m \"not e2e and not slow\" is the quickest subset")
    _GUARD.install()


class NotMarkedE2E(FtcError, RuntimeError):
    """A test not marked ``e2e`` started a process or opened a socket or Zenoh session."""


class _Guard:
    """Process-wide hooks on socket creation, process creation and zenoh.open, armed only while
    a non-e2e test runs."""

    def __init__(self) -> None:
        self.item: pytest.Item | None = None
        self.before: set[int] = set()          # threads alive when the test began
        self.main = threading.main_thread().ident
        self.installed = False
        self.zenoh_patched = False

    def check(self, what: str) -> None:
        item = self.item
        if item is None:
            return
        ident = threading.get_ident()
        if ident != self.main and ident in self.before:
            return
        msg = (f"{what} in {item.nodeid}, which is not marked e2e: mark it (or its module: "
               f"pytestmark = pytest.mark.e2e); see tests/conftest.py")
        item.stash.setdefault(_VIOLATIONS, []).append(msg)
        raise NotMarkedE2E(msg)

    def arm(self, item: pytest.Item) -> None:
        self.before = {t.ident for t in threading.enumerate() if t.ident is not None}
        self.item = item

    def disarm(self) -> None:
        self.item = None

    def _patch_zenoh(self) -> None:
        if self.zenoh_patched:
            return
        import zenoh as z  # 2 ms; patched before any test can open one
        orig_open = z.open

        def zopen(*a, **k):
            self.check("zenoh.open")
            return orig_open(*a, **k)
        z.open = zopen
        self.zenoh_patched = True

    def install(self) -> None:
        if self.installed:
            return
        self.installed = True
        import _posixsubprocess
        guard = self

        sock_init = socket.socket.__init__

        def socket_init(s, family=-1, type=-1, proto=-1, fileno=None):
            if fileno is None and family in (-1, socket.AF_INET, socket.AF_INET6):
                guard.check("an internet socket")
            sock_init(s, family, type, proto, fileno)
        socket.socket.__init__ = socket_init  # type: ignore[method-assign]  # the guard itself

        def wrap(mod: Any, name: str, what: str) -> None:
            orig = getattr(mod, name, None)
            if orig is None:
                return

            def guarded(*a, **k):
                guard.check(what)
                return orig(*a, **k)
            setattr(mod, name, guarded)
        # every Popen (and asyncio's) goes through this private method (CPython 3.11-3.13)
        exec_child = subprocess.Popen._execute_child  # type: ignore[attr-defined]

        def execute_child(p, args, *a, **k):
            guard.check(f"a child process {str(args)[:80]}")
            return exec_child(p, args, *a, **k)
        subprocess.Popen._execute_child = execute_child  # type: ignore[attr-defined]  # guard
        # multiprocessing's spawn and forkserver start methods call fork_exec directly
        wrap(_posixsubprocess, "fork_exec", "a child process (multiprocessing)")
        for name in ("fork", "forkpty", "posix_spawn", "posix_spawnp", "system"):
            wrap(os, name, f"os.{name}")
        self._patch_zenoh()


_GUARD = _Guard()
_VIOLATIONS = pytest.StashKey[list]()


def _is_e2e(item: pytest.Item) -> bool:
    return item.get_closest_marker("e2e") is not None


@contextmanager
def _armed(item: pytest.Item) -> Iterator[None]:
    """The guard armed around one phase (setup, call, teardown) of a test not marked e2e."""
    if _is_e2e(item):
        yield
        return
    _GUARD.arm(item)
    try:
        yield
    finally:
        _GUARD.disarm()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item: pytest.Item) -> Iterator[None]:
    with _armed(item):
        return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item: pytest.Item) -> Iterator[None]:
    with _armed(item):
        return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_teardown(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    with _armed(item):
        return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]):
    report = yield
    bad = item.stash.get(_VIOLATIONS, None)
    if bad:
        if report.passed:   # the code under test swallowed the NotMarkedE2E: fail all the same
            report.outcome = "failed"
            report.longrepr = "\n".join(bad)
        bad.clear()         # reported once, in the phase it happened in
    return report
