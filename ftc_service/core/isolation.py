"""Fault isolation (which surface) and classification (what kind) from the decoupled residual.

Each residual channel obeys ``s_{k+1} = z_i s_k + h_i B_d f_k + noise`` (see ``whitening``), so
the residual increment

    rho_k = r_k - Z r_{k-1} = G f_{k-1} + n_k,     G = H B_d  (p x 2),  Cov(n) = Sigma

is a direct, one-sample measurement of the equivalent additive surface fault f = delta - u
(rad) through two known directions, one per surface (directional residuals). Per sample:

* the generalised likelihood ratio of "aileron only" against "rudder only" is the difference of
  the weighted least-squares misfits ``chi2_j = min_f |rho - g_j f|^2_Sigma^-1``; summed over the
  samples since detection it isolates the surface (``isolate``);
* the fit gives ``f_j`` with variance ``1 / (g_j' Sigma^-1 g_j)``.

Isolation at declaration (``declare``). The detection is made on the evidence the SPRT tests
gathered since their last restart, so the surface named with the declaration is judged on the
same samples: over a window of n increments the sum S = sum_k rho_k has mean g_j F, with
F = sum_k f_k whatever the fault's shape (a step, a ramp, a pulse of one sign), and covariance

    Omega_n = n Sigma + (n - 1) (D R W' + W R D')       (n_k = W v_k + D v_(k-1) is MA(1))

so the GLR of "surface j, any F" is ``lambda_j = (g_j' Omega_n^-1 S)^2 / (g_j' Omega_n^-1 g_j)``
(twice the log-likelihood gain over "no fault"). The declaration names the hypothesis of the
largest lambda over the candidate windows (the windows of the SPRT tests of the channels that
fired) and the hypotheses: a joint maximum-likelihood choice of onset window and surface, always
a definite answer. Hypotheses are the columns of ``G``; today both are surfaces (aileron,
rudder), so a surface fault is always named. A later non-surface hypothesis (a sensor fault, a
column of its own signature) would be the only way to name no surface: ambiguity between surfaces
never does.

Confirmation after the declaration, two GLRs, each decisive beyond ``2 ambiguity_nats``: the
window-sum GLR above over the *episode window* (the declaration's winning window, grown by every
sample since: strong for a fault of one sign, a step of 0.01 rad on the weak rudder direction is
10 sigma after 40 samples) decides first; where it is not decisive (a zero-mean f such as a float
or a loss, f = -u or (g - 1) u) the summed per-sample misfits chi2_j decide. (The chi2 sum treats
the MA(1) increments as independent, so alone it is over-confident: it overturned a right
declaration of a 0.01 rad rudder step in 39 % of runs, against under 1 % with the episode GLR.)

The kind follows from the shape of f_j against the applied command u_j over a window after the
detection (``classify``), each a linear least-squares fit, compared by BIC:

| kind         | model of f_j                    | parameters |
|--------------|---------------------------------|------------|
| abrupt       | c                               | 1 |
| incipient    | c0 + c1 t                       | 2 |
| intermittent | c for t < tau, then 0           | 2 |
| stuck        | c - u_j  (surface frozen at c)  | 1 |
| float        | -u_j     (surface at 0)         | 0 |
| loss         | g u_j    (effectiveness 1 + g)  | 1 |

``unknown`` when fewer than ``min_samples`` samples are in, or the best does not beat every
rival by ``ambiguity_nats`` (a model that contains the best as a special case, e.g. a ramp
containing a step, is no rival: BIC already charged it for its extra parameter).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["KINDS", "UNKNOWN", "IsolationParams", "make_params", "increment", "estimate",
           "declare", "classify"]

KINDS = ("abrupt", "incipient", "intermittent", "stuck", "float", "loss", "unknown")
UNKNOWN = KINDS.index("unknown")
_NPARAM = np.array([1, 2, 2, 1, 0, 1])
# _CONTAINS[c, b]: model c contains model b as a special case (so c cannot make b ambiguous):
# incipient (c1 = 0) and intermittent (tau = N) contain abrupt; stuck (c = 0) and loss (g = -1)
# contain float.
_CONTAINS = np.zeros((6, 6), bool)
_CONTAINS[1, 0] = _CONTAINS[2, 0] = _CONTAINS[3, 4] = _CONTAINS[5, 4] = True


@dataclass(frozen=True)
class IsolationParams:
    Z: np.ndarray            # (p,) channel poles
    G: np.ndarray            # (p, 2) fault directions H B_d
    Sigma_inv: np.ndarray    # (p, p)
    var: np.ndarray          # (2,) variance of each single-surface estimate, rad^2
    SiG: np.ndarray          # (p, 2) Sigma^-1 G
    min_samples: int
    ambiguity_nats: float
    Sigma: np.ndarray        # (p, p) Cov(n_k) of one increment
    lag: np.ndarray          # (p, p) D R W' + W R D': Cov(n_k, n_k+1) + its transpose


def make_params(Z, H, W, L, B_d, R, min_samples: int, ambiguity_nats: float) -> IsolationParams:
    Z = np.asarray(Z, float)
    G = H @ B_d
    D = -(H @ L) - Z[:, None] * W
    Sigma = W @ R @ W.T + D @ R @ D.T
    Si = np.linalg.inv(Sigma)
    info = np.einsum("pj,pq,qj->j", G, Si, G)          # g_j' Sigma^-1 g_j
    cross = D @ R @ W.T
    return IsolationParams(Z=Z, G=G, Sigma_inv=Si, var=1.0 / info, SiG=Si @ G,
                           min_samples=min_samples, ambiguity_nats=ambiguity_nats,
                           Sigma=Sigma, lag=cross + cross.T)


def increment(params: IsolationParams, r: np.ndarray, r_prev: np.ndarray) -> np.ndarray:
    """Residual increments rho = r - Z r_prev (batch, p): G f of the period before, plus noise."""
    return r - params.Z * r_prev


def estimate(params: IsolationParams, r: np.ndarray, r_prev: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """Per-surface fault estimates f (batch, 2) rad and misfits chi2 (batch, 2) of one sample."""
    rho = increment(params, r, r_prev)
    # weighted LS per surface: f_j = g_j' S^-1 rho / (g_j' S^-1 g_j); misfit
    # |rho - g_j f_j|^2_S^-1 = rho' S^-1 rho - f_j^2 (g_j' S^-1 g_j)
    gs = rho @ params.SiG                                        # (B, 2)
    f = gs * params.var
    rr = np.einsum("bp,pq,bq->b", rho, params.Sigma_inv, rho)
    chi2 = rr[:, None] - gs * f
    return f, chi2


def declare(params: IsolationParams, S: np.ndarray, n: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The hypothesis to name with a declaration, from candidate evidence windows.

    Parameters
    ----------
    S : (batch, c, p) sums of the increments ``rho`` over each of c candidate windows.
    n : (batch, c) number of increments in each window; 0 = no candidate (ignored).

    Returns
    -------
    best : (batch,) index of the column of ``G`` (0 aileron, 1 rudder) with the largest GLR
        ``lambda_j = (g_j' Omega_n^-1 S)^2 / (g_j' Omega_n^-1 g_j)`` over all windows (module
        docstring); 0 for a row with no candidate at all (never happens after an alarm).
    glr : (batch, hypotheses) the largest lambda_j of each hypothesis over the windows.
    win : (batch,) the window of the winning lambda.
    """
    S = np.asarray(S, float)
    n = np.asarray(n)
    Bn, c, p = S.shape
    h = params.G.shape[1]
    nn = np.maximum(n, 1).astype(float)[..., None, None]
    Omega = nn * params.Sigma + (nn - 1.0) * params.lag                  # (batch, c, p, p)
    rhs = np.concatenate([S[..., None], np.broadcast_to(params.G, (Bn, c, p, h))], axis=-1)
    sol = np.linalg.solve(Omega, rhs)                                    # Omega^-1 [S, G]
    num = np.einsum("pj,bcp->bcj", params.G, sol[..., 0])                # g_j' Omega^-1 S
    den = np.einsum("pj,bcpj->bcj", params.G, sol[..., 1:])              # g_j' Omega^-1 g_j
    lam = np.where((n > 0)[..., None], num * num / den, -np.inf)        # (batch, c, h)
    glr = lam.max(axis=1)
    best = np.where(np.isfinite(glr).any(axis=1), np.argmax(glr, axis=1), 0)
    win = np.argmax(lam[np.arange(Bn), :, best], axis=1)
    return best, glr, win


