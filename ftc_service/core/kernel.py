"""The compiled core step: the maths of :meth:`Core.step <ftc_service.core.engine.Core.step>`
for B rows in one numba call (``njit(cache=True)``), on the flat :class:`~.state.CoreState`.

The numpy implementation in ``engine`` is the reference; this module computes the same
quantities in the same order of operations per row (every stage of ``engine``: observer
residual, whitening, SPRT, declaration / isolation / classification / clearing, the sensor
faults' onset candidates and sensor/surface decision and the second-surface watch
(``isolation.sensors``, ``second_fault``), the MMST bank with its Kalman filters, pair and sensor
models and switching, the authority check, the predictions), so both agree to rounding
(``tests/test_kernel.py`` holds them to 1e-12 on every fault kind, sensor fault, pair and
rate). Why: a tick of the reference is ~70 numpy calls on (1, 5)-sized arrays, i.e. interpreter
overhead; here it is one call.

Layout. Parameters are packed once per :class:`Core` into a float and an int vector
(:func:`pack`; a field is addressed by its slot constant ``F_*`` / ``I_*``), the state lives in
three flat buffers with the batch index fastest (``CoreState.allocate(..., flat=True)``): every
loop over rows runs on contiguous memory, and a (B, k) field is a (k, B) block here. The
products with the stacked bank matrices (block diagonal, mostly zero) loop over their non-zero
entries only (coordinate lists built by :func:`pack`).

Importing this module imports numba; ``engine`` imports it only when the compiled kernel is
wanted and falls back to the numpy reference when the import or the compilation fails.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from numba import types
from numba.core import cgutils
from numba.core.imputils import impl_ret_borrowed
from numba.extending import intrinsic, overload
from numba.np.arrayobj import make_array, populate_array

from .state import FIELDS, StateDims

__all__ = ["pack", "step", "fly", "fly_signature", "chunk_buffers", "work_sizes", "F_SLOTS",
           "I_SLOTS", "N_OUT_F", "N_OUT_I", "N_OUT_B"]

# error_model="numpy": a division by zero gives inf / nan as in the numpy reference (numba's
# default, "python", raises ZeroDivisionError and checks every divisor, which keeps loops with
# a division from being vectorised)
_jit = numba.njit(cache=True, nogil=True, error_model="numpy")

# ---------------------------------------------------------------------------------- slots
# float parameter vectors
F_SLOTS = ("C", "W", "C_pinv", "A_d", "B_d", "L", "wz", "wq", "wrm", "wg", "wp_start",
           "shift", "iso_Z", "iso_SiG", "iso_var", "iso_Si", "logdet", "ss_gain", "limit",
           "scal", "bC_v", "bLinv_v", "bM_v", "bG_v", "bA_v", "bBu_v", "bseed_v", "iso_G",
           "iso_Sigma", "iso_lag", "applied_res", "wp_restart", "rb_a0", "rb_c0", "rb_a1",
           "rb_c1", "wq1", "wp_start1", "wp_restart1", "trk_dK", "trk_F", "trk_kz",
           "glr_psi", "glr_den", "sen_phi", "sen_den", "iso_wK", "sec_a", "sec_l", "off_Q",
           "pair_est", "pair_var", "sen_w", "sen_wd", "glr_h", "rb_F", "rb_out", "start_L",
           "start_W", "glr_hp", "sch_L", "sch_W", "sch_Wr", "sch_ld", "sch_phi", "sch_mrg",
           "sch_G", "sch_Sig", "sch_lag", "glr_gb")
(F_C, F_W, F_CPINV, F_AD, F_BD, F_L, F_WZ, F_WQ, F_WRM, F_WG, F_WPSTART, F_SHIFT, F_ISOZ,
 F_ISOSIG, F_ISOVAR, F_ISOSI, F_LOGDET, F_SSGAIN, F_LIMIT, F_SCAL, F_BC, F_BLINV, F_BM, F_BG,
 F_BA, F_BBU, F_BSEED, F_ISOG, F_ISOSIGMA, F_ISOLAG, F_APPRES, F_WPRESTART, F_RBA0, F_RBC0,
 F_RBA1, F_RBC1, F_WQ1, F_WPSTART1, F_WPRESTART1, F_TRKDK, F_TRKF, F_TRKKZ, F_GLRPSI,
 F_GLRDEN, F_SENPHI, F_SENDEN, F_ISOWK, F_SECA, F_SECL, F_OFFQ, F_PAIREST,
 F_PAIRVAR, F_SENW, F_SENWD, F_GLRH, F_RBF, F_RBO, F_STARTL, F_STARTW, F_GLRHP, F_SCHL,
 F_SCHW, F_SCHWR, F_SCHLD, F_SCHPHI, F_SCHMRG, F_SCHG, F_SCHSIG, F_SCHLAG, F_GLRGB
 ) = range(len(F_SLOTS))
# float scalars (slot F_SCAL)
(S_LO, S_HI, S_AMB, S_TWIN, S_MA, S_MB, S_DECAY, S_HYST, S_BLEND, S_HORIZON, S_RB0, S_RB1,
 S_NDECAY, S_NSWITCH, S_NCLIP, S_TRKLIM, S_TS, S_TRKBAND, S_SENSGAP, S_SENSMARGIN,
 S_SECH, S_OFFGAP, S_SURFGAP, S_GLRB, S_SECSETTLE, S_SCHDECAY, S_SCHBIAS, S_SCHENTER,
 S_SCHLEAVE, S_SCHCAP, S_SCHBANK, S_GLRBN) = range(32)
# int parameter vectors
I_SLOTS = ("dims", "act", "amodel", "fidx", "is_stuck", "is_drift", "add_models", "add_act",
           "latched", "gave_up", "nparam", "contains",
           "bC_r", "bC_c", "bLinv_r", "bLinv_c", "bM_r", "bM_c", "bG_r", "bG_c", "bA_r", "bA_c",
           "bBu_r", "bBu_c", "bseed_r", "bseed_c", "state", "bC_f", "bLinv_f", "bG_f", "bA_f",
           "bC_e", "bLinv_e", "bG_e", "bA_e", "trk_state", "offs", "sens_model", "is_pair",
           "pair_fidx", "glr_kind")
(I_DIMS, I_ACT, I_AMODEL, I_FIDX, I_ISSTUCK, I_ISDRIFT, I_ADD, I_ADDACT, I_LATCHED, I_GAVEUP,
 I_NPARAM, I_CONTAINS, I_BC_R, I_BC_C, I_BLINV_R, I_BLINV_C, I_BM_R, I_BM_C, I_BG_R, I_BG_C,
 I_BA_R, I_BA_C, I_BBU_R, I_BBU_C, I_BSEED_R, I_BSEED_C, I_STATE, I_BC_F, I_BLINV_F, I_BG_F,
 I_BA_F, I_BC_E, I_BLINV_E, I_BG_E, I_BA_E, I_TRKSTATE, I_OFFS, I_SENSMODEL, I_ISPAIR,
 I_PAIRFIDX, I_GLRKIND) = range(len(I_SLOTS))
# int scalars (slot I_DIMS)
(D_N, D_M, D_P, D_S, D_W, D_NB, D_NM, D_BLOCK, D_CLEAR, D_MINS, D_DWELL, D_PERSIST, D_RECONF,
 D_UNKNOWN, D_NE, D_BOUND, D_ALT, D_ADAPT, D_CLEARNOM, D_GLRN, D_GLRSTRIDE,
 D_GLRG, D_EXT, D_SENS, D_SECOND, D_WAIT, D_NPHI, D_R, D_H, D_SECLEN, D_PAIR,
 D_KOFF, D_GLRJ, D_STUCK, D_STUCKOK, D_KB, D_NBF, D_KALN, D_SCH, D_SCHK, D_SCHHOLD
 ) = range(41)
NF, NI = len(F_SLOTS), len(I_SLOTS)

# state fields: index in state.FIELDS (the order there); slot I_STATE holds their offsets in
# the flat buffers, then the float, int and bool scratch bases (``work_sizes``)
_IDX = {name: i for i, name in enumerate(FIELDS)}
NFIELDS = len(FIELDS)
X_XHAT, X_RPREV, X_WHS, X_WHP, X_SPRT, X_CHI2 = (
    _IDX[k] for k in ("xhat", "r_prev", "wh_s", "wh_P", "sprt_state", "chi2_sum"))
X_WINF, X_WINU, X_BLKF, X_BLKU, X_X, X_MEM, X_BLEND, X_UPREV = (
    _IDX[k] for k in ("win_f", "win_u", "blk_f", "blk_u", "X", "mem", "blend", "u_prev"))
X_UFLOWN, X_EVS, X_PREDFA, X_PREDUEFF, X_EVN, X_EPS, X_EPN = (
    _IDX[k] for k in ("u_flown", "ev_S", "pred_fa", "pred_ueff", "ev_n", "ep_S", "ep_n"))
X_ACT, X_ISO, X_KIND, X_CLEAR, X_WINC, X_BLKN, X_OVER, X_ACTIVE, X_SINCE = (
    _IDX[k] for k in ("actuator", "iso", "kind", "clear_count", "win_count", "blk_n",
                      "over_count", "active", "since_switch"))
X_SEEDED, X_BSEEDED, X_FAULT, X_UNREC, X_CHAN = (
    _IDX[k] for k in ("seeded", "bank_seeded", "fault", "unrecoverable", "channels"))
X_BOUND, X_PHI, X_WH1S, X_WH1P, X_BOUND1, X_PHI1, X_NLL, X_NSEL = (
    _IDX[k] for k in ("bound", "phi", "wh1_s", "wh1_P", "bound1", "phi1", "noise_ll",
                      "noise_sel"))
X_TRKMODE, X_TRKREF, X_TRKZ = (_IDX[k] for k in ("trk_mode", "trk_ref", "trk_z"))
X_GLRNUM, X_GLRAGE, X_GLRK, X_DECLKIND = (
    _IDX[k] for k in ("glr_num", "glr_age", "glr_k", "decl_kind"))
X_WVS, X_EPSH, X_CNUM, X_CN, X_SENS, X_ANN, X_PEND, X_MULTI, X_CUS, X_FAULTS = (
    _IDX[k] for k in ("wv_s", "eps_hist", "cand_num", "cand_n", "sens", "announced", "pend_n",
                      "multi", "cus", "faults"))
X_YLAST, X_SAMEN, X_GLRBNUM = (_IDX[k] for k in ("y_last", "same_n", "glr_bnum"))
X_NEWSEG, X_EPSNEW, X_CDEN, X_CPOST, X_EPG, X_EPAGE, X_EPT = (
    _IDX[k] for k in ("new_seg", "eps_new", "cand_den", "cand_post", "ep_g", "ep_age", "ep_T"))
X_TRS, X_TRN = (_IDX[k] for k in ("tr_S", "tr_n"))
X_KALK = _IDX["kal_k"]
X_GLRMEAN = _IDX["glr_mean"]
X_SCHDC, X_SCHLL, X_SCHARM, X_SCHLEV, X_SCHSPRT, X_SCHEVS, X_SCHEVN, X_SCHAGE = (
    _IDX[k] for k in ("sch_dc", "sch_ll", "sch_armed", "sch_level", "sch_sprt", "sch_evS",
                      "sch_evn", "sch_age"))
X_GLRBSUM = _IDX["glr_bsum"]

# outputs, one row per batch row: floats u (2) | residual (p) | innovation (p) | sprt (p) |
# fault_estimate (2) | bound (p) | tracking_error; ints actuator | kind | controller |
# switched_from | events | sensor; bools fault | channels (p) | tested | isolated | faults (H)
N_OUT_I = 6


def N_OUT_F(p: int) -> int:
    return 5 + 4 * p


def N_OUT_B(p: int, H: int) -> int:
    return 3 + p + H


# ---------------------------------------------------------------------------------- packing
def _coo(M: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r, c = np.nonzero(M)
    return r.astype(np.int64), c.astype(np.int64), np.ascontiguousarray(M[r, c], float)


def pack(core, state_offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(float params, int params) of a :class:`Core` (its design and stacked bank matrices)
    with its flat state's offsets (``CoreState.buffers[3]``).

    Each vector starts with nothing but data; the int vector carries a header of offsets:
    ``pi[0:NF+1]`` the float slots' bounds in ``pf``, ``pi[NF+1:NF+NI+2]`` the int slots'
    bounds in ``pi`` itself.
    """
    from .engine import _GAVE_UP, _LATCHED
    from .isolation import _CONTAINS, _NPARAM, KINDS, UNKNOWN
    d = core.design
    obs, wp, sp, ip, mp = d.obs, d.whitening, d.sprt, d.isolation, d.mmst
    scal = np.zeros(32)
    scal[S_TRKLIM], scal[S_TS], scal[S_TRKBAND] = core._trk_limit, d.T_s, core._trk_band
    scal[S_LO], scal[S_HI] = sp.lower, sp.upper
    scal[S_AMB] = ip.ambiguity_nats
    scal[S_GLRBN] = d.glr_bias_nats
    scal[S_TWIN] = d.T_s * d.window_block
    scal[S_MA], scal[S_MB], scal[S_DECAY] = mp.a, mp.b, mp.decay
    scal[S_HYST], scal[S_BLEND] = mp.hysteresis, mp.blend_decay
    scal[S_HORIZON] = d.authority_horizon_s
    # robustness (core.robust): model 1 = the whitening with the unmodelled process noise
    alt = d.whitening_alt
    b0 = d.bound
    b1 = d.bound_alt if d.bound_alt is not None else d.bound
    if alt is not None:       # the two noise models differ in q and the start variances only
        for k in ("z", "rm", "g"):
            if not np.array_equal(getattr(alt, k), getattr(wp, k)):
                raise ValueError(f"kernel: the noise models differ in whitening {k}")
    scal[S_RB0], scal[S_RB1] = b0.scale, b1.scale
    if d.noise is not None:
        scal[S_NDECAY], scal[S_NSWITCH] = d.noise.decay, d.noise.switch_nats
        scal[S_NCLIP] = d.noise.clip
    mats = {"bC": core._C, "bLinv": core._Linv, "bM": core._M, "bG": core._G, "bA": core._A,
            "bBu": core._Bu, "bseed": core._seed}
    bank = {name: _coo(np.asarray(M, float)) for name, M in mats.items()}
    # the seed map stores every entry of the models' plant parts, zeros included: the bank
    # seeding sets exactly those rows (the fault states keep their values, as in ``engine``)
    pr = np.repeat(core._plant_rows, d.model.m).astype(np.int64)
    pc = np.tile(np.arange(d.model.m), core._plant_rows.size).astype(np.int64)
    bank["bseed"] = (pr, pc, np.ascontiguousarray(core._seed[pr, pc], float))
    shift = np.broadcast_to(sp.shift, (d.p, sp.n_shifts))
    kb = b0.F is not None          # the predictor form (robust eq. 4, the Kalman residual)
    if d.bound.active and d.obs_A_d.shape[0] != d.model.n and not kb:
        raise ValueError("kernel: the model-error bound needs the observer on the plant's state")
    rb_c0 = b0.c
    if kb:     # x from C_o^+ y over the observer's n_o states: zero coefficients on the others
        n_o, nx = d.obs_A_d.shape[0], d.model.n
        rb_c0 = np.zeros(b0.c.shape[:2] + (n_o + 2,))
        rb_c0[..., :nx], rb_c0[..., n_o:] = b0.c[..., :nx], b0.c[..., nx:]
        scal[S_GLRB] = b0.glr_ratio
    # the FDI observer's model (the plant's, or augmented with turbulence states: n = its size)
    fl = {"C": d.obs_C, "W": obs.W, "C_pinv": d.obs_C_pinv, "A_d": d.obs_A_d, "B_d": d.obs_B_d,
          "L": obs.L, "wz": wp.z, "wq": wp.q, "wrm": wp.rm, "wg": wp.g, "wp_start": wp.p_start,
          "shift": shift, "iso_Z": ip.Z, "iso_SiG": ip.SiG, "iso_var": ip.var,
          "iso_Si": ip.Sigma_inv, "logdet": core._logdet, "ss_gain": core._ss_gain,
          "limit": d.model.limit_rad, "scal": scal, "iso_G": ip.G, "iso_Sigma": ip.Sigma,
          "iso_lag": ip.lag, "applied_res": core.applied_resolution, "wp_restart": wp.p_restart,
          "rb_a0": b0.a, "rb_c0": rb_c0, "rb_a1": b1.a, "rb_c1": b1.c if not kb else rb_c0,
          "rb_F": b0.F if kb else np.zeros(0), "rb_out": b0.out if kb else np.zeros(0),
          "wq1": (alt if alt is not None else wp).q,
          "wp_start1": (alt if alt is not None else wp).p_start,
          "wp_restart1": (alt if alt is not None else wp).p_restart,
          "trk_dK": core._trk_dK, "trk_F": core._trk_F, "trk_kz": core._trk_kz,
          "glr_psi": d.glr_psi if d.glr_psi is not None else np.zeros(0),
          "glr_den": d.glr_den if d.glr_den is not None else np.zeros(0),
          "glr_h": d.glr_nats if d.glr_nats is not None else np.zeros(0),
          "glr_hp": d.glr_hp if d.glr_hp is not None else np.zeros(0),
          "glr_gb": d.glr_bias if d.glr_bias is not None else np.zeros(0),
          "sen_phi": np.zeros(0), "sen_den": np.zeros(0), "iso_wK": np.zeros(0),
          "sec_a": np.zeros(0), "sec_l": np.zeros(0), "off_Q": np.zeros(0),
          "pair_est": np.zeros(0), "pair_var": np.zeros(0), "sen_w": np.zeros(0),
          "sen_wd": np.zeros(0),
          "start_L": d.start_L if d.start_L is not None else np.zeros(0),
          "start_W": d.start_W if d.start_W is not None else np.zeros(0)}
    # sensor faults and a second surface fault (engine ``_declared``, ``_sensor_stage``,
    # ``_second_stage``): the onset candidates' matched-filter tables, the second-surface
    # directions
    dims = np.zeros(41, np.int64)
    dims[D_KALN] = 0 if d.start_L is None else d.start_L.shape[0]
    dims[D_EXT] = int(core._ext)
    dims[D_R], dims[D_H] = core._dims.R, core._dims.H
    if core._sensors:
        # the steps' signatures from the onset and after a seed (engine: (2, n, p, H)) and
        # each sample's energy (2, n, H)
        fl["sen_phi"], fl["sen_den"], fl["iso_wK"] = core._phi, core._dinc, ip.wK
        dims[D_SENS], dims[D_WAIT], dims[D_NPHI] = 1, core._wait, core._phi.shape[1]
        scal[S_SENSGAP], scal[S_SENSMARGIN] = core._sens_gap, core._sens_margin
        fl["off_Q"], dims[D_KOFF], scal[S_OFFGAP] = core._off_Q, core._off_Q.shape[1], \
            core._off_gap
        fl["sen_w"], fl["sen_wd"] = core._shapes
        scal[S_SURFGAP] = core._surf_gap
        # stuck readings (engine ``_repeats``): the repeats that make one, the outputs whose
        # design noise is white (bit i: output i)
        dims[D_STUCK] = core._stuck_n
        dims[D_STUCKOK] = sum(1 << i for i, ok in enumerate(core._stuck_ok) if ok)
    if core._second:
        fl["sec_a"], fl["sec_l"] = core._sec_a, core._sec_l
        fl["pair_est"], fl["pair_var"] = core._pair_est, core._pair_var
        dims[D_SECOND], dims[D_SECLEN] = 1, core._sec_len
        scal[S_SECH], scal[S_SECSETTLE] = core._sec_h, core._sec_settle
    dims[D_PAIR] = int(core._pair_fidx is not None)
    sc = d.schedule               # the turbulence schedule (core.schedule): its tables by age
    for k in ("sch_L", "sch_W", "sch_Wr", "sch_ld", "sch_phi", "sch_mrg", "sch_G", "sch_Sig",
              "sch_lag"):
        fl[k] = np.zeros(0)
    if sc is not None:
        fl["sch_L"], fl["sch_W"], fl["sch_Wr"], fl["sch_ld"] = sc.L, sc.W, sc.W_rough, sc.logdet
        fl["sch_phi"], fl["sch_mrg"] = sc.phi_row, sc.margin
        fl["sch_G"], fl["sch_Sig"], fl["sch_lag"] = sc.iso.G, sc.iso.Sigma, sc.iso.lag
        if sc.sprt is not sp:
            raise ValueError("kernel: the calm test runs the rough SPRT's parameters")
        dims[D_SCH], dims[D_SCHK], dims[D_SCHHOLD] = 1, sc.settle, sc.level_hold
        scal[S_SCHDECAY], scal[S_SCHBIAS] = sc.decay, sc.bias
        scal[S_SCHENTER], scal[S_SCHLEAVE], scal[S_SCHCAP] = sc.enter, sc.leave, sc.cap
        scal[S_SCHBANK] = sc.level_bank
    for name, (_r, _c, v) in bank.items():
        fl[name + "_v"] = v
    dims[D_CLEARNOM] = int(d.clear_on_nominal)
    if d.glr_psi is not None:        # the step GLR of the Kalman residual (engine._glr)
        dims[D_GLRN], dims[D_GLRSTRIDE] = d.glr_psi.shape[0], d.glr_stride
        dims[D_GLRG], dims[D_GLRJ] = core._dims.G, d.glr_psi.shape[1]
    dims[D_NE] = b0.c.shape[1]
    dims[D_KB], dims[D_NBF] = int(kb and b0.active), b0.c.shape[0]
    dims[D_BOUND], dims[D_ALT] = int(b0.active), int(alt is not None)
    dims[D_ADAPT] = int(d.noise is not None)
    dims[D_N], dims[D_M], dims[D_P], dims[D_S] = d.obs_A_d.shape[0], d.model.m, d.p, sp.n_shifts
    dims[D_W], dims[D_NB], dims[D_NM] = d.window, int(core._offs[-1]), core._nm
    dims[D_BLOCK], dims[D_CLEAR], dims[D_MINS] = d.window_block, d.clear_samples, ip.min_samples
    dims[D_DWELL], dims[D_PERSIST] = mp.dwell_samples, d.authority_persist
    dims[D_RECONF], dims[D_UNKNOWN] = int(core.reconfigure), UNKNOWN
    kinds = [b.kind for b in d.bank]
    it = {"dims": dims, "act": core._act, "amodel": core._authority_model, "fidx": core._fidx,
          "is_stuck": core._is_stuck, "is_drift": np.array([k == "drift" for k in kinds]),
          "add_models": core._add_models, "add_act": core._add_act,
          "latched": _LATCHED, "gave_up": _GAVE_UP, "nparam": _NPARAM, "contains": _CONTAINS,
          "trk_state": core._trk_state, "offs": core._offs, "sens_model": core._sens,
          "is_pair": core._pair,
          "pair_fidx": core._pair_fidx if core._pair_fidx is not None else np.zeros(0, int),
          "glr_kind": d.glr_kind if d.glr_kind is not None else np.zeros(0, int)}
    assert len(_NPARAM) == len(KINDS) - 1
    for name, (r, c, _v) in bank.items():
        it[name + "_r"], it[name + "_c"] = r, c
        # the first stored entry of each row assigns, the others add; rows without any are
        # set to 0 (``_spmv_set``: no separate zeroing pass)
        first = np.ones(r.size, bool)
        first[1:] = r[1:] != r[:-1]
        it[name + "_f"] = first
        it[name + "_e"] = np.setdiff1d(np.arange(mats[name].shape[0]), r)
    it["state"] = np.asarray(state_offsets, np.int64)
    if it["state"].size != NFIELDS + 3:
        raise ValueError("state offsets: need the fields' and the three scratch bases")
    fparts = [np.ascontiguousarray(fl[s], float).ravel() for s in F_SLOTS]
    iparts = [np.ascontiguousarray(it[s]).astype(np.int64).ravel() for s in I_SLOTS]
    fb = np.concatenate([[0], np.cumsum([a.size for a in fparts])])
    head = NF + 1 + NI + 1
    ib = head + np.concatenate([[0], np.cumsum([a.size for a in iparts])])
    pf = np.concatenate(fparts) if fparts else np.zeros(0)
    pi = np.concatenate([fb, ib] + iparts).astype(np.int64)
    return np.ascontiguousarray(pf), np.ascontiguousarray(pi)


