"""Reference tracking (issue 14): heading and roll setpoints followed by the bank's LQG laws with
integral action (``ftc_service.core.lqg`` "Tracking", ``Core.set_setpoint``).

Settling, as asserted here: the tracking error (tracked state - setpoint, the active model's
estimate; ``StepResult.tracking_error``) and the true heading error of the plant are within 3 deg
from ``SETTLE_S`` after the step to the end of the run. Figures (``python tests/test_tracking.py``
prints them): on the linear plant without disturbance or sensor noise, a 30 deg heading step
at 100 Hz is within 3 deg 3.70 s after the step and stays there, peak bank 26.0 deg, peak
sideslip 2.26 deg, no detection (before the setpoint prefilter and the looser sideslip weight
of ``[tracking]``: 3.26 s, 0.27 deg; the tighter weight made the rudder chase the sideslip
reading's noise, README "Reference tracking"); the same through a 0.1 rad aileron or
rudder bias, an aileron stuck or floating, a halved aileron or a rudder drift at 12 s. With the
default (light) disturbance the heading wanders by ~2 deg rms about its setpoint, as it does
about 0 in regulation (the thesis's E puts the disturbance into psi itself): there the test
asserts the mean error and no false alarm.
"""
from __future__ import annotations

import numpy as np
import pytest

import config
from ftc_service.core import Core, lqg
from ftc_service.core.design import design
from ftc_service.evaluation.scenario import fault_rows, run_batch

STEP_DEG = 30.0
STEP_AT_S = 5.0
SETTLE_S = 5.0          # asserted; measured 3.70 s at 100 Hz (module docstring)
BETA_MAX_DEG = 3.0      # asserted peak sideslip of the turn; measured 2.26 deg
TOL_DEG = 3.0


def settle_time_s(t: np.ndarray, err_deg: np.ndarray, t0: float, tol: float = TOL_DEG
                  ) -> np.ndarray:
    """(rows,) time after ``t0`` from which |err| <= tol to the end (0 if always within)."""
    bad = (np.abs(err_deg) > tol) & (t[:, None] >= t0)
    out = np.zeros(err_deg.shape[1])
    for j in range(err_deg.shape[1]):
        idx = np.nonzero(bad[:, j])[0]
        out[j] = t[idx[-1]] + (t[1] - t[0]) - t0 if idx.size else 0.0
    return out


@pytest.mark.parametrize("rate", [100.0, 250.0, 1000.0])
def test_every_tracking_law_closes_a_stable_sampled_loop(design_at, rate):
    """Each bank model's heading and roll law (with its integral state) on the sampled plant,
    a stuck model's on the plant with that surface's column gone: spectral radius < 1 (the
    roll law's free heading integrator, eigenvalue 1 within 1e-6, left out)."""
    d = design_at(rate)
    for bm in d.bank:
        true_B = d.model.B_d.copy()
        if bm.kind == "stuck":
            true_B[:, bm.actuator] = 0.0
            assert np.all(bm.Kt[:, bm.actuator] == 0.0) and np.all(bm.kz[:, bm.actuator] == 0)
        for mode in range(len(lqg.TRACK_MODES)):
            assert np.abs(bm.kz[mode]).max() > 0, (bm.name, mode)        # integral action
            rho = lqg.tracking_spectral_radius(d.model, bm, mode, true_B)
            assert rho < 1.0, (bm.name, lqg.TRACK_MODES[mode], rho)
        assert np.all(bm.Kt[1][:, lqg.I_PSI] == 0.0)          # the roll law leaves psi free


def _step(d, specs, seconds, noise, seed=1, mode="heading", deg=STEP_DEG):
    return run_batch(d, fault_rows([config.parse_fault_spec(s) if s else None for s in specs]),
                     seconds, seed=seed, record=True, noise=noise,
                     setpoints=[(STEP_AT_S, mode, np.radians(deg))])


@pytest.mark.parametrize("rate", [100.0, 1000.0])
def test_heading_step_settles_within_3_deg_linear_plant(design_at, rate):
    d = design_at(rate)
    tr = _step(d, [None], STEP_AT_S + 20.0, noise=False)
    te = np.degrees(tr.rec["tracking_error"])
    true_err = np.degrees(tr.rec["psi"]) - STEP_DEG
    after = tr.t >= STEP_AT_S
    assert settle_time_s(tr.t, te, STEP_AT_S).max() <= SETTLE_S
    assert settle_time_s(tr.t, true_err, STEP_AT_S).max() <= SETTLE_S
    assert np.abs(true_err[-1]).max() < 0.5                       # the integral takes it home
    assert np.degrees(np.abs(tr.rec["phi"])).max() < 30.0         # banks no further than 30 deg
    assert np.degrees(np.abs(tr.rec["beta"][after])).max() < BETA_MAX_DEG
    assert tr.detections.sum() == 0 and not tr.rec["fault"].any()


def test_heading_tracked_through_faults_and_reconfiguration(d100):
    """A fault at 12 s (7 s after the 30 deg step): detected, the bank switches, the heading
    stays within 3 deg (no disturbance or sensor noise: what is left is the fault's)."""
    specs = ["aileron:abrupt@12:magnitude=0.1", "rudder:abrupt@12:magnitude=0.1",
             "aileron:stuck@12", "aileron:float@12", "aileron:loss@12:factor=0.5",
             "rudder:incipient@12:rate=0.01"]
    tr = _step(d100, specs, 40.0, noise=False)
    te = np.degrees(tr.rec["tracking_error"])
    assert settle_time_s(tr.t, te, STEP_AT_S).max() <= SETTLE_S, settle_time_s(tr.t, te, 5.0)
    assert np.abs(te[-1]).max() < 0.5
    assert tr.false_alarms.sum() == 0
    for j in (0, 1, 5):                                   # the additive faults reconfigure
        assert tr.first_detection_s[j] < 14.0, specs[j]
        assert tr.actuator_at_detection[j] == (1 if specs[j].startswith("rudder") else 0)
        assert tr.rec["controller"][-1, j] != 0, specs[j]


