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
