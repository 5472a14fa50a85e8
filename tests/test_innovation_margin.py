"""``[sprt] innovation_margin``: the Kalman residual's tests read eta / margin (design level)."""
import numpy as np
import pytest

import config
from ftc_service.core import Core
from ftc_service.core.design import design

KALMAN = {"observer": {"residual": "kalman"}, "disturbance": {"bandwidth_rad_s": [0.0, 5.0]},
          "robust": {"uncertainty": 0.0, "bound_gain": 0.0,
                     "process_psd": [0.0, 0.0, 0.0, 1e-4, 1e-5]}}
MARGIN = [1.0, 1.1, 1.3, 1.0, 1.05]


def _cfg(margin=None):
    sp = {} if margin is None else {"sprt": {"innovation_margin": margin}}
    return config.load_dict({**KALMAN, **sp})


def test_margin_scales_the_tested_innovation_only():
    """Same measurements into a core with and without the margin: the residual (what the
    isolation reads) is the same, the innovation the tests read is it over the margin (the
    nominal LQG held, so a declaration does not change the commands)."""
    d0, d1 = design(_cfg(), 100.0), design(_cfg(MARGIN), 100.0)
    assert np.allclose(d1.whitening.rm, np.square(MARGIN))
    c0 = Core(d0, 4, reconfigure=False, backend="numpy")
    c1 = Core(d1, 4, reconfigure=False, backend="numpy")
    rng = np.random.default_rng(1)
    std = np.asarray(d0.cfg.sensor_noise.std, float)
    for _ in range(50):
        y = rng.standard_normal((4, d0.model.m)) * std
        r0, r1 = c0.step(y), c1.step(y)
        np.testing.assert_allclose(r1.residual, r0.residual, rtol=0, atol=1e-12)
        np.testing.assert_allclose(r1.innovation * MARGIN, r0.innovation, rtol=0, atol=1e-12)


def test_margin_one_value_every_channel_and_bad_values_refused():
    d = design(_cfg([1.2]), 100.0)
    assert np.allclose(d.whitening.rm, 1.44)
    with pytest.raises(config.ConfigError, match="innovation_margin"):
        design(_cfg([1.0, 1.2]), 100.0)
    with pytest.raises(config.ConfigError, match="innovation_margin"):
        _cfg([0.9])
