"""Rate gusts in the Kalman residual's turbulence model (``[disturbance] highpass_rad_s``,
``observer.augment_gusts``) and the JSBSim airframes' roll and yaw gusts modelled as such
(``aerosonde.linearise.rate_gusts``)."""
from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg
import scipy.signal

import config
from ftc_service.core import observer
from ftc_service.core.design import design, glr_signatures
from ftc_service.core.model import discretise


def _independent_rate_gust_model(model, psd, w, h, process_psd):
    """The same turbulence model realised independently: column 0 white, column 1 the filter
    sqrt(psd_1) w s / ((s + h) (s + w)) in scipy's controllable canonical form, unit white
    noise; sampled by Van Loan's formula (written out here)."""
    A, B, E, T = model.A, model.B, model.E, model.T_s
    n = A.shape[0]
    Af, Bf, Cf, _ = scipy.signal.tf2ss([np.sqrt(psd[1]) * w, 0.0], np.polymul([1.0, h], [1.0, w]))
    nf = Af.shape[0]
    Aa = np.zeros((n + nf, n + nf))
    Aa[:n, :n] = A
    Aa[:n, n:] = np.outer(E[:, 1], Cf[0])
    Aa[n:, n:] = Af
    Qc = np.zeros_like(Aa)
    Qc[:n, :n] = psd[0] * np.outer(E[:, 0], E[:, 0]) + np.diag(process_psd)
    Qc[n:, n:] = Bf @ Bf.T
    N = n + nf
    V = scipy.linalg.expm(np.block([[-Aa, Qc], [np.zeros((N, N)), Aa.T]]) * T)
    Ad = V[N:, N:].T
    Qd = Ad @ V[:N, N:]
    M = np.zeros((N + 2, N + 2))
    M[:N, :N] = Aa
    M[:n, N:] = B
    Bd = scipy.linalg.expm(M * T)[:N, N:]
    return Ad, Bd, 0.5 * (Qd + Qd.T)


def test_rate_gust_is_the_band_pass_filter_it_claims():
    """augment_gusts' two-state rate gust (column 1: high-pass h, low-pass w) and an
    independent realisation of psd^(1/2) w s / ((s + h)(s + w)) give the same Kalman
    predictor as seen from the outputs: the same innovation weighting W = S^(-1/2) and the
    same fault signatures (both basis-free), to round-off."""
    cfg = config.load()
    model = discretise(cfg, 100.0)
    psd, w, h = np.array([2e-6, 3e-4]), 5.0, 0.4
    pp = np.array([0.0, 0.0, 0.0, 1e-4, 1e-5])
    Ad, Bd, Qd, M = observer.augment_gusts(model.A, model.B, model.E, psd, [0.0, w], pp,
                                           model.T_s, highpass_rad_s=[0.0, h])
    assert Ad.shape == (model.n + 2, model.n + 2) and M.shape == (model.n + 2, model.n)
    Ad2, Bd2, Qd2 = _independent_rate_gust_model(model, psd, w, h, pp)
    C = np.hstack([model.C, np.zeros((model.m, 2))])
    o1 = observer.kalman_design(Ad, C, Qd, model.R)
    o2 = observer.kalman_design(Ad2, C, Qd2, model.R)
    np.testing.assert_allclose(o1.W, o2.W, rtol=1e-8, atol=1e-8 * np.abs(o1.W).max())
    s1, d1 = glr_signatures(Ad - o1.L @ C, o1.H, Bd, 200, ("step", "ramp"))
    s2, d2 = glr_signatures(Ad2 - o2.L @ C, o2.H, Bd2, 200, ("step", "ramp"))
    np.testing.assert_allclose(d1, d2, rtol=1e-7)
    np.testing.assert_allclose(s1, s2, rtol=1e-7, atol=1e-7 * np.abs(s1).max())


def test_highpass_zero_is_the_low_pass_gust_unchanged():
    """highpass_rad_s = 0 (or none) keeps the one-state low-pass gust: the same matrices."""
    cfg = config.load()
    m = discretise(cfg, 100.0)
    args = (m.A, m.B, m.E, [2e-6, 3e-4], [0.0, 5.0], [0.0, 0.0, 0.0, 1e-4, 1e-5], m.T_s)
    a = observer.augment_gusts(*args)
    b = observer.augment_gusts(*args, highpass_rad_s=[0.0, 0.0])
    assert a[0].shape == (m.n + 1, m.n + 1)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)


def _crossings(cfg, rate_hz=100.0):
    """The design's own mean GLR a^2 den(t) / 2 (``Design.glr_den``) of a 0.05 rad aileron
    step and a 0.05 rad/s aileron ramp: the first time (s) each exceeds the threshold."""
    d = design(cfg, rate_hz)
    assert d.glr_den is not None
    T = 1.0 / rate_hz
    lam = 0.5 * np.array([0.05, 0.05 * T]) ** 2 * d.glr_den[:, [0, 2]]
    h = np.asarray(d.glr_nats, float).reshape(-1)       # one threshold, or one per signature
    hit = lam > (h[[0, 2]] if h.size > 1 else h)
    assert hit.any(axis=0).all(), "not reached within the window"
    return T * (1 + np.argmax(hit, axis=0))


def test_jsbsim_rotary_gusts_as_rates_shorten_the_designs_own_delays():
    """The JSBSim design with the roll and yaw gusts as rate gusts (what JSBSim flies across
    the wind, ``aerosonde.linearise.rate_gusts``; ``[disturbance] rotary_gusts = "rate"``, not
    the default: more false alarms on the dispersed plant, README): its own mean-GLR crossing
    for a 0.05 rad aileron step and a 0.05 rad/s drift in
    moderate turbulence is shorter than the same design's with the rotary gusts as low-passed
    white noise (``rotary_gusts = "lowpass"``, ``dryden_psd``), which explains a slow drift as
    a roll gust; with no turbulence both are the calm design (the same crossings)."""
    from aerosonde.linearise import airframe_config
    cfg = config.load()
    assert cfg.disturbance.rotary_gusts == "lowpass"          # the default
    base = cfg.replace(disturbance=dataclasses.replace(cfg.disturbance, rotary_gusts="rate"))
    low_base = cfg
    new = airframe_config(base, "aerosonde").cfg
    old = airframe_config(low_base, "aerosonde").cfg
    hp = new.disturbance.highpass_rad_s
    assert hp[0] == 0.0 and hp[1] > 0 and hp[2] > 0 and old.disturbance.highpass_rad_s == ()
    for lvl, shorter in (("moderate", True), ("none", False)):
        s_new, s_old = (_crossings(c.replace(
            disturbance=dataclasses.replace(c.disturbance, preset=lvl),
            sprt=dataclasses.replace(c.sprt, glr_window_s=3.0))) for c in (new, old))
        if shorter:
            assert (s_new < s_old).all(), (lvl, s_new, s_old)
        else:
            np.testing.assert_allclose(s_new, s_old)
