"""Robustness of the residual test to a plant that is not its design model (pure, batch-shaped).

Two terms, both configured in ``[robust]`` (issue 12; chosen by measurement, ``ftc-eval
robustness``):

1. **Model-error bound (adaptive threshold)**, after Emami-Naeini, Akhter & Rock (1988) and
   Frank & Ding (1997): the residual's response to a model error grows with the state and input
   excitation. Let every nonzero entry of M = [A B] be off by its own constant relative error
   delta_e, |delta_e| <= ``uncertainty``. To first order in delta the sampled plant
   [A_d B_d] = the top rows of expm([[A, B], [0, 0]] T) is off by

       [dA_d dB_d] = sum_e delta_e D_e,    D_e = M_e L(M T, E_e T)[:n]                      (1)

   with E_e the unit matrix of entry e and L(X, E) the Frechet derivative of expm at X in the
   direction E (``scipy.linalg.expm_frechet``). Each decoupled channel (row h_i of H = W C, a
   left eigenvector of F with pole z_i) gets the extra input g_k = h_i (dA_d x_k + dB_d u_k)
   (``whitening``: s_{k+1} = z_i s_k + g_k + ...), and through the channel's steady-state
   innovations filter (gain K_i, variance S_i) its normalised innovation carries

       eta^m_k = sum_e delta_e phi_{i,e,k},
       phi_{i,e,k} = a_i phi_{i,e,k-1} + c_{i,e} [x_k; u_k] / sqrt(S_i),
       a_i = z_i - K_i,  c_{i,e} = h_i D_e                                                  (2)

   so |eta^m_k| <= uncertainty * sum_e |phi_{i,e,k}|: the worst case over every plant of the
   family, exact to first order in delta (the filters run on the signed signals: state jitter
   averages out in them before the absolute value). The detector knows x only through its
   measurements: x_k is taken as C^+ y_k (unbiased; its sensor noise averages out in the
   filters too; the observer's own xhat was measured worse: its error is the disturbance's slow
   response the decoupled residual is built not to see, and (dA_d) times that error is the
   leak), and u_k as the input flown over the period that produced the sample (the reported
   applied input, else the command held); the bound is scaled by ``gain`` (1 = that worst
   case):

       b_{i,k} = gain * uncertainty * sum_e |phi_{i,e,k}|                                  (3)

   The SPRT (``sprt.update(..., bound=b)``) then tests each side against the least favourable
   mean the model error allows: the positive side accumulates M (eta - b - M/2), the negative
   side M (-eta - b - M/2). Whenever |eta^m| <= b, each side is dominated by the same test on
   the sensor-noise part alone, so the false-alarm rate is at most the nominal one; a fault is
   found once its mean effect exceeds b + M/2.

2. **Unmodelled process noise**: ``process_psd`` (per state derivative, two-sided intensity,
   (state unit / s)^2 s) added to the residual's noise model, held per period like the modelled
   disturbance: Q_u = Gd diag(psd / T) Gd' with Gd the ZOH of the identity over T (exact, one
   matrix exponential). Every channel's whitening filter takes h_i Q_u h_i' into account
   (``whitening.make_params``, argument ``Q_extra``), so a gust outside span(E) is noise the
   test expects instead of evidence of a fault. (The isolation keeps the sensor-noise
   covariance: Q_u lies mostly along the aileron's direction, and weighting the surfaces' GLR
   with it turned aileron faults into rudder ones at 1 kHz.) That costs sensitivity wherever
   there is no such noise, so with ``adaptive`` both noise models run side by side (two
   whitening filters per channel, each with its own bound) and the test reads the innovations
   of the one that has explained the recent residuals better (:func:`select`: discounted
   log-likelihoods over ``memory_s``, a hysteresis of ``switch_nats``, each sample's |eta|
   clipped at ``clip_sigma``; frozen while a fault is declared). A row starts on the
   process-noise model (the cautious one) and keeps its choice across estimator re-seeds and
   ``Core.reset``.

What a step computes differently from a core without ``[robust]`` (``engine`` the reference,
``kernel`` mirrors it to 1e-12, ``tests/test_kernel.py``), per row:

* whitening: model 0 (``design.whitening``) as before; with ``design.whitening_alt`` (model 1,
  process noise in q) a second filter state (s, P) on the same residual, reset at a seed like
  the first;
* bound: ``phi_j, b_j = update(design.bound[_alt], phi_j, C^+ y, u_flown)`` per model
  (eqs. 2-3; phi (B, p, entries) and b reset to 0 at a seed), before the SPRT, on rows where
  the test runs (``u_flown``: the input of the period just flown, after ``_apply_input``);
* the test input: eta and b of the model in use (``sel``; always 0 without an alternative, 1
  with a fixed one); the SPRT increment of side s in {+1, -1} is ``M (s eta - b - M / 2)``
  instead of ``M (s eta - M / 2)``; ``StepResult.innovation`` and ``.bound`` are that eta, b;
* after the SPRT (adaptive only): ``ll, sel = select(design.noise, ll, sel, eta_0, S_0, eta_1,
  S_1, run & ~fault)`` with ``fault`` the declaration before this sample's decision.

With ``uncertainty = 0`` or ``gain = 0`` the bound is identically 0 (the previous step exactly),
and ``process_psd = 0`` leaves the whitening and isolation parameters unchanged (one model).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

__all__ = ["BoundParams", "make_params", "entry_columns", "make_predictor_params", "init", "update",
           "steady_gain", "sensitivities", "process_cov", "NoiseParams", "select",
           "glr_allowance"]


@dataclass(frozen=True)
class BoundParams:
    """Per channel (p,): ``a`` = z_i - K_i; ``c`` (p, e, n + k) the coefficients c_{i,e} of
    eq. (2) over 1/sqrt(S_i), one per nonzero entry e of [A B]; ``scale`` = gain * uncertainty;
    ``active`` False when the bound is identically zero.

    The predictor form (:func:`make_predictor_params`, the Kalman residual) carries the model
    error through the predictor's error dynamics instead: ``F`` (ns, ns) the error transition,
    ``c`` (ns, e, n + k) the padded D_e, ``out`` (p, ns) the normalised innovation's map of the
    error (H / margin); ``a`` is then unused (zeros); ``glr_ratio`` the GLR's allowance over
    the SPRT's bound (:func:`glr_allowance`; 0: the GLR does not allow for it)."""
    a: np.ndarray
    c: np.ndarray
    scale: float
    active: bool
    F: np.ndarray | None = None
    out: np.ndarray | None = None
    glr_ratio: float = 0.0


