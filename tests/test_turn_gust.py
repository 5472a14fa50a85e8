"""The JSBSim designs' yaw gust sized for a banked turn (``aerosonde.linearise.turn_yaw_gust``,
``[tracking] turn_gust_bank_rad``): banked by phi, a body's yaw axis feels sin(phi) of
JSBSim's horizontal rotary gust, so the design's yaw gust grows by sin^2(bank) q_p -- folded
into the low-pass yaw gust (``[disturbance] rotary_gusts = "lowpass"``) or a column of its own
(``"rate"``); 0 is the level design, bit for bit."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg

import config
from aerosonde.linearise import airframe_config, dryden_psd, turn_yaw_gust
from ftc_service.core import observer
from ftc_service.core.design import design

SPAN_M = 2.8956                        # the Aerosonde's 9.5 ft (its JSBSim file)
BANK = math.radians(30.0)


def _cfg(bank_rad: float, rotary: str = "lowpass") -> config.Config:
    c = config.load()
    return c.replace(tracking=dataclasses.replace(c.tracking, turn_gust_bank_rad=bank_rad),
                     disturbance=dataclasses.replace(c.disturbance, rotary_gusts=rotary))


def test_turn_yaw_gust_is_sin_squared_of_the_bank_times_the_roll_gust():
    q_p = dryden_psd("moderate", 23.0, 100.0, SPAN_M)[1]
    assert turn_yaw_gust(q_p, 0.0) == 0.0
    assert turn_yaw_gust(q_p, BANK) == pytest.approx(0.25 * q_p, rel=1e-12)
    assert turn_yaw_gust(q_p, math.radians(45.0)) == pytest.approx(0.5 * q_p, rel=1e-12)
    assert turn_yaw_gust(0.0, BANK) == 0.0
    grows = [turn_yaw_gust(q_p, math.radians(d)) for d in (0, 10, 20, 30, 40, 60, 80)]
    assert np.all(np.diff(grows) > 0), grows


def test_the_bank_is_a_config_key_and_out_of_range_is_refused():
    assert config.load().tracking.turn_gust_bank_rad == config.TrackingConfig().turn_gust_bank_rad
    c = config.load(overrides={"tracking": {"turn_gust_bank_rad": 0.5236}})
    assert c.tracking.turn_gust_bank_rad == 0.5236
    for bad in (-0.1, math.pi / 2, 2.0, float("nan")):
        with pytest.raises(config.ConfigError, match="turn_gust_bank_rad"):
            config.load(overrides={"tracking": {"turn_gust_bank_rad": bad}})


@pytest.mark.parametrize("rotary", ["lowpass", "rate"])
def test_bank_zero_is_the_level_design(rotary):
    """turn_gust_bank_rad = 0: the level design's gust model -- lowpass: dryden_psd's three
    columns as they are; rate: rate_gusts' with the roll gust's low-passed part, no more."""
    d = airframe_config(_cfg(0.0, rotary), "aerosonde").cfg.disturbance
    m = airframe_config(_cfg(0.0, rotary), "aerosonde").model
    assert m is not None
    low = dryden_psd("moderate", m.trim.airspeed_m_s, m.trim.altitude_m, SPAN_M)
    psd = d.presets["moderate"].psd
    if rotary == "lowpass":
        assert psd == pytest.approx(low, rel=1e-3) and len(psd) == 3
        assert len(d.bandwidth_rad_s) == 3
    else:
        assert len(psd) == 4 and len(d.bandwidth_rad_s) == 4 and len(d.highpass_rad_s) == 4


@pytest.mark.parametrize("rotary", ["lowpass", "rate"])
def test_the_yaw_gust_grows_with_the_bank_as_specified(rotary):
    """The design's extra yaw gust intensity is sin^2(bank) q_p in every preset, in the yaw
    gust's direction of E, everything else as in the level design."""
    ac = airframe_config(_cfg(0.0, rotary), "aerosonde")
    assert ac.model is not None
    lvl, tp = ac.cfg, ac.model.trim
    E_l = np.asarray(lvl.model.E)
    for deg in (15.0, 30.0, 45.0):
        bank = math.radians(deg)
        c = airframe_config(_cfg(bank, rotary), "aerosonde").cfg
        E = np.asarray(c.model.E)
        assert c.model.A == lvl.model.A and c.model.B == lvl.model.B
        for name in ("light", "moderate", "severe", "default"):
            p_l = lvl.disturbance.presets[name].psd
            p = c.disturbance.presets[name].psd
            q_p = dryden_psd("moderate" if name == "default" else name, tp.airspeed_m_s,
                             tp.altitude_m, SPAN_M)[1]          # the low-pass roll gust's
            extra = turn_yaw_gust(q_p, bank)
            assert extra > 0
            if rotary == "lowpass":
                np.testing.assert_array_equal(E, E_l)
                assert p[:2] == p_l[:2]
                assert p[2] == pytest.approx(p_l[2] + extra, rel=1e-3)
                assert c.disturbance.bandwidth_rad_s == lvl.disturbance.bandwidth_rad_s
            else:
                # its own column: E's yaw gust direction, low-pass at the roll gust's corner
                np.testing.assert_array_equal(E[:, :-1], E_l)
                np.testing.assert_array_equal(E[:, -1], E_l[:, 2])
                assert p[:-1] == p_l
                assert p[-1] == pytest.approx(extra, rel=1e-3)
                bw, hp = c.disturbance.bandwidth_rad_s, c.disturbance.highpass_rad_s
                assert bw[:-1] == lvl.disturbance.bandwidth_rad_s and bw[-1] == bw[1]
                assert hp[:-1] == lvl.disturbance.highpass_rad_s and hp[-1] == 0.0


