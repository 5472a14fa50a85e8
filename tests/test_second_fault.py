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


def test_left_ea_watch_is_the_exact_projection():
    """The left-EA residual is directional: the watch keeps the exact projection, no settle."""
    cfg = config.load(overrides={"isolation": {"second_fault": True}})
    d = design(cfg, 100.0)
    core = Core(d, 1, backend="numpy")
    assert core._sec_settle == 0
    for j in (0, 1):
        a = isolation.second_direction(d.isolation, j)[0]
        assert np.array_equal(core._sec_a[j], a)
        assert abs(float(a @ d.isolation.G[:, j])) < 1e-9 * np.linalg.norm(a) \
            * np.linalg.norm(d.isolation.G[:, j])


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
