"""A fault declared on the Kalman residual (the JSBSim airframes' detector) stays declared while
it lasts: one ``fault_detected`` per fault episode, no clear and re-declaration while the fault
is still there (``Design.clear_on_nominal``, ``engine.Core._decide``). Real JSBSim Aerosonde,
calm air, closed loop through the core (the service's reconfiguration on)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import config
from aerosonde.linearise import airframe_config
from ftc_service.core import KINDS
from ftc_service.core.design import design
from ftc_service.evaluation.scenario import Flight, fault_rows, run_batch

ROWS = 6
ONSET_S = 1.0
SECONDS = 6.5      # a 0.05 rad aileron step is found ~2 s after onset in calm air


@pytest.fixture(scope="module")
def jsbsim_design(cfg):
    return design(airframe_config(cfg, "aerosonde").cfg, 100.0)


def _fly(d, spec):
    fr = fault_rows([config.parse_fault_spec(spec)] * ROWS)
    return run_batch(d, fr, SECONDS, seed=11, flight=Flight("aerosonde", "none"))


@pytest.mark.timeout(900)
@pytest.mark.parametrize("spec", ["aileron:abrupt@1.0:magnitude=0.05",
                                  "aileron:abrupt@1.0:magnitude=0.1"])
def test_a_persistent_fault_is_declared_once(jsbsim_design, spec):
    d = jsbsim_design
    assert d.clear_on_nominal and d.cfg.observer.residual == "kalman"
    tr = _fly(d, spec)
    found = np.isfinite(tr.first_detection_s)
    assert found.all(), tr.first_detection_s
    assert (tr.false_alarms == 0).all()
    # every row: one declaration, still standing at the end (each detection after the first
    # would be a clear and a re-declaration of the same fault)
    assert (tr.detections == 1).all(), tr.detections
    assert (tr.actuator_at_declaration == 0).all()
    # the kind named by the declaration: the GLR's best shape, a step (design.glr_kind)
    assert (tr.kind_at_declaration == KINDS.index("abrupt")).all(), tr.kind_at_declaration


@pytest.mark.timeout(900)
def test_a_drift_is_named_a_drift_at_declaration(jsbsim_design):
    """A slow aileron drift (0.05 rad/s) is declared with the kind of the GLR's ramp signature
    (``[sprt] glr_shapes``): ``incipient`` in the ``fault_detected`` alert itself, where the
    classification window's verdict needs a second more."""
    d = jsbsim_design
    assert d.glr_kind is not None and KINDS.index("incipient") in d.glr_kind
    tr = _fly(d, "aileron:incipient@1.0:rate=0.05")
    assert np.isfinite(tr.first_detection_s).all(), tr.first_detection_s
    assert (tr.false_alarms == 0).all() and (tr.actuator_at_declaration == 0).all()
    # declared ~1.3 s after onset since the rate-gust model (aerosonde.linearise.rate_gusts;
    # ~1.5 s before, all 6 rows named incipient): 5 of these 6 rows named incipient, one abrupt
    # (less of the ramp seen when declared)
    named = tr.kind_at_declaration == KINDS.index("incipient")
    assert named.sum() >= ROWS - 1, tr.kind_at_declaration


@pytest.mark.timeout(900)
def test_without_the_rule_the_fault_flaps(jsbsim_design):
    """The test above can fail: the quiet-residual clear alone (the left-EA rule) clears the
    0.05 rad step and declares it again. With the exact Kalman start (``[observer]
    kalman_start``, the default) the re-seed after a clear normalises the first innovations by
    their own S_k, so the re-declaration comes seconds later (these rows: 1 declaration in
    6.5 s, 2 in 12 s; with the steady gain 6-7 in 6.5 s): flown 12 s here."""
    d = dataclasses.replace(jsbsim_design, clear_on_nominal=False)
    fr = fault_rows([config.parse_fault_spec("aileron:abrupt@1.0:magnitude=0.05")] * ROWS)
    tr = run_batch(d, fr, 12.0, seed=11, flight=Flight("aerosonde", "none"))
    assert (tr.detections >= 2).sum() >= ROWS // 2, tr.detections


@pytest.mark.timeout(900)
def test_the_step_glr_finds_a_small_aileron_step_sooner(cfg, jsbsim_design):
    """The step GLR beside the SPRT (``[sprt] glr_window_s``, on by default for the Kalman
    residual) finds a 0.05 rad aileron step in calm air well before the SPRT alone (measured on
    16 replayed flights before ``[robust] kalman_bound``: median 540 ms against 1990 ms; with
    the bound's default 0.1 the SPRT alone finds it in 1 of these 6 flights within the 5.5 s
    after onset: a row it misses counts as those 5.5 s), and names the aileron."""
    d = jsbsim_design
    assert d.glr_psi is not None
    with_glr = _fly(d, "aileron:abrupt@1.0:magnitude=0.05")
    off = airframe_config(cfg, "aerosonde").cfg
    off = off.replace(sprt=dataclasses.replace(off.sprt, glr_window_s=0.0))
    d_off = design(off, 100.0)
    assert d_off.glr_psi is None
    sprt_only = _fly(d_off, "aileron:abrupt@1.0:magnitude=0.05")
    a = with_glr.first_detection_s - ONSET_S
    b = sprt_only.first_detection_s - ONSET_S
    print("delays with the GLR", a, "SPRT alone", b)
    assert np.isfinite(a).all()
    b = np.where(np.isfinite(b), b, SECONDS - ONSET_S)     # not found in the flight: its end
    assert (with_glr.false_alarms == 0).all() and (with_glr.actuator_at_declaration == 0).all()
    assert np.median(a) < 0.5 * np.median(b), (a, b)
