"""Plant != model (issue 12): the dispersion and gusts of ``aerosonde.dispersion``, the default
detector on dispersed plants, and the ``ftc-eval robustness`` JSON contract (INTERFACES.md)."""
from __future__ import annotations

import json
import os
from dataclasses import replace
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pytest

import config
from aerosonde import Plant
from aerosonde.dispersion import (
    GUSTS,
    disperse_linear,
    dispersion_rng,
    gust_matrix,
    linear_variants,
)
from ftc_service.core.design import design
from ftc_service.evaluation import robustness as rb
from ftc_service.evaluation.scenario import fault_rows, run_batch


@pytest.fixture(scope="module")
def cfg():
    return config.load()


# ----------------------------------------------------------------------------- dispersion
@pytest.mark.parametrize("frac", [0.05, 0.1, 0.2, 0.5])
def test_dispersion_is_seeded_and_bounded(cfg, frac):
    A, B, *_ = cfg.model.arrays()
    for seed in range(20):
        A1, B1 = disperse_linear(A, B, frac, dispersion_rng(seed))
        A2, B2 = disperse_linear(A, B, frac, dispersion_rng(seed))
        np.testing.assert_array_equal(A1, A2)            # same seed, same plant
        np.testing.assert_array_equal(B1, B2)
        for M0, M1 in ((A, A1), (B, B1)):
            nz = M0 != 0
            assert np.all(M1[~nz] == 0.0)                # structure kept
            ratio = M1[nz] / M0[nz]
            assert np.all(ratio >= 1 - frac) and np.all(ratio <= 1 + frac)
            assert np.any(ratio != 1.0)
    A3, _ = disperse_linear(A, B, frac, dispersion_rng(1))
    assert not np.array_equal(A1, A3)                    # another seed, another plant


def test_dispersion_spreads_over_its_range(cfg):
    """The factors are uniform on [1 - f, 1 + f]: over many draws they fill it."""
    A, B, *_ = cfg.model.arrays()
    r = np.concatenate([disperse_linear(A, B, 0.2, dispersion_rng(s))[0][A != 0] / A[A != 0]
                        for s in range(400)])
    assert r.min() < 0.81 and r.max() > 1.19
    assert abs(r.mean() - 1.0) < 0.01


def test_dispersion_refuses_bad_fractions(cfg):
    A, B, *_ = cfg.model.arrays()
    for frac in (-0.1, 1.0, 1.5, float("nan"), float("inf")):
        with pytest.raises(ValueError):
            disperse_linear(A, B, frac, dispersion_rng(0))


def test_simulator_and_evaluator_fly_the_same_dispersed_plant(cfg):
    """ftc-sim --dispersion f --seed s flies the plant row s - s0 of the evaluator's variants."""
    from sim_bridge.cli import parse_options
    A, B, *_ = cfg.model.arrays()
    pv = linear_variants(A, B, 4, 0.1, 40)
    assert pv.A is not None and pv.B is not None           # dispersed: one plant per row
    for i in range(4):
        _, opts, _ = parse_options(["--dispersion", "0.1", "--seed", str(40 + i)])
        assert opts.dispersion == 0.1
        p = Plant.from_config(cfg, 100.0, opts.seed, dispersion=opts.dispersion)
        np.testing.assert_array_equal(p.A, pv.A[i])
        np.testing.assert_array_equal(p.B, pv.B[i])


def test_sim_refuses_a_bad_dispersion_naming_the_flag():
    from sim_bridge.cli import UsageError, parse_options
    for bad in ("-0.1", "1", "abc"):
        with pytest.raises(UsageError, match="--dispersion"):
            parse_options(["--dispersion", bad])


def test_per_row_plants_step_each_row_with_its_own_matrices(cfg):
    """A batch of dispersed plants is the same as each plant flown alone (exact ZOH)."""
    A, B, C, D, E = cfg.model.arrays()
    pv = linear_variants(A, B, 3, 0.2, 7)
    assert pv.A is not None and pv.B is not None
    batch = Plant(pv.A, pv.B, C, D, E, 100.0, 10, np.zeros(2), np.zeros(5))
    rng = np.random.default_rng(0)
    x = rng.standard_normal((3, 5))
    u = rng.standard_normal((3, 2)) * 0.1
    d = rng.standard_normal((3, 2)) * 0.01
    seq = rng.standard_normal((3, 10, 2)) * 0.1
    xb = batch.advance_period(x, u, d)
    xs = batch.advance_period(x, seq, d)
    for i in range(3):
        one = Plant(pv.A[i], pv.B[i], C, D, E, 100.0, 10, np.zeros(2), np.zeros(5))
        np.testing.assert_allclose(xb[i], one.advance_period(x[i:i + 1], u[i:i + 1],
                                                             d[i:i + 1])[0], rtol=1e-12)
        np.testing.assert_allclose(xs[i], one.advance_period(x[i:i + 1], seq[i:i + 1],
                                                             d[i:i + 1])[0], rtol=1e-12)


