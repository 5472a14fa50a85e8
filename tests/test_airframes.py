"""The service and the evaluator design on the airframe (``--airframe``, INTERFACES.md
"Airframes"; aerosonde.linearise.airframe_config): thesis unchanged, JSBSim airframes on their
lateral trim linearisation; ``ftc-eval linearise`` writes a [model] that loads and designs;
airframes that do not trim or do not linearise into a controllable, observable model are refused
by ftc-service and ftc-eval at start-up in one line, exit 2. Real JSBSim, real processes."""
from __future__ import annotations

import dataclasses
import itertools
import subprocess
import sys

import numpy as np
import pytest

import config
from aerosonde.airframe import command_limits_rad, resolve
from aerosonde.linearise import airframe_config, linearise
from ftc_service.core.design import design
from harness import ROOT

from test_config_refusal import _refused, _run, _service_cmd


def test_thesis_designs_on_the_configuration_as_it_is(cfg):
    ac = airframe_config(cfg, "thesis")
    assert ac.cfg is cfg and ac.model is None
    assert ac.limits_rad == tuple(cfg.actuators.limit_rad)


@pytest.mark.parametrize("name", ["aerosonde", "jsbsim:c172p"])
def test_jsbsim_airframe_config_is_its_linearisation(cfg, name):
    ac = airframe_config(cfg, name)
    m = linearise(resolve(name))
    A, B, C, D, _ = ac.cfg.model.arrays()
    np.testing.assert_allclose(A, m.A, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(B, m.B, rtol=1e-9, atol=1e-12)
    assert C[0, 0] == pytest.approx(1.0 / m.trim.airspeed_m_s) and np.all(D == 0)
    assert ac.limits_rad == pytest.approx(command_limits_rad(name, cfg.actuators.limit_rad))
    assert tuple(ac.cfg.actuators.limit_rad) == pytest.approx(ac.limits_rad)
    assert set(ac.cfg.disturbance.presets) == {"default", "none", "light", "moderate", "severe"}
    psd = [ac.cfg.disturbance.presets[k].psd for k in ("light", "moderate", "severe")]
    assert all(np.all(np.asarray(a) < np.asarray(b)) for a, b in itertools.pairwise(psd))
    # what does not depend on the aircraft stays
    assert ac.cfg.sensor_noise == cfg.sensor_noise and ac.cfg.sprt == cfg.sprt
    d = design(ac.cfg, 100.0)
    # the JSBSim design models the turbulence (issue 12): the Kalman residual on the model
    # augmented with the roll and yaw gusts' shaping-filter states (two each: rate gusts,
    # aerosonde.linearise.rate_gusts; one more: the roll gust's low-passed part,
    # ROLL_GUST_DC), both faults show at once
    assert ac.cfg.observer.residual == "kalman"
    # (default [disturbance] rotary_gusts = "lowpass": one low-pass state each, 5 + 2; with
    # "rate", 10: tests/test_rate_gusts.py)
    assert d.obs_A_d.shape == (7, 7) and d.p == 5
    HB = d.obs.H @ d.obs_B_d
    assert np.all(np.abs(HB).max(axis=0) > 1e-3), HB
    # the left-EA residual of the same model is decoupled from the three gusts (two channels
    # left: the yaw gust's direction takes the one the rudder showed in most)
    le = design(ac.cfg.replace(observer=dataclasses.replace(ac.cfg.observer,
                                                            residual="left-ea")), 100.0)
    assert le.p == 2
    np.testing.assert_allclose(le.obs.H @ le.model.E_d, 0.0, atol=1e-9)


def test_a_disturbance_preset_the_airframe_lacks_is_refused(cfg):
    from aerosonde.airframe import AirframeError
    c = config.load_dict({"disturbance": {"preset": "thesis"}})
    with pytest.raises(AirframeError, match="disturbance.preset 'thesis'"):
        airframe_config(c, "aerosonde")


@pytest.mark.e2e
def test_linearise_writes_a_model_that_loads_and_designs(tmp_path):
    out = tmp_path / "aerosonde23.toml"
    res = subprocess.run([sys.executable, "-m", "ftc_service.evaluation.evaluate", "linearise",
                          "--airframe", "aerosonde", "--airspeed", "23", "--out", str(out)],
                         cwd=ROOT, capture_output=True, text=True, timeout=120, check=False)
    assert res.returncode == 0, res.stderr
    c = config.load(out)
    m = linearise(resolve("aerosonde"), 23.0)
    np.testing.assert_allclose(np.array(c.model.A), m.A, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(np.array(c.model.B), m.B, rtol=1e-8, atol=1e-10)
    design(c, 100.0)
    # the same file as a linear airframe (FILE.toml with a [model]) designs the same model
    ac = airframe_config(config.load(), str(out))
    assert ac.cfg.model == c.model


@pytest.mark.e2e
@pytest.mark.timeout(1800)
def test_airframes_the_service_cannot_design_on_are_refused_at_start_up(tmp_path):
    """A linearisation that is not controllable / observable (LinearisationError, a subclass
    of AirframeError, test_jsbsim_plant) takes the same path as the trim failure here."""
    slow = tmp_path / "slow.toml"
    slow.write_text(f'[airframe]\njsbsim = "{resolve("aerosonde").xml}"\nairspeed_m_s = 4.0\n')
    cfgf = tmp_path / "cfg.toml"
    cfgf.write_text("")
    cases = [(["--airframe", str(slow)], "does not trim"),
             (["--airframe", "jsbsim:no_such_plane"], "--airframe")]
    for extra, key in cases:
        # no telemetry ever arrives: the refusal does not wait for the vehicle
        # a failing trim tries every restart: ~11 s of CPU, minutes on a loaded machine
        res = _run(_service_cmd(str(cfgf))[:-2] + ["--duration", "30"] + extra, timeout=400)
        _refused(res, "ftc-service", key)
        ev = _run([sys.executable, "-m", "ftc_service.evaluation.evaluate", "thesis", "--runs",
                   "1", "--fa-hours", "0.001", "--quiet"] + extra, timeout=400)
        _refused(ev, "ftc-eval", key)


@pytest.mark.e2e
@pytest.mark.timeout(900)
def test_evaluator_flies_one_jsbsim_aircraft_per_run_deterministically(cfg):
    """``run_chunked`` with a Flight: each row its own JSBSim Aerosonde behind the surfaces
    model; the same seed gives the same rows in one chunk or one chunk per row (JSBSim seeded
    per row), and on local processes."""
    from ftc_service.evaluation.executor import InProcess, LocalProcesses
    from ftc_service.evaluation.scenario import Flight, fault_rows, run_chunked
    ac = airframe_config(cfg, "aerosonde")
    specs = [None, config.parse_fault_spec("aileron:abrupt@1.0:magnitude=0.1")]
    fl = Flight("aerosonde", "light", (0.0, 3.0))
    a = run_chunked(ac.cfg, 100.0, fault_rows(specs), 2.0, 4, fl, InProcess(), chunk_rows=1)
    with LocalProcesses(2) as ex:
        b = run_chunked(ac.cfg, 100.0, fault_rows(specs), 2.0, 4, fl, ex, chunk_rows=1)
    for f in ("first_detection_s", "false_alarms", "detections", "ise_phi", "kind_final"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert np.all(np.isfinite(a.ise_phi)) and a.ise_phi[1] > 0
    assert a.first_detection_s[1] > 1.0                 # the fault is detected after its onset