# ---------------------------------------------------------------------------------- helpers
@intrinsic
def _as_view(typingctx, arr, shape):
    """The first prod(shape) entries of a 1-D C-contiguous ``arr`` as a C-contiguous array of
    ``shape`` (a tuple of ints), sharing its memory; no checks (:func:`_shaped` checks)."""
    if not (isinstance(arr, types.Array) and arr.ndim == 1 and arr.layout == "C"
            and isinstance(shape, types.UniTuple) and isinstance(shape.dtype, types.Integer)):
        return None
    nd = shape.count
    retty = types.Array(arr.dtype, nd, "C")

    def codegen(context, builder, sig, args):
        src = make_array(sig.args[0])(context, builder, value=args[0])
        dims = [context.cast(builder, v, shape.dtype, types.intp)
                for v in cgutils.unpack_tuple(builder, args[1], nd)]
        strides = [src.itemsize]
        for d in reversed(dims[1:]):
            strides.insert(0, builder.mul(strides[0], d))
        dst = make_array(retty)(context, builder)
        populate_array(dst, data=src.data, shape=cgutils.pack_array(builder, dims),
                       strides=cgutils.pack_array(builder, strides), itemsize=src.itemsize,
                       meminfo=src.meminfo, parent=src.parent)
        return impl_ret_borrowed(context, builder, retty, dst._getvalue())
    return retty(arr, shape), codegen


@_jit
def _shaped(a, shape):
    """``a.reshape(shape)`` of a 1-D C-contiguous ``a`` (same check, same view) without numba's
    general reshape, which costs ~70 ns a call: with ~100 state, scratch and parameter views a
    step, that was a third of a batch-1 step (``benchmarks.bench_tick``)."""
    size = 1
    for d in shape:
        size *= d
    if size != a.size:
        raise ValueError("total size of new array must be unchanged")
    return _as_view(a, shape)  # type: ignore[call-arg]  # numba supplies typingctx


def _batch(y):
    """The rows of the step's measurement array: 1 for a 1-D ``y`` (batch 1), else its first
    dimension (numba only: :func:`step`)."""
    raise NotImplementedError


def _rows(y):
    """``y`` as (B, m) rows: a 1-D ``y`` (batch 1) as one row (numba only: :func:`step`)."""
    raise NotImplementedError


@overload(_batch, inline="always")
def _batch_nb(y):
    if y.ndim == 1:                     # a constant: the batch-1 copy of the step knows B = 1
        return lambda y: 1
    return lambda y: y.shape[0]


@overload(_rows, inline="always")
def _rows_nb(y):
    if y.ndim == 1:
        return lambda y: _shaped(y, (1, y.shape[0]))
    return lambda y: y


@_jit
def _fv(pf, pi, k):
    return pf[pi[k]:pi[k + 1]]


@_jit
def _fm(pf, pi, k, shape):
    """Float parameter slot k as an array of ``shape``."""
    return _shaped(pf[pi[k]:pi[k + 1]], shape)


@_jit
def _iv(pi, k):
    o = NF + 1 + k
    return pi[pi[o]:pi[o + 1]]


@_jit
def _sv(buf, so, k, size, B):
    """State field k of ``size`` entries per row: a (size, B) view."""
    o = so[k]
    return _shaped(buf[o:o + size * B], (size, B))


@_jit
def _take(buf, o, k, B):
    """The next (k, B) block of scratch at offset ``o``, and the offset after it."""
    return _shaped(buf[o:o + k * B], (k, B)), o + k * B


@_jit
def _take1(buf, o, size):
    """The next ``size`` entries of scratch at offset ``o``, and the offset after it."""
    return buf[o:o + size], o + size


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _sparse_row(dst, row, nt, src, stride, off, fresh, B):
    """dst[b] (+)= sum_t row[t] src[t stride + off, b] over the t < ``nt`` with row[t] != 0,
    for b < B, the terms added in t order (``fresh``: dst set to 0 first): the skip-zero
    product of a matrix row with the (k, B) rows of an operand (a zero coefficient's term
    would add an exact zero), rows innermost (contiguous, vectorised)."""
    if fresh:
        for b in range(B):
            dst[b] = 0.0
    for t in range(nt):
        c = row[t]
        if c != 0.0:
            ix = t * stride + off
            for b in range(B):
                dst[b] += c * src[ix, b]


@_jit
def _spmv(rr, cc, vv, src, dst):
    """dst[rr[k], b] += vv[k] * src[cc[k], b] for every stored entry k and row b."""
    B = src.shape[1]
    for k in range(rr.size):
        r = rr[k]
        c = cc[k]
        v = vv[k]
        for b in range(B):
            dst[r, b] += v * src[c, b]


@_jit
def _spmv_set(rr, cc, vv, ff, empty, src, dst):
    """dst = M src for the stored entries of M (row-sorted; ``ff`` marks each row's first)."""
    B = src.shape[1]
    for k in range(rr.size):
        r = rr[k]
        c = cc[k]
        v = vv[k]
        if ff[k]:
            for b in range(B):
                dst[r, b] = v * src[c, b]
        else:
            for b in range(B):
                dst[r, b] += v * src[c, b]
    for q in range(empty.size):
        r = empty[q]
        for b in range(B):
            dst[r, b] = 0.0


