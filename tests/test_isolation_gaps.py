"""The isolation's evidence across missing samples (issue 14: sensor naming on a lossy link).

After a missing sample the core re-seeds its observer from the next valid one (xhat = C^+ y)
and tests the sample after that: the residual restarts. What the isolation's statistics assume
of the samples since a declaration must hold across such a restart:

* the window sums of increments (``isolation.window_cov``): an increment after a re-seed shares
  no noise with the one before the gap, so a sum of n increments with g breaks has covariance
  n Sigma + (n - 1 - g) lag (the increments are nearly a differenced white noise: without the
  breaks the covariance of a window across gaps was under-stated ~(1 + g) times, and every
  window-sum GLR inflated so: a 0.3 rad aileron step through a 20 %-loss link was named the p
  gyro, its off-span(G) evidence beyond ``sensor_off_nats``);
* a step's signature in the innovations (``isolation.onset_tables``): from its onset, then,
  after every re-seed, the ``after_seed`` one (a surface fault shows afresh, a sensor's offset
  only through the dynamics), whatever the gap pattern; checked on a noise-free flight.
"""
from __future__ import annotations

import numpy as np

import config
from ftc_service.core import Core, isolation
from ftc_service.core.design import design
from ftc_service.evaluation.scenario import fault_rows, vehicle

EXTENDED: dict[str, object] = {"isolation": {"sensors": True, "second_fault": True},
                               "mmst": {"models": list(config.MODEL_NAMES)}}


def _design(rate: float = 100.0):
    return design(config.load(overrides=EXTENDED), rate)


def test_after_seed_signatures_are_the_onsets_for_a_surface_and_no_jump_for_a_sensor():
    """``onset_tables(after_seed=True)``: a surface's columns are the onset's (the seed measures
    the plant state, the fault shows afresh); a sensor's first innovation is (W + D) e_i (its
    offset absorbed by the seed), not the jump W e_i."""
    ip = _design().isolation
    n = 30
    H = 2 + ip.S_jump.shape[1]
    on, don = isolation.onset_tables(ip, n, np.full(H, n))
    af, daf = isolation.onset_tables(ip, n, np.full(H, n), after_seed=True)
    assert np.array_equal(on[:, :, :2], af[:, :, :2]) and np.array_equal(don[:, :2], daf[:, :2])
    W, V = isolation.sensor_shapes(ip)
    assert np.allclose(ip.wS @ on[0, :, 2:], W, atol=1e-12)
    assert np.allclose(ip.wS @ af[0, :, 2:], V, atol=1e-12)
    assert np.all(don >= 0) and np.all(daf >= 0)


def test_sensor_step_signature_restarts_at_every_reseed():
    """Noise-free linear flight, a 0.05 rad/s p-gyro bias from 1 s, samples missing around it
    (one just after the onset, two later in a row): every tested sample's innovations (the
    core's, all channels) are the bias times the onset signature until the first gap, then
    the after-seed signature from each segment's first tested sample."""
    d = _design()
    rate = d.rate_hz
    k_on = int(rate)                                       # onset sample: 1 s
    missing = {k_on + 3, k_on + 11, k_on + 12}
    steps = k_on + 25
    veh = vehicle(d, fault_rows([None]))
    core = Core(d, 1, backend="numpy")
    ip = d.isolation
    H = 2 + d.model.m
    tabs = [isolation.onset_tables(ip, steps, np.full(H, steps), a)[0] for a in (False, True)]
    bias = 0.05
    phase, age, checked = 0, 0, 0
    for k in range(steps):
        y = veh.output()
        if k >= k_on:
            y[:, 1] += bias
        valid = np.array([k not in missing])
        res = core.step(y, valid)
        if k >= k_on and res.tested[0]:
            if core._first[0] and k > k_on:
                phase, age = 1, 0
            want = bias * (ip.wS @ tabs[phase][age][:, 2 + 1])
            assert np.allclose(core._eps[0], want, rtol=1e-9, atol=1e-12), (k, phase, age)
            age += 1
            checked += 1
        veh.advance(k, res.u, np.zeros((1, 2)))
    assert checked == steps - k_on - len(missing) - 2    # and each of the two gaps its seed


def test_window_sums_across_gaps_have_the_covariance_with_breaks():
    """Noise only (the design's sensor noise and disturbance), 400 rows with the same gaps: the
    sum of 30 increments with 4 breaks among them has the covariance ``window_cov(30, 4)``
    (its whitened trace within 15 % of p), where the consecutive formula under-states it more
    than 3 times (measured 0.99 and 3.8: ``pytest -s tests/test_isolation_gaps.py``)."""
    d = _design()
    cfg = d.cfg
    B, rate = 400, d.rate_hz
    rng = np.random.default_rng(7)
    veh = vehicle(d, fault_rows([None] * B))
    core = Core(d, B, backend="numpy")
    std_v = np.asarray(cfg.sensor_noise.std, float)
    std_d = np.sqrt(np.asarray(cfg.disturbance.psd, float) * rate)
    start = 100
    missing = {start + 4, start + 9, start + 10, start + 17, start + 25}
    ip = d.isolation
    S = np.zeros((B, d.p))
    n = g = 0
    r_prev = np.zeros((B, d.p))
    k = 0
    while n < 30:
        y = veh.output() + rng.standard_normal((B, d.model.m)) * std_v
        valid = np.full(B, k not in missing)
        res = core.step(y, valid)
        if res.tested[0]:
            first = bool(core._first[0])
            rho = res.residual - ip.Z * (0.0 if first else r_prev)
            if k >= start:
                g += int(first and n > 0)
                S += rho
                n += 1
            r_prev = res.residual.copy()
        assert not res.fault.any()
        veh.advance(k, res.u, rng.standard_normal((B, 2)) * std_d)
        k += 1
    assert g == 4                 # (the samples at +9 and +10: one gap)
    emp = np.cov(S.T)
    Li = np.linalg.inv(np.linalg.cholesky(isolation.window_cov(ip, np.array(n), np.array(g))))
    ratio = np.trace(Li @ emp @ Li.T) / d.p
    L0 = np.linalg.inv(np.linalg.cholesky(isolation.window_cov(ip, np.array(n))))
    ratio0 = np.trace(L0 @ emp @ L0.T) / d.p
    print(f"whitened trace / p: {ratio:.3f} with the breaks, {ratio0:.2f} without")
    assert 0.85 < ratio < 1.15, ratio
    assert ratio0 > 3.0, ratio0