def steady_gain(z, q, rm, g, iters: int = 100000, tol: float = 1e-15
                ) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state (K, S) of the scalar innovations filters of ``whitening`` (per channel):
    the fixed point of P <- z^2 P + q - K^2 S, K = (z P + g) / S, S = P + rm."""
    z, q, rm, g = (np.asarray(v, float) for v in (z, q, rm, g))
    P = q / np.maximum(1.0 - z ** 2, 1e-12)
    for _ in range(iters):
        S = P + rm
        K = (z * P + g) / S
        Pn = z * z * P + q - K * K * S
        if np.all(np.abs(Pn - P) <= tol * np.maximum(np.abs(P), 1e-300)):
            P = Pn
            break
        P = Pn
    S = P + rm
    return (z * P + g) / S, S


def sensitivities(A: np.ndarray, B: np.ndarray, T: float,
                  entries: np.ndarray | None = None) -> np.ndarray:
    """D_e (e, n, n + k) of eq. (1): the first-order change of [A_d B_d] per unit relative error
    of each nonzero entry of [A B] (row-major order); ``entries`` (n, n + k) bool, optional: only
    those entries are uncertain (default every nonzero one)."""
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    n, k = A.shape[0], B.shape[1]
    M = np.zeros((n + k, n + k))
    M[:n, :n] = A
    M[:n, n:] = B
    use = np.ones((n, n + k), bool) if entries is None else np.asarray(entries, bool)
    out = []
    for r in range(n):
        for j in range(n + k):
            if M[r, j] == 0.0 or not use[r, j]:
                continue
            Ee = np.zeros_like(M)
            Ee[r, j] = M[r, j] * T
            out.append(scipy.linalg.expm_frechet(M * T, Ee, compute_expm=False)[:n])
    return np.array(out).reshape(-1, n, n + k)


def entry_columns(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(e,) the column in [A B] of each uncertain entry of :func:`sensitivities` (every nonzero
    one, row-major): < n an entry of A, >= n one of B."""
    M = np.hstack([np.asarray(A, float), np.asarray(B, float)])
    return np.nonzero(M != 0.0)[1]


