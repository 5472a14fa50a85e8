"""ftc-eval campaign: the full-information bound and ISE monitors, and a --quick --json run."""
import json
import subprocess
import sys

import numpy as np
import pytest

import config
from ftc_service.evaluation import campaign
from ftc_service.evaluation.scenario import fault_rows, run_batch


def _closed_form_bound(d, f, h):
    """Samples after onset at which 1/2 sum mu' S^-1 mu of a constant fault f reaches h."""
    b0 = d.bank[0]
    Phi = b0.A @ (np.eye(d.model.n) - b0.M @ b0.C)
    Sinv = np.linalg.inv(b0.S)
    sig = np.zeros(d.model.n)
    D = 0.0
    for k in range(1, 100000):
        sig = Phi @ sig + d.model.B_d @ f
        mu = b0.C @ sig
        D += 0.5 * mu @ Sinv @ mu
        if D >= h:
            return k
    return None


def test_full_information_bound_matches_the_model_matrices(d100):
    mags = [0.3, 0.02, 0.003]
    specs = [config.parse_fault_spec(f"aileron:abrupt@0.5:magnitude={m}") for m in mags]
    specs += [config.parse_fault_spec("rudder:abrupt@0.5:magnitude=0.003")]
    fr = fault_rows(specs)
    bound = campaign.InfoBound(d100, fr)
    run_batch(d100, fr, 1.5, seed=1, ftc=False, monitors=[bound])
    h = d100.sprt.upper
    expect = [_closed_form_bound(d100, np.array([m, 0.0]), h) for m in mags]
    expect.append(_closed_form_bound(d100, np.array([0.0, 0.003]), h))
    assert expect[0] == 1                            # a thesis-sized step: one sample
    assert expect[1] < expect[2] < expect[3]         # smaller / weaker direction: later
    got = np.round(bound.bound_s / d100.T_s).astype(int)
    assert got.tolist() == expect


def test_ise_window_equals_trace_ise_over_the_same_interval(d100):
    fr = fault_rows([config.parse_fault_spec("aileron:abrupt@0.5:magnitude=0.1")] * 3)
    full = campaign.IseWindow(d100, fr.onset_s, 10.0)            # past the end of the run
    short = campaign.IseWindow(d100, fr.onset_s, 0.2)
    tr = run_batch(d100, fr, 1.0, seed=2, ftc=False, monitors=[full, short])
    assert np.allclose(full.phi, tr.ise_phi, rtol=1e-12, atol=0)
    assert np.allclose(full.beta, tr.ise_beta, rtol=1e-12, atol=0)
    assert np.all(short.phi < full.phi) and np.all(short.phi > 0)


@pytest.mark.e2e
@pytest.mark.slow
def test_quick_campaign_json_cli():
    out = subprocess.run([sys.executable, "-m", "ftc_service.evaluation.evaluate", "campaign",
                          "--quick", "--json", "--quiet"], capture_output=True, text=True,
                         timeout=150)
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout)
    for key in ("quick", "seed", "config", "grid", "detectors", "no_fault", "groups",
                "pre_onset", "isolation", "roc", "checks", "wall_s"):
        assert key in res, key
    assert res["quick"] is True
    gr = res["grid"]
    assert gr["rates_hz"] == [100.0, 250.0, 1000.0]
    assert set(gr["kinds"]) == set(config.FAULT_KINDS)
    names = {"ftc", "thesis_sprt", "fixed_threshold", "cusum", "px4_attitude"}
    assert names <= set(res["detectors"])
    n_groups = sum(len(v) for v in gr["magnitudes"].values()) * len(gr["actuators"])
    assert len(res["groups"]) == n_groups * len(gr["rates_hz"])
    for g in res["groups"]:
        for key in ("rate_hz", "kind", "actuator", "magnitude", "runs", "bound_one_sample_s",
                    "bound_full_info_s", "detectors", "isolation_correct_frac",
                    "isolation_at_declaration_correct_frac", "declared_without_surface",
                    "classification_correct_frac", "ise_phi", "ise_beta", "unrecoverable_frac"):
            assert key in g, key
        assert g["declared_without_surface"] == 0       # every declaration names a surface
        assert set(g["detectors"]) == names
        for d in g["detectors"].values():
            assert {"detected", "missed", "detected_frac", "delay_s", "pre_onset_alarms"} <= set(d)
            assert d["detected"] + d["missed"] == g["runs"]
            med = d["delay_s"]["median"]
            # nothing fires earlier than one sample after the onset
            assert med is None or med >= g["bound_one_sample_s"] - 1e-9
        assert g["detectors"]["ftc"]["pre_onset_alarms"] == 0
        assert {"ftc_median", "nominal_median"} <= set(g["ise_phi"])
    # thesis-sized aileron step at 100 Hz: one sample, isolated, FTC regulates far better
    ab = [g for g in res["groups"] if g["rate_hz"] == 100.0 and g["kind"] == "abrupt"
          and g["actuator"] == "aileron"][0]
    assert ab["detectors"]["ftc"]["detected_frac"] == 1.0
    assert ab["detectors"]["ftc"]["delay_s"]["max"] == pytest.approx(0.01)
    assert ab["isolation_correct_frac"] == 1.0
    assert ab["isolation_at_declaration_correct_frac"] == 1.0
    assert [x["rate_hz"] for x in res["isolation"]] == gr["rates_hz"]
    for iso in res["isolation"]:
        assert iso["declared_without_surface"] == 0 and iso["detected"] > 0
        assert 0.0 <= iso["at_declaration_correct_frac"] <= 1.0
    assert ab["ise_phi"]["ftc_median"] < 0.1 * ab["ise_phi"]["nominal_median"]
    # false alarms: the service none, the thesis settings thousands per hour
    for nf in res["no_fault"]["per_rate"]:
        assert {"rate_hz", "hours", "calibration_hours", "thresholds", "alarms",
                "alarms_per_hour"} <= set(nf)
        assert nf["alarms"]["ftc"] == 0
        assert nf["alarms_per_hour"]["thesis_sprt"] > 1000
        assert nf["thresholds"]["thesis_sprt"] == pytest.approx(np.log(4.0))
    assert res["no_fault"]["hours_total"] > 0.2
    assert len(res["roc"]) == 5 * len(gr["rates_hz"])
    for rc in res["roc"]:
        L = len(rc["levels"])
        assert len(rc["fa_per_hour"]) == len(rc["delay_s_median"]) == len(rc["detected_frac"]) == L
    for ck in res["checks"].values():
        assert ck["ftc_replica_matches_core"] == 1.0


@pytest.mark.e2e
def test_campaign_bad_flag_is_a_one_line_error():
    out = subprocess.run([sys.executable, "-m", "ftc_service.evaluation.evaluate", "campaign",
                          "--runs", "0"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "--runs" in out.stderr