@_jit
def _clip(x, lo, hi):
    """numpy.clip of one value (NaN passes through as numpy's does)."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@_jit
def _classify(f, u, count, T_s, var, min_samples, amb, nparam, contains, unknown):
    """``isolation.classify`` of one row: kind index from windows f, u (N,)."""
    N = f.shape[0]
    cnt = float(max(count, 1))
    nk = nparam.shape[0]
    rss = np.empty(nk)
    # masked sums (entries past count are 0 in every masked array of the reference)
    sf = 0.0
    st = 0.0
    su_ = 0.0
    for i in range(min(count, N)):
        sf += f[i]
        st += i * T_s
        su_ += f[i] + u[i]
    mean_f = sf / cnt
    xm = st / cnt
    mean_su = su_ / cnt
    r0 = 0.0
    sxx = 0.0
    sxy = 0.0
    syy = 0.0
    r3 = 0.0
    r4 = 0.0
    pxx = 0.0
    pxy = 0.0
    pyy = 0.0
    for i in range(N):
        if i < count:
            fm = f[i]
            um = u[i]
            t = i * T_s
            dv = fm - mean_f
            r0 += dv * dv
            dx = t - xm
            sxx += dx * dx
            sxy += dx * dv
            syy += dv * dv
            s = fm + um
            ds = s - mean_su
            r3 += ds * ds
            r4 += s * s
            pxx += um * um
            pxy += um * fm
            pyy += fm * fm
    rss[0] = r0
    rss[1] = syy - (sxy * sxy / sxx if sxx > 0 else 0.0)
    # intermittent: best pulse length tau in 1..count-1
    total2 = 0.0
    last = max(count - 1, 0)
    for i in range(min(last + 1, N)):
        total2 += f[i] * f[i] if i < count else 0.0
    best_tau = np.inf
    cs = 0.0
    for i in range(N):
        cs += f[i] if i < count else 0.0
        if i < count - 1:
            v = total2 - cs * cs / (i + 1.0)
            if v < best_tau or (v != v and best_tau == best_tau):
                best_tau = v
    rss[2] = best_tau
    rss[3] = r3
    rss[4] = r4
    rss[5] = pyy - (pxy * pxy / pxx if pxx > 0 else 0.0)
    floor = cnt * var
    bic = np.empty(nk)
    lc = np.log(cnt)
    for k in range(nk):
        v = rss[k]
        if v != v:
            bk = np.nan
        else:
            bk = cnt * np.log((v if v > floor else floor) / cnt) + nparam[k] * lc
        bic[k] = bk if np.isfinite(bk) else np.inf
    best = 0
    for k in range(1, nk):
        if bic[k] < bic[best]:
            best = k
    rival = np.inf
    for k in range(nk):
        if k != best and not contains[k * nk + best]:
            if bic[k] < rival:
                rival = bic[k]
    gap = 0.5 * (rival - bic[best])
    if count >= min_samples and gap >= amb:
        return best
    return unknown


@_jit
def _chol(Om, dg, p):
    """The Cholesky factor of a symmetric positive definite Omega (p, p) in place: to the strict
    lower triangle of ``Om`` (its upper triangle and diagonal kept) and ``dg`` (the factor's
    diagonal). False, the lower triangle partly overwritten, where a pivot is not positive."""
    for j in range(p):
        d = Om[j, j]
        for q in range(j):
            d -= Om[j, q] * Om[j, q]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        dg[j] = d
        for i in range(j + 1, p):
            v = Om[j, i]                      # = Omega[i, j], the upper triangle is intact
            for q in range(j):
                v -= Om[i, q] * Om[j, q]
            Om[i, j] = v / d
    return True


@_jit
def _chol_solve(L, dg, rhs, c, p):
    """Column c of ``rhs`` (p, k) becomes Omega^-1 of it, in place, with the factor of
    :func:`_chol` (``L[i, q]``, q < i, and ``dg``): forward then back substitution."""
    for i in range(p):
        v = rhs[i, c]
        for q in range(i):
            v -= L[i, q] * rhs[q, c]
        rhs[i, c] = v / dg[i]
    for i in range(p - 1, -1, -1):
        v = rhs[i, c]
        for q in range(i + 1, p):
            v -= L[q, i] * rhs[q, c]
        rhs[i, c] = v / dg[i]


@_jit
def _solve_spd(Om, rhs, dg, p):
    """Omega^-1 rhs for a symmetric positive definite Omega (p, p), by Cholesky, in place: the
    factor goes to the strict lower triangle of ``Om`` (its diagonal apart), ``rhs`` becomes
    the solution (no LAPACK call: this runs every sample of every declared fault). A factor
    that is not positive falls back to ``np.linalg.solve`` on Omega (rebuilt from its upper
    triangle)."""
    if not _chol(Om, dg, p):
        for i in range(p):
            for q in range(i):
                Om[i, q] = Om[q, i]
        return np.linalg.solve(Om, rhs)
    for c in range(rhs.shape[1]):
        _chol_solve(Om, dg, rhs, c, p)
    return rhs


# The window GLR's Omega(n) = n Sigma + (n - 1) lag (``isolation.window_cov``, no breaks) depends
# on the count n alone, and so do h_j = Omega^-1 G_j and the surfaces' denominators
# den_j = G_j' Omega^-1 G_j: they are kept per count (n <= GLR_TAB_N) in a table at the end of
# the float scratch that every row shares (``glr_tab_size`` entries, :func:`work_sizes`), each
# filled (Cholesky factor, two solves) the first time its count is met. A window's GLR is then
# lambda_j = (h_j' S)^2 / den_j (``isolation.declare``: G_j' Omega^-1 S = h_j' S, Omega
# symmetric): 2 p products, no solve -- the same values as solving for S, to rounding (~1e-16
# relative). Entry of count n at (n - 1) E, E = 2 p + 3: den_0, den_1, h_0 (p), h_1 (p), a status
# (0 empty, 1 kept, 2 not positive definite: solved directly).
GLR_TAB_N = 1024


def glr_tab_size(p: int) -> int:
    """Float entries of the window GLR's table (:data:`GLR_TAB_N` counts) for p channels (the
    last ones of the float scratch: ``step`` finds it there, at any chunk's row count)."""
    return GLR_TAB_N * (2 * p + 3)


@_jit
def _glr_window(G, Sigma, lag, Om, rhs, dg, src, off, b, cnt, p, brk=0):
    """(lambda_0, lambda_1) of ``isolation.declare`` for one window: increment sum
    ``src[off:off + p, b]`` over ``cnt`` > 0 increments with ``brk`` breaks (gaps) among them
    (``isolation.window_cov``)."""
    nn = float(max(cnt, 1))
    k = nn - 1.0 - brk
    for q in range(p):
        for c in range(p):
            Om[q, c] = nn * Sigma[q, c] + k * lag[q, c]
        rhs[q, 0] = src[off + q, b]
        rhs[q, 1] = G[q, 0]
        rhs[q, 2] = G[q, 1]
    sol = _solve_spd(Om, rhs, dg, p)
    lam0 = 0.0
    lam1 = 0.0
    for j in range(2):
        num = 0.0
        den = 0.0
        for q in range(p):
            num += G[q, j] * sol[q, 0]
            den += G[q, j] * sol[q, 1 + j]
        if j == 0:
            lam0 = num * num / den
        else:
            lam1 = num * num / den
    return lam0, lam1


@_jit
def _glr_tab_lam(tab, e0, p, src, off, b):
    """(lambda_0, lambda_1) of the window sum ``src[off:off + p, b]`` from the kept entry at
    ``e0`` of the table above: (h_j' S)^2 / den_j."""
    num0 = 0.0
    num1 = 0.0
    for q in range(p):
        v = src[off + q, b]
        num0 += tab[e0 + 2 + q] * v
        num1 += tab[e0 + 2 + p + q] * v
    return num0 * num0 / tab[e0], num1 * num1 / tab[e0 + 1]


@_jit
def _glr_window_tab(G, Sigma, lag, Om, rhs, dg, src, off, b, cnt, p, brk, tab):
    """:func:`_glr_window` from the table ``tab`` (above) where the window has no breaks and a
    count up to ``GLR_TAB_N`` (the entry filled on first use)."""
    if brk != 0 or cnt < 1 or cnt > GLR_TAB_N:
        return _glr_window(G, Sigma, lag, Om, rhs, dg, src, off, b, cnt, p, brk)
    E = 2 * p + 3
    e0 = (cnt - 1) * E
    if tab[e0 + E - 1] == 0.0:
        nn = float(max(cnt, 1))
        k = nn - 1.0 - brk
        for q in range(p):
            for c in range(p):
                Om[q, c] = nn * Sigma[q, c] + k * lag[q, c]
            rhs[q, 1] = G[q, 0]
            rhs[q, 2] = G[q, 1]
        if _chol(Om, dg, p):
            for j in range(2):
                _chol_solve(Om, dg, rhs, 1 + j, p)
                den = 0.0
                for q in range(p):
                    den += G[q, j] * rhs[q, 1 + j]
                    tab[e0 + 2 + j * p + q] = rhs[q, 1 + j]
                tab[e0 + j] = den
            tab[e0 + E - 1] = 1.0
        else:
            tab[e0 + E - 1] = 2.0
    if tab[e0 + E - 1] != 1.0:
        return _glr_window(G, Sigma, lag, Om, rhs, dg, src, off, b, cnt, p, brk)
    return _glr_tab_lam(tab, e0, p, src, off, b)


@_jit
def _declare(pf, pi, ev_S, ev_n, alarm, b, p, S, Om, rhs, dg, tab):
    """``isolation.declare`` for row b on the windows of the tests of the channels that fired:
    (the surface (column of G) of the largest GLR over the windows, the test whose window that
    is, -1 if none)."""
    return _declare_on(_fm(pf, pi, F_ISOG, (p, 2)), _fm(pf, pi, F_ISOSIGMA, (p, p)),
                       _fm(pf, pi, F_ISOLAG, (p, p)), ev_S, ev_n, alarm, b, p, S, Om, rhs, dg,
                       tab)


@_jit
def _declare_on(G, Sigma, lag, ev_S, ev_n, alarm, b, p, S, Om, rhs, dg, tab):
    """:func:`_declare` with the isolation's directions G and increment covariances Sigma, lag
    given (the FDI residual's, or the turbulence schedule's calm residual's), and the window
    GLR's table of those (``tab``; empty: every window factored, :func:`_glr_window`)."""
    glr0 = -np.inf
    glr1 = -np.inf
    k0 = -1
    k1 = -1
    for i in range(p):
        if not alarm[i, b]:
            continue
        for k in range(i * S * 2, (i + 1) * S * 2):
            cnt = ev_n[k, b]
            if cnt <= 0:
                continue
            if tab.size:
                lam0, lam1 = _glr_window_tab(G, Sigma, lag, Om, rhs, dg, ev_S, k * p, b, cnt,
                                             p, 0, tab)
            else:
                lam0, lam1 = _glr_window(G, Sigma, lag, Om, rhs, dg, ev_S, k * p, b, cnt, p, 0)
            if glr0 == glr0 and not lam0 <= glr0:           # numpy max: NaN wins
                glr0 = lam0
                k0 = k
            if glr1 == glr1 and not lam1 <= glr1:
                glr1 = lam1
                k1 = k
    if not (np.isfinite(glr0) or np.isfinite(glr1)):
        return 0, -1
    if glr0 != glr0:
        return 0, k0
    if glr1 != glr1:
        return 1, k1
    return (0, k0) if glr0 >= glr1 else (1, k1)


@_jit
def _episode_iso(pf, pi, ep_S, ep_n, ep_g, b, p, gap, Om, rhs, dg, tab):
    """The window-sum GLR's decisive surface over the episode window of row b (-1: not)."""
    cnt = ep_n[b]
    if cnt <= 0:
        return -1
    e0 = (cnt - 1) * (2 * p + 3)
    if ep_g[b] == 0 and cnt <= GLR_TAB_N and tab[e0 + 2 * p + 2] == 1.0:
        lam0, lam1 = _glr_tab_lam(tab, e0, p, ep_S, 0, b)     # (no views: every sample)
    else:
        G = _fm(pf, pi, F_ISOG, (p, 2))
        Sigma = _fm(pf, pi, F_ISOSIGMA, (p, p))
        lag = _fm(pf, pi, F_ISOLAG, (p, p))
        lam0, lam1 = _glr_window_tab(G, Sigma, lag, Om, rhs, dg, ep_S, 0, b, cnt, p, ep_g[b],
                                     tab)
    sd = lam0 - lam1
    return 0 if sd > gap else (1 if -sd > gap else -1)


# ------------------------------------------------------- sensor faults and a second surface fault
@_jit
def _sensor_innovations(pf, pi, r, run, seed_now, first, wv_s, eps_hist, eps_new, eps, p, R,
                        B):
    """engine ``_residual_test`` with ``isolation.sensors``: the innovations ``eps`` of all
    residual channels (``isolation.onset_tables``: their steady-state filter ``wv_s``, never
    restarted by an alarm), the last R of them kept in ``eps_hist`` with whether each opened a
    segment (``eps_new``); (re)seeded rows restart the filter from 0, rows not tested keep
    theirs (and read eps = 0)."""
    Z = _fv(pf, pi, F_ISOZ)
    wK = _fm(pf, pi, F_ISOWK, (p, p))
    for b in range(B):
        if seed_now[b]:
            for q in range(p):
                wv_s[q, b] = 0.0
        if not run[b]:
            for q in range(p):
                eps[q, b] = 0.0
            continue
        for q in range(p):
            eps[q, b] = r[q, b] - wv_s[q, b]
        for q in range(p):
            acc = 0.0
            for j in range(p):
                acc += eps[j, b] * wK[q, j]
            wv_s[q, b] = Z[q] * wv_s[q, b] + acc
        for k in range((R - 1) * p):
            eps_hist[k, b] = eps_hist[k + p, b]
        for q in range(p):
            eps_hist[(R - 1) * p + q, b] = eps[q, b]
        for k in range(R - 1):
            eps_new[k, b] = eps_new[k + 1, b]
        eps_new[R - 1, b] = first[b]


@_jit
def _declared(pf, pi, dims, b, p, eps_hist, eps_new, cand_num, cand_den, cand_n, cand_post,
              announced, pend_n, multi, cus, sens):
    """engine ``_declared`` for row b: the alert waits for the sensor/surface decision (with
    ``isolation.sensors``), the onset candidates' matched filters over the kept innovations
    (candidate c: onset at the c-th kept sample; its signature restarts as after a seed at
    every later kept sample that opened a segment). Returns whether the alert goes out now."""
    sensors = dims[D_SENS] != 0
    announced[b] = not sensors
    pend_n[b] = 0
    multi[b] = False
    for k in range(4):
        cus[k, b] = 0.0
    sens[b] = -1
    if sensors:
        R = dims[D_R]
        H = dims[D_H]
        nphi = dims[D_NPHI]
        phi = _fm(pf, pi, F_SENPHI, (2, nphi, p, H))
        dinc = _fm(pf, pi, F_SENDEN, (2, nphi, H))
        for c in range(R):
            for h in range(H):
                cand_num[c * H + h, b] = 0.0
                cand_den[c * H + h, b] = 0.0
            ph = 0
            start = c                   # the sample the candidate's signature (re)started at
            for t in range(c, R):
                if t > c and eps_new[t, b]:
                    ph = 1
                    start = t
                a = min(t - start, nphi - 1)
                for h in range(H):
                    acc = 0.0
                    for q in range(p):
                        acc += eps_hist[t * p + q, b] * phi[ph, a, q, h]
                    cand_num[c * H + h, b] += acc
                    cand_den[c * H + h, b] += dinc[ph, a, h]
            cand_post[c, b] = ph == 1
            cand_n[c, b] = R - start
    return not sensors


@_jit
def _candidates_grow(pf, pi, dims, b, p, eps, first, cand_num, cand_den, cand_n, cand_post):
    """engine ``_candidates_grow``: every onset candidate's matched filters take this sample
    (a sample that opened a segment restarts their signatures as after a seed)."""
    R = dims[D_R]
    H = dims[D_H]
    nphi = dims[D_NPHI]
    phi = _fm(pf, pi, F_SENPHI, (2, nphi, p, H))
    dinc = _fm(pf, pi, F_SENDEN, (2, nphi, H))
    for c in range(R):
        if first:
            cand_post[c, b] = True
            cand_n[c, b] = 0
        ph = 1 if cand_post[c, b] else 0
        nc = min(cand_n[c, b], nphi - 1)
        for h in range(H):
            acc = 0.0
            for q in range(p):
                acc += eps[q, b] * phi[ph, nc, q, h]
            cand_num[c * H + h, b] += acc
            cand_den[c * H + h, b] += dinc[ph, nc, h]
        cand_n[c, b] += 1


@_jit
def _window_cov(pf, pi, p, nn, brk):
    """``isolation.window_cov``: Omega = n Sigma + (n - 1 - g) lag, the covariance of a sum of
    ``nn`` MA(1) innovation increments with ``brk`` breaks (gaps) among them, (p, p)."""
    Sigma = _fm(pf, pi, F_ISOSIGMA, (p, p))
    lag = _fm(pf, pi, F_ISOLAG, (p, p))
    Om = np.empty((p, p))
    k = nn - 1.0 - brk
    for i in range(p):
        for j in range(p):
            Om[i, j] = nn * Sigma[i, j] + k * lag[i, j]
    return Om


@_jit
def _off_form(Q, Om, z, k, p):
    """z' (Q' Om Q)^-1 z: the off-span statistic's quadratic form (``_off_surface``,
    ``_off_surface_trend``), z (k, 1) already projected by Q (p, k), Om (p, p) its
    increments' covariance."""
    M = np.empty((k, k))
    for a in range(k):
        for c in range(k):
            acc = 0.0
            for i in range(p):
                v = 0.0
                for j in range(p):
                    v += Om[i, j] * Q[j, c]
                acc += Q[i, a] * v
            M[a, c] = acc
    zz = z.copy()
    sol = _solve_spd(M, zz, np.empty(k), k)
    out = 0.0
    for a in range(k):
        out += z[a, 0] * sol[a, 0]
    return out


@_jit
def _off_surface(pf, pi, dims, b, p, ep_S, ep_n, ep_g):
    """``isolation.off_surface`` of row b's episode window: z' (Q' Omega Q)^-1 z, z = Q' S."""
    cnt = ep_n[b]
    if cnt <= 0:
        return 0.0
    k = dims[D_KOFF]
    Q = _fm(pf, pi, F_OFFQ, (p, k))
    Om = _window_cov(pf, pi, p, float(max(cnt, 1)), ep_g[b])
    z = np.empty((k, 1))
    for a in range(k):
        acc = 0.0
        for q in range(p):
            acc += Q[q, a] * ep_S[q, b]
        z[a, 0] = acc
    return _off_form(Q, Om, z, k, p)