# --------------------------------------------------------------------------------- gusts
def test_gusts_lie_outside_span_E_and_reach_the_residual(cfg):
    """Each gust direction has a component outside span(E) (the decoupling cannot remove it)
    and the decoupled residual sees it: H G != 0, so it really is an unmodelled disturbance."""
    A, B, C, D, E = cfg.model.arrays()
    G = gust_matrix(A, list(GUSTS))
    Q, _ = np.linalg.qr(E)
    Q = Q[:, :np.linalg.matrix_rank(E)]
    for j in range(G.shape[1]):
        g = G[:, j]
        outside = g - Q @ (Q.T @ g)
        assert np.linalg.norm(outside) > 0.5 * np.linalg.norm(g)
    d = design(cfg, 100.0)
    assert np.abs(d.obs.H @ d.model.E_d).max() < 1e-9 * np.abs(d.model.E_d).max()   # decoupled
    for j in range(G.shape[1]):
        assert np.abs(d.obs.H @ G[:, j]).max() > 0.1 * np.abs(G[:, j]).max()


def test_gust_draws_are_their_own_stream(cfg):
    """A case with gusts flies the same sensor noise and modelled disturbance as without."""
    d = design(cfg, 100.0)
    A, B, *_ = cfg.model.arrays()
    fr = fault_rows([None] * 3)
    quiet = linear_variants(A, B, 3, 0.0, 0, {"side": 0.0, "roll": 0.0})
    a = run_batch(d, fr, 0.5, seed=5, record=True)
    b = run_batch(d, fr, 0.5, seed=5, record=True, plant=quiet)
    np.testing.assert_array_equal(a.rec["beta"], b.rec["beta"])


# ----------------------------------------------------------------- the default detector
# Measured (this file, seeds 0..): the default detector raised no alarm in HOURS of no-fault
# flight on as many dispersed plants (+-10 %), one draw per row; an abrupt 0.1 rad aileron bias
# on as many other draws was declared in every run, within 2 samples.
ROWS = 240
ROW_S = 15.0
HOURS = ROWS * ROW_S / 3600          # 1 h


def test_default_detector_holds_on_dispersed_plants_and_still_finds_a_fault(cfg):
    d = design(cfg, 100.0)
    A, B, *_ = cfg.model.arrays()
    pv = linear_variants(A, B, ROWS, 0.1, 9000)
    tr = run_batch(d, fault_rows([None] * ROWS), ROW_S, seed=91, plant=pv)
    assert tr.detections.sum() == 0, f"{tr.detections.sum()} false alarms in {HOURS:g} h"
    n = 60
    spec = config.parse_fault_spec("aileron:abrupt@1.0:magnitude=0.1")
    pv = linear_variants(A, B, n, 0.1, 19000)
    tr = run_batch(d, fault_rows([spec] * n), 2.0, seed=92, plant=pv)
    delay = tr.first_detection_s - 1.0
    assert tr.false_alarms.sum() == 0
    assert np.all(np.isfinite(delay)), f"missed {np.sum(~np.isfinite(delay))} of {n}"
    assert np.all(delay <= 2 * d.T_s + 1e-9), np.max(delay)
    assert np.mean(tr.actuator_at_detection == 0) >= 0.95


# ------------------------------------------------------------------------- the evaluator
TINY = rb.Budget(rates_hz=(100.0,), nofault={100.0: (2, 20, 3.0)},
                 calibration={100.0: (10, 3.0)}, fault_runs={100.0: 2},
                 jsbsim_nofault={100.0: (1, 3, 4.0)}, jsbsim_calibration={100.0: (2, 3.0)},
                 jsbsim_fault_runs={100.0: 1}, jsbsim_fault_chunk=5)
CASE_KEYS = {"name", "airframe", "turbulence", "wind", "dispersion", "no_fault_hours",
             "false_alarms", "false_alarms_per_hour", "faults"}          # INTERFACES.md
FAULT_KEYS = {"scenario", "runs", "detected_frac", "delay_s_median", "delay_s_p95",
              "isolation_right_frac"}


