"""Left eigenstructure assignment: Example 6.1, exact discrete decoupling, and the naive-c2d leak."""
import numpy as np
import pytest
import scipy.linalg

import config
from ftc_service.core.model import discretise
from ftc_service.core.observer import (DesignError, decoupling_gain, design_discrete,
                                  left_eigenstructure_gain)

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
    assert np.allclose(np.abs(des.H), [[0, 0, 1]])          # W C = [0 0 1] (up to sign)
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
def test_discrete_design_decouples_sampled_disturbance(rate):
    cfg = config.load()
    m = discretise(cfg, rate)
    des = design_discrete(m.A_d, m.C, m.E_d, cfg.observer.eigenvalues, m.T_s)
    F = des.F(m.A_d, m.C)
    assert np.max(np.abs(np.linalg.eigvals(F))) < 1
    assert np.abs(des.W @ m.C @ m.E_d).max() < 1e-12
    assert decoupling_gain(F, des.H, m.E_d, discrete=True) < 1e-9
    # poles are exp(lambda T)
    z = np.sort(np.exp(np.array(cfg.observer.eigenvalues) / rate))
    assert np.allclose(np.sort(np.linalg.eigvals(F).real), z, atol=1e-10)


def test_naive_c2d_of_continuous_design_leaks():
    cfg = config.load()
    m = discretise(cfg, 100.0)
    ct = left_eigenstructure_gain(m.A, m.C, m.E, cfg.observer.eigenvalues)
    assert decoupling_gain(ct.F(m.A, m.C), ct.H, m.E, discrete=False) < 1e-9   # fine in CT
    F_naive = m.A_d - (ct.L * m.T_s) @ m.C            # Euler-sampled gain on the exact plant
    assert decoupling_gain(F_naive, ct.H, m.E_d, discrete=True) > 0.1


def test_residual_under_disturbance_alone_is_round_off():
    cfg = config.load(overrides={"disturbance": {"preset": "thesis"}})
    m = discretise(cfg, 100.0)
    des = design_discrete(m.A_d, m.C, m.E_d, cfg.observer.eigenvalues, m.T_s)
    rng = np.random.default_rng(0)
    x = np.zeros(5)
    xh = np.zeros(5)
    worst, state_rms = 0.0, 0.0
    for k in range(3000):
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


def test_printed_chapter10_A_row_is_unstable_appendix_is_physical():
    cfg = config.load()
    A = cfg.model.arrays()[0]
    lam = np.linalg.eigvals(A)
    assert lam.real.max() < 0.05                                # spiral near-neutral
    assert np.any(np.abs(lam.imag) > 5)                         # Dutch roll
    A_printed = A.copy()
    A_printed[0, 2:4] = [22.95, -9.78]
    assert np.linalg.eigvals(A_printed).real.max() > 3.5        # pole near +3.8