@_jit
def _off_surface_trend(pf, pi, dims, b, p, tr_S, tr_n):
    """``isolation.off_surface_trend`` of row b: z' (Q' Cov(z_t) Q)^-1 z, z = Q' (A2 - t/2 A1),
    Cov(z_t) = b_t (Sigma + lag) + (a_t - b_t) Sigma (``isolation.trend_cov``); 0 for t < 2."""
    t = tr_n[b]
    if t < 2:
        return 0.0
    k = dims[D_KOFF]
    Q = _fm(pf, pi, F_OFFQ, (p, k))
    Sigma = _fm(pf, pi, F_ISOSIGMA, (p, p))
    lag = _fm(pf, pi, F_ISOLAG, (p, p))
    tt = float(t)
    bt = (tt + 3.0) * (tt + 2.0) * (tt + 1.0) * tt * (tt - 1.0) / 120.0
    dt = tt * (tt + 1.0) * (tt + 2.0) / 24.0
    Om = np.empty((p, p))
    for i in range(p):
        for j in range(p):
            Om[i, j] = bt * (Sigma[i, j] + lag[i, j]) + dt * Sigma[i, j]
    z = np.empty((k, 1))
    for a in range(k):
        acc = 0.0
        for q in range(p):
            acc += Q[q, a] * (tr_S[2 * p + q, b] - 0.5 * tt * tr_S[p + q, b])
        z[a, 0] = acc
    return _off_form(Q, Om, z, k, p)


@_jit
def _sensor_misfit(pf, pi, dims, b, p, ep_S, ep_n, ep_g, ep_T):
    """``isolation.sensor_misfit`` of row b's episode window: the least misfit of a bias or a
    drift of any sensor, S' Omega^-1 S - (a' Omega^-1 S)^2 / (a' Omega^-1 a) (a drift's sum
    ``n W + T (W + D)``, T the increments' offsets in vehicle samples)."""
    cnt = ep_n[b]
    if cnt <= 0:
        return 0.0
    m = dims[D_M]
    Wm = _fm(pf, pi, F_SENW, (p, m))
    Vm = _fm(pf, pi, F_SENWD, (p, m))
    nn = float(max(cnt, 1))
    Om = _window_cov(pf, pi, p, nn, ep_g[b])
    tt = ep_T[b]
    rhs = np.empty((p, 1 + 2 * m))
    for i in range(p):
        rhs[i, 0] = ep_S[i, b]
        for h in range(m):
            rhs[i, 1 + h] = Wm[i, h] + (nn - 1.0) * Vm[i, h]                 # a bias
            rhs[i, 1 + m + h] = nn * Wm[i, h] + tt * Vm[i, h]                 # a drift
    A = rhs.copy()
    sol = _solve_spd(Om, rhs, np.empty(p), p)
    full = 0.0
    for i in range(p):
        full += ep_S[i, b] * sol[i, 0]
    best = full
    for c in range(1, 1 + 2 * m):
        num = 0.0
        den = 0.0
        for i in range(p):
            num += A[i, c] * sol[i, 0]
            den += A[i, c] * sol[i, c]
        fit = num * num / den if den > 1e-12 else 0.0
        if full - fit < best:
            best = full - fit
    return best


@_jit
def _sensor_stage(pf, pi, dims, scal, b, p, iso, iso_old, fault, multi, sens, announced, pend_n,
                  cand_num, cand_den, ep_S, ep_n, ep_g, ep_T, same_n, tr_S, tr_n):
    """engine ``_sensor_stage`` for row b: (iso, the alert goes out now)."""
    if multi[b]:
        iso = iso_old
    if dims[D_SENS] == 0:
        return iso, False
    surf_dec = False
    if fault[b] and not multi[b] and sens[b] < 0 and not announced[b]:
        R = dims[D_R]
        H = dims[D_H]
        l_surf = -np.inf
        l_sens = np.full(H - 2, -np.inf)
        for c in range(R):
            for h in range(H):
                v = cand_num[c * H + h, b]
                dd = cand_den[c * H + h, b]
                lam = v * v / (dd if dd > 1e-300 else 1e-300)
                if h < 2:
                    if lam > l_surf:
                        l_surf = lam
                elif lam > l_sens[h - 2]:
                    l_sens[h - 2] = lam
        best = 0
        for i in range(1, H - 2):
            if l_sens[i] > l_sens[best]:
                best = i
        ls = l_sens[best]
        sd = ls - l_surf
        gap = scal[S_SENSGAP]
        thr = scal[S_SENSMARGIN] * ls
        E = _off_surface(pf, pi, dims, b, p, ep_S, ep_n, ep_g)
        off = E > scal[S_OFFGAP]
        if not off and ep_g[b] == 0:   # ... or in the trend since the declaration
            off = _off_surface_trend(pf, pi, dims, b, p, tr_S, tr_n) > scal[S_OFFGAP]
        if off and (sd > (gap if gap >= thr else thr) or pend_n[b] >= dims[D_WAIT]):
            sens[b] = best
        if dims[D_STUCK] > 0:       # a stuck reading (the longest repeated one) is named
            st = -1
            longest = -1
            for i in range(H - 2):
                if (dims[D_STUCKOK] >> i) & 1 and same_n[i, b] > longest:
                    longest = same_n[i, b]
                    st = i
            if st >= 0 and longest >= dims[D_STUCK]:
                sens[b] = st
                off = True
        # a surface: its step beats every sensor's, or no sensor bias or drift explains the
        # episode window as well as a surface fault does
        M = _sensor_misfit(pf, pi, dims, b, p, ep_S, ep_n, ep_g, ep_T)
        surf_dec = (-sd > gap or M - E > scal[S_SURFGAP]) and not off
    sensed = fault[b] and sens[b] >= 0
    out = False
    if fault[b] and not announced[b] and (sensed or surf_dec or pend_n[b] >= dims[D_WAIT]):
        out = True
        announced[b] = True
    return (2 + sens[b] if sensed else iso), out


@_jit
def _second_stage(pf, pi, dims, scal, b, p, run2, prev_iso, prev_act, iso_s, actuator, fault,
                  announced, multi, sens, cus, rho):
    """engine ``_second_stage`` for row b: the other surface's window-sum GLR once one surface
    is isolated. Returns whether it names the other surface (a declaration)."""
    if multi[b]:
        actuator[b] = prev_act
    if dims[D_SECOND] == 0:
        return False
    L = dims[D_SECLEN]
    j = iso_s[b]
    watch = (run2 and fault[b] and announced[b] and not multi[b] and sens[b] < 0
             and (j == 0 or j == 1) and j == prev_iso)
    if not watch:
        if fault[b]:
            for k in range(4):
                cus[k, b] = 0.0
            # both windows start S_SECSETTLE samples later, the second half a length after
            cus[1, b] = -scal[S_SECSETTLE]
            cus[3, b] = -0.5 * L - scal[S_SECSETTLE]
        return False
    a = _fm(pf, pi, F_SECA, (2, p))
    lagv = _fv(pf, pi, F_SECL)
    x = 0.0
    for q in range(p):
        x += a[j, q] * rho[q, b]
    lam_max = -np.inf
    for w in (0, 2):
        on = cus[w + 1, b] >= 0
        cus[w, b] = cus[w, b] + x if on else 0.0
        cus[w + 1, b] += 1
        cnt = cus[w + 1, b]
        n1 = cnt if cnt >= 1.0 else 1.0
        lam = cus[w, b] * cus[w, b] / (n1 - lagv[j]) if cnt >= 1 else 0.0
        if lam > lam_max:
            lam_max = lam
    for w in (0, 2):
        if cus[w + 1, b] >= L:
            cus[w, b] = 0.0
            cus[w + 1, b] = 0.0
    if lam_max > scal[S_SECH]:
        multi[b] = True
        actuator[b] = 1 - j
        for k in range(4):
            cus[k, b] = 0.0
        return True
    return False


# ---------------------------------------------------------------------------------- workspace
def work_sizes(dims: StateDims, B: int) -> tuple[int, int, int]:
    """(float, int, bool) scratch entries the step needs for B rows (carved at the top of
    ``step`` in this order), appended to the state buffers."""
    n, m, p, NB, nm, W = dims.n, dims.m, dims.p, dims.N, dims.nm, dims.W
    ne = nm * m
    per_f = 2 * m + 4 * p + 2 + 2 * ne + nm + 2 * NB + 4 * nm + n + 3
    per_f += n + 5 * p                 # robust: C^+ y, eta of both models, S of both, test bound
    per_f += p                         # sensors: the innovations of all channels
    return per_f * B + 2 * W + glr_tab_size(p), B, (7 + p) * B