def make_params(z, H, A, B, T: float, K, S, uncertainty: float, gain: float,
                b_ratio=1.0) -> BoundParams:
    """Bound parameters of eqs. (2)-(3) from the design (z, H = W C, continuous A and B, period
    T) and the whitening's steady-state gain K and variance S per channel. ``b_ratio`` (one
    value, or one per input: [aileron, rudder]): the entries of column j of B are allowed
    ``b_ratio_j`` times the gain of A's (their coefficients c_(i,e) scaled by it: b = gain *
    uncertainty * (sum_(e in A) |phi_e| + sum_(e in B) b_ratio_(j(e)) |phi_e|); 1 = eq. 3)."""
    z, K, S = (np.asarray(v, float) for v in (z, K, S))
    D = sensitivities(A, B, T)                                       # (e, n, n + k)
    n, k = np.asarray(A).shape[0], np.asarray(B).shape[1]
    ratio = np.broadcast_to(np.asarray(b_ratio, float).reshape(-1), (k,))
    if np.any(ratio != 1.0):
        col = entry_columns(A, B)
        D = D * np.where(col >= n, ratio[np.maximum(col - n, 0)], 1.0)[:, None, None]
    c = np.einsum("pn,enm->pem", np.asarray(H, float), D) / np.sqrt(S)[:, None, None]
    return BoundParams(a=z - K, c=c, scale=float(gain) * float(uncertainty),
                       active=bool(gain > 0 and uncertainty > 0))


def make_predictor_params(F: np.ndarray, H: np.ndarray, A: np.ndarray, B: np.ndarray,
                          T: float, margin, uncertainty: float,
                          entries: np.ndarray | None = None,
                          glr_uncertainty: float = 0.0) -> BoundParams:
    """Bound parameters of the Kalman residual: the model error carried through the predictor's
    error dynamics (eq. 4).

    On the flown plant x_(k+1) = (A_d + dA_d) x_k + (B_d + dB_d) u_k the predictor's error
    e = x_o - xhat (augmented state, F = A_o - L C_o) obeys e_(k+1) = F e_k + P [dA_d dB_d]
    [x_k; u_k] + noise terms, P (n_o, n) the plant rows of the augmented state; its normalised
    innovations eta = H e / margin (H = W C_o) then carry, per uncertain entry e of [A B]
    (eq. 1),

        eta^m_k = sum_e delta_e out phi_(e,k),
        phi_(e,k) = F phi_(e,k-1) + P D_e [x_k; u_k],      out = diag(1/margin) H        (4)

    so |eta^m_(i,k)| <= uncertainty * sum_e |out_i phi_(e,k)| (first order in delta): what
    the model error actually leaks into each innovation channel at each frequency, the part
    the predictor explains by its gust states included (a slow error is mostly absorbed by
    them; the raw D_e [x; u] is not what reaches the innovations). ``H`` (p, n_o), ``A``,
    ``B`` the continuous plant model, ``margin`` (p,) the innovations' assumed std
    (``design.innovation_margin``), ``entries`` the uncertain ones (``sensitivities``).
    ``uncertainty`` is the scale of eq. (3) (gain * relative error) on the SPRT;
    ``glr_uncertainty`` the GLR's (:func:`glr_allowance`; 0: none; needs ``uncertainty`` > 0)."""
    F = np.asarray(F, float)
    n_o = F.shape[0]
    D = sensitivities(A, B, T, entries)                              # (e, n, n + k)
    n = D.shape[1]
    c = np.zeros((n_o, D.shape[0], D.shape[2]))
    c[:n] = D.transpose(1, 0, 2)
    out = np.asarray(H, float) / np.asarray(margin, float).reshape(-1, 1)
    if glr_uncertainty > 0 and not uncertainty > 0:
        raise ValueError("the GLR's model-error allowance needs the SPRT's bound (uncertainty > 0)")
    return BoundParams(a=np.zeros(n_o), c=c, scale=float(uncertainty),
                       active=bool(uncertainty > 0 and D.shape[0] > 0), F=F.copy(), out=out,
                       glr_ratio=float(glr_uncertainty) / float(uncertainty)
                       if uncertainty > 0 else 0.0)