def test_controller_switches_while_tracking_are_bumpless(d100):
    """Faults 10 s into a 30 deg heading hold: at every controller switch the command moves by
    no more than 0.01 rad in that sample (measured 0.0053 rad; the blended offset of the
    switch carries the tracking terms too), against 0.019 rad elsewhere after the faults."""
    specs = ["aileron:abrupt@12:magnitude=0.1", "rudder:abrupt@12:magnitude=0.1",
             "rudder:incipient@12:rate=0.01"]
    tr = run_batch(d100, fault_rows([config.parse_fault_spec(s) for s in specs]), 20.0, seed=2,
                   record=True, noise=False, setpoints=[(2.0, "heading", np.radians(30.0))])
    du = np.abs(np.diff(tr.rec["u"], axis=0)).max(axis=2)
    c = tr.rec["controller"]
    sw = c[1:] != c[:-1]
    assert sw.sum() >= 3 and np.all(sw.any(axis=0))
    assert du[sw].max() <= 0.01, du[sw]


def test_heading_step_with_disturbance_no_false_alarm(d100):
    """Default (light) disturbance and sensor noise, 16 runs: no detection in 40 s with a 30 deg
    step; the error averages out (|mean| < 1 deg over the last 20 s of all runs) and wanders no
    more than the heading does in regulation about 0 (rms within 1.3 times)."""
    tr = _step(d100, [None] * 16, 40.0, noise=True, seed=4)
    assert tr.detections.sum() == 0
    late = tr.t >= 20.0
    te = np.degrees(tr.rec["tracking_error"][late])
    reg = run_batch(d100, fault_rows([None] * 16), 40.0, seed=4, record=True)
    psi_reg = np.degrees(reg.rec["psi"][late])
    assert abs(te.mean()) < 1.0
    assert np.sqrt((te ** 2).mean()) <= 1.3 * np.sqrt((psi_reg ** 2).mean())


def test_roll_step_is_tracked_and_turns(d100):
    """A 20 deg roll setpoint: phi within 1 deg 5 s after the step; the aircraft turns (the
    heading is free: it ramps at about g tan(phi) / V)."""
    tr = _step(d100, [None], 15.0, noise=False, mode="roll", deg=20.0)
    phi_err = np.degrees(tr.rec["phi"]) - 20.0
    assert settle_time_s(tr.t, phi_err, STEP_AT_S, tol=1.0).max() <= SETTLE_S
    assert np.abs(np.degrees(tr.rec["tracking_error"][-1])).max() < 1.0
    psi = tr.rec["psi"][:, 0]
    assert abs(psi[-1] - psi[-200]) > 0.05          # still turning 2 s before the end
    assert tr.detections.sum() == 0


def test_setpoint_validation_reset_and_regulation_unchanged(d100):
    """Bad setpoints raise; a reset keeps the setpoint (its integral restarts); a core whose
    setpoint was cleared steps exactly as one never given any (regulation to zero)."""
    core = Core(d100, 2, backend="numpy")
    with pytest.raises(ValueError):
        core.set_setpoint("pitch", 0.1)
    with pytest.raises(ValueError):
        core.set_setpoint("heading", float("nan"))
    with pytest.raises(ValueError):
        core.set_setpoint("roll", d100.cfg.tracking.max_roll_rad + 1e-3)
    core.set_setpoint("heading", 7.0, rows=np.array([True, False]))
    assert core.setpoint(0) == ("heading", 7.0) and core.setpoint(1) == (None, 0.0)
    core.trk_z[...] = 0.3
    core.reset()
    assert core.setpoint(0) == ("heading", 7.0) and np.all(core.trk_z == 0.0)
    for backend in ("numpy", None):
        a = Core(d100, 3, backend=backend)
        b = Core(d100, 3, backend=backend)
        b.set_setpoint("roll", 0.2)
        b.set_setpoint(None)
        rng = np.random.default_rng(0)
        for _ in range(50):
            y = rng.standard_normal((3, 5)) * 0.01
            ra, rb = a.step(y), b.step(y)
            assert np.array_equal(ra.u, rb.u) and np.array_equal(ra.residual, rb.residual)
            assert np.all(rb.tracking_error == 0.0)


def test_heading_error_is_wrapped(d100):
    """A setpoint one turn away is the same heading: 30 deg and 390 deg fly the same loop."""
    a = _step(d100, [None], 12.0, noise=False)
    b = _step(d100, [None], 12.0, noise=False, deg=STEP_DEG + 360.0)
    assert np.allclose(a.rec["u"], b.rec["u"], atol=1e-9)


if __name__ == "__main__":           # the figures of the module docstring
    d = design(config.load(), 100.0)
    tr = _step(d, [None], 25.0, noise=False)
    te = np.degrees(tr.rec["tracking_error"])
    after = tr.t >= STEP_AT_S
    print(f"30 deg heading step, linear plant, 100 Hz, no noise: within 3 deg "
          f"{settle_time_s(tr.t, te, STEP_AT_S)[0]:.2f} s after the step; peak bank "
          f"{np.degrees(np.abs(tr.rec['phi'])).max():.1f} deg; peak sideslip "
          f"{np.degrees(np.abs(tr.rec['beta'][after])).max():.2f} deg; "
          f"detections {int(tr.detections.sum())}")
