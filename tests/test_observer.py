"""Left eigenstructure assignment: Example 6.1, exact discrete decoupling, and how much a continuous
design sampled afterwards leaks (Euler gain, c2d gain)."""
import itertools

import control
import numpy as np
import pytest

import config
from ftc_service.core.model import discretise
from ftc_service.core.observer import (
    DesignError,
    decoupling_gain,
    design_discrete,
    left_eigenstructure_gain,
)

EX_A = np.array([[0, 3, 4], [1, 2, 3], [0, 2, 5.0]])
EX_C = np.array([[0, 1, 0], [0, 0, 1.0]])
EX_E = np.array([[0], [1], [0.0]])


def test_example_6_1_thesis_gain_is_valid_and_reproduced():
    # the thesis's L (Example 6.1) places {-1,-2,-3} and decouples
    L_thesis = np.array([[9, 4], [7, 3], [2, 6.0]])
    F = EX_A - L_thesis @ EX_C
    assert np.allclose(np.sort(np.linalg.eigvals(F).real), [-3, -2, -1])
    des = left_eigenstructure_gain(EX_A, EX_C, EX_E, [-1, -2, -3])
    assert des.W.shape == (1, 2)
    assert np.allclose(des.H, [[0, 0, 1]])                  # W C = [0 0 1], canonical sign
    assert decoupling_gain(F, des.H, EX_E, discrete=False) < 1e-12
    # our general algorithm (non-square C) gives a valid gain: same poles, decoupled
    Fo = des.F(EX_A, EX_C)
    assert np.allclose(np.sort(np.linalg.eigvals(Fo).real), [-3, -2, -1])
    assert decoupling_gain(Fo, des.H, EX_E, discrete=False) < 1e-12
    assert np.allclose(des.L, L_thesis)


def test_rows_of_WC_are_left_eigenvectors():
    des = left_eigenstructure_gain(EX_A, EX_C, EX_E, [-1, -2, -3])
    F = des.F(EX_A, EX_C)
    for i in range(des.p):
        assert np.allclose(des.H[i] @ F, des.eigenvalues[i] * des.H[i])


@pytest.mark.parametrize("rate", [50.0, 100.0, 250.0, 1000.0])
def test_discrete_design_decouples_sampled_disturbance(cfg, rate):
    m = discretise(cfg, rate)
    des = design_discrete(m.A_d, m.C, m.E_d, cfg.observer.eigenvalues, m.T_s)
    F = des.F(m.A_d, m.C)
    assert np.max(np.abs(np.linalg.eigvals(F))) < 1
    assert np.abs(des.W @ m.C @ m.E_d).max() < 1e-12
    assert decoupling_gain(F, des.H, m.E_d, discrete=True) < 1e-9
    # poles are exp(lambda T)
    z = np.sort(np.exp(np.array(cfg.observer.eigenvalues) / rate))
    assert np.allclose(np.sort(np.linalg.eigvals(F).real), z, atol=1e-10)


def _continuous_design(cfg, rate):
    m = discretise(cfg, rate)
    ct = left_eigenstructure_gain(m.A, m.C, m.E, cfg.observer.eigenvalues)
    assert decoupling_gain(ct.F(m.A, m.C), ct.H, m.E, discrete=False) < 1e-9   # fine in CT
    return m, ct


def test_euler_sampled_gain_of_continuous_design_is_unstable_or_leaks(cfg):
    """The continuous gain L applied as L T (forward Euler) on the exact sampled plant: unstable
    at 50 and 100 Hz (spectral radius 1.0109, 1.0004 measured); where stable, at 250 and
    1000 Hz, it leaks 8.9 and 1.4, about 100 times the c2d gain's leak."""
    for rate, stable in ((50.0, False), (100.0, False), (250.0, True), (1000.0, True)):
        m, ct = _continuous_design(cfg, rate)
        F_euler = m.A_d - (ct.L * m.T_s) @ m.C
        assert (np.abs(np.linalg.eigvals(F_euler)).max() < 1.0) == stable, rate
        if stable:
            assert decoupling_gain(F_euler, ct.H, m.E_d, discrete=True) > 1.0, rate