# ---------------------------------------------------------------------------------- the step
@_jit
def step(pf, pi, sf, si, sb, y, ua, of, oi, ob):
    """One :meth:`Core.step` of every row. ``y`` (B, m): a row with a non-finite value is a
    missing sample (``valid`` False); a 1-D ``y`` (m,) is batch 1 (the service's), compiled as
    a signature of its own where B = 1 is a constant, so its loops over rows are straight code
    (tests/test_kernel.py: bit for bit the rows of the general copy). ``ua`` (B, 2) the applied
    input reported over the period just flown, a non-finite row for none (``u_applied``,
    ``applied_valid``). Results go to ``of`` (B, N_OUT_F), ``oi`` (B, N_OUT_I), ``ob``
    (B, N_OUT_B); the state (and the scratch after it) is updated in place."""
    dims = _iv(pi, I_DIMS)
    so = _iv(pi, I_STATE)
    n = dims[D_N]
    m = dims[D_M]
    p = dims[D_P]
    S = dims[D_S]
    W = dims[D_W]
    NB = dims[D_NB]
    nm = dims[D_NM]
    B = _batch(y)           # 1 in the batch-1 copy (a 1-D y): its row loops are straight code
    y = _rows(y)
    NE = nm * m
    scal = _fv(pf, pi, F_SCAL)
    lim = _fv(pf, pi, F_LIMIT)
    # state views (k, B)
    xhat = _sv(sf, so, X_XHAT, n, B)
    r_prev = _sv(sf, so, X_RPREV, p, B)
    wh_s = _sv(sf, so, X_WHS, p, B)
    wh_P = _sv(sf, so, X_WHP, p, B)
    sprt = _sv(sf, so, X_SPRT, p * S * 2, B)
    chi2_sum = _sv(sf, so, X_CHI2, 2, B)
    win_f = _sv(sf, so, X_WINF, W * 2, B)
    win_u = _sv(sf, so, X_WINU, W * 2, B)
    blk_f = _sv(sf, so, X_BLKF, 2, B)
    blk_u = _sv(sf, so, X_BLKU, 2, B)
    X = _sv(sf, so, X_X, NB, B)
    mem = _sv(sf, so, X_MEM, nm, B)
    blend = _sv(sf, so, X_BLEND, 2, B)
    u_prev = _sv(sf, so, X_UPREV, 2, B)
    u_flown = _sv(sf, so, X_UFLOWN, 2, B)
    ev_S = _sv(sf, so, X_EVS, p * S * 2 * p, B)
    n_add = _iv(pi, I_ADD).size
    pred_fa = _sv(sf, so, X_PREDFA, n_add, B)
    pred_ueff = _sv(sf, so, X_PREDUEFF, 2 * nm, B)
    ev_n = _sv(si, so, X_EVN, p * S * 2, B)
    ep_S = _sv(sf, so, X_EPS, p, B)
    ep_n = _sv(si, so, X_EPN, 1, B)[0]
    iso_s = _sv(si, so, X_ISO, 1, B)[0]
    actuator = _sv(si, so, X_ACT, 1, B)[0]
    kind = _sv(si, so, X_KIND, 1, B)[0]
    clear_count = _sv(si, so, X_CLEAR, 1, B)[0]
    win_count = _sv(si, so, X_WINC, 1, B)[0]
    blk_n = _sv(si, so, X_BLKN, 1, B)[0]
    over_count = _sv(si, so, X_OVER, 1, B)[0]
    active = _sv(si, so, X_ACTIVE, 1, B)[0]
    since = _sv(si, so, X_SINCE, 1, B)[0]
    seeded = _sv(sb, so, X_SEEDED, 1, B)[0]
    bank_seeded = _sv(sb, so, X_BSEEDED, 1, B)[0]
    fault = _sv(sb, so, X_FAULT, 1, B)[0]
    unrec = _sv(sb, so, X_UNREC, 1, B)[0]
    channels = _sv(sb, so, X_CHAN, p, B)
    NEr = dims[D_NE]
    bound0 = _sv(sf, so, X_BOUND, p, B)
    NBF = dims[D_NBF]               # states per bound filter (p; the predictor's with D_KB)
    phi0 = _sv(sf, so, X_PHI, NBF * NEr, B)
    wh1_s = _sv(sf, so, X_WH1S, p, B)
    wh1_P = _sv(sf, so, X_WH1P, p, B)
    bound1 = _sv(sf, so, X_BOUND1, p, B)
    phi1 = _sv(sf, so, X_PHI1, NBF * NEr, B)
    noise_ll = _sv(sf, so, X_NLL, 2, B)
    noise_sel = _sv(si, so, X_NSEL, 1, B)[0]
    trk_mode = _sv(si, so, X_TRKMODE, 1, B)[0]
    trk_ref = _sv(sf, so, X_TRKREF, 1, B)[0]
    trk_z = _sv(sf, so, X_TRKZ, 1, B)[0]
    NG = dims[D_GLRG] if dims[D_GLRN] else 1
    NJ = dims[D_GLRJ] if dims[D_GLRN] else 2
    glr_num = _sv(sf, so, X_GLRNUM, NG * NJ, B)
    glr_bnum = _sv(sf, so, X_GLRBNUM, NG * NJ, B)
    glr_age = _sv(si, so, X_GLRAGE, NG, B)
    glr_k = _sv(si, so, X_GLRK, 1, B)[0]
    glr_mean = _sv(sf, so, X_GLRMEAN, p, B)
    glr_bsum = _sv(sf, so, X_GLRBSUM, NG * NJ, B)
    decl_kind = _sv(si, so, X_DECLKIND, 1, B)[0]
    ext = dims[D_EXT] != 0
    sensors = dims[D_SENS] != 0
    Rc = dims[D_R]
    H = dims[D_H]
    wv_s = _sv(sf, so, X_WVS, p, B)
    eps_hist = _sv(sf, so, X_EPSH, Rc * p, B)
    cand_num = _sv(sf, so, X_CNUM, Rc * H, B)
    cand_n = _sv(si, so, X_CN, Rc, B)
    sens = _sv(si, so, X_SENS, 1, B)[0]
    announced = _sv(sb, so, X_ANN, 1, B)[0]
    pend_n = _sv(si, so, X_PEND, 1, B)[0]
    multi = _sv(sb, so, X_MULTI, 1, B)[0]
    cus = _sv(sf, so, X_CUS, 4, B)
    faults = _sv(sb, so, X_FAULTS, H, B)
    y_last = _sv(sf, so, X_YLAST, m, B)
    same_n = _sv(si, so, X_SAMEN, m, B)
    new_seg = _sv(sb, so, X_NEWSEG, 1, B)[0]
    eps_new = _sv(sb, so, X_EPSNEW, Rc, B)
    cand_den = _sv(sf, so, X_CDEN, Rc * H, B)
    cand_post = _sv(sb, so, X_CPOST, Rc, B)
    ep_g = _sv(si, so, X_EPG, 1, B)[0]
    ep_age = _sv(si, so, X_EPAGE, 1, B)[0]
    ep_T = _sv(sf, so, X_EPT, 1, B)[0]
    tr_S = _sv(sf, so, X_TRS, 3 * p, B)
    tr_n = _sv(si, so, X_TRN, 1, B)[0]
    kal_k = _sv(si, so, X_KALK, 1, B)[0]
    NK = dims[D_KALN]               # the Kalman residual's time-varying start (0: none)
    sch_dc = _sv(sf, so, X_SCHDC, n, B)
    sch_ll = _sv(sf, so, X_SCHLL, 1, B)[0]
    sch_armed = _sv(sb, so, X_SCHARM, 1, B)[0]
    sch_level = _sv(si, so, X_SCHLEV, 1, B)[0]
    sch_sprt = _sv(sf, so, X_SCHSPRT, p * S * 2, B)
    sch_evS = _sv(sf, so, X_SCHEVS, p * S * 2 * p, B)
    sch_evn = _sv(si, so, X_SCHEVN, p * S * 2, B)
    sch_age = _sv(si, so, X_SCHAGE, 1, B)[0]
    # scratch views, (k, B), in work_sizes' order
    o = so[so.size - 3]             # the scratch bases follow the fields' offsets
    yv, o = _take(sf, o, m, B)
    innov, o = _take(sf, o, m, B)
    r, o = _take(sf, o, p, B)
    eta, o = _take(sf, o, p, B)
    llr, o = _take(sf, o, p, B)
    rho, o = _take(sf, o, p, B)
    f_inst, o = _take(sf, o, 2, B)
    e, o = _take(sf, o, NE, B)
    w, o = _take(sf, o, NE, B)
    J, o = _take(sf, o, nm, B)
    Xpost, o = _take(sf, o, NB, B)
    U, o = _take(sf, o, 2 * nm, B)
    Ueff, o = _take(sf, o, 2 * nm, B)
    Xn, o = _take(sf, o, NB, B)
    xn, o = _take(sf, o, n, B)
    acc1, o = _take1(sf, o, B)
    acc2, o = _take1(sf, o, B)
    acc3, o = _take1(sf, o, B)
    wf, o = _take1(sf, o, W)
    wu, o = _take1(sf, o, W)
    xm, o = _take(sf, o, n, B)
    eta1, o = _take(sf, o, p, B)
    S0v, o = _take(sf, o, p, B)
    S1v, o = _take(sf, o, p, B)
    bnd, o = _take(sf, o, p, B)
    eta0, o = _take(sf, o, p, B)
    eps_s, o = _take(sf, o, p, B)
    oi_ = so[so.size - 2]
    new_active = si[oi_:oi_ + B]
    ob_ = so[so.size - 1]
    valid, ob_ = _take1(sb, ob_, B)
    run, ob_ = _take1(sb, ob_, B)
    seed_now, ob_ = _take1(sb, ob_, B)
    alarm_any, ob_ = _take1(sb, ob_, B)
    change, ob_ = _take1(sb, ob_, B)
    restart, ob_ = _take1(sb, ob_, B)
    first, ob_ = _take1(sb, ob_, B)
    alarm = _shaped(sb[ob_:ob_ + p * B], (p, B))

    # -- inputs: a row is valid when every value is finite; invalid rows read y = 0
    for b in range(B):
        ok = True
        for i in range(m):
            if not np.isfinite(y[b, i]):
                ok = False
        valid[b] = ok
        for i in range(m):
            yv[i, b] = y[b, i] if ok else 0.0
        oi[b, 4] = 0
        if ok and dims[D_STUCK] > 0:     # repeated readings (engine ``_repeats``)
            for i in range(m):
                same_n[i, b] = same_n[i, b] + 1 if y[b, i] == y_last[i, b] else 0
                y_last[i, b] = y[b, i]

    # -- 0: the input that really drove the plant over the period just flown (reported rows;
    # a report within the resolution of the assumption confirms it, which is kept)
    any_change = False
    ares = _fv(pf, pi, F_APPRES)
    for b in range(B):
        av = np.isfinite(ua[b, 0]) and np.isfinite(ua[b, 1])
        change[b] = False
        for j in range(2):
            if av and abs(ua[b, j] - u_prev[j, b]) > ares[j]:
                change[b] = True
        for j in range(2):
            u_flown[j, b] = ua[b, j] if change[b] else u_prev[j, b]
        any_change = any_change or change[b]
    fidx_k = _iv(pi, I_FIDX)
    add = _iv(pi, I_ADD)
    add_act = _iv(pi, I_ADDACT)
    if any_change:
        Bd = _fm(pf, pi, F_BD, (n, 2))
        for b in range(B):
            if not change[b]:
                continue
            du0 = ua[b, 0] - u_prev[0, b]
            du1 = ua[b, 1] - u_prev[1, b]
            for i in range(n):
                xhat[i, b] = xhat[i, b] + (du0 * Bd[i, 0] + du1 * Bd[i, 1])
            for i in range(nm):
                for j in range(2):
                    Ueff[i * 2 + j, b] = ua[b, j]
            for q in range(add.size):
                i = add[q]
                ja = add_act[q]
                fa = pred_fa[q, b]
                Ueff[i * 2 + ja, b] = _clip(ua[b, ja] + fa, -lim[ja], lim[ja]) - fa
            for i in range(NB):
                Xn[i, b] = 0.0
            rr_ = _iv(pi, I_BBU_R)
            cc_ = _iv(pi, I_BBU_C)
            vv_ = _fv(pf, pi, F_BBU)
            for k in range(rr_.size):
                Xn[rr_[k], b] += vv_[k] * (Ueff[cc_[k], b] - pred_ueff[cc_[k], b])
            for i in range(NB):
                X[i, b] = X[i, b] + Xn[i, b]
            for k in range(2 * nm):
                pred_ueff[k, b] = Ueff[k, b]

    # -- 1: observer residual r = W (y - C xhat); (re)seed xhat = C^+ y
    any_seed = False
    all_run = True
    for b in range(B):
        seed_now[b] = valid[b] and not seeded[b]
        run[b] = valid[b] and seeded[b]
        # a tested sample right after a (re)seed opens a segment (engine ``_residual_test``)
        first[b] = run[b] and new_seg[b]
        new_seg[b] = seed_now[b] or (new_seg[b] and not run[b])
        any_seed = any_seed or seed_now[b]
        all_run = all_run and run[b]
    C = _fm(pf, pi, F_C, (m, n))
    Wm = _fm(pf, pi, F_W, (p, m))
    for i in range(m):
        _sparse_row(acc1, C[i], n, xhat, 1, 0, True, B)
        for b in range(B):
            innov[i, b] = yv[i, b] - acc1[b]
    for i in range(p):
        for b in range(B):
            acc1[b] = 0.0
        for j in range(m):
            c = Wm[i, j]
            for b in range(B):
                acc1[b] += c * innov[j, b]
        for b in range(B):
            r[i, b] = acc1[b] if run[b] else 0.0
    if NK > 0:
        # the time-varying start (engine ``_residual_test``): the k-th tested sample after a
        # seed weighted by its own S_k^-1/2 (its gain L_k in the prediction below)
        Wk = _fm(pf, pi, F_STARTW, (NK, p, m))
        for b in range(B):
            k = kal_k[b]
            if run[b] and k < NK:
                for i in range(p):
                    acc = 0.0
                    for j in range(m):
                        acc += Wk[k, i, j] * innov[j, b]
                    r[i, b] = acc
    if any_seed:
        wps = _fv(pf, pi, F_WPSTART)
        wps1 = _fv(pf, pi, F_WPSTART1)
        Cp = _fm(pf, pi, F_CPINV, (n, m))
        for b in range(B):
            if seed_now[b]:
                for i in range(n):
                    acc = 0.0
                    for j in range(m):
                        acc += Cp[i, j] * yv[j, b]
                    xhat[i, b] = acc
                for i in range(m):
                    acc = 0.0
                    for j in range(n):
                        acc += C[i, j] * xhat[j, b]
                    innov[i, b] = yv[i, b] - acc
                for i in range(p):
                    wh_s[i, b] = 0.0
                    wh_P[i, b] = wps[i]
                    r_prev[i, b] = 0.0
                for k in range(p * S * 2):
                    sprt[k, b] = 0.0
                for i in range(p):
                    bound0[i, b] = 0.0
                for k in range(NBF * NEr):
                    phi0[k, b] = 0.0
                if dims[D_ALT]:
                    for i in range(p):
                        wh1_s[i, b] = 0.0
                        wh1_P[i, b] = wps1[i]
                        bound1[i, b] = 0.0
                    for k in range(p * NEr):
                        phi1[k, b] = 0.0
                seeded[b] = True
                kal_k[b] = 0

    # -- 2: whitening (exact innovations filter of each channel)
    wz = _fv(pf, pi, F_WZ)
    wq = _fv(pf, pi, F_WQ)
    wrm = _fv(pf, pi, F_WRM)
    wg = _fv(pf, pi, F_WG)
    for i in range(p):
        z = wz[i]
        for b in range(B):
            P = wh_P[i, b]
            Sv = P + wrm[i]
            eps = r[i, b] - wh_s[i, b]
            K = (z * P + wg[i]) / Sv
            S0v[i, b] = Sv
            if run[b]:
                wh_s[i, b] = z * wh_s[i, b] + K * eps
                wh_P[i, b] = z * z * P + wq[i] - K * K * Sv
                eta[i, b] = eps / math.sqrt(Sv)
            else:
                eta[i, b] = 0.0
    # (robust) the second noise model's filter, the model-error bounds, the test's input
    alt_on = dims[D_ALT] != 0
    if alt_on:
        wq1 = _fv(pf, pi, F_WQ1)
        for i in range(p):
            z = wz[i]
            for b in range(B):
                P = wh1_P[i, b]
                Sv = P + wrm[i]
                eps = r[i, b] - wh1_s[i, b]
                K = (z * P + wg[i]) / Sv
                S1v[i, b] = Sv
                eta1[i, b] = eps / math.sqrt(Sv)
                if run[b]:
                    wh1_s[i, b] = z * wh1_s[i, b] + K * eps
                    wh1_P[i, b] = z * z * P + wq1[i] - K * K * Sv
    for i in range(p):
        for b in range(B):
            bnd[i, b] = 0.0
    if dims[D_BOUND]:
        # rows innermost (contiguous, vectorised), each entry summed in the same order as a
        # row-by-row loop; a zero coefficient's term is skipped (it adds an exact zero)
        Cp = _fm(pf, pi, F_CPINV, (n, m))
        for i in range(n):
            for b in range(B):
                acc1[b] = 0.0
            for j in range(m):
                c = Cp[i, j]
                for b in range(B):
                    acc1[b] += c * yv[j, b]
            for b in range(B):
                xm[i, b] = acc1[b]
        if dims[D_KB]:
            # the predictor form (robust eq. 4): phi_e <- F phi_e + c_e [x; u] per entry e,
            # b_i = scale sum_e |out_i phi_e| (one noise model: the Kalman residual's)
            rF = _fm(pf, pi, F_RBF, (NBF, NBF))
            rO = _fm(pf, pi, F_RBO, (p, NBF))
            rc = _fm(pf, pi, F_RBC0, (NBF, NEr, n + 2))
            scale = scal[S_RB0]
            tmp = np.empty((NBF, B))
            bacc = np.zeros((p, B))
            for q in range(NEr):
                for s_ in range(NBF):
                    _sparse_row(acc1, rF[s_], NBF, phi0, NEr, q, True, B)
                    _sparse_row(acc1, rc[s_, q], n, xm, 1, 0, False, B)
                    c0 = rc[s_, q, n]
                    c1 = rc[s_, q, n + 1]
                    for b in range(B):
                        tmp[s_, b] = acc1[b] + (c0 * u_flown[0, b] + c1 * u_flown[1, b])
                for s_ in range(NBF):
                    for b in range(B):
                        if run[b]:
                            phi0[s_ * NEr + q, b] = tmp[s_, b]
                for i in range(p):
                    _sparse_row(acc1, rO[i], NBF, phi0, NEr, q, True, B)
                    for b in range(B):
                        bacc[i, b] += abs(acc1[b])
            for i in range(p):
                for b in range(B):
                    if run[b]:
                        bound0[i, b] = scale * bacc[i, b]
        ix4 = np.empty(4, np.int64)     # an entry's four x terms (fused pass below)
        cx4 = np.empty(4)
        for model in range(0 if dims[D_KB] else (2 if alt_on else 1)):
            ra = _fv(pf, pi, F_RBA0 if model == 0 else F_RBA1)
            rc = _fm(pf, pi, F_RBC0 if model == 0 else F_RBC1, (p, NEr, n + 2))
            scale = scal[S_RB0] if model == 0 else scal[S_RB1]
            ph = phi0 if model == 0 else phi1
            bo = bound0 if model == 0 else bound1
            for i in range(p):
                a_i = ra[i]
                for b in range(B):
                    acc2[b] = 0.0
                for q in range(NEr):
                    c0 = rc[i, q, n]
                    c1 = rc[i, q, n + 1]
                    row = i * NEr + q
                    nz = 0
                    for t in range(n):
                        if rc[i, q, t] != 0.0:
                            if nz < 4:
                                ix4[nz] = t
                                cx4[nz] = rc[i, q, t]
                            nz += 1
                    # four x terms (or none): one pass over the rows, the same terms in the
                    # same order as the passes below (0, + the x terms in t order, + u), no
                    # acc1 row (the design's entries: 4 of the 5 states, or an input alone)
                    if nz == 4:
                        t0, t1, t2, t3 = ix4[0], ix4[1], ix4[2], ix4[3]
                        k0, k1, k2, k3 = cx4[0], cx4[1], cx4[2], cx4[3]
                        for b in range(B):
                            a = 0.0
                            a += k0 * xm[t0, b]
                            a += k1 * xm[t1, b]
                            a += k2 * xm[t2, b]
                            a += k3 * xm[t3, b]
                            v = a_i * ph[row, b] + (a + (c0 * u_flown[0, b]
                                                         + c1 * u_flown[1, b]))
                            if run[b]:
                                ph[row, b] = v
                                acc2[b] += abs(v)
                        continue
                    if nz == 0:
                        for b in range(B):
                            v = a_i * ph[row, b] + (0.0 + (c0 * u_flown[0, b]
                                                           + c1 * u_flown[1, b]))
                            if run[b]:
                                ph[row, b] = v
                                acc2[b] += abs(v)
                        continue
                    _sparse_row(acc1, rc[i, q], n, xm, 1, 0, True, B)
                    for b in range(B):
                        if run[b]:
                            v = a_i * ph[row, b] + (acc1[b] + (c0 * u_flown[0, b]
                                                              + c1 * u_flown[1, b]))
                            ph[row, b] = v
                            acc2[b] += abs(v)
                for b in range(B):
                    if run[b]:
                        bo[i, b] = scale * acc2[b]
        for b in range(B):
            use1 = alt_on and noise_sel[b] == 1
            for i in range(p):
                bnd[i, b] = bound1[i, b] if use1 else bound0[i, b]
    if alt_on:
        for b in range(B):
            for i in range(p):
                eta0[i, b] = eta[i, b]
            if noise_sel[b] == 1:
                for i in range(p):
                    eta[i, b] = eta1[i, b] if run[b] else 0.0

    # -- 3: SPRT on every channel, shift and side
    shift = _fm(pf, pi, F_SHIFT, (p, S))
    lo = scal[S_LO]
    hi = scal[S_HI]
    for b in range(B):
        alarm_any[b] = False
    for i in range(p):
        for b in range(B):
            llr[i, b] = -np.inf
            alarm[i, b] = False
        for s in range(S):
            M = shift[i, s]
            for side in range(2):
                k = (i * S + s) * 2 + side
                sd = 1.0 if side == 0 else -1.0
                # selects, no branches (the loop over rows vectorises); a row not tested
                # keeps its statistic, which still takes part in the max
                for b in range(B):
                    old = sprt[k, b]
                    new = old + M * (eta[i, b] * sd - bnd[i, b] - M / 2)
                    rb = run[b]
                    cand = new if rb else old
                    best = llr[i, b]
                    llr[i, b] = cand if (best == best and not cand <= best) else best  # NaN wins
                    hit = rb and new >= hi
                    alarm[i, b] = alarm[i, b] or hit
                    alarm_any[b] = alarm_any[b] or hit
                    sprt[k, b] = (0.0 if (new >= hi or new <= lo) else new) if rb else old

    # -- 3a: the turbulence schedule (core.schedule.test): the calm predictor's innovations,
    # whitened at their age since the seed, the arming ratio and level gate, the calm SPRT and
    # its tests' evidence windows; a declaration by the calm test alone names the surface on
    # those windows (schedule.name, before their restarts); its alarms join the rough ones
    sch_on = dims[D_SCH] != 0
    sch_only = np.zeros(B, np.bool_)
    sch_name = np.zeros(B, np.int64)
    sch_gain = np.zeros((n if sch_on else 0, B))
    if sch_on:
        K = dims[D_SCHK]
        hold = dims[D_SCHHOLD]
        tL = _fm(pf, pi, F_SCHL, (K + 1, n, m))
        tW = _fm(pf, pi, F_SCHW, (K + 1, p, m))
        tWr = _fm(pf, pi, F_SCHWR, (K + 1, p, m))
        tld = _fv(pf, pi, F_SCHLD)
        phr = _fv(pf, pi, F_SCHPHI)
        mrg = _fv(pf, pi, F_SCHMRG)
        sG = _fm(pf, pi, F_SCHG, (p, 2))
        sSig = _fm(pf, pi, F_SCHSIG, (p, p))
        sLag = _fm(pf, pi, F_SCHLAG, (p, p))
        s_decay = scal[S_SCHDECAY]
        s_bias = scal[S_SCHBIAS]
        s_enter = scal[S_SCHENTER]
        s_leave = scal[S_SCHLEAVE]
        s_cap = scal[S_SCHCAP]
        s_bank = scal[S_SCHBANK]
        ic = np.empty(m)
        ec = np.empty(p)
        alarm_c = np.zeros((p, B), np.bool_)
        c_Om = np.empty((p, p))
        c_rhs = np.empty((p, 3))
        c_dg = np.empty(p)
        no_tab = np.zeros(0)        # (the window GLR's table holds the FDI residual's factors)
        for b in range(B):
            if seed_now[b]:                  # schedule.seed
                for i in range(n):
                    sch_dc[i, b] = 0.0
                for kk in range(p * S * 2):
                    sch_sprt[kk, b] = 0.0
                    sch_evn[kk, b] = 0
                for kk in range(p * S * 2 * p):
                    sch_evS[kk, b] = 0.0
                sch_age[b] = 0
            ka = min(sch_age[b], K)
            for i in range(m):
                acc = 0.0
                for j in range(n):
                    acc += sch_dc[j, b] * C[i, j]
                ic[i] = innov[i, b] - acc
            ph = 0.0
            for i in range(m):
                ph += yv[i, b] * phr[i]
            rb_ = run[b]
            if rb_:
                sch_level[b] = sch_level[b] + 1 if abs(ph) <= s_bank else 0
            er2 = 0.0
            ec2 = 0.0
            for i in range(p):
                a_c = 0.0
                a_r = 0.0
                for j in range(m):
                    a_c += tW[ka, i, j] * ic[j]
                    a_r += tWr[ka, i, j] * innov[j, b]
                ec[i] = a_c
                ec2 += a_c * a_c
                er2 += a_r * a_r
            if rb_:
                c = 0.5 * (er2 - ec2) + tld[ka] - s_bias
                sch_ll[b] = min(s_decay * sch_ll[b] + c, s_cap)
                on = sch_ll[b] >= s_leave if sch_armed[b] else sch_ll[b] >= s_enter
                sch_armed[b] = on and sch_level[b] > hold
            act = rb_ and sch_armed[b] and not fault[b]
            anyc = False
            for i in range(p):
                e_i = ec[i] / mrg[i] if act else 0.0
                for s in range(S):
                    M = shift[i, s]
                    for side in range(2):
                        kk = (i * S + s) * 2 + side
                        sd = 1.0 if side == 0 else -1.0
                        new = sch_sprt[kk, b] + M * (e_i * sd - M / 2)
                        if act:
                            if new >= hi:
                                alarm_c[i, b] = True
                                anyc = True
                            sch_sprt[kk, b] = 0.0 if (new >= hi or new <= lo) else new
                            for q in range(p):
                                sch_evS[kk * p + q, b] += ec[q]
                            sch_evn[kk, b] += 1
                        else:
                            sch_sprt[kk, b] = 0.0
                            for q in range(p):
                                sch_evS[kk * p + q, b] = 0.0
                            sch_evn[kk, b] = 0
            if anyc and not alarm_any[b]:
                sch_only[b] = True
                sch_name[b], _kw = _declare_on(sG, sSig, sLag, sch_evS, sch_evn, alarm_c, b, p,
                                              S, c_Om, c_rhs, c_dg, no_tab)
            for kk in range(p * S * 2):      # the windows of the tests at rest restart
                if sch_sprt[kk, b] == 0.0:
                    for q in range(p):
                        sch_evS[kk * p + q, b] = 0.0
                    sch_evn[kk, b] = 0
            for i in range(n):
                acc = 0.0
                for j in range(m):
                    acc += tL[ka, i, j] * ic[j]
                sch_gain[i, b] = acc
            if rb_:
                sch_age[b] += 1
            if anyc:
                for i in range(p):
                    alarm[i, b] = alarm[i, b] or alarm_c[i, b]
                alarm_any[b] = True

    # (robust) the noise-model choice, on rows tested without a declared fault (robust.select)
    if dims[D_ADAPT]:
        c2 = scal[S_NCLIP] * scal[S_NCLIP]
        decay = scal[S_NDECAY]
        sw = scal[S_NSWITCH]
        # the innovation variances follow the same data-free recursion in every row (equal
        # from equal restarts, and settled): the last one each log was taken of is kept, and
        # an equal variance reuses its log (the same value, so the same bits)
        memS = np.full(2 * p, np.nan)
        memL = np.empty(2 * p)
        for b in range(B):
            if not run[b] or fault[b]:
                continue
            a0 = 0.0
            a1 = 0.0
            for i in range(p):
                s0 = S0v[i, b]
                if s0 != memS[i]:
                    memS[i] = s0
                    memL[i] = math.log(s0)
                s1 = S1v[i, b]
                if s1 != memS[p + i]:
                    memS[p + i] = s1
                    memL[p + i] = math.log(s1)
                e0 = eta0[i, b]
                a0 += memL[i] + min(e0 * e0, c2)
                a1 += memL[p + i] + min(eta1[i, b] * eta1[i, b], c2)
            l0 = decay * noise_ll[0, b] + (-0.5 * a0)
            l1 = decay * noise_ll[1, b] + (-0.5 * a1)
            noise_ll[0, b] = l0
            noise_ll[1, b] = l1
            diff = l1 - l0
            if diff > sw:
                noise_sel[b] = 1
            elif -diff > sw:
                noise_sel[b] = 0

    # -- 3b: the GLR of the Kalman residual (engine._glr): candidate onsets, per signature (a
    # fault shape on a surface) the matched-filter sum of the innovations, alarm where one
    # signature's exceeds its threshold glr_nats[j] (signatures ranked by that margin);
    # ``glr_hit`` marks the rows whose alarm is the GLR's alone (the SPRT quiet),
    # ``glr_surf`` the surface of the best signature, ``glr_kd`` the kind of its shape
    Ng = dims[D_GLRN]
    glr_hit = np.zeros(B, np.bool_)
    glr_surf = np.zeros(B, np.int64)
    glr_kd = np.zeros(B, np.int64)
    if Ng:
        stride = dims[D_GLRSTRIDE]
        gpsi = _fm(pf, pi, F_GLRPSI, (Ng, NJ, p))
        gden = _fm(pf, pi, F_GLRDEN, (Ng, NJ))
        gkind = _iv(pi, I_GLRKIND)
        gbest = np.empty(NJ)
        hg = _fv(pf, pi, F_GLRH)
        gratio = scal[S_GLRB] if dims[D_BOUND] else 0.0
        # the input less its slow mean (engine._glr, design.glr_highpass; none: empty)
        ghp = _fv(pf, pi, F_GLRHP)
        geta = np.empty(p)
        # the onset gate (engine._glr, design.glr_bias; none: empty): per signature the
        # steady direction a candidate's GLR must beat a constant bias along by S_GLRBN nats
        gbf = _fv(pf, pi, F_GLRGB)
        gon = gbf.size > 0
        ggb = gbf.reshape((NJ, p)) if gon else np.zeros((NJ, p))
        gated = np.zeros(NJ, np.bool_)
        if gon:
            for j in range(NJ):
                for q in range(p):
                    if ggb[j, q] != 0.0:
                        gated[j] = True
        gbn = scal[S_GLRBN]
        for b in range(B):
            if seed_now[b]:
                for g in range(NG * NJ):
                    glr_num[g, b] = 0.0
                    glr_bnum[g, b] = 0.0
                    glr_bsum[g, b] = 0.0
                for g in range(NG):
                    glr_age[g, b] = -1
                glr_k[b] = 0
                for q in range(p):
                    glr_mean[q, b] = 0.0
            if not run[b]:
                continue
            for q in range(p):
                geta[q] = eta[q, b]
            if ghp.size:
                for q in range(p):
                    m_ = glr_mean[q, b]
                    glr_mean[q, b] = m_ + ghp[q] * (eta[q, b] - m_)
                    geta[q] = eta[q, b] - m_
            if glr_k[b] % stride == 0:
                g = (glr_k[b] // stride) % NG
                for j in range(NJ):
                    glr_num[g * NJ + j, b] = 0.0
                    glr_bnum[g * NJ + j, b] = 0.0
                    glr_bsum[g * NJ + j, b] = 0.0
                glr_age[g, b] = 0
            for j in range(NJ):
                gbest[j] = 0.0
            for g in range(NG):
                a = glr_age[g, b]
                if a < 0:
                    continue
                for j in range(NJ):
                    acc = 0.0
                    for q in range(p):
                        acc += gpsi[a, j, q] * geta[q]
                    v = glr_num[g * NJ + j, b] + acc
                    glr_num[g * NJ + j, b] = v
                    if gratio > 0.0:    # the model error's allowance (robust.glr_allowance)
                        acc = 0.0
                        for q in range(p):
                            acc += abs(gpsi[a, j, q]) * (bnd[q, b] * gratio)
                        w_ = glr_bnum[g * NJ + j, b] + acc
                        glr_bnum[g * NJ + j, b] = w_
                        v = max(abs(v) - w_, 0.0)
                    lam = 0.5 * v ** 2 / gden[a, j]
                    if gon:         # the onset gate: a constant bias along ggb[j] since k0
                        acc = 0.0
                        for q in range(p):
                            acc += ggb[j, q] * geta[q]
                        w_ = glr_bsum[g * NJ + j, b] + acc
                        glr_bsum[g * NJ + j, b] = w_
                        if gated[j] and not lam - 0.5 * w_ ** 2 / (a + 1.0) > gbn:
                            lam = 0.0
                    gbest[j] = max(gbest[j], lam)
                glr_age[g, b] = -1 if a + 1 >= Ng else a + 1
            glr_k[b] += 1
            for j in range(NJ):         # the margin over each signature's threshold
                gbest[j] -= hg[j]
            sig = 0                     # the first largest (numpy's argmax)
            for j in range(1, NJ):
                if gbest[j] > gbest[sig]:
                    sig = j
            glr_surf[b] = sig % 2
            s0 = 1 if gbest[1] > gbest[0] else 0    # the first shape's best (engine._glr)
            glr_kd[b] = gkind[s0] if gbest[sig] - gbest[s0] <= scal[S_AMB] else gkind[sig]
            if gbest[sig] > 0.0:
                glr_hit[b] = not alarm_any[b]
                alarm_any[b] = True
    if sensors:     # innovations of all channels (isolation.onset_tables), last R kept
        _sensor_innovations(pf, pi, r, run, seed_now, first, wv_s, eps_hist, eps_new, eps_s, p,
                            Rc, B)

    # the evidence window of every SPRT test: sum and count of the residual increments since
    # the test last restarted, this sample included (zeroed where it restarted, after step 4)
    Zi = _fv(pf, pi, F_ISOZ)
    for q in range(p):
        for b in range(B):
            rho[q, b] = r[q, b] - Zi[q] * r_prev[q, b]
    # (a test that restarted on a row without an alarm is zeroed at once; the windows of a
    # row with an alarm are kept for its declaration and zeroed after step 4)
    for k in range(p * S * 2):
        for b in range(B):          # (selects: the loops over rows vectorise)
            zero = sprt[k, b] == 0.0 and not alarm_any[b]
            c = ev_n[k, b]
            ev_n[k, b] = 0 if zero else (c + 1 if run[b] else c)
            restart[b] = zero
        for q in range(p):
            for b in range(B):
                c = ev_S[k * p + q, b]
                ev_S[k * p + q, b] = 0.0 if restart[b] else (c + rho[q, b] if run[b] else c)

    # -- 4: declare, isolate, classify, clear (rows with an alarm or a declared fault)
    g_Om = np.empty((p, p))          # the GLRs' small solves (once per step, not per row)
    g_rhs = np.empty((p, 3))
    g_dg = np.empty(p)
    g_tab = sf[sf.size - GLR_TAB_N * (2 * p + 3):]   # the window GLR's table (glr_tab_size)
    SiG = _fm(pf, pi, F_ISOSIG, (p, 2))
    ivar = _fv(pf, pi, F_ISOVAR)
    second = dims[D_SECOND] != 0
    pair_est = _fv(pf, pi, F_PAIREST)
    pair_var = _fv(pf, pi, F_PAIRVAR)
    Si = _fm(pf, pi, F_ISOSI, (p, p))
    is_stuck = _iv(pi, I_ISSTUCK)
    latched_k = _iv(pi, I_LATCHED)
    wpr = _fv(pf, pi, F_WPRESTART)
    wpr1 = _fv(pf, pi, F_WPRESTART1)
    unknown = dims[D_UNKNOWN]
    block = dims[D_BLOCK]
    gap = 2 * scal[S_AMB]
    for b in range(B):
        f_inst[0, b] = 0.0
        f_inst[1, b] = 0.0
        if not (alarm_any[b] or fault[b]):
            continue
        # one-sample estimate and misfits (isolation.estimate)
        rr = 0.0
        for i in range(p):
            acc = 0.0
            for j in range(p):
                acc += Si[i, j] * rho[j, b]
            rr += rho[i, b] * acc
        chi2_0 = 0.0
        chi2_1 = 0.0
        for j in range(2):
            gs = 0.0
            for i in range(p):
                gs += rho[i, b] * SiG[i, j]
            fj = gs * ivar[j]
            if j == 0:
                chi2_0 = rr - gs * fj
            else:
                chi2_1 = rr - gs * fj
            if run[b]:
                f_inst[j, b] = fj
        if second and multi[b] and run[b]:     # both surfaces: their joint estimate
            for j in range(2):
                acc = 0.0
                for q in range(p):
                    acc += pair_est[j * p + q] * rho[q, b]
                f_inst[j, b] = acc
        detect = run[b] and alarm_any[b] and not fault[b]
        if detect:
            fault[b] = True
            for i in range(p):
                channels[i, b] = alarm[i, b]
            chi2_sum[0, b] = 0.0
            chi2_sum[1, b] = 0.0
            win_count[b] = 0
            blk_n[b] = 0
            blk_f[0, b] = 0.0
            blk_f[1, b] = 0.0
            blk_u[0, b] = 0.0
            blk_u[1, b] = 0.0
            clear_count[b] = 0
            unrec[b] = False
            # name the more likely surface now, on the windows of the tests of the channels
            # that fired (isolation.declare); the GLR below confirms or changes it later
            best, kw = _declare(pf, pi, ev_S, ev_n, alarm, b, p, S, g_Om, g_rhs, g_dg,
                                g_tab)
            if sch_only[b]:         # the calm test's alarm alone: the surface of its windows
                best = sch_name[b]
            actuator[b] = glr_surf[b] if glr_hit[b] else best
            if Ng:                  # the kind named now: the GLR's best fault shape
                decl_kind[b] = glr_kd[b]
            ep_n[b] = ev_n[kw, b] if kw >= 0 else 0
            for q in range(p):
                ep_S[q, b] = ev_S[kw * p + q, b] if kw >= 0 and ep_n[b] > 0 else 0.0
            n0 = ep_n[b]        # (a test's window restarts at a seed: consecutive increments)
            ep_g[b] = 0
            ep_age[b] = n0 - 1
            ep_T[b] = 0.5 * n0 * (n0 - 1.0)
            iso_s[b] = -1
            if sensors:         # the trend since the declaration (isolation.off_surface_trend)
                tr_n[b] = 0
                for k in range(3 * p):
                    tr_S[k, b] = 0.0
            if not ext:
                oi[b, 4] |= 1
            elif _declared(pf, pi, dims, b, p, eps_hist, eps_new, cand_num, cand_den, cand_n,
                           cand_post, announced, pend_n, multi, cus, sens):
                oi[b, 4] |= 1
        if run[b] and alarm_any[b]:
            # after an alarm the whitening restarts from this residual (whitening.restart_from)
            # with every SPRT test of the row (their evidence windows are zeroed below)
            for i in range(p):
                wh_s[i, b] = wz[i] * r[i, b]
                wh_P[i, b] = wpr[i]
            if dims[D_ALT]:
                for i in range(p):
                    wh1_s[i, b] = wz[i] * r[i, b]
                    wh1_P[i, b] = wpr1[i]
            for k in range(NBF * NEr):     # the model-error bound restarts with the filter
                phi0[k, b] = 0.0
                phi1[k, b] = 0.0
            if Ng:                         # the GLR restarts with the tests
                for g in range(NG * NJ):
                    glr_num[g, b] = 0.0
                    glr_bnum[g, b] = 0.0
                    glr_bsum[g, b] = 0.0
                for g in range(NG):
                    glr_age[g, b] = -1
                glr_k[b] = 0
            for k in range(p * S * 2):
                sprt[k, b] = 0.0
        infault = run[b] and fault[b]
        fill = False
        # the episode window's clock: vehicle samples, tested or not, from its first increment
        if fault[b] and not detect and (ep_n[b] > 0 or infault):
            ep_age[b] += 1
        if infault:
            clear_count[b] = 0 if alarm_any[b] else clear_count[b] + 1
            if not detect:      # the declaring sample's evidence is the declaration's own
                chi2_sum[0, b] += chi2_0
                chi2_sum[1, b] += chi2_1
                for q in range(p):          # the episode window grows
                    ep_S[q, b] += rho[q, b]
                if first[b] and ep_n[b] > 0:
                    ep_g[b] += 1
                ep_T[b] += ep_age[b]
                ep_n[b] += 1
                if sensors and not announced[b]:   # ... and the onset candidates' filters
                    _candidates_grow(pf, pi, dims, b, p, eps_s, first[b], cand_num, cand_den,
                                     cand_n, cand_post)
                    # ... and the trend of the partial sums since the declaration
                    tr_n[b] += 1
                    for q in range(p):
                        tr_S[q, b] += rho[q, b]
                        tr_S[p + q, b] += tr_S[q, b]
                        tr_S[2 * p + q, b] += tr_n[b] * tr_S[q, b]
            if win_count[b] < W:
                blk_f[0, b] += f_inst[0, b]
                blk_f[1, b] += f_inst[1, b]
                blk_u[0, b] += u_flown[0, b]
                blk_u[1, b] += u_flown[1, b]
                blk_n[b] += 1
                if blk_n[b] >= block:
                    fill = True
                    wpos = win_count[b]
                    nb = blk_n[b]
                    for j in range(2):
                        win_f[wpos * 2 + j, b] = blk_f[j, b] / nb
                        win_u[wpos * 2 + j, b] = blk_u[j, b] / nb
                        blk_f[j, b] = 0.0
                        blk_u[j, b] = 0.0
                    win_count[b] += 1
                    blk_n[b] = 0
        diff = chi2_sum[1, b] - chi2_sum[0, b]
        iso = 0 if diff > gap else (1 if -diff > gap else -1)
        if fault[b]:            # the episode's window-sum GLR decides first where decisive
            s_iso = _episode_iso(pf, pi, ep_S, ep_n, ep_g, b, p, gap, g_Om, g_rhs, g_dg,
                                 g_tab)
            if s_iso >= 0:
                iso = s_iso
        prev_iso = iso_s[b]
        prev_act = actuator[b]
        ann_now = False
        if ext:
            iso, ann_now = _sensor_stage(pf, pi, dims, scal, b, p, iso, prev_iso, fault, multi,
                                         sens, announced, pend_n, cand_num, cand_den, ep_S,
                                         ep_n, ep_g, ep_T, same_n, tr_S, tr_n)
            if ann_now:
                oi[b, 4] |= 1
        iso_s[b] = iso if fault[b] else -1
        if not fault[b]:
            actuator[b] = -1
        elif iso_s[b] >= 0:
            actuator[b] = iso_s[b]
        if ext and _second_stage(pf, pi, dims, scal, b, p, run[b] and not detect
                                 and not unrec[b], prev_iso, prev_act, iso_s, actuator, fault,
                                 announced, multi, sens, cus, rho):
            oi[b, 4] |= 1
            # the second surface's kind: a classification window of its own, from now
            win_count[b] = 0
            blk_n[b] = 0
            for j in range(2):
                blk_f[j, b] = 0.0
                blk_u[j, b] = 0.0
            kind[b] = unknown
        # kinds are those of surface faults: not for a sensor; for a pair, the second
        # (latest) surface's, on the window since it was declared
        two = ext and multi[b]
        surf_kind = not ext or (iso_s[b] < 2 and not multi[b])
        if fault[b] and iso_s[b] >= 0 and ((surf_kind and (fill or iso_s[b] != prev_iso))
                                           or (two and second and fill)):
            j = actuator[b] if two else iso_s[b]
            for i in range(W):
                wf[i] = win_f[i * 2 + j, b]
                wu[i] = win_u[i * 2 + j, b]
            vj = pair_var[j] if two else ivar[j]
            kind[b] = _classify(wf, wu, win_count[b], scal[S_TWIN], vj / block,
                                dims[D_MINS], scal[S_AMB], _iv(pi, I_NPARAM),
                                _iv(pi, I_CONTAINS), unknown)
        if (not fault[b]) or iso_s[b] < 0 or (ext and iso_s[b] >= 2):
            kind[b] = unknown
        # until the window is full, the kind named at the declaration (engine._decide)
        if Ng and fault[b] and surf_kind and win_count[b] < W and decl_kind[b] != unknown:
            kind[b] = decl_kind[b]
        final = win_count[b] >= W
        latched = (latched_k[kind[b]] != 0 and final) or is_stuck[active[b]] != 0
        if ext:         # a reading found faulty stays distrusted (a jump is seen once)
            latched = latched or (fault[b] and sens[b] >= 0)
            for h in range(H):      # the declared hypothesis, both surfaces for a pair
                faults[h, b] = fault[b] and (actuator[b] == h or (h < 2 and multi[b]))
        # (an alert that goes out now is not cleared in the same step, nor a declaration
        # whose alert waits for the sensor/surface decision: engine._decide)
        if infault and clear_count[b] >= dims[D_CLEAR] and not latched and not ann_now and (
                dims[D_SENS] == 0 or announced[b]) and (
                dims[D_CLEARNOM] == 0 or mem[0, b] < mem[active[b], b]):
            fault[b] = False
            actuator[b] = -1
            iso_s[b] = -1
            kind[b] = unknown
            over_count[b] = 0
            seeded[b] = False
            # (a declaration never announced clears unseen)
            if not ext or announced[b]:
                oi[b, 4] |= 2
            if ext:
                announced[b] = False
                multi[b] = False
                sens[b] = -1
                for h in range(H):
                    faults[h, b] = False
                # the kept innovations were the episode's (engine._decide)
                for k in range(Rc * p):
                    eps_hist[k, b] = 0.0
                for k in range(Rc):
                    eps_new[k, b] = False
        if ext and infault:
            pend_n[b] += 1
    for i in range(p):
        for b in range(B):
            if run[b]:
                r_prev[i, b] = r[i, b]
    for b in range(B):
        if alarm_any[b]:
            for k in range(p * S * 2):
                if sprt[k, b] == 0.0:
                    ev_n[k, b] = 0
                    for q in range(p):
                        ev_S[k * p + q, b] = 0.0

    # -- 5: MMST bank: every model's Kalman filter, the switching index, the active LQG
    rr_ = _iv(pi, I_BSEED_R)
    cc_ = _iv(pi, I_BSEED_C)
    vv_ = _fv(pf, pi, F_BSEED)
    for b in range(B):
        if valid[b] and not bank_seeded[b]:
            # the plant part of every model from C^+ y (``pack`` stores all of its entries);
            # the fault states keep their values (0 after a reset, the estimates after a resync)
            for k in range(rr_.size):
                X[rr_[k], b] = 0.0
            for k in range(rr_.size):
                X[rr_[k], b] += vv_[k] * yv[cc_[k], b]
            bank_seeded[b] = True
    _spmv_set(_iv(pi, I_BC_R), _iv(pi, I_BC_C), _fv(pf, pi, F_BC), _iv(pi, I_BC_F),
              _iv(pi, I_BC_E), X, e)
    for k in range(NE):
        i = k % m
        for b in range(B):
            e[k, b] = yv[i, b] - e[k, b] if valid[b] else 0.0
    _spmv_set(_iv(pi, I_BLINV_R), _iv(pi, I_BLINV_C), _fv(pf, pi, F_BLINV),
              _iv(pi, I_BLINV_F), _iv(pi, I_BLINV_E), e, w)
    logdet = _fv(pf, pi, F_LOGDET)
    decay = scal[S_DECAY]
    ma = scal[S_MA]
    mb = scal[S_MB]
    for i in range(nm):
        for b in range(B):
            acc1[b] = 0.0
        for k in range(i * m, (i + 1) * m):
            for b in range(B):
                acc1[b] += w[k, b] * w[k, b]
        for b in range(B):
            e2 = acc1[b] + logdet[i]
            if valid[b]:
                mem[i, b] = decay * mem[i, b] + (1.0 - decay) * e2
            J[i, b] = ma * e2 + mb * mem[i, b]
    act = _iv(pi, I_ACT)
    gave_up_k = _iv(pi, I_GAVEUP)
    reconf = dims[D_RECONF] != 0
    hyst = scal[S_HYST]
    dwell = dims[D_DWELL]
    sens_model = _iv(pi, I_SENSMODEL)
    is_pair = _iv(pi, I_ISPAIR)
    for b in range(B):
        cur = active[b]
        new_active[b] = cur
        if not (fault[b] or cur != 0):
            continue
        fa = fault[b]
        sensed = False
        own_any = False
        if ext:                     # sensor rows and pair rows have their own models
            sensed = fault[b] and sens[b] >= 0
            fa = fault[b] and not sensed and not multi[b]
            for i in range(nm):
                if (sensed and sens_model[i] == sens[b]) or (multi[b] and is_pair[i] != 0):
                    own_any = True
        ab = iso_s[b]               # ambiguous (-1): both surfaces' models compete
        gave_up = gave_up_k[kind[b]] != 0 and win_count[b] >= W
        pending = dims[D_SENS] != 0 and fault[b] and not announced[b]
        best = 0
        bv = np.inf
        vcur = np.inf
        cur_ok = False
        for i in range(nm):
            surf = act[i] >= 0 and act[i] <= 1
            al = (i == 0) and not fault[b]
            if fa and surf and (ab < 0 or act[i] == ab):
                al = True
            if fa:
                al = al and ((is_stuck[i] != 0) if gave_up else (is_stuck[i] == 0))
            if ext:
                if (sensed and sens_model[i] == sens[b]) or (multi[b] and is_pair[i] != 0):
                    al = True
                if not own_any:     # without a model of its own: nominal, or the surfaces'
                    if i == 0 and sensed:
                        al = True
                    if multi[b] and surf and is_stuck[i] == 0:
                        al = True
            if not reconf or pending:   # (a pending alert: the controller follows it)
                al = i == 0
            v = J[i, b] if al else np.inf
            if i == 0 or v < bv:
                best = i
                bv = v
            if i == cur:
                vcur = v
                cur_ok = al
        if not cur_ok or (bv + hyst < vcur and since[b] >= dwell):
            new_active[b] = best
    Xpost[:, :] = X
    _spmv(_iv(pi, I_BM_R), _iv(pi, I_BM_C), _fv(pf, pi, F_BM), e, Xpost)
    _spmv_set(_iv(pi, I_BG_R), _iv(pi, I_BG_C), _fv(pf, pi, F_BG), _iv(pi, I_BG_F),
              _iv(pi, I_BG_E), Xpost, U)
    bd = scal[S_BLEND]
    # 5b: the tracking laws (lqg "Tracking"; engine ``_track``): U holds G x_hat (negated below)
    trk_dK = _fv(pf, pi, F_TRKDK)
    n_pl = trk_dK.size // (4 * nm)      # plant states of a bank model (the observer's n may differ)
    trk_F = _fv(pf, pi, F_TRKF)
    trk_kz = _fv(pf, pi, F_TRKKZ)
    trk_st = _iv(pi, I_TRKSTATE)
    offs = _iv(pi, I_OFFS)
    tlim = scal[S_TRKLIM]
    two_pi = 2.0 * np.pi
    te = 4 + 4 * p
    for b in range(B):
        of[b, te] = 0.0
        if trk_mode[b] <= 0:
            continue
        mi = trk_mode[b] - 1
        xa = Xpost[offs[new_active[b]] + trk_st[mi], b]
        err = xa - trk_ref[b]
        heading = trk_mode[b] == 1
        if heading:
            err = err - two_pi * math.floor((err + np.pi) / two_pi)
            used = _clip(err, -tlim, tlim)
        else:
            used = err
        x_ref = xa - used
        for i in range(nm):
            o0 = offs[i]
            for j in range(2):
                acc = 0.0
                base = ((mi * nm + i) * 2 + j) * n_pl
                for c in range(n_pl):
                    acc += Xpost[o0 + c, b] * trk_dK[base + c]
                k2 = (mi * nm + i) * 2 + j
                # U is negated when read: U -= (-dK x + F x_ref - kz z)
                U[i * 2 + j, b] -= (-acc + trk_F[k2] * x_ref) - trk_kz[k2] * trk_z[b]
        of[b, te] = err
        # may integrate (the saturation test follows with the command)
        acc1[b] = used if abs(err) <= scal[S_TRKBAND] else np.nan
    for b in range(B):
        na_ = new_active[b]
        old = active[b]
        sw = na_ != old
        oi[b, 3] = old if sw else -1
        sat_ = False
        for j in range(2):
            u_raw = U[na_ * 2 + j, b] * -1.0
            if sw:
                blend[j, b] = (U[old * 2 + j, b] * -1.0 + blend[j, b]) - u_raw
            uw = u_raw + blend[j, b]
            if not (abs(uw) <= lim[j]):
                sat_ = True
            uj = _clip(uw, -lim[j], lim[j])
            of[b, j] = uj if valid[b] else u_prev[j, b]        # the command, u
            blend[j, b] *= bd
        if trk_mode[b] > 0 and valid[b] and not sat_ and acc1[b] == acc1[b]:
            trk_z[b] = trk_z[b] + scal[S_TS] * acc1[b]
        if sw:
            since[b] = 0
            oi[b, 4] |= 4
        active[b] = na_
        since[b] += 1

    # -- 6: authority (rows with a declared fault)
    amodel_k = _iv(pi, I_AMODEL)
    is_drift = _iv(pi, I_ISDRIFT)
    ss_gain = _fv(pf, pi, F_SSGAIN)
    fe = 2 + 3 * p
    for b in range(B):
        of[b, fe] = 0.0
        of[b, fe + 1] = 0.0
        if not fault[b]:
            continue
        am = amodel_k[active[b]]
        fi = fidx_k[am]
        has_f = fi >= 0
        fval = Xpost[fi, b] if has_f else 0.0
        aj = min(max(act[am], 0), 1)
        need = abs(fval)
        if is_drift[am] != 0:
            ri = min(max(fi, 0) + 1, NB - 1)
            need = abs(fval + Xpost[ri, b] * scal[S_HORIZON])
        if is_stuck[am] != 0:
            over = abs(ss_gain[am] * fval) > lim[1 - aj]
        else:
            over = need > lim[aj]
        if dims[D_PAIR] != 0 and is_pair[am] != 0:     # both surfaces: u_j = -f_j, each
            pfi = _iv(pi, I_PAIRFIDX)
            if abs(Xpost[pfi[0], b]) > lim[0] or abs(Xpost[pfi[1], b]) > lim[1]:
                over = True
            has_f = True
        over_count[b] = over_count[b] + 1 if (has_f and over) else 0
        if over_count[b] >= dims[D_PERSIST] and not unrec[b]:
            unrec[b] = True
            oi[b, 4] |= 8
        ac = active[b]
        fa_i = fidx_k[ac]
        aj = min(max(act[ac], 0), 1)
        if fa_i >= 0 and is_stuck[ac] == 0:
            of[b, fe + aj] = Xpost[fa_i, b]
        else:
            of[b, fe + aj] = f_inst[aj, b]
        if ext:
            if dims[D_PAIR] != 0 and is_pair[ac] != 0:     # both surfaces' estimated biases
                pfi = _iv(pi, I_PAIRFIDX)
                of[b, fe] = Xpost[pfi[0], b]
                of[b, fe + 1] = Xpost[pfi[1], b]
            if sens[b] >= 0:                               # no surface fault estimated
                of[b, fe] = 0.0
                of[b, fe + 1] = 0.0

    # -- 7: predictions for the next sample
    for i in range(nm):
        for j in range(2):
            for b in range(B):
                Ueff[i * 2 + j, b] = of[b, j]
    for q in range(add.size):
        i = add[q]
        ja = add_act[q]
        fi = fidx_k[i]
        for b in range(B):
            fa = Xpost[fi, b]
            pred_fa[q, b] = fa
            Ueff[i * 2 + ja, b] = _clip(of[b, ja] + fa, -lim[ja], lim[ja]) - fa
    _spmv_set(_iv(pi, I_BA_R), _iv(pi, I_BA_C), _fv(pf, pi, F_BA), _iv(pi, I_BA_F),
              _iv(pi, I_BA_E), Xpost, X)
    _spmv(_iv(pi, I_BBU_R), _iv(pi, I_BBU_C), _fv(pf, pi, F_BBU), Ueff, X)
    for k in range(2 * nm):
        for b in range(B):
            pred_ueff[k, b] = Ueff[k, b]
    Ad = _fm(pf, pi, F_AD, (n, n))
    Bd = _fm(pf, pi, F_BD, (n, 2))
    Lm = _fm(pf, pi, F_L, (n, m))
    for i in range(n):
        for b in range(B):
            acc1[b] = 0.0
            acc2[b] = 0.0
            acc3[b] = 0.0
        for j in range(n):
            c = Ad[i, j]
            for b in range(B):
                acc1[b] += xhat[j, b] * c
        for j in range(2):
            c = Bd[i, j]
            for b in range(B):
                acc2[b] += of[b, j] * c
        for j in range(m):
            c = Lm[i, j]
            for b in range(B):
                acc3[b] += innov[j, b] * c
        for b in range(B):
            xn[i, b] = acc1[b] + acc2[b] + acc3[b]
    if sch_on:      # the calm predictor less the FDI observer (schedule.predict), less the
        # observer's correction as applied: L_k innov in the time-varying start (below)
        Lk0 = _fm(pf, pi, F_STARTL, (NK, n, m))
        for b in range(B):
            if not valid[b]:
                continue
            tv = NK > 0 and run[b] and kal_k[b] < NK
            for i in range(n):
                a1 = 0.0
                a3 = 0.0
                for j in range(n):
                    a1 += sch_dc[j, b] * Ad[i, j]
                if tv:
                    for j in range(m):
                        a3 += innov[j, b] * Lk0[kal_k[b], i, j]
                else:
                    for j in range(m):
                        a3 += innov[j, b] * Lm[i, j]
                xm[i, b] = a1 + sch_gain[i, b] - a3
            for i in range(n):
                sch_dc[i, b] = xm[i, b]
    if NK > 0:      # the time-varying start's gain L_k (engine ``_predict``)
        Lk = _fm(pf, pi, F_STARTL, (NK, n, m))
        for b in range(B):
            k = kal_k[b]
            if run[b]:
                if k < NK:
                    for i in range(n):
                        a1 = 0.0
                        for j in range(n):
                            a1 += xhat[j, b] * Ad[i, j]
                        a2 = 0.0
                        for j in range(2):
                            a2 += of[b, j] * Bd[i, j]
                        acc = 0.0
                        for j in range(m):
                            acc += innov[j, b] * Lk[k, i, j]
                        xn[i, b] = a1 + a2 + acc
                    kal_k[b] = k + 1
    for b in range(B):
        if valid[b]:
            for i in range(n):
                xhat[i, b] = xn[i, b]
        else:
            seeded[b] = False
        u_prev[0, b] = of[b, 0]
        u_prev[1, b] = of[b, 1]
        for i in range(p):
            of[b, 2 + i] = r[i, b]
            of[b, 2 + p + i] = eta[i, b]
            of[b, 2 + 2 * p + i] = llr[i, b]
            of[b, 4 + 3 * p + i] = bnd[i, b]
            ob[b, 1 + i] = channels[i, b]
        oi[b, 2] = active[b]
        ob[b, 1 + p] = run[b]
        if not ext:
            oi[b, 0] = actuator[b]
            oi[b, 1] = kind[b]
            oi[b, 5] = -1
            ob[b, 0] = fault[b]
            ob[b, 2 + p] = iso_s[b] >= 0
            for h in range(H):
                ob[b, 3 + p + h] = actuator[b] == h
        else:   # a declaration waiting for the sensor/surface decision is not out yet
            shown = fault[b] and announced[b]
            hyp = actuator[b] if shown else -1
            oi[b, 0] = hyp if hyp < 2 else -1
            oi[b, 1] = kind[b] if shown else unknown
            oi[b, 5] = hyp - 2 if hyp >= 2 else -1
            ob[b, 0] = shown
            ob[b, 2 + p] = shown and iso_s[b] >= 0
            for h in range(H):
                ob[b, 3 + p + h] = faults[h, b] and shown


# ---------------------------------------------------------------------------------- flights
# Many closed-loop periods in one call, for ``ftc_service.evaluation.scenario.run_batch``. It
# lives here, with the step it calls, because numba's cache tracks the source file of each
# function only: a cached flight must be recompiled whenever the step changes.
@_jit
def _rows_copy(src, Bs, s0, dst, Bd, d0, nrows, base):
    """Rows ``s0..s0+nrows`` of the fields of a flat buffer of ``Bs`` rows (its first ``base``
    entries: a (base / Bs, Bs) block, batch fastest) to rows ``d0..`` of one of ``Bd`` rows."""
    for q in range(base // Bs):
        a = q * Bs + s0
        c = q * Bd + d0
        for b in range(nrows):
            dst[c + b] = src[a + b]


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _affine_rows(M, N, i, xT, uT, a1, a2, R):
    """Row i of ``M x + N u`` (= a1 + a2) for the first R rows of the transposed ``xT``
    (k, rows) and ``uT``, as its two sums ``a1[c] = sum_q xT[q, c] M[i, q]`` and ``a2[c] =
    sum_q uT[q, c] N[i, q]``, each in column order (:func:`fly`'s output and period maps: the
    order the per-period path's numpy products give, to the bit in ``tests/test_kernel``), one
    pass over the rows per term (vectorised)."""
    for c in range(R):
        a1[c] = 0.0
        a2[c] = 0.0
    for q in range(M.shape[1]):
        mq = M[i, q]
        for c in range(R):
            a1[c] += xT[q, c] * mq
    for q in range(N.shape[1]):
        nq = N[i, q]
        for c in range(R):
            a2[c] += uT[q, c] * nq


@_jit
def fly(pf, pi, sf, si, sb, AdN, BdN, EdN, Cp, Dp, gain, bias, fixed, hold, lim, x, delta,
        noise, std_v, std_d, k0, T, onset, window_steps, Cb, first_det, fa, ndet, kind_final,
        act_final, act_decl, kind_decl, window_end, ise_phi, ise_beta, sat, unrec, det_rows,
        det_t, counts, pic, cf, ci, cb, Bc, nout):
    """Fly ``noise.shape[0]`` periods of ``run_batch`` from period ``k0``: plant, noise, the
    core step and the per-row bookkeeping, in one call.

    ``run_batch`` hands over a stretch of periods where every surface of every row keeps one
    static command-to-deflection map, given by ``aerosonde.surfaces``' own coefficients
    (``gain``, ``bias``, ``fixed``, ``hold``: deflection = hold for a frozen or floating surface,
    else clip(gain u + bias)) and no rate limit acts. Over such a period the exact ZOH period
    map of the plant is ``x+ = AdN x + BdN delta + EdN d`` (``aerosonde.plant``) and the output
    ``y = C x + D delta + v``. ``noise`` (K, B (m + ne)) holds ``run_batch``'s standard normals
    in its per-period order (sensor noise, then disturbance), scaled here by ``std_v``,
    ``std_d``, so the result is the per-period path's, to rounding.

    Row chunks: the rows are flown ``Bc`` at a time, each chunk through all K periods before
    the next (the rows are independent). A chunk's state is gathered from the flat buffers
    ``sf``, ``si``, ``sb`` of the B rows into ``cf``, ``ci``, ``cb`` (laid out for ``Bc`` rows,
    :func:`chunk_buffers`; ``pic`` a copy of ``pi`` whose state offsets are rewritten for the
    chunk's rows; ``nout`` the step's output widths), stepped there by :func:`step` itself
    (the one implementation of the step) and scattered back, so its state stays in the caches
    over the K periods, where a step of all B rows each period streams the whole state.

    ``x`` (B, n), ``delta`` (B, 2) the plant state and held deflection, updated in place, as
    are ``run_batch``'s per-row summaries; detections after onset are logged to ``det_rows`` /
    ``det_t`` from ``counts[0]`` (room for one per row and period: K B entries). Returns K.
    """
    B = x.shape[0]
    n = x.shape[1]
    m = Cp.shape[0]
    ne = EdN.shape[1]
    K = noise.shape[0]
    if det_rows.shape[0] - counts[0] < K * B:
        raise ValueError("fly: the detection log needs room for K * B entries")
    so = _iv(pi, I_STATE)
    s0 = pi[NF + 1 + I_STATE]          # the state offsets' place in pi (pic the same)
    nfld = so.size - 3
    base = B * m
    # the chunk's plant state transposed, (n, Bc) and (2, Bc), rows innermost: the output and
    # period maps below are passes over the chunk's rows (vectorised), each entry summed in
    # the order of :func:`_affine_rows` (the same bits); scattered back to x, delta after
    xT = np.empty((n, Bc))
    xnT = np.empty((n, Bc))
    dT = np.empty((2, Bc))
    dd = np.empty((ne, Bc))
    a1 = np.empty(Bc)
    a2 = np.empty(Bc)
    for r0 in range(0, B, Bc):
        R = min(Bc, B - r0)
        for i in range(so.size):       # every offset is B times a field size: now R times
            pic[s0 + i] = so[i] // B * R
        _rows_copy(sf, B, r0, cf, R, 0, R, so[nfld])
        _rows_copy(si, B, r0, ci, R, 0, R, so[nfld + 1])
        _rows_copy(sb, B, r0, cb, R, 0, R, so[nfld + 2])
        y = np.empty((R, m))
        ua_none = np.full((R, 2), np.nan)
        of = np.empty((R, nout[0]))
        oi = np.empty((R, nout[1]), np.int64)
        ob = np.empty((R, nout[2]), np.bool_)
        for c in range(R):
            for q in range(n):
                xT[q, c] = x[r0 + c, q]
            for q in range(2):
                dT[q, c] = delta[r0 + c, q]
        for j in range(K):
            kk = k0 + j
            t = kk * T
            # y = C x + D delta + v
            for i in range(m):
                _affine_rows(Cp, Dp, i, xT, dT, a1, a2, R)
                sv = std_v[i]
                for c in range(R):
                    y[c, i] = (a1[c] + a2[c]) + noise[j, (r0 + c) * m + i] * sv
            step(pf, pic, cf, ci, cb, y, ua_none, of, oi, ob)
            for c in range(R):
                b = r0 + c
                ev = oi[c, 4]
                if ev & 1:
                    ndet[b] += 1
                    if t <= onset[b]:
                        fa[b] += 1
                    else:
                        if first_det[b] != first_det[b]:
                            first_det[b] = t
                            act_decl[b] = oi[c, 0]
                            kind_decl[b] = oi[c, 1]
                            window_end[b] = kk + window_steps
                        det_rows[counts[0]] = b
                        det_t[counts[0]] = t
                        counts[0] += 1
                if window_end[b] >= kk and ob[c, 0]:
                    kind_final[b] = oi[c, 1]
                    act_final[b] = oi[c, 0]
                if ev & 8:
                    unrec[b] = True
                if t >= onset[b]:
                    v = xT[3, c] * xT[3, c]
                    ise_phi[b] += v * T
                    beta = 0.0
                    for q in range(n):
                        beta += xT[q, c] * Cb[0, q]
                    ise_beta[b] += (beta * beta) * T
                # the period's static surface map
                for s in range(2):
                    if fixed[b, s]:
                        v = hold[b, s]
                    else:
                        v = of[c, s] * gain[b, s] + bias[b, s]
                        if v < -lim[s]:
                            v = -lim[s]
                        elif v > lim[s]:
                            v = lim[s]
                    dT[s, c] = v
                    if abs(v) >= lim[s] - 1e-9:
                        sat[b, s] += 1.0
            # ... then the exact ZOH period map (dT holds the deflections just set)
            for q in range(ne):
                sd = std_d[q]
                for c in range(R):
                    dd[q, c] = noise[j, base + (r0 + c) * ne + q] * sd
            for i in range(n):
                _affine_rows(AdN, BdN, i, xT, dT, a1, a2, R)
                for c in range(R):
                    xnT[i, c] = a1[c] + a2[c]
                for c in range(R):
                    a1[c] = 0.0
                for q in range(ne):
                    eq = EdN[i, q]
                    for c in range(R):
                        a1[c] += dd[q, c] * eq
                for c in range(R):
                    xnT[i, c] += a1[c]
            for i in range(n):
                for c in range(R):
                    xT[i, c] = xnT[i, c]
        for c in range(R):
            for q in range(n):
                x[r0 + c, q] = xT[q, c]
            for q in range(2):
                delta[r0 + c, q] = dT[q, c]
        _rows_copy(cf, R, 0, sf, B, r0, R, so[nfld] // B * R)
        _rows_copy(ci, R, 0, si, B, r0, R, so[nfld + 1] // B * R)
        _rows_copy(cb, R, 0, sb, B, r0, R, so[nfld + 2] // B * R)
    for i in range(so.size):
        pic[s0 + i] = so[i]
    return K


def chunk_buffers(offsets: np.ndarray, dims: StateDims, B: int, Bc: int
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Flat (float, int, bool) buffers for a chunk of ``Bc`` of the ``B`` rows of a state
    whose offsets are ``offsets`` (``CoreState.buffers[3]``): the fields, then the step's
    scratch (:func:`work_sizes`), as :func:`fly` lays a chunk out."""
    bases = np.asarray(offsets[-3:], np.int64) // B * Bc
    work = work_sizes(dims, Bc)
    return (np.zeros(int(bases[0]) + work[0]), np.zeros(int(bases[1]) + work[1], np.int64),
            np.zeros(int(bases[2]) + work[2], np.bool_))


def fly_signature():
    """The one argument signature ``fly`` is compiled for."""
    from numba import types
    f1, i1, b1 = types.float64[::1], types.int64[::1], types.boolean[::1]
    f2, b2 = types.float64[:, ::1], types.boolean[:, ::1]
    return (f1, i1, f1, i1, b1, f2, f2, f2, f2, f2, f2, f2, b2, f2, f1, f2, f2, f2, f1, f1,
            types.int64, types.float64, f1, types.int64, f2,
            f1, i1, i1, i1, i1, i1, i1, i1, f1, f1, f2, b1, i1, f1, i1,
            i1, f1, i1, b1, types.int64, i1)
