"""``core.lti`` computes what python-control computes (the design used ``control.c2d`` and
``control.dlqr`` before; the service no longer imports ``control``, issue 13 start-up)."""
import control
import numpy as np
import pytest

import config
from ftc_service.core import lti


@pytest.mark.parametrize("rate_hz", [50.0, 100.0, 400.0, 1000.0])
def test_c2d_zoh_and_dlqr_agree_with_python_control(rate_hz):
    cfg = config.load()
    A, B, C, _, E = cfg.model.arrays()
    BE = np.hstack([B, E])
    T = 1.0 / rate_hz
    ref = control.c2d(control.ss(A, BE, C, np.zeros((C.shape[0], BE.shape[1]))), T, "zoh")
    A_d, BE_d = lti.c2d_zoh(A, BE, T)
    np.testing.assert_allclose(A_d, ref.A, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(BE_d, ref.B, rtol=1e-13, atol=1e-15)
    Q = np.diag(1.0 / np.asarray(cfg.lqr.state_max, float) ** 2)
    R = np.diag(1.0 / np.asarray(cfg.lqr.input_max, float) ** 2)
    K_ref, _, _ = control.dlqr(A_d, BE_d[:, :2], Q, R)
    K = lti.dlqr(A_d, BE_d[:, :2], Q, R)
    np.testing.assert_allclose(K, K_ref, rtol=1e-12, atol=1e-12 * np.abs(K_ref).max())


def test_dlqr_refuses_bad_weights():
    A, B = np.eye(2), np.ones((2, 1))
    with pytest.raises(ValueError):
        lti.dlqr(A, B, np.eye(3), np.eye(1))                    # Q of the wrong shape
    with pytest.raises(ValueError):
        lti.dlqr(A, B, np.array([[1.0, 1.0], [0.0, 1.0]]), np.eye(1))   # Q not symmetric
    with pytest.raises((np.linalg.LinAlgError, ValueError)):
        lti.dlqr(np.diag([2.0, 1.0]), np.array([[0.0], [1.0]]), np.eye(2), np.eye(1))


@pytest.mark.e2e             # a child process (a clean sys.modules)
def test_service_start_up_imports_neither_control_nor_matplotlib():
    """What the service imports before its first core command (cli, service, core, design,
    kernel) leaves out python-control and what it pulls in (issue 13: start-up <= 2 s)."""
    import subprocess
    import sys
    code = ("import sys, ftc_service.cli, ftc_service.service, ftc_service.core, "
            "ftc_service.core.design, ftc_service.core.backend as b; b.load(); "
            "print(' '.join(m for m in ('control', 'matplotlib', 'scipy.signal', 'scipy.stats') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, check=True).stdout.strip()
    assert out == "", f"start-up imports {out}"


def _psi_sensor_problem(rate_hz: float):
    """The filter DARE of the ``psi_sensor`` bank model (the heading reading's variance x 1e6,
    process noise 1e-12 on psi): the worst-conditioned one of the bank (a pole 1 - 5e-7)."""
    from ftc_service.core.model import discretise
    cfg = config.load()
    m = discretise(cfg, rate_hz)
    R = np.array(m.R, float)
    i = config.OUTPUT_NAMES.index("psi")
    R[i, i] *= cfg.kalman.sensor_distrust
    return m.A_d, m.C, m.Q_d + 1e-12 * np.eye(m.n), R


def _relative_residual(A, C, Q, R, P) -> float:
    """|A P A' - A P C' S^-1 C P A' + Q - P| / |P| in extended precision, S^-1 by an exact
    (longdouble) elimination: an oracle independent of dare_filter's own Joseph form."""
    LD = np.longdouble
    A, C, Q, R, P = (np.asarray(M, LD) for M in (A, C, Q, R, P))
    mm = lti._mm_exact
    APC = mm(mm(A, P), C.T)
    S = mm(mm(C, P), C.T) + R
    n = S.shape[0]
    aug = np.concatenate([S, APC.T], axis=1)            # Gauss-Jordan, partial pivoting
    for k in range(n):
        piv = k + int(np.argmax(np.abs(aug[k:, k])))
        aug[[k, piv]] = aug[[piv, k]]
        aug[k] /= aug[k, k]
        for r in range(n):
            if r != k:
                aug[r] -= aug[r, k] * aug[k]
    K = aug[:, n:].T                                    # A P C' S^-1
    res = mm(mm(A, P), A.T) - mm(K, APC.T) + Q - P
    return float(np.abs(res).max() / np.abs(P).max())


@pytest.mark.parametrize("rate_hz", [100.0, 1000.0])
def test_dare_filter_reaches_the_residual_floor_from_any_nearby_start(rate_hz):
    """scipy's Schur solution of the worst-conditioned bank DARE is off its equation (what
    differed by 1.1e-9 - 2.6e-9 relative between OpenBLAS kernels at 1 kHz); ``dare_filter``'s
    Newton steps with an extended-precision residual bring it to the double-precision floor,
    and to the same P from starts 1e-8 apart (another kernel's round-off, and then some)."""
    import scipy.linalg
    A, C, Q, R = _psi_sensor_problem(rate_hz)
    P_scipy = scipy.linalg.solve_discrete_are(A.T, C.T, Q, R)
    P = lti.dare_filter(A, C, Q, R)
    assert _relative_residual(A, C, Q, R, P) < 1e-15
    assert np.allclose(P, P.T, rtol=0, atol=0)
    rng = np.random.default_rng(int(rate_hz))
    for _ in range(3):
        E = rng.standard_normal(P.shape)
        P0 = P_scipy * (1.0 + 1e-8 * 0.5 * (E + E.T))
        Pr = lti.dare_filter(A, C, Q, R, P0=P0)
        assert np.abs(Pr - P).max() / np.abs(P).max() < 1e-12
    if rate_hz == 1000.0:        # the test can fail: scipy alone is far off the floor here
        assert _relative_residual(A, C, Q, R, P_scipy) > 1e-15