def _c2d_leak(cfg, rate):
    """Leak of the continuous design discretised by c2d (ZOH of the output injection):
    xhat+ = A_d xhat + B_d u + L_d (y - C xhat), L_d = int_0^T exp(A s) ds L, on the sampled
    plant: max over frequency of |H (zI - A_d + L_d C)^-1 E_d| (entrywise), and the spectral
    radius of A_d - L_d C."""
    m, ct = _continuous_design(cfg, rate)
    L_d = np.asarray(control.c2d(control.ss(m.A, ct.L, np.eye(m.n), 0), m.T_s, "zoh").B)
    F = m.A_d - L_d @ m.C
    return decoupling_gain(F, ct.H, m.E_d, discrete=True), float(np.abs(np.linalg.eigvals(F)).max())


def test_c2d_discretised_continuous_observer_leaks_less_as_the_rate_rises(cfg):
    """Measured: 0.368 / 0.181 / 0.0705 / 0.0130 at 50 / 100 / 250 / 1000 Hz (the disturbance
    direction sampled, E_d, is not E; the leak falls about as 1 / rate), against < 1e-9 for the
    discrete design (test_discrete_design_decouples_sampled_disturbance)."""
    rates = [50.0, 100.0, 250.0, 1000.0]
    res = [_c2d_leak(cfg, r) for r in rates]
    leaks = [g for g, _ in res]
    assert all(rho < 1.0 for _, rho in res)                  # a stable observer: finite gains
    assert min(leaks[:3]) > 0.05                              # 50-250 Hz
    assert all(a > b for a, b in itertools.pairwise(leaks))   # decreasing with rate
    assert 1e-3 < leaks[-1] < 0.02                            # still not decoupled at 1 kHz


def test_residual_under_disturbance_alone_is_round_off():
    cfg = config.load(overrides={"disturbance": {"preset": "thesis"}})
    m = discretise(cfg, 100.0)
    des = design_discrete(m.A_d, m.C, m.E_d, cfg.observer.eigenvalues, m.T_s)
    rng = np.random.default_rng(0)
    x = np.zeros(5)
    xh = np.zeros(5)
    worst, state_rms = 0.0, 0.0
    for _ in range(3000):
        y = m.C @ x
        r = des.W @ (y - m.C @ xh)
        worst = max(worst, np.abs(r).max())
        state_rms = max(state_rms, np.abs(x).max())
        u = rng.normal(size=2) * 0.1
        d = rng.normal(size=2) * np.sqrt(np.diag(m.dist_cov))
        xh = m.A_d @ xh + m.B_d @ u + des.L @ (y - m.C @ xh)
        x = m.A_d @ x + m.B_d @ u + m.E_d @ d
    assert state_rms > 1.0            # the disturbance really moves the aircraft
    assert worst < 1e-9               # ... and the residual does not see it


def test_undecouplable_case_is_refused():
    with pytest.raises(DesignError, match="full row rank"):
        left_eigenstructure_gain(EX_A, EX_C, np.eye(3), [-1, -2, -3])
    with pytest.raises(DesignError, match="real and distinct"):
        left_eigenstructure_gain(EX_A, EX_C, EX_E, [-1, -1, -3])


def test_printed_chapter10_A_row_is_unstable_appendix_is_physical(cfg):
    A = cfg.model.arrays()[0]
    lam = np.linalg.eigvals(A)
    assert lam.real.max() < 0.05                                # spiral near-neutral
    assert np.any(np.abs(lam.imag) > 5)                         # Dutch roll
    A_printed = A.copy()
    A_printed[0, 2:4] = [22.95, -9.78]
    assert np.linalg.eigvals(A_printed).real.max() > 3.5        # pole near +3.8
