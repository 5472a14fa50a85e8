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

Canonical design: the same configuration gives the same observer on every machine. Theorem 6.1
fixes the residual *subspace* span(W) (the left null space of C E) but not a basis of it, and each
basis is a different detector. So nothing is taken as LAPACK returns it (its bases and signs
depend on the BLAS kernel): ranks are decided with an explicit tolerance (:data:`RANK_RTOL`),
and every basis or direction with freedom left, W and the remaining left eigenvectors, is chosen
by one rule, :func:`canonical_basis` (the orthonormal basis closest to fixed coordinate rows, a
fixed order and sign; the service takes W's coordinates as the outputs in units of their noise
std). What is left differs between kernels only by round-off (``L``, ``W`` agree
to ~1e-14 relative; ``tests/test_design_repro.py``).
"""
from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from config.errors import FtcError

__all__ = ["ObserverDesign", "DesignError", "RANK_RTOL", "TIE_RTOL", "numerical_rank",
           "left_null_space", "canonical_basis", "left_eigenstructure_gain", "design_discrete",
           "decoupling_gain", "kalman_design", "augment_gusts", "seed_prior", "kalman_recursion",
           "kalman_start",
           "KALMAN_START_RTOL", "KALMAN_START_MAX_S"]

# the time-varying start of the Kalman predictor (:func:`kalman_start`) ends once its gain and
# innovations' weighting are within this (relative, max entry) of the steady state, or after
# KALMAN_START_MAX_S seconds at the latest
KALMAN_START_RTOL = 1e-6
KALMAN_START_MAX_S = 10.0


class DesignError(FtcError, ValueError):
    """The requested eigenstructure cannot be assigned (message says why)."""


# Rank decisions, relative to the largest singular value. The singular values of C E_d for the
# bundled model are 0.42 and 3e-17 (E's two columns are equal: the disturbance acts in one
# direction). Round-off in E_d (a matrix exponential) or an E typed to 15 digits gives spurious
# singular values of 1e-17..1e-13 relative, and LAPACK's own default cut-off (eps max(m, d)
# s_max, about 5e-16 here) sits among them: a 1e-14 perturbation of E then changed the residual
# count from 4 to 3. 1e-9 is five decades above that round-off and still tiny as a coupling: a
# direction counted as decoupled passes at most 1e-9 of what a coupled one sees of the
# disturbance, far below the sensor noise (default disturbance: about 2e-3 in y per sample, so
# < 1e-11 leaks, against a noise std of 2e-3). A genuine coupling of 1e-6 is counted as one.
RANK_RTOL = 1e-9
# Two candidates of the canonical rules (below) within this relative margin are a tie, settled by
# a fixed order: a tie that is exact in exact arithmetic must not be decided by round-off.
TIE_RTOL = 1e-9
_MAX_SUBSETS = 20000           # reference-sensor subsets searched (m choose p); beyond: refused


@dataclass(frozen=True)
class ObserverDesign:
    """Result of left eigenstructure assignment.

    ``L`` (n, m) observer gain, ``W`` (p, m) residual weighting (the canonical basis of
    :func:`left_null_space`, in the noise metric when the design had ``noise_std``),
    ``H = W C`` (p, n), ``eigenvalues`` (n,) the assigned poles (rows
    of H carry the first p), ``T`` (n, n) the left eigenvectors as rows (the canonical ones, see
    :func:`left_eigenstructure_gain`).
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


def numerical_rank(s, rtol: float = RANK_RTOL) -> int:
    """Number of singular values ``s`` (in descending order) above ``rtol * s[0]``.

    0 for an empty or zero matrix. See :data:`RANK_RTOL` for the choice of tolerance.
    """
    s = np.asarray(s, float)
    if s.size == 0 or not s[0] > 0:
        return 0
    return int(np.count_nonzero(s > rtol * s[0]))


# The only two places LAPACK's bases enter; every rule below is invariant to them.
def _row_basis(M: np.ndarray, rtol: float = RANK_RTOL) -> np.ndarray:
    """Some orthonormal rows (LAPACK's) spanning the row space of M, shape (rank M, cols)."""
    _, s, Vt = np.linalg.svd(np.atleast_2d(M), full_matrices=False)
    return Vt[:numerical_rank(s, rtol)]


def _left_null_basis(M: np.ndarray, rtol: float = RANK_RTOL) -> np.ndarray:
    """Some orthonormal rows (LAPACK's) W with W M = 0, shape (rows - rank M, rows)."""
    U, s, _ = np.linalg.svd(np.atleast_2d(M), full_matrices=True)
    return U[:, numerical_rank(s, rtol):].T


