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
