"""Every controller in the MMST bank closes a stable sampled loop; the thesis's continuous LQR gain,
sampled, does not (its weights designed in discrete time do)."""
import control
import numpy as np
import pytest

import config
from ftc_service.core import lqg
from ftc_service.core.design import design
from ftc_service.evaluation.scenario import fault_rows, run_batch


@pytest.mark.parametrize("rate", [100.0, 250.0, 1000.0])
def test_every_bank_controller_is_stable_sampled(design_at, rate):
    d = design_at(rate)
    # the surface models, and with sensor naming and the second-surface watch (issue 14) the
    # pair's and one per sensor
    ic = d.cfg.isolation
    assert len(d.bank) == 9 + (1 if ic.second_fault else 0) + (5 if ic.sensors else 0)
    for bm in d.bank:
        true_B = d.model.B_d.copy()
        if bm.kind == "stuck":
            true_B[:, bm.actuator] = 0.0
        rho = np.max(np.abs(np.linalg.eigvals(lqg.closed_loop_matrix(d.model, bm, true_B))))
        assert rho < 1.0, (bm.name, rho)
        # closed-loop continuous-equivalent poles are physical (not -1e5 rad/s)
        lam = np.log(np.linalg.eigvals(d.model.A_d - d.model.B_d @ bm.K).astype(complex)) * rate
        assert np.abs(lam).max() < 0.5 * np.pi * rate


def test_thesis_continuous_lqr_gain_is_unstable_through_a_zoh_dlqr_with_its_weights_is_not(cfg):
    """The thesis's weights (Q = 1e10 I, R = 0.2 I) in a *continuous* LQR put poles out to
    ~2.5e7 rad/s; that gain applied through a 100 Hz zero-order hold diverges (spectral radius
    ~2.2e5). The same weights designed with ``dlqr`` at 100 Hz close a stable sampled loop
    (spectral radius 0.9958): what fails is sampling a continuous design, not the weights."""
    A, B = cfg.model.arrays()[:2]
    Q, R = 1e10 * np.eye(5), 0.2 * np.eye(2)                                 # thesis 'Qinc'
    K, _, poles = control.lqr(A, B, Q, R)
    assert np.abs(poles).max() > 1e5                                         # rad/s
    m = design(cfg, 100.0).model
    rho = np.max(np.abs(np.linalg.eigvals(m.A_d - m.B_d @ np.asarray(K))))
    assert rho > 1.0                                                          # unstable sampled
    Kd, _, _ = control.dlqr(m.A_d, m.B_d, Q, R)
    rho_d = np.max(np.abs(np.linalg.eigvals(m.A_d - m.B_d @ np.asarray(Kd))))
    assert 0.99 < rho_d < 1.0                                                 # stable (0.9958)


def test_loop_with_limits_recovers_from_large_upset():
    """Saturating initial upset (phi = 0.5 rad, p = 1 rad/s): every row returns to level."""
    cfg = config.load(overrides={"model": {"initial_state": [2.0, 1.0, 0.5, 0.5, 0.3]}})
    d = design(cfg, 100.0)
    tr = run_batch(d, fault_rows([None] * 4), 12.0, seed=8, record=True)
    phi = tr.rec["phi"]
    assert np.abs(tr.rec["u"]).max() == pytest.approx(0.35)       # the limits were hit
    assert np.abs(phi[-100:]).max() < 0.05


def test_default_disturbance_saturates_under_5_percent_thesis_preset_much_more(d100):
    d = d100
    tr = run_batch(d, fault_rows([None] * 8), 20.0, seed=9)
    assert tr.saturated_frac.max() < 0.05
    dt = design(config.load(overrides={"disturbance": {"preset": "thesis"}}), 100.0)
    tt = run_batch(dt, fault_rows([None] * 8), 20.0, seed=9)
    assert tt.saturated_frac[:, 0].mean() > 0.15


def test_ftc_regulates_abrupt_bias_far_better_than_nominal(d100):
    """Integral of phi^2 after a 0.3 rad aileron bias: the MMST-LQG's median over 10 noisy runs
    against the nominal LQG's. Measured 4.2e-4 here (3.3e-4 and 3.6e-4 with seeds 11, 12;
    3e-5 without noise); asserted <= 1e-3."""
    d = d100
    fr = fault_rows([config.parse_fault_spec("aileron:abrupt@2.0:magnitude=0.3")] * 10)
    ftc = run_batch(d, fr, 10.0, seed=10)
    nom = run_batch(d, fr, 10.0, seed=10, ftc=False)
    assert np.median(ftc.ise_phi) <= 1e-3 * np.median(nom.ise_phi)


def test_fast_drift_is_declared_unrecoverable(d100):
    d = d100
    fr = fault_rows([config.parse_fault_spec("aileron:incipient@1.0:rate=1.0")] * 4)
    tr = run_batch(d, fr, 2.0, seed=11)
    assert tr.unrecoverable.all()
    slow = run_batch(d, fault_rows([config.parse_fault_spec(
        "aileron:incipient@1.0:rate=0.05")] * 4), 2.0, seed=11)
    assert not slow.unrecoverable.any()


@pytest.mark.parametrize("spec,model", [
    ("aileron:abrupt@1.0:magnitude=0.2", "aileron_bias"),
    ("aileron:incipient@1.0:rate=0.1", "aileron_drift"),
    ("rudder:abrupt@1.0:magnitude=0.2", "rudder_bias"),
    (None, "nominal"),
])
def test_mmst_selects_the_matching_model(d100, spec, model):
    """(A stuck surface's model takes over only after a stuck/float classification; that is
    covered by test_fdi and the campaign, and is not certain within 3 s.)"""
    d = d100
    specs = [None if spec is None else config.parse_fault_spec(spec)] * 6
    tr = run_batch(d, fault_rows(specs), 4.0, seed=12, record=True)
    final = tr.rec["controller"][-1]
    names = [d.model_names[i] for i in final]
    assert np.mean([n == model for n in names]) >= 0.8, names


@pytest.mark.parametrize("rate", [200.0, 500.0])
def test_recoverable_bias_is_not_called_unrecoverable_at_high_rates(design_at, rate):
    """A 0.3 rad bias leaves 0.05 rad of aileron: recoverable. Stuck models need a stuck
    classification before they may take over (they used to grab the first switch and saturate
    the surface themselves)."""
    d = design_at(rate)
    fr = fault_rows([config.parse_fault_spec("aileron:abrupt@2:magnitude=0.3")] * 30)
    tr = run_batch(d, fr, 4.0, seed=3, record=True)
    assert not tr.unrecoverable.any()
    stuck = [i for i, n in enumerate(d.model_names) if n.endswith("_stuck")]
    assert not np.isin(tr.rec["controller"], stuck).any()