def canonical_basis(Q: np.ndarray, k: int | None = None) -> np.ndarray:
    """The canonical k orthonormal rows in the subspace spanned by the orthonormal rows ``Q``.

    ``Q`` (s, m) is *any* orthonormal basis of a subspace S of R^m; the result (k, m), k <= s
    (default s), depends on S only, not on which basis was handed in. The rule:

    1. Reference coordinates: of the k-subsets J of {0..m-1}, the one whose coordinate rows
       ``R_J = I[J]`` have the best-conditioned projection onto S, i.e. the largest volume
       ``prod sigma(R_J Q')`` (the product of the singular values, unchanged under any rotation
       Q -> G Q); candidates within :data:`TIE_RTOL` of the largest are a tie, which goes to the
       first subset in lexicographic order. For a one-dimensional disturbance direction v
       (S = v-perp) this drops the coordinate with the largest |v_j|, the one the
       disturbance dominates.
    2. The basis: the orthonormal rows of S closest to R_J (min |B - R_J|_F over orthonormal
       B with rows in S), which is the polar factor, i.e. Loewdin's symmetric
       orthonormalisation of the projected reference rows:

           R_J Q' = U Sigma V',   B = U V' Q  =  (R_J P R_J')^{-1/2} R_J P,   P = Q' Q.

       It is unique because step 1 makes R_J Q' nonsingular, and basis-free because P is.
       Row order follows J (ascending coordinate), and the sign is fixed too: B R_J' =
       U Sigma U' is positive definite, so every row has a positive entry at its own reference
       coordinate.

    Why this rule: the residual subspace is fixed by the model (Theorem 6.1), but each basis of
    it is a different detector (which combination of output errors gets which pole, whitening
    filter and SPRT). Taking LAPACK's basis made the detector, and every figure, depend on the
    BLAS kernel. Closest-to-coordinates also keeps each channel readable: channel i is sensor
    J_i's output error with the disturbance direction projected out. The basis matters: with
    the bundled model, two LAPACK bases found a 0.01 rad rudder bias after a median 0.22 s and
    0.78 s. This rule fixes the choice; it does not optimise it.

    Raises :class:`DesignError` if m choose k exceeds the search limit (20000 subsets).
    """
    Q = np.atleast_2d(np.asarray(Q, float))
    s_dim, m = Q.shape
    k = s_dim if k is None else int(k)
    if not 0 < k <= s_dim:
        raise ValueError(f"need 0 < k <= {s_dim}, got {k}")
    if math.comb(m, k) > _MAX_SUBSETS:
        raise DesignError(f"{m} outputs, {k} channels: {math.comb(m, k)} reference subsets to "
                          f"search, more than {_MAX_SUBSETS}")
    subsets = np.array(list(itertools.combinations(range(m), k)))      # lexicographic
    vol = np.prod(np.linalg.svd(Q[:, subsets].transpose(1, 0, 2), compute_uv=False), axis=1)
    J = subsets[int(np.flatnonzero(vol >= vol.max() * (1.0 - TIE_RTOL))[0])]
    U, _, Vt = np.linalg.svd(Q[:, J].T, full_matrices=False)           # R_J Q' = U S V'
    return (U @ Vt) @ Q


def left_null_space(M: np.ndarray, rtol: float = RANK_RTOL, k: int | None = None) -> np.ndarray:
    """Canonical orthonormal rows W with W M = 0, shape (min(k, m - rank M), m).

    The rank is decided with ``rtol`` relative to the largest singular value (:data:`RANK_RTOL`,
    where the choice is explained); the basis is :func:`canonical_basis` of the null space, so it
    does not depend on the basis the SVD returned (nor on the BLAS kernel). ``k`` keeps only the
    canonical k of them (default all).
    """
    null = _left_null_basis(np.asarray(M, float), rtol)
    if null.shape[0] == 0:
        return null
    return canonical_basis(null, None if k is None else min(k, null.shape[0]))


