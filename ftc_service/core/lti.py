"""The linear-systems operations the design needs: ZOH sampling, the discrete LQR, and the
Kalman filter's Riccati solution refined to a kernel-independent one (``dare_filter``).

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

__all__ = ["c2d_zoh", "dlqr", "dare_filter"]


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


DARE_NEWTON_STEPS = 3      # Newton steps after scipy's solution (2 reach the floor)


def _mm_exact(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A @ B in extended precision (``np.longdouble``) by elementwise products and one sum in a
    fixed order: no BLAS, so the same bits under every BLAS kernel."""
    return (A[:, :, None] * B[None, :, :]).sum(axis=1)


def dare_filter(A: np.ndarray, C: np.ndarray, Q: np.ndarray, R: np.ndarray,
                P0: np.ndarray | None = None) -> np.ndarray:
    r"""Stabilising solution P of the filter Riccati equation

    .. math:: P = A P A^T - A P C^T (C P C^T + R)^{-1} C P A^T + Q

    (the steady-state prior covariance of x+ = A x + w, y = C x + v, Cov w = Q, Cov v = R),
    as ``scipy.linalg.solve_discrete_are(A.T, C.T, Q, R)`` followed by ``DARE_NEWTON_STEPS``
    Newton (Hewer 1971) steps whose residual is computed without BLAS in extended precision:

    .. math:: K = A P C^T S^{-1},\; F = A - K C,\;
              \mathcal{R}(P) = F P F^T + K R K^T + Q - P,\;
              X - F X F^T = \mathcal{R}(P),\; P \leftarrow P + X

    (the Joseph form: for any K it is the true residual plus (K - K*) S (K - K*)^T, so K may
    carry the BLAS kernel's round-off: it enters the residual to second order; F is formed from
    that K in extended precision, and the Stein solve for X touches only the correction's own
    digits). Why: a model whose only reading of an
    integrating state is distrusted (``<sensor>_sensor`` with psi, the heading: variance x 1e6,
    process noise 1e-12 on it) has a closed-loop pole 1 - 5e-7 at 1 kHz; the DARE's condition
    number is then ~1e6 and scipy's Schur solution is off by ~7e-9 relative, differently per
    OpenBLAS kernel (1.1e-9 and 2.6e-9 apart: ``tests/test_design_repro.py``, 1e-9). Refined,
    the residual is at the double-precision floor (|R(P)| / |P| ~ 3e-17) and the kernels agree
    to ~1e-13 (what is left is their round-off in A and Q themselves, times that condition
    number). Where ``np.longdouble`` is plain double the residual is still BLAS-free, in
    double: ~1e-16 |P| of error, amplified <= 1e6 by the Stein solve, ~1e-11 relative.
    ``P0``: start the Newton steps from it instead of scipy's solution (tests: any start near
    the solution gives the same P)."""
    A, C, Q, R = (np.asarray(M, float) for M in (A, C, Q, R))
    P = scipy.linalg.solve_discrete_are(A.T, C.T, Q, R) if P0 is None else np.asarray(P0, float)
    P = 0.5 * (P + P.T)
    LD = np.longdouble
    Al, Cl, Ql, Rl = (np.asarray(M, LD) for M in (A, C, Q, R))
    for _ in range(DARE_NEWTON_STEPS):
        S = C @ P @ C.T + R
        K = np.linalg.solve(S, C @ P @ A.T).T                 # A P C' S^-1 (S symmetric)
        Kl, Pl = np.asarray(K, LD), np.asarray(P, LD)
        Fl = Al - _mm_exact(Kl, Cl)          # exactly A - K C for this K (the Joseph identity)
        res = _mm_exact(_mm_exact(Fl, Pl), Fl.T) + _mm_exact(_mm_exact(Kl, Rl), Kl.T) + Ql - Pl
        res = 0.5 * (res + res.T)
        X = scipy.linalg.solve_discrete_lyapunov(np.asarray(Fl, float), np.asarray(res, float))
        P = np.asarray(Pl + np.asarray(X, LD), float)
        P = 0.5 * (P + P.T)
    return P
