"""The core's state: one typed record of arrays with a leading batch axis B (pure).

:class:`CoreState` holds everything :class:`~ftc_service.core.engine.Core` carries from one
sample to the next, for B independent rows. Both implementations of the step share it: the numpy
reference (``engine``) reads and replaces its arrays, the compiled kernel (``kernel``) updates
them in place. For the kernel the arrays are views into three flat buffers (one per dtype,
``CoreState.allocate(..., flat=True)``), each field stored with the batch index fastest
(a field of shape (B, k...) is a (k..., B) block of its buffer), so the kernel's loops over rows
run on contiguous memory; the fields still have the shapes below.

The fields (name: shape, dtype -- meaning):

* ``xhat``: (B, n) float -- FDI observer estimate (prior of the next sample)
* ``r_prev``: (B, p) float -- residual of the previous tested sample
* ``wh_s``, ``wh_P``: (B, p) float -- whitening filter state and variance
* ``sprt_state``: (B, p, S, 2) float -- SPRT log-likelihood ratios per channel, shift, side
* ``chi2_sum``: (B, 2) float -- isolation misfits summed since the declaration
* ``win_f``, ``win_u``: (B, W, 2) float -- classification window: fault estimate, command
* ``blk_f``, ``blk_u``: (B, 2) float -- the window slot being accumulated
* ``X``: (B, N) float -- every bank model's state estimate (prior), stacked
* ``mem``: (B, nm) float -- MMST index memory per model
* ``blend``: (B, 2) float -- bumpless-transfer offset, rad
* ``u_prev``: (B, 2) float -- command of the previous step, rad
* ``u_flown``: (B, 2) float -- input the plant flew over the last period (reported or assumed), rad
* ``ev_S``, ``ev_n``: (B, p, S, 2, p), (B, p, S, 2) float, int -- each SPRT test's evidence window:
  sum and count of residual increments since its restart
* ``ep_S``, ``ep_n``: (B, p), (B,) float, int -- the fault episode's window (the declaration's
  winning window grown since): sum and count of increments
* ``pred_fa``, ``pred_ueff``: (B, n_add), (B, nm, 2) float -- fault estimates and effective inputs
  the last prediction used
* ``actuator``, ``iso``, ``kind``: (B,) int -- surface named (-1 none), the GLR's decisive surface
  (-1 ambiguous), kind index
* ``clear_count``, ``win_count``, ``blk_n``: (B,) int -- H0 run length, window slots, slot samples
* ``over_count``: (B,) int -- samples the authority shortfall has lasted
* ``active``, ``since_switch``: (B,) int -- active model, samples since the last switch
* ``seeded``, ``bank_seeded``: (B,) bool -- observer / bank initialised from a sample
* ``fault``, ``unrecoverable``: (B,) bool -- fault declared; fault_unrecoverable raised
* ``channels``: (B, p) bool -- channels that fired at the declaration
* ``bound``, ``bound1``: (B, p) float -- model-error bound on the innovations (``robust``), noise
  model 0 / 1
* ``phi``, ``phi1``: (B, nb, ne) float -- its per-entry filters (``robust`` eq. 2, nb = p; on
  the Kalman residual eq. 4, nb = the predictor's states), noise model 0 / 1
* ``wh1_s``, ``wh1_P``: (B, p) float -- whitening filter of noise model 1 (with the unmodelled
  process noise)
* ``noise_ll``: (B, 2) float -- discounted log-likelihoods of noise models 0 and 1
  (``robust.select``)
* ``noise_sel``: (B,) int -- the noise model the test reads (0 or 1)
* ``trk_mode``: (B,) int -- setpoint tracked: 0 none (regulation to zero), 1 heading, 2 roll
  (``lqg`` "Tracking")
* ``trk_ref``: (B,) float -- the setpoint, rad (a heading any value, wrapped in the error)
* ``trk_z``: (B,) float -- integral of the tracking error, rad s
* ``wv_s``: (B, p) float -- the steady-state innovations filter of all residual channels
  (``isolation.onset_tables``; never restarted by an alarm)
* ``eps_hist``: (B, R, p) float -- its last R innovations (onset candidates;
  ``isolation.sensors``)
* ``cand_num``, ``cand_n``: (B, R, H), (B, R) float, int -- per onset candidate of the episode:
  each hypothesis's matched-filter sum since, the samples in it
* ``sens``: (B,) int -- the sensor the step GLRs name (-1 none)
* ``announced``: (B,) bool -- the declaration's ``fault_detected`` went out (it waits for the
  sensor/surface decision)
* ``pend_n``: (B,) int -- samples since the declaration
* ``multi``: (B,) bool -- a second surface fault declared (both surfaces faulted)
* ``cus``: (B, 4) float -- the second-surface GLR's two staggered windows: sum, count, sum, count
* ``faults``: (B, H) bool -- active faults by hypothesis (aileron, rudder, then the sensors)
* ``glr_num``, ``glr_age``: (B, G, J), (B, G) float, int -- per onset candidate of the GLR
  (``[sprt] glr_window_s``): each signature's matched-filter sum since its onset (J: the fault
  shapes ``[sprt] glr_shapes`` on each surface, ``Design.glr_psi``), the innovations in it
  (-1: no candidate)
* ``glr_k``: (B,) int -- samples tested since the GLR last restarted (a candidate opens every
  ``Design.glr_stride``)
* ``decl_kind``: (B,) int -- the kind the GLR's best signature named at the declaration
  (``Design.glr_kind``; unknown without the GLR): the kind reported until the classification
  window is full
* ``y_last``: (B, m) float -- the last valid reading of each output, and ``same_n``: (B, m) int
  -- how many valid samples in a row repeated it exactly (a stuck reading: white measurement
  noise never repeats a value; ``isolation.sensors``, ``[isolation] stuck_repeats``)
* ``glr_bnum``: (B, G, J) float -- per GLR candidate and signature, the model-error bound's
  allowance sum_s |psi(s)|' b (``robust.glr_allowance``; 0 without ``[robust] kalman_bound``)
* ``new_seg``: (B,) bool -- the observer was (re)seeded: the next tested sample opens a new
  segment of the residual (its increment shares no noise with the one before the gap,
  ``isolation.window_cov``; a step's signature restarts, ``isolation.onset_tables``
  ``after_seed``)
* ``eps_new``: (B, R) bool -- which kept innovations (``eps_hist``) opened a segment
* ``cand_den``: (B, R, H) float -- per onset candidate, each hypothesis's matched-filter
  energy sum psi' wS^-1 psi over its samples (the GLR's denominator), and ``cand_post``: (B, R)
  bool -- its signature restarted at a seed since its onset (``cand_n`` then counts the samples
  since that seed)
* ``ep_g``: (B,) int -- breaks (gaps) among the episode window's increments; ``ep_age``: (B,)
  int -- vehicle samples (tested or not) from the window's first increment to the last;
  ``ep_T``: (B,) float -- the sum of its increments' offsets in vehicle samples (a drift's
  window sum, ``isolation.sensor_misfit``)
* ``tr_S``: (B, 3, p) float -- since the declaration, while its alert waits (sensor naming): the
  partial sum C_t of the episode's increments, sum_m C_m and sum_m m C_m; ``tr_n``: (B,) int --
  t, their count (``isolation.off_surface_trend``)
* ``kal_k``: (B,) int -- samples tested since the FDI observer's last (re)seed, up to the
  length of the Kalman residual's time-varying start (``Design.start_L``; 0 without it)
* ``glr_mean``: (B, p) float -- the slow mean of each innovation the GLR's input is taken off
  (``[sprt] glr_highpass_s``, ``design.glr_highpass``; 0 on channels without one)
* ``sch_dc``: (B, n) float -- the turbulence schedule's calm predictor less the FDI observer,
  xhat_c - xhat (``[disturbance] schedule``, ``core.schedule``; 0 without it)
* ``sch_ll``: (B,) float -- its discounted log-likelihood ratio calm vs rough, nats;
  ``sch_armed``: (B,) bool -- the calm test armed; ``sch_level``: (B,) int -- tested samples in
  a row within the level-flight gate; ``sch_age``: (B,) int -- tested samples since the seed
  (the start-up tables' index)
* ``sch_sprt``: (B, p, S, 2) float -- the calm SPRT, and ``sch_evS``, ``sch_evn``:
  (B, p, S, 2, p), (B, p, S, 2) float, int -- its tests' evidence windows (sums of the calm
  residuals since each restarted, and their counts)
* ``glr_bsum``: (B, G, J) float -- per GLR candidate and signature, the sum since its onset of
  the innovations along the signature's steady direction (the onset gate, ``[sprt]
  glr_bias_shapes``, ``design.glr_bias``; 0 without it)

Dimensions: n plant states, p residual channels, S SPRT shifts, W window slots, N stacked bank
states, nm bank models, n_add additive-fault models, ne uncertain entries of [A B]
(:class:`StateDims`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, overload

import numpy as np

__all__ = ["StateDims", "CoreState", "FIELDS", "StateAttributes"]


@dataclass(frozen=True)
class StateDims:
    """Sizes of the state arrays (besides the batch B)."""
    n: int        # plant states
    m: int        # measured outputs
    p: int        # residual channels
    S: int        # SPRT shifts per channel
    W: int        # classification window slots
    N: int        # stacked bank states
    nm: int       # bank models
    n_add: int    # additive-fault (bias, drift, pulse) models
    ne: int = 0   # nonzero (uncertain) entries of [A B] (robust bound filters)
    nb: int = 0   # states of each bound filter: p (eq. 2), n_o on the Kalman residual (eq. 4)
    R: int = 1    # onset candidates kept (sensor-fault step GLRs)
    H: int = 7    # fault hypotheses: 2 surfaces + m sensors
    G: int = 1    # onset candidates of the GLR (Kalman residual)
    J: int = 2    # GLR signatures (fault shapes x 2 surfaces)


# name -> (dtype, shape after B as StateDims attribute names or ints). The order is the layout
# of the flat buffers (the kernel addresses the fields by their index in this table).
FIELDS: dict[str, tuple[type[np.generic], tuple[str | int, ...]]] = {
    "xhat": (np.float64, ("n",)),
    "r_prev": (np.float64, ("p",)),
    "wh_s": (np.float64, ("p",)),
    "wh_P": (np.float64, ("p",)),
    "sprt_state": (np.float64, ("p", "S", 2)),
    "chi2_sum": (np.float64, (2,)),
    "win_f": (np.float64, ("W", 2)),
    "win_u": (np.float64, ("W", 2)),
    "blk_f": (np.float64, (2,)),
    "blk_u": (np.float64, (2,)),
    "X": (np.float64, ("N",)),
    "mem": (np.float64, ("nm",)),
    "blend": (np.float64, (2,)),
    "u_prev": (np.float64, (2,)),
    "u_flown": (np.float64, (2,)),
    "ev_S": (np.float64, ("p", "S", 2, "p")),
    "ep_S": (np.float64, ("p",)),
    "pred_fa": (np.float64, ("n_add",)),
    "pred_ueff": (np.float64, ("nm", 2)),
    "actuator": (np.int64, ()),
    "iso": (np.int64, ()),
    "kind": (np.int64, ()),
    "clear_count": (np.int64, ()),
    "win_count": (np.int64, ()),
    "blk_n": (np.int64, ()),
    "over_count": (np.int64, ()),
    "active": (np.int64, ()),
    "since_switch": (np.int64, ()),
    "ev_n": (np.int64, ("p", "S", 2)),
    "ep_n": (np.int64, ()),
    "seeded": (np.bool_, ()),
    "bank_seeded": (np.bool_, ()),
    "fault": (np.bool_, ()),
    "unrecoverable": (np.bool_, ()),
    "channels": (np.bool_, ("p",)),
    # robustness (ftc_service.core.robust); after the others so their indices stay
    "bound": (np.float64, ("p",)),
    "phi": (np.float64, ("nb", "ne")),
    "wh1_s": (np.float64, ("p",)),
    "wh1_P": (np.float64, ("p",)),
    "bound1": (np.float64, ("p",)),
    "phi1": (np.float64, ("nb", "ne")),
    "noise_ll": (np.float64, (2,)),
    "noise_sel": (np.int64, ()),
    # reference tracking (lqg "Tracking"); after the others so their indices stay
    "trk_mode": (np.int64, ()),
    "trk_ref": (np.float64, ()),
    "trk_z": (np.float64, ()),
    # sensor and simultaneous faults (``isolation.sensors``, ``second_fault``)
    "wv_s": (np.float64, ("p",)),
    "eps_hist": (np.float64, ("R", "p")),
    "cand_num": (np.float64, ("R", "H")),
    "cand_n": (np.int64, ("R",)),
    "sens": (np.int64, ()),
    "announced": (np.bool_, ()),
    "pend_n": (np.int64, ()),
    "multi": (np.bool_, ()),
    "cus": (np.float64, (4,)),
    "faults": (np.bool_, ("H",)),
    # the step GLR on the Kalman residual (numpy reference only, as above)
    "glr_num": (np.float64, ("G", "J")),
    "glr_age": (np.int64, ("G",)),
    "glr_k": (np.int64, ()),
    "decl_kind": (np.int64, ()),
    # stuck readings (``isolation.sensors``); after the others so their indices stay
    "y_last": (np.float64, ("m",)),
    "same_n": (np.int64, ("m",)),
    # the model-error bound's allowance in each GLR candidate's numerator (Kalman residual,
    # ``robust.glr_allowance``; numpy reference only: the kernel refuses such a design)
    "glr_bnum": (np.float64, ("G", "J")),
    # gaps in the isolation's evidence; after the others so their indices stay
    "new_seg": (np.bool_, ()),
    "eps_new": (np.bool_, ("R",)),
    "cand_den": (np.float64, ("R", "H")),
    "cand_post": (np.bool_, ("R",)),
    "ep_g": (np.int64, ()),
    "ep_age": (np.int64, ()),
    "ep_T": (np.float64, ()),
    # the trend of the episode's partial sums since the declaration (sensor naming)
    "tr_S": (np.float64, (3, "p")),
    "tr_n": (np.int64, ()),
    # the Kalman residual's time-varying start (``Design.start_L``); after the others
    "kal_k": (np.int64, ()),
    # the GLR input's slow mean (``[sprt] glr_highpass_s``); after the others so their
    # indices stay
    "glr_mean": (np.float64, ("p",)),
    # the turbulence schedule's calm predictor and test (``[disturbance] schedule``,
    # ``core.schedule``); after the others so their indices stay
    "sch_dc": (np.float64, ("n",)),
    "sch_ll": (np.float64, ()),
    "sch_armed": (np.bool_, ()),
    "sch_level": (np.int64, ()),
    "sch_sprt": (np.float64, ("p", "S", 2)),
    "sch_evS": (np.float64, ("p", "S", 2, "p")),
    "sch_evn": (np.int64, ("p", "S", 2)),
    "sch_age": (np.int64, ()),
    # the GLR's onset gate (``[sprt] glr_bias_shapes``); after the others
    "glr_bsum": (np.float64, ("G", "J")),
}
_DTYPES: tuple[type[np.generic], ...] = (np.float64, np.int64, np.bool_)


def _shape(dims: StateDims, spec: tuple[str | int, ...]) -> tuple[int, ...]:
    return tuple(getattr(dims, s) if isinstance(s, str) else int(s) for s in spec)


@dataclass(eq=False)
class CoreState:
    """The state of B rows (module docstring for the fields). Build with :meth:`allocate`."""
    xhat: np.ndarray
    r_prev: np.ndarray
    wh_s: np.ndarray
    wh_P: np.ndarray
    sprt_state: np.ndarray
    chi2_sum: np.ndarray
    win_f: np.ndarray
    win_u: np.ndarray
    blk_f: np.ndarray
    blk_u: np.ndarray
    X: np.ndarray
    mem: np.ndarray
    blend: np.ndarray
    u_prev: np.ndarray
    u_flown: np.ndarray
    ev_S: np.ndarray
    ep_S: np.ndarray
    pred_fa: np.ndarray
    pred_ueff: np.ndarray
    actuator: np.ndarray
    iso: np.ndarray
    kind: np.ndarray
    clear_count: np.ndarray
    win_count: np.ndarray
    blk_n: np.ndarray
    over_count: np.ndarray
    active: np.ndarray
    since_switch: np.ndarray
    ev_n: np.ndarray
    ep_n: np.ndarray
    seeded: np.ndarray
    bank_seeded: np.ndarray
    fault: np.ndarray
    unrecoverable: np.ndarray
    channels: np.ndarray
    bound: np.ndarray
    phi: np.ndarray
    wh1_s: np.ndarray
    wh1_P: np.ndarray
    bound1: np.ndarray
    phi1: np.ndarray
    noise_ll: np.ndarray
    noise_sel: np.ndarray
    trk_mode: np.ndarray
    trk_ref: np.ndarray
    trk_z: np.ndarray
    wv_s: np.ndarray
    eps_hist: np.ndarray
    cand_num: np.ndarray
    cand_n: np.ndarray
    sens: np.ndarray
    announced: np.ndarray
    pend_n: np.ndarray
    multi: np.ndarray
    cus: np.ndarray
    faults: np.ndarray
    glr_num: np.ndarray
    glr_age: np.ndarray
    glr_k: np.ndarray
    decl_kind: np.ndarray
    y_last: np.ndarray
    same_n: np.ndarray
    glr_bnum: np.ndarray
    new_seg: np.ndarray
    eps_new: np.ndarray
    cand_den: np.ndarray
    cand_post: np.ndarray
    ep_g: np.ndarray
    ep_age: np.ndarray
    ep_T: np.ndarray
    tr_S: np.ndarray
    tr_n: np.ndarray
    kal_k: np.ndarray
    glr_mean: np.ndarray
    sch_dc: np.ndarray
    sch_ll: np.ndarray
    sch_armed: np.ndarray
    sch_level: np.ndarray
    sch_sprt: np.ndarray
    sch_evS: np.ndarray
    sch_evn: np.ndarray
    sch_age: np.ndarray
    glr_bsum: np.ndarray
    # flat backing (float, int, bool buffers and the field offsets), None for separate arrays
    buffers: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = field(
        default=None, init=False, repr=False)

    @classmethod
    def allocate(cls, dims: StateDims, batch: int, initial: dict[str, object],
                 flat: bool = False, scratch: tuple[int, int, int] = (0, 0, 0)
                 ) -> CoreState:
        """A fresh state of ``batch`` rows: ``initial`` maps field names to their initial value
        (a scalar, or an array broadcasting to one row's shape); the others start at 0.

        ``flat=True`` backs the fields with three flat buffers, batch index fastest (module
        docstring); ``buffers`` is then ``(float_buf, int_buf, bool_buf, offsets)`` with
        ``offsets[i]`` the start of field i of ``FIELDS`` in its buffer, followed by the starts
        of ``scratch`` (float, int, bool) entries of work space after the fields.
        """
        B = int(batch)
        out: dict[str, np.ndarray] = {}
        buffers = None
        if not flat:
            for name, (dt, spec) in FIELDS.items():
                out[name] = np.zeros((B,) + _shape(dims, spec), dt)
        else:
            sizes = {dt: 0 for dt in _DTYPES}
            offsets = np.zeros(len(FIELDS), np.int64)
            for i, (dt, spec) in enumerate(FIELDS.values()):
                offsets[i] = sizes[dt]
                sizes[dt] += B * int(np.prod(_shape(dims, spec), dtype=np.int64))
            bases = [sizes[dt] for dt in _DTYPES]
            for dt, extra in zip(_DTYPES, scratch, strict=True):
                sizes[dt] += int(extra)
            bufs = {dt: np.zeros(sizes[dt], dt) for dt in _DTYPES}
            for i, (name, (dt, spec)) in enumerate(FIELDS.items()):
                shp = _shape(dims, spec)
                k = int(np.prod(shp, dtype=np.int64))
                block = bufs[dt][offsets[i]:offsets[i] + k * B].reshape(shp + (B,))
                out[name] = np.moveaxis(block, -1, 0)        # (B, ...) view, B fastest
            buffers = (bufs[np.float64], bufs[np.int64], bufs[np.bool_],
                       np.concatenate([offsets, np.asarray(bases, np.int64)]))
        for name, value in initial.items():
            out[name][...] = value
        state = cls(**out)
        state.buffers = buffers
        return state

    @property
    def batch(self) -> int:
        return self.xhat.shape[0]

    def load(self, other: CoreState, rows: np.ndarray | None = None) -> None:
        """Copy ``other``'s values into this state's arrays, in place (all rows, or the rows of
        a bool mask)."""
        for name in FIELDS:
            dst = getattr(self, name)
            src = getattr(other, name)
            if rows is None:
                dst[...] = src
            else:
                dst[rows] = src[rows]

    def copy(self) -> CoreState:
        """An independent copy with separate (not flat) arrays."""
        return CoreState(**{name: np.array(getattr(self, name)) for name in FIELDS})


class _StateField:
    """The field of the same name of ``obj.state`` (:class:`StateAttributes`), read and
    replaced as ``obj.<name>``."""
    __slots__ = ("name",)

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    @overload
    def __get__(self, obj: None, objtype: type | None = None) -> _StateField: ...
    @overload
    def __get__(self, obj: StateAttributes, objtype: type | None = None) -> np.ndarray: ...

    def __get__(self, obj: StateAttributes | None, objtype: Any = None) -> Any:
        if obj is None:
            return self
        return getattr(obj.state, self.name)

    def __set__(self, obj: StateAttributes, value: np.ndarray) -> None:
        setattr(obj.state, self.name, value)


class StateAttributes:
    """Every :class:`CoreState` field as a typed attribute of an object holding ``state``
    (``core.xhat`` is ``core.state.xhat``; assigning one replaces the state's array). The
    numpy reference of the step (``engine.Core``) reads and replaces its state this way.
    tests/test_kernel.py checks the names here are ``FIELDS``."""
    state: CoreState
    xhat = _StateField()
    r_prev = _StateField()
    wh_s = _StateField()
    wh_P = _StateField()
    sprt_state = _StateField()
    chi2_sum = _StateField()
    win_f = _StateField()
    win_u = _StateField()
    blk_f = _StateField()
    blk_u = _StateField()
    X = _StateField()
    mem = _StateField()
    blend = _StateField()
    u_prev = _StateField()
    u_flown = _StateField()
    ev_S = _StateField()
    ep_S = _StateField()
    pred_fa = _StateField()
    pred_ueff = _StateField()
    actuator = _StateField()
    iso = _StateField()
    kind = _StateField()
    clear_count = _StateField()
    win_count = _StateField()
    blk_n = _StateField()
    over_count = _StateField()
    active = _StateField()
    since_switch = _StateField()
    ev_n = _StateField()
    ep_n = _StateField()
    seeded = _StateField()
    bank_seeded = _StateField()
    fault = _StateField()
    unrecoverable = _StateField()
    channels = _StateField()
    bound = _StateField()
    phi = _StateField()
    wh1_s = _StateField()
    wh1_P = _StateField()
    bound1 = _StateField()
    phi1 = _StateField()
    noise_ll = _StateField()
    noise_sel = _StateField()
    trk_mode = _StateField()
    trk_ref = _StateField()
    trk_z = _StateField()
    wv_s = _StateField()
    eps_hist = _StateField()
    cand_num = _StateField()
    cand_n = _StateField()
    sens = _StateField()
    announced = _StateField()
    pend_n = _StateField()
    multi = _StateField()
    cus = _StateField()
    faults = _StateField()
    glr_num = _StateField()
    glr_age = _StateField()
    glr_k = _StateField()
    decl_kind = _StateField()
    y_last = _StateField()
    same_n = _StateField()
    glr_bnum = _StateField()
    new_seg = _StateField()
    eps_new = _StateField()
    cand_den = _StateField()
    cand_post = _StateField()
    ep_g = _StateField()
    ep_age = _StateField()
    ep_T = _StateField()
    tr_S = _StateField()
    tr_n = _StateField()
    kal_k = _StateField()
    glr_mean = _StateField()
    sch_dc = _StateField()
    sch_ll = _StateField()
    sch_armed = _StateField()
    sch_level = _StateField()
    sch_sprt = _StateField()
    sch_evS = _StateField()
    sch_evn = _StateField()
    sch_age = _StateField()
    glr_bsum = _StateField()