def left_eigenstructure_gain(A: np.ndarray, C: np.ndarray, E: np.ndarray,
                             eigenvalues, rtol: float = 1e-9,
                             noise_std=None) -> ObserverDesign:
    """Observer gain L and weighting W with a residual decoupled from ``E`` (Theorem 6.1).

    Parameters
    ----------
    A, C, E : (n, n), (m, n), (n, d) arrays; continuous or discrete, the algebra is the same.
    eigenvalues : n real, distinct values, none an eigenvalue of A. The first p = m - rank(C E)
        (rank with :data:`RANK_RTOL`) are carried by the rows of H = W C, W the canonical left
        null space of C E (:func:`left_null_space`), channel i getting eigenvalue i; with
        ``noise_std`` the rule works on the noise-normalised outputs (below).
        The rest get admissible left eigenvectors as orthogonal as possible to those already
        chosen (good conditioning, thesis 6.2 step 2), made canonical the same way: of the unit
        vectors l of the admissible subspace maximising |l| projected off the rows so far (a
        subspace when the maximum is multiple, e.g. a square C admits every direction), the
        one closest to a coordinate axis, signed positive there (:func:`canonical_basis` with
        k = 1). The gain L does not depend on these signs; T does, and is fixed with them.
    rtol : relative tolerance for "h_i lies in its admissible subspace".
    noise_std : (m,) sensor noise std, optional. Then W = Wn S with S = diag(1 / noise_std) and
        Wn the canonical left null space of S C E: the reference rows are each sensor's output
        error in units of its own noise, so the rule does not depend on the units the outputs
        are given in (beta in rad or deg), and W R W' = I (unit, uncorrelated sensor noise on
        every channel at each sample). Without it, the outputs' own coordinates (W W' = I).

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
    S = np.eye(m) if noise_std is None else np.diag(1.0 / np.asarray(noise_std, float))
    W = left_null_space(S @ C @ E, k=n) @ S  # at most n rows can be independent eigenvectors
    p = W.shape[0]
    if p == 0:
        raise DesignError("C E has full row rank: no residual can be decoupled from E")
    H = W @ C
    rows: list[np.ndarray] = []
    ws: list[np.ndarray] = []
    for i in range(n):
        M = lam[i] * np.eye(n) - A
        sv = np.linalg.svd(M, compute_uv=False)
        if sv[-1] <= 1e-13 * max(sv[0], 1.0):
            raise DesignError(f"eigenvalue {lam[i]} coincides with an eigenvalue of A")
        P = C @ np.linalg.inv(M)                       # admissible subspace, rows span it
        if i < p:
            target = H[i]
            w, *_ = np.linalg.lstsq(P.T, target, rcond=None)
            t_row = w @ P
            if np.linalg.norm(t_row - target) > rtol * max(1.0, float(np.linalg.norm(target))):
                raise DesignError(
                    f"row {i} of W C is not a feasible left eigenvector at {lam[i]}: "
                    f"distance {np.linalg.norm(t_row - target):.3g} from its admissible subspace")
            t_row = target                                   # exact: keep H itself as the row
        else:
            Qp = _row_basis(P)                           # (r, n) the admissible subspace
            Vo = _row_basis(np.array(rows))              # (i, n) the rows chosen so far
            G = Qp @ (np.eye(n) - Vo.T @ Vo) @ Qp.T      # |projection off them|^2, on Qp
            mu, V = np.linalg.eigh(0.5 * (G + G.T))      # ascending
            best = V[:, mu >= mu[-1] - TIE_RTOL].T @ Qp  # every most-orthogonal direction
            t_row = canonical_basis(best, 1)[0]
            w, *_ = np.linalg.lstsq(P.T, t_row, rcond=None)
            t_row = w @ P
            scale = np.linalg.norm(t_row)
            t_row, w = t_row / scale, w / scale
        rows.append(t_row)
        ws.append(w)
    Tm = np.array(rows)
    Wm = np.array(ws)
    if np.linalg.cond(Tm) > 1e10:
        raise DesignError(
            f"left eigenvector matrix is near-singular (cond {np.linalg.cond(Tm):.2g})")
    L = -np.linalg.solve(Tm, Wm)
    return ObserverDesign(L=L, W=W, H=H, eigenvalues=lam, T=Tm)


def design_discrete(A_d: np.ndarray, C: np.ndarray, E_d: np.ndarray, eigenvalues_ct,
                    T_s: float, noise_std=None) -> ObserverDesign:
    """Left-EA design of the sampled observer: poles z_i = exp(lambda_i T_s), decoupled from E_d
    (``noise_std``: see :func:`left_eigenstructure_gain`)."""
    z = np.exp(np.asarray(eigenvalues_ct, float) * T_s)
    return left_eigenstructure_gain(A_d, C, E_d, z, noise_std=noise_std)


def augment_gusts(A: np.ndarray, B: np.ndarray, E: np.ndarray, psd, bandwidth_rad_s,
                  process_psd, T: float, highpass_rad_s=()
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The sampled model with the turbulence's shaping filters as states (exact, Van Loan).

    Column j of E with bandwidth w_j > 0 gets a state g_j (a Dryden rotary gust: white noise of
    intensity psd_j low-passed at w_j), the others stay white inputs; ``process_psd`` (n,) or
    empty adds white noise on the plant's state derivatives (model error the Kalman predictor
    must expect). Continuous, with x_a = [x; g]:

        x'  = A x + B u + E_c g + E_w n_w + n_x,     g' = -Omega g + Omega n_g
        A_a = [[A, E_c], [0, -Omega]],   B_a = [B; 0]
        Q_c = diag(E_w psd_w E_w' + diag(process_psd),  Omega psd_c Omega)

    A column with a high-pass corner h_j > 0 (``highpass_rad_s``, needs w_j > 0) is a *rate*
    gust instead: two states, a first-order "velocity" a_j' = -h_j a_j + n_j (n_j of intensity
    psd_j) and its low-passed copy b_j' = w_j (a_j - b_j), and the column's input
    n1_j = w_j (a_j - b_j) = (s / (s + h_j)) (w_j / (s + w_j)) n_j: psd_j in the band
    h_j << omega << w_j, none at zero frequency. It is MIL-F-8785C's form of the pitch and yaw
    gusts, q_g = (s / V) w_g / (1 + 4 b s / (pi V)), r_g = (s / V) v_g / (1 + 3 b s / (pi V)),
    for a first-order velocity gust of corner h_j (a_j = velocity / V, psd_j = 2 sigma^2 h_j /
    V^2). With h_j = 0 the same column is the one-state low-pass above (unchanged).

    Held over each period T: A_d = expm(A_a T), B_d = [B_d; 0] from expm of [[A_a, B_a],
    [0, 0]] T, Q_d = int_0^T expm(A_a s) Q_c expm(A_a s)' ds (Van Loan 1978: the lower right
    and upper right blocks of expm([[-A_a, Q_c], [0, A_a']] T)).

    Returns (A_d, B_d, Q_d, M) with M (n + g, n) = [I; 0], the plant part of the state.
    """
    import scipy.linalg
    A, B, E = (np.atleast_2d(np.asarray(x, float)) for x in (A, B, E))
    n, k = A.shape[0], B.shape[1]
    psd = np.asarray(psd, float)
    ncol = E.shape[1]
    w = np.zeros(ncol) if len(bandwidth_rad_s) == 0 else np.asarray(bandwidth_rad_s, float)
    h = np.zeros(ncol) if len(highpass_rad_s) == 0 else np.asarray(highpass_rad_s, float)
    col = np.flatnonzero(w > 0)
    white = np.flatnonzero(w <= 0)
    rate = col[h[col] > 0]
    low = col[h[col] <= 0]
    na = n + low.size + 2 * rate.size
    Aa = np.zeros((na, na))
    Aa[:n, :n] = A
    Qc = np.zeros((na, na))
    Qc[:n, :n] = E[:, white] @ np.diag(psd[white]) @ E[:, white].T
    if len(process_psd):
        Qc[:n, :n] += np.diag(np.asarray(process_psd, float))
    i = n
    for j in col:                         # in column order: the low-pass and rate states
        if h[j] > 0:
            a, b = i, i + 1
            Aa[a, a] = -h[j]
            Aa[b, a], Aa[b, b] = w[j], -w[j]
            Aa[:n, a] += w[j] * E[:, j]
            Aa[:n, b] -= w[j] * E[:, j]
            Qc[a, a] = psd[j]
            i += 2
        else:
            Aa[:n, i] = E[:, j]
            Aa[i, i] = -w[j]
            Qc[i, i] = w[j] ** 2 * psd[j]
            i += 1
    V = scipy.linalg.expm(np.block([[-Aa, Qc], [np.zeros((na, na)), Aa.T]]) * T)
    Ad = V[na:, na:].T
    Qd = Ad @ V[:na, na:]
    Mb = np.zeros((na + k, na + k))
    Mb[:na, :na] = Aa
    Mb[:n, na:] = B
    Bd = scipy.linalg.expm(Mb * T)[:na, na:]
    return Ad, Bd, 0.5 * (Qd + Qd.T), np.eye(na, n)


