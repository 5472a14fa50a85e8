"""The full-information bound per gust model (ftc_service.evaluation.bound "Gust axes"):
textbook cases computed by hand, JSBSim's gust filters against closed-form variances, the
orderings the bound must keep, and the same numbers under three OpenBLAS kernels."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pytest
import scipy.linalg as sla

import config
from ftc_service.evaluation import bound as bd

HERE = Path(__file__).resolve().parent
ACROSS = bd.GustAxes("jsbsim", math.pi / 2)
ALONG = bd.GustAxes("jsbsim", 0.0)
V, H, SPAN = 23.0, 100.0, 2.8956
RTOL = 1e-7          # evidence between OpenBLAS kernels, relative


@pytest.fixture(scope="module")
def model():
    cfg = config.load()
    A, B, C, _, _ = cfg.model.arrays()
    return A, B, C, cfg.sensor_noise.std


def _var(g: bd.Gusts) -> np.ndarray:
    """Stationary covariance of [v_g, p_g, r_g, u_g, w_g]."""
    P = sla.solve_continuous_lyapunov(g.Ag, -g.Bg @ g.W @ g.Bg.T)
    return g.Cg @ P @ g.Cg.T


def test_step_in_white_noise_by_hand():
    """y_k = f + e_k, e ~ N(0, sigma^2), no dynamics: D_k = k f^2 / (2 sigma^2), so the bound
    is ceil(2 sigma^2 h / f^2) samples."""
    sigma, f, T = 0.01, 0.01, 0.01
    p = bd.kalman_predictor(np.zeros((1, 1)), np.zeros((1, 1)), np.eye(1),
                            np.array([[sigma ** 2]]), np.array([[1.0, 0.0]]), T, "step")
    k = math.ceil(2 * sigma ** 2 * bd.THRESHOLD_NATS / f ** 2)
    got = bd.delay_bound(p, np.tile([f, 0.0], (1000, 1)))
    assert got is not None and got == pytest.approx(k * T)
    med = bd.median_passage(p, np.tile([f, 0.0], (1000, 1)))
    assert med is not None and med <= got + 1e-12


def test_random_walk_by_hand():
    """x_{k+1} = x_k + w_k + f (var q), y = x + e (var r): P = (q + sqrt(q^2 + 4 q r)) / 2,
    K = P / (P + r), the signature s_k = f (1 - a^k) / K with a = 1 - K, and
    D_k = (f / K)^2 / (2 S) [k - 2 a (1 - a^k) / (1 - a) + a^2 (1 - a^(2k)) / (1 - a^2)]."""
    q, r, f, T = 1e-4, 1e-2, 2e-3, 0.01
    p = bd.kalman_predictor(np.eye(1), np.array([[q]]), np.eye(1), np.array([[r]]),
                            np.array([[1.0, 0.0]]), T, "random walk")
    P = (q + math.sqrt(q * q + 4 * q * r)) / 2
    K = P / (P + r)
    a, S = 1 - K, P + r
    assert p.Phi[0, 0] == pytest.approx(a, rel=1e-8)
    assert 1.0 / p.Sinv[0, 0] == pytest.approx(S, rel=1e-8)

    def D(k):
        return (f / K) ** 2 / (2 * S) * (k - 2 * a * (1 - a ** k) / (1 - a)
                                         + a * a * (1 - a ** (2 * k)) / (1 - a * a))
    k = 1
    while D(k) < bd.THRESHOLD_NATS:
        k += 1
    assert D(k - 1) < bd.THRESHOLD_NATS - 1e-6 < bd.THRESHOLD_NATS + 1e-6 < D(k)
    assert bd.delay_bound(p, np.tile([f, 0.0], (5000, 1))) == pytest.approx(k * T)


def _rate_var(a: float, sigma: float, tau: float) -> float:
    """var of (s / V) / (1 + tau s) x, x first-order of corner a (rad/s) and variance sigma^2:
    (1 / 2 pi) int w^2 / V^2 / (1 + tau^2 w^2) 2 a sigma^2 / (w^2 + a^2) dw
    = a sigma^2 / (V^2 tau (a tau + 1))."""
    return a * sigma ** 2 / (V ** 2 * tau * (a * tau + 1))


@pytest.mark.parametrize("chi_deg", [0.0, 37.0, 90.0, 180.0])
def test_jsbsim_gusts_have_fgwinds_variances(chi_deg):
    """JSBSim's ttMilspec forms: var(xi_u) = var(xi_v) = sigma_u^2, so var(v_g) = var(u_g) =
    sigma_u^2 at any chi; var(w_g) = sigma_w^2; p_g mixes xi_p (sigma_p = 1.9 sigma_w /
    sqrt(L_w b)) and the vertical gust's rate; r_g is the rate of xi_v (corner 2 / tau_u)."""
    chi = math.radians(chi_deg)
    g = bd.jsbsim_gusts(50.0 * bd.FT, V, H, SPAN, chi)
    S = _var(g)
    su, sw, Lu, Lw = g.sigma_v_m_s, g.sigma_w_m_s, g.L_v_m, g.L_w_m
    h_ft = H / bd.FT
    assert sw == pytest.approx(0.1 * 50.0 * bd.FT)
    assert su == pytest.approx(sw / (0.177 + 0.000823 * h_ft) ** 0.4)
    assert Lu == pytest.approx(h_ft / (0.177 + 0.000823 * h_ft) ** 1.2 * bd.FT)
    assert S[0, 0] == pytest.approx(su ** 2, rel=1e-9)
    assert S[3, 3] == pytest.approx(su ** 2, rel=1e-9)
    assert S[4, 4] == pytest.approx(sw ** 2, rel=1e-9)
    r_var = _rate_var(2 * V / Lu, su, 3 * SPAN / (math.pi * V))
    assert S[2, 2] == pytest.approx(r_var, rel=1e-9)
    sp2 = (1.9 * sw / math.sqrt(Lw * SPAN)) ** 2
    q_var = _rate_var(2 * V / Lw, sw, 4 * SPAN / (math.pi * V))
    c, s = math.cos(chi), math.sin(chi)
    assert S[1, 1] == pytest.approx(c * c * sp2 + s * s * q_var, rel=1e-9)


