"""Everything the core needs, designed once per (configuration, loop rate): ``design(cfg, rate)``.

Refuses designs that would not work: an observer or controller that does not close a stable
sampled loop raises :class:`config.ConfigError` naming the configuration key to change.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

import config

from . import isolation, lqg, mmst, observer, robust, schedule, sprt, whitening
from .model import DiscreteModel, discretise
from .whitening import WhiteningParams

__all__ = ["Design", "design", "MAX_WINDOW_SLOTS", "GLR_MAX_CANDIDATES", "GLR_SHAPE_KINDS",
           "glr_signatures", "glr_extra_nats", "glr_highpass", "glr_bias", "innovation_margin",
           "aero_entries"]

# The classification window keeps at most this many slots; at high rates each slot is the mean
# of several samples (same evidence, bounded cost).
MAX_WINDOW_SLOTS = 100
# Kalman residual: the isolation's surface directions average a step's residual over this, s
ISOLATION_SIGNATURE_S = 0.05


@dataclass(frozen=True)
class Design:
    cfg: config.Config
    rate_hz: float
    model: DiscreteModel
    obs: observer.ObserverDesign
    z: np.ndarray                       # (p,) residual channel poles
    whitening: WhiteningParams           # (the field's name hides the module here)
    sprt: sprt.SprtParams
    bound: robust.BoundParams           # model-error bound on the innovations (adaptive threshold)
    whitening_alt: WhiteningParams | None   # with the unmodelled process noise
    bound_alt: robust.BoundParams | None
    noise: robust.NoiseParams | None    # choice between the two (None: fixed)
    isolation: isolation.IsolationParams
    bank: tuple[lqg.BankModel, ...]
    mmst: mmst.MmstParams
    C_pinv: np.ndarray                  # (n, m) plant state from a measurement, C^+ y
    # the FDI observer's model: the plant's (left-EA) or augmented with the turbulence's
    # shaping-filter states (Kalman residual): (n_o, n_o), (n_o, 2), (m, n_o), (n_o, m)
    obs_A_d: np.ndarray
    obs_B_d: np.ndarray
    obs_C: np.ndarray
    obs_C_pinv: np.ndarray              # observer (re)initialisation xhat = C_o^+ y
    clear_samples: int
    # the Kalman residual: a declared fault clears only once the bank's nominal model explains
    # the recent samples better than the model in use (``engine._decide``)
    clear_on_nominal: bool
    window: int                         # slots of the classification window
    window_block: int                   # samples averaged into one slot
    authority_horizon_s: float
    authority_persist: int              # samples the authority shortfall must last
    # the GLR on the Kalman residual's innovations (``glr_signatures``; None = off):
    # signatures (N, J, p), their cumulative energy (N, J), threshold nats per signature (J,),
    # candidate stride;
    # signature s is a fault of shape ``[sprt] glr_shapes[s // 2]`` on surface s % 2, and
    # glr_kind[s] the index in ``isolation.KINDS`` of that shape (step: abrupt, ramp: incipient)
    glr_psi: np.ndarray | None = None
    glr_den: np.ndarray | None = None
    glr_nats: np.ndarray | None = None
    glr_stride: int = 1
    glr_kind: np.ndarray | None = None
    # the GLR's input less its slow mean (``[sprt] glr_highpass_s``, :func:`glr_highpass`):
    # per channel (p,) the mean's gain 1 - exp(-T / tau) (0: none); None = off everywhere
    glr_hp: np.ndarray | None = None
    # the onset gate (``[sprt] glr_bias_shapes``, :func:`glr_bias`): per signature (J, p) the
    # unit direction of the constant bias a candidate must beat by ``glr_bias_nats`` (zero
    # rows: not gated); None = off
    glr_bias: np.ndarray | None = None
    glr_bias_nats: float = 0.0
    # the turbulence schedule (``[disturbance] schedule``, ``core.schedule``; None = off)
    schedule: schedule.ScheduleParams | None = None
    # the Kalman residual's time-varying start (``[observer] kalman_start = "exact"``,
    # ``observer.kalman_start``; None = the steady gain from the first sample): the predictor's
    # gain L_k (N, n_o, m) and the innovations' weighting W_k (N, p, m) of the k-th tested
    # sample after a (re)seed, k < N; from the N-th on ``obs.L`` and ``obs.W``
    start_L: np.ndarray | None = None
    start_W: np.ndarray | None = None
    # what the design left out of the configuration it was given, and why: one line each,
    # for the shell to log (the core does no I/O); ``cfg`` is the configuration as designed
    notes: tuple[str, ...] = ()

    @property
    def T_s(self) -> float:
        return self.model.T_s

    @property
    def model_names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.bank)

    @property
    def p(self) -> int:
        return self.obs.p

    def summary(self) -> dict:
        """JSON-ready summary of the active configuration (for the state queryable)."""
        F = self.obs.F(self.obs_A_d, self.obs_C)
        return {
            "config": self.cfg.source,
            "rate_hz": self.rate_hz,
            "residual": self.cfg.observer.residual,
            "residual_channels": self.p,
            "observer_poles_z": [float(v) for v in np.sort(np.abs(np.linalg.eigvals(F)))],
            "sprt": {"alpha": self.sprt.alpha, "beta": self.sprt.beta,
                     "shift_sigma": [float(v) for v in self.sprt.shift[0]],
                     "thresholds": list(sprt.thresholds(self.sprt.alpha, self.sprt.beta))},
            "models": list(self.model_names),
            "limits_rad": [float(v) for v in self.model.limit_rad],
            "disturbance_preset": self.cfg.disturbance.preset,
        }


def _spectral_radius(M: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def _ro(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _ro_int(a) -> np.ndarray:
    a = np.array(a, dtype=np.int64)
    a.setflags(write=False)
    return a


def _left_ea(cfg: config.Config, model: DiscreteModel):
    """Observer, whitening, bound and noise-model choice of the left-EA residual (thesis)."""
    T = model.T_s
    try:
        obs = observer.design_discrete(model.A_d, model.C, model.E_d, cfg.observer.eigenvalues, T,
                                       noise_std=model.noise_std)
    except observer.DesignError as exc:
        raise config.ConfigError(f"config key observer.eigenvalues: {exc}") from None
    F = obs.F(model.A_d, model.C)
    if _spectral_radius(F) >= 1.0:
        raise config.ConfigError("config key observer.eigenvalues: sampled observer unstable")
    z = np.exp(np.asarray(cfg.observer.eigenvalues, float) * T)[:obs.p]
    square = model.C.shape[0] == model.C.shape[1]
    rc = cfg.robust
    Q_u = (robust.process_cov(model.A, rc.process_psd, T)
           if len(rc.process_psd) and any(v > 0 for v in rc.process_psd) else None)
    wp = whitening.make_params(z, obs.H, obs.W, obs.L, model.R, exact_start=square)

    def bound_for(w):
        K_ss, S_ss = robust.steady_gain(w.z, w.q, w.rm, w.g)
        return robust.make_params(z, obs.H, model.A, model.B, T, K_ss, S_ss, rc.uncertainty,
                                  rc.bound_gain, rc.bound_gain_b_ratio)
    bp = bound_for(wp)
    wp_alt = bp_alt = noise = None
    if Q_u is not None:
        wp_alt = whitening.make_params(z, obs.H, obs.W, obs.L, model.R, exact_start=square,
                                       Q_extra=Q_u)
        bp_alt = bound_for(wp_alt)
        if rc.adaptive:
            noise = robust.NoiseParams(decay=math.exp(-T / rc.memory_s),
                                       switch_nats=rc.switch_nats, clip=rc.clip_sigma)
        else:                       # fixed: the process-noise model only
            wp, bp, wp_alt, bp_alt = wp_alt, bp_alt, None, None
    return obs, z, wp, bp, wp_alt, bp_alt, noise


def _kalman(cfg: config.Config, model: DiscreteModel):
    """The Kalman residual (``observer.kalman_design``) on the model augmented with the
    turbulence's shaping filters (``observer.augment_gusts``: ``[disturbance]`` psd of the
    configured preset and ``bandwidth_rad_s``, ``[robust] process_psd`` as white model error).

    Its residual is white with unit variance (whitening: ``whitening.white``), so the
    isolation's increments are the residuals themselves (Z = 0, Sigma = I) and a surface fault
    f enters the next one as G f with G = W C_o B_o (its first-sample signature: later the
    predictor starts explaining it by the turbulence states). The model-error bound and the
    second noise model of ``[robust]`` belong to the left-EA residual and are refused here.
    The isolation's surface directions G are the mean residual of a unit step over its first
    ``ISOLATION_SIGNATURE_S`` (``H sum_k<K F^k B_o / K``, F = A_o - L C_o), not only its first
    sample: the predictor soon explains part of a step by the gusts. ``[robust] kalman_bound``
    (> 0) builds the model-error bound of this residual instead (``robust.make_predictor_params``
    on :func:`aero_entries`, through the predictor's error transition F = A_o - L C_o).
    ``[observer] kalman_start = "exact"``: the time-varying predictor after each seed
    (``observer.kalman_start``; returned last, None with "steady" or a start already
    steady)."""
    rc = cfg.robust
    if rc.bound_gain > 0 and rc.uncertainty > 0:
        raise config.ConfigError("config key robust.bound_gain: the model-error bound is not "
                                 "built for observer.residual = \"kalman\" (set it to 0)")
    T = model.T_s
    A_o, B_o, Q_o, _ = observer.augment_gusts(model.A, model.B, model.E, cfg.disturbance.psd,
                                              cfg.disturbance.bandwidth_rad_s,
                                              rc.process_psd, T,
                                              cfg.disturbance.highpass_rad_s)
    # the plant part of the sampled model is the same ZOH as model.A_d, B_d (to round-off)
    n = model.n
    A_o[:n, :n] = model.A_d
    B_o[:n] = model.B_d
    C_o = np.hstack([model.C, np.zeros((model.m, A_o.shape[0] - n))])
    try:
        obs = observer.kalman_design(A_o, C_o, Q_o, model.R)
    except observer.DesignError as exc:
        raise config.ConfigError(f"config key disturbance: {exc}") from None
    p = obs.p
    z = np.zeros(p)
    margin = innovation_margin(cfg, p)
    wp = whitening.white(p, margin)
    F = A_o - obs.L @ C_o
    if rc.kalman_bound > 0:
        bp = robust.make_predictor_params(F, obs.H, model.A, model.B, T, margin,
                                          rc.kalman_bound, aero_entries(model.A, model.B),
                                          rc.kalman_bound_glr)
    else:
        K_ss, S_ss = robust.steady_gain(wp.z, wp.q, wp.rm, wp.g)
        bp = robust.make_params(z, obs.H[:, :n], model.A, model.B, T, K_ss, S_ss, 0.0, 0.0)
    # a surface's direction for the isolation: the mean residual of a unit step of it over
    # its first ISOLATION_SIGNATURE_S (the predictor soon explains part of a step by the
    # gusts, so the first sample's W C_o B_o alone named the rudder for most small aileron
    # faults, found after ~1 s of evidence; measured on the JSBSim Aerosonde, moderate)
    G = _step_directions(F, obs.H, B_o, T)
    eye = np.eye(p)
    info = np.einsum("pj,pj->j", G, G)
    ip = isolation.IsolationParams(Z=z, G=G, Sigma_inv=eye, var=1.0 / info, SiG=G.copy(),
                                   min_samples=cfg.isolation.min_samples,
                                   ambiguity_nats=cfg.isolation.ambiguity_nats,
                                   Sigma=eye.copy(), lag=np.zeros((p, p)))
    start = None
    if cfg.observer.kalman_start == "exact":
        Lk, Wk = observer.kalman_start(A_o, C_o, Q_o, model.R, n, obs,
                                       int(round(observer.KALMAN_START_MAX_S / T)),
                                       cfg.observer.kalman_start_gust)
        if Lk.shape[0]:
            start = (_ro(Lk), _ro(Wk))
    return obs, z, wp, bp, ip, (A_o, B_o, C_o), start


def _step_directions(F: np.ndarray, H: np.ndarray, B_o: np.ndarray, T: float) -> np.ndarray:
    """(p, 2) a surface's direction for the isolation of a Kalman residual r = H (x - xhat):
    the mean residual of a unit step of it over its first ``ISOLATION_SIGNATURE_S``,
    ``H sum_k<K F^k B_o / K`` (F = A_o - L C_o the predictor's error transition)."""
    K = max(1, int(round(ISOLATION_SIGNATURE_S / T)))
    Fk, acc = np.eye(F.shape[0]), np.zeros_like(B_o)
    for _ in range(K):
        acc += Fk @ B_o
        Fk = F @ Fk
    return H @ acc / K


def _schedule(cfg: config.Config, model: DiscreteModel, obs: observer.ObserverDesign,
              sp: sprt.SprtParams, margin: np.ndarray, start_L: np.ndarray | None
              ) -> schedule.ScheduleParams:
    """The calm predictor of ``[disturbance] schedule`` (``core.schedule``): the Kalman
    predictor of :func:`_kalman`'s augmented model (the same A_o, B_o, C_o: the shaping filters
    depend on the airspeed and span, not on the intensity) with the gust intensities of
    ``schedule_preset`` and the same white model error, and both predictors' statistics from a
    seed to their steady state (``schedule.startup``: the seed's error is the sensor noise
    through C_o^+ and each preset's stationary gust covariance; the rough predictor's gain
    as the FDI observer applies it, ``start_L`` (:func:`_kalman`'s time-varying start, its
    seed prior with ``[observer] kalman_start_gust``) then its steady L). Its level-flight
    gate reads the bank phi, state 3 of the lateral model [v, p, r, phi, psi], through C^+."""
    dc, rc = cfg.disturbance, cfg.robust
    n = model.n

    def augmented(psd, gust_prior: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        A_o, _, Q_o, _ = observer.augment_gusts(model.A, model.B, model.E,
                                                np.asarray(psd, dtype=float),
                                                dc.bandwidth_rad_s, rc.process_psd, model.T_s,
                                                dc.highpass_rad_s)
        A_o[:n, :n] = model.A_d
        C_o = np.hstack([model.C, np.zeros((model.m, A_o.shape[0] - n))])
        # a seed's error: the noise through C^+ and the gusts' stationary covariance
        return A_o, Q_o, observer.seed_prior(A_o, C_o, Q_o, model.R, n, gust_prior)

    A_o, Q_c, P0_c = augmented(dc.presets[dc.schedule_preset].psd)
    _, Q_r, P0_r = augmented(dc.psd, 1.0 if start_L is None else cfg.observer.kalman_start_gust)
    C_o = np.hstack([model.C, np.zeros((model.m, A_o.shape[0] - n))])
    try:
        calm = observer.kalman_design(A_o, C_o, Q_c, model.R)
    except observer.DesignError as exc:
        raise config.ConfigError(f"config key disturbance.schedule_preset: {exc}") from None
    tables = schedule.startup(A_o, C_o, model.R, Q_c, P0_c, calm.L, calm.W, Q_r, P0_r, obs.L,
                              obs.W, L_r_start=start_L)
    B_o = np.vstack([model.B_d, np.zeros((A_o.shape[0] - n, model.B_d.shape[1]))])
    G_c = _step_directions(A_o - calm.L @ C_o, calm.H, B_o, model.T_s)
    return schedule.make_params(tables, G_c, cfg.isolation.min_samples,
                                cfg.isolation.ambiguity_nats, margin, model.T_s,
                                dc.schedule_memory_s,
                                dc.schedule_bias_nats_s, dc.schedule_enter_nats,
                                dc.schedule_leave_nats, dc.schedule_cap_nats, sp,
                                dc.schedule_preset, np.linalg.pinv(model.C)[3],
                                dc.schedule_level_bank_rad, dc.schedule_level_hold_s)


def aero_entries(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """The entries of [A B] (n, n + k) of the lateral model [v, p, r, phi, psi] an aerodynamic
    coefficient sets (``[robust] kalman_bound``): every entry of the moment rows p and r, and of
    the side-force row v the side-velocity derivative Y_v and the control derivatives; not
    v's p, r and phi columns (w0, -u0 and g cos(theta0) of the trim: kinematics, not
    aerodynamics, up to Y_p and Y_r, which are small), nor the kinematic rows phi and psi."""
    n, k = np.shape(A)[0], np.shape(B)[1]
    use = np.zeros((n, n + k), bool)
    use[1:3] = True
    use[0, 0] = True
    use[0, n:] = True
    return use


def innovation_margin(cfg: config.Config, p: int) -> np.ndarray:
    """``[sprt] innovation_margin`` per channel (p,): the Kalman innovations' assumed standard
    deviation in units of the design's (a dispersion margin, >= 1; one value: every channel).

    The predictor's innovations are white with unit variance on its design model; on a plant
    whose coefficients differ (``ftc-eval robustness``, ``aerosonde-moderate-dispersion-0.1``)
    the model error times the gust-driven motion adds to them. The SPRT and the step GLR then
    read eta_i / margin_i (``whitening.white``: S_i = margin_i^2), the isolation the residual
    itself (unchanged)."""
    v = np.asarray(cfg.sprt.innovation_margin, float).reshape(-1)
    if v.size == 1:
        return np.full(p, float(v[0]))
    if v.size != p:
        raise config.ConfigError(f"config key sprt.innovation_margin: {v.size} values for "
                                 f"{p} residual channels (give 1 or {p})")
    return v


def glr_extra_nats(cfg: config.Config, J: int) -> np.ndarray:
    """``[sprt] glr_extra_nats`` per GLR signature (J,), J = 2 len(glr_shapes) in the order of
    :func:`glr_signatures` (shape-major: signature 2 i + j is shape i on surface j): one value
    for every signature, two per surface [aileron, rudder] (every shape), or one per signature.

    A surface whose signature the model error of the flown plant imitates gets a higher
    threshold: the rudder's step and ramp are 97 % the yaw-rate innovation, which a dispersed
    plant's yaw-moment error times the gust-driven sideslip inflates (README "Plants that are
    not the model"), while the 8-sigma SPRT still finds a 0.1 rad rudder step in 2-3 samples."""
    v = np.asarray(cfg.sprt.glr_extra_nats, float).reshape(-1)
    if v.size == 1:
        return np.full(J, float(v[0]))
    if v.size == 2:
        return np.tile(v, J // 2)
    if v.size != J:
        raise config.ConfigError(f"config key sprt.glr_extra_nats: {v.size} values for {J} "
                                 f"GLR signatures (give 1, 2 or {J})")
    return v.copy()


def glr_highpass(cfg: config.Config, psi: np.ndarray, T: float
                 ) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
    """``[sprt] glr_highpass_s``: the GLR reads each innovation less its slow mean, and the
    fault signatures through the same filter. Returns (w, psi_hp, den_hp): w (p,) the mean's
    gain per sample, 1 - exp(-T / tau_i) (0 where tau_i = 0; None when no channel has one),
    and the signatures and their cumulative energy as the filtered GLR sees them.

    Per channel i with tau_i > 0, the GLR's input is e_i(k) = eta_i(k) - m_i(k), the mean
    before the sample, m_i(k + 1) = m_i(k) + w_i (eta_i(k) - m_i(k)) (an exponential mean of
    time constant tau_i). A bias held longer than tau_i is in m_i and leaves e_i; a fault from
    an onset on adds psi(t) to eta and, the filter being linear and the mean's share of what
    came before the onset unchanged, psi_hp(t) = psi(t) - mu(t) to e, mu(0) = 0, mu(t + 1) =
    mu(t) + w (psi(t) - mu(t)): the GLR of :func:`glr_signatures` with psi_hp and
    den_hp(t) = sum_(s <= t) |psi_hp(s)|^2. The noise the mean adds to e is of variance
    w / (2 - w) ~ T / (2 tau) of the innovation's (2.5e-3 at tau = 2 s, 100 Hz): left out of
    den_hp."""
    v = np.asarray(cfg.sprt.glr_highpass_s, float).reshape(-1)
    p = psi.shape[-1]
    if v.size == 1:
        v = np.full(p, float(v[0]))
    elif v.size != p:
        raise config.ConfigError(f"config key sprt.glr_highpass_s: {v.size} values for {p} "
                                 f"residual channels (give 1 or {p})")
    if not (v > 0).any():
        return None, psi, np.cumsum((psi ** 2).sum(axis=-1), axis=0)
    w = np.where(v > 0, -np.expm1(-T / np.where(v > 0, v, 1.0)), 0.0)
    out = np.empty_like(psi)
    mu = np.zeros(psi.shape[1:])
    for t in range(psi.shape[0]):
        out[t] = psi[t] - mu
        mu = mu + w * (psi[t] - mu)
    return w, out, np.cumsum((out ** 2).sum(axis=-1), axis=0)


def glr_bias(cfg: config.Config, psi: np.ndarray) -> np.ndarray | None:
    """``[sprt] glr_bias_shapes``: the onset gate's bias direction per GLR signature, (J, p)
    unit rows (zero for a signature whose shape is not gated), or None (no gate).

    The direction of signature J is that of its response at the end of the window,
    b_J = psi_J(n - 1) / |psi_J(n - 1)| (the step's steady innovation: on the JSBSim Aerosonde
    the aileron's p and r in the ratio 0.31 : 0.49). After t + 1 innovations from a candidate
    onset k0 the best constant bias c b_J explains them by Lambda_b = (sum_s b_J' eta_(k0+s))^2
    / (2 (t + 1)) nats (a known direction of unknown size held since k0, white unit
    innovations), and the candidate's GLR Lambda_J (:func:`glr_signatures`) counts only where
    Lambda_J - Lambda_b > ``glr_bias_nats``: a plant that is not the model holds such a bias
    for a second without the onset transient of an abrupt fault (the 0.05 rad aileron step's
    first innovation is 4 sigma on p, 8.5 of its 20 nats), which a bias cannot explain. Both
    GLRs are of one unknown size, so a white-noise candidate passes the gate about half the
    time at 0 nats."""
    shapes = tuple(cfg.sprt.glr_shapes)
    gated = set(cfg.sprt.glr_bias_shapes)
    if not gated:
        return None
    end = psi[-1]                                                    # (J, p)
    norm = np.linalg.norm(end, axis=1)
    on = np.repeat([k in gated for k in shapes], 2)
    if (norm[on] <= 0).any():
        raise config.ConfigError("config key sprt.glr_bias_shapes: a gated GLR signature "
                                 "has no steady response (zero at the window's end)")
    return np.where(on[:, None], end / np.where(norm > 0, norm, 1.0)[:, None], 0.0)


# the GLR keeps at most this many onset candidates (one opened every stride samples)
GLR_MAX_CANDIDATES = 100
# the fault shapes the GLR matches ([sprt] glr_shapes) and the kind each names at declaration
GLR_SHAPE_KINDS = {"step": isolation.KINDS.index("abrupt"),
                   "ramp": isolation.KINDS.index("incipient")}


def glr_signatures(F: np.ndarray, H: np.ndarray, B_o: np.ndarray, n: int,
                   shapes: tuple[str, ...] = ("step",)) -> tuple[np.ndarray, np.ndarray]:
    """The innovations' response to a unit fault of each shape on each surface, and its
    cumulative energy.

    A step f on surface j held from period k0 on enters the predictor's error e_(k+1) =
    F e_k + B_o[:, j] f (F = A_o - L C_o), hence its normalised innovations eta = H e
    (H = W C_o): psi_j(t) = H sum_(i <= t) F^i B_o[:, j] for the t-th innovation after the
    onset. A ramp of unit rate per period, f = i + 1/2 over the i-th period after the onset
    (the mean of a ramp starting at the onset over each period), is the sum of unit steps
    starting at every period after the onset less half the first: psi_ramp(t) =
    sum_(s <= t) psi_step(s) - psi_step(t) / 2. Returns psi (n, J, p), J = 2 len(shapes) with
    signature J = 2 i + j shape i on surface j, and den (n, J) = sum_(s <= t) |psi_J(s)|^2.
    The GLR of "that fault on j since k0" after t + 1 innovations is
    (sum_s psi_J(s)' eta_(k0+s))^2 / den_J(t), twice the log-likelihood ratio of the best
    fault size (Willsky & Jones 1976: a known signature of unknown amplitude and onset); the
    innovations are white with unit covariance (``observer.kalman_design``), so no
    weighting."""
    step = np.zeros((n, 2, H.shape[0]))
    e = np.zeros((F.shape[0], 2))
    for t in range(n):
        e = F @ e + B_o
        step[t] = (H @ e).T
    parts = []
    for shape in shapes:
        if shape == "step":
            parts.append(step)
        elif shape == "ramp":
            parts.append(np.cumsum(step, axis=0) - 0.5 * step)
        else:
            raise ValueError(f"unknown GLR shape {shape!r} (one of {sorted(GLR_SHAPE_KINDS)})")
    psi = np.concatenate(parts, axis=1)
    return psi, np.cumsum((psi ** 2).sum(axis=-1), axis=0)


def design(cfg: config.Config, rate_hz: float) -> Design:
    """Design observer, whitening, SPRT, isolation and the MMST-LQG bank at ``rate_hz``."""
    model = discretise(cfg, rate_hz)
    T = model.T_s
    notes: tuple[str, ...] = ()
    if cfg.observer.residual == "kalman":
        if cfg.isolation.sensors:
            # the sensor steps' signatures (isolation.onset_tables) are those of the left-EA
            # residual's channels: the Kalman residual names surface faults only (the second-
            # surface watch and the pair model work on it)
            cfg = dataclasses.replace(cfg, isolation=dataclasses.replace(cfg.isolation,
                                                                         sensors=False))
            notes += ("isolation.sensors turned off: the sensor-fault signatures are built for "
                      "observer.residual = \"left-ea\" only; this design (\"kalman\") names "
                      "surface faults only",)
        obs, z, wp, bp, ip, (A_o, B_o, C_o), start = _kalman(cfg, model)
        wp_alt = bp_alt = noise = None
    else:
        start = None
        obs, z, wp, bp, wp_alt, bp_alt, noise = _left_ea(cfg, model)
        A_o, B_o, C_o = model.A_d, model.B_d, model.C
        ip = isolation.make_params(z, obs.H, obs.W, obs.L, model.B_d, model.R,
                                   cfg.isolation.min_samples, cfg.isolation.ambiguity_nats)
    # bank models no decision can ever pick: a sensor's without sensor naming, the pair's
    # without the second-surface watch (each a Kalman filter run at every sample for nothing)
    ic = cfg.isolation
    idle = tuple(m for m in cfg.mmst.models
                 if (m.endswith("_sensor") and not ic.sensors)
                 or (m == "aileron_rudder_bias" and not ic.second_fault))
    if idle:
        cfg = dataclasses.replace(cfg, mmst=dataclasses.replace(
            cfg.mmst, models=tuple(m for m in cfg.mmst.models if m not in idle)))
        notes += (f"mmst.models: {', '.join(idle)} left out of the bank (isolation.sensors = "
                  f"{str(ic.sensors).lower()}, second_fault = {str(ic.second_fault).lower()}: "
                  "never selectable)",)
    sp = sprt.SprtParams(alpha=cfg.sprt.alpha, beta=cfg.sprt.beta,
                         shift=np.tile(np.asarray(cfg.sprt.shift_sigma, float), (obs.p, 1)))
    try:
        bank = lqg.design_bank(model, cfg)
    except (np.linalg.LinAlgError, ValueError) as exc:   # e.g. weights 1/max^2
        raise config.ConfigError(f"config key lqr: bank design failed: {exc}") from None
    for bm in bank:
        true_B = model.B_d.copy()
        if bm.kind == "stuck":
            true_B[:, bm.actuator] = 0.0
        rho = _spectral_radius(lqg.closed_loop_matrix(model, bm, true_B))
        if not rho < 1.0:
            raise config.ConfigError(
                f"config key lqr: controller {bm.name!r} does not close a stable sampled loop "
                f"at {rate_hz:g} Hz (spectral radius {rho:.4f})")
        for mode, mname in enumerate(lqg.TRACK_MODES):
            rho = lqg.tracking_spectral_radius(model, bm, mode, true_B)
            if not rho < 1.0:
                raise config.ConfigError(
                    f"config key tracking: the {mname} law of controller {bm.name!r} does not "
                    f"close a stable sampled loop at {rate_hz:g} Hz (spectral radius {rho:.4f})")
    sched = None
    if cfg.disturbance.schedule:
        if cfg.observer.residual == "kalman":
            sched = _schedule(cfg, model, obs, sp, innovation_margin(cfg, obs.p),
                              None if start is None else start[0])
        else:
            notes += ("disturbance.schedule ignored: the turbulence schedule is built for "
                      "observer.residual = \"kalman\" only",)
    mc = cfg.mmst
    mp = mmst.MmstParams(a=mc.a, b=mc.b, decay=math.exp(-mc.forgetting * T),
                         dwell_samples=int(round(mc.dwell_s / T)), hysteresis=mc.hysteresis,
                         blend_decay=math.exp(-T / mc.bumpless_tau_s) if mc.bumpless_tau_s > 0
                         else 0.0)
    glr: dict = {}
    if cfg.observer.residual == "kalman" and cfg.sprt.glr_window_s > 0:
        n_glr = max(1, int(round(cfg.sprt.glr_window_s * rate_hz)))
        shapes = tuple(cfg.sprt.glr_shapes)
        psi, den = glr_signatures(A_o - obs.L @ C_o, obs.H, B_o, n_glr, shapes)
        w_hp, psi, den = glr_highpass(cfg, psi, T)
        # per rate: at 250 / 1000 Hz the innovations are more coloured by what the model
        # leaves out (lag-1 correlation of beta's -0.12 at 1 kHz on the JSBSim Aerosonde), and
        # the largest no-fault GLR higher (moderate + 5 m/s: 13.0 nats in 0.5 h at 100 Hz,
        # 18.1 in 0.25 h at 1 kHz): the threshold grows by ln(rate / 100 Hz)
        h_glr = float(cfg.sprt.glr_nats) + max(0.0, math.log(rate_hz / 100.0))
        glr = dict(glr_psi=_ro(psi), glr_den=_ro(den),
                   glr_nats=_ro(h_glr + glr_extra_nats(cfg, psi.shape[1])),
                   glr_stride=int(math.ceil(n_glr / GLR_MAX_CANDIDATES)),
                   glr_kind=_ro_int(np.repeat([GLR_SHAPE_KINDS[k] for k in shapes], 2)),
                   glr_hp=None if w_hp is None else _ro(w_hp))
        gb = glr_bias(cfg, psi)
        if gb is not None:
            glr.update(glr_bias=_ro(gb), glr_bias_nats=float(cfg.sprt.glr_bias_nats))
    n_win = max(cfg.isolation.min_samples + 1, int(round(cfg.isolation.window_s * rate_hz)))
    block = max(1, int(np.ceil(n_win / MAX_WINDOW_SLOTS)))
    window = max(cfg.isolation.min_samples + 1, n_win // block)
    return Design(cfg=cfg, rate_hz=float(rate_hz), model=model, obs=obs, z=z, whitening=wp,
                  sprt=sp, bound=bp, whitening_alt=wp_alt, bound_alt=bp_alt, noise=noise,
                  isolation=ip, bank=tuple(bank), mmst=mp,
                  C_pinv=np.linalg.pinv(model.C), obs_A_d=_ro(A_o), obs_B_d=_ro(B_o),
                  obs_C=_ro(C_o), obs_C_pinv=_ro(np.linalg.pinv(C_o)),
                  clear_samples=cfg.sprt.clear_samples,
                  clear_on_nominal=cfg.observer.residual == "kalman", **glr,
                  window=window, window_block=block,
                  authority_horizon_s=mc.authority_horizon_s,
                  authority_persist=max(1, int(round(mc.authority_persist_s / T))),
                  schedule=sched, notes=notes,
                  start_L=None if start is None else start[0],
                  start_W=None if start is None else start[1])
