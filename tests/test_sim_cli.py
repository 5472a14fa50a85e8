"""``ftc-sim`` as a process: flag and config errors, and an end-to-end lockstep run."""
from __future__ import annotations

import numpy as np
import pytest

from simtools import MavClient, read_truth, run_cli


@pytest.mark.parametrize("args, names", [
    (["--rate", "-5"], "--rate"),
    (["--rate", "fast"], "--rate"),
    (["--rate", "20000"], "--rate"),
    (["--duration", "0"], "--duration"),
    (["--seed", "-1"], "--seed"),
    (["--fault", "rudder:abrupt"], "--fault"),
    (["--fault", "elevator:stuck@1"], "--fault"),
    (["--fault", "aileron:abrupt@1:size=2"], "--fault"),
    (["--mavlink", "tcp:127.0.0.1:5760"], "--mavlink"),
    (["--mavlink", "udpout:127.0.0.1:notaport"], "--mavlink"),
    (["--tlog", "/nonexistent-dir/x.tlog"], "--tlog"),
    (["--bogus"], "--bogus"),
    (["--rt-priority", "0"], "--rt-priority"),
])
def test_bad_flags_give_one_line_naming_the_flag(args, names, capsys):
    from sim_bridge.cli import main
    rc = main(args + ["--duration", "1"] if "--duration" not in args else args)
    err = capsys.readouterr().err
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and names in lines[0] and lines[0].startswith("ftc-sim: error:")


@pytest.mark.e2e
@pytest.mark.parametrize("args, names", [(["--rate", "-5"], "--rate"),
                                         (["--fault", "rudder:abrupt"], "--fault")])
def test_bad_flags_exit_status_of_the_process(args, names):
    r = run_cli(args + ["--duration", "1"], timeout=20)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and names in lines[0]


@pytest.mark.parametrize("text, key", [
    ("[sim]\nbogus = 1\n", "sim.bogus"),
    ('[sim]\nfailsafe = "explode"\n', "sim.failsafe"),
    ("[sim]\nfaults = [\"aileron:abrupt\"]\n", "sim.faults[0]"),
    ("[actuators]\nlimit_rad = [0.35, -1.0]\n", "actuators.limit_rad"),
])
def test_bad_config_names_the_key(write_toml, text, key, capsys):
    from sim_bridge.cli import main
    cfg = write_toml("bad.toml", text)
    rc = main(["--config", cfg, "--duration", "1"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and key in lines[0]


@pytest.mark.e2e
def test_bad_config_exit_status_of_the_process(write_toml):
    cfg = write_toml("bad.toml", "[sim]\nrate_hz = -1.0\n")
    r = run_cli(["--config", cfg, "--duration", "1"], timeout=20)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "sim.rate_hz" in lines[0]


@pytest.mark.e2e
def test_help():
    r = run_cli(["--help"], timeout=20)
    assert r.returncode == 0
    for flag in ("--config", "--mavlink", "--rate", "--duration", "--seed", "--lockstep",
                 "--no-noise", "--fault", "--tlog", "--truth"):
        assert flag in r.stdout


@pytest.mark.e2e
def test_cli_lockstep_end_to_end(tmp_path):
    import subprocess
    import sys

    from harness import ROOT
    truth = tmp_path / "t.csv"
    with MavClient() as c:
        proc = subprocess.Popen(
            [sys.executable, "-m", "sim_bridge", "--mavlink", c.url, "--lockstep",
             "--duration", "0.2", "--seed", "3", "--truth", str(truth),
             "--fault", "aileron:abrupt@0.1:magnitude=0.3"],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            seen = c.fly_lockstep(final_usec=200_000, timeout=20.0)
            out, err = proc.communicate(timeout=15)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    assert proc.returncode == 0, err
    assert len(seen) == 21
    lines = out.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ftc-sim summary:")
    assert "samples sent 21" in lines[0] and "commands received 20" in lines[0]
    assert "aileron fault onset" in err
    tr = read_truth(truth)
    np.testing.assert_allclose(tr["delta_aileron"][tr["t"] >= 0.1], 0.3, atol=1e-12)


@pytest.mark.e2e
def test_sigterm_stops_an_unbounded_run_cleanly(tmp_path):
    import signal
    import subprocess
    import sys

    from harness import ROOT
    truth = tmp_path / "t.csv"
    with MavClient() as c:
        proc = subprocess.Popen(
            [sys.executable, "-m", "sim_bridge", "--mavlink", c.url, "--truth", str(truth)],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert c.wait_for("ATTITUDE", 10.0) is not None
            c.collect(0.3)
            proc.send_signal(signal.SIGTERM)
            out, err = proc.communicate(timeout=10)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    assert proc.returncode == 0, err
    assert out.startswith("ftc-sim summary: realtime")
    assert len(read_truth(truth)["t"]) >= 20


@pytest.mark.e2e
def test_udpin_port_in_use_is_a_one_line_error():
    import socket
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        r = run_cli(["--mavlink", f"udpin:127.0.0.1:{port}", "--duration", "1"], timeout=20)
    finally:
        s.close()
    lines = r.stderr.strip().splitlines()
    assert r.returncode != 0 and "--mavlink" in lines[-1] and lines[-1].startswith("ftc-sim:")