def test_which_gusts_the_sideslip_sees():
    """Along the wind r_g is the side gust's rate (correlated with v_g, which beta measures);
    across it r_g and p_g are the longitudinal and vertical gusts' rates, uncorrelated with
    v_g and carried by u_g and w_g instead."""
    along = _var(bd.jsbsim_gusts(15.24, V, H, SPAN, 0.0))
    across = _var(bd.jsbsim_gusts(15.24, V, H, SPAN, math.pi / 2))
    corr = along[0, 2] / math.sqrt(along[0, 0] * along[2, 2])
    assert abs(corr) > 0.1
    assert abs(across[0, 2]) < 1e-12 and abs(across[0, 1]) < 1e-12
    assert abs(across[3, 2]) > 0.1 * math.sqrt(across[3, 3] * across[2, 2])
    assert abs(across[4, 1]) > 0.1 * math.sqrt(across[4, 4] * across[1, 1])


def _table(model, axes, air_data=None, rate=100.0):
    A, B, C, std = model
    preds = {lvl: bd.lateral_predictor(A, B, C, std, rate, lvl, V, H, SPAN, axes=axes,
                                       air_data=air_data) for lvl in bd.TURBULENCE_W20_KT}
    return bd.bound_table(preds, bd.ISSUE_FAULTS)


def test_without_turbulence_every_gust_model_gives_the_same_bound(model):
    ref = _table(model, bd.MILSPEC)["none"]
    for axes, ad in ((ACROSS, None), (ALONG, None), (ACROSS, bd.AirData(0.2, 0.005))):
        assert _table(model, axes, ad)["none"] == ref


@pytest.mark.parametrize("axes,air_data", [(bd.MILSPEC, None), (ALONG, None), (ACROSS, None),
                                           (ACROSS, bd.AirData(0.2, 0.005))])
def test_more_turbulence_never_an_earlier_bound(model, axes, air_data):
    tab = _table(model, axes, air_data)
    lv = list(bd.TURBULENCE_W20_KT)
    for s in bd.ISSUE_FAULTS:
        vals = [tab[lvl][s] for lvl in lv]
        assert all(v is not None for v in vals), (s, vals)
        assert all(a <= b + 1e-12 for a, b in zip(vals, vals[1:], strict=False)), (s, vals)
    drift = bd.ISSUE_FAULTS[2]
    assert tab["moderate"][drift] > tab["none"][drift]


def test_more_measurements_never_a_later_bound(model):
    """Air data adds outputs: never a later bound; on the milspec's gusts (u_g, w_g
    independent of the lateral gusts) exactly the same one; across JSBSim's wind the angle of
    attack, which measures the vertical gust whose rate is p_g, shortens the drift's."""
    for lvl in ("light", "moderate", "severe"):
        base = _table(model, ACROSS)[lvl]
        for ad in (bd.AirData(airspeed_std_m_s=0.2), bd.AirData(alpha_std_rad=0.005),
                   bd.AirData(0.2, 0.005)):
            more = _table(model, ACROSS, ad)[lvl]
            for s in bd.ISSUE_FAULTS:
                assert more[s] <= base[s] + 1e-12, (lvl, ad, s)
        assert _table(model, bd.MILSPEC, bd.AirData(0.2, 0.005))[lvl] == \
            _table(model, bd.MILSPEC)[lvl]
    drift = bd.ISSUE_FAULTS[2]
    assert (_table(model, ACROSS, bd.AirData(alpha_std_rad=0.005))["moderate"][drift]
            < 0.8 * _table(model, ACROSS)["moderate"][drift])


