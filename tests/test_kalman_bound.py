"""``[robust] kalman_bound``: the model-error bound carried through the Kalman predictor's error
dynamics (``robust.make_predictor_params``, eq. 4), on the SPRT and the GLR (design level; the
thesis model with the Kalman residual, no JSBSim)."""
import numpy as np
import pytest
import scipy.linalg

import config
from ftc_service.core import Core, robust
from ftc_service.core.design import aero_entries, design
from ftc_service.core.engine import extensions

KALMAN: dict[str, dict] = {
    "observer": {"residual": "kalman"}, "disturbance": {"bandwidth_rad_s": [0.0, 5.0]},
    "robust": {"uncertainty": 0.0, "bound_gain": 0.0,
               "process_psd": [0.0, 0.0, 0.0, 1e-4, 1e-5]}}


def _cfg(kb: float = 0.0, glr: float = 0.0):
    rb = {**KALMAN["robust"], "kalman_bound": kb, "kalman_bound_glr": glr}
    return config.load_dict({**KALMAN, "robust": rb})


def _zoh(A, B, T):
    n, k = B.shape
    M = np.zeros((n + k, n + k))
    M[:n, :n], M[:n, n:] = A, B
    E = scipy.linalg.expm(M * T)
    return E[:n, :n], E[:n, n:]


def test_off_by_default_and_on_by_the_keys():
    d0 = design(_cfg(), 100.0)
    assert not d0.bound.active and d0.bound.F is None and extensions(d0) == []
    d1 = design(_cfg(0.05), 100.0)
    assert d1.bound.active and d1.bound.F is not None and d1.bound.glr_ratio == 0.0
    assert d1.bound.c.shape[0] == d1.obs_A_d.shape[0]           # one filter state per predictor
    assert extensions(d1) == []                                  # the kernel has it too
    d2 = design(_cfg(0.05, glr=0.02), 100.0)
    assert abs(d2.bound.glr_ratio - 0.4) < 1e-12
    with pytest.raises(config.ConfigError, match="kalman_bound_glr"):
        _cfg(0.0, glr=0.02)


def test_predictor_bound_is_the_first_order_leak_of_a_dispersed_plant():
    """Noise-free plant (A, B) with its aerodynamic entries off by delta_e, the predictor on
    the nominal model: its normalised innovation is sum_e delta_e out phi_e (eq. 4) to first
    order in delta and to the one-sample timing of x (C^+ y_k for x_(k-1), slow inputs)."""
    d = design(_cfg(0.05), 100.0)
    A, B = (np.asarray(M, float) for M in (d.model.A, d.model.B))
    T = d.T_s
    use = aero_entries(A, B)
    rng = np.random.default_rng(3)
    M = np.hstack([A, B])
    idx = [(r, j) for r in range(A.shape[0]) for j in range(M.shape[1])
           if M[r, j] != 0.0 and use[r, j]]
    delta = rng.uniform(-1e-3, 1e-3, len(idx))
    M2 = M.copy()
    for (r, j), de in zip(idx, delta, strict=True):
        M2[r, j] *= 1.0 + de
    Ad2, Bd2 = _zoh(M2[:, :A.shape[0]], M2[:, A.shape[0]:], T)
    bp = d.bound
    n, n_o = A.shape[0], d.obs_A_d.shape[0]
    assert bp.out is not None
    L, H, C_o = d.obs.L, bp.out, d.obs_C
    x, xo = np.zeros(n), np.zeros(n_o)
    phi = np.zeros((1,) + bp.c.shape[:2])
    u_prev = np.zeros(2)
    got_l, want_l = [], []
    for k in range(600):
        t = k * T
        u = 0.02 * np.array([np.sin(0.7 * t), np.cos(0.4 * t)])     # slow commands
        y = d.model.C @ x
        eta = H @ (np.concatenate([x, np.zeros(n_o - n)]) - xo)   # innovation / margin
        xm = np.linalg.solve(d.model.C, y)
        phi, _ = robust.update(bp, phi, xm[None], u_prev[None])
        leak = np.einsum("ps,se->pe", H, phi[0]) @ delta
        got_l.append(eta)
        want_l.append(leak)
        # the predictor on the nominal model, the plant on the dispersed one
        xo = d.obs_A_d @ xo + d.obs_B_d @ u + L @ (y - C_o @ xo)
        x = Ad2 @ x + Bd2 @ u
        u_prev = u
    got, want = np.array(got_l)[100:], np.array(want_l)[100:]
    scale = np.abs(want).max()
    assert scale > 0
    assert np.abs(got - want).max() <= 0.05 * scale


def test_the_bound_grows_with_the_motion_and_the_glr_reads_less():
    """Same measurements into cores with and without the bound: same innovations and GLR
    numerators (until an alarm restarts the tests of either: the predictor's first samples
    after its seed are not yet at the steady-state error), the bound >= 0 and larger on the
    row that moves more, the GLR's allowance >= 0 (its statistic 0.5 max(0, |num| -
    allowance)^2 / den <= the plain one)."""
    d0, d1 = design(_cfg(), 100.0), design(_cfg(0.1, glr=0.05), 100.0)
    c0 = Core(d0, 3, reconfigure=False, backend="numpy")
    c1 = Core(d1, 3, reconfigure=False, backend="numpy")
    rng = np.random.default_rng(2)
    std = np.asarray(d0.cfg.sensor_noise.std, float)
    amp = np.array([0.0, 1.0, 3.0])[:, None]
    bsum = np.zeros(3)
    same = np.ones(3, bool)
    for k in range(200):
        y = rng.standard_normal((3, d0.model.m)) * std + amp * 0.01 * np.sin(0.05 * k)
        r0, r1 = c0.step(y), c1.step(y)
        same &= (r0.events == 0) & (r1.events == 0)
        np.testing.assert_allclose(r1.innovation, r0.innovation, rtol=0, atol=1e-12)
        np.testing.assert_allclose(c1.glr_num[same], c0.glr_num[same], rtol=0, atol=1e-12)
        assert np.all(r1.bound >= 0.0) and np.all(r0.bound == 0.0)
        assert np.all(c1.glr_bnum >= 0.0) and np.all(c0.glr_bnum == 0.0)
        bsum += r1.bound.sum(axis=1)
    assert bsum[2] > bsum[1] > bsum[0] > 0.0
