"""The full-information bound (ftc_service.evaluation.bound, issue 12 "Targets"): the Dryden
gust model's intensities, the predictor's bound against closed forms, and its ordering."""
from __future__ import annotations

import math
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pytest
import scipy.linalg as sla

import config
from ftc_service.core.design import design
from ftc_service.evaluation import bound as bd
from ftc_service.evaluation.scenario import fault_rows, run_batch


@pytest.fixture(scope="module")
def cfg():
    return config.load()


@pytest.mark.parametrize("w20", [15.0, 30.0, 45.0])
def test_dryden_intensities_follow_the_milspec(w20):
    """sigma_w = 0.1 W20, sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4 at h = 100 m; the
    filter's stationary variance of v_g is sigma_v^2 (checked inside) and of p_g the milspec's
    closed form of its first-order spectrum."""
    g = bd.dryden_lateral(w20, 23.0, 100.0, 2.8956)
    h_ft = 100.0 / 0.3048
    assert g.sigma_w_m_s == pytest.approx(0.1 * w20 * bd.KT)
    assert g.sigma_v_m_s == pytest.approx(g.sigma_w_m_s / (0.177 + 0.000823 * h_ft) ** 0.4)
    P = sla.solve_continuous_lyapunov(g.Ag, -g.Bg @ g.W @ g.Bg.T)
    var_p = g.Cg[1] @ P @ g.Cg[1]
    V, b = 23.0, 2.8956
    tau = 4 * b / (math.pi * V)
    K = g.sigma_w_m_s * math.sqrt(0.8 / V) * (math.pi / (4 * b)) ** (1 / 6) / g.L_w_m ** (1 / 3)
    assert var_p == pytest.approx(math.pi * K ** 2 / (2 * tau), rel=1e-9)
    assert np.all(np.linalg.eigvals(g.Ag).real < 0)


def test_bound_without_turbulence_is_the_open_loop_snr(cfg):
    """No process noise: the predictor is the model itself (K = 0), S = R, and the bound of a
    step is the first k with 1/2 sum_j |C s_j|^2_R^-1 >= h, s_j = sum A_d^i B_d f."""
    d = design(cfg, 100.0)
    A, B, C, _, _ = cfg.model.arrays()
    p = bd.lateral_predictor(A, B, C, cfg.sensor_noise.std, 100.0, "none")
    R = np.diag(np.asarray(cfg.sensor_noise.std) ** 2)
    assert np.allclose(np.linalg.inv(p.Sinv), R, rtol=1e-6)
    f = np.array([0.002, 0.0])
    s, D, k = np.zeros(5), 0.0, 0
    while D < bd.THRESHOLD_NATS:
        k += 1
        s = d.model.A_d @ s + d.model.B_d @ f
        D += 0.5 * s @ C.T @ np.linalg.inv(R) @ C @ s
    got = bd.delay_bound(p, np.tile(f, (1000, 1)))
    assert got == pytest.approx(k * 0.01)


def test_turbulence_only_delays_the_bound(cfg):
    """More turbulence, more process noise: never an earlier bound, and a weak drift later."""
    A, B, C, _, _ = cfg.model.arrays()
    preds = {lvl: bd.lateral_predictor(A, B, C, cfg.sensor_noise.std, 100.0, lvl)
             for lvl in bd.TURBULENCE_W20_KT}
    tab = bd.bound_table(preds, bd.ISSUE_FAULTS)
    lv = list(bd.TURBULENCE_W20_KT)
    for s in bd.ISSUE_FAULTS:
        vals = [tab[lvl][s] for lvl in lv]
        assert all(v is not None for v in vals)
        assert all(a <= b + 1e-12 for a, b in zip(vals, vals[1:], strict=False)), (s, vals)
    drift = bd.ISSUE_FAULTS[2]
    assert tab["severe"][drift] > 2 * tab["none"][drift]
    assert tab["none"][bd.ISSUE_FAULTS[1]] == pytest.approx(0.01)      # one sample


def test_online_bound_equals_the_closed_form_for_a_step(cfg):
    """InfoBound (the runs' monitor) with the Dryden predictor gives delay_bound's figure on
    an abrupt fault (its realised input is the step: no saturation at 0.05 rad)."""
    d = design(cfg, 100.0)
    A, B, C, _, _ = cfg.model.arrays()
    p = bd.lateral_predictor(A, B, C, cfg.sensor_noise.std, 100.0, "moderate")
    spec = config.parse_fault_spec("aileron:abrupt@0.5:magnitude=0.05")
    fr = fault_rows([spec] * 2)
    mon = bd.InfoBound(d, fr, threshold=bd.THRESHOLD_NATS, predictor=p)
    run_batch(d, fr, 2.0, seed=3, ftc=False, monitors=[mon])
    f = bd.fault_input(spec, 0.01, 150)
    assert f is not None                        # an abrupt fault's input is known ahead
    expect = bd.delay_bound(p, f)
    assert expect is not None
    assert np.allclose(mon.bound_s, expect, atol=1e-9)