def test_median_of_the_optimal_test_is_never_after_the_bound(model):
    A, B, C, std = model
    p = bd.lateral_predictor(A, B, C, std, 100.0, "moderate", V, H, SPAN, axes=ACROSS)
    for s in bd.ISSUE_FAULTS:
        f = bd.fault_input(config.parse_fault_spec(s), p.T_s, 500)
        assert f is not None
        b, m = bd.delay_bound(p, f), bd.median_passage(p, f)
        assert b is not None and m is not None and m <= b + 1e-12


def test_gust_axes_and_air_data_refuse_bad_values():
    with pytest.raises(ValueError, match="gust axes"):
        bd.GustAxes("dryden")
    with pytest.raises(ValueError, match="chi_rad"):
        bd.GustAxes("jsbsim", float("nan"))
    with pytest.raises(ValueError, match="alpha_std_rad"):
        bd.AirData(alpha_std_rad=0.0)
    assert bd.MILSPEC.w20_m_s("moderate") == pytest.approx(30 * bd.KT)
    assert ACROSS.w20_m_s("moderate") == pytest.approx(50 * bd.FT)


_KERNEL_SCRIPT = r"""
import json, math, sys
sys.path.insert(0, sys.argv[1])
import numpy as np
import config
from designtools import openblas_corenames
from ftc_service.evaluation import bound as bd
cfg = config.load()
A, B, C, _, _ = cfg.model.arrays()
out = {"cores": sorted(set(openblas_corenames().values())), "rows": []}
for axes, ad in ((bd.MILSPEC, None), (bd.GustAxes("jsbsim", math.pi / 2), None),
                 (bd.GustAxes("jsbsim", math.pi / 2), bd.AirData(0.2, 0.005))):
    for lvl in ("light", "moderate", "severe"):
        p = bd.lateral_predictor(A, B, C, cfg.sensor_noise.std, 100.0, lvl, 23.0, 100.0,
                                 2.8956, axes=axes, air_data=ad)
        for s in bd.ISSUE_FAULTS:
            f = bd.fault_input(config.parse_fault_spec(s), p.T_s, 300)
            D = np.cumsum(list(bd._evidence(p, f)))
            out["rows"].append([bd.delay_bound(p, f), D.tolist()])
print(json.dumps(out))
"""


@pytest.mark.e2e
def test_bound_is_the_same_under_three_openblas_kernels():
    """The DARE and the matrix exponentials decide the bound: the delays are equal and the
    evidence D_k agrees to RTOL relative under every OpenBLAS kernel this CPU runs (the DARE
    of the augmented model, its gust modes floored at 1e-14, loses ~1e-9 between kernels;
    the delays, quantised to samples, are what the tables print)."""
    runs = {}
    for k in ("Haswell", "SkylakeX", "Sandybridge"):
        env = dict(os.environ, OPENBLAS_CORETYPE=k, OPENBLAS_NUM_THREADS="1")
        env.pop("OPENBLAS_VERBOSE", None)
        out = subprocess.run([sys.executable, "-c", _KERNEL_SCRIPT, str(HERE)], env=env,
                             capture_output=True, text=True, timeout=300, check=False)
        assert out.returncode == 0, out.stderr[-3000:]
        res = json.loads(out.stdout)
        if not res["cores"]:
            pytest.fail("numpy/scipy are not on OpenBLAS here: the kernels cannot be compared")
        if res["cores"] == [k]:
            runs[k] = res["rows"]
    if len(runs) < 2:
        pytest.fail(f"fewer than two OpenBLAS kernels run on this CPU ({sorted(runs)})")
    ref_k, *others = list(runs)
    for k in others:
        for (b0, D0), (b1, D1) in zip(runs[ref_k], runs[k], strict=True):
            assert b0 == b1, (ref_k, k)
            D0, D1 = np.asarray(D0), np.asarray(D1)
            rel = np.max(np.abs(D0 - D1) / np.maximum(np.abs(D0), 1e-300))
            assert rel <= RTOL, (ref_k, k, rel)


@pytest.mark.slow
@pytest.mark.parametrize("wind,chi", [((0.0, 5.0), math.pi / 2), ((5.0, 0.0), 0.0)])
def test_jsbsim_gust_model_matches_jsbsims_rotary_gusts(wind, chi):
    """The model's stationary std of the body roll and yaw gusts is what JSBSim's
    atmosphere/p-turb-rad_sec and r-turb-rad_sec show (moderate, 25 m/s trim, 100 m; 115 s of
    flight per wind, seed 3: measured within 4 %; allowed 15 %, the sampling error of a std
    over ~300 correlation times being ~5 %)."""
    from aerosonde.gust_axes import probe
    s = probe(wind, 120.0, seed=3)
    S = _var(bd.jsbsim_gusts(bd.JSBSIM_W20_FPS["moderate"] * bd.FT, 25.0, H, SPAN, chi))
    assert s["std_p_g"] == pytest.approx(math.sqrt(S[1, 1]), rel=0.15)
    assert s["std_r_g"] == pytest.approx(math.sqrt(S[2, 2]), rel=0.15)