def _check_contract(res: dict, budget: rb.Budget) -> None:
    """The INTERFACES.md fields of ``ftc-eval robustness --json``, with their types."""
    json.dumps(res)                                    # JSON-ready
    for c in res["cases"]:
        assert CASE_KEYS <= set(c)
        case = [x for x in rb.CASES if x.name == c["name"]][0]
        assert c["airframe"] == case.airframe and c["turbulence"] == case.turbulence
        assert c["wind"] == list(case.wind) and c["dispersion"] == case.dispersion
        nch, rows, dur = budget.part(case)[0][c["rate_hz"]]
        assert c["no_fault_hours"] == pytest.approx(nch * rows * dur / 3600)
        assert isinstance(c["false_alarms"], int)
        assert c["false_alarms_per_hour"] == pytest.approx(c["false_alarms"]
                                                           / c["no_fault_hours"])
        assert [f["scenario"] for f in c["faults"]] == list(rb.FAULTS)
        assert any(f["scenario"].startswith("aileron:abrupt") for f in c["faults"])
        for f in c["faults"]:
            assert FAULT_KEYS <= set(f)
            config.parse_fault_spec(f["scenario"])      # a fault SPEC
            assert f["runs"] == budget.part(case)[2][c["rate_hz"]]
            assert 0.0 <= f["detected_frac"] <= 1.0
            for k in ("delay_s_median", "delay_s_p95", "isolation_right_frac",
                      "phi_within_limit_frac"):
                assert f[k] is None or isinstance(f[k], float)
            if f["delay_s_median"] is not None:
                assert 0 < f["delay_s_median"] <= f["delay_s_p95"] <= rb.WINDOW_S
        assert set(c["baselines"]) == set(rb.BASELINES)
        assert [f["scenario"] for f in c["pairs"]] == list(rb.PAIR_FAULTS)
        for f in c["pairs"]:
            assert f["runs"] == budget.part(case)[2][c["rate_hz"]]
            for k in ("detected_frac", "both_named_frac", "both_named_at_end_frac"):
                assert 0.0 <= f[k] <= 1.0
        for f in c["faults"]:
            assert f["second_surface_named_frac"] is not None


def test_robustness_json_contract_linear_cases(cfg, tmp_path):
    res = rb.robustness(cfg, budget=TINY, quiet=True,
                        cases=["nominal", "linear-dispersion-0.1", "linear-gust"],
                        report=str(tmp_path / "rep"))
    _check_contract(res, TINY)
    names = [c["name"] for c in res["cases"]]
    assert names == ["nominal", "linear-dispersion-0.1", "linear-gust"]
    live = {c["name"]: c for c in res["cases"]}
    assert live["linear-dispersion-0.1"]["dispersion"] == 0.1
    assert set(live["linear-gust"]["gusts"]) == {"side", "roll"}
    # the nominal plant is the design model: the bound of a 0.3 rad step is one sample
    by = {f["scenario"]: f for f in live["nominal"]["faults"]}
    assert by["aileron:abrupt@2:magnitude=0.3"]["bound_s_median"] == pytest.approx(0.01)
    files = res["report"]
    assert any(f.endswith("roc.png") for f in files) and any(f.endswith(".md") for f in files)
    assert all(os.path.getsize(f) > 0 for f in files)


def test_robustness_pair_rows_name_both_surfaces_with_the_watch_on():
    """The pair rows (PAIR_FAULTS, issue 14) on the design model: with ``[isolation]
    second_fault`` on and the pair's bank model (``aileron_rudder_bias``) in ``[mmst]
    models``, both surfaces named in every run, the second after its onset, the pair's model
    flying at the end and |phi| within PHI_LIMIT_DEG, and no single fault gets a second
    surface; off, the pair reports its first fault only."""
    bud = rb.Budget(rates_hz=(100.0,), nofault={100.0: (1, 2, 2.0)},
                    calibration={100.0: (2, 2.0)}, fault_runs={100.0: 2})
    for on in (True, False):
        cfg = config.load(overrides={"isolation": {"second_fault": on},
                                     "mmst": {"models": list(config.MODEL_NAMES)}})
        c = rb.robustness(cfg, budget=bud, quiet=True, cases=["nominal"])["cases"][0]
        for f in c["pairs"]:
            assert f["detected_frac"] == 1.0, f
            assert f["both_named_frac"] == f["both_named_at_end_frac"] == (1.0 if on else 0.0), f
            assert f["pair_model_at_end_frac"] == (1.0 if on else 0.0), f
            if on:
                assert f["unrecoverable_frac"] == 0.0, f
                assert 0.0 < f["second_delay_s_median"] <= f["second_delay_s_p95"] < 1.0, f
                assert f["phi_within_limit_frac"] == 1.0, f
        assert all(f["second_surface_named_frac"] == 0.0 for f in c["faults"]), c["faults"]
        assert "pairs of surface faults" in "\n".join(rb.pair_table(c))