def init(batch: int, params: BoundParams) -> np.ndarray:
    """Filter state phi (batch, p, e) of eq. (2) ((batch, ns, e) of eq. 4): 0."""
    return np.zeros((batch,) + params.c.shape[:2])


def update(params: BoundParams, phi: np.ndarray, x: np.ndarray, u: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray]:
    """One step of eqs. (2)-(3) (or 4): ``phi`` (B, p, e) (or (B, ns, e)), state ``x`` (B, n)
    (C^+ y), input ``u`` (B, k) -> (new phi, bound b (B, p) in innovation standard
    deviations)."""
    zu = np.concatenate([x, u], axis=1)
    if params.F is None:
        phi = params.a[:, None] * phi + np.einsum("pem,bm->bpe", params.c, zu)
        return phi, params.scale * np.abs(phi).sum(axis=-1)
    assert params.out is not None, "the predictor form has its output map"
    phi = np.einsum("st,bte->bse", params.F, phi) + np.einsum("sem,bm->bse", params.c, zu)
    return phi, params.scale * np.abs(np.einsum("ps,bse->bpe", params.out, phi)).sum(axis=-1)


def glr_allowance(psi: np.ndarray, bound: np.ndarray) -> np.ndarray:
    """What the model-error bound allows a GLR numerator per sample: sum_i |psi_i| b_i.

    The GLR of a signature psi sums psi(s)' eta over the samples since its onset candidate;
    a model-error mean |m_i| <= b_i moves that sum by at most sum_s sum_i |psi_i(s)| b_i,
    so the test reads max(0, |sum| - allowance) (the least favourable model error, as the
    SPRT's eq. 3). ``psi`` (B, G, J, p) the signatures at each candidate's age, ``bound``
    (B, p) (the SPRT's bound times ``BoundParams.glr_ratio``) -> (B, G, J)."""
    return np.einsum("bgjp,bp->bgj", np.abs(psi), bound)


def process_cov(A: np.ndarray, psd, T: float) -> np.ndarray:
    """Q_u (n, n): covariance per sample of white process noise of intensity ``psd`` (n,) on the
    state derivatives, held over each period T (variance psd / T): Gd diag(psd / T) Gd',
    Gd = int_0^T exp(A s) ds (exact, from one matrix exponential)."""
    A = np.asarray(A, float)
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = A
    M[:n, n:] = np.eye(n)
    Gd = scipy.linalg.expm(M * T)[:n, n:]
    return Gd @ np.diag(np.asarray(psd, float) / T) @ Gd.T


@dataclass(frozen=True)
class NoiseParams:
    """Choice between the sensor-noise-only residual noise model (0) and the one with the
    unmodelled process noise (1), by their recent likelihood (``select``): ``decay`` per
    sample of the log-likelihood memory (exp(-T / memory_s)), ``switch_nats`` the hysteresis,
    ``clip`` (sigmas) the largest |eta| one sample may contribute (a fault's large innovations
    are the SPRT's to judge, not evidence about the noise)."""
    decay: float
    switch_nats: float
    clip: float


def select(params: NoiseParams, ll: np.ndarray, sel: np.ndarray, eta0, S0, eta1, S1,
           active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One step of the noise-model choice. ``ll`` (B, 2) discounted log-likelihoods,
    ``sel`` (B,) the model in use; ``eta_j`` (B, p) normalised innovations and ``S_j`` (p,) or
    (B, p) variances of model j's whitening filters; rows with ``active`` False keep theirs.

        ll_j <- decay ll_j + sum_i -(ln S_j,i + min(eta_j,i^2, clip^2)) / 2
        sel  <- 1 where ll_1 - ll_0 > switch_nats,  0 where ll_0 - ll_1 > switch_nats
    """
    c2 = params.clip ** 2
    l0 = -0.5 * (np.log(S0) + np.minimum(eta0 * eta0, c2)).sum(axis=-1)
    l1 = -0.5 * (np.log(S1) + np.minimum(eta1 * eta1, c2)).sum(axis=-1)
    new = params.decay * ll + np.stack([l0, l1], axis=-1)
    diff = new[:, 1] - new[:, 0]
    nsel = np.where(diff > params.switch_nats, 1, np.where(-diff > params.switch_nats, 0, sel))
    act = np.asarray(active, bool)
    return np.where(act[:, None], new, ll), np.where(act, nsel, sel)
