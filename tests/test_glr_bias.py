"""The GLR's onset gate (``[sprt] glr_bias_shapes``, ``glr_bias_nats``, ``design.glr_bias``,
``engine.Core._glr``): a bias held along the aileron step's own steady innovation direction
(p and r in the step's ratio, without its onset transient: the model error of the JSBSim
Aerosonde that raised 10 of the 11 no-fault alarms of the 10 h set, README "Plants that are not
the model") raises the step GLR today and not with the gate, and the 0.05 rad aileron step
(its first innovation 4 sigma on p) is still found within a second and named aileron.
Innovation sequences replayed into the numpy reference's GLR (the kernel steps as the
reference: tests/test_kernel.py ``bias``); noise-free, so deterministic."""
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


@pytest.fixture(scope="module")
def base(cfg):
    b = airframe_config(cfg, "aerosonde").cfg
    return b.replace(sprt=dataclasses.replace(b.sprt, glr_shapes=("step",)))


def _design(base, shapes=(), nats=0.0):
    return design(base.replace(sprt=dataclasses.replace(base.sprt, glr_bias_shapes=shapes,
                                                        glr_bias_nats=nats)), RATE)


def _steady(base):
    """The aileron step's innovation response per rad at the end of the window (N, p)."""
    return np.asarray(_design(base).glr_psi)[-1, 0]


def _bias(base, a=0.08):
    """From ONSET on, the innovations an aileron step of ``a`` rad leaves once settled (0.31
    sigma on p, 0.49 on r per 0.05 rad), held, with no onset transient."""
    eta = np.zeros((SAMPLES, 5))
    eta[ONSET:] = a * _steady(base)
    return eta


def _aileron_step(base, a=0.05):
    """The normalised innovations of an aileron step of ``a`` rad from ONSET on (the design
    model's response, held at its last value)."""
    psi = np.asarray(_design(base).glr_psi)[:, 0]                             # (N, p)
    return held_step(psi, a, ONSET, SAMPLES)


def test_held_bias_alarms_today_and_not_with_the_gate(base):
    first, surf, _ = _feed(_design(base), _bias(base))
    assert ONSET <= first < ONSET + 2 * int(RATE) and surf == 0    # today: an aileron alarm
    for nats in (0.0, 2.0):
        first, _, core = _feed(_design(base, ("step",), nats), _bias(base))
        assert first == -1
        assert np.abs(core.glr_bsum).max() > 0.0


def test_aileron_step_still_found_and_named(base):
    today, _, _ = _feed(_design(base), _aileron_step(base))
    for nats in (0.0, 2.0):
        first, surf, _ = _feed(_design(base, ("step",), nats), _aileron_step(base))
        assert first == today and surf == 0        # noise-free: the same sample (~500 ms)
    assert ONSET <= today < ONSET + int(RATE)


def test_bias_sum_is_what_the_gate_reads(base):
    """The candidate opened at the bias's onset sums b' eta: (age) |a psi_end| after age
    samples of a bias a psi_end (b = psi_end / |psi_end|)."""
    d = _design(base, ("step",))
    assert d.glr_bias is not None and d.glr_stride == 1
    np.testing.assert_allclose(np.linalg.norm(d.glr_bias, axis=1), 1.0, rtol=1e-12)
    a = 0.06
    core = Core(d, 1, backend="numpy")
    eta = _bias(base, a)
    run, seed = np.ones(1, bool), np.zeros(1, bool)
    G = core.glr_age.shape[1]
    level = a * np.linalg.norm(_steady(base))
    for t in range(ONSET + 60):
        core._glr(eta[None, t], run, seed)
        if t >= ONSET:
            np.testing.assert_allclose(core.glr_bsum[0, ONSET % G, 0],
                                       (t - ONSET + 1) * level, rtol=1e-9)


def test_off_by_default_and_bad_values_refused(base, cfg):
    assert cfg.sprt.glr_bias_shapes == () and _design(base).glr_bias is None
    for key, bad in (("glr_bias_shapes", ["jump"]), ("glr_bias_shapes", ["step", "step"]),
                     ("glr_bias_nats", 51.0), ("glr_bias_nats", float("nan"))):
        with pytest.raises(config.ConfigError, match=key):
            config.load_dict({"sprt": {key: bad}})
    with pytest.raises(config.ConfigError, match="glr_bias_shapes"):
        config.load_dict({"sprt": {"glr_shapes": ["step"], "glr_bias_shapes": ["ramp"]}})
