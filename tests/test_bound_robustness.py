"""The bound in ``ftc-eval robustness`` (issue 12): each case's bound is its own plant's (a JSBSim
case: the gusts JSBSim flies for its wind), the milspec's beside it, the 1.5x-bound and the
issue's absolute target columns in the JSON and tables, and the multi-predictor monitor."""
from __future__ import annotations

import math
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pytest

import config
from ftc_service.core.design import design
from ftc_service.evaluation import bound as bd
from ftc_service.evaluation import robustness as rb
from ftc_service.evaluation.scenario import fault_rows, run_batch

TINY = rb.Budget(rates_hz=(100.0,), nofault={100.0: (1, 10, 3.0)},
                 calibration={100.0: (5, 3.0)}, fault_runs={100.0: 2})


@pytest.fixture(scope="module")
def cfg():
    return config.load()


def test_case_gust_axes_follow_the_wind():
    """Wind to the east, heading north: chi = 90 deg (across); to the north 0 (along); against
    180; no wind 0."""
    by = {c.name: c for c in rb.CASES}
    assert by["aerosonde-moderate"].gust_axes == bd.GustAxes("jsbsim", math.pi / 2)
    assert rb.Case("x", "aerosonde", "moderate", (5.0, 0.0)).gust_axes.chi_rad == 0.0
    assert rb.Case("x", "aerosonde", "moderate", (-5.0, 0.0)).gust_axes.chi_rad == \
        pytest.approx(math.pi)
    assert by["aerosonde-calm"].gust_axes.chi_rad == 0.0


@pytest.mark.parametrize("spec,det,med,p95,bound,within,met", [
    ("aileron:abrupt@2:magnitude=0.05", 1.0, 0.060, 0.140, 0.050, True, True),
    ("aileron:abrupt@2:magnitude=0.05", 1.0, 0.060, 0.160, 0.050, True, False),   # p95
    ("aileron:abrupt@2:magnitude=0.05", 0.98, 0.060, 0.140, 0.050, True, False),  # detected
    ("aileron:abrupt@2:magnitude=0.05", 1.0, 0.080, 0.100, 0.050, False, False),
    ("aileron:incipient@2:rate=0.05", 1.0, 1.300, 1.500, 1.220, True, False),
    ("aileron:incipient@2:rate=0.05", 0.25, 0.700, 0.700, 0.650, False, False),   # mostly missed
    ("aileron:stuck@2", 1.0, 0.500, 0.600, None, None, None),
])
def test_targets_of_a_row(spec, det, med, p95, bound, within, met):
    t = rb._targets(spec, det, med, p95, bound)
    assert t["within_bound_target"] is within
    assert t["issue_target_met"] is met
    if bound is not None:
        assert t["bound_target_s"] == pytest.approx(1.5 * bound)
    if spec in rb.KEY_FAULTS:
        assert t["issue_target_s"] == bd.ISSUE_TARGETS_S[rb.KEY_FAULTS.index(spec)]
    else:
        assert t["issue_target_s"] is None


def test_linear_case_json_and_tables_carry_the_targets(cfg):
    res = rb.robustness(cfg, budget=TINY, quiet=True, cases=["nominal"])
    c = res["cases"][0]
    assert c["bound_model"].startswith("the design model")
    for f in c["faults"]:
        b = f["bound_s_median"]
        assert f["bound_s_median_milspec"] is None
        assert (f["bound_target_s"] is None) == (b is None)
        if b is not None:
            assert f["bound_target_s"] == pytest.approx(1.5 * b)
            ok = (f["delay_s_median"] is not None and f["detected_frac"] > 0.5
                  and f["delay_s_median"] <= 1.5 * b + 1e-9)
            assert f["within_bound_target"] is ok
        assert (f["issue_target_s"] is not None) == (f["scenario"] in rb.KEY_FAULTS)
    lines = rb.target_table(res)
    assert len(lines) == 3 and lines[2].startswith("| nominal | 100 | the design model")
    assert "1.5x bound" in lines[0]
    assert any("median within 1.5x bound" in ln for ln in rb.fault_table(c))


def test_info_bound_feeds_every_predictor_the_same_input(cfg):
    """InfoBound with ``others``: each predictor's bound is the one it gives alone."""
    d = design(cfg, 100.0)
    A, B, C, _, _ = cfg.model.arrays()
    p1 = bd.lateral_predictor(A, B, C, cfg.sensor_noise.std, 100.0, "moderate")
    p2 = bd.lateral_predictor(A, B, C, cfg.sensor_noise.std, 100.0, "moderate",
                              axes=bd.GustAxes("jsbsim", math.pi / 2))
    specs = [config.parse_fault_spec(s) for s in ("aileron:abrupt@0.5:magnitude=0.05",
                                                  "aileron:incipient@0.5:rate=0.05",
                                                  "aileron:stuck@0.5")]
    fr = fault_rows(specs)
    both = bd.InfoBound(d, fr, threshold=bd.THRESHOLD_NATS, predictor=p1, others={"j": p2})
    run_batch(d, fr, 3.0, seed=5, ftc=False, monitors=[both])
    for p, got in ((p1, both.bound_s), (p2, both.bounds_s["j"])):
        fr1 = fault_rows(specs)
        one = bd.InfoBound(d, fr1, threshold=bd.THRESHOLD_NATS, predictor=p)
        run_batch(d, fr1, 3.0, seed=5, ftc=False, monitors=[one])
        assert np.array_equal(np.isnan(one.bound_s), np.isnan(got))
        assert np.allclose(np.nan_to_num(one.bound_s), np.nan_to_num(got), atol=1e-12)
    assert np.isfinite(both.bound_s[:2]).all()
    assert both.bounds_s["j"][1] > both.bound_s[1]       # JSBSim's gusts across: later drift


@pytest.mark.slow
def test_jsbsim_case_bound_is_jsbsims_gusts_with_the_milspec_beside(cfg):
    """aerosonde-moderate (wind to the east): its predictors model JSBSim's gusts across the
    wind, the milspec's differ, and a tiny run reports both per fault row."""
    case = [c for c in rb.CASES if c.name == "aerosonde-moderate"][0]
    su = rb.case_setup(case, cfg, (100.0,))
    assert su.predictors is not None and su.milspec is not None
    assert "chi 90 deg" in su.predictors[100.0].what and "chi 90" in su.bound_model
    assert "as written" in su.milspec[100.0].what
    assert su.predictors[100.0].n != su.milspec[100.0].n
    bud = rb.Budget(rates_hz=(100.0,), nofault={100.0: (1, 2, 2.0)},
                    calibration={100.0: (2, 2.0)}, fault_runs={100.0: 1},
                    jsbsim_nofault={100.0: (1, 2, 2.0)}, jsbsim_calibration={100.0: (2, 2.0)},
                    jsbsim_fault_runs={100.0: 1}, jsbsim_fault_chunk=9)
    res = rb.robustness(cfg, budget=bud, quiet=True, cases=["aerosonde-moderate"])
    by = {f["scenario"]: f for f in res["cases"][0]["faults"]}
    drift = by["aileron:incipient@2:rate=0.05"]
    assert drift["bound_s_median"] > drift["bound_s_median_milspec"]