@pytest.mark.slow
def test_robustness_json_contract_jsbsim_case(cfg):
    """A JSBSim case flies (a few JSBSim Aerosondes, seconds each) and fills the contract; its
    configuration is the airframe's and its bound the Dryden predictor's."""
    res = rb.robustness(cfg, budget=TINY, quiet=True, cases=["aerosonde-moderate"])
    _check_contract(res, TINY)
    c = res["cases"][0]
    assert c["airframe"] == "aerosonde" and c["turbulence"] == "moderate"
    assert c["trim"]["airspeed_m_s"] > 0 and c["jsbsim_physics_hz"] == 1000.0
    assert res["detector_config_by_case"]["aerosonde-moderate"] is not None


def test_jsbsim_physics_rate_is_1khz_at_every_rate():
    for r in (100.0, 250.0, 1000.0):
        assert r * rb.jsbsim_substeps(r) == 1000.0
    assert rb.jsbsim_substeps(2000.0) == 1


def test_budgets_give_the_advertised_hours():
    jsb = [c for c in rb.CASES if c.jsbsim][0]
    lin = rb.CASES[0]
    for case in (lin, jsb):
        assert rb.QUICK.hours(100.0, case) >= 0.5
        assert rb.FULL.hours(100.0, case) >= 10.0
        for r in rb.QUICK.rates_hz:
            assert rb.QUICK.hours(r, case) >= 0.5


def test_hours_scales_the_no_fault_chunks_only():
    b = rb.QUICK.with_hours(2.0)
    jsb = [c for c in rb.CASES if c.jsbsim][0]
    for case in (rb.CASES[0], jsb):
        for r in b.rates_hz:
            assert 2.0 <= b.hours(r, case) < 2.0 + rb.QUICK.hours(r, case)
            assert b.part(case)[0][r][1:] == rb.QUICK.part(case)[0][r][1:]
            assert b.part(case)[1:] == rb.QUICK.part(case)[1:]


def test_ftc_eval_robustness_refuses_bad_flags_in_one_line(capsys):
    from ftc_service.evaluation.evaluate import main
    for argv, flag in ((["robustness", "--cases", "no-such-case"], "--cases"),
                       (["robustness", "--case", "nominal", "--case", "nope"], "--case"),
                       (["robustness", "--rates", "123"], "--rates"),
                       (["robustness", "--seed", "-1"], "--seed"),
                       (["robustness", "--hours", "0"], "--hours")):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and flag in err[0], (argv, err)


def test_case_selector_runs_only_the_named_cases(cfg):
    assert [c.name for c in rb.select_cases(["linear-gust", "nominal"])] == ["nominal",
                                                                              "linear-gust"]
    with pytest.raises(ValueError, match="no-such"):
        rb.select_cases(["no-such"])


def test_time_limit_flies_the_first_chunks_and_says_so(cfg):
    """``--time-limit``: a run stopped after the first no-fault chunk of each case reports the
    hours it flew, and the numbers of a run asked for those hours (the chunks are seeded from
    their coordinates); without a cut the result is the unlimited run's."""
    bud = rb.Budget(rates_hz=(100.0,), nofault={100.0: (3, 10, 2.0)},
                    calibration={100.0: (5, 2.0)}, fault_runs={100.0: 1})
    kw: dict[str, Any] = dict(budget=bud, quiet=True, cases=["nominal", "linear-dispersion-0.1"],
                              jobs=1)
    cut = rb.robustness(cfg, time_limit_s=1e-9, **kw)
    one = rb.robustness(cfg, **{**kw, "budget": replace(bud, nofault={100.0: (1, 10, 2.0)})})
    full = rb.robustness(cfg, time_limit_s=1e6, **kw)
    ref = rb.robustness(cfg, **kw)
    for c, o in zip(cut["cases"], one["cases"], strict=True):
        assert c["no_fault_hours"] == pytest.approx(10 * 2.0 / 3600)
        assert c["no_fault_hours_asked"] == pytest.approx(3 * 10 * 2.0 / 3600)
        assert "--time-limit" in c["note"]
        for k in ("false_alarms", "declared_frac", "faults", "baselines", "roc"):
            assert c[k] == o[k], k
    for c, r in zip(full["cases"], ref["cases"], strict=True):
        assert c["note"] == "" and c["no_fault_hours"] == c["no_fault_hours_asked"]
        for k in ("no_fault_hours", "false_alarms", "declared_frac", "faults", "baselines",
                  "roc"):
            assert c[k] == r[k], k