def kalman_design(A_d: np.ndarray, C: np.ndarray, Q_d: np.ndarray, R: np.ndarray
                  ) -> ObserverDesign:
    """Residual = normalised innovations of the steady-state Kalman predictor (``kalman``).

    For x[k+1] = A_d x + B_d u + w (Cov w = Q_d), y = C x + v (Cov v = R), the predictor
    xhat' = A_d xhat + B_d u + L (y - C xhat) with P the stabilising solution of the DARE
    P = A_d P A_d' - A_d P C' S^-1 C P A_d' + Q_d, S = C P C' + R, L = A_d P C' S^-1 has
    white innovations e = y - C xhat, Cov e = S. The residual r = W e with W = S^{-1/2} (the
    symmetric root: unique, no basis chosen) is white with W S W' = I: every channel is its own
    innovation (the whitening is the identity, ``whitening.white``). Nothing is decoupled:
    the disturbance is in the model (``augment_gusts``), so a fault is evidence against it
    wherever its signature differs from what the turbulence explains, not only outside span(E).

    ``eigenvalues`` are those of F = A_d - L C; ``T`` is the identity (no eigenvector
    structure). Raises :class:`DesignError` when the DARE has no stabilising solution.
    """
    import scipy.linalg
    A_d, C, Q_d, R = (np.atleast_2d(np.asarray(x, float)) for x in (A_d, C, Q_d, R))
    try:
        P = scipy.linalg.solve_discrete_are(A_d.T, C.T, Q_d, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"the Kalman predictor's Riccati equation has no solution: {exc}"
                          ) from None
    P = 0.5 * (P + P.T)
    S = C @ P @ C.T + R
    S = 0.5 * (S + S.T)
    L = A_d @ P @ C.T @ np.linalg.inv(S)
    mu, U = np.linalg.eigh(S)
    if not mu[0] > 0:
        raise DesignError("the Kalman innovations' covariance is not positive definite")
    W = (U / np.sqrt(mu)) @ U.T
    W = 0.5 * (W + W.T)
    F = A_d - L @ C
    eig = np.linalg.eigvals(F)
    if not np.max(np.abs(eig)) < 1.0:
        raise DesignError("the Kalman predictor is not stable")
    return ObserverDesign(L=L, W=W, H=W @ C, eigenvalues=eig, T=np.eye(A_d.shape[0]))