def _innovation_cov(filt, truth_cfg) -> np.ndarray:
    """Steady-state covariance of ``filt``'s whitened innovations when the plant is
    ``truth_cfg``'s augmented design model (same plant, its gusts): the joint system
    [x_t; xhat]' = [[A_t, 0], [L C_t, A_f - L C_f]] [x_t; xhat] + [w; L v] by a discrete
    Lyapunov equation, e = C_t x_t - C_f xhat + v."""
    t = design(truth_cfg, 100.0)
    n = t.model.n
    c = truth_cfg.disturbance
    A_t, _, Q_t, _ = observer.augment_gusts(t.model.A, t.model.B, t.model.E, c.psd,
                                            c.bandwidth_rad_s, truth_cfg.robust.process_psd,
                                            t.model.T_s, c.highpass_rad_s)
    A_t[:n, :n] = t.model.A_d
    C_t = t.obs_C
    A_f, C_f, L, W = filt.obs_A_d, filt.obs_C, filt.obs.L, filt.obs.W
    R = filt.model.R
    nt, nf = A_t.shape[0], A_f.shape[0]
    M = np.block([[A_t, np.zeros((nt, nf))], [L @ C_t, A_f - L @ C_f]])
    Qz = scipy.linalg.block_diag(Q_t, L @ R @ L.T)
    P = scipy.linalg.solve_discrete_lyapunov(M, Qz)
    G = np.hstack([C_t, -C_f])
    return W @ (G @ P @ G.T + R) @ W.T


@pytest.mark.parametrize("rotary", ["lowpass", "rate"])
def test_the_level_design_underpredicts_a_banked_yaw_gust_the_turn_design_does_not(rotary):
    """Flown in the gusts a 30 deg bank adds (the turn design's model taken as the plant), the
    level design's whitened yaw-rate innovation has variance > 1 (what raised the rudder GLR's
    false alarms in turns); the turn design's is 1 there, and <= 1 in level flight's gusts (it
    expects more than it gets: the delay it costs)."""
    level_c = airframe_config(_cfg(0.0, rotary), "aerosonde").cfg
    turn_c = airframe_config(_cfg(BANK, rotary), "aerosonde").cfg
    level, turn = design(level_c, 100.0), design(turn_c, 100.0)
    r = 2                                           # y = [beta, p, r, phi, psi]
    v_lt = _innovation_cov(level, turn_c)[r, r]
    v_tt = _innovation_cov(turn, turn_c)[r, r]
    v_tl = _innovation_cov(turn, level_c)[r, r]
    v_ll = _innovation_cov(level, level_c)[r, r]
    assert v_ll == pytest.approx(1.0, abs=1e-3) and v_tt == pytest.approx(1.0, abs=1e-3)
    assert v_lt > 1.02, v_lt
    assert v_tl < 1.0, v_tl


def test_a_robustness_case_flies_along_the_wind():
    """``aerosonde-moderate-headwind``: ``aerosonde-moderate``'s turbulence with the 5 m/s wind
    along the heading the rows hold (north, into it) instead of across it; appended last, so
    every other case keeps its index and so its seeds."""
    from ftc_service.evaluation import robustness as rb
    cases = {c.name: c for c in rb.CASES}
    head, across = cases["aerosonde-moderate-headwind"], cases["aerosonde-moderate"]
    assert rb.CASES[-1] is head and not head.profile and head.dispersion == 0.0
    assert head.turbulence == across.turbulence == "moderate"
    assert head.wind[1] == 0.0 and head.wind[0] < 0.0             # from the north
    assert across.wind[0] == 0.0 and np.hypot(*head.wind) == np.hypot(*across.wind)
    assert [c.name for c in rb.CASES[:9]][-2:] == ["aerosonde-turns-calm",
                                                   "aerosonde-turns-moderate"]
