"""The two linear-systems operations the design needs: ZOH sampling and the discrete LQR.

Both are the computations python-control 0.10 makes for ``control.c2d(..., method="zoh")`` and
``control.dlqr`` (scipy path, no slycot), the same scipy calls in the same order, so the design
is unchanged (``tests/test_lti.py`` checks them against python-control). They live here because
importing ``control`` imports ``scipy.signal``, ``scipy.stats`` and ``matplotlib.pyplot``
(≈ 0.85 s of CPU, measured with ``python -X importtime -c "import control"``), which the service
paid at every start-up before its first core command (issue 13: start-up ≤ 2 s);
``scipy.linalg`` alone is ≈ 0.12 s.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg

__all__ = ["c2d_zoh", "dlqr"]


def c2d_zoh(A: np.ndarray, B: np.ndarray, T_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold sampling of x' = A x + B u with period ``T_s`` (s).

    .. math:: \\exp\\left(T_s \\begin{bmatrix} A & B \\\\ 0 & 0 \\end{bmatrix}\\right)
              = \\begin{bmatrix} A_d & B_d \\\\ 0 & I \\end{bmatrix},
              \\quad A_d = e^{A T_s},\\; B_d = \\int_0^{T_s} e^{A s}\\,ds\\, B

    (the matrix-exponential form of the ZOH equivalent, Van Loan 1978, *Computing integrals
    involving the matrix exponential*, IEEE TAC 23(3); what
    ``scipy.signal.cont2discrete(method="zoh")`` computes). Returns (A_d (n, n), B_d (n, k)).
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    n, k = A.shape[0], B.shape[1]
    em = np.vstack((np.hstack((A, B)), np.hstack((np.zeros((k, n)), np.zeros((k, k))))))
    ms = scipy.linalg.expm(T_s * em)[:n, :]
    return ms[:, :n], ms[:, n:]


def dlqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Gain K (m, n) of the infinite-horizon discrete LQR, u = -K x, minimising
    sum x' Q x + u' R u subject to x+ = A x + B u:

    .. math:: X = A^T X A - A^T X B (B^T X B + R)^{-1} B^T X A + Q, \\qquad
              K = (B^T X B + R)^{-1} B^T X A

    (the discrete algebraic Riccati equation and its gain, as ``control.dlqr`` documents
    them), X the stabilising solution (``scipy.linalg.solve_discrete_are``). Raises
    ``numpy.linalg.LinAlgError`` or ``ValueError`` when there is none (e.g. (A, B) not
    stabilisable) or the weights are not symmetric of the right shapes."""
    A = np.array(A, ndmin=2, dtype=float)
    B = np.array(B, ndmin=2, dtype=float)
    Q = np.array(Q, ndmin=2, dtype=float)
    R = np.array(R, ndmin=2, dtype=float)
    n, m = B.shape
    if A.shape != (n, n) or Q.shape != (n, n) or R.shape != (m, m):
        raise ValueError(f"dlqr: shapes A {A.shape}, B {B.shape}, Q {Q.shape}, R {R.shape} "
                         "do not agree")
    for name, M in (("Q", Q), ("R", R)):
        if not ((M - M.T) < np.finfo(float).eps).all():
            raise ValueError(f"dlqr: {name} is not symmetric")
    S = np.zeros((n, m))                    # no cross weight (python-control passes zeros too)
    X = scipy.linalg.solve_discrete_are(A, B, Q, R, e=None, s=S)
    return scipy.linalg.solve(B.T @ X @ B + R, B.T @ X @ A + S.T)