def seed_prior(A_d: np.ndarray, C: np.ndarray, Q_d: np.ndarray, R: np.ndarray,
               n_plant: int, gust_prior: float = 1.0) -> np.ndarray:
    """The error covariance P_0 of a predictor seeded from one measurement, xhat_0 = C^+ y_0
    (``engine``): blockdiag(C^+ R C^+', gust_prior P_g), the plant states' error the sensor
    noise through C^+ (C its first ``n_plant`` columns) and the unmeasured shaping-filter
    states (:func:`augment_gusts`) at 0, their error ``gust_prior`` times the gusts'
    stationary covariance P_g (A_g P_g A_g' + Q_g = P_g). Used by :func:`kalman_start` and
    the turbulence schedule's start-up (``design._schedule``)."""
    import scipy.linalg
    A_d, C, Q_d, R = (np.atleast_2d(np.asarray(x, float)) for x in (A_d, C, Q_d, R))
    n = A_d.shape[0]
    P0 = np.zeros((n, n))
    Cp = np.linalg.pinv(C[:, :n_plant])
    P0[:n_plant, :n_plant] = Cp @ R @ Cp.T
    if n > n_plant:
        Pg = scipy.linalg.solve_discrete_lyapunov(A_d[n_plant:, n_plant:],
                                                  Q_d[n_plant:, n_plant:])
        P0[n_plant:, n_plant:] = float(gust_prior) * 0.5 * (Pg + Pg.T)
    return P0


