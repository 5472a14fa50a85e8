"""ftc-service / ftc-monitor command lines: bad input -> one line naming the flag or key, exit 2."""
from __future__ import annotations

import socket
import subprocess

import pytest

from harness import ROOT, free_tcp_port, free_udp_port, py

pytestmark = pytest.mark.e2e      # processes, sockets, Zenoh (tests/conftest.py)


def run(*args, timeout=60):
    return subprocess.run(py(*args), capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def one_line_error(res) -> str:
    """Exit 2 and exactly one error line, the last one (INFO log lines may precede it)."""
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ": error:" in ln]
    assert len(errors) == 1 and lines[-1] == errors[0], res.stderr
    return errors[0]


@pytest.mark.parametrize("args, names", [
    (["--mavlink", "tcp:1.2.3.4:5"], "--mavlink"),
    (["--mavlink", "udpin:127.0.0.1:notaport"], "--mavlink"),
    (["--duration", "-3"], "--duration"),
    (["--duration", "nan"], "--duration"),
    (["--vehicle", "uav/1"], "--vehicle"),
    (["--zenoh-listen", "127.0.0.1:7447"], "--zenoh-listen"),
    (["--zenoh-connect", "nonsense"], "--zenoh-connect"),
    (["--bogus"], "--bogus"),
])
def test_bad_flags(args, names):
    line = one_line_error(run("-m", "ftc_service", *args))
    assert line.startswith("ftc-service: error:") and names in line


@pytest.mark.parametrize("toml, key", [
    ("[service]\nlink_loss_periods = 1\n", "service.link_loss_periods"),
    ("[service]\nstatus_hz = 'fast'\n", "service.status_hz"),
    ("[service]\nno_such_key = 1\n", "service.no_such_key"),
    ("[mavlink]\nsystem_id = 0\n", "mavlink.system_id"),
])
def test_bad_config_names_the_key(write_toml, toml, key):
    line = one_line_error(run("-m", "ftc_service", "--config", write_toml("bad.toml", toml)))
    assert key in line


def test_missing_config_file(tmp_path):
    line = one_line_error(run("-m", "ftc_service", "--config", str(tmp_path / "nope.toml")))
    assert "nope.toml" in line


def test_busy_zenoh_port_names_the_flag():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        line = one_line_error(run("-m", "ftc_service", "--zenoh-listen", f"tcp/127.0.0.1:{port}",
                                  "--mavlink", f"udpin:127.0.0.1:{free_udp_port()}"))
    assert "--zenoh-listen" in line


def test_busy_mavlink_port_names_the_flag():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        line = one_line_error(run("-m", "ftc_service", "--mavlink", f"udpin:127.0.0.1:{port}",
                                  "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}"))
    assert "--mavlink" in line


def test_help_lists_the_contract_flags():
    res = run("-m", "ftc_service", "--help")
    assert res.returncode == 0
    for flag in ("--config", "--mavlink", "--vehicle", "--zenoh-listen", "--zenoh-connect",
                 "--duration"):
        assert flag in res.stdout
    res = run("-m", "ftc_monitor.monitor", "--help")
    assert res.returncode == 0
    for flag in ("--config", "--zenoh-connect", "--vehicle", "--json", "--duration"):
        assert flag in res.stdout


@pytest.mark.parametrize("args, names", [
    (["--zenoh-connect", "x"], "--zenoh-connect"),
    (["--vehicle", "a b"], "--vehicle"),
    (["--duration", "0"], "--duration"),
])
def test_monitor_bad_flags(args, names):
    line = one_line_error(run("-m", "ftc_monitor.monitor", *args))
    assert line.startswith("ftc-monitor: error:") and names in line


def test_monitor_without_a_service_waits_and_ends_on_duration():
    res = run("-m", "ftc_monitor.monitor", "--zenoh-connect",
              f"tcp/127.0.0.1:{free_tcp_port()}", "--duration", "1", "--json", timeout=30)
    assert res.returncode == 0
    assert res.stdout == ""                           # nothing to report, JSON stays clean