# ----------------------------------------------------------------------------- alarm log
def test_alarm_log_attributes_each_detection(cfg):
    """AlarmLog: one event per detection, with the test, channels, the SPRT shift that fired
    and the state; a 0.3 rad aileron step is the 8 sigma shift's in one sample."""
    d = design(cfg, 100.0)
    rows = 3
    fr = fault_rows([config.parse_fault_spec("aileron:abrupt@1:magnitude=0.3")] * rows)
    log = rb.AlarmLog(d, rows)
    tr = run_batch(d, fr, 1.5, seed=3, monitors=[log])
    assert len(log.events) == int(tr.detections.sum()) >= rows
    first: dict[int, dict] = {}
    for e in log.events:
        assert set(e) == set(rb.ALARM_KEYS) - {"chunk", "seed"}
        first.setdefault(e["row"], e)
    assert sorted(first) == list(range(rows))
    for b, e in first.items():
        assert e["t_s"] == pytest.approx(tr.first_detection_s[b])
        assert e["test"] == "sprt" and e["channels"] and e["channel_names"] is None
        assert 8.0 in e["shift_sigma"]
        assert e["surface"] == "aileron"
        assert len(e["eta"]) == len(e["eta_mean"]) == len(e["bound"]) == d.p
        assert max(abs(v) for v in e["eta"]) > 8.0


def test_chunks_fly_the_alarms_of_the_whole_run_again(cfg):
    """``chunks``: a no-fault chunk flown alone gives the alarms it gave in the whole run (its
    seeds are its coordinates), and false_alarm_events lists each with its chunk."""
    loose = cfg.replace(robust=replace(cfg.robust, bound_gain=0.0, adaptive=False,
                                       process_psd=tuple(0.0 for _ in cfg.robust.process_psd)))
    bud = rb.Budget(rates_hz=(100.0,), nofault={100.0: (3, 6, 4.0)},
                    calibration={100.0: (3, 2.0)}, fault_runs={100.0: 1})
    kw: dict[str, Any] = dict(budget=bud, quiet=True, cases=["linear-dispersion-0.2"])
    whole = rb.robustness(loose, **kw)["cases"][0]
    ev = whole["false_alarm_events"]
    assert len(ev) == whole["false_alarms"] > 0
    j = ev[-1]["chunk"]
    alone = rb.robustness(loose, chunks=[j], **kw)["cases"][0]
    assert alone["false_alarm_events"] == [e for e in ev if e["chunk"] == j]
    assert alone["no_fault_hours"] == pytest.approx(6 * 4.0 / 3600)
    assert f"chunks [{j}]" in alone["note"]
    res = {"cases": [alone]}
    assert len(rb.alarm_table(res)) == 2 + len(alone["false_alarm_events"])


def test_bound_b_ratio_scales_only_the_input_entries(cfg):
    """``[robust] bound_gain_b_ratio``: the bound's coefficients of B's entries times the ratio
    (one value, or one per input), A's unchanged (``robust.make_params``); 1 is eq. 3 exactly."""
    from ftc_service.core import robust
    A, B, *_ = cfg.model.arrays()
    col = robust.entry_columns(A, B)
    assert col.size == np.count_nonzero(A) + np.count_nonzero(B)
    n = A.shape[0]
    onB = col >= n
    assert onB.sum() == np.count_nonzero(B)
    plain = replace(cfg.robust, bound_gain_b_ratio=(1.0,))
    base = design(cfg.replace(robust=plain), 100.0).bound
    for ratio in ((1.0,), (1.4,), (0.0,), (1.4, 0.5)):
        d = design(cfg.replace(robust=replace(plain, bound_gain_b_ratio=ratio)), 100.0)
        assert d.bound.scale == base.scale and d.bound.active
        np.testing.assert_array_equal(d.bound.c[:, ~onB], base.c[:, ~onB])
        per = np.broadcast_to(np.asarray(ratio), (B.shape[1],))[col[onB] - n]
        np.testing.assert_allclose(d.bound.c[:, onB], per[None, :, None] * base.c[:, onB],
                                   rtol=1e-12, atol=0)
    for bad in (-1.0, [1.0, 1.0, 1.0]):
        with pytest.raises(config.ConfigError, match="bound_gain_b_ratio"):
            config.load(overrides={"robust": {"bound_gain_b_ratio": bad}})
