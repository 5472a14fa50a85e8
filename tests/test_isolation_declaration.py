"""Every fault declaration names a surface (issue 9 part 3): ``isolation.declare`` and the core.

The declaration names the hypothesis of the largest window-sum GLR over the evidence windows of
the SPRT tests that fired (``ftc_service.core.isolation``); the running GLR since the declaration
then confirms it (``StepResult.isolated``) or changes it. Measured with the batch core, 100 Hz,
default configuration, 200 seeds per scenario, onset 2.5 s (``run_batch(..., seed=7)``): right at
declaration 100 % for drifts of 0.05 rad/s, steps of 0.05 and 0.01 rad, stuck and pulses on
either surface and the floating aileron, 99 % for the floating rudder, 99.5 % for 50 % losses;
no declaration without a surface. (The surface at the end of the 1 s classification window,
after the confirming GLR, is right in only 61 % for the 0.01 rad rudder step and 71 % for the
rudder loss: that GLR sums MA(1)-correlated increments as if independent.)
"""
from __future__ import annotations

import numpy as np
import pytest

import config
from ftc_service.core import isolation
from ftc_service.core.design import design
from ftc_service.evaluation.scenario import fault_rows, run_batch


@pytest.fixture(scope="module")
def d100():
    return design(config.load(), 100.0)


def _noise_matrices(d):
    """W, D, R of the increment noise n_k = W v_k + D v_(k-1) (isolation.make_params)."""
    W, H, L = d.obs.W, d.obs.H, d.obs.L
    D = -(H @ L) - d.isolation.Z[:, None] * W
    return W, D, d.model.R


def test_window_sum_covariance_is_the_ma1_formula(d100):
    """Cov(sum of n increments) = n Sigma + (n - 1) lag, checked against simulated noise."""
    W, D, R = _noise_matrices(d100)
    rng = np.random.default_rng(3)
    chol = np.linalg.cholesky(R)
    ip = d100.isolation
    for n in (1, 4, 30):
        v = rng.standard_normal((20000, n + 1, R.shape[0])) @ chol.T      # v_0 .. v_n
        sums = (v[:, 1:] @ W.T + v[:, :-1] @ D.T).sum(axis=1)
        emp = np.cov(sums.T)
        model = n * ip.Sigma + (n - 1) * ip.lag
        assert np.linalg.norm(emp - model) < 0.05 * np.linalg.norm(model), n


def test_declare_is_the_gaussian_glr_and_picks_the_signature(d100):
    """lambda_j equals twice the log-likelihood gain of 'S = g_j F + noise' (F fitted); the
    surface whose signature made the sum wins, for either surface, across windows."""
    ip = d100.isolation
    W, D, R = _noise_matrices(d100)
    rng = np.random.default_rng(5)
    chol = np.linalg.cholesky(R)
    # brute force on one window
    n = 7
    Om = n * ip.Sigma + (n - 1) * ip.lag
    S = ip.G[:, 1] * 0.05 + rng.standard_normal(ip.Sigma.shape[0]) * 1e-3
    best, glr = isolation.declare(ip, S[None, None, :], np.array([[n]]))
    Oi = np.linalg.inv(Om)
    for j in (0, 1):
        F = (ip.G[:, j] @ Oi @ S) / (ip.G[:, j] @ Oi @ ip.G[:, j])
        gain = S @ Oi @ S - (S - ip.G[:, j] * F) @ Oi @ (S - ip.G[:, j] * F)
        assert glr[0, j] == pytest.approx(gain, rel=1e-9)
    assert best[0] == 1
    # many windows per row, the signature in one of them (drawn with the true MA(1) noise)
    B, c = 400, 5
    truth = rng.integers(0, 2, B)
    counts = rng.integers(1, 40, (B, c))
    counts[:, 0] = 0                                   # a candidate that is not one
    sig_win = rng.integers(1, c, B)
    S = np.zeros((B, c, ip.G.shape[0]))
    for b in range(B):
        for w in range(1, c):
            k = counts[b, w]
            v = rng.standard_normal((k + 1, R.shape[0])) @ chol.T
            S[b, w] = (v[1:] @ W.T + v[:-1] @ D.T).sum(axis=0)
        # a fault 6 standard deviations strong in its window (lambda of about 36)
        k, g = counts[b, sig_win[b]], ip.G[:, truth[b]]
        Om = k * ip.Sigma + (k - 1) * ip.lag
        S[b, sig_win[b]] += g * 6.0 / np.sqrt(g @ np.linalg.solve(Om, g))
    S[:, 0] = 1e3                                      # ignored: count 0
    best, _ = isolation.declare(ip, S, counts)
    assert np.mean(best == truth) > 0.97


def test_no_fault_names_no_surface_and_a_declared_fault_always_names_one(d100):
    """A healthy row has actuator -1 and isolated False; a row with a fault declared names a
    surface at every step of its episode (before the GLR confirms it too)."""
    specs = [None] * 8 + [config.parse_fault_spec("rudder:abrupt@0.5:magnitude=0.01")] * 24
    seen = {"fault_steps": 0, "unconfirmed_steps": 0}

    class Check:
        def update(self, t, res, y, x):
            assert np.all((res.actuator >= 0) == res.fault)
            assert not np.any(res.isolated & ~res.fault)
            seen["fault_steps"] += int(res.fault.sum())
            seen["unconfirmed_steps"] += int((res.fault & ~res.isolated).sum())
            return np.zeros(res.fault.shape[0], bool)

    run_batch(d100, fault_rows(specs), 2.5, seed=11, monitors=[Check()])
    assert seen["fault_steps"] > 0 and seen["unconfirmed_steps"] > 0


# measured right-at-declaration fractions (module docstring); the floors leave room for seeds
@pytest.mark.parametrize("spec,floor", [
    ("aileron:incipient@2.5:rate=0.05", 0.9),
    ("rudder:incipient@2.5:rate=0.05", 0.85),
    ("aileron:abrupt@2.5:magnitude=0.05", 0.95),
    ("rudder:abrupt@2.5:magnitude=0.05", 0.95),
    ("aileron:abrupt@2.5:magnitude=0.01", 0.9),
    ("rudder:abrupt@2.5:magnitude=0.01", 0.9),
    ("rudder:float@2.5", 0.9),
])
def test_declaration_names_the_right_surface_over_many_seeds(d100, spec, floor):
    rows = 48
    fr = fault_rows([config.parse_fault_spec(spec)] * rows)
    tr = run_batch(d100, fr, 3.5, seed=7)
    det = np.isfinite(tr.first_detection_s)
    assert det.mean() > 0.9
    decl = tr.actuator_at_declaration[det]
    assert np.all(decl >= 0), "a declaration without a surface"
    assert np.mean(decl == fr.actuator[0]) >= floor, np.mean(decl == fr.actuator[0])


def test_the_drift_of_the_issue_is_named_aileron_when_declared(d100):
    """The drift of the issue (0.05 rad/s aileron at 2.5 s, declared after ~0.24 s): the step
    that declares it already names the aileron; the core's GLR confirms it only later."""
    fr = fault_rows([config.parse_fault_spec("aileron:incipient@2.5:rate=0.05")] * 16)
    at_decl = []

    class Grab:
        def update(self, t, res, y, x):
            det = (res.events & 1) > 0
            at_decl.extend(zip(res.actuator[det].tolist(), res.isolated[det].tolist()))
            return det

    run_batch(d100, fr, 3.5, seed=2, monitors=[Grab()])
    assert len(at_decl) >= 16
    assert all(a == 0 for a, _ in at_decl), at_decl
    assert not all(iso for _, iso in at_decl)          # named before the GLR is decisive

