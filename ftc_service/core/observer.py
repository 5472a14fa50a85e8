"""Luenberger observer with disturbance-decoupled residuals by left eigenstructure assignment.

Thesis chapters 5-6 (after Chen & Patton, *Robust Model-Based Fault Diagnosis*, ch. 4). For
``xdot = A x + B u + E d`` (or its sampled twin ``x[k+1] = A_d x + B_d u + E_d d``), the observer

    xhat' = A xhat + B u + L (y - C xhat)                               (5.1)
    r     = W (y - C xhat) = W C xi,     xi' = (A - L C) xi + E d + B f   (5.5), (5.7)

has a residual decoupled from d for every disturbance signal iff (Theorem 6.1)

    1. W C E = 0, and
    2. every row of H = W C is a left eigenvector of F = A - L C.

Then ``h_i (zI - F)^{-1} = h_i / (z - z_i)`` and ``H (zI - F)^{-1} E = diag(1/(z - z_i)) H E = 0``
(eq. 6.6). The algebra is the same in continuous time (s) and discrete time (z); this module is
written once for both, and the service designs in **discrete** time on (A_d, C, E_d) with
``z_i = exp(lambda_i T)`` (a continuous design sampled afterwards is *not* decoupled: the sampled
disturbance direction E_d differs from E).

Left eigenvector parametrisation: l_i (A - L C) = lambda_i l_i  <=>  l_i (lambda_i I - A) = w_i C
with w_i := -l_i L, i.e. l_i must lie in the admissible row space ``P_i = C (lambda_i I - A)^{-1}``.
Stacking T = [l_1; ...; l_n] and Wm = [w_1; ...; w_n] gives ``L = -T^{-1} Wm``. This replaces the
thesis's MATLAB (Appendix A), whose ``inv(lambda(i))*eye(n)`` is a bug.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

__all__ = ["ObserverDesign", "DesignError", "left_null_space", "left_eigenstructure_gain",
           "design_discrete", "decoupling_gain"]


class DesignError(ValueError):
    """The requested eigenstructure cannot be assigned (message says why)."""


@dataclass(frozen=True)
class ObserverDesign:
    """Result of left eigenstructure assignment.

    ``L`` (n, m) observer gain, ``W`` (p, m) residual weighting, ``H = W C`` (p, n),
    ``eigenvalues`` (n,) the assigned poles (rows of H carry the first p), ``T`` (n, n) the
    left eigenvectors as rows.
    """
    L: np.ndarray
    W: np.ndarray
    H: np.ndarray
    eigenvalues: np.ndarray
    T: np.ndarray

    @property
    def p(self) -> int:
        return self.W.shape[0]

    def F(self, A: np.ndarray, C: np.ndarray) -> np.ndarray:
        """Error dynamics matrix A - L C."""
        return A - self.L @ C


def left_null_space(M: np.ndarray, tol: float | None = None) -> np.ndarray:
    """Orthonormal rows W with W M = 0 (scipy ``null_space`` of M^T), shape (m - rank M, m)."""
    return scipy.linalg.null_space(np.asarray(M, float).T, rcond=tol).T


def left_eigenstructure_gain(A: np.ndarray, C: np.ndarray, E: np.ndarray,
                             eigenvalues, rtol: float = 1e-9) -> ObserverDesign:
    """Observer gain L and weighting W with a residual decoupled from ``E`` (Theorem 6.1).

    Parameters
    ----------
    A, C, E : (n, n), (m, n), (n, d) arrays; continuous or discrete, the algebra is the same.
    eigenvalues : n real, distinct values, none an eigenvalue of A. The first p = m - rank(C E)
        are carried by the rows of H = W C; the rest get the admissible left eigenvectors most
        orthogonal to those already chosen (good conditioning, thesis 6.2 step 2).
    rtol : relative tolerance for "h_i lies in its admissible subspace".

    Raises :class:`DesignError` if C E has full row rank (no decoupled residual exists), if a row
    of W C is not assignable at its eigenvalue, or if the eigenvector matrix is singular.
    """
    A, C, E = (np.atleast_2d(np.asarray(x, float)) for x in (A, C, E))
    lam = np.asarray(eigenvalues, dtype=complex)
    n, m = A.shape[0], C.shape[0]
    if lam.shape != (n,):
        raise DesignError(f"need {n} eigenvalues, got {lam.shape[0]}")
    if np.any(np.abs(lam.imag) > 0) or len(np.unique(lam.real)) != n:
        raise DesignError("eigenvalues must be real and distinct")
    lam = lam.real
    W = left_null_space(C @ E)
    p = W.shape[0]
    if p == 0:
        raise DesignError("C E has full row rank: no residual can be decoupled from E")
    if p > n:
        W = W[:n]
        p = n
    H = W @ C
    rows, ws = [], []
    for i in range(n):
        M = lam[i] * np.eye(n) - A
        sv = np.linalg.svd(M, compute_uv=False)
        if sv[-1] <= 1e-13 * max(sv[0], 1.0):
            raise DesignError(f"eigenvalue {lam[i]} coincides with an eigenvalue of A")
        P = C @ np.linalg.inv(M)                       # admissible subspace, rows span it
        if i < p:
            target = H[i]
            w, *_ = np.linalg.lstsq(P.T, target, rcond=None)
            l = w @ P
            if np.linalg.norm(l - target) > rtol * max(1.0, np.linalg.norm(target)):
                raise DesignError(
                    f"row {i} of W C is not a feasible left eigenvector at {lam[i]}: "
                    f"distance {np.linalg.norm(l - target):.3g} from its admissible subspace")
            l = target                                   # exact: keep H itself as the row
        else:
            # Component of the admissible subspace orthogonal to the rows chosen so far.
            Qp = scipy.linalg.orth(P.T)                  # (n, r) basis of the subspace
            prev = np.array(rows)
            Qo = scipy.linalg.null_space(prev) if len(rows) else np.eye(n)   # (n, n - i)
            U, s, Vt = np.linalg.svd(Qo.T @ Qp)
            l = Qp @ Vt[0]
            w, *_ = np.linalg.lstsq(P.T, l, rcond=None)
            l = w @ P
            scale = np.linalg.norm(l)
            l, w = l / scale, w / scale
        rows.append(l)
        ws.append(w)
    Tm = np.array(rows)
    Wm = np.array(ws)
    if np.linalg.cond(Tm) > 1e10:
        raise DesignError(f"left eigenvector matrix is near-singular (cond {np.linalg.cond(Tm):.2g})")
    L = -np.linalg.solve(Tm, Wm)
    return ObserverDesign(L=L, W=W, H=H, eigenvalues=lam, T=Tm)


def design_discrete(A_d: np.ndarray, C: np.ndarray, E_d: np.ndarray, eigenvalues_ct,
                    T_s: float) -> ObserverDesign:
    """Left-EA design of the sampled observer: poles z_i = exp(lambda_i T_s), decoupled from E_d."""
    z = np.exp(np.asarray(eigenvalues_ct, float) * T_s)
    return left_eigenstructure_gain(A_d, C, E_d, z)


def decoupling_gain(F: np.ndarray, H: np.ndarray, E: np.ndarray, discrete: bool = True,
                    n_freq: int = 2001, w_max: float = 1e4) -> float:
    """max over frequency of |H (zI - F)^{-1} E| (entrywise).

    Discrete: z = exp(j w), w in [0, pi] (the whole unit circle by symmetry). Continuous:
    s = j w, w in {0} u logspace(-3, log10(w_max)).
    """
    n = F.shape[0]
    if discrete:
        pts = np.exp(1j * np.linspace(0.0, np.pi, n_freq))
    else:
        pts = 1j * np.concatenate([[0.0], np.logspace(-3, np.log10(w_max), n_freq - 1)])
    gains = [np.abs(H @ np.linalg.solve(z * np.eye(n) - F, E)).max() for z in pts]
    return float(max(gains))
