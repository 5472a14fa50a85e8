"""Baseline detectors of ftc-eval campaign: logic on synthetic inputs, and on real residuals."""
import math

import numpy as np
import pytest

import config
from ftc_service.core import sprt
from ftc_service.evaluation import baselines as bl
from ftc_service.evaluation.scenario import fault_rows, run_batch


def _feed(det, values, T=0.01):
    """Step a detector through rows of inputs; return the (steps, B) operating events."""
    return np.array([det.step(k * T, np.asarray(v, float)) for k, v in enumerate(values)])


# ------------------------------------------------------------------------------ thesis SPRT
def test_thesis_sprt_thresholds_and_restart():
    det = bl.ThesisSprt(np.ones(1), batch=1)
    assert det.levels[0] == pytest.approx(math.log(4.0))          # ln(0.8 / 0.2)
    assert det.lower == pytest.approx(-math.log(4.0))
    # x = 1.2 sigma: each sample adds 1 * (1.2 - 0.5) = 0.7; 1.4 >= ln 4 = 1.386 at the 2nd
    ev = _feed(det, [[[1.2]]] * 10)
    assert ev[:, 0].tolist() == [False, True] * 5
    # x = 1.19: 2 * 0.69 = 1.38 < ln 4 still continues; the 3rd sample (2.07) fires
    det = bl.ThesisSprt(np.ones(1), batch=1)
    ev = _feed(det, [[[1.19]]] * 6)
    assert ev[:, 0].tolist() == [False, False, True, False, False, True]


def test_thesis_sprt_is_one_sided():
    det = bl.ThesisSprt(np.ones(2), batch=2)
    x = np.zeros((50, 2, 2))
    x[:, 0, :] = 3.0           # row 0: large positive shift on both channels
    x[:, 1, :] = -3.0          # row 1: the same shift, negative
    ev = _feed(det, x)
    assert ev[:, 0].all()                      # fires every sample (2.5 >= ln 4)
    assert not ev[:, 1].any()                  # never: the negative side is not tested
    assert np.all(det.S[1] == 0.0)             # driven to the lower threshold and restarted


def test_thesis_sprt_divides_by_sigma_and_matches_core_sprt_positive_side():
    rng = np.random.default_rng(0)
    sigma = np.array([0.5, 2.0, 1.0])
    det = bl.ThesisSprt(sigma, batch=40)
    p = sprt.SprtParams(alpha=0.2, beta=0.2, shift=np.array(1.0))
    st = sprt.init(40, 3)
    n_alarms = 0
    for k in range(200):
        r = rng.normal(0.3, 1.0, (40, 3)) * sigma
        pos = det.S[..., 0] + (r / sigma - 0.5)                  # positive side before restart
        ev = det.step(k * 0.01, r)
        st, alarm, _, _ = sprt.update(p, st, r / sigma)
        assert np.allclose(det.S[..., 0], st[..., 0, 0])         # same positive-side LLR
        assert np.array_equal(ev, (pos >= math.log(4.0)).any(axis=1))
        n_alarms += int(ev.sum())
    assert n_alarms > 100


# --------------------------------------------------------------------------- fixed threshold
def test_fixed_threshold_events_on_upward_crossings_and_onset_bookkeeping():
    det = bl.FixedThreshold(np.array([2.0, 1.0]), batch=1, levels=[4.0, 2.0, 10.0],
                            onset_s=[0.025])
    # |r| / sigma per sample: 0, 5 (ch 0: 10/2), 5, 0, 3 (ch 1), 4.5 (ch 1)
    r = [[[0, 0]], [[10, 0]], [[10, 0]], [[0, 0]], [[0, -3]], [[0, 4.5]]]
    ev = _feed(det, r)
    assert ev[:, 0].tolist() == [False, True, False, False, False, True]
    sw = det.sweep
    assert sw.count[0].tolist() == [2, 2, 0]            # level 2: crossings at k=1 and k=4
    assert sw.count_pre[0].tolist() == [1, 1, 0]        # k=1 (t=0.01) before the onset
    assert sw.first_s[0, 0] == pytest.approx(0.05)      # first event after t=0.025
    assert sw.first_s[0, 1] == pytest.approx(0.04)
    assert np.isnan(sw.first_s[0, 2])
    assert sw.stat_max[0] == pytest.approx(5.0)
    assert bl.calibrated_threshold(sw.stat_max) == pytest.approx(5.0)


# ------------------------------------------------------------------------------------ CUSUM
def test_cusum_two_sided_accumulates_resets_and_floors_at_zero():
    det = bl.Cusum(channels=1, batch=3, levels=[2.0], k=0.5)
    eta = np.zeros((8, 3, 1))
    eta[:, 0, 0] = 1.5          # +1 per sample -> alarm every 2nd sample
    eta[:, 1, 0] = -1.5         # the negative side, same
    eta[:, 2, 0] = 0.4          # below k: stays at 0
    ev = _feed(det, eta)
    assert ev[:, 0].tolist() == [False, True] * 4
    assert ev[:, 1].tolist() == [False, True] * 4
    assert not ev[:, 2].any()
    assert np.all(det.g[2] == 0.0)
    assert det.g[0, 0, 0, 0] == 0.0                     # reset after the last alarm
    # without the reset the statistic would be 8; the calibration max is before any reset
    assert det.sweep.stat_max[0] == pytest.approx(2.0)
    cal = bl.Cusum(channels=1, batch=1, levels=[np.inf], k=0.5)
    _feed(cal, eta[:, :1])
    assert cal.sweep.stat_max[0] == pytest.approx(8.0)


