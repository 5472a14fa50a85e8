"""The FTC core: one pure, batch-shaped step of FDI + MMST-LQG reconfiguration.

``Core(design, batch).step(y, valid) -> StepResult`` advances B independent runs by one sample:

1. residual r = W (y - C xhat) of the left-EA observer (``observer``), decoupled from the
   disturbance; the observer is (re)seeded with xhat = C^+ y at the start and after any gap;
2. whitening of each channel by its exact innovations filter (``whitening``);
3. two-sided Wald SPRT per channel (``sprt``) -> fault declared / cleared (``clear_samples``
   alarm-free samples; after every alarm the whitening restarts from the current residual,
   so only fault input after it can keep the fault declared);
4. isolation and classification from the residual increments (``isolation``): a declaration
   always names the more likely surface (``isolation.declare`` on the evidence windows of the
   SPRT tests that fired); the GLRs over the episode then confirm or change it;
5. the MMST bank (``lqg``, ``mmst``): every model's Kalman filter updates, the switching index
   picks among the models consistent with the FDI decision, and the active LQG gives u;
5b. reference tracking (``lqg`` "Tracking"): with a setpoint (:meth:`Core.set_setpoint`) every
   model's command is its tracking law's, with the integral of the active model's tracking
   error; without one, the regulator's (regulation to zero);
6. the authority check: ``fault_unrecoverable`` when the fault needs more deflection than the
   surface has (now, or within ``authority_horizon_s`` for a drift), for ``authority_persist_s``
   in a row (so an estimator transient is not taken for a verdict).

Timing and the applied input. Sample k reports the state at t_k, after the plant flew
[t_(k-1), t_k) with the input applied then. Step k-1 predicted sample k with the command it
returned (the one assumed applied over that period: a missing sample sends none, so the held
one). When the vehicle reports what it really applied over [t_(k-1), t_k) (``u_applied`` of
step k: after a lost, late or reordered command it held an older one), step k first replaces
the assumed input of that prediction by the reported one (observer, every bank model, the
classification window), then tests the sample. Without a report the assumption stands.

No sockets, clocks or files: the service calls it with a batch of one (or one row per vehicle),
the evaluator with one row per Monte Carlo run. The state is one typed record of arrays
(:class:`~.state.CoreState`, ``Core.state``; its fields are also attributes of the Core). The
methods below are the numpy reference of the step; ``kernel`` is the same maths compiled (numba),
used when it loads (``backend``: ``FTC_KERNEL``, the fallback to this reference).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from . import backend as _backend
from . import isolation, lqg, mmst, robust, schedule, sprt, whitening
from .design import Design, glr_signatures
from .isolation import KINDS, UNKNOWN
from .state import CoreState, StateAttributes, StateDims

__all__ = ["Core", "StepResult", "KINDS", "EVENT_DETECTED", "EVENT_CLEARED", "EVENT_SWITCHED",
           "EVENT_UNRECOVERABLE", "RESYNC_FIELDS", "event_names", "kernel_status", "extensions"]


EVENT_DETECTED = 1
EVENT_CLEARED = 2
EVENT_SWITCHED = 4
EVENT_UNRECOVERABLE = 8
_GAVE_UP = np.array([k in ("stuck", "float") for k in KINDS])            # by kind index
_LATCHED = np.array([k in ("stuck", "float", "loss") for k in KINDS])     # by kind index
# the estimators: what ``Core.resync`` re-initialises (every other field is a decision, kept)
RESYNC_FIELDS = ("xhat", "seeded", "r_prev", "wh_s", "wh_P", "wh1_s", "wh1_P", "sprt_state",
                 "ev_S", "ev_n", "bound", "phi", "bound1", "phi1", "bank_seeded", "glr_num",
                 "glr_age", "glr_k", "glr_bnum", "kal_k", "glr_mean", "glr_bsum")
_EVENT_NAMES = ((EVENT_DETECTED, "fault_detected"), (EVENT_CLEARED, "fault_cleared"),
                (EVENT_SWITCHED, "controller_switched"),
                (EVENT_UNRECOVERABLE, "fault_unrecoverable"))


def event_names(mask: int) -> list[str]:
    """Alert event names set in an ``events`` bitmask, in the order they should be sent."""
    return [name for bit, name in _EVENT_NAMES if int(mask) & bit]


@dataclass(frozen=True)
class StepResult:
    """One step's outputs, leading batch axis B (see docs/DESIGN.md)."""
    u: np.ndarray
    residual: np.ndarray
    innovation: np.ndarray
    sprt: np.ndarray
    fault: np.ndarray
    actuator: np.ndarray      # (B,) surface named: -1 only without a declared fault
    isolated: np.ndarray      # (B,) bool: the evidence is decisive for ``actuator``
    kind: np.ndarray
    fault_estimate: np.ndarray
    channels: np.ndarray
    controller: np.ndarray
    switched_from: np.ndarray
    events: np.ndarray
    tested: np.ndarray        # (B,) the residual test ran on this sample (not a seed or a gap)
    bound: np.ndarray         # (B, p) model-error bound on |innovation| the SPRT allowed for
    tracking_error: np.ndarray  # (B,) tracked state - setpoint, rad (heading wrapped to
    #                             [-pi, pi)), by the active model's estimate; 0 without a setpoint
    sensor: np.ndarray | None = None   # (B,) sensor named (index in the outputs), -1 none
    faults: np.ndarray | None = None   # (B, 2 + m) active faults: aileron, rudder, sensors


def extensions(design: Design) -> list[str]:
    """The features of ``design`` the compiled kernel does not implement (empty: it may run).

    Today none: sensor-fault naming (``isolation.sensors``), the second-surface watch
    (``isolation.second_fault``) and the pair and sensor bank models are in the kernel too
    (``tests/test_kernel.py`` holds them to the reference). A feature added to the reference
    only is listed here: a Core of such a design steps in numpy, ``Core.kernel_refused`` says
    why (the service logs it, one line). (The Kalman residual's model-error bound, ``[robust]
    kalman_bound``, and the turbulence schedule, ``[disturbance] schedule``, :mod:`.schedule`,
    are in the kernel too.)"""
    del design
    return []


