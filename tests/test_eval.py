"""ftc-eval thesis: runs from the command line, JSON shape, numbers that could be wrong."""
import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.e2e      # processes, sockets, Zenoh (tests/conftest.py)


@pytest.mark.slow
def test_eval_thesis_json_and_plots(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "ftc_service.evaluation.evaluate", "thesis", "--runs", "3",
         "--fa-hours", "0.02", "--json", "--quiet", "--plots", str(tmp_path)],
        capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert len(res["rows"]) == 9
    for row in res["rows"]:
        for key in ("scenario", "t_fault", "delay_s_median", "delay_s_p95", "thesis_delay_s",
                    "actuator", "kind"):
            assert key in row
        assert row["actuator"] == "aileron"
        assert row["false_alarms_before_onset"] == 0
        assert row["delay_s_median"] < row["thesis_delay_s"]
    abrupt = [r for r in res["rows"] if r["scenario"] == "abrupt"]
    assert all(r["delay_s_p95"] <= 0.0100001 for r in abrupt)
    assert res["false_alarms_per_hour"] == 0.0
    assert len(list(tmp_path.glob("thesis_*.png"))) == 10


def test_eval_bad_flag_is_a_one_line_error():
    out = subprocess.run([sys.executable, "-m", "ftc_service.evaluation.evaluate", "thesis",
                          "--runs", "0"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "--runs" in out.stderr


def test_eval_bad_config_key_named(write_toml):
    cfg = write_toml("bad.toml", "[sprt]\nalpha = -1.0\n")
    out = subprocess.run([sys.executable, "-m", "ftc_service.evaluation.evaluate", "--config", cfg,
                          "thesis"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "sprt.alpha" in out.stderr