def kalman_recursion(A_d: np.ndarray, C: np.ndarray, Q_d: np.ndarray, R: np.ndarray,
                     P0: np.ndarray) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The time-varying Kalman predictor of (A_d, C, Q_d, R) from a seed whose error
    covariance is ``P0`` (:func:`seed_prior`): yields (L_k, S_k, W_k) for the k-th tested
    sample after the seed, k = 0, 1, ... (without end), from the first prediction's
    P_0^- = A_d P0 A_d' + Q_d (the seed sample's innovation is ~0: no update at it) by

        S_k = C P_k C' + R,   L_k = A_d P_k C' S_k^-1,   W_k = S_k^-1/2 (symmetric root),
        P_(k+1) = A_d P_k A_d' + Q_d - L_k S_k L_k'

    (Kalman 1960; Anderson & Moore, *Optimal Filtering*, 1979, ch. 3; P_k and S_k symmetrised
    at each step). The one recursion of :func:`kalman_start` (the Kalman residual's start) and
    of the turbulence schedule's calm predictor (``schedule.startup``), which stop it on their
    own rules."""
    A_d, C, Q_d, R = (np.atleast_2d(np.asarray(x, float)) for x in (A_d, C, Q_d, R))
    P = A_d @ np.asarray(P0, float) @ A_d.T + Q_d
    while True:
        P = 0.5 * (P + P.T)
        S = C @ P @ C.T + R
        S = 0.5 * (S + S.T)
        L = A_d @ P @ C.T @ np.linalg.inv(S)
        mu, U = np.linalg.eigh(S)
        W = (U / np.sqrt(mu)) @ U.T
        W = 0.5 * (W + W.T)
        yield L, S, W
        P = A_d @ P @ A_d.T + Q_d - L @ S @ L.T


def kalman_start(A_d: np.ndarray, C: np.ndarray, Q_d: np.ndarray, R: np.ndarray,
                 n_plant: int, steady: ObserverDesign, max_samples: int,
                 gust_prior: float = 1.0, rtol: float = KALMAN_START_RTOL
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The time-varying Kalman predictor from the observer's seed until its steady state.

    The predictor is (re)seeded from one measurement, xhat_0 = C^+ y_0 (``engine``): the
    plant states' error is then the sensor noise through C^+, e_0 = -C^+ v_0 (a diffuse prior
    on them, exact for a square C), and the unmeasured shaping-filter states (the gusts,
    :func:`augment_gusts`) start at 0, their error the gusts' stationary covariance P_g
    (A_g P_g A_g' + Q_g = P_g). The seed sample's innovation is C (x_0 - xhat_0) ~ 0, so the
    first prediction's error covariance is P_1 = A_d P_0 A_d' + Q_d with
    P_0 = blockdiag(C^+ R C^+', P_g), much larger than the steady state's P on the heading
    (R_psi against a well-filtered integral of r) and roll rate. With the steady gain L the
    first innovations are then larger than S and correlated (docs/results/detection.md, "The
    Kalman residual's start": on the JSBSim Aerosonde's design the heading's up to 1.7 S,
    decaying over ~20 samples at 100 Hz): a 2 sigma SPRT fired on them. The exact predictor
    from that P_1 (Kalman 1960; Anderson & Moore, *Optimal Filtering*, 1979, ch. 3) has white
    innovations e_k with covariance
    S_k = C P_k C' + R at every sample,

        L_k = A_d P_k C' S_k^-1,   P_(k+1) = A_d P_k A_d' + Q_d - L_k S_k L_k',   r_k = S_k^-1/2 e_k

    (the symmetric root, as :func:`kalman_design`'s W), and P_k -> P, L_k -> L, S_k -> S.

    Returns (L_k (N, n, m), W_k (N, p, m)) for the k-th tested sample after a seed, k < N,
    N the first k at which both are within ``rtol`` (relative to the largest entry) of
    ``steady``'s L and W, at most ``max_samples``; from the N-th sample on the steady ones.
    ``n_plant``: the plant's states (the first ones; the rest are the shaping filters);
    ``gust_prior`` (0..1): the shaping-filter states' prior is ``gust_prior`` P_g (1: a seed in
    developed turbulence, a re-seed after a gap; 0: gusts known to be 0 at the seed, the
    measurement's noise alone)."""
    A_d, C, Q_d, R = (np.atleast_2d(np.asarray(x, float)) for x in (A_d, C, Q_d, R))
    n = A_d.shape[0]
    Ls, Ws = [], []
    tol_L = rtol * float(np.abs(steady.L).max())
    tol_W = rtol * float(np.abs(steady.W).max())
    steps = kalman_recursion(A_d, C, Q_d, R, seed_prior(A_d, C, Q_d, R, n_plant, gust_prior))
    for L, _S, W in itertools.islice(steps, int(max_samples)):
        if (np.abs(L - steady.L).max() <= tol_L and np.abs(W - steady.W).max() <= tol_W):
            break
        Ls.append(L)
        Ws.append(W)
    m, p = C.shape[0], steady.W.shape[0]
    if not Ls:
        return np.zeros((0, n, m)), np.zeros((0, p, m))
    return np.array(Ls), np.array(Ws)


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
