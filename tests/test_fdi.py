"""Whitening and the full FDI chain: white innovations, false alarms, detection, isolation."""
import numpy as np
import pytest

import config
from ftc_service.core import EVENT_CLEARED, sprt, whitening
from ftc_service.core.design import design
from ftc_service.core.isolation import KINDS
from ftc_service.evaluation.scenario import fault_rows, run_batch


def _open_loop_residuals(d, B, N, seed):
    """Residuals of the FDI observer on the noisy, disturbed plant (zero input)."""
    m = d.model
    rng = np.random.default_rng(seed)
    std = np.asarray(d.cfg.sensor_noise.std)
    x = np.zeros((B, m.n))
    y = x @ m.C.T + rng.normal(size=(B, m.m)) * std
    xh = y @ d.C_pinv.T
    rs = []
    for _ in range(N):
        r = (y - xh @ m.C.T) @ d.obs.W.T
        rs.append(r)
        dist = rng.normal(size=(B, 2)) * np.sqrt(np.diag(m.dist_cov))
        xh = xh @ m.A_d.T + (y - xh @ m.C.T) @ d.obs.L.T
        x = x @ m.A_d.T + dist @ m.E_d.T
        y = x @ m.C.T + rng.normal(size=(B, m.m)) * std
    return np.array(rs)


def _lag1(X):
    X = X - X.mean(axis=(0, 1))
    return (X[1:] * X[:-1]).mean(axis=(0, 1)) / X.var(axis=(0, 1))


@pytest.mark.parametrize("seed", [3, 13, 23])
def test_whitening_gives_exactly_white_unit_innovations(d100, seed):
    R = _open_loop_residuals(d100, 400, 1500, seed=seed)
    assert np.abs(R[0]).max() < 1e-12                    # r_0 = 0 with xhat_0 = C^-1 y_0
    wp = d100.whitening
    s, P = whitening.init(wp, R.shape[1])
    etas, restarted = [], []
    for k in range(1, R.shape[0]):
        eta, s, P, _ = whitening.update(wp, s, P, R[k])
        etas.append(eta)
        if k == 700:                 # a second filter, restarted from r_700 alone
            s2, P2 = whitening.restart_from(wp, R[k])
        elif k > 700:
            eta2, s2, P2, _ = whitening.update(wp, s2, P2, R[k])
            restarted.append(eta2)
    E = np.array(etas)
    # coloured before: the lag-1 correlation of each channel is its ARMA(1,1) value
    # (z P + g) / (P + rm), up to 0.59 here
    rho1 = (wp.z * wp.p_stationary + wp.g) / (wp.p_stationary + wp.rm)
    assert rho1.max() > 0.5
    assert np.allclose(_lag1(R[1:]), rho1, atol=0.03)
    assert np.abs(_lag1(E)).max() < 0.01                   # white after
    assert np.allclose(E.var(axis=(0, 1)), 1.0, atol=0.02)
    # exact from the first sample (per channel, the first 5 samples of 400 runs: std 0.03)
    assert np.allclose(E[:5].var(axis=(0, 1)), 1.0, atol=0.2)
    # restarted from one residual: unit variance from its first innovation on, and white
    E2 = np.array(restarted)
    assert np.allclose(E2[:5].var(axis=(0, 1)), 1.0, atol=0.2)
    assert np.allclose(E2.var(axis=(0, 1)), 1.0, atol=0.03)
    assert np.abs(_lag1(E2)).max() < 0.015


def test_unwhitened_sprt_false_alarms_whitened_does_not(d100):
    """Same residuals, same SPRT (alpha = 1e-6): coloured input false-alarms, white does not."""
    R = _open_loop_residuals(d100, 200, 3000, seed=4)[1:]
    sig = np.sqrt(d100.whitening.rm + d100.whitening.p_stationary)
    p = sprt.SprtParams(alpha=1e-6, beta=1e-3, shift=np.full(d100.p, 1.0))
    st_raw = sprt.init(R.shape[1], d100.p)
    st_w = sprt.init(R.shape[1], d100.p)
    s, P = whitening.init(d100.whitening, R.shape[1])
    raw_alarms = white_alarms = 0
    for r in R:
        st_raw, a_raw, _, _ = sprt.update(p, st_raw, r / sig)
        eta, s, P, _ = whitening.update(d100.whitening, s, P, r)
        st_w, a_w, _, _ = sprt.update(p, st_w, eta)
        raw_alarms += int(a_raw.sum())
        white_alarms += int(a_w.sum())
    hours = R.shape[0] * R.shape[1] * d100.T_s / 3600
    assert raw_alarms / hours > 1000          # thousands per hour without whitening
    assert white_alarms == 0


