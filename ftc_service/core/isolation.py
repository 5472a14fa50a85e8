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
import scipy.linalg

__all__ = ["KINDS", "UNKNOWN", "IsolationParams", "make_params", "increment", "estimate",
           "window_cov", "declare", "classify", "onset_tables", "second_direction",
           "second_leak", "pair_estimator", "off_surface_basis", "off_surface", "trend_cov",
           "off_surface_trend", "sensor_shapes", "sensor_misfit"]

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
    # sensor steps (``onset_tables``; the left-EA residual only, None otherwise)
    S_jump: np.ndarray | None = None  # (p, m) W: a unit step on sensor i enters r as W e_i ...
    S_b: np.ndarray | None = None     # (p, m) c = -H L: ... and the channel states s as c e_i
    wK: np.ndarray | None = None      # (p, p) steady-state innovations filter of all channels
    wS: np.ndarray | None = None      # (p, p) ... and its innovation covariance


def make_params(Z, H, W, L, B_d, R, min_samples: int, ambiguity_nats: float) -> IsolationParams:
    Z = np.asarray(Z, float)
    G = H @ B_d
    D = -(H @ L) - Z[:, None] * W
    Sigma = W @ R @ W.T + D @ R @ D.T
    Si = np.linalg.inv(Sigma)
    info = np.einsum("pj,pq,qj->j", G, Si, G)          # g_j' Sigma^-1 g_j
    cross = D @ R @ W.T
    c = -(H @ L)
    Zm = np.diag(Z)
    P = scipy.linalg.solve_discrete_are(Zm, np.eye(Z.size), c @ R @ c.T, W @ R @ W.T,
                                        s=c @ R @ W.T)
    wS = P + W @ R @ W.T
    wK = np.linalg.solve(wS.T, (Zm @ P + c @ R @ W.T).T).T
    return IsolationParams(Z=Z, G=G, Sigma_inv=Si, var=1.0 / info, SiG=Si @ G,
                           min_samples=min_samples, ambiguity_nats=ambiguity_nats,
                           Sigma=Sigma, lag=cross + cross.T, S_jump=np.array(W, float),
                           S_b=c, wK=wK, wS=0.5 * (wS + wS.T))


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


def window_cov(params: IsolationParams, n: np.ndarray, g: np.ndarray | None = None
               ) -> np.ndarray:
    """Covariance (..., p, p) of the sum of ``n`` increments with ``g`` breaks among them:

        Omega_(n,g) = n Sigma + (n - 1 - g) lag

    (module docstring: the increments are MA(1), each correlated with the next by ``lag``). A
    break is an increment that does not follow the one before it in the window: the first
    tested sample after a gap, where the observer was re-seeded from the measurement
    (``engine``: a missing sample re-seeds it; ``r_prev`` = 0 then). That increment is
    ``D v_(k-1) + W v_k`` again (the seed error is -C^+ v, and W C C^+ = W for the left-EA
    observer), so Sigma holds, but it shares no noise with the increment before the gap. The
    increments are nearly a differenced white noise (lag ~ -Sigma), so a window across g gaps
    has ~ (1 + g) times the variance the consecutive formula says: without the breaks, every
    window-sum GLR across gaps was inflated by that factor (through a 20 %-loss link, a 0.3 rad
    aileron step had evidence off span(G) beyond ``sensor_off_nats`` and was named the p gyro).
    ``n`` (...) counts, ``g`` (...) breaks (default 0: consecutive increments)."""
    nn = np.maximum(np.asarray(n), 1).astype(float)
    k = nn - 1.0 if g is None else nn - 1.0 - np.asarray(g, float)
    return nn[..., None, None] * params.Sigma + k[..., None, None] * params.lag


