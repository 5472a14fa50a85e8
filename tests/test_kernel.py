"""The compiled kernel (``ftc_service.core.kernel``) against the numpy reference (``engine``).

Closed-loop flights of the real plant (``scenario.vehicle``) with one row per fault kind on each
surface and one without a fault, at 100, 250 and 1000 Hz, with missing samples (``valid``
False, or a non-finite value), lost commands (the plant holds the previous one) reported by the
vehicle for some rows (``u_applied`` / ``applied_valid``), a resync (``Core.resync``: the
estimators only, declared faults kept) and a reset of some rows and of all rows in mid-flight,
the nominal-only baseline (``reconfigure=False``) and a batch of one (the service's shape).
Two properties:

* **one step** -- from the same state (the reference's, copied into the kernel's before every
  step), both produce the same result and the same next state: every decision (events, fault,
  surface, kind, controller, switches, channels, tested) identical, every number within
  1e-12 (|a - b| <= 1e-12 (1 + |a|));
* **free flight** -- each core on its own state for the whole flight: the same decisions at
  every step, the numbers within 1e-8 of each signal's largest magnitude. Rounding differs
  between the two (BLAS against loops, another summation order) and the slowest estimators
  amplify it: at 1 kHz the drift-rate state of a drift model (a difference of fault estimates
  1 ms apart) carries ~1e-10 of relative difference after 4 s, so the per-step property is the
  one held to 1e-12.

Also: the choice of implementation (``FTC_KERNEL``), the fallback to numpy without numba or
when compilation fails (subprocesses), no compilation after start-up, a read-only install.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import numpy as np
import pytest

import config
from ftc_service.core import (
    EVENT_CLEARED,
    EVENT_DETECTED,
    EVENT_SWITCHED,
    EVENT_UNRECOVERABLE,
    KINDS,
    Core,
    backend,
)
from ftc_service.core.design import design
from ftc_service.core.state import FIELDS, CoreState, StateAttributes
from ftc_service.evaluation.scenario import fault_rows, parse_scenario, vehicle
from harness import ROOT

RATES = (100.0, 250.0, 1000.0)
SPECS = [None] + [f"{s}:{k}" for s in ("aileron", "rudder") for k in (
    "abrupt@1:magnitude=0.3", "incipient@1:rate=0.2",
    "intermittent@1:amplitude=0.2,period=0.6,width=0.25", "stuck@1", "float@1",
    "loss@1:factor=0.3")]
DECISIONS = ("fault", "actuator", "isolated", "kind", "channels", "controller", "switched_from",
             "events", "tested", "sensor", "faults")
# sensor faults and a second surface fault (issue 14: ``[isolation] sensors``, ``second_fault``,
# the pair and sensor bank models), in the kernel as in the reference
EXTENDED = {"isolation": {"sensors": True, "second_fault": True},
            "mmst": {"models": list(config.MODEL_NAMES)}}
EXT_SPECS = SPECS + [
    "p:bias@1:magnitude=0.05", "p:drift@1:rate=0.05", "p:stuck@1", "r:bias@1:magnitude=0.05",
    "phi:bias@1:magnitude=0.05", "phi:drift@1:rate=0.05", "beta:bias@1:magnitude=0.05",
    "psi:stuck@1", "aileron:abrupt@0.8:magnitude=0.1 + rudder:abrupt@1.4:magnitude=0.1",
    "rudder:abrupt@0.8:magnitude=0.1 + aileron:abrupt@1.4:magnitude=0.1",
    "aileron:abrupt@1:magnitude=0.1 + rudder:abrupt@1:magnitude=0.1",
    "p:bias@0.8:magnitude=0.05 + aileron:abrupt@1.4:magnitude=0.1",
    "aileron:abrupt@0.8:magnitude=0.1 + rudder:stuck@1.4"]
NUMBERS = ("u", "residual", "innovation", "sprt", "fault_estimate", "bound", "tracking_error")
SECONDS = 4.0


def _kernel_loaded() -> bool:
    st = backend.load()
    assert st.backend == "numba", (
        f"the compiled kernel did not load in the test process: {st.line} (numba is a "
        f"dependency; FTC_KERNEL={os.environ.get('FTC_KERNEL')!r})")
    return True


def _setpoints(k: int, steps: int, B: int, cores) -> None:
    """The setpoints of ``flight`` (``Core.set_setpoint``, lqg "Tracking"): from 10 % of the
    flight rows 1, 5, ... track a 30 deg heading, rows 2, 6, ... a 20 deg roll; at 50 % the
    headings step across the +-pi wrap (3.0 rad from ~0: the error is limited and wrapped) and
    the rolls reverse; at 70 % rows 2, 10, ... return to regulation. Rows 0, 3, 4, 7 ...
    regulate throughout."""
    rows = np.arange(B)
    for c in cores:
        if k == int(0.1 * steps):
            c.set_setpoint("heading", np.radians(30.0), rows % 4 == 1)
            c.set_setpoint("roll", np.radians(20.0), rows % 4 == 2)
        if k == int(0.5 * steps):
            c.set_setpoint("heading", 3.0, rows % 4 == 1)
            c.set_setpoint("roll", np.radians(-20.0), rows % 4 == 2)
        if k == int(0.7 * steps):
            c.set_setpoint(None, 0.0, rows % 8 == 2)


def _assert_same_step(k, ra, rb, ref, ker) -> None:
    """Step k of the reference (result ra, core ref) and the kernel (rb, ker) agree: decisions
    exactly, numbers and every state field to 1e-12."""
    for f in DECISIONS:
        assert np.array_equal(getattr(ra, f), getattr(rb, f)), \
            (f, k, getattr(ra, f), getattr(rb, f))
    for f in NUMBERS:
        assert _close(getattr(ra, f), getattr(rb, f), 1e-12), \
            (f, k, getattr(ra, f), getattr(rb, f))
    for name in FIELDS:
        a, b = getattr(ref.state, name), getattr(ker.state, name)
        if name == "cand_num" or (name == "glr_num" and ref.design.glr_hp is not None):
            # each entry a sum of up to R p products (einsum against a loop: another order),
            # terms as large as the row's largest entry: 1e-12 of that scale (so are the
            # GLR's sums psi' eta over its candidates; with [sprt] glr_highpass_s at 1 kHz they
            # reach 4e5 and a cancelling entry is 1e-11 apart, the innovations' last bits)
            scale = 1.0 + np.abs(a).reshape(a.shape[0], -1).max(axis=1)
            assert np.all(np.abs(a - b).reshape(a.shape[0], -1).max(axis=1)
                          <= 1e-12 * scale), (name, k)
        elif name == "cus":
            # sums of a' rho, rho = r - Z r_prev a difference of residuals up to ~1e3 (the
            # 1 kHz channels): 1e-12 of the terms' scale |a| |r|
            sec_a = getattr(ref, "_sec_a", np.zeros(1))
            scale = 1.0 + np.abs(sec_a).max() * np.abs(ref.state.r_prev).max(axis=1)
            assert np.all(np.abs(a - b).max(axis=1) <= 1e-12 * scale), (name, k)
        elif a.dtype.kind == "f":
            assert _close(a, b, 1e-12), (name, k)
        else:
            assert np.array_equal(a, b), (name, k, a, b)


def flight(rate: float, batch_specs=SPECS, reconfigure=True, synced=True, seconds=SECONDS,
           seed=3, quantised=False, cfg=None, ones: list | None = None, air: float = 1.0):
    """Fly the reference core in closed loop; step the kernel core beside it on the same data,
    with setpoints tracked in some rows (``_setpoints``).

    Yields ``(k, ref_result, kernel_result, ref_core, kernel_core)`` after every step.
    ``synced``: the kernel core starts each step from the reference's state. ``quantised``: the
    reports come in whole µs of SERVO_OUTPUT_RAW and both cores are told that resolution.
    ``ones`` (with ``synced``): a kernel core of batch 1 per row (the kernel's batch-1 copy)
    steps that row from the same state too; ``ones`` holds ``(result, core)`` of each row for
    the step just yielded. ``air`` scales the plant's disturbance (the design's psd x air).
    """
    d = design(config.load() if cfg is None else cfg, rate)
    fr = fault_rows([parse_scenario(s) if s else None for s in batch_specs])
    sensors = fr.sensor_faults()             # faulty readings (sensor SPECs), None without
    B = len(batch_specs)
    veh = vehicle(d, fr)
    lim = d.model.limit_rad
    res = lim / 500.0 if quantised else 0.0
    ref = Core(d, B, reconfigure=reconfigure, backend="numpy", applied_resolution_rad=res)
    ker = Core(d, B, reconfigure=reconfigure, applied_resolution_rad=res)
    assert ref.backend == "numpy" and ker.backend == "numba"
    singles = [] if ones is None else [
        Core(d, 1, reconfigure=reconfigure, applied_resolution_rad=res) for _ in range(B)]
    rng = np.random.default_rng(seed)
    std_v = np.asarray(d.cfg.sensor_noise.std, float)
    std_d = np.sqrt(np.asarray(d.cfg.disturbance.psd, float) * rate * air)
    steps = int(round(seconds * rate))
    flown = np.zeros((B, 2))                 # the command the plant holds
    report = None
    for k in range(steps):
        if k == int(0.45 * steps):
            rows = np.arange(B) % 3 == 1
            ref.reset(rows)
            ker.reset(rows)
        if k == int(0.6 * steps):              # a resync (estimators only) of other rows
            rows = np.arange(B) % 3 == 2
            ref.resync(rows)
            ker.resync(rows)
        if k == int(0.7 * steps):
            ref.resync()
            ker.resync()
        if k == int(0.8 * steps):
            ref.reset()
            ker.reset()
        _setpoints(k, steps, B, (ref, ker))
        y = veh.output() + rng.standard_normal((B, d.model.m)) * std_v
        if sensors is not None:
            y = sensors.apply(k / rate, y)
        valid = rng.random(B) > 0.03
        if k % 97 == 5:
            y[k % B, 2] = np.nan                       # a non-finite value: a missing sample
        if synced:
            assert ker.state is not None and ref.state is not None
            ker.state.load(ref.state)
            for b, one in enumerate(singles):
                one.state.load(_row_state(ref.state, b))
        if report is None:
            ra = ref.step(y, valid)
            rb = ker.step(y, valid)
        else:
            ra = ref.step(y, valid, u_applied=report[0], applied_valid=report[1])
            rb = ker.step(y, valid, u_applied=report[0], applied_valid=report[1])
        if singles:
            assert ones is not None and synced
            ones.clear()
            for b, one in enumerate(singles):
                rows = slice(b, b + 1)
                ones.append((one.step(y[rows], valid[rows]) if report is None else
                             one.step(y[rows], valid[rows], u_applied=report[0][rows],
                                      applied_valid=report[1][rows]), one))
        yield k, ra, rb, ref, ker
        lost = rng.random(B) < 0.1                 # the command of this sample does not arrive
        flown = np.where(lost[:, None], flown, ra.u)
        rep = np.floor(500.0 * flown / lim + 0.5) / 500.0 * lim if quantised else flown.copy()
        report = (rep, rng.random(B) < 0.7) if k % 5 else None
        veh.advance(k, flown, rng.standard_normal((B, 2)) * std_d)


def _row_state(state: CoreState, b: int) -> CoreState:
    """Row b of ``state`` as a state of batch 1 (separate arrays)."""
    return CoreState(**{name: np.array(getattr(state, name)[b:b + 1]) for name in FIELDS})


def _close(a, b, tol):
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    return float(np.max(np.abs(a - b) / (1.0 + np.abs(a)), initial=0.0)) <= tol


@pytest.mark.parametrize("rate,quantised", [(r, False) for r in RATES] + [(100.0, True)])
def test_one_step_agrees_with_reference(rate, quantised):
    """Every step of a flight with every fault kind on both surfaces, from the same state
    (and with reports in whole µs, the cores told their resolution)."""
    _kernel_loaded()
    seen = 0
    untested = 0
    for k, ra, rb, ref, ker in flight(rate, quantised=quantised):
        _assert_same_step(k, ra, rb, ref, ker)
        seen |= int(np.bitwise_or.reduce(ra.events))
        untested += int((~ra.tested).sum())
    assert seen == EVENT_DETECTED | EVENT_CLEARED | EVENT_SWITCHED | EVENT_UNRECOVERABLE, seen
    assert untested > 0


# the Kalman residual on the model augmented with one shaping-filter state (core.observer
# kalman_design, augment_gusts: the observer has n + 1 states; the JSBSim airframes' default)
# with the steady gain from the first sample (kalman_start = "steady", the option beside the
# default exact start, which test_kalman_start_step_agrees_with_reference flies: with it these
# flights clear nothing)
KALMAN: dict[str, dict] = {
    "observer": {"residual": "kalman", "kalman_start": "steady"},
    "disturbance": {"bandwidth_rad_s": [0.0, 5.0]},
    "robust": {"uncertainty": 0.0, "bound_gain": 0.0,
               "process_psd": [0.0, 0.0, 0.0, 1e-4, 1e-5]}}


def test_kalman_residual_step_agrees_with_reference():
    """The Kalman residual (an observer with turbulence states) steps as the reference: every
    step of the fault flight, from the same state, to 1e-12."""
    _kernel_loaded()
    cfg = config.load_dict(KALMAN)
    seen = 0
    for k, ra, rb, ref, ker in flight(100.0, cfg=cfg):
        assert ref.design.obs_A_d.shape[0] == ref.design.model.n + 1
        _assert_same_step(k, ra, rb, ref, ker)
        seen |= int(np.bitwise_or.reduce(ra.events))
    assert seen & EVENT_DETECTED and seen & EVENT_CLEARED, seen


@pytest.mark.parametrize("rate,margin,extra", [(100.0, [1.0], [0.0]), (1000.0, [1.0], [0.0]),
                                               (100.0, [1.0, 1.1, 1.3, 1.0, 1.05], [0.0]),
                                               (100.0, [1.0], [0.0, 6.0]),
                                               (250.0, [1.0], [3.0, 0.0, 0.5, 8.0])])
def test_kalman_residual_step_glr_agrees_with_reference(rate, margin, extra):
    """The step GLR beside the SPRT on the Kalman residual (``[sprt] glr_window_s``; at 1 kHz
    a candidate every 3 samples; with and without ``innovation_margin``; one threshold, one
    per surface or one per signature, ``glr_extra_nats``) steps as the reference, to 1e-12,
    and raises alarms."""
    _kernel_loaded()
    cfg = config.load_dict({**KALMAN, "sprt": {"glr_window_s": 0.3, "glr_nats": 12.0,
                                               "innovation_margin": margin,
                                               "glr_extra_nats": extra}})
    seen = 0
    glr_alone = 0
    for k, ra, rb, ref, ker in flight(rate, cfg=cfg, seconds=SECONDS if rate < 500 else 2.0):
        assert ref.design.glr_psi is not None and ker.backend == "numba"
        _assert_same_step(k, ra, rb, ref, ker)
        seen |= int(np.bitwise_or.reduce(ra.events))
        glr_alone += int((ref._glr_alarm & ~(ra.sprt >= ref.design.sprt.upper).any(axis=1)).sum())
    assert seen & EVENT_DETECTED and seen & EVENT_CLEARED, seen
    assert glr_alone > 0


@pytest.mark.parametrize("rate,hp", [(100.0, [0.0, 0.0, 0.5, 0.0, 0.0]),
                                     (1000.0, [0.3, 2.0, 0.5, 0.0, 1.0])])
def test_kalman_glr_highpass_step_agrees_with_reference(rate, hp):
    """The GLR's input less its slow mean (``[sprt] glr_highpass_s``, ``design.glr_highpass``;
    the mean state ``glr_mean``) steps as the reference, to 1e-12, the mean nonzero, with
    GLR alarms."""
    _kernel_loaded()
    cfg = config.load_dict({**KALMAN, "sprt": {"glr_window_s": 0.3, "glr_nats": 12.0,
                                               "glr_highpass_s": hp}})
    glr_alone = 0
    mean = 0.0
    for k, ra, rb, ref, ker in flight(rate, cfg=cfg, seconds=SECONDS if rate < 500 else 2.0):
        assert ref.design.glr_hp is not None and ker.backend == "numba"
        assert not ker.kernel_refused
        _assert_same_step(k, ra, rb, ref, ker)
        glr_alone += int((ref._glr_alarm & ~(ra.sprt >= ref.design.sprt.upper).any(axis=1)).sum())
        mean = max(mean, float(np.max(np.abs(ref.glr_mean))))
    assert glr_alone > 0 and mean > 0.0


# the turbulence schedule (``[disturbance] schedule``, core.schedule): the rough design with
# moment gusts, its calm predictor; flown in calm air so the calm test arms and declares
SCHEDULE = {**KALMAN, "model": {"E": [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 0.0],
                                      [0.0, 0.0]]},
            "disturbance": {"bandwidth_rad_s": [0.0, 5.0], "schedule": True,
                            "schedule_level_hold_s": 0.3, "schedule_enter_nats": 20.0,
                            "presets": {"default": {"psd": [0.05, 0.05]}}}}


@pytest.mark.parametrize("rate,glr,start", [(100.0, False, "steady"), (100.0, True, "steady"),
                                            (1000.0, False, "steady"), (100.0, True, "exact")])
def test_schedule_step_agrees_with_reference(rate, glr, start):
    """The turbulence schedule (the calm predictor from its start-up tables, the arming ratio,
    the level gate, the calm SPRT and its windows, the surface its declarations name) steps as
    the reference, to 1e-12, with and without the step GLR, and with the FDI observer's
    time-varying start (``[observer] kalman_start = "exact"``: the calm predictor's difference
    from it takes off the start's gain L_k); the calm test arms and declares alone, a bank and
    a reset disarm it."""
    _kernel_loaded()
    sprt_keys = {"glr_window_s": 0.3, "glr_nats": 12.0} if glr else {}
    cfg = config.load_dict({**SCHEDULE, "sprt": sprt_keys,
                            "observer": {**SCHEDULE.get("observer", {}), "kalman_start": start}})
    armed = 0
    alone = 0
    for k, ra, rb, ref, ker in flight(rate, cfg=cfg, seconds=SECONDS if rate < 500 else 2.0,
                                      air=0.0):
        assert ref.design.schedule is not None and ker.backend == "numba"
        assert (ref.design.start_L is not None) == (start == "exact")
        _assert_same_step(k, ra, rb, ref, ker)
        armed += int(ref.schedule_armed.sum())
        alone += int((ref._sch_only & ((ra.events & EVENT_DETECTED) > 0)).sum())
    assert armed > 0 and alone > 0, (armed, alone)


@pytest.mark.parametrize("rate,shapes,nats", [(100.0, ["step"], 0.0),
                                               (1000.0, ["step", "ramp"], 2.0)])
def test_kalman_glr_bias_gate_step_agrees_with_reference(rate, shapes, nats):
    """The GLR's onset gate (``[sprt] glr_bias_shapes``, ``design.glr_bias``; the sums along
    each signature's steady direction ``glr_bsum``) steps as the reference, to 1e-12, the sums
    nonzero, with GLR alarms and candidates the gate holds back."""
    _kernel_loaded()
    cfg = config.load_dict({**KALMAN, "sprt": {"glr_window_s": 0.3, "glr_nats": 12.0,
                                               "glr_bias_shapes": shapes,
                                               "glr_bias_nats": nats}})
    glr_alone = 0
    held = 0
    bsum = 0.0
    for k, ra, rb, ref, ker in flight(rate, cfg=cfg, seconds=SECONDS if rate < 500 else 2.0):
        d = ref.design
        assert d.glr_bias is not None and ker.backend == "numba"
        assert not ker.kernel_refused
        _assert_same_step(k, ra, rb, ref, ker)
        glr_alone += int((ref._glr_alarm & ~(ra.sprt >= d.sprt.upper).any(axis=1)).sum())
        bsum = max(bsum, float(np.max(np.abs(ref.glr_bsum))))
        # live candidates whose GLR beats the threshold and not the bias by glr_bias_nats
        a = np.clip(ref.glr_age - 1, 0, d.glr_den.shape[0] - 1)
        live = ref.glr_age > 0
        lam = 0.5 * ref.glr_num ** 2 / d.glr_den[a]
        lam_b = 0.5 * ref.glr_bsum ** 2 / (a + 1.0)[..., None]
        held += int((live[..., None] & (lam > d.glr_nats) & ~(lam - lam_b > nats)).sum())
    assert glr_alone > 0 and bsum > 0.0 and held > 0


@pytest.mark.parametrize("rate,kb,kb_glr", [(100.0, 0.1, 0.0), (100.0, 0.1, 0.05),
                                            (1000.0, 0.05, 0.05)])
def test_kalman_bound_step_agrees_with_reference(rate, kb, kb_glr):
    """The model-error bound through the predictor's error dynamics (``[robust] kalman_bound``,
    ``robust.make_predictor_params``) on the SPRT, and its allowance in the GLR's numerator
    (``kalman_bound_glr``), step as the reference, to 1e-12, with a nonzero bound."""
    _kernel_loaded()
    robust = {"uncertainty": 0.0, "bound_gain": 0.0, "process_psd": [0.0, 0.0, 0.0, 1e-4, 1e-5],
              "kalman_bound": kb, "kalman_bound_glr": kb_glr}
    cfg = config.load_dict({**KALMAN, "robust": robust,
                            "sprt": {"glr_window_s": 0.3, "glr_nats": 12.0}})
    seen = 0
    bound = 0.0
    for k, ra, rb, ref, ker in flight(rate, cfg=cfg, seconds=SECONDS if rate < 500 else 2.0):
        assert ref.design.bound.F is not None and ker.backend == "numba"
        _assert_same_step(k, ra, rb, ref, ker)
        seen |= int(np.bitwise_or.reduce(ra.events))
        bound = max(bound, float(np.max(ra.bound)))
    assert seen & EVENT_DETECTED and seen & EVENT_CLEARED, seen
    assert bound > 0.0


def test_kalman_rate_gust_step_glr_agrees_with_reference():
    """A rate gust in the turbulence model (``[disturbance] highpass_rad_s``: two shaping
    states, ``observer.augment_gusts``; the JSBSim airframes' roll and yaw gusts) with the GLR:
    the kernel steps as the reference, to 1e-12 (a design change only: the kernel takes the
    observer's matrices whatever their size)."""
    _kernel_loaded()
    cfg = config.load_dict({**KALMAN, "disturbance": {"bandwidth_rad_s": [0.0, 5.0],
                                                      "highpass_rad_s": [0.0, 0.5]},
                            "sprt": {"glr_window_s": 0.3, "glr_nats": 12.0}})
    seen = 0
    for k, ra, rb, ref, ker in flight(100.0, cfg=cfg):
        assert ref.design.obs_A_d.shape[0] == ref.design.model.n + 2
        assert ker.backend == "numba" and not ker.kernel_refused
        _assert_same_step(k, ra, rb, ref, ker)
        seen |= int(np.bitwise_or.reduce(ra.events))
    assert seen & EVENT_DETECTED and seen & EVENT_CLEARED, seen


@pytest.mark.parametrize("rate", [100.0, 1000.0])
def test_kalman_start_step_agrees_with_reference(rate):
    """The Kalman residual's time-varying start (``[observer] kalman_start = "exact"``,
    ``observer.kalman_start``: L_k and S_k^-1/2 for the first samples after every seed) with
    the bound (and at 100 Hz the GLR) steps as the reference, to 1e-12; the flight's gaps
    re-seed rows often, so rows run the start's table at many steps. (At 1 kHz the GLR's
    sums of psi' eta over 300 samples of a 0.3 rad step's innovations differ by their
    rounding, up to ~3e-12 of 1 + |entry| in this flight: its window is off there; the
    innovations it reads are held to 1e-12.)"""
    _kernel_loaded()
    robust = {"uncertainty": 0.0, "bound_gain": 0.0, "process_psd": [0.0, 0.0, 0.0, 1e-4, 1e-5],
              "kalman_bound": 0.1}
    cfg = config.load_dict({**KALMAN, "observer": {"residual": "kalman", "kalman_start": "exact"},
                            "robust": robust,
                            "sprt": {"glr_window_s": 0.3 if rate < 500 else 0.0,
                                     "glr_nats": 12.0}})
    seen = 0
    started = 0
    for k, ra, rb, ref, ker in flight(rate, cfg=cfg, seconds=SECONDS if rate < 500 else 2.0):
        assert ref.design.start_L is not None and ker.backend == "numba"
        assert (ref.design.glr_psi is not None) == (rate < 500)
        N = ref.design.start_L.shape[0]
        started += int((ra.tested & (ref.state.kal_k <= N) & (ref.state.kal_k > 0)).sum())
        _assert_same_step(k, ra, rb, ref, ker)
        seen |= int(np.bitwise_or.reduce(ra.events))
    assert seen & EVENT_DETECTED, seen
    assert started > 0


def _ext_seen(ra, seen: dict) -> None:
    """Tally what the extensions decided in a step (so a test knows they ran)."""
    det = (ra.events & EVENT_DETECTED) > 0
    seen["sensor"] |= set(ra.sensor[det & (ra.sensor >= 0)].tolist())
    seen["pair"] += int((ra.faults[:, :2].all(axis=1) & det).sum())


# the second-surface watch on the Kalman residual: its direction allows for the first
# surface's step signature and it starts ``second_settle_s`` after the isolation
PAIR_SPECS = SPECS + [
    "aileron:abrupt@0.8:magnitude=0.1 + rudder:abrupt@1.4:magnitude=0.1",
    "rudder:abrupt@0.8:magnitude=0.1 + aileron:abrupt@1.4:magnitude=0.1",
    "aileron:abrupt@1:magnitude=0.1 + rudder:abrupt@1:magnitude=0.1",
    "aileron:abrupt@0.8:magnitude=0.3 + rudder:stuck@1.4"]


@pytest.mark.parametrize("rate,settle", [(100.0, 0.1), (250.0, 0.0), (250.0, 0.05)])
def test_kalman_second_fault_step_agrees_with_reference(rate, settle):
    """The second-surface watch on the Kalman residual (``[isolation] second_fault``,
    ``second_settle_s``; pairs one after the other either way and together, beside every
    surface fault kind): every step, from the same state, as the reference, to 1e-12, and a
    pair declared."""
    _kernel_loaded()
    cfg = config.load_dict({**KALMAN, "isolation": {"second_fault": True,
                                                    "second_settle_s": settle}})
    seen: dict = {"sensor": set(), "pair": 0}
    for k, ra, rb, ref, ker in flight(rate, batch_specs=PAIR_SPECS, cfg=cfg):
        assert ker.backend == "numba" and not ker.kernel_refused
        assert ref._sec_settle == round(settle * rate)
        _assert_same_step(k, ra, rb, ref, ker)
        _ext_seen(ra, seen)
    assert seen["pair"] >= 1, seen


@pytest.mark.parametrize("rate,seed", [(100.0, 3), (100.0, 11), (250.0, 3), (250.0, 11),
                                       (1000.0, 3)])
def test_extensions_step_agrees_with_reference(rate, seed):
    """Sensor faults (bias, drift, stuck of several readings), pairs of surface faults (one
    after the other either way, simultaneous) and a sensor then a surface, beside every surface
    fault kind and a fault-free row: every step, from the same state, the same decisions
    (sensor named, active faults included) and numbers and state to 1e-12 (the onset
    candidates' matched filters, the second-surface windows, the pair and sensor models)."""
    _kernel_loaded()
    cfg = config.load(overrides=EXTENDED)
    seen: dict = {"sensor": set(), "pair": 0}
    for k, ra, rb, ref, ker in flight(rate, batch_specs=EXT_SPECS, cfg=cfg, seed=seed):
        assert ker.backend == "numba" and not ker.kernel_refused
        _assert_same_step(k, ra, rb, ref, ker)
        _ext_seen(ra, seen)
    assert len(seen["sensor"]) >= 3 and seen["pair"] >= 1, seen


@pytest.mark.parametrize("rate", (100.0, 1000.0))
def test_extensions_free_flight_makes_the_same_decisions(rate):
    """Each core on its own state, the extensions on: the same decisions at every step."""
    _kernel_loaded()
    cfg = config.load(overrides=EXTENDED)
    seen: dict = {"sensor": set(), "pair": 0}
    for k, ra, rb, _ref, _ker in flight(rate, batch_specs=EXT_SPECS, cfg=cfg, synced=False):
        for f in DECISIONS:
            assert np.array_equal(getattr(ra, f), getattr(rb, f)), \
                (f, k, getattr(ra, f), getattr(rb, f))
        for f in NUMBERS:
            assert _close(getattr(ra, f), getattr(rb, f), 1e-6), f
        _ext_seen(ra, seen)
    assert len(seen["sensor"]) >= 3 and seen["pair"] >= 1, seen


@pytest.mark.parametrize("rate", RATES)
def test_free_flight_makes_the_same_decisions(rate):
    _kernel_loaded()
    err = {f: 0.0 for f in NUMBERS}
    scale = {f: 0.0 for f in NUMBERS}
    kinds = set()
    for k, ra, rb, _ref, _ker in flight(rate, synced=False):
        for f in DECISIONS:
            assert np.array_equal(getattr(ra, f), getattr(rb, f)), \
                (f, k, getattr(ra, f), getattr(rb, f))
        for f in NUMBERS:
            a, b = getattr(ra, f), getattr(rb, f)
            err[f] = max(err[f], float(np.max(np.abs(a - b))))
            scale[f] = max(scale[f], float(np.max(np.abs(a))))
        kinds |= set(ra.kind[ra.fault].tolist())
    for f in NUMBERS:
        assert err[f] <= 1e-8 * max(scale[f], 1e-300), (f, err[f], scale[f])
    assert len(kinds - {KINDS.index("unknown")}) >= 3, kinds      # the classifier ran


def _assert_row_identical(k: int, b: int, r1, rb, one, ker) -> None:
    """Row b of a B-row kernel step and the batch-1 kernel step of that row: bit for bit the
    same results and next state."""
    for f in DECISIONS + NUMBERS:
        assert np.array_equal(getattr(r1, f)[0], getattr(rb, f)[b], equal_nan=f in NUMBERS), \
            (f, k, b, getattr(r1, f)[0], getattr(rb, f)[b])
    for name in FIELDS:
        a, c = getattr(one.state, name)[0], getattr(ker.state, name)[b]
        assert np.array_equal(a, c, equal_nan=a.dtype.kind == "f"), (name, k, b)


@pytest.mark.parametrize("rate,extended", [(r, False) for r in RATES] + [(100.0, True),
                                                                        (1000.0, True)])
def test_batch_of_one_copy_is_the_batch_copy(rate, extended):
    """The kernel's batch-1 copy (a 1-D measurement, B = 1 a constant to the compiler: the
    service's shape) steps each row exactly as its B-row copy does, from the same state, on
    every fault kind (with the extensions: sensor faults and pairs too), at every rate."""
    _kernel_loaded()
    ones: list = []
    seen = 0
    specs, cfg = (EXT_SPECS, config.load(overrides=EXTENDED)) if extended else (SPECS, None)
    for k, _ra, rb, _ref, ker in flight(rate, batch_specs=specs, cfg=cfg, ones=ones,
                                        seconds=SECONDS if rate < 500 else 2.0):
        assert len(ones) == len(specs)
        for b, (r1, one) in enumerate(ones):
            _assert_row_identical(k, b, r1, rb, one, ker)
        seen |= int(np.bitwise_or.reduce(rb.events))
    assert seen & EVENT_DETECTED and seen & EVENT_CLEARED and seen & EVENT_SWITCHED, seen


@pytest.mark.parametrize("rate", (100.0, 1000.0))
def test_baseline_and_batch_of_one(rate):
    """The nominal-only baseline, and one row at a time as the service steps it."""
    _kernel_loaded()
    for k, ra, rb, *_ in flight(rate, reconfigure=False, seconds=2.0):
        for f in DECISIONS:
            assert np.array_equal(getattr(ra, f), getattr(rb, f)), (f, k)
        for f in NUMBERS:
            assert _close(getattr(ra, f), getattr(rb, f), 1e-12), (f, k)
    for spec in ("aileron:stuck@0.5", "rudder:intermittent@0.5:amplitude=0.2,period=0.4,width=0.1"):
        for k, ra, rb, *_ in flight(rate, batch_specs=[spec], synced=False, seconds=2.0):
            for f in DECISIONS:
                assert np.array_equal(getattr(ra, f), getattr(rb, f)), (spec, f, k)


def test_state_record_and_reset():
    """The flat state presents every field with its shape and dtype; reset restores it."""
    _kernel_loaded()
    d = design(config.load(), 100.0)
    ref = Core(d, 3, backend="numpy")
    ker = Core(d, 3)
    assert ker.state.buffers is not None and ref.state.buffers is None
    assert tuple(f for f in CoreState.__dataclass_fields__ if f != "buffers") == tuple(FIELDS)
    descriptor = type(vars(StateAttributes)["xhat"])
    assert tuple(k for k, v in vars(StateAttributes).items()
                 if isinstance(v, descriptor)) == tuple(FIELDS)
    for name in FIELDS:
        a, b = getattr(ref.state, name), getattr(ker.state, name)
        assert a.shape == b.shape and a.dtype == b.dtype, name
        assert np.array_equal(a, b), name
        assert getattr(ker, name) is getattr(ker.state, name)
    rng = np.random.default_rng(0)
    for _ in range(30):
        ker.step(rng.standard_normal((3, 5)) * 0.01)
    sf = ker.state.buffers[0]
    ker.reset(np.array([True, False, False]))
    assert ker.state.buffers[0] is sf                 # in place: the kernel keeps its buffers
    fresh = Core(d, 3, backend="numpy").state
    kept = ("noise_ll", "noise_sel")       # the noise-model choice outlives a reset (robust)
    for name in FIELDS:
        if name not in kept:
            assert np.array_equal(getattr(ker.state, name)[0], getattr(fresh, name)[0]), name
    sel = ker.noise_sel.copy()
    ker.reset()
    for name in FIELDS:
        if name not in kept:
            assert np.array_equal(getattr(ker.state, name), getattr(fresh, name)), name
    assert np.array_equal(ker.noise_sel, sel)


def test_resync_restarts_the_estimators_and_keeps_the_decisions():
    """``Core.resync`` re-initialises exactly ``RESYNC_FIELDS`` of the rows asked (in place,
    both implementations). A declared persistent fault then stays declared with no second
    declaration, and the controller flying it stays active: the bank re-seeds only the plant
    part of every model and keeps its fault estimates."""
    from ftc_service.core.engine import RESYNC_FIELDS
    _kernel_loaded()
    rate = 100.0
    d = design(config.load(), rate)
    fr = fault_rows([config.parse_fault_spec("aileron:abrupt@0.3:magnitude=0.3"), None])
    fresh = Core(d, 2, backend="numpy").state
    for backend_ in ("numpy", None):
        core = Core(d, 2, backend=backend_)
        veh = vehicle(d, fr)
        rng = np.random.default_rng(4)
        std_v = np.asarray(d.cfg.sensor_noise.std, float)
        std_d = np.sqrt(np.asarray(d.cfg.disturbance.psd, float) * rate)
        detections = np.zeros(2, int)
        for k in range(300):
            if k == 150:
                assert bool(core.fault[0]) and int(core.active[0]) != 0, core.backend
                active = core.active.copy()
                before = core.state.copy()
                bufs = core.state.buffers
                core.resync(np.array([True, False]))
                assert core.state.buffers is bufs, core.backend
                for name in FIELDS:
                    now, was = getattr(core.state, name), getattr(before, name)
                    assert np.array_equal(now[1], was[1]), name            # row 1 untouched
                    want = getattr(fresh, name)[0] if name in RESYNC_FIELDS else was[0]
                    assert np.array_equal(now[0], want), (core.backend, name)
            res = core.step(veh.output() + rng.standard_normal((2, d.model.m)) * std_v)
            detections += (res.events & EVENT_DETECTED) != 0
            if k >= 150:
                assert np.array_equal(res.controller, active), (core.backend, k)
                assert bool(res.fault[0]) and not res.events[0] & EVENT_CLEARED, k
            veh.advance(k, res.u, rng.standard_normal((2, 2)) * std_d)
        assert detections.tolist() == [1, 0], (core.backend, detections)


def test_no_compilation_after_start_up():
    """Inputs of any layout or dtype reach the compiled signatures (B rows, batch 1); nothing
    compiles."""
    _kernel_loaded()
    kern = backend.load().kernel
    assert kern is not None
    d = design(config.load(), 100.0)
    core = Core(d, 2)
    n_sigs = len(kern.step.signatures)
    y = np.random.default_rng(1).standard_normal((5, 2)).T * 0.01      # F-ordered
    core.step(y)
    core.step(y.astype(np.float32), valid=np.array([True, False]))
    core.step(y.tolist(), valid=np.array([1, 1], np.int8))
    core.step(np.ascontiguousarray(y), valid=np.ones(2, bool))
    one = Core(d, 1)                        # batch 1: the kernel's batch-1 copy
    one.step(y[:1])
    one.step(y[0].astype(np.float32), valid=np.array([False]))
    one.step(y[:1].T.tolist(), valid=np.array([1], np.int8))
    assert len(kern.step.signatures) == n_sigs == 2
    # compilation is switched off after start: a float32 y finds no signature (with every
    # argument given: a missing one would raise a TypeError of its own)
    bufs = core.state.buffers
    assert bufs is not None                     # the kernel's flat state
    with pytest.raises(TypeError, match="No matching definition"):
        kern.step(core._pf, core._pi, *bufs[:3], y.astype(np.float32),
                  np.full((2, 2), np.nan), np.empty((2, 16)), np.empty((2, 5), np.int64),
                  np.empty((2, 6), bool))


# ---------------------------------------------------------------------------- the choice
def _run(code: str, env_extra: dict, cwd=ROOT, pythonpath=None, prefix=(), timeout=600):
    env = {k: v for k, v in os.environ.items() if k not in ("FTC_KERNEL", "NUMBA_CACHE_DIR")}
    env.update(env_extra)
    if pythonpath is not None:
        env["PYTHONPATH"] = pythonpath
    return subprocess.run([*prefix, sys.executable, "-c", textwrap.dedent(code)],
                          capture_output=True, text=True, timeout=timeout, env=env, cwd=cwd)


STEP_AND_REPORT = textwrap.dedent("""
    import numpy as np, config
    from ftc_service.core import Core, kernel_status
    from ftc_service.core.design import design
    core = Core(design(config.load(), 100.0), 1)
    for k in range(50):
        res = core.step(np.full((1, 5), 1e-3))
    assert np.isfinite(res.u).all()
    print("BACKEND", core.backend)
    print("LINE", kernel_status().line)
""")


def _lines(out: str, tag: str) -> list[str]:
    return [ln[len(tag) + 1:] for ln in out.splitlines() if ln.startswith(tag + " ")]


@pytest.mark.e2e
def test_default_is_the_compiled_kernel():
    p = _run(STEP_AND_REPORT, {})
    assert p.returncode == 0, p.stderr
    assert _lines(p.stdout, "BACKEND") == ["numba"]
    assert "core kernel: compiled (numba" in _lines(p.stdout, "LINE")[0]


@pytest.mark.e2e
def test_env_var_forces_the_numpy_reference():
    p = _run(STEP_AND_REPORT + "import sys; print('NUMBA', 'numba' in sys.modules)\n",
             {"FTC_KERNEL": "numpy"})
    assert p.returncode == 0, p.stderr
    assert _lines(p.stdout, "BACKEND") == ["numpy"]
    assert _lines(p.stdout, "LINE") == ["core kernel: numpy reference (FTC_KERNEL=numpy)"]
    assert _lines(p.stdout, "NUMBA") == ["False"]            # not even imported


@pytest.mark.e2e
def test_bad_env_value_is_one_line_and_numpy():
    p = _run(STEP_AND_REPORT, {"FTC_KERNEL": "fortran"})
    assert p.returncode == 0, p.stderr
    assert _lines(p.stdout, "BACKEND") == ["numpy"]
    assert "FTC_KERNEL='fortran' is not one of auto, numba, numpy" in p.stdout


BLOCK_NUMBA = textwrap.dedent("""
    import sys
    class _NoNumba:
        def find_spec(self, name, path=None, target=None):
            if name == "numba" or name.startswith("numba."):
                raise ImportError("No module named 'numba' (blocked by the test)")
    sys.meta_path.insert(0, _NoNumba())
""")


@pytest.mark.e2e
def test_without_numba_falls_back_to_numpy():
    p = _run(BLOCK_NUMBA + STEP_AND_REPORT, {})
    assert p.returncode == 0, p.stderr
    assert _lines(p.stdout, "BACKEND") == ["numpy"]
    line, = _lines(p.stdout, "LINE")
    assert line.startswith("core kernel: numpy reference (compiled kernel unavailable: "
                           "ImportError: No module named 'numba'"), line
    assert "Traceback" not in p.stderr


@pytest.mark.e2e
def test_without_numba_and_forced_is_an_error():
    p = _run(BLOCK_NUMBA + STEP_AND_REPORT, {"FTC_KERNEL": "numba"})
    assert p.returncode != 0 and "No module named 'numba'" in p.stderr


@pytest.mark.e2e
def test_compilation_failure_falls_back_to_numpy():
    code = textwrap.dedent("""
        from numba.core import dispatcher, errors
        def broken(self, sig):
            raise errors.TypingError("simulated compiler failure")
        dispatcher.Dispatcher.compile = broken
    """) + STEP_AND_REPORT
    p = _run(code, {})
    assert p.returncode == 0, p.stderr
    assert _lines(p.stdout, "BACKEND") == ["numpy"]
    line, = _lines(p.stdout, "LINE")
    assert "TypingError: simulated compiler failure" in line, line


@pytest.mark.e2e
def test_read_only_install_caches_elsewhere():
    """A read-only tree and an unwritable home: the kernel's cache goes to the temp directory
    (the decorators find a cache location; compiling is covered by the tests above). Run as an
    unprivileged user (``setpriv``, uid 65534) when the suite runs as root, whom permissions do
    not stop."""
    root_user = os.geteuid() == 0
    if root_user and shutil.which("setpriv") is None:
        pytest.fail("running as root without setpriv: cannot make a read-only install")
    base = Path(tempfile.mkdtemp(prefix="ftc-ro-"))
    try:
        base.chmod(0o755)
        ro = base / "site"
        for pkg in ("ftc_service", "config", "aerosonde"):
            shutil.copytree(ROOT / pkg, ro / pkg, ignore=shutil.ignore_patterns("__pycache__"))
        home = base / "home"
        home.mkdir()
        tmp = base / "tmp"
        tmp.mkdir()
        tmp.chmod(0o777)
        dirs = [home, ro] + [d for d in ro.rglob("*") if d.is_dir()]
        for d in dirs:
            d.chmod(0o555)
        code = """
            import os, tempfile, ftc_service.core.backend as b
            k = b._import_kernel()
            print("FILE", k.__file__)
            print("CACHE", k.step.stats.cache_path)
            print("UID", os.geteuid())
        """
        env = {"HOME": str(home), "XDG_CACHE_HOME": str(home / ".cache"), "TMPDIR": str(tmp),
               "PYTHONDONTWRITEBYTECODE": "1"}
        prefix = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups"] \
            if root_user else []
        p = _run(code, env, cwd=base, pythonpath=str(ro), prefix=prefix)
        for d in dirs:
            d.chmod(0o755)
        assert p.returncode == 0, p.stderr
        assert _lines(p.stdout, "FILE")[0].startswith(str(ro))
        uid = int(_lines(p.stdout, "UID")[0])
        assert uid != 0
        cache, = _lines(p.stdout, "CACHE")
        assert cache.startswith(str(tmp / f"ftc-numba-cache-{uid}")), cache
    finally:
        for d in [base] + [d for d in base.rglob("*") if d.is_dir()]:
            d.chmod(0o755)
        shutil.rmtree(base, ignore_errors=True)


@pytest.mark.e2e
@pytest.mark.parametrize("choice,expect", [("", "core kernel: compiled (numba"),
                                           ("numpy", "core kernel: numpy reference")])
def test_service_logs_its_kernel_at_start(choice, expect, tmp_path):
    """``ftc-service`` loads the kernel in a thread (with ``FTC_KERNEL`` auto once its first core
    is built, which flies on the numpy reference meanwhile: telemetry is sent until then) and
    says so in one log line; stopped with SIGTERM."""
    from harness import free_tcp_port, free_udp_port, wait_for

    from nettools import Vehicle
    env = {k: v for k, v in os.environ.items() if k != "FTC_KERNEL"}
    if choice:
        env["FTC_KERNEL"] = choice
    log = tmp_path / "service.log"
    port = free_udp_port()
    veh = Vehicle(target=("127.0.0.1", port))
    sent = [0]

    def kernel_line_or_exit() -> bool:
        text = log.read_text()
        if "rate from telemetry" in text and "core kernel:" not in text:
            for _ in range(5):                       # 50 ms of 100 Hz telemetry per poll
                veh.sample(sent[0] / 100.0, beta=1e-3 * ((sent[0] % 7) - 3))
                sent[0] += 1
            veh.poll(0.0)
        return "core kernel:" in text or proc.poll() is not None

    with open(log, "wb") as fh:
        proc = subprocess.Popen([sys.executable, "-m", "ftc_service", "--mavlink",
                                 f"udpin:127.0.0.1:{port}", "--zenoh-listen",
                                 f"tcp/127.0.0.1:{free_tcp_port()}"],
                                stdout=fh, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
        try:
            wait_for(kernel_line_or_exit, timeout=120, interval=0.05)
        finally:
            veh.close()
            proc.terminate()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=20)
    text = log.read_text()
    lines = [ln for ln in text.splitlines() if "core kernel:" in ln]
    assert len(lines) == 1 and expect in lines[0], text


# ---------------------------------------------------------------------------- batch flights
BATCH_SPECS = [None, None] + [f"{s}:{k}" for s in ("aileron", "rudder") for k in (
    "abrupt@1:magnitude=0.3", "abrupt@0.7512:magnitude=-0.2", "incipient@1.003:rate=0.2",
    "intermittent@1:amplitude=0.2,period=0.6,width=0.25", "stuck@1", "stuck@1.0037",
    "float@1.5", "loss@1:factor=0.3")]
TRACE_EXACT = ("false_alarms", "detections", "actuator_at_detection", "actuator_at_declaration",
               "kind_final", "unrecoverable")
TRACE_NUMBERS = ("first_detection_s", "ise_phi", "ise_beta", "saturated_frac")


def _same_trace(a, b):
    for f in TRACE_EXACT:
        assert np.array_equal(getattr(a, f), getattr(b, f)), (f, getattr(a, f), getattr(b, f))
    for f in TRACE_NUMBERS:
        x, y = getattr(a, f), getattr(b, f)
        assert np.array_equal(np.isnan(x), np.isnan(y)), f
        assert _close(np.nan_to_num(x), np.nan_to_num(y), 1e-12), (f, x, y)
    assert a.pulse_flags == b.pulse_flags


def _count_compiled_flights(monkeypatch) -> list[int]:
    """Wrap the evaluator's compiled flight (``scenario._FLY``): the list returned grows by one
    per compiled call."""
    from ftc_service.evaluation import scenario
    calls: list[int] = []
    fly = scenario._flight_kernel()
    assert fly is not None

    def counted(*a):
        calls.append(1)
        return fly(*a)
    monkeypatch.setattr(scenario, "_FLY", [counted])
    return calls


@pytest.mark.parametrize("rate", RATES)
def test_batch_stretches_equal_period_by_period(rate, monkeypatch):
    """``run_batch`` flying static stretches in one compiled call gives the per-period result:
    every fault kind on both surfaces, onsets on and off the sample grid, a stuck surface
    captured inside a period, no-fault rows. The rows fly in chunks (``scenario._ROW_CHUNK``,
    ``kernel.fly``): 5 rows (three chunks and a partial one) and all 18 in one chunk give
    the same result bit for bit."""
    _kernel_loaded()
    from ftc_service.evaluation import scenario
    d = design(config.load(), rate)
    fr = fault_rows([config.parse_fault_spec(s) if s else None for s in BATCH_SPECS])
    calls = _count_compiled_flights(monkeypatch)
    ref = scenario.run_batch(d, fr, 2.5, seed=4, stretches=False)
    assert not calls
    traces = []
    for rows in (5, len(BATCH_SPECS)):
        monkeypatch.setattr(scenario, "_ROW_CHUNK", rows)
        traces.append(scenario.run_batch(d, fr, 2.5, seed=4))
        assert calls                                  # stretches were flown compiled
        _same_trace(ref, traces[-1])
    for f in TRACE_EXACT + TRACE_NUMBERS:
        assert np.array_equal(getattr(traces[0], f), getattr(traces[1], f), equal_nan=True), f
    assert traces[0].pulse_flags == traces[1].pulse_flags


def test_batch_stretches_log_every_detection(monkeypatch):
    """Detections after onset inside compiled stretches are logged per row in time order (the
    log has room for one per row and period), one row per chunk included."""
    _kernel_loaded()
    from ftc_service.evaluation import scenario
    d = design(config.load(), 100.0)
    specs = ["aileron:abrupt@0.5:magnitude=0.3", "rudder:abrupt@0.5:magnitude=0.3", None]
    fr = fault_rows([config.parse_fault_spec(s) if s else None for s in specs])
    ref = scenario.run_batch(d, fr, 3.0, seed=2, noise=True, stretches=False)
    assert any(ref.pulse_flags)
    for rows in (1, 3):
        monkeypatch.setattr(scenario, "_ROW_CHUNK", rows)
        _same_trace(ref, scenario.run_batch(d, fr, 3.0, seed=2))


def test_batch_with_rate_limits_or_monitors_goes_period_by_period(monkeypatch):
    _kernel_loaded()
    from ftc_service.evaluation import scenario
    d = design(config.load(overrides={"actuators": {"rate_limit_rad_s": [2.0, 2.0]}}), 100.0)
    fr = fault_rows([config.parse_fault_spec("aileron:abrupt@0.5:magnitude=0.2"), None])
    calls = _count_compiled_flights(monkeypatch)

    class Count:
        n = 0

        def update(self, t, res, y, x):
            Count.n += 1
            return np.zeros(y.shape[0], bool)
    scenario.run_batch(d, fr, 1.0, seed=1, monitors=[Count()])
    assert not calls and Count.n == 100
    scenario.run_batch(d, fr, 1.0, seed=1)             # a rate limit: sub-steps every period
    assert not calls
