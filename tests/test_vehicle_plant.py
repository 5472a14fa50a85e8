"""Unit tests of the shared plant (aerosonde.plant): exact ZOH, batching, disturbance intensity,
reproducibility."""
from __future__ import annotations

import control
import numpy as np
import pytest
from scipy.signal import cont2discrete

from aerosonde.plant import Plant, wrap_pi, zoh


@pytest.mark.parametrize("h", [1e-4, 1e-3, 1e-2])
def test_zoh_matches_cont2discrete(cfg, h):
    A, B, C, D, E = cfg.model.arrays()
    Ad, Bd, Ed = zoh(A, B, E, h)
    BE = np.hstack([B, E])
    Adr, BEd, *_ = cont2discrete((A, BE, C, np.zeros((C.shape[0], 4))), h, method="zoh")
    np.testing.assert_allclose(Ad, Adr, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(np.hstack([Bd, Ed]), BEd, rtol=1e-12, atol=1e-14)


def test_zoh_matches_python_control(cfg):
    A, B, C, D, E = cfg.model.arrays()
    h = 1e-3
    Ad, Bd, Ed = zoh(A, B, E, h)
    sysd = control.c2d(control.ss(A, np.hstack([B, E]), C, np.zeros((5, 4))), h, "zoh")
    np.testing.assert_allclose(Ad, sysd.A, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(np.hstack([Bd, Ed]), sysd.B, rtol=1e-12, atol=1e-14)


def test_substeps_compose_to_period(cfg):
    """N exact sub-steps with constant input equal one exact step of T (ZOH is exact)."""
    T = 0.01
    p10 = Plant.from_config(cfg, 1 / T, 0, noise=False)
    A, B, C, D, E = cfg.model.arrays()
    AdT, BdT, EdT = zoh(A, B, E, T)
    x = np.array([1.0, 0.2, -0.1, 0.05, 3.0])
    u = np.array([0.1, -0.2])
    d = np.array([0.03, -0.01])
    xs = x.copy()
    for _ in range(p10.substeps):
        xs = p10.step(xs, u, d)
    np.testing.assert_allclose(xs, AdT @ x + BdT @ u + EdT @ d, rtol=1e-10, atol=1e-13)


def test_step_is_batchable(cfg):
    p = Plant.from_config(cfg, 100.0, 0, noise=False)
    rng = np.random.default_rng(1)
    X = rng.standard_normal((7, 5))
    U = rng.standard_normal((7, 2))
    Dn = rng.standard_normal((7, 2))
    Y = p.step(X, U, Dn)
    assert Y.shape == (7, 5)
    for i in range(7):
        np.testing.assert_allclose(Y[i], p.Ad @ X[i] + p.Bd @ U[i] + p.Ed @ Dn[i],
                                   rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("rate", [50.0, 400.0])
def test_disturbance_variance_is_psd_over_T(cfg, rate):
    p = Plant.from_config(cfg, rate, 3)
    d = p.draw_disturbance((200_000,))
    want = cfg.disturbance.psd * rate
    np.testing.assert_allclose(d.var(axis=0), want, rtol=0.02)
    assert np.all(np.abs(d.mean(axis=0)) < 4 * np.sqrt(want / 200_000))


def test_sensor_noise_std_and_no_noise(cfg):
    p = Plant.from_config(cfg, 100.0, 5)
    v = p.draw_sensor_noise((100_000,))
    np.testing.assert_allclose(v.std(axis=0), cfg.sensor_noise.std, rtol=0.02)
    q = Plant.from_config(cfg, 100.0, 5, noise=False)
    assert not q.draw_sensor_noise((10,)).any() and not q.draw_disturbance((10,)).any()


def test_same_seed_same_draws(cfg):
    a = Plant.from_config(cfg, 100.0, 42)
    b = Plant.from_config(cfg, 100.0, 42)
    c = Plant.from_config(cfg, 100.0, 43)
    da, db, dc = (p.draw_disturbance((50,)) for p in (a, b, c))
    assert np.array_equal(da, db) and not np.array_equal(da, dc)


def test_wrap_pi():
    a = np.array([0.0, np.pi - 1e-9, np.pi + 0.1, -np.pi - 0.1, 7.0, -7.0])
    w = wrap_pi(a)
    assert np.all(w >= -np.pi) and np.all(w < np.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12)


def test_advance_period_equals_sequential_substeps(cfg):
    """The closed-form period (used by the sim) equals N sequential exact sub-steps."""
    p = Plant.from_config(cfg, 100.0, 0, noise=False)
    rng = np.random.default_rng(2)
    x = rng.standard_normal(5)
    deltas = rng.uniform(-0.35, 0.35, (p.substeps, 2))
    d = rng.standard_normal(2) * 0.1
    xs = x.copy()
    for i in range(p.substeps):
        xs = p.step(xs, deltas[i], d)
    np.testing.assert_allclose(p.advance_period(x, deltas, d), xs, rtol=1e-11, atol=1e-13)
    const = np.array([0.1, -0.2])
    xs = x.copy()
    for _ in range(p.substeps):
        xs = p.step(xs, const, d)
    np.testing.assert_allclose(p.advance_period(x, const, d), xs, rtol=1e-11, atol=1e-13)
    X = np.stack([x, 2 * x])
    np.testing.assert_allclose(p.advance_period(X, np.stack([deltas, deltas]), np.stack([d, d]))[1],
                               p.advance_period(2 * x, deltas, d), rtol=1e-12, atol=1e-14)
