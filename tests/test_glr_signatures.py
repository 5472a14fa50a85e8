"""The GLR's fault signatures on the Kalman residual (``design.glr_signatures``): each shape's
table is the predictor error's response to that fault, simulated here sample by sample through
e_(k+1) = F e_k + B_o f_k (F = A_o - L C_o), and the kind each shape names at declaration."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import config
from aerosonde.linearise import airframe_config
from ftc_service.core import KINDS
from ftc_service.core.design import GLR_SHAPE_KINDS, design, glr_signatures


@pytest.fixture(scope="module")
def d100(cfg):
    return design(airframe_config(cfg, "aerosonde").cfg, 100.0)


def _simulate(d, f: np.ndarray, j: int) -> np.ndarray:
    """Normalised innovations (len(f), p) of the fault f_i over the i-th period on surface j."""
    F = d.obs_A_d - d.obs.L @ d.obs_C
    e = np.zeros(F.shape[0])
    out = []
    for fi in f:
        e = F @ e + d.obs_B_d[:, j] * fi
        out.append(d.obs.H @ e)
    return np.array(out)


def test_step_and_ramp_tables_are_the_responses_to_those_faults(d100):
    d = d100
    assert d.cfg.sprt.glr_shapes == ("step", "ramp")
    psi, den = d.glr_psi, d.glr_den
    assert psi is not None and den is not None and psi.shape[1] == 4
    assert d.glr_kind is not None
    n = psi.shape[0]
    i = np.arange(n)
    for j in (0, 1):
        np.testing.assert_allclose(psi[:, j], _simulate(d, np.ones(n), j), rtol=1e-9, atol=1e-9)
        # a ramp of unit rate per period: its mean over the i-th period is i + 1/2
        np.testing.assert_allclose(psi[:, 2 + j], _simulate(d, i + 0.5, j), rtol=1e-9,
                                   atol=1e-9)
    np.testing.assert_allclose(den, np.cumsum((psi ** 2).sum(axis=2), axis=0), rtol=1e-12)
    assert [KINDS[k] for k in d.glr_kind] == ["abrupt", "abrupt", "incipient", "incipient"]


def test_shapes_are_configurable_and_checked(cfg):
    base = airframe_config(cfg, "aerosonde").cfg
    step = base.replace(sprt=dataclasses.replace(base.sprt, glr_shapes=("step",)))
    d = design(step, 100.0)
    assert d.glr_psi is not None and d.glr_psi.shape[1] == 2 and d.glr_kind is not None
    assert [KINDS[k] for k in d.glr_kind] == ["abrupt", "abrupt"]
    with pytest.raises(config.ConfigError, match="glr_shapes"):
        config.load_dict({"sprt": {"glr_shapes": ["step", "sine"]}})
    with pytest.raises(ValueError, match="unknown GLR shape"):
        glr_signatures(np.eye(2), np.eye(2), np.ones((2, 2)), 3, ("sine",))
    assert set(GLR_SHAPE_KINDS) == {"step", "ramp"}


def test_thresholds_per_surface_and_signature(cfg):
    """``[sprt] glr_extra_nats``: one value for every signature, two per surface (every shape),
    or one per signature, added to ``glr_nats`` (+ ln(rate / 100 Hz)); anything else refused."""
    base = airframe_config(cfg, "aerosonde").cfg

    def nats(extra, rate=100.0):
        c = base.replace(sprt=dataclasses.replace(base.sprt, glr_extra_nats=tuple(extra)))
        return design(c, rate).glr_nats

    h = base.sprt.glr_nats
    np.testing.assert_array_equal(nats([0.0]), [h] * 4)
    np.testing.assert_array_equal(nats([2.0]), [h + 2] * 4)
    np.testing.assert_array_equal(nats([0.0, 5.0]), [h, h + 5, h, h + 5])
    np.testing.assert_array_equal(nats([0.0, 1.0, 2.0, 3.0]), [h, h + 1, h + 2, h + 3])
    np.testing.assert_allclose(nats([0.0, 5.0], 1000.0), np.array([h, h + 5, h, h + 5])
                               + np.log(10.0), rtol=1e-15)
    for bad in ([0.0, 1.0, 2.0], [-1.0], [0.0, float("inf")]):
        with pytest.raises(config.ConfigError, match="glr_extra_nats"):
            config.load_dict({"sprt": {"glr_extra_nats": bad}})


@pytest.mark.parametrize("surface", [0, 1])
def test_each_signature_is_tested_against_its_own_threshold(cfg, surface):
    """A noise-free step of surface ``surface`` whose GLR reaches glr_nats + 2.5 nats by the end
    of the window alarms (naming that surface) with one threshold for all; with the rudder's
    5 nats higher (``glr_extra_nats = [0, 5]``) the rudder's step no longer alarms, the
    aileron's still does: the thresholds are applied per signature, not to the largest GLR."""
    from ftc_service.core import Core
    base = airframe_config(cfg, "aerosonde").cfg
    fired = {}
    for extra in ((0.0,), (0.0, 5.0)):
        d = design(base.replace(sprt=dataclasses.replace(base.sprt, glr_extra_nats=extra)),
                   100.0)
        assert d.glr_psi is not None and d.glr_den is not None and d.glr_stride == 1
        n = d.glr_psi.shape[0]
        amp = np.sqrt(2.0 * (d.cfg.sprt.glr_nats + 2.5) / d.glr_den[n - 1, surface])
        core = Core(d, 1, backend="numpy")      # the reference (the kernel: test_kernel)
        run, seed = np.ones(1, bool), np.zeros(1, bool)
        alarms, names = 0, set()
        for t in range(n):
            core._glr(amp * d.glr_psi[t, surface][None, :], run, seed)
            if core._glr_alarm[0]:
                alarms += 1
                names.add(int(core._glr_surface[0]))
        fired[extra] = (alarms, names)
    assert fired[(0.0,)][0] > 0 and fired[(0.0,)][1] == {surface}
    if surface == 0:
        assert fired[(0.0, 5.0)][0] > 0 and fired[(0.0, 5.0)][1] == {0}
    else:
        assert fired[(0.0, 5.0)][0] == 0
