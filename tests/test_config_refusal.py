"""Bad configuration files are refused at start-up by ``ftc-service`` and ``ftc-sim`` (real
processes): exit status 2 and one error line, the last, naming the key. Wrong types, missing
keys, non-finite numbers, unknown keys and sections, bad shapes, signing key files that are
readable by others or malformed, a corrupt signing timestamp file; and, for the service (the
only one that designs an observer and controllers), designs that would not close a stable
sampled loop: observer poles that coincide with the plant's (or sample onto the unit circle)
or collide when sampled, and LQR weights that make the controller design fail.

The processes run a few at a time in threads; each is bounded in time and killed if it hangs.
"""
from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import config
from harness import ROOT, free_tcp_port, free_udp_port

from fuzztools import write_key

pytestmark = pytest.mark.e2e      # processes, sockets, Zenoh (tests/conftest.py)

EV = "-19.4274, -2.0692, -0.9755, -0.4240"      # the last four default observer poles
B_INF = ("[model]\nB = [[-1.25, 3.19], [inf, 1.98], [-4.33, -20.17], [0.0, 0.0], "
         "[0.0, 0.0]]\n")

# (case id, TOML text -- {key} and {ts} are filled in --, key the error must name)
SCHEMA_CASES = [
    ("type_number", '[sim]\nrate_hz = "fast"\n', "sim.rate_hz"),
    ("type_int", "[mavlink]\nsystem_id = 1.5\n", "mavlink.system_id"),
    ("type_bool", "[mavlink]\naccept_unsigned_heartbeat = 1\n",
     "mavlink.accept_unsigned_heartbeat"),
    ("type_string", "[mavlink]\nsigning_key_file = 7\n", "mavlink.signing_key_file"),
    ("type_list", "[model]\nA = 3\n", "model.A"),
    ("type_element", f'[observer]\neigenvalues = ["a", {EV}]\n', "observer.eigenvalues[0]"),
    ("type_table", "sim = 3\n", "config key sim:"),
    ("missing_key", '[disturbance]\npreset = "gusty"\n[disturbance.presets.gusty]\n',
     "disturbance.presets.gusty.psd"),
    ("missing_preset", '[disturbance]\npreset = "nope"\n', "disturbance.preset"),
    ("inf", "[sim]\ncommand_timeout_s = inf\n", "sim.command_timeout_s"),
    ("nan", "[sensor_noise]\nstd = [0.005, nan, 0.005, 0.002, 0.002]\n", "sensor_noise.std[1]"),
    ("inf_in_matrix", B_INF, "model.B[1][0]"),
    ("unknown_key", '[mavlink]\nsigning_kye_file = "k"\n', "mavlink.signing_kye_file"),
    ("unknown_section", "[mavlnk]\nsystem_id = 1\n", "mavlnk"),
    ("shape", "[model]\nB = [[1.0], [1.0], [1.0], [1.0], [1.0]]\n", "model.B"),
    ("range", "[mavlink]\nservice_component = 300\n", "mavlink.service_component"),
    ("observer_unstable", f"[observer]\neigenvalues = [0.5, {EV}]\n", "observer.eigenvalues"),
    ("observer_repeated", f"[observer]\neigenvalues = [-2.0692, {EV}]\n",
     "observer.eigenvalues"),
    ("key_readable_by_others", '[mavlink]\nsigning_key_file = "{key_0644}"\n',
     "mavlink.signing_key_file"),
    ("key_malformed", '[mavlink]\nsigning_key_file = "{key_short}"\n',
     "mavlink.signing_key_file"),
    ("timestamp_file_corrupt",
     '[mavlink]\nsigning_key_file = "{key}"\nsigning_timestamp_file = "{ts_bad}"\n',
     "mavlink.signing_timestamp_file"),
]


def _a_eigenvalue() -> float:
    A = np.array(config.load().model.A, float)
    lam = np.linalg.eigvals(A)
    return float(min(lam[np.abs(lam.imag) < 1e-12].real))       # the roll subsidence pole


