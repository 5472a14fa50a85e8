"""Every fault declaration names a surface (issue 9 part 3): ``isolation.declare`` and the core.

The declaration names the hypothesis of the largest window-sum GLR over the evidence windows of
the SPRT tests that fired (``ftc_service.core.isolation``); the GLRs over the episode then
confirm it (``StepResult.isolated``: decisive beyond the ambiguity margin) or change it.
Measured with the batch core, 100 Hz, default configuration, 200 seeds per scenario, onset 2.5 s
(``run_batch(..., seed=7)``, canonical observer): right at declaration 100 % for drifts of
0.05 rad/s, steps of 0.05 and 0.01 rad, stuck, float, 50 % losses and pulses, on either surface;
no declaration without a surface; the surface at the end of the 1 s classification window, after
the confirming GLRs, also 100 %. With the per-sample chi2 GLR alone confirming, the final surface
was right in only 61 % for the 0.01 rad rudder step and 71 % for the rudder loss.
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
    best, glr, win = isolation.declare(ip, S[None, None, :], np.array([[n]]))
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
    best, _, win = isolation.declare(ip, S, counts)
    assert np.mean(best == truth) > 0.97
    assert np.mean(win == sig_win) > 0.9 and np.all(win > 0)


def test_no_fault_names_no_surface_and_a_declared_fault_always_names_one(d100):
    """A healthy row has actuator -1 and isolated False; a row with a fault declared names a
    surface at every step of its episode (whether or not the evidence is decisive yet)."""
    specs = [None] * 8 + [config.parse_fault_spec("rudder:abrupt@0.5:magnitude=0.01")] * 24
    seen = {"fault_steps": 0}

    class Check:
        def update(self, t, res, y, x):
            assert np.all((res.actuator >= 0) == res.fault)
            assert not np.any(res.isolated & ~res.fault)
            seen["fault_steps"] += int(res.fault.sum())
            return np.zeros(res.fault.shape[0], bool)

    run_batch(d100, fault_rows(specs), 2.5, seed=11, monitors=[Check()])
    assert seen["fault_steps"] > 0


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
    """The drift of the issue (0.05 rad/s aileron at 2.5 s, declared after ~0.24 s, once with
    ``actuator: null``): the step that declares it names the aileron."""
    fr = fault_rows([config.parse_fault_spec("aileron:incipient@2.5:rate=0.05")] * 16)
    at_decl: list[tuple[int, bool]] = []

    class Grab:
        def update(self, t, res, y, x):
            det = (res.events & 1) > 0
            at_decl.extend(zip(res.actuator[det].tolist(), res.isolated[det].tolist(), strict=True))
            return det

    run_batch(d100, fr, 3.5, seed=2, monitors=[Grab()])
    assert len(at_decl) >= 16
    assert all(a == 0 for a, _ in at_decl), at_decl



@pytest.mark.parametrize("spec", ["rudder:abrupt@2.5:magnitude=0.01", "rudder:loss@2.5:factor=0.5"])
def test_confirmation_keeps_a_right_declaration_on_the_weak_rudder(d100, spec):
    """The episode-window GLR confirms small rudder faults (the per-sample chi2 GLR alone
    overturned 39 % / 29 % of these right declarations): measured 100 % / 100 % right at the
    end of the classification window."""
    fr = fault_rows([config.parse_fault_spec(spec)] * 48)
    # 5 s after onset: the 50 % rudder loss (f = -0.5 u, as large as the rudder moves) is found
    # within 2 s in only 67 % of the rows (seed 7), within 5 s 94 %: the model-error allowance of
    # [robust] (issue 12) explains part of a weaker surface (without it: 94-98 % within 2 s)
    tr = run_batch(d100, fr, 7.5, seed=7)
    det = np.isfinite(tr.first_detection_s)
    assert det.mean() > 0.85
    assert np.mean(tr.actuator_at_detection[det] == 1) >= 0.9
