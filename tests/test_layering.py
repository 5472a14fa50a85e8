"""The layers of the house (README "Layout"): what each package may import.

* ``ftc_service.core`` is pure maths: no asyncio, sockets, Zenoh, threads, logging or clocks
  (its only inputs are arrays; the I/O shell owns time and I/O).
* ``sim_bridge`` and ``ftc_service`` never import each other: MAVLink is all between them.
* ``config`` (the schema) imports nothing of the project.
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from harness import ROOT

CORE_FORBIDDEN = {"asyncio", "socket", "selectors", "zenoh", "threading", "time", "datetime",
                  "logging", "ftc_mavlink", "sim_bridge", "ftc_monitor", "ftc_demo"}


def imported_modules(path: Path) -> set[str]:
    """Top-level names of every module a source file imports (absolute and relative)."""
    tree = ast.parse(path.read_text(), str(path))
    out: set[str] = set()
    pkg = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
    return out


def sources(package: str) -> list[Path]:
    files = sorted((ROOT / package).rglob("*.py"))
    assert files, package
    return files


@pytest.mark.parametrize("path", sources("ftc_service/core"), ids=lambda p: p.name)
def test_core_imports_no_io_and_no_clock(path):
    bad = {m for m in imported_modules(path) if m.split(".")[0] in CORE_FORBIDDEN}
    bad |= {m for m in imported_modules(path)
            if m.startswith("ftc_service.") and not m.startswith("ftc_service.core")}
    assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


@pytest.mark.e2e
def test_core_import_pulls_in_no_event_loop_or_zenoh():
    code = ("import sys, ftc_service.core, ftc_service.core.design; "
            "print(','.join(m for m in ('asyncio', 'zenoh') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout.strip()
    assert out == ""


@pytest.mark.parametrize("package,other", [("sim_bridge", "ftc_service"),
                                           ("ftc_service", "sim_bridge"),
                                           ("aerosonde", "ftc_service"),
                                           ("aerosonde", "sim_bridge"),
                                           ("ftc_mavlink", "ftc_service"),
                                           ("ftc_mavlink", "sim_bridge")])
def test_packages_keep_to_their_layer(package, other):
    for path in sources(package):
        bad = {m for m in imported_modules(path) if m.split(".")[0] == other}
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_config_schema_imports_nothing_of_the_project():
    project = {"aerosonde", "ftc_mavlink", "ftc_service", "sim_bridge", "ftc_monitor", "ftc_demo"}
    for path in sources("config"):
        bad = {m for m in imported_modules(path) if m.split(".")[0] in project}
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


PRODUCT = ("config", "aerosonde", "ftc_mavlink", "ftc_service", "sim_bridge")
CHECKS = {"ftc_monitor", "ftc_demo", "harness", "benchmarks", "tests", "conftest", "nettools",
          "simtools", "fuzztools", "udpproxy", "designtools"}


@pytest.mark.parametrize("package", PRODUCT)
def test_the_product_imports_no_program_and_no_test_code(package):
    """The installed packages never import the two programs built on them (``ftc_monitor``,
    ``ftc_demo``) nor the test, benchmark and harness code (not installed)."""
    for path in sources(package):
        bad = {m for m in imported_modules(path) if m.split(".")[0] in CHECKS}
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


SANS_IO = ("ftc_service/supervisor.py", "ftc_service/records.py", "ftc_service/telemetry.py")
SANS_IO_FORBIDDEN = {"asyncio", "socket", "selectors", "zenoh", "threading", "time",
                     "datetime"}


@pytest.mark.parametrize("rel", SANS_IO)
def test_supervisor_is_sans_io(rel):
    """The supervisor and what it imports of the service (its records, the telemetry sample)
    use no event loop, socket, Zenoh, thread or clock (the caller hands it the loop time), and
    none of the I/O shell (link, bus, service)."""
    path = ROOT / rel
    mods = imported_modules(path)
    bad = {m for m in mods if m.split(".")[0] in SANS_IO_FORBIDDEN}
    bad |= {m for m in mods if m in ("ftc_service.link", "ftc_service.bus",
                                     "ftc_service.service", "ftc_service.cli")}
    assert not bad, f"{rel} imports {sorted(bad)}"