class Core(StateAttributes):
    """Batch of B independent FTC supervisors sharing one :class:`Design`.

    Its state is ``self.state`` (:class:`~.state.CoreState`); every field of it is also an
    attribute of the Core (:class:`~.state.StateAttributes`), which the numpy reference reads
    and replaces."""

    def __init__(self, design: Design, batch: int = 1, reconfigure: bool = True,
                 backend: str | None = None, applied_resolution_rad=0.0):
        """``reconfigure=False`` holds the nominal LQG whatever the FDI says (a baseline).

        ``backend``: None the process's choice (``backend.load``: the compiled kernel when it
        loads, else numpy), "numpy" the reference whatever that choice (tests, benchmarks).
        With None, while the process's kernel is to be loaded when needed (``FTC_KERNEL`` auto,
        ``backend.load_when_needed``: this core has that load started after its first step),
        the core does not wait: it steps with the numpy reference
        and moves to the kernel at its first step after the load, carrying its state over (the
        two agree to rounding, ``tests/test_kernel.py``); ``self.backend`` says which runs.

        ``applied_resolution_rad`` (scalar or (2,), rad): the resolution of the reported applied
        input (e.g. one µs of SERVO_OUTPUT_RAW, limit / 500). A report within it of the input
        the core assumed confirms the assumption, which is then kept: it is exact, the report is
        not (a constant rounding error would act like a small surface bias in steady flight).
        """
        if batch < 1:
            raise ValueError("batch must be >= 1")
        self.design = design
        self.batch = batch
        self.reconfigure = reconfigure
        res = np.broadcast_to(np.asarray(applied_resolution_rad, float), (2,)).copy()
        if not np.all(np.isfinite(res) & (res >= 0)):
            raise ValueError(f"applied_resolution_rad must be >= 0, got {applied_resolution_rad}")
        self.applied_resolution = res
        d = design
        bank = d.bank
        self._nm = len(bank)
        self._offs = np.cumsum([0] + [b.na for b in bank])
        N = int(self._offs[-1])
        m = d.model.m
        self._A = scipy.linalg.block_diag(*[b.A for b in bank])           # (N, N)
        self._Bu = scipy.linalg.block_diag(*[b.Bu for b in bank])         # (N, nm 2)
        self._C = scipy.linalg.block_diag(*[b.C for b in bank])           # (nm m, N)
        self._M = scipy.linalg.block_diag(*[b.M for b in bank])           # (N, nm m)
        self._G = scipy.linalg.block_diag(*[b.G for b in bank])           # (nm 2, N)
        # e' S^-1 e = |chol(S)^-1 e|^2, one block-diagonal product for all models
        self._Linv = scipy.linalg.block_diag(
            *[np.linalg.inv(np.linalg.cholesky(b.S)) for b in bank])     # (nm m, nm m)
        self._logdet = np.array([np.linalg.slogdet(b.S)[1] for b in bank])
        self._act = np.array([b.actuator for b in bank])
        self._sens = np.array([b.sensor for b in bank])
        self._pair = np.array([b.kind == "pair" for b in bank])
        self._kindname = np.array([b.kind for b in bank])
        names = [b.name for b in bank]
        self._authority_model = np.array([
            names.index(b.name.replace("_pulse", "_bias"))
            if b.kind == "pulse" and b.name.replace("_pulse", "_bias") in names else i
            for i, b in enumerate(bank)])
        self._is_stuck = np.array([b.kind == "stuck" for b in bank])
        add = [i for i, b in enumerate(bank) if b.kind in ("bias", "drift", "pulse")]
        self._add_models = np.array(add, dtype=int)
        self._add_act = np.array([bank[i].actuator for i in add], dtype=int)
        # seed map: plant part of every model from C^+ y (its other states, the fault
        # estimates, keep their values: 0 after a reset, the estimate after a resync)
        self._seed = np.zeros((N, m))
        for i in range(self._nm):
            self._seed[self._offs[i]:self._offs[i] + d.model.n] = d.C_pinv
        self._plant_rows = np.concatenate(
            [np.arange(self._offs[i], self._offs[i] + d.model.n) for i in range(self._nm)])
        # authority: fault-state index per model, and the stuck models' steady-state gain
        self._fidx = np.array([-1 if b.fault_index is None else self._offs[i] + b.fault_index
                               for i, b in enumerate(bank)])
        self._add_fidx = self._fidx[self._add_models] if add else np.zeros(0, int)
        self._ss_gain = np.zeros(self._nm)
        for i, b in enumerate(bank):
            if b.kind == "stuck":
                o, j = 1 - b.actuator, b.actuator
                A, Bd = d.model.A_d, d.model.B_d
                Ko = b.K[o]
                M_ss = np.eye(d.model.n) - A + np.outer(Bd[:, o], Ko)
                self._ss_gain[i] = float(-Ko @ np.linalg.solve(M_ss, Bd[:, j]))
        # tracking laws (lqg "Tracking"): per law, model: K_t - K on the plant states, F_t, k_z
        n = d.model.n
        self._trk_dK = np.array([[b.Kt[mo] - b.K for b in bank] for mo in range(2)])  # (2,nm,2,n)
        self._trk_F = np.array([[b.Ft[mo] for b in bank] for mo in range(2)])          # (2,nm,2)
        self._trk_kz = np.array([[b.kz[mo] for b in bank] for mo in range(2)])         # (2,nm,2)
        self._plant_idx = self._offs[:-1, None] + np.arange(n)[None, :]               # (nm, n)
        self._trk_state = np.array(lqg.TRACK_STATE)
        self._trk_limit = float(d.cfg.tracking.heading_error_limit_rad)
        self._max_roll = float(d.cfg.tracking.max_roll_rad)
        self._trk_band = float(d.cfg.tracking.integral_band_rad)
        # sensor and simultaneous faults (``extensions``)
        ic = d.cfg.isolation
        self._sensors = bool(ic.sensors)
        self._second = bool(ic.second_fault)
        self._ext = self._sensors or self._second
        R = min(256, max(1, int(round(ic.onset_window_s * d.rate_hz)))) if self._sensors else 1
        self._wait = int(round(ic.sensor_wait_s * d.rate_hz))
        self._sens_gap = 2.0 * ic.sensor_nats
        self._sens_margin = float(ic.sensor_margin)
        self._off_gap = 2.0 * ic.sensor_off_nats
        # a reading repeated exactly ``stuck_repeats`` samples in a row is stuck (only where
        # the design expects white noise on it: a noise-free reading may repeat)
        self._stuck_n = int(ic.stuck_repeats) if self._sensors else 0
        self._stuck_ok = np.asarray(d.cfg.sensor_noise.std, float) > 0
        pairs = [i for i, b in enumerate(bank) if b.kind == "pair"]
        self._pair_fidx = (self._offs[pairs[0]] + d.model.n + np.arange(2)) if pairs else None
        if self._sensors:
            n_sig = np.maximum(1, np.round(np.asarray(ic.sensor_window_s) * d.rate_hz)).astype(int)
            n_sig = np.concatenate([[n_sig.max()] * 2, n_sig])
            # the steps' signatures from their onset [0] and after a seed [1] (a gap), and
            # each sample's energy psi' wS^-1 psi (isolation.onset_tables)
            tabs = [isolation.onset_tables(d.isolation, R + self._wait + 2, n_sig, after)
                    for after in (False, True)]
            self._phi = np.stack([t[0] for t in tabs])                   # (2, n, p, H)
            self._dinc = np.stack([t[1] for t in tabs])                  # (2, n, H)
            self._off_Q = isolation.off_surface_basis(d.isolation)
            self._shapes = isolation.sensor_shapes(d.isolation)
            self._surf_gap = 2.0 * ic.surface_nats
        if self._second:
            self._sec_len = max(2, int(round(2.0 * ic.window_s * d.rate_hz)))
            # the Kalman residual is not directional: the watch's direction allows for the
            # first surface's step signature, from ``second_settle_s`` after its isolation
            # (isolation.second_direction); the left-EA residual's is exact (no settle)
            sig, self._sec_settle, q_inc = None, 0, None
            if d.cfg.observer.residual == "kalman":
                self._sec_settle = int(round(ic.second_settle_s * d.rate_hz))
                psi, _ = glr_signatures(d.obs.F(d.obs_A_d, d.obs_C), d.obs.H, d.obs_B_d,
                                        self._sec_settle + self._sec_len + 1)
                sig = psi.transpose(0, 2, 1)                              # (K, p, 2)
            elif any(v > 0 for v in d.cfg.robust.process_psd):
                # the left-EA increments' share of ``[robust] process_psd``'s white process
                # noise, H Q_u H' (the isolation's Sigma is the sensor noise's alone)
                Q_u = robust.process_cov(d.model.A, d.cfg.robust.process_psd, d.model.T_s)
                q_inc = d.obs.H @ Q_u @ d.obs.H.T
            dirs = [isolation.second_direction(d.isolation, j, sig, self._sec_settle,
                                               self._sec_len, float(d.model.limit_rad[j]),
                                               Q_inc=q_inc)
                    for j in (0, 1)]
            self._sec_a = np.array([a for a, _, _ in dirs])               # (2, p) by first surface
            self._sec_l = np.array([lag for _, _, lag in dirs])
            self._sec_h = 2.0 * math.log(1.0 / d.sprt.alpha)               # GLR, as the SPRT's
            # both surfaces faulted: their joint least-squares estimate from one increment,
            # f = (G' S^-1 G)^-1 G' S^-1 rho (``isolation.pair_estimator``), and its variances
            self._pair_est, self._pair_var = isolation.pair_estimator(d.isolation)
        self._dims = StateDims(ne=d.bound.c.shape[1], nb=d.bound.c.shape[0],
                               n=d.obs_A_d.shape[0], m=m, p=d.p,
                               S=d.sprt.n_shifts, W=d.window, N=N,
                               nm=self._nm, n_add=len(add), R=R, H=2 + m,
                               G=1 if d.glr_psi is None else
                               -(-d.glr_psi.shape[0] // d.glr_stride),
                               J=2 if d.glr_psi is None else d.glr_psi.shape[1])
        # the turbulence schedule (``schedule``): its calm predictor and test are state fields
        # (``sch_*``); these carry one sample's results from the test to the declaration and
        # the prediction
        self._sch_only = np.zeros(batch, bool)          # this sample's alarm: the calm test's
        self._sch_win: tuple = ()                       # ... its channels and windows
        self._sch_gain = np.zeros((batch, d.obs_A_d.shape[0]))   # L_c,k innov_c
        if backend not in (None, "numpy"):
            raise ValueError(f"backend must be None or 'numpy', got {backend!r}")
        status = None
        # a design the kernel does not implement never loads it (no compilation for nothing);
        # ``kernel_refused`` says why, the shell logs it (the core does no I/O)
        ext = extensions(d)
        self.kernel_refused = ("numpy reference: the compiled kernel lacks " + "; ".join(ext)
                               if ext and backend is None else "")
        # the kernel still loading beside us, or asked for until needed (the service's
        # start-up; FTC_KERNEL auto): numpy until it is ready; this core starts the load asked
        # for after its first step (``backend.load_when_needed``)
        self._awaiting_kernel = (backend is None and not ext and _backend.loaded() is None
                                 and _backend.choice() == "auto" and _backend.requested())
        if backend is None and not ext and not self._awaiting_kernel:
            status = _backend.load()
        self._kernel = status.kernel if status is not None else None
        self._stepped = False
        self.backend = "numba" if self._kernel is not None else "numpy"
        self.state = self._allocate()
        if self._kernel is not None:
            self._bind_kernel()

    def _bind_kernel(self) -> None:
        """Pack the parameters for the kernel (its state is flat: ``_allocate``)."""
        assert self.state.buffers is not None
        from .kernel import N_OUT_B, N_OUT_F, N_OUT_I, pack
        p = self.design.p
        self._pf, self._pi = pack(self, self.state.buffers[3])
        H = self._dims.H
        self._nout = (N_OUT_F(p), N_OUT_I, N_OUT_B(p, H))
        self._out_fields = _output_fields(p, H)
        self._no_report = np.full((self.batch, 2), np.nan)

    def _take_kernel(self) -> None:
        """The kernel has loaded since this core was built on the numpy reference: move to it,
        the state copied into the kernel's flat one (``_awaiting_kernel``)."""
        status = _backend.loaded()
        if status is None:
            _backend.start_if_needed()          # (after the first step: no-op once started)
            return
        self._awaiting_kernel = False
        if status.kernel is None:               # it did not load: the reference stays
            return
        old = self.state
        self._kernel = status.kernel
        self.state = self._allocate()
        self.state.load(old)
        self._bind_kernel()
        self.backend = "numba"

    # ------------------------------------------------------------------------------ state
    def _initial(self) -> dict:
        """Initial values of the state fields that do not start at 0."""
        d = self.design
        alt = d.whitening_alt if d.whitening_alt is not None else d.whitening
        # the schedule's level-flight gate: a new core has seen no bank, so its first level
        # samples count as held (a start in a turn disarms at its first sample)
        level = 0 if d.schedule is None else d.schedule.level_hold + 1
        return {"wh_P": d.whitening.p_start, "actuator": -1, "iso": -1,
                "kind": UNKNOWN, "wh1_P": alt.p_start, "noise_sel": 1, "sens": -1,
                "glr_age": -1, "decl_kind": UNKNOWN, "sch_level": level}

    def _fresh_state(self, B: int) -> CoreState:
        return CoreState.allocate(self._dims, B, self._initial())

    def _allocate(self) -> CoreState:
        """A fresh state, flat with the kernel's scratch space when the kernel steps it."""
        if self._kernel is None:
            return self._fresh_state(self.batch)
        from .kernel import work_sizes
        return CoreState.allocate(self._dims, self.batch, self._initial(), flat=True,
                                  scratch=work_sizes(self._dims, self.batch))

    def reset(self, rows: np.ndarray | None = None) -> None:
        """Re-initialise the estimators and decisions of ``rows`` (bool mask; default all).

        Rows are re-seeded from their next valid measurement. Their noise-model choice
        (``robust.select``: what the residuals have shown of the air, not an estimate of the
        vehicle) is kept; a new Core starts on the cautious model. Their setpoint (a command,
        not an estimate) is kept; its integral restarts from 0.
        """
        flat = self._kernel is not None
        keep = (self.noise_ll.copy(), self.noise_sel.copy(), self.trk_mode.copy(),
                self.trk_ref.copy())
        if rows is None and not flat:
            self.state = self._fresh_state(self.batch)
        else:
            self.state.load(self._fresh_state(self.batch),
                            None if rows is None else np.asarray(rows, bool))
        self.noise_ll[...], self.noise_sel[...], self.trk_mode[...], self.trk_ref[...] = keep

    def set_setpoint(self, mode: str | None, value_rad: float = 0.0,
                     rows: np.ndarray | None = None) -> None:
        """Track ``mode`` ("heading" or "roll", None: regulate to zero) at ``value_rad`` (rad)
        from the next step on, in ``rows`` (bool mask; default all). A heading is any finite
        angle (the error is wrapped); a roll must be within ``[tracking] max_roll_rad``. A
        change of mode restarts the integral of the tracking error from 0; a new value of the
        same mode keeps it (it holds the trim the loop needs). Raises ValueError on a bad mode
        or value (the shell refuses those before they get here).
        """
        if mode is not None and mode not in lqg.TRACK_MODES:
            raise ValueError(f"setpoint mode must be one of {lqg.TRACK_MODES} or None, "
                             f"got {mode!r}")
        value = float(value_rad)
        if not np.isfinite(value):
            raise ValueError(f"setpoint must be finite, got {value_rad!r}")
        if mode == "roll" and abs(value) > self._max_roll:
            raise ValueError(f"roll setpoint {value:.4f} rad beyond tracking.max_roll_rad "
                             f"{self._max_roll:.4f}")
        code = 0 if mode is None else lqg.TRACK_MODES.index(mode) + 1
        sel = np.ones(self.batch, bool) if rows is None else np.asarray(rows, bool)
        self.trk_z[sel & (self.trk_mode != code)] = 0.0
        self.trk_mode[sel] = code
        self.trk_ref[sel] = value if code else 0.0

    def shift_prediction(self, dx: np.ndarray, rows: np.ndarray | None = None) -> None:
        """Add ``dx`` (B, n) to the predicted plant state (the first n states) of the FDI
        observer and of every bank model, in ``rows`` (bool mask; default all; non-finite
        rows skipped): the response over the period just predicted to an input the design
        model does not have but the shell knows (``core.heading.TurnKinematics``: the turn
        kinematics of a banked aircraft). Call it after :meth:`step`. Both backends: it
        changes the shared state in place, outside the step (no kernel code)."""
        n = self.design.model.n
        dx = np.asarray(dx, float).reshape(self.batch, n)
        sel = np.isfinite(dx).all(axis=1)
        if rows is not None:
            sel &= np.asarray(rows, bool).reshape(self.batch)
        if not sel.any():
            return
        dx = np.where(sel[:, None], dx, 0.0)
        self.xhat[:, :n] += dx
        X = self.X
        for i in range(self._nm):
            X[:, self._offs[i]:self._offs[i] + n] += dx

    def setpoint(self, row: int = 0) -> tuple[str | None, float]:
        """(mode or None, value rad) the setpoint of ``row``."""
        code = int(self.trk_mode[row])
        return (None, 0.0) if code == 0 else (lqg.TRACK_MODES[code - 1],
                                              float(self.trk_ref[row]))

    def resync(self, rows: np.ndarray | None = None) -> None:
        """Re-initialise only the estimators of ``rows`` (bool mask; default all): a resync.

        After a gap too long to predict through, or a stall of the loop, the estimates no
        longer match the samples, but nothing is known to have changed on the vehicle: the
        FDI observer, both whitening filters, the SPRT and its evidence windows, the model-error
        bound filters and every bank model's Kalman filter (``RESYNC_FIELDS``) restart from the
        next valid sample, as after a short gap. The decisions stay: the declared fault and its
        isolation episode (surface, GLR sums, classification window, clear and authority
        counts), the active controller with its bumpless offset, switching memory and the
        command the vehicle holds, and the noise-model choice. So a persistent fault is not
        declared a second time, and the controller does not change, across a resync.
        :meth:`reset` forgets everything (a new flight, a detection that was a transient).

        Pure state surgery on the shared :class:`~.state.CoreState` (in place, so the compiled
        kernel's flat buffers stay the ones it steps): the kernel then runs the same re-seeding
        path as the reference (``tests/test_kernel.py`` holds both to 1e-12 across a resync).
        """
        fresh = self._fresh_state(self.batch)
        mask = None if rows is None else np.asarray(rows, bool).reshape(self.batch)
        for name in RESYNC_FIELDS:
            dst = getattr(self.state, name)
            src = getattr(fresh, name)
            if mask is None:
                dst[...] = src
            else:
                dst[mask] = src[mask]

    @property
    def schedule_armed(self) -> np.ndarray:
        """(B,) bool: the turbulence schedule's calm test is armed (``[disturbance]
        schedule``, :mod:`.schedule`; all False without it)."""
        return self.sch_armed.copy()

    @property
    def schedule_llr(self) -> np.ndarray:
        """(B,) the schedule's discounted log-likelihood ratio calm vs rough, nats (0 off)."""
        return self.sch_ll.copy()

    @property
    def alert_pending(self) -> np.ndarray:
        """(B,) bool: a declared fault whose alert still waits for the sensor / surface decision
        (``[isolation] sensors``); all False without sensor naming, where every declaration is
        alerted at once (``announced`` is then not kept: a resync does not set it again)."""
        if not self._sensors:
            return np.zeros(self.batch, bool)
        return self.fault & ~self.announced

    @property
    def y_pred(self) -> np.ndarray:
        """(B, m) the active model's predicted output for the next sample."""
        d = self.design
        out = np.empty((self.batch, d.model.m))
        for i, b in enumerate(self.design.bank):
            sel = self.active == i
            if sel.any():
                out[sel] = self.X[sel, self._offs[i]:self._offs[i + 1]] @ b.C.T
        return out

    # ------------------------------------------------------------------------------- step
    def step(self, y: np.ndarray, valid: np.ndarray | None = None,
             u_applied: np.ndarray | None = None, applied_valid: np.ndarray | None = None
             ) -> StepResult:
        """Advance every row by one sample. ``y`` (B, m); ``valid`` (B,) bool (default all).

        Rows with ``valid`` False (or any non-finite y) get a prediction-only step: no command
        goes out for a missing sample, so the vehicle holds the last one and the bank predicts
        with it (``u`` returns it); the FDI is frozen and re-seeded at the next valid sample.

        ``u_applied`` (B, 2) rad: the input the vehicle reports it applied over the period that
        ended at this sample (the mean over the period if the command changed inside it);
        ``applied_valid`` (B,) bool which rows have a report (default: the finite rows). It
        replaces the command assumed applied over that period (module docstring); rows without a
        report, or whose report is within ``applied_resolution_rad`` of it, keep the assumption
        (the command returned by the previous step).
        """
        if self._kernel is not None:
            return self._step_kernel(y, valid, u_applied, applied_valid)
        if self._awaiting_kernel:
            if self._stepped:
                self._take_kernel()
            self._stepped = True
            if self._kernel is not None:
                return self._step_kernel(y, valid, u_applied, applied_valid)
        d = self.design
        B, m = self.batch, d.model.m
        y = np.asarray(y, float).reshape(B, m)
        ok = np.isfinite(y).all(axis=1)
        valid = ok if valid is None else (np.asarray(valid, bool).reshape(B) & ok)
        if not valid.all():
            y = np.where(valid[:, None], y, 0.0)
        self._apply_input(u_applied, applied_valid)
        if self._stuck_n:
            self._repeats(y, valid)
        events = np.zeros(B, int)
        run, innov, r, eta, alarm, llr, ev_S, ev_n = self._residual_test(y, valid)
        alarm_any = alarm.any(axis=1)
        if d.glr_psi is not None:
            alarm_any = alarm_any | self._glr_alarm
        if alarm_any.any() or self.fault.any():
            f_inst = self._decide(run, r, alarm, alarm_any, events, ev_S, ev_n)
        else:
            f_inst = np.zeros((B, 2))
        self.r_prev = np.where(run[:, None], r, self.r_prev)
        u, Xpost, switched_from, trk_err = self._bank(y, valid, events)
        fault_est = self._authority(Xpost, f_inst, events) if self.fault.any() \
            else np.zeros((B, 2))
        self._predict(y, valid, u, innov, Xpost)
        if self._ext:
            # a declaration waiting for the sensor/surface decision is not out yet
            shown = self.fault & self.announced
            hyp = np.where(shown, self.actuator, -1)
            return StepResult(
                u=u, residual=r, innovation=eta, sprt=llr,
                fault=shown, actuator=np.where(hyp < 2, hyp, -1),
                isolated=shown & (self.iso >= 0), kind=np.where(shown, self.kind, UNKNOWN),
                fault_estimate=fault_est, channels=self.channels.copy(),
                controller=self.active.copy(), switched_from=switched_from, events=events,
                tested=run, bound=self._bound_used, tracking_error=trk_err,
                sensor=np.where(hyp >= 2, hyp - 2, -1),
                faults=self.faults & shown[:, None])
        return StepResult(
            u=u, residual=r, innovation=eta, sprt=llr,
            fault=self.fault.copy(), actuator=self.actuator.copy(), isolated=self.iso >= 0,
            kind=self.kind.copy(),
            fault_estimate=fault_est, channels=self.channels.copy(),
            controller=self.active.copy(), switched_from=switched_from, events=events,
            tested=run, bound=self._bound_used, tracking_error=trk_err, sensor=np.full(B, -1),
            faults=_one_hot(self.actuator, 2 + m))

    def _step_kernel(self, y: np.ndarray, valid: np.ndarray | None,
                     u_applied: np.ndarray | None, applied_valid: np.ndarray | None
                     ) -> StepResult:
        """``step`` by the compiled kernel (``kernel.step``: same maths, one call)."""
        B = self.batch
        y = np.ascontiguousarray(y, dtype=float).reshape(B, self.design.model.m)
        if valid is not None:           # the kernel reads a missing sample as a non-finite row
            y = np.where(np.asarray(valid, bool).reshape(B, 1), y, np.nan)
        if u_applied is None:
            ua = self._no_report
        else:                           # ... and a row without a report as a non-finite one
            ua = np.ascontiguousarray(u_applied, dtype=float).reshape(B, 2)
            if applied_valid is not None:
                ua = np.where(np.asarray(applied_valid, bool).reshape(B, 1), ua, np.nan)
        nf, ni, nb = self._nout
        of = np.empty((B, nf))
        oi = np.empty((B, ni), np.int64)
        ob = np.empty((B, nb), bool)
        assert self._kernel is not None and self.state.buffers is not None
        sf, si, sb, _ = self.state.buffers
        if B == 1:                      # the kernel's batch-1 copy (``kernel.step``)
            y = y.reshape(-1)
        self._kernel.step(self._pf, self._pi, sf, si, sb, y, ua, of, oi, ob)
        return _result(of, oi, ob, self._out_fields)

    # -- 0: the input that really drove the plant over the period just flown
    def _apply_input(self, u_applied, applied_valid) -> None:
        """Replace the assumed input of the last prediction by the reported one (see the module
        docstring): the observer's xhat gets B_d (u_a - u), each bank model the difference of
        its effective inputs (an additive-fault model feeds clip(u + f_hat) - f_hat, with the
        f_hat it predicted with)."""
        self.u_flown = self.u_prev
        if u_applied is None:
            return
        B = self.batch
        ua = np.asarray(u_applied, float).reshape(B, 2)
        av = np.isfinite(ua).all(axis=1)
        if applied_valid is not None:
            av &= np.asarray(applied_valid, bool).reshape(B)
        if not av.any():
            return
        # a report within the resolution of the assumption confirms it (kept: it is exact)
        change = av & (np.abs(ua - self.u_prev) > self.applied_resolution).any(axis=1)
        if not change.any():
            return
        ua = np.where(change[:, None], ua, self.u_prev)
        self.u_flown = ua
        d = self.design
        du = ua - self.u_prev
        ueff = self._effective_inputs(ua, self.pred_fa)
        dX = (ueff - self.pred_ueff).reshape(B, -1) @ self._Bu.T
        if change.all():
            self.xhat = self.xhat + du @ d.obs_B_d.T
            self.X = self.X + dX
            self.pred_ueff = ueff
        else:
            c = change[:, None]
            self.xhat = np.where(c, self.xhat + du @ d.obs_B_d.T, self.xhat)
            self.X = np.where(c, self.X + dX, self.X)
            self.pred_ueff = np.where(c[:, :, None], ueff, self.pred_ueff)

    def _repeats(self, y: np.ndarray, valid: np.ndarray) -> None:
        """Count, per output, the valid samples in a row whose reading repeats the last valid
        one exactly (``same_n``; a stuck reading, ``_sensor_stage``)."""
        v = valid[:, None]
        self.same_n = np.where(v, np.where(y == self.y_last, self.same_n + 1, 0), self.same_n)
        self.y_last = np.where(v, y, self.y_last)

    # -- 1-3: observer residual, whitening, SPRT
    def _residual_test(self, y, valid):
        d = self.design
        seed_now = valid & ~self.seeded
        run = valid & self.seeded
        innov = self.y_minus_C(y, self.xhat)
        r = innov @ d.obs.W.T
        # the Kalman residual's time-varying start (``Design.start_W``): the k-th tested sample
        # after a seed weighted by its own S_k^-1/2 (its gain L_k in ``_predict``)
        self._start_rows = None
        if d.start_W is not None:
            tv = np.nonzero(run & (self.kal_k < d.start_W.shape[0]))[0]
            if tv.size:
                k = self.kal_k[tv]
                r[tv] = np.einsum("bpm,bm->bp", d.start_W[k], innov[tv])
                self._start_rows = (tv, k)
            self.kal_k = np.where(run, np.minimum(self.kal_k + 1, d.start_W.shape[0]),
                                  self.kal_k)
        if seed_now.any():
            r[~run] = 0.0
            self.xhat[seed_now] = y[seed_now] @ d.obs_C_pinv.T
            innov[seed_now] = self.y_minus_C(y[seed_now], self.xhat[seed_now])
            s0, P0 = whitening.init(d.whitening, int(seed_now.sum()))
            self.wh_s[seed_now], self.wh_P[seed_now] = s0, P0
            self.r_prev[seed_now] = 0.0
            self.sprt_state[seed_now] = 0.0
            self.bound[seed_now] = 0.0
            self.phi[seed_now] = 0.0
            if d.whitening_alt is not None:
                s1, P1 = whitening.init(d.whitening_alt, int(seed_now.sum()))
                self.wh1_s[seed_now], self.wh1_P[seed_now] = s1, P1
                self.bound1[seed_now] = 0.0
                self.phi1[seed_now] = 0.0
            self.seeded[seed_now] = True
            self.kal_k[seed_now] = 0
        elif not run.all():
            r[~run] = 0.0
        every = run.all()
        eta, s_next, P_next, S0 = whitening.update(d.whitening, self.wh_s, self.wh_P, r)
        self.wh_s = s_next if every else np.where(run[:, None], s_next, self.wh_s)
        self.wh_P = P_next if every else np.where(run[:, None], P_next, self.wh_P)
        bound = None
        if d.bound.active:       # model-error bound from the measured state and flown input
            xm = y @ d.C_pinv.T
            phi, b = robust.update(d.bound, self.phi, xm, self.u_flown)
            self.phi = phi if every else np.where(run[:, None, None], phi, self.phi)
            self.bound = b if every else np.where(run[:, None], b, self.bound)
            bound = self.bound
        if d.whitening_alt is not None:      # the noise model with unmodelled process noise
            eta1, s1n, P1n, S1 = whitening.update(d.whitening_alt, self.wh1_s, self.wh1_P, r)
            self.wh1_s = s1n if every else np.where(run[:, None], s1n, self.wh1_s)
            self.wh1_P = P1n if every else np.where(run[:, None], P1n, self.wh1_P)
            use1 = (self.noise_sel == 1)[:, None]
            if bound is not None:
                assert d.bound_alt is not None, "a robust bound designs one per noise model"
                phi1, b1 = robust.update(d.bound_alt, self.phi1, xm, self.u_flown)
                self.phi1 = phi1 if every else np.where(run[:, None, None], phi1, self.phi1)
                self.bound1 = b1 if every else np.where(run[:, None], b1, self.bound1)
                bound = np.where(use1, self.bound1, self.bound)
            eta0 = eta
            eta = np.where(use1, eta1, eta0)
        if not every:
            eta = np.where(run[:, None], eta, 0.0)
        self.sprt_state, alarm, _, llr = sprt.update(d.sprt, self.sprt_state, eta,
                                                     None if every else run, bound=bound)
        if d.schedule is not None:      # the calm design's test, while the air shows calm
            if seed_now.any():
                schedule.seed(self.sch_dc, self.sch_sprt, self.sch_evS, self.sch_evn,
                              self.sch_age, seed_now)
            (self._sch_gain, self.sch_ll, self.sch_armed, self.sch_level, self.sch_sprt,
             self.sch_evS, self.sch_evn, self.sch_age, alarm_c, win_S, win_n) = schedule.test(
                d.schedule, d.obs_C, self.sch_dc, self.sch_ll, self.sch_armed, self.sch_level,
                self.sch_sprt, self.sch_evS, self.sch_evn, self.sch_age, y, innov, run,
                ~self.fault)
            # a declaration by the calm test alone names the surface on its own windows
            self._sch_only = np.asarray(alarm_c.any(axis=1) & ~alarm.any(axis=1))
            self._sch_win = (alarm_c, win_S, win_n)
            alarm = alarm | alarm_c
        if d.noise is not None:
            self.noise_ll, self.noise_sel = robust.select(
                d.noise, self.noise_ll, self.noise_sel, eta0, S0, eta1, S1, run & ~self.fault)
        # the evidence window of every SPRT test (channel, shift, side): the sum and count of
        # the residual increments since the test last restarted, this sample included
        rho = isolation.increment(d.isolation, r, self.r_prev)
        # a tested sample right after a (re)seed opens a segment: its increment does not follow
        # the one before the gap (isolation.window_cov), a step's signature restarts there
        self._first = run & self.new_seg
        self.new_seg = seed_now | (self.new_seg & ~run)
        if self._sensors:   # innovations of all channels (isolation.onset_tables), last R kept
            ip = d.isolation
            assert ip.wK is not None, "sensor isolation designs the innovation filter wK"
            if seed_now.any():      # the filter restarts with the observer; the kept ones stay
                self.wv_s[seed_now] = 0.0
            eps = np.where(run[:, None], r - self.wv_s, 0.0)
            self.wv_s = np.where(run[:, None], ip.Z * self.wv_s + eps @ ip.wK.T, self.wv_s)
            hist = self.eps_hist
            shifted = np.concatenate([hist[:, 1:], eps[:, None, :]], axis=1)
            self.eps_hist = np.where(run[:, None, None], shifted, hist)
            marks = np.concatenate([self.eps_new[:, 1:], self._first[:, None]], axis=1)
            self.eps_new = np.where(run[:, None], marks, self.eps_new)
            self._eps = eps
        runc = run[:, None, None, None]
        ev_S = self.ev_S + np.where(runc[..., None], rho[:, None, None, None, :], 0.0)
        ev_n = self.ev_n + runc
        restarted = self.sprt_state == 0.0
        self.ev_S = np.where(restarted[..., None], 0.0, ev_S)
        self.ev_n = np.where(restarted, 0, ev_n)
        self._bound_used = np.zeros_like(r) if bound is None else bound
        if d.glr_psi is not None:
            self._glr(eta, run, seed_now)
        return run, innov, r, eta, alarm, llr, ev_S, ev_n

    def _glr(self, eta: np.ndarray, run: np.ndarray, seed_now: np.ndarray) -> None:
        """The GLR of the Kalman residual (``design.glr_signatures``): a candidate onset
        opens every ``glr_stride`` tested samples (at most ``GLR_MAX_CANDIDATES`` alive), each
        sums psi_s(age)' eta per signature s (a fault shape on a surface) for
        ``glr_window_s``; ``_glr_alarm`` (B,) where the largest (sum^2 / den_s(age)) / 2 over
        candidates of a signature s exceeds its threshold ``glr_nats[s]``, ``_glr_surface``
        (B,) the surface of the signature with the largest margin over its threshold,
        ``_glr_kind`` (B,) the kind named at a declaration, whichever test fired
        (``Design.glr_kind``: the step's, unless another shape's margin beats the step's by
        ``isolation.ambiguity_nats``). Restarted with the estimators (seed,
        resync, after every alarm: ``_decide``). With ``[sprt] glr_highpass_s`` the sums read
        eta less its slow mean ``glr_mean`` (``design.glr_highpass``: the signatures through
        the same filter; the mean restarts with the estimators, not after an alarm). With
        ``[sprt] glr_bias_shapes`` (the onset gate, ``design.glr_bias``) a gated candidate
        counts only where its GLR beats a constant bias along its signature's steady
        direction b since the onset, (sum b' eta)^2 / (2 n), by ``glr_bias_nats``."""
        d = self.design
        assert d.glr_psi is not None and d.glr_den is not None
        N = d.glr_psi.shape[0]
        G = self.glr_age.shape[1]
        if seed_now.any():
            self.glr_num[seed_now] = 0.0
            self.glr_bnum[seed_now] = 0.0
            self.glr_age[seed_now] = -1
            self.glr_k[seed_now] = 0
            self.glr_mean[seed_now] = 0.0
            self.glr_bsum[seed_now] = 0.0
        if d.glr_hp is not None:
            mean = self.glr_mean
            self.glr_mean = np.where(run[:, None], mean + d.glr_hp * (eta - mean), mean)
            eta = eta - mean
        rows = np.nonzero(run & (self.glr_k % d.glr_stride == 0))[0]
        slot = (self.glr_k[rows] // d.glr_stride) % G
        self.glr_num[rows, slot] = 0.0
        self.glr_bnum[rows, slot] = 0.0
        self.glr_bsum[rows, slot] = 0.0
        self.glr_age[rows, slot] = 0
        live = (self.glr_age >= 0) & run[:, None]                          # (B, G)
        a = np.clip(self.glr_age, 0, N - 1)
        psi = d.glr_psi[a]                                                 # (B, G, J, p)
        # psi' eta summed channel by channel in order, as the kernel's loop (einsum's order
        # depends on the operands' layout: 1e-11 apart on sums of 1e5 at 1 kHz)
        acc = psi[..., 0] * eta[:, None, None, 0]
        for q in range(1, eta.shape[1]):
            acc = acc + psi[..., q] * eta[:, None, None, q]
        num = self.glr_num + acc
        self.glr_num = np.where(live[..., None], num, self.glr_num)
        if d.bound.active and d.bound.glr_ratio > 0:
            # the least favourable model error within the bound (robust.glr_allowance):
            # the numerator's magnitude less what it allows
            bnum = self.glr_bnum + robust.glr_allowance(psi,
                                                        self._bound_used * d.bound.glr_ratio)
            self.glr_bnum = np.where(live[..., None], bnum, self.glr_bnum)
            mag = np.maximum(np.abs(self.glr_num) - self.glr_bnum, 0.0)
        else:
            mag = self.glr_num
        lam = np.where(live[..., None], 0.5 * mag ** 2 / d.glr_den[a], 0.0)
        if d.glr_bias is not None:
            # the onset gate: the best constant bias along each signature's steady direction
            # since the candidate's onset, against the signature's GLR (channel order, as
            # the kernel's loop)
            gb = d.glr_bias
            qe = gb[None, :, 0] * eta[:, None, 0]                           # (B, J)
            for q in range(1, eta.shape[1]):
                qe = qe + gb[None, :, q] * eta[:, None, q]
            bsum = self.glr_bsum + qe[:, None, :]
            self.glr_bsum = np.where(live[..., None], bsum, self.glr_bsum)
            lam_b = 0.5 * self.glr_bsum ** 2 / (a + 1.0)[..., None]
            gated = (gb != 0.0).any(axis=1)                                # (J,)
            lam = np.where(gated & ~(lam - lam_b > d.glr_bias_nats), 0.0, lam)
        age = np.where(live, self.glr_age + 1, self.glr_age)
        self.glr_age = np.where(age >= N, -1, age)
        self.glr_k = np.where(run, self.glr_k + 1, self.glr_k)
        # each signature against its own threshold (``design.glr_extra_nats``): the margin
        # over it ranks the signatures (with equal thresholds: the largest GLR)
        best = lam.max(axis=1) - d.glr_nats                                # (B, J)
        self._glr_alarm = run & (best.max(axis=1) > 0.0)
        sig = np.argmax(best, axis=1)
        self._glr_surface = sig % 2
        # the kind: the first shape's (a step), unless another beats it by the isolation's
        # ambiguity margin (over a sample or two every shape fits a jump: a 0.1 rad step
        # found by the SPRT in one sample was named a ramp in half the runs)
        first = np.argmax(best[:, :2], axis=1)
        bidx = np.arange(best.shape[0])
        plain = best[bidx, sig] - best[bidx, first] <= d.isolation.ambiguity_nats
        assert d.glr_kind is not None
        self._glr_kind = d.glr_kind[np.where(plain, first, sig)]

    # -- 4: declare, isolate, classify, clear (only where something is happening)
    def _decide(self, run, r, alarm, alarm_any, events, ev_S, ev_n) -> np.ndarray:
        d = self.design
        f_inst, chi2 = isolation.estimate(d.isolation, r, self.r_prev)
        if self._second and self.multi.any():    # both surfaces: their joint estimate
            two = self.multi
            f_inst[two] = isolation.increment(d.isolation, r[two], self.r_prev[two]) \
                @ self._pair_est.T
        f_inst[~run] = 0.0
        detect = run & alarm_any & ~self.fault
        if detect.any():
            self.fault[detect] = True
            self.channels[detect] = alarm[detect]
            self.chi2_sum[detect] = 0.0
            self.win_count[detect] = 0
            self.blk_n[detect] = 0
            self.blk_f[detect] = 0.0
            self.blk_u[detect] = 0.0
            self.clear_count[detect] = 0
            self.unrecoverable[detect] = False
            # name the more likely surface now, on the windows of the tests of the channels
            # that fired (isolation.declare); the GLRs below confirm or change it later
            rows = np.nonzero(detect)[0]
            cand_n = np.where(alarm[rows][:, :, None, None], ev_n[rows], 0)
            cS = ev_S[rows].reshape(rows.size, -1, d.p)
            cn = cand_n.reshape(rows.size, -1)
            best, _, win = isolation.declare(d.isolation, cS, cn)
            if d.schedule is not None and self._sch_only[rows].any():
                calm = self._sch_only[rows]      # the calm test's alone: its windows' surface
                ac, wS, wn = (a[rows[calm]] for a in self._sch_win)
                best[calm] = schedule.name(d.schedule, ac, wS, wn)
            if d.glr_psi is not None:    # an alarm of the GLR alone: its surface
                by_glr = ~alarm[rows].any(axis=1)
                best = np.where(by_glr, self._glr_surface[rows], best)
                # the kind named now: the shape of the GLR's best signature
                self.decl_kind[rows] = self._glr_kind[rows]
            self.actuator[rows] = best
            self.ep_n[rows] = cn[np.arange(rows.size), win]
            self.ep_S[rows] = np.where(self.ep_n[rows, None] > 0,
                                       cS[np.arange(rows.size), win], 0.0)
            # (a test's window restarts at a seed: its increments are consecutive)
            n0 = self.ep_n[rows]
            self.ep_g[rows] = 0
            self.ep_age[rows] = n0 - 1
            self.ep_T[rows] = 0.5 * n0 * (n0 - 1.0)
            self.iso[rows] = -1
            if not self._ext:
                events[detect] |= EVENT_DETECTED
            else:
                self._declared(rows, events)
        infault = run & self.fault
        self.clear_count = np.where(infault & alarm_any, 0,
                                    np.where(infault, self.clear_count + 1, self.clear_count))
        # After an alarm the whitening filter restarts from this residual (see
        # whitening.restart_from), and with it every SPRT test of the row and its evidence
        # window: what was tested so far is explained, only new fault input may raise the next
        # alarm. Otherwise a pulse's after-effect, decaying as (z - K)^k (0.99 per sample on
        # the beta channel at 100 Hz), kept alarming for up to 0.9 s after the pulse ended
        # (p99 0.8 s), so a fault raised by one pulse of a 1 s train could still be declared
        # when the next came, which then went unflagged. Now it clears clear_samples after the
        # pulse. The price: a persistent fault too small to alarm again within clear_samples
        # of fresh evidence clears and is re-detected.
        renew = run & alarm_any
        if renew.any():
            self.wh_s[renew], self.wh_P[renew] = whitening.restart_from(d.whitening, r[renew])
            if d.whitening_alt is not None:
                self.wh1_s[renew], self.wh1_P[renew] = whitening.restart_from(d.whitening_alt,
                                                                              r[renew])
            # the model-error bound restarts with the filter (robust: eq. 2 from 0)
            self.phi[renew] = 0.0
            self.phi1[renew] = 0.0
            self.sprt_state[renew] = 0.0
            self.ev_S[renew] = 0.0
            self.ev_n[renew] = 0
            if d.glr_psi is not None:    # the step GLR restarts with the tests
                self.glr_num[renew] = 0.0
                self.glr_bnum[renew] = 0.0
                self.glr_bsum[renew] = 0.0
                self.glr_age[renew] = -1
                self.glr_k[renew] = 0
        # the free-shape GLR that confirms the declared surface starts with the sample after the
        # declaring one (that sample's evidence is the declaration's own, on its whole window)
        conf = infault & ~detect
        self.chi2_sum[conf] += chi2[conf]
        # the episode window's clock: vehicle samples, tested or not, from its first increment
        started = self.fault & ~detect & ((self.ep_n > 0) | conf)
        self.ep_age = np.where(started, self.ep_age + 1, self.ep_age)
        if conf.any():                   # the episode window of the window-sum GLR grows
            rho = isolation.increment(d.isolation, r, self.r_prev)
            self.ep_S[conf] += rho[conf]
            brk = conf & self._first & (self.ep_n > 0)
            self.ep_g[brk] += 1
            self.ep_T[conf] += self.ep_age[conf]
            self.ep_n[conf] += 1
            if self._sensors:            # ... and so do the onset candidates' matched filters
                rows = np.nonzero(conf & ~self.announced)[0]
                self._candidates_grow(rows)
                # ... and the trend of the partial sums since the declaration
                # (isolation.off_surface_trend): C_t, sum C_m, sum m C_m
                self.tr_S[rows, 0] += rho[rows]
                self.tr_n[rows] += 1
                self.tr_S[rows, 1] += self.tr_S[rows, 0]
                self.tr_S[rows, 2] += self.tr_n[rows, None] * self.tr_S[rows, 0]
        # the classification window holds block means of `window_block` samples (at most ~100
        # slots whatever the rate): the fault estimate and the command applied with it
        acc = infault & (self.win_count < d.window)
        self.blk_f[acc] += f_inst[acc]
        self.blk_u[acc] += self.u_flown[acc]
        self.blk_n[acc] += 1
        fill = acc & (self.blk_n >= d.window_block)
        if fill.any():
            rows = np.nonzero(fill)[0]
            wpos = self.win_count[rows]
            n_blk = self.blk_n[rows, None]
            self.win_f[rows, wpos] = self.blk_f[rows] / n_blk
            self.win_u[rows, wpos] = self.blk_u[rows] / n_blk
            self.win_count[rows] += 1
            self.blk_f[rows] = 0.0
            self.blk_u[rows] = 0.0
            self.blk_n[rows] = 0
        # isolate: GLRs between the single-surface hypotheses since the declaration (isolation
        # module docstring); ``iso`` is their decisive answer (-1 while within the ambiguity
        # margin), ``actuator`` the surface named: the decisive answer, else the last one (at
        # first the declaration's). First the free-shape GLR (per-sample fits) ...
        diff = self.chi2_sum[:, 1] - self.chi2_sum[:, 0]           # > 0 favours aileron
        gap = 2 * d.isolation.ambiguity_nats
        iso = np.where(diff > gap, 0, np.where(-diff > gap, 1, -1))
        # ... and the window-sum GLR over the episode window (the declaration's winning window
        # grown by every sample since): decisive first, the free-shape GLR where it is not
        fr = np.nonzero(self.fault)[0]
        if fr.size:
            _, glr, _ = isolation.declare(d.isolation, self.ep_S[fr, None, :],
                                          self.ep_n[fr, None], self.ep_g[fr, None])
            with np.errstate(invalid="ignore"):  # an empty episode window (a declaration by
                sd = glr[:, 0] - glr[:, 1]       # the step GLR): -inf both, no decision yet
            s_iso = np.where(sd > gap, 0, np.where(-sd > gap, 1, -1))
            iso[fr] = np.where(s_iso >= 0, s_iso, iso[fr])
        prev_iso = self.iso
        prev_act = self.actuator
        if self._ext:
            iso = self._sensor_stage(iso, events)
        self.iso = np.where(self.fault, iso, -1)
        self.actuator = np.where(self.fault, np.where(self.iso >= 0, self.iso, self.actuator),
                                 -1)
        if self._ext:
            # (not once the fault is called unrecoverable: the aircraft then departs from the
            # design model, and its model error is what the watch would see)
            self._second_stage(run & ~detect & ~self.unrecoverable, r, prev_iso, prev_act,
                               events)
        # classify on the isolated surface's window, where it changed (a new sample, or a new
        # isolation); a full window keeps its verdict
        redo = self.fault & (self.iso >= 0) & (fill | (self.iso != prev_iso))
        var = np.broadcast_to(d.isolation.var, (self.batch, 2))
        if self._ext:            # kinds are those of surface faults: not for a sensor; for a
            # pair, the second (latest) surface's, on the window since it was declared
            redo &= (self.iso < 2) & ~self.multi
            if self._second:
                redo |= self.fault & self.multi & fill
                var = np.where(self.multi[:, None], self._pair_var, var)
        if redo.any():
            ri = np.nonzero(redo)[0]
            j = np.where(self.multi[ri], self.actuator[ri], self.iso[ri])
            self.kind[ri] = isolation.classify(d.isolation, self.win_f[ri, :, j],
                                               self.win_u[ri, :, j], self.win_count[ri],
                                               d.T_s * d.window_block,
                                               var[ri, j] / d.window_block)
        self.kind[~self.fault | (self.iso < 0)] = UNKNOWN
        if d.glr_psi is not None:
            # until the classification window is full, the kind named at the declaration (the
            # GLR's best fault shape): the window's fault estimate on the Kalman residual is
            # 4-7x the fault and noisy over its first samples (README, robustness)
            early = self.fault & (self.win_count < d.window) & (self.decl_kind != UNKNOWN)
            if self._ext:    # not a pair's second fault: that kind is its own window's
                early &= ~self.multi
            self.kind = np.where(early, self.decl_kind, self.kind)
        if self._ext:
            self.kind[self.iso >= 2] = UNKNOWN
        # A quiet residual clears a fault only where quiet means healthy: a surface finally
        # classified stuck, floating or weakened is invisible whenever its command matches what
        # it does, so those stay latched until reset.
        final = self.win_count >= d.window           # the classification window is full
        latched = (_LATCHED[self.kind] & final) | self._is_stuck[self.active]
        if self._ext:        # a reading found faulty stays distrusted (a jump is seen once)
            latched = latched | (self.fault & (self.sens >= 0))
        cleared = infault & (self.clear_count >= d.clear_samples) & ~latched
        if self._sensors:    # an alert that goes out now is not cleared in the same step,
            # nor a declaration whose alert waits for the sensor/surface decision: a quiet
            # residual there is no sign of health (a reading's step is seen at its onset, then
            # the observer absorbs it), and the restart at a clear would lose the onset the
            # decision is made on (a 0.05 rad/s p bias at 250 Hz: declared at its onset,
            # cleared unseen, re-declared without its onset and named the aileron)
            cleared &= ~self._ann_now & self.announced
        if d.clear_on_nominal and cleared.any():
            # The Kalman residual's quiet is no sign of health: its predictor explains a
            # persistent fault by the gust states within a few tenths of a second, and the
            # restart at a clear shows it afresh (measured: a 0.05 rad aileron step cleared and
            # was declared again every ~0.3 s). So a fault clears there only once the bank's
            # nominal model also explains the recent samples better than the model in use (the
            # MMST memories, minus twice the discounted log-likelihoods: lower is better;
            # JSBSim Aerosonde, no fault: aileron_bias 0.05-0.11 above nominal, with a 0.05 rad
            # aileron step 0.1-0.2 below it).
            rows = np.arange(self.batch)
            cleared &= self.mem[:, 0] < self.mem[rows, self.active]
        if self._ext:
            self._faults_mask()
        if cleared.any():
            self.fault[cleared] = False
            self.actuator[cleared] = -1
            self.iso[cleared] = -1
            self.kind[cleared] = UNKNOWN
            self.over_count[cleared] = 0     # (every row without a fault has none: rows are
            #                                  independent, whatever the others do)
            self.seeded[cleared] = False     # restart the residual generator clean: the
            events[cleared] |= EVENT_CLEARED  # whitening filter still carries the episode
            if self._ext:                     # (a declaration never announced clears unseen)
                quiet = cleared & ~self.announced
                events[quiet] &= ~EVENT_CLEARED
                self.announced[cleared] = False
                self.multi[cleared] = False
                self.sens[cleared] = -1
                self.faults[cleared] = False
                # the kept innovations were the episode's: the next one's candidates start
                # after it (the observer re-seeds: its first sample opens a segment)
                self.eps_hist[cleared] = 0.0
                self.eps_new[cleared] = False
        if self._ext:
            self.pend_n[infault] += 1
        return f_inst

    # -- 4b: sensor faults and a second surface fault (the kernel: ``kernel._declared``,
    # ``_sensor_stage``, ``_second_stage``)
    def _declared(self, rows: np.ndarray, events: np.ndarray) -> None:
        """A declaration on ``rows``: its alert waits for the sensor/surface decision (with
        ``isolation.sensors``; at most ``sensor_wait_s``), else goes out now. The onset
        candidates are the last R tested samples (``eps_hist``): candidate c starts at the
        c-th; its signature is the onset's (``isolation.onset_tables``) until the next sample
        that opened a segment (``eps_new``: the first after a gap, where the observer was
        re-seeded), and restarts as after a seed there (``after_seed``), at each such sample."""
        self.announced[rows] = not self._sensors
        if not self._sensors:
            events[rows] |= EVENT_DETECTED
        self.pend_n[rows] = 0
        self.multi[rows] = False
        self.cus[rows] = 0.0
        self.sens[rows] = -1
        if self._sensors:
            self.tr_S[rows] = 0.0
            self.tr_n[rows] = 0
            hist = self.eps_hist[rows]                                   # (r, R, p)
            R = hist.shape[1]
            H = self._phi.shape[3]
            top = self._phi.shape[1] - 1
            pos = np.arange(R)
            # the last segment start at or before each kept sample (-1: none)
            last = np.maximum.accumulate(np.where(self.eps_new[rows], pos[None, :], -1), axis=1)
            num = np.zeros((rows.size, R, H))
            den = np.zeros((rows.size, R, H))
            for c in range(R):                   # candidate c: onset at the c-th kept sample
                lt = last[:, c:]                                           # (r, R - c)
                post = lt > c                    # restarted at a seed since the onset
                age = np.minimum(np.where(post, pos[None, c:] - lt, pos[None, c:] - c), top)
                ph = post.astype(int)
                num[:, c] = np.einsum("rtp,rtph->rh", hist[:, c:], self._phi[ph, age])
                den[:, c] = self._dinc[ph, age].sum(axis=1)
            self.cand_num[rows] = num
            self.cand_den[rows] = den
            post = last[:, -1:] > pos[None, :]
            self.cand_post[rows] = post
            self.cand_n[rows] = np.where(post, R - last[:, -1:], R - pos[None, :])

    def _candidates_grow(self, rows: np.ndarray) -> None:
        """Every onset candidate's matched filters of ``rows`` take this tested sample (its
        innovations ``_eps``); a sample that opened a segment (the first after a gap) restarts
        every candidate's signature as after a seed (``_declared``)."""
        top = self._phi.shape[1] - 1
        first = self._first[rows][:, None]
        post = self.cand_post[rows] | first
        n_c = np.where(first, 0, self.cand_n[rows])
        age = np.minimum(n_c, top)
        ph = post.astype(int)
        self.cand_num[rows] += np.einsum("rp,rcph->rch", self._eps[rows], self._phi[ph, age])
        self.cand_den[rows] += self._dinc[ph, age]
        self.cand_n[rows] = n_c + 1
        self.cand_post[rows] = post

    def _sensor_stage(self, iso: np.ndarray, events: np.ndarray) -> np.ndarray:
        """Sensor or surface? The step GLRs over the onset candidates
        (``isolation.onset_tables``) and the evidence off span(G) (``isolation.off_surface``
        on the episode window, or
        ``isolation.off_surface_trend`` on the trend of its partial sums since the
        declaration: what no surface fault of any shape makes; each chi-square with p - 2
        dof under any surface fault), from the declaration until its alert. A sensor is
        named only with that evidence beyond ``2 sensor_off_nats``, and then once its step
        (best onset) beats every surface step (best onset) by ``2 sensor_nats`` and by
        ``sensor_margin`` of its own GLR, or at ``sensor_wait_s`` (the sensor of the best
        step; a sensor named stays named: its reading is distrusted until reset). The alert
        goes out then, or when a surface step beats every sensor step by ``2 sensor_nats``
        without that evidence, or at ``sensor_wait_s`` without it (a surface, the usual
        isolation). The step GLRs alone named a gyro for losses of effectiveness and stuck
        surfaces (not steps: a gyro step can fit them better than a surface step), and a
        surface for slow gyro faults. What the alert said, sensor or surface, stands: a
        surface fault's later course (a loss, a float: not steps) is no evidence of a sensor
        step. A reading repeated exactly ``stuck_repeats`` samples in a row (``_repeats``;
        white measurement noise never repeats a value, a surface fault leaves the noise on
        every reading) is stuck: that sensor is named at once, the longest repeated one (a
        stuck gyro was named a surface in 7-8 of 8 runs by the step GLRs: a frozen reading
        is no step). Returns ``iso`` with the sensor rows as 2 + sensor index; the rows with
        two surface faults keep their isolation."""
        iso = np.where(self.multi, self.iso, iso)
        if not self._sensors:
            return iso
        B = self.batch
        surf_dec = np.zeros(B, bool)
        ev = self.fault & ~self.multi & (self.sens < 0) & ~self.announced
        if ev.any():
            rows = np.nonzero(ev)[0]
            num = self.cand_num[rows]
            lam = num * num / np.maximum(self.cand_den[rows], 1e-300)     # (r, R, H)
            ls, lz = lam[..., :2], lam[..., 2:]
            l_surf = ls.max(axis=(1, 2))                                # best onset, surface
            l_sens_i = lz.max(axis=1)                                   # (r, m)
            best = np.argmax(l_sens_i, axis=1)
            l_sens = l_sens_i[np.arange(rows.size), best]
            sd = l_sens - l_surf
            # what no surface fault can make: the episode window's increments off span(G)
            E = isolation.off_surface(self.design.isolation, self._off_Q, self.ep_S[rows],
                                      self.ep_n[rows], self.ep_g[rows])
            # ... or in the trend of its partial sums since the declaration (consecutive
            # increments only: none across a gap)
            T = isolation.off_surface_trend(self.design.isolation, self._off_Q,
                                            self.tr_S[rows, 1], self.tr_S[rows, 2],
                                            self.tr_n[rows])
            off = (E > self._off_gap) | ((T > self._off_gap) & (self.ep_g[rows] == 0))
            sdec = off & ((sd > np.maximum(self._sens_gap, self._sens_margin * l_sens))
                          | (self.pend_n[rows] >= self._wait))
            self.sens[rows[sdec]] = best[sdec]
            if self._stuck_n:        # a stuck reading (the longest repeated one) is named
                same = np.where(self._stuck_ok[None, :], self.same_n[rows], -1)
                st = np.argmax(same, axis=1)
                stuck = same[np.arange(rows.size), st] >= self._stuck_n
                self.sens[rows[stuck]] = st[stuck]
                off = off | stuck
            # a surface: its step beats every sensor's, or no sensor bias or drift explains
            # the episode window as well as a surface fault does (isolation.sensor_misfit)
            M = isolation.sensor_misfit(self.design.isolation, self._shapes, self.ep_S[rows],
                                        self.ep_n[rows], self.ep_g[rows], self.ep_T[rows])
            surf_dec[rows] = ((-sd > self._sens_gap) | (M - E > self._surf_gap)) & ~off
        sensed = self.fault & (self.sens >= 0)
        ann = self.fault & ~self.announced & (sensed | surf_dec | (self.pend_n >= self._wait))
        self._ann_now = ann
        if ann.any():
            events[ann] |= EVENT_DETECTED
            self.announced[ann] = True
        return np.where(sensed, 2 + self.sens, iso)

    def _second_stage(self, run, r, prev_iso, prev_act, events) -> None:
        """Both surfaces: once one surface is isolated (``iso`` decisive), the window-sum GLR of
        the increments' component that surface's fault cannot reach
        (``isolation.second_direction``), ``S^2 / (n - a' lag a)`` over two staggered windows
        of 2 ``window_s`` (each restarts when full, half a length apart; the Kalman residual's
        from ``second_settle_s`` after the first surface is isolated), against
        2 ln(1 / sprt.alpha) as the SPRT's threshold; it names the other surface (its own
        ``fault_detected``, the latest fault) and the pair models take over. The isolation is
        then frozen, and the fault clears as one."""
        d = self.design
        self.actuator = np.where(self.multi, prev_act, self.actuator)
        if not self._second:
            return
        watch = run & self.fault & self.announced & ~self.multi & (self.sens < 0) & (
            (self.iso == 0) | (self.iso == 1)) & (self.iso == prev_iso)
        fresh = ~watch & self.fault           # (the rows being decided: row by row, as the kernel)
        self.cus[fresh] = 0.0
        # both windows start ``_sec_settle`` samples later, the second half a length after
        self.cus[fresh, 1] = -self._sec_settle
        self.cus[fresh, 3] = -0.5 * self._sec_len - self._sec_settle
        if not watch.any():
            return
        rows = np.nonzero(watch)[0]
        j = self.iso[rows]
        rho = isolation.increment(d.isolation, r[rows], self.r_prev[rows])
        x = (self._sec_a[j] * rho).sum(axis=1)
        c = self.cus[rows]                     # [S_1, n_1, S_2, n_2]
        for w in (0, 2):
            on = c[:, w + 1] >= 0
            c[:, w] = np.where(on, c[:, w] + x, 0.0)
            c[:, w + 1] += 1
        n1 = np.maximum(c[:, [1, 3]], 1.0)
        lam = np.where(c[:, [1, 3]] >= 1, c[:, [0, 2]] ** 2 / (n1 - self._sec_l[j][:, None]),
                       0.0)
        full = c[:, [1, 3]] >= self._sec_len
        c[:, 0] = np.where(full[:, 0], 0.0, c[:, 0])
        c[:, 1] = np.where(full[:, 0], 0.0, c[:, 1])
        c[:, 2] = np.where(full[:, 1], 0.0, c[:, 2])
        c[:, 3] = np.where(full[:, 1], 0.0, c[:, 3])
        self.cus[rows] = c
        fire = lam.max(axis=1) > self._sec_h
        if fire.any():
            fr = rows[fire]
            self.multi[fr] = True
            self.actuator[fr] = 1 - j[fire]
            self.cus[fr] = 0.0
            events[fr] |= EVENT_DETECTED
            # the second surface's kind: a classification window of its own, from now
            self.win_count[fr] = 0
            self.blk_n[fr] = 0
            self.blk_f[fr] = 0.0
            self.blk_u[fr] = 0.0
            self.kind[fr] = UNKNOWN

    def _faults_mask(self) -> None:
        """``faults``: the declared hypothesis of each row, both surfaces for a pair."""
        H = self.faults.shape[1]
        fm = self.fault[:, None] & (self.actuator[:, None] == np.arange(H)[None, :])
        fm[:, :2] |= self.multi[:, None]
        self.faults = fm

    # -- 5: MMST bank: every model's filter, the switching index, the active LQG
    def _bank(self, y, valid, events):
        d = self.design
        B, m = self.batch, d.model.m
        seed_bank = valid & ~self.bank_seeded
        if seed_bank.any():
            pr = self._plant_rows
            Xs = self.X[seed_bank]
            Xs[:, pr] = (y[seed_bank] @ self._seed.T)[:, pr]
            self.X[seed_bank] = Xs
            self.bank_seeded[seed_bank] = True
        e = np.tile(y, (1, self._nm)) - self.X @ self._C.T                 # (B, nm m)
        if not valid.all():
            e = np.where(valid[:, None], e, 0.0)
        w = e @ self._Linv.T
        e2 = (w * w).reshape(B, self._nm, m).sum(axis=2) + self._logdet
        self.mem, J = mmst.index_update(d.mmst, self.mem, e2, valid)
        if self.fault.any() or self.active.any():
            new_active = mmst.select(d.mmst, J, self._allowed(), self.active, self.since_switch)
        else:
            new_active = self.active                    # nominal everywhere, nothing to pick
        switched = new_active != self.active
        Xpost = self.X + e @ self._M.T
        U = (Xpost @ self._G.T).reshape(B, self._nm, 2) * -1.0
        bidx = np.arange(B)
        trk = self.trk_mode > 0
        trk_err = np.zeros(B)
        if trk.any():
            trk_err, trk_used, integrate = self._track(U, Xpost, new_active, trk)
        u_raw = U[bidx, new_active]
        switched_from = np.where(switched, self.active, -1)
        if switched.any():
            old_cmd = U[bidx, self.active] + self.blend
            self.blend[switched] = (old_cmd - u_raw)[switched]
            self.since_switch[switched] = 0
            events[switched] |= EVENT_SWITCHED
        self.active = new_active
        self.since_switch += 1
        lim = d.model.limit_rad
        u_want = u_raw + self.blend
        u = np.clip(u_want, -lim, lim)
        if trk.any():
            # conditional integration: not while the error is limited or a surface saturates
            integrate &= valid & (np.abs(u_want) <= lim).all(axis=1)
            self.trk_z = np.where(integrate, self.trk_z + d.T_s * trk_used, self.trk_z)
        if not valid.all():
            # no sample, no command sent: the vehicle goes on with the one it has
            u = np.where(valid[:, None], u, self.u_prev)
        self.blend *= d.mmst.blend_decay
        return u, Xpost, switched_from, trk_err

    def _track(self, U, Xpost, active, trk):
        """Add the tracking laws to every model's command ``U`` (B, nm, 2) in the rows ``trk``
        (lqg "Tracking"): ``-(K_t - K) x_hat + F_t x_ref - k_z z`` per model, with ``x_ref``
        the setpoint (a heading moved by whole turns next to the estimate, and no further
        than ``heading_error_limit_rad`` from it). Returns (error, error used, may integrate),
        each (B,): the active model's tracking error (heading wrapped to [-pi, pi)), the error
        the laws saw, and whether it is not limited."""
        B = self.batch
        bidx = np.arange(B)
        mi = np.maximum(self.trk_mode - 1, 0)
        xa = Xpost[bidx, self._offs[active] + self._trk_state[mi]]
        err = xa - self.trk_ref
        heading = self.trk_mode == 1
        err = np.where(heading, err - 2.0 * np.pi * np.floor((err + np.pi) / (2.0 * np.pi)),
                       err)
        lim = self._trk_limit
        used = np.where(heading, np.clip(err, -lim, lim), err)
        x_ref = xa - used
        Xp = Xpost[:, self._plant_idx]                                       # (B, nm, n)
        add = (-np.einsum("bmn,bmjn->bmj", Xp, self._trk_dK[mi])
               + self._trk_F[mi] * x_ref[:, None, None]
               - self._trk_kz[mi] * self.trk_z[:, None, None])
        U += np.where(trk[:, None, None], add, 0.0)
        err = np.where(trk, err, 0.0)
        return err, np.where(trk, used, 0.0), trk & (np.abs(err) <= self._trk_band)

    def _allowed(self) -> np.ndarray:
        """(B, models) which models may compete, from the FDI decision."""
        allowed = np.zeros((self.batch, self._nm), bool)
        allowed[:, 0] = ~self.fault
        fa = self.fault[:, None]
        if self._ext:                       # sensor rows and pair rows have their own models
            sensed = self.fault & (self.sens >= 0)
            fa = (self.fault & ~sensed & ~self.multi)[:, None]
        act_rows = self.iso[:, None]        # ambiguous (-1): both surfaces' models compete
        allowed |= fa & (self._act[None, :] >= 0) & (self._act[None, :] <= 1) & (
            (act_rows < 0) | (self._act[None, :] == act_rows))
        # Giving up a surface needs positive evidence: stuck models compete only once the
        # fault is finally classified stuck or float (a full window: a saturating pulse looks
        # stuck while it lasts), and then they alone.
        gave_up = (_GAVE_UP[self.kind] & (self.win_count >= self.design.window))[:, None]
        allowed &= np.where(gave_up, self._is_stuck[None, :], ~self._is_stuck[None, :]) | ~fa
        if self._ext:
            own = (sensed[:, None] & (self._sens[None, :] == self.sens[:, None])) | (
                self.multi[:, None] & self._pair[None, :])
            # without a model of its own a row keeps the surface models (pair) or nominal
            none = ~own.any(axis=1)
            allowed |= own
            allowed[:, 0] |= none & sensed
            allowed |= (none & self.multi)[:, None] & (self._act[None, :] >= 0) & (
                self._act[None, :] <= 1) & ~self._is_stuck[None, :]
        if self._sensors:    # a declaration whose alert waits for the sensor / surface
            # decision reconfigures nothing yet: the controller follows the alert (else a
            # surface model flew on a gyro bias, and controller_switched came before its
            # fault_detected: tests/test_e2e_service.py)
            pend = self.fault & ~self.announced
            allowed[pend] = False
            allowed[pend, 0] = True
        if not self.reconfigure:
            allowed[:] = False
            allowed[:, 0] = True
        return allowed

    # -- 6: authority, judged on the persistent-fault estimate (a pulse model's fast, noisy
    # estimate is read through its actuator's bias model)
    def _authority(self, Xpost, f_inst, events) -> np.ndarray:
        d = self.design
        B = self.batch
        bidx = np.arange(B)
        lim = d.model.limit_rad
        amodel = self._authority_model[self.active]
        fidx = self._fidx[amodel]
        has_f = fidx >= 0
        fval = np.where(has_f, Xpost[bidx, np.maximum(fidx, 0)], 0.0)
        kname = self._kindname[amodel]
        aj = np.clip(self._act[amodel], 0, 1)
        need = np.abs(fval)
        drift = kname == "drift"
        if drift.any():
            rate = Xpost[bidx, np.minimum(np.maximum(fidx, 0) + 1, Xpost.shape[1] - 1)]
            need = np.where(drift, np.abs(fval + rate * d.authority_horizon_s), need)
        over = np.where(kname == "stuck",
                        np.abs(self._ss_gain[amodel] * fval) > lim[1 - aj],
                        need > lim[aj])
        if self._pair_fidx is not None:
            # both surfaces biased: trimming needs u_j = -f_j on each (B has full column rank,
            # so the only equilibrium at x = 0 has zero net deflections), within its limit
            pr = self._pair[amodel]
            over = over | (pr & (np.abs(Xpost[:, self._pair_fidx]) > lim).any(axis=1))
            has_f = has_f | pr
        self.over_count = np.where(self.fault & has_f & over, self.over_count + 1, 0)
        unrec = (self.over_count >= d.authority_persist) & ~self.unrecoverable
        if unrec.any():
            self.unrecoverable[unrec] = True
            events[unrec] |= EVENT_UNRECOVERABLE
        fault_est = np.zeros((B, 2))
        fidx_a = self._fidx[self.active]
        f_active = np.where(fidx_a >= 0, Xpost[bidx, np.maximum(fidx_a, 0)], 0.0)
        aj = np.clip(self._act[self.active], 0, 1)
        fault_est[bidx, aj] = np.where((fidx_a >= 0) & ~self._is_stuck[self.active], f_active,
                                       f_inst[bidx, aj])
        if self._ext:
            if self._pair_fidx is not None:          # both surfaces' estimated biases
                pr = self._pair[self.active]
                fault_est[pr] = Xpost[pr][:, self._pair_fidx]
            fault_est[self.sens >= 0] = 0.0          # no surface fault estimated
        fault_est[~self.fault] = 0.0
        return fault_est

    # -- 7: predictions for the next sample
    def _predict(self, y, valid, u, innov, Xpost) -> None:
        d = self.design
        B = self.batch
        fa = Xpost[:, self._add_fidx]                                        # (B, n_add)
        U_eff = self._effective_inputs(u, fa)
        self.X = Xpost @ self._A.T + U_eff.reshape(B, -1) @ self._Bu.T
        self.pred_fa, self.pred_ueff = fa, U_eff      # kept to correct by the applied input
        gain = innov @ d.obs.L.T
        if self._start_rows is not None:      # the time-varying start's L_k (``_residual_test``)
            assert d.start_L is not None
            tv, k = self._start_rows
            gain[tv] = np.einsum("bnm,bm->bn", d.start_L[k], innov[tv])
        if d.schedule is not None:          # (the observer's correction L innov, as applied)
            self.sch_dc = schedule.predict(d.obs_A_d, np.eye(gain.shape[1]), self.sch_dc,
                                           gain, self._sch_gain, valid)
        x_next = self.xhat @ d.obs_A_d.T + u @ d.obs_B_d.T + gain
        self.xhat = x_next if valid.all() else np.where(valid[:, None], x_next, self.xhat)
        self.seeded &= valid          # a gap forces a re-seed at the next valid sample
        self.u_prev = u

    def _effective_inputs(self, u: np.ndarray, fa: np.ndarray) -> np.ndarray:
        """(B, nm, 2) the input each bank model feeds its plant for command ``u`` (B, 2): each
        additive-fault model the deflection it believes the surface made, clip(u + f_hat) (the
        mechanical limit acts after the fault), as u_eff + f_hat; ``fa`` (B, n_add) its f_hat."""
        U_eff = np.repeat(u[:, None, :], self._nm, axis=1)
        if self._add_models.size:
            lim = self.design.model.limit_rad
            ja = self._add_act
            ua = u[:, ja]
            U_eff[:, self._add_models, ja] = np.clip(ua + fa, -lim[ja], lim[ja]) - fa
        return U_eff

    def y_minus_C(self, y: np.ndarray, xhat: np.ndarray) -> np.ndarray:
        """Output error y - C xhat of the FDI observer."""
        return y - xhat @ self.design.obs_C.T


class _KernelResult(StepResult):
    """The :class:`StepResult` of the compiled kernel: every field is a view into the kernel's
    output rows (``kernel.N_OUT_*``), sliced when first read and then kept (a field read is an
    instance attribute from then on). A tick reads few of them (the service: ``u`` and
    ``events``), and 15 views built up front cost more than the rest of the Python around the
    kernel call (4 us of the 17 us of a step, ``benchmarks.bench_tick``). The arrays are the
    step's own (fresh every step), as the numpy reference's are."""


class _OutView:
    """Non-data descriptor of one :class:`_KernelResult` field: ``out[b][index]``, with ``out``
    the (float, int, bool) output rows and ``(b, index)`` from the result's field map."""
    __slots__ = ("name",)

    def __init__(self, name: str):
        self.name = name

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        d = obj.__dict__
        b, index = d["_fields"][self.name]
        view = d["_out"][b][index]
        d[self.name] = view
        return view


def _output_fields(p: int, H: int) -> dict[str, tuple[int, tuple[slice, object]]]:
    """Field -> (output row: 0 float, 1 int, 2 bool; index) of the kernel's outputs."""
    a = slice(None)
    return {
        "u": (0, (a, slice(0, 2))), "residual": (0, (a, slice(2, 2 + p))),
        "innovation": (0, (a, slice(2 + p, 2 + 2 * p))),
        "sprt": (0, (a, slice(2 + 2 * p, 2 + 3 * p))),
        "fault_estimate": (0, (a, slice(2 + 3 * p, 4 + 3 * p))),
        "bound": (0, (a, slice(4 + 3 * p, 4 + 4 * p))),
        "tracking_error": (0, (a, 4 + 4 * p)),
        "actuator": (1, (a, 0)), "kind": (1, (a, 1)), "controller": (1, (a, 2)),
        "switched_from": (1, (a, 3)), "events": (1, (a, 4)), "sensor": (1, (a, 5)),
        "fault": (2, (a, 0)), "channels": (2, (a, slice(1, 1 + p))), "tested": (2, (a, 1 + p)),
        "isolated": (2, (a, 2 + p)), "faults": (2, (a, slice(3 + p, 3 + p + H)))}


def _one_hot(hyp: np.ndarray, H: int) -> np.ndarray:
    """(B, H) bool: hypothesis ``hyp`` (B,) of each row set (-1: none)."""
    return np.asarray(hyp)[:, None] == np.arange(H)[None, :]


for _name in StepResult.__dataclass_fields__:
    setattr(_KernelResult, _name, _OutView(_name))
del _name


def _result(of: np.ndarray, oi: np.ndarray, ob: np.ndarray,
            fields: dict[str, tuple[int, tuple[slice, object]]]) -> StepResult:
    """StepResult of views into the kernel's output rows (``_output_fields``)."""
    res = object.__new__(_KernelResult)
    res.__dict__.update(_out=(of, oi, ob), _fields=fields)
    return res


def kernel_status() -> _backend.KernelStatus:
    """The implementation ``Core.step`` uses in this process (decided once; ``backend``)."""
    return _backend.load()
