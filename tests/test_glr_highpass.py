"""The GLR's input less its slow mean (``[sprt] glr_highpass_s``, ``design.glr_highpass``,
``engine.Core._glr``): a slow yaw-rate innovation bias (the dispersed JSBSim Aerosonde's model
error, README "Plants that are not the model") that raises the GLR today does not with it, and
the 0.05 rad aileron step is still found, named aileron; its signature is the filtered
response the GLR reads. Innovation sequences replayed into the numpy reference's GLR (the
kernel steps as the reference: tests/test_kernel.py ``highpass``); noise-free, so
deterministic."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from glrtools import feed as _feed
from glrtools import held_step

import config
from aerosonde.linearise import airframe_config
from ftc_service.core import Core
from ftc_service.core.design import design

RATE = 100.0
ONSET = 300                      # samples (3 s)
SAMPLES = 800                    # 8 s
R_HP = (0.0, 0.0, 2.0, 0.0, 0.0)  # a 2 s mean off the yaw-rate innovation


@pytest.fixture(scope="module")
def base(cfg):
    return airframe_config(cfg, "aerosonde").cfg


def _design(base, hp):
    return design(base.replace(sprt=dataclasses.replace(base.sprt, glr_highpass_s=tuple(hp))),
                  RATE)


def _slow_r_bias(sigma=1.0, rise_s=3.0):
    """An r-innovation bias rising to ``sigma`` over ``rise_s`` s, then held (the model error
    of a dispersed plant builds with the gust-driven sideslip, not at once)."""
    eta = np.zeros((SAMPLES, 5))
    eta[:, 2] = sigma * np.minimum(1.0, np.arange(SAMPLES) / (rise_s * RATE))
    return eta


def _aileron_step(base, a=0.05):
    """The normalised innovations of an aileron step of ``a`` rad from ONSET on (the design
    model's response, ``Design.glr_psi`` without the filter, held at its last value)."""
    psi = np.asarray(_design(base, (0.0,)).glr_psi)[:, 0]                    # (N, p)
    return held_step(psi, a, ONSET, SAMPLES)


def test_slow_r_bias_alarms_today_and_not_with_the_highpass(base):
    first, surf, _ = _feed(_design(base, (0.0,)), _slow_r_bias())
    assert 0 <= first < SAMPLES and surf == 0          # today: an aileron alarm (~3 s)
    first, _, core = _feed(_design(base, R_HP), _slow_r_bias())
    assert first == -1
    # the mean follows the bias (1 sigma for 5 s: 1 - exp(-2.5) of it and a ramp's lag)
    assert 0.7 < core.glr_mean[0, 2] < 1.0
    assert np.all(core.glr_mean[0, [0, 1, 3, 4]] == 0.0)


def test_aileron_step_still_found_and_named(base):
    d = _design(base, R_HP)
    for eta in (_aileron_step(base), _aileron_step(base) + _slow_r_bias()):
        first, surf, _ = _feed(d, eta)
        assert ONSET <= first < ONSET + int(RATE)       # within 1 s (640 ms without the bias)
        assert surf == 0


def test_signature_is_the_filtered_response(base):
    """A step's matched-filter sum over the candidate opened at its onset is a den_hp(age):
    the GLR reads a^2 den_hp / 2, the filtered signature and the filter agree."""
    d = _design(base, R_HP)
    assert d.glr_hp is not None and d.glr_den is not None and d.glr_stride == 1
    a = 0.05
    core = Core(d, 1, backend="numpy")
    eta = _aileron_step(base, a)
    run, seed = np.ones(1, bool), np.zeros(1, bool)
    G = core.glr_age.shape[1]
    for t in range(ONSET + 60):
        core._glr(eta[None, t], run, seed)
        if t >= ONSET:
            slot = ONSET % G
            age = t - ONSET
            assert core.glr_age[0, slot] == age + 1
            np.testing.assert_allclose(core.glr_num[0, slot, 0], a * d.glr_den[age, 0],
                                       rtol=1e-9)


def test_off_by_default_and_bad_values_refused(base):
    assert base.sprt.glr_highpass_s == (0.0,)
    assert design(base, RATE).glr_hp is None
    d = _design(base, (2.0,))
    assert d.glr_hp is not None
    np.testing.assert_allclose(d.glr_hp, -np.expm1(-0.01 / 2.0), rtol=1e-15)
    for bad in ([-1.0], [float("inf")], [], [0.0, 5000.0]):
        with pytest.raises(config.ConfigError, match="glr_highpass_s"):
            config.load_dict({"sprt": {"glr_highpass_s": bad}})
    with pytest.raises(config.ConfigError, match="glr_highpass_s"):
        _design(base, (1.0, 2.0))