def test_cusum_reset_makes_the_next_alarm_need_fresh_evidence():
    det = bl.Cusum(channels=1, batch=1, levels=[3.0], k=0.5)
    seq = [5.0, 0.0, 0.0, 2.0, 2.0]     # +4.5 alarm, reset; -0.5 -> 0; 0; +1.5; +3.0 alarm
    ev = _feed(det, np.array(seq)[:, None, None])
    assert ev[:, 0].tolist() == [True, False, False, False, True]


# ---------------------------------------------------------------------------------- PX4 roll
def test_px4_attitude_needs_0_3_s_of_persistence():
    T = 0.01
    det = bl.Px4Attitude(batch=3, onset_s=[0.0, 0.0, 0.0])
    phi = np.zeros((80, 3))
    hi = math.radians(61.0)
    phi[10:40, 0] = hi          # 30 samples: from t=0.10 to 0.39 -> 0.29 s, no alarm
    phi[10:41, 1] = hi          # 31 samples: reaches t=0.40 = 0.10 + 0.3 -> alarm at 0.40
    phi[10:30, 2] = -hi         # interrupted: the timer restarts
    phi[31:62, 2] = -hi         # 31 samples from t=0.31 -> alarm at 0.61
    ev = np.array([det.step(k * T, phi[k]) for k in range(80)])
    assert not ev[:, 0].any()
    assert np.nonzero(ev[:, 1])[0].tolist() == [40]
    assert np.nonzero(ev[:, 2])[0].tolist() == [61]
    assert det.sweep.first_s[:, 0][1] == pytest.approx(0.40)
    below = bl.Px4Attitude(batch=1)
    assert not np.array([below.step(k * T, np.array([math.radians(59.9)]))
                         for k in range(100)]).any()


# ------------------------------------------------------------------ on the real closed loop
def test_run_batch_unchanged_by_monitors_and_main_replica_matches_core():
    # the replica is of the SPRT's declaration: without the sensor/surface decision, which
    # holds the alert back a sample or more ([isolation] sensors, on by default)
    from ftc_service.core.design import design
    d100 = design(config.load(overrides={"isolation": {"sensors": False}}), 100.0)
    specs = ([config.parse_fault_spec("aileron:abrupt@0.5:magnitude=0.05")] * 4
             + [config.parse_fault_spec("rudder:incipient@0.5:rate=0.1")] * 4 + [None] * 4)
    fr = fault_rows(specs)
    plain = run_batch(d100, fr, 1.5, seed=3)
    main = bl.MainSprt(d100, 12, levels=[d100.sprt.upper, 5.0, 40.0], onset_s=fr.onset_s)
    cus = bl.Cusum(d100.p, 12, [10.0], onset_s=fr.onset_s)
    mon = run_batch(d100, fr, 1.5, seed=3, monitors=[main, cus])
    for f in ("first_detection_s", "false_alarms", "detections", "actuator_at_detection",
              "kind_final", "saturated_frac"):
        assert np.array_equal(getattr(plain, f), getattr(mon, f), equal_nan=True), f
    # Without monitors run_batch flies the static stretches of periods in one compiled call
    # (core.kernel.fly); with monitors it steps each sample so they see it. Same maths, another
    # summation order: the integrals agree to round-off (measured <= 6e-15 relative).
    for f in ("ise_phi", "ise_beta"):
        np.testing.assert_allclose(getattr(mon, f), getattr(plain, f), rtol=1e-12, atol=0,
                                   err_msg=f)
    assert np.array_equal(main.sweep.first_s[:, 0], plain.first_detection_s, equal_nan=True)
    assert np.isfinite(plain.first_detection_s[:8]).all()
    # the run_batch summary of a monitor is the same bookkeeping as its own sweep
    assert np.array_equal(mon.monitors[0]["first_alarm_s"], main.sweep.first_s[:, 0],
                          equal_nan=True)
    assert np.array_equal(mon.monitors[1]["alarms"], cus.sweep.count[:, 0])
    assert np.array_equal(mon.monitors[1]["alarms_before_onset"], cus.sweep.count_pre[:, 0])


def test_thesis_sprt_false_alarms_thousands_per_hour_main_detector_none(d100):
    B, dur = 60, 10.0
    sig = bl.residual_sigma(d100)
    thesis = bl.ThesisSprt(sig, B)
    main = bl.MainSprt(d100, B)
    tr = run_batch(d100, fault_rows([None] * B), dur, seed=21, monitors=[thesis, main])
    hours = B * dur / 3600
    assert thesis.sweep.count[:, 0].sum() / hours > 5000
    assert tr.detections.sum() == 0
    assert main.sweep.count[:, 0].sum() == 0


def test_calibrated_baselines_low_false_alarm_rate_on_fresh_data(d100):
    B, dur = 150, 10.0
    sig = bl.residual_sigma(d100)
    nf = fault_rows([None] * B)
    fix_c = bl.FixedThreshold(sig, B, [np.inf])
    cus_c = bl.Cusum(d100.p, B, [np.inf])
    run_batch(d100, nf, dur, seed=31, monitors=[fix_c, cus_c])
    c = bl.calibrated_threshold(fix_c.sweep.stat_max)
    h = bl.calibrated_threshold(cus_c.sweep.stat_max)
    assert 3.5 < c < 7.0 and 5.0 < h < 30.0
    # fresh noise: the calibrated operating point, and a naive 3-sigma / h=5 beside it
    fix = bl.FixedThreshold(sig, B, [c, 3.0])
    cus = bl.Cusum(d100.p, B, [h, 5.0])
    run_batch(d100, nf, dur, seed=32, monitors=[fix, cus])
    hours = B * dur / 3600
    for det in (fix, cus):
        fa = det.sweep.count.sum(axis=0) / hours
        assert fa[0] < 15.0                 # a few per hour at most (0 on the calibration set)
        assert fa[1] > 50 * max(fa[0], 1.0)  # the naive threshold is far worse
