"""The demo (the main job) end to end, in lockstep to keep it short: it ends by itself, detects and
isolates the fault, and writes the PNG report, the tlog and the summary."""
from __future__ import annotations

import json
import subprocess

import pytest

from harness import ROOT, py

pytestmark = pytest.mark.e2e      # processes, sockets, Zenoh (tests/conftest.py)


def test_demo_runs_and_writes_its_report(tmp_path):
    out = tmp_path / "demo"
    res = subprocess.run(py("-m", "ftc_demo.demo", "--lockstep", "--duration", "5",
                            "--fault", "aileron:abrupt@2.5:magnitude=0.3", "--out", str(out)),
                         capture_output=True, text=True, timeout=240, cwd=ROOT)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "FAULT_DETECTED" in res.stdout and "CONTROLLER_SWITCHED" in res.stdout
    assert "== summary" in res.stdout
    s = json.loads((out / "summary.json").read_text())
    assert s["detected"] and s["isolated_actuator"] == "aileron"
    assert 0 < s["detection_delay_s"] <= 0.02 + 1e-9
    assert s["alerts_before_onset"] == 0 and s["switches"]
    assert s["ise_phi_after_fault_rad2s"] > 0
    png = (out / "report.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert (out / "demo.tlog").stat().st_size > 10_000
    assert (out / "truth.csv").read_text().startswith("t,")