def classify(params: IsolationParams, f: np.ndarray, u: np.ndarray, count: np.ndarray,
             T_s: float, var: np.ndarray) -> np.ndarray:
    """Kind index (batch,) from windows ``f``, ``u`` (batch, N) of the isolated surface.

    ``count`` (batch,) how many leading entries of each window are filled; ``var`` (batch,) the
    variance of one estimate (the noise floor of the fit).
    """
    B, N = f.shape
    idx = np.arange(N)
    mask = idx[None, :] < count[:, None]
    cnt = np.maximum(count, 1).astype(float)
    fm = np.where(mask, f, 0.0)
    um = np.where(mask, u, 0.0)
    t = np.where(mask, idx[None, :] * T_s, 0.0)

    def rss_const(y):
        mean = y.sum(1) / cnt
        return np.where(mask, (y - mean[:, None]) ** 2, 0.0).sum(1)

    def rss_line(y, x):
        xm = x.sum(1) / cnt
        ym = y.sum(1) / cnt
        sxx = np.where(mask, (x - xm[:, None]) ** 2, 0.0).sum(1)
        sxy = np.where(mask, (x - xm[:, None]) * (y - ym[:, None]), 0.0).sum(1)
        syy = np.where(mask, (y - ym[:, None]) ** 2, 0.0).sum(1)
        return syy - np.where(sxx > 0, sxy ** 2 / np.where(sxx > 0, sxx, 1.0), 0.0)

    def rss_prop(y, x):
        sxx = (x * x).sum(1)
        sxy = (x * y).sum(1)
        syy = (y * y).sum(1)
        return syy - np.where(sxx > 0, sxy ** 2 / np.where(sxx > 0, sxx, 1.0), 0.0)

    rss = np.empty((B, 6))
    rss[:, 0] = rss_const(fm)
    rss[:, 1] = rss_line(fm, t)
    # intermittent: pulse of height c on [0, tau), zero after; best tau in 1..count-1
    cs = np.cumsum(fm, 1)
    cs2 = np.cumsum(fm * fm, 1)
    total2 = cs2[np.arange(B), np.maximum(count - 1, 0)]
    n_in = idx[None, :] + 1.0
    rss_tau = total2[:, None] - cs ** 2 / n_in            # pulse covers samples 0..tau-1
    rss_tau = np.where(idx[None, :] < count[:, None] - 1, rss_tau, np.inf)
    rss[:, 2] = np.min(rss_tau, axis=1)
    su = np.where(mask, fm + um, 0.0)
    rss[:, 3] = rss_const(su)
    rss[:, 4] = (su * su).sum(1)
    rss[:, 5] = rss_prop(fm, um)
    floor = cnt * var
    bic = cnt[:, None] * np.log(np.maximum(rss, floor[:, None]) / cnt[:, None]) \
        + _NPARAM[None, :] * np.log(cnt)[:, None]
    bic = np.where(np.isfinite(bic), bic, np.inf)
    best = np.argmin(bic, axis=1)
    rows = np.arange(B)
    rivals = np.where(_CONTAINS[:, best].T | (np.arange(6)[None, :] == best[:, None]), np.inf, bic)
    gap = 0.5 * (rivals.min(axis=1) - bic[rows, best])
    kind = np.where((count >= params.min_samples) & (gap >= params.ambiguity_nats), best, UNKNOWN)
    return kind