@pytest.mark.parametrize("sensors,samples", [(False, 1), (True, 2)])
def test_no_false_alarms_and_one_sample_abrupt_detection(d100, sensors, samples):
    """The thesis's abrupt fault, 0.3 rad on the aileron: no false alarm, declared and named
    the aileron at the first sample with the thesis's hypotheses (surface faults only,
    ``[isolation] sensors = false``). With sensor faults among them, at the second: the first
    sample of an aileron step is that of a roll-rate gyro step to 6.5e-4 (their step GLRs 3523
    and 3521 on the onset sample here; the innovations' signatures ``isolation.onset_tables``),
    so no alert naming one family can go out before the second sample tells them apart (a
    gyro bias stays, the aileron's roll rate grows); the declaration, isolation and kind are
    the thesis's."""
    d = d100
    if d.cfg.isolation.sensors != sensors:
        d = design(config.load(overrides={"isolation": {"sensors": sensors}}), 100.0)
    specs = [None] * 20 + [config.parse_fault_spec("aileron:abrupt@2.0:magnitude=0.3")] * 20
    tr = run_batch(d, fault_rows(specs), duration_s=3.5, seed=5)
    assert tr.false_alarms.sum() == 0
    assert tr.detections[:20].sum() == 0
    delay = tr.first_detection_s[20:] - 2.0
    assert np.allclose(delay, samples * d.T_s, atol=1e-9)
    assert np.all(tr.actuator_at_detection[20:] == 0)           # aileron
    assert all(KINDS[k] == "abrupt" for k in tr.kind_final[20:])


@pytest.mark.parametrize("spec,kind,actuator,min_right", [
    ("aileron:incipient@1.0:rate=0.2", "incipient", 0, 0.75),
    # a surface stuck near neutral is a floating one in all but name: both count
    ("aileron:stuck@1.0", ("stuck", "float"), 0, 0.6),
    ("aileron:float@1.0", "float", 0, 0.75),
    ("aileron:loss@1.0:factor=0.3", "loss", 0, 0.75),
    # the rudder's fault direction is weak (estimate std ~0.036 rad vs 0.0075 for the
    # aileron): isolation is still sure, the kind only usually right
    ("rudder:abrupt@1.0:magnitude=0.1", "abrupt", 1, 0.4),
])
def test_isolation_and_classification(d100, spec, kind, actuator, min_right):
    B = 12
    # the loss is what the model-error allowance of [robust] (issue 12) partly explains: found
    # within 2 s in 11 of these 12 runs, the last at 2.04 s; 3 s after onset for it
    dur = 4.0 if kind == "loss" else 3.0
    tr = run_batch(d100, fault_rows([config.parse_fault_spec(spec)] * B), dur, seed=6)
    assert np.all(np.isfinite(tr.first_detection_s))
    assert np.mean(tr.actuator_at_detection == actuator) >= 0.9
    kinds = (kind,) if isinstance(kind, str) else kind
    assert np.mean([KINDS[k] in kinds for k in tr.kind_final]) >= min_right


class _Events:
    """Monitor for run_batch: keeps every sample's core events (B,)."""
    def __init__(self):
        self.events = []

    def update(self, t, res, y, x):
        self.events.append(res.events.copy())
        return np.zeros(res.events.shape, bool)


@pytest.mark.parametrize("seed", [7, 8, 9, 10])
def test_intermittent_pulses_each_flagged_within_width_and_cleared_between(d100, seed):
    """A pulse train is flagged pulse by pulse: each 1 rad, 30 ms pulse is detected within its
    width, and the fault it raised clears clear_samples after the pulse ends (the whitening
    filter restarts at each alarm, so the pulse's decaying after-effect raises no more)."""
    width, T = 0.03, d100.T_s
    spec = config.parse_fault_spec(
        f"aileron:intermittent@1.0:amplitude=1,period=1.0,width={width}")
    mon = _Events()
    tr = run_batch(d100, fault_rows([spec] * 16), 3.5, seed=seed, monitors=[mon])
    ev = np.array(mon.events)
    t = np.arange(ev.shape[0]) * T
    clear_by = width + (d100.clear_samples + 3) * T
    for row, times in enumerate(tr.pulse_flags):
        cleared = t[(ev[:, row] & EVENT_CLEARED) > 0]
        for t0 in [1.0, 2.0, 3.0]:
            assert any(t0 < t <= t0 + width + 1e-9 for t in times), (row, t0, times)
        for t0 in [1.0, 2.0]:
            assert any(t0 + width < c <= t0 + clear_by + 1e-9 for c in cleared), \
                (row, t0, cleared)
