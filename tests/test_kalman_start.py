"""``[observer] kalman_start``: the Kalman residual's time-varying start after a seed
(``observer.kalman_start``; the thesis model with the Kalman residual, no JSBSim).

The predictor is seeded from one measurement (xhat_0 = C^+ y_0, the gust states at 0); its
error is then the sensor noise through C^+ and the gusts' stationary spread, far from the
steady state's. Flown on the design's own augmented model, the first innovations of the
steady-gain predictor are too large and correlated (the heading's and roll rate's); the exact
start makes every one of them N(0, I)."""
import numpy as np
import pytest
import scipy.linalg

import config
from ftc_service.core import Core, observer
from ftc_service.core.design import design
from ftc_service.core.engine import extensions

KALMAN: dict[str, dict] = {
    "observer": {"residual": "kalman"}, "disturbance": {"bandwidth_rad_s": [0.0, 5.0]},
    "robust": {"uncertainty": 0.0, "bound_gain": 0.0,
               "process_psd": [0.0, 0.0, 0.0, 1e-4, 1e-5]},
    "sprt": {"glr_window_s": 0.0}}


def _cfg(start: str):
    return config.load_dict({**KALMAN, "observer": {"residual": "kalman",
                                                    "kalman_start": start}})


def _augmented(d):
    """(A_o, Q_o) of the design's predictor (``design._kalman``)."""
    cfg, model = d.cfg, d.model
    A_o, _, Q_o, _ = observer.augment_gusts(model.A, model.B, model.E, cfg.disturbance.psd,
                                            cfg.disturbance.bandwidth_rad_s,
                                            cfg.robust.process_psd, d.T_s,
                                            cfg.disturbance.highpass_rad_s)
    A_o[:model.n, :model.n] = model.A_d
    return A_o, Q_o


def _innovations(start: str, rows: int = 4000, samples: int = 40, seed: int = 5):
    """Innovations (samples, rows, p) of a Core flown open loop (applied input 0, reported) on
    the design's augmented model: gust states from their stationary law, any plant state."""
    d = design(_cfg(start), 100.0)
    A_o, Q_o = _augmented(d)
    n, n_o = d.model.n, A_o.shape[0]
    rng = np.random.default_rng(seed)
    Pg = scipy.linalg.solve_discrete_lyapunov(A_o[n:, n:], Q_o[n:, n:])
    x = np.zeros((rows, n_o))
    x[:, :n] = rng.standard_normal((rows, n)) * 0.05
    x[:, n:] = rng.multivariate_normal(np.zeros(n_o - n), Pg, rows)
    mu, U = np.linalg.eigh(Q_o)                  # Q_o is singular (no noise on some states)
    Lq = U * np.sqrt(np.maximum(mu, 0.0))
    std_v = np.asarray(d.cfg.sensor_noise.std, float)
    core = Core(d, rows, reconfigure=False, backend="numpy")
    zero = np.zeros((rows, 2))
    out = []
    for _ in range(samples + 1):
        y = x @ d.obs_C.T + rng.standard_normal((rows, d.model.m)) * std_v
        res = core.step(y, u_applied=zero)
        if res.tested.all():
            out.append(res.innovation.copy())
        x = x @ A_o.T + rng.standard_normal((rows, n_o)) @ Lq.T
    return d, np.array(out)


def test_key_off_on_and_refused():
    d0 = design(_cfg("steady"), 100.0)
    assert d0.start_L is None and d0.start_W is None
    d1 = design(_cfg("exact"), 100.0)
    assert d1.start_L is not None and d1.start_W is not None
    N = d1.start_L.shape[0]
    assert 1 <= N <= 10 * 100 and d1.start_W.shape == (N, d1.p, d1.model.m)
    # it ends at the steady state, and the kernel has it (no refusal)
    assert np.abs(d1.start_L[-1] - d1.obs.L).max() <= 1e-4 * np.abs(d1.obs.L).max()
    assert extensions(d1) == []
    # the left-EA residual has its own exact start (whitening): nothing to do there
    assert design(config.load_dict({"observer": {"kalman_start": "exact"}}), 100.0).start_L \
        is None
    with pytest.raises(config.ConfigError, match="observer.kalman_start"):
        config.load_dict({"observer": {"kalman_start": "soon"}})
    with pytest.raises(config.ConfigError, match="observer.kalman_start_gust"):
        config.load_dict({"observer": {"kalman_start_gust": 1.5}})
    # the gusts' prior at the seed: 0 (known 0) gives smaller first gains than the stationary
    c0 = config.load_dict({**KALMAN, "observer": {"residual": "kalman", "kalman_start": "exact",
                                                  "kalman_start_gust": 0.0}})
    d0 = design(c0, 100.0)
    assert d0.start_L is not None
    g = slice(d1.model.n, None)                      # the gust states' rows of the gain
    assert np.abs(d0.start_L[0][g]).max() < np.abs(d1.start_L[0][g]).max()


@pytest.mark.parametrize("start", ["exact", "steady"])
def test_first_innovations_are_white_with_the_exact_start(start):
    """4000 seeded flights on the design's own model: with the exact start every one of the
    first 40 innovations has unit variance per channel (+-0.12: 5 sigma of a sample variance
    of 4000) and no lag-1 correlation (+-0.08); with the steady gain the first ones do not (the
    check that fails without the start)."""
    d, eta = _innovations(start)
    var = (eta ** 2).mean(axis=1)                                    # (samples, p)
    lag = (eta[1:] * eta[:-1]).mean(axis=1)                          # (samples - 1, p)
    ok = np.all(np.abs(var - 1.0) <= 0.12) and np.all(np.abs(lag) <= 0.08)
    if start == "exact":
        assert ok, (np.round(var[:6], 3), np.round(lag[:6], 3))
    else:
        assert not ok
        assert var[0].max() > 1.3                       # the first innovation too large
