"""The second-surface watch on the Kalman residual (issue 14; ``isolation.second_direction``
with the first surface's step signature, ``[isolation] second_settle_s``).

The Kalman residual is not directional: its predictor explains a held step partly by its gust
states over the first ~0.1 s, so a step's residual turns from its first samples to its steady
state, and the plain projection orthogonal to the first surface's mean early signature sees a
large first fault as a second one (the JSBSim Aerosonde: the rudder named after every large
aileron fault). These tests hold the design-model part of that, on the Aerosonde's trim
linearisation at 100 Hz (no flight)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import config
from ftc_service.core import Core, isolation
from ftc_service.core.design import design, glr_signatures


@pytest.fixture(scope="module")
def kalman():
    from aerosonde.linearise import airframe_config
    cfg = airframe_config(config.load(), "aerosonde").cfg
    cfg = dataclasses.replace(cfg, isolation=dataclasses.replace(cfg.isolation,
                                                                 second_fault=True))
    d = design(cfg, 100.0)
    assert d.cfg.observer.residual == "kalman"
    core = Core(d, 1, backend="numpy")
    psi, _ = glr_signatures(d.obs.F(d.obs_A_d, d.obs_C), d.obs.H, d.obs_B_d,
                            core._sec_settle + core._sec_len + 1)
    return d, core, psi.transpose(0, 2, 1)


def test_watch_direction_is_blind_to_a_held_first_fault(kalman):
    """A step of the surface limit on the first surface, from ``second_settle_s`` after its
    onset, moves the watch's GLR by < 1 (its threshold 2 ln(1 / alpha) = 41.4); the plain
    projection leaked > 40 for the aileron (a spurious rudder)."""
    d, core, sig = kalman
    h = core._sec_h
    assert core._sec_settle == round(d.cfg.isolation.second_settle_s * d.rate_hz) > 0
    leaks = []
    for j in (0, 1):
        lim = float(d.model.limit_rad[j])
        new = isolation.second_leak(core._sec_a[j], sig, j, core._sec_settle, core._sec_len, lim)
        plain = isolation.second_direction(d.isolation, j)[0]
        old = isolation.second_leak(plain, sig, j, core._sec_settle, core._sec_len, lim)
        leaks.append((new, old))
        assert new < 1.0, (j, new, h)
    assert leaks[0][1] > h, leaks


@pytest.mark.parametrize("j", (0, 1))
def test_watch_still_finds_the_other_surface(kalman, j):
    """A 0.1 rad step on the other surface crosses the threshold within 20 samples of its
    onset (design model, no noise: its mean GLR)."""
    d, core, sig = kalman
    a = core._sec_a[j]
    o = 1 - j
    lam = [float((0.1 * (sig[:n, :, o] @ a).sum()) ** 2 / n) for n in range(1, 21)]
    assert max(lam) > core._sec_h, lam
    assert math.isclose(float(a @ a), 1.0)      # unit long-run variance (Sigma = I, lag = 0)


def _left_ea_q_inc(d):
    """H Q_u H': the left-EA increments' covariance from ``[robust] process_psd``."""
    from ftc_service.core import robust
    Q_u = robust.process_cov(d.model.A, d.cfg.robust.process_psd, d.model.T_s)
    return d.obs.H @ Q_u @ d.obs.H.T


def test_left_ea_watch_is_the_exact_projection():
    """The left-EA residual is directional: the watch keeps an exact projection (a' g_j = 0,
    no settle), weighted by the increments' covariance with ``[robust] process_psd``'s white
    process noise (H Q_u H') and scaled to unit long-run variance under it."""
    cfg = config.load(overrides={"isolation": {"second_fault": True}})
    d = design(cfg, 100.0)
    core = Core(d, 1, backend="numpy")
    assert core._sec_settle == 0
    q = _left_ea_q_inc(d)
    ip = d.isolation
    for j in (0, 1):
        a = isolation.second_direction(ip, j, Q_inc=q)[0]
        assert np.array_equal(core._sec_a[j], a)
        assert abs(float(a @ ip.G[:, j])) < 1e-9 * np.linalg.norm(a) \
            * np.linalg.norm(ip.G[:, j])
        assert math.isclose(float(a @ (ip.Sigma + q + ip.lag) @ a), 1.0, rel_tol=1e-12)
        # a 0.1 rad step of the other surface: its mean GLR crosses the threshold in 5 samples
        n, lag = 5, float(a @ ip.lag @ a)
        assert (n * 0.1 * float(a @ ip.G[:, 1 - j])) ** 2 / (n - lag) > core._sec_h


def test_left_ea_watch_expects_the_unmodelled_gusts():
    """Why the process noise is in the watch's scale: linear-gust's gusts outside span(E)
    (``aerosonde.dispersion.GUSTS`` side 1e-3, roll 2e-4, held per period) add
    a' H Q_g H' to the long-run variance of a' rho. Against the sensor-noise-only direction
    (unit variance without them) that is over 10x (aileron first) and 30x (rudder first): the
    watch named a second surface after most single faults on linear-gust. With
    ``[robust] process_psd`` in the scale the gusts' share is about what it expects of
    process noise."""
    import scipy.linalg

    from aerosonde.dispersion import gust_matrix
    from ftc_service.evaluation import robustness as rb
    cfg = config.load(overrides={"isolation": {"second_fault": True}})
    d = design(cfg, 100.0)
    case = [c for c in rb.CASES if c.name == "linear-gust"][0]
    names = [g for g, _ in case.gusts]
    G = gust_matrix(d.model.A, names)
    T = d.model.T_s
    n = d.model.n
    M = np.zeros((n + G.shape[1],) * 2)
    M[:n, :n], M[:n, n:] = d.model.A, G
    Gd = scipy.linalg.expm(M * T)[:n, n:]
    Q_g = Gd @ np.diag([p / T for _, p in case.gusts]) @ Gd.T
    H = d.obs.H
    q = _left_ea_q_inc(d)
    for j, old_min in ((0, 10.0), (1, 30.0)):
        plain = isolation.second_direction(d.isolation, j)[0]
        a = isolation.second_direction(d.isolation, j, Q_inc=q)[0]
        assert float(plain @ H @ Q_g @ H.T @ plain) > old_min
        # the gusts' share of the new direction's unit long-run variance: about the share the
        # scale expects of process noise (a' H Q_u H' a < 1)
        assert float(a @ H @ Q_g @ H.T @ a) < 1.1 * float(a @ q @ a) < 1.1


@pytest.mark.slow
def test_jsbsim_pairs_fly_the_pair_model_and_hold_the_bank():
    """The second-surface watch and the pair's bank model (``[isolation] second_fault``,
    ``aileron_rudder_bias`` in ``[mmst] models``) on the JSBSim Aerosonde in calm air
    (``ftc-eval robustness``'s pair rows, PAIR_FAULTS, 2 runs each, their seeds): every run
    either names both surfaces and ends flying the pair's model (MMST after the second
    isolation) with |phi| <= PHI_LIMIT_DEG (10 deg) from the first onset to 5 s after it, or
    is called unrecoverable (the 0.3 rad aileron step can be: then the watch stops); the two
    0.1 rad pairs are never unrecoverable. Measured (``ftc-eval --config FILE robustness
    --quick --rates 100 --case aerosonde-calm``, FILE both on, 4 runs): pair model at the end
    100 / 100 / 75 %, max |phi| 7.8 deg."""
    from aerosonde.linearise import airframe_config
    from ftc_service.evaluation import robustness as rb
    cfg = config.load(overrides={"isolation": {"second_fault": True},
                                 "mmst": {"models": list(config.MODEL_NAMES)}})
    assert "aileron_rudder_bias" in cfg.mmst.models
    ci = [i for i, c in enumerate(rb.CASES) if c.name == "aerosonde-calm"][0]
    case = rb.CASES[ci]
    runs = 2
    su = rb.CaseSetup(airframe_config(cfg, case.airframe).cfg)
    pa = rb._chunk_pairs(su, case, 100.0, runs, rb._seed(0, ci, 0, 3, 0),
                         rb._draw_seed(0, ci, 3, 0))
    end = np.asarray(pa["both_end"], bool)
    pair = np.asarray(pa["pair_model_end"], bool)
    unrec = np.asarray(pa["unrecoverable"], bool)
    phi = np.degrees(np.asarray(pa["phi_max"], float))
    for k, spec in enumerate(rb.PAIR_FAULTS):
        for i in range(k * runs, (k + 1) * runs):
            row = (spec, bool(end[i]), bool(pair[i]), bool(unrec[i]), float(phi[i]))
            if k < 2:
                assert not unrec[i], row
            if not unrec[i]:
                assert end[i] and pair[i], row
                assert phi[i] <= rb.PHI_LIMIT_DEG, row
    summ = rb._pairs_summary(runs, pa)
    assert [s["scenario"] for s in summ] == list(rb.PAIR_FAULTS)


def test_the_watch_and_the_pair_model_are_on_by_default():
    """Issue 14's pairs are the default behaviour: the second-surface watch is on and the
    pair's bank model is in the default bank of both residuals' designs (left-EA: the thesis
    airframe; Kalman: the JSBSim Aerosonde)."""
    from aerosonde.linearise import airframe_config
    cfg = config.load()
    assert cfg.isolation.second_fault and "aileron_rudder_bias" in cfg.mmst.models
    for c in (cfg, airframe_config(cfg, "aerosonde").cfg):
        d = design(c, 100.0)
        assert [b.kind for b in d.bank].count("pair") == 1, d.model_names