def declare(params: IsolationParams, S: np.ndarray, n: np.ndarray,
            g: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The hypothesis to name with a declaration, from candidate evidence windows.

    Parameters
    ----------
    S : (batch, c, p) sums of the increments ``rho`` over each of c candidate windows.
    n : (batch, c) number of increments in each window; 0 = no candidate (ignored).
    g : (batch, c) breaks (gaps) among them (``window_cov``); default none.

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
    Omega = window_cov(params, n, g)                                     # (batch, c, p, p)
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


def onset_tables(params: IsolationParams, n_max: int, n_sig: np.ndarray,
                 after_seed: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Matched filters of a step on each surface and each sensor, on the residual's innovations.

    The residual channels together are, under H0, ``s_{k+1} = Z s_k + c v_k``, ``r_k = s_k +
    W v_k`` (``whitening``, c = -H L), whose steady-state innovations filter (gain ``wK``,
    ``s_hat_{k+1} = Z s_hat_k + wK eps_k``) gives white innovations eps (covariance ``wS``).
    A step f whose first affected sample is k0 enters them with a known shape psi_h(k - k0) f:
    a surface j feeds s (``s += g_j f``: error e_k0 = g_j, eps = e), a sensor i both r
    directly (``W e_i f``, thesis eq. 3.10: y = C x + f_s) and s (``c e_i f``), so eps_k0 =
    W e_i and e_(k0+1) = c e_i - wK W e_i; then e_(k+1) = (Z - wK) e_k + b_h - wK d_h.
    The GLR of hypothesis h with onset k0 after n samples is ``(sum_t psi_h(t)' wS^-1
    eps_(k0+t))^2 / sum_t psi_h(t)' wS^-1 psi_h(t)``, exact timing included: unlike a sum of
    increments (``declare``), which holds almost no timing (the increments are nearly a
    differenced white noise, so a sum over a window that holds a jump of the residual is
    explained as well by a small bias over the whole window).

    Hypothesis h's filter stops after ``n_sig[h]`` samples (psi_h(t) = 0 for t >= n_sig[h]):
    the step shows in its first samples, and some signatures (a heading or roll-angle offset,
    hardly observable once it has happened) decay so slowly that a longer filter mostly weighs
    the residual's slowest content, where the plant departs most from the noise model
    (measured on the thesis plant without a fault, 0.2 s filters: GLR mean 5.5 for phi and psi
    where the model says 1, 1.0-1.4 for the others; ``tests/test_core_sensor_faults.py``).

    ``after_seed``: the signatures of a step that began before the observer was re-seeded
    (``engine``: after any missing sample the next valid one re-seeds it, xhat = C^+ y, and
    restarts the innovations filter from 0), from the first tested sample after the seed. The
    seed measures the plant's state, so a surface fault shows afresh (e = g_j, as at an onset),
    while a sensor's offset is absorbed in the seed (s = -W e_i f there, W C C^+ = W) and shows
    only through the dynamics: e = Z s + c e_i = D e_i, psi = (W + D) e_i, no jump W e_i. After
    every seed a candidate's signature restarts so, whenever its onset was (a step's effect
    after a seed does not depend on when the step began).

    Returns ``Phi`` (n_max, p, 2 + m) = wS^-1 psi_h(t) and ``dinc`` (n_max, 2 + m) each
    sample's psi' wS^-1 psi (the GLR's denominator is their sum over a candidate's samples).
    """
    if params.S_jump is None or params.S_b is None or params.wK is None or params.wS is None:
        raise ValueError("onset_tables: the isolation has no sensor signatures (left-EA only)")
    Z, K, Si = params.Z, params.wK, np.linalg.inv(params.wS)
    p = Z.shape[0]
    m = params.S_jump.shape[1]
    b = np.concatenate([params.G, params.S_b], axis=1)                 # (p, H) into s
    d = np.concatenate([np.zeros((p, 2)), params.S_jump], axis=1)      # (p, H) into r
    F = np.diag(Z) - K
    # error at the onset (a surface: g_j; a sensor: none, its jump is in r), or after a seed
    e0 = params.S_b - Z[:, None] * params.S_jump if after_seed else np.zeros((p, m))
    e = np.concatenate([params.G, e0], axis=1)
    Phi = np.zeros((n_max, p, 2 + m))
    dinc = np.zeros((n_max, 2 + m))
    on = np.arange(n_max)[:, None] < np.asarray(n_sig)[None, :]         # (n_max, H)
    for t in range(n_max):
        psi = e + d
        Phi[t] = np.where(on[t], Si @ psi, 0.0)
        dinc[t] = np.where(on[t], np.einsum("ph,ph->h", psi, Si @ psi), 0.0)
        e = F @ e + b - K @ d
    return Phi, dinc


def second_direction(params: IsolationParams, j: int, signature: np.ndarray | None = None,
                     settle: int = 0, n_window: int = 1, f_max: float = 0.0,
                     Q_inc: np.ndarray | None = None) -> tuple[np.ndarray, float, float]:
    """Test direction for a fault on the other surface while surface ``j`` is faulted.

    A directional residual (``signature`` None: the left-EA one, whose increments see a fault
    as G f at every age): ``a = Si (g_o - g_j (g_j' Si g_o) / (g_j' Si g_j))``,
    ``Si = (Sigma + Q_inc)^-1``, has a' g_j = 0, so ``a' rho`` does not see surface j's fault
    whatever its shape (f_j enters rho only through g_j), and sees the other surface's as
    ``(a' g_o) f_o``. ``Q_inc`` (p, p): the increments' covariance from white process noise
    outside span(E) (``H Q_u H'``, ``Q_u = robust.process_cov`` of ``[robust] process_psd``:
    rho_k = r_k - Z r_(k-1) carries H w_(k-1), no lag), which the left-EA isolation's Sigma
    leaves out and the watch must expect: the watch runs for seconds after a first fault, and
    on the thesis airframe with linear-gust's unmodelled gusts the sensor-noise-only scale
    understated the variance of a window sum 13x (aileron first) to 38x (rudder first)
    (``a' H Q_g H'`` of the case's gusts against 1), naming a second surface in most runs.
    None: Sigma alone (the Kalman residual's Sigma = I already holds its process noise).

    A residual that is not directional (``signature`` (K, p, 2): the increments' response
    psi_h(t) to a unit step on surface h, t samples after its onset; the Kalman residual,
    ``design.glr_signatures``, whose predictor explains a held step partly by its gust states
    over the first ~0.1 s, so the direction of a step's residual turns from its first samples
    to its steady state): no fixed direction is blind to surface j at every age. The watch
    starts ``settle`` samples after j's onset at the earliest, and sums windows of 1 ..
    ``n_window`` samples; over such a window a step of j of size f (|f| <= ``f_max``, rad)
    adds ``f w_(s,n)`` to the window sum, ``w_(s,n) = sum_(s <= t < s + n) psi_j(t)`` (s >=
    settle). The direction is the matched filter of the other surface's mean signature over a
    window, ``gbar_o``, against the increments' long-run covariance plus that nuisance:

        a = Omega_j^-1 gbar_o,   Omega_j = Sigma + lag + f_max^2 mean_(s, n) w_(s,n) w_(s,n)' / n

    (the mean over starts s >= settle and lengths n, each window normalised as the GLR
    S^2 / n reads it). A fault of j of another shape is a sum of steps of successive ages (a
    drift: many small ones), each leaking as its step does (``second_leak``); the transient
    of j's own onset is what ``settle`` skips. On the Aerosonde's Kalman residual at 100 Hz
    (trim linearisation, ``second_leak`` of a step of the 0.35 rad limit, 0.1 s settle): 0.5
    with this direction, 207 with the plain projection above (678 from the onset), against the
    watch's threshold 2 ln(1 / alpha) = 41.4 (``tests/test_second_fault.py`` holds < 1 and
    > 41.4).

    Returns a scaled to unit long-run variance (a' (Sigma + Q_inc + lag) a = 1: the increments are
    MA(1), nearly a differenced white noise, so a sum of n of them has variance n - a' lag a,
    far less than n a' Sigma a), the mean ``a' g_o`` per rad and ``a' lag a``.
    """
    G, Si = params.G, params.Sigma_inv
    o = 1 - j
    gj, go = G[:, j], G[:, o]
    lr = params.Sigma + params.lag
    if Q_inc is not None:
        Q_inc = np.asarray(Q_inc, float)
        Si = np.linalg.inv(params.Sigma + Q_inc)
        lr = lr + Q_inc
    if signature is None:
        gt = go - gj * (gj @ Si @ go) / (gj @ Si @ gj)
        a = Si @ gt
    else:
        sig = np.asarray(signature, float)
        W, _ = _leak_windows(sig[:, :, j], settle, n_window)
        Om = lr + f_max ** 2 * (W.T @ W) / W.shape[0]
        a = np.linalg.solve(Om, sig[:n_window, :, o].mean(axis=0))
    a = a / np.sqrt(a @ lr @ a)
    return a, float(a @ go), float(a @ params.lag @ a)


def _leak_windows(psi: np.ndarray, settle: int, n_window: int) -> tuple[np.ndarray, np.ndarray]:
    """Window sums ``w_(s,n) / sqrt(n)`` (rows) of one surface's step signature psi (K, p)
    over starts s >= ``settle`` and lengths 1 .. ``n_window`` (every start and length up to 30
    samples beyond ``settle``, geometric steps after), and their lengths n."""
    K = psi.shape[0]
    cs = np.concatenate([np.zeros((1, psi.shape[1])), np.cumsum(psi, axis=0)])
    top = K - n_window
    if top < settle:
        raise ValueError(f"second_direction: the signature holds {K} samples, fewer than "
                         f"settle + n_window = {settle + n_window}")
    starts = np.unique(np.concatenate([np.arange(settle, min(settle + 30, top + 1)),
                                       np.round(np.geomspace(max(settle, 1), max(top, 1),
                                                             40)).astype(int)]))
    starts = starts[(starts >= settle) & (starts <= top)]
    lens = np.unique(np.concatenate([np.arange(1, min(30, n_window) + 1),
                                     np.round(np.geomspace(1, n_window, 40)).astype(int)]))
    s, n = np.meshgrid(starts, lens, indexing="ij")
    s, n = s.ravel(), n.ravel()
    return (cs[s + n] - cs[s]) / np.sqrt(n)[:, None], n


def second_leak(a: np.ndarray, signature: np.ndarray, j: int, settle: int, n_window: int,
                f: float) -> float:
    """The largest watch GLR ``(f a' w_(s,n))^2 / n`` a step of size f (rad) on surface j
    makes over the windows ``second_direction`` guards against (starts >= ``settle``, lengths
    1 .. ``n_window``), for ``a`` of unit long-run variance."""
    W, _ = _leak_windows(np.asarray(signature, float)[:, :, j], settle, n_window)
    return float(np.max((f * (W @ a)) ** 2))


def pair_estimator(params: IsolationParams) -> tuple[np.ndarray, np.ndarray]:
    """Both surfaces faulted: the joint weighted least-squares estimate of (f_a, f_r) from one
    increment, ``f = (G' Sigma^-1 G)^-1 G' Sigma^-1 rho``, as (2, p) rows to apply to rho, and
    the variance of each entry, diag((G' Sigma^-1 G)^-1) (rad^2). Unlike the single-surface
    ``estimate`` it is not biased by the other surface's fault: the second fault of a pair is
    classified on it (``classify``)."""
    G, Si = params.G, params.Sigma_inv
    info = G.T @ Si @ G
    return np.linalg.solve(info, G.T @ Si), np.diag(np.linalg.inv(info)).copy()


def off_surface_basis(params: IsolationParams) -> np.ndarray:
    """(p, p - 2) orthonormal basis Q of the increments' directions no surface fault reaches:
    ``Q' G = 0`` (the left null space of G)."""
    return scipy.linalg.null_space(params.G.T)


def off_surface(params: IsolationParams, Q: np.ndarray, S: np.ndarray, n: np.ndarray,
                g: np.ndarray | None = None) -> np.ndarray:
    """Evidence that a window holds something no surface fault can make: (batch,) the GLR

        E = z' (Q' Omega_n Q)^-1 z,   z = Q' S,

    of the window sum S (batch, p) of n (batch,) increments (``declare``'s Omega_n). A fault on
    either surface or both, of any shape (a step, a loss of effectiveness, a stuck or floating
    surface), enters every increment as G f, so Q' S has zero mean and E is chi-square with
    p - 2 degrees of freedom whatever the surface fault; a sensor fault enters as W e_i f at its
    onset and (W + D) e_i f after (a bias: ``onset_tables``; D = -H L - Z W), mostly outside
    span(G) for the rate gyros, partly for beta and phi, for psi only at its onset (a heading
    offset has W + D = 0). ``g`` (batch,) breaks among the increments (``window_cov``).
    0 for an empty window."""
    S = np.asarray(S, float)
    n = np.asarray(n)
    Omega = window_cov(params, n, g)                                    # (batch, p, p)
    M = np.einsum("pk,bpq,ql->bkl", Q, Omega, Q)
    z = S @ Q
    E = np.einsum("bk,bk->b", z, np.linalg.solve(M, z[..., None])[..., 0])
    return np.where(n > 0, E, 0.0)


def trend_cov(params: IsolationParams, t: np.ndarray) -> np.ndarray:
    """Covariance (..., p, p) of the trend ``z_t = sum_(m=0..t) (m - t/2) C_m`` of the partial
    sums ``C_m = rho_1 + ... + rho_m`` (C_0 = 0) of t consecutive increments
    (``off_surface_trend``): z_t = sum_k c_k rho_k with c_k = k (t + 1 - k) / 2, so (the
    increments are MA(1), ``window_cov``)

        Cov(z_t) = a_t Sigma + b_t lag = b_t (Sigma + lag) + (a_t - b_t) Sigma,
        a_t = sum_k c_k^2 = t (t+1) (t+2) (t^2 + 2t + 2) / 120,
        b_t = sum_k c_k c_(k+1) = (t+3) (t+2) (t+1) t (t-1) / 120,   a_t - b_t = t (t+1) (t+2) / 24

    (the second form: lag ~ -Sigma, and a_t ~ b_t ~ t^5 / 120, so the first cancels)."""
    tt = np.asarray(t, float)
    b = (tt + 3.0) * (tt + 2.0) * (tt + 1.0) * tt * (tt - 1.0) / 120.0
    dd = tt * (tt + 1.0) * (tt + 2.0) / 24.0
    return b[..., None, None] * (params.Sigma + params.lag) + dd[..., None, None] * params.Sigma


def off_surface_trend(params: IsolationParams, Q: np.ndarray, A1: np.ndarray, A2: np.ndarray,
                      t: np.ndarray) -> np.ndarray:
    """Evidence off span(G) in the *trend* of the window sums since a declaration: (batch,)

        T = z' (Q' Cov(z_t) Q)^-1 z,   z = Q' (A2 - t/2 A1),   A1 = sum_m C_m,  A2 = sum_m m C_m

    with C_m the sum of the first m increments after the declaration (``trend_cov``), i.e. the
    least-squares slope of the partial sums C_0 .. C_t (times sum (m - t/2)^2). As for
    ``off_surface``, a surface fault of any shape gives Q' C_m zero mean for every m, so T is
    chi-square with p - 2 dof whatever the surface fault; a sensor's after-effect (W + D) e_i f
    per increment (``sensor_shapes``) makes the partial sums a ramp. The window sum's evidence
    (``off_surface``) weighs only its end point, whose noise (W v at the last sample, fresh
    every sample) dominates the window sum's covariance for a gyro: the increments are nearly a
    differenced white noise. The slope uses every partial sum, so its evidence grows ~t^3 (the
    window sum's ~t^2) and its noise is not fresh every sample. Noise-free noncentrality of a
    0.05 rad/s p-gyro bias over the 0.2 s from its onset: window sum 5.9 / 6.1 / 6.2 at 100 /
    250 / 1000 Hz, the slope 23 / 54 / 206 (``tests/test_core_sensor_faults.py``
    ``test_off_surface_trend_...``). 0 for t < 2 (no slope yet)."""
    A1 = np.asarray(A1, float)
    A2 = np.asarray(A2, float)
    t = np.asarray(t)
    tt = np.maximum(t, 2)
    z = (A2 - 0.5 * tt[:, None] * A1) @ Q
    M = np.einsum("pk,bpq,ql->bkl", Q, trend_cov(params, tt), Q)
    T = np.einsum("bk,bk->b", z, np.linalg.solve(M, z[..., None])[..., 0])
    return np.where(t >= 2, T, 0.0)


def sensor_shapes(params: IsolationParams) -> tuple[np.ndarray, np.ndarray]:
    """(W, W + D), each (p, m): a fault ``f_k`` on sensor i enters the increments as
    ``W e_i f_k + D e_i f_(k-1)`` (``off_surface``: D = -H L - Z W), so the sum of n of them
    from its first affected sample is ``(W + D) e_i sum_(k < n - 1) f_k + W e_i f_(n-1)``."""
    if params.S_jump is None or params.S_b is None:
        raise ValueError("sensor_shapes: the isolation has no sensor signatures (left-EA only)")
    W = np.asarray(params.S_jump, float)
    return W, (1.0 - params.Z)[:, None] * W + params.S_b


def sensor_misfit(params: IsolationParams, shapes: tuple[np.ndarray, np.ndarray],
                  S: np.ndarray, n: np.ndarray, g: np.ndarray | None = None,
                  T: np.ndarray | None = None) -> np.ndarray:
    """How badly the best sensor bias or drift explains a window: (batch,) the least misfit

        S' Omega_n^-1 S - (a' Omega_n^-1 S)^2 / (a' Omega_n^-1 a)

    over the sensors i and the window sums ``a`` of a bias (``W e_i + (n - 1) (W + D) e_i``:
    a step from the window's first sample) and of a drift (``n W e_i + n (n - 1) / 2 (W + D)
    e_i``: a ramp from it) of S (batch, p), the sum of n (batch,) increments (``declare``'s
    Omega_n; ``shapes`` from ``sensor_shapes``). Chi-square with p - 1 degrees of freedom under
    that sensor fault; under a surface fault (any shape: S = G F) it grows with |F|^2 unless G F
    lies along some sensor's shape. Beside ``off_surface`` (the surface faults' misfit, p - 2
    dof) it tells a surface fault from a sensor bias or drift on the same window. 0 for an
    empty window.

    Across gaps (``g`` (batch,) breaks, ``window_cov``): a bias's sum is the same (after a
    re-seed its increments are (W + D) e_i f again: ``onset_tables`` ``after_seed``); a
    drift's is ``n W e_i + T (W + D) e_i`` with ``T`` (batch,) the sum of the increments'
    offsets in vehicle samples from the window's first (``n (n - 1) / 2``, the default, when
    no sample is missing): a ramp goes on through a gap."""
    W, V = shapes
    S = np.asarray(S, float)
    n = np.asarray(n)
    nn = np.maximum(n, 1).astype(float)
    Omega = window_cov(params, n, g)
    OiS = np.linalg.solve(Omega, S[..., None])[..., 0]                     # (batch, p)
    full = np.einsum("bp,bp->b", S, OiS)
    best = full.copy()
    tt = 0.5 * nn * (nn - 1.0) if T is None else np.asarray(T, float)
    for alpha, beta in ((np.ones_like(nn), nn - 1.0), (nn, tt)):
        A = alpha[:, None, None] * W + beta[:, None, None] * V               # (batch, p, m)
        OiA = np.linalg.solve(Omega, A)
        num = np.einsum("bpm,bp->bm", A, OiS)
        den = np.einsum("bpm,bpm->bm", A, OiA)
        fit = np.where(den > 1e-12, num * num / np.where(den > 1e-12, den, 1.0), 0.0)
        best = np.minimum(best, full - fit.max(axis=1))
    return np.where(n > 0, best, 0.0)