DESIGN_CASES = [
    ("observer_pole_of_the_plant",
     lambda: f"[observer]\neigenvalues = [{_a_eigenvalue()!r}, {EV}]\n", "observer.eigenvalues"),
    ("observer_samples_onto_unit_circle", lambda: f"[observer]\neigenvalues = [-1e-20, {EV}]\n",
     "observer.eigenvalues"),
    ("observer_poles_collide_when_sampled",
     lambda: "[observer]\neigenvalues = [-1e5, -2e5, -2.0692, -0.9755, -0.4240]\n",
     "observer.eigenvalues"),
    ("lqr_state_weights_vanish", lambda: "[lqr]\nstate_max = [1e200, 1e200, 1e200, 1e200, 1e200]\n",
     "config key lqr"),
    ("lqr_input_weight_overflows", lambda: "[lqr]\ninput_max = [1e-200, 0.35]\n",
     "config key lqr"),
]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("refusal")
    good = write_key(d / "good.key")
    k644 = write_key(d / "open.key", mode=0o644)
    short = d / "short.key"
    short.write_bytes(b"\x01" * 31)
    os.chmod(short, 0o600)
    ts_bad = d / "ts.json"
    ts_bad.write_text("{ this is not json")
    return {"dir": d, "key": good, "key_0644": k644, "key_short": str(short),
            "ts_bad": str(ts_bad)}


def _run(cmd: list[str], timeout: float = 60.0) -> subprocess.CompletedProcess:
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, start_new_session=True)
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
        # no exit status: timed out (typeshed wants an int)
        return subprocess.CompletedProcess(cmd, None, out, err + "\n<timed out>")  # type: ignore[arg-type]
    return subprocess.CompletedProcess(cmd, p.returncode, out, err)


def _service_cmd(cfg: str) -> list[str]:
    return [sys.executable, "-m", "ftc_service", "--config", cfg,
            "--mavlink", f"udpin:127.0.0.1:{free_udp_port()}",
            "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}", "--duration", "1"]


def _sim_cmd(cfg: str) -> list[str]:
    return [sys.executable, "-m", "sim_bridge", "--config", cfg,
            "--mavlink", f"udpout:127.0.0.1:{free_udp_port()}", "--duration", "0.5"]


def _refused(res: subprocess.CompletedProcess, prog: str, key: str) -> None:
    assert res.returncode == 2, (res.returncode, res.stderr[-2000:])
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ": error:" in ln]
    assert len(errors) == 1 and lines[-1] == errors[0], res.stderr[-2000:]
    assert errors[0].startswith(f"{prog}: error:") and key in errors[0], errors[0]


def _run_all(jobs):
    with ThreadPoolExecutor(max_workers=6) as ex:
        return list(ex.map(lambda cmd: _run(cmd), jobs))


@pytest.mark.timeout(240)
def test_bad_configs_are_refused_by_both_commands(files):
    jobs, expect = [], []
    for name, text, key in SCHEMA_CASES:
        cfg = files["dir"] / f"{name}.toml"
        cfg.write_text(text.format(**{k: v for k, v in files.items() if k != "dir"}))
        for prog, make in (("ftc-service", _service_cmd), ("ftc-sim", _sim_cmd)):
            jobs.append(make(str(cfg)))
            expect.append((name, prog, key))
    failures = []
    for (name, prog, key), res in zip(expect, _run_all(jobs), strict=True):
        try:
            _refused(res, prog, key)
        except AssertionError as exc:
            failures.append(f"{name} / {prog}: {exc}")
    assert not failures, "\n".join(failures)


@pytest.mark.timeout(240)
def test_unstable_designs_are_refused_by_the_service_at_start_up(files):
    """With the rate configured the service designs at start-up, before any telemetry."""
    jobs, expect = [], []
    for name, text, key in DESIGN_CASES:
        cfg = files["dir"] / f"design_{name}.toml"
        cfg.write_text("[service]\nrate_hz = 100.0\n" + text())
        with pytest.raises(config.ConfigError) as ei:     # the same refusal in-process
            from ftc_service.core.design import design
            design(config.load(cfg), 100.0)
        assert key in str(ei.value)
        jobs.append(_service_cmd(str(cfg)))
        expect.append((name, key))
    failures = []
    for (name, key), res in zip(expect, _run_all(jobs), strict=True):
        try:
            _refused(res, "ftc-service", key)
        except AssertionError as exc:
            failures.append(f"{name}: {exc}")
    assert not failures, "\n".join(failures)
