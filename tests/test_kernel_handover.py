"""A core built while the process's kernel is to be loaded when needed
(``backend.load_when_needed``, ``FTC_KERNEL`` auto) steps with the numpy reference, has the load
started after its first step, then moves to the compiled kernel at its first step after the
load, its state carried over (``Core._take_kernel``).

The load under way is a starter that does nothing and the decision not yet published; the
kernel itself is the one this process loaded. From the hand-over on, the core
must fly as the reference does: every decision identical, every number within 1e-8 of the
signal's largest magnitude (the free-flight property of tests/test_kernel.py)."""
from __future__ import annotations

import numpy as np
import pytest

import config
from ftc_service.core import Core, backend
from ftc_service.core.design import design
from ftc_service.evaluation.scenario import fault_rows, vehicle

SPECS = [None, "aileron:abrupt@0.5:magnitude=0.3", "rudder:stuck@0.5",
         "aileron:intermittent@0.5:amplitude=0.2,period=0.6,width=0.25"]
DECISIONS = ("fault", "actuator", "isolated", "kind", "channels", "controller", "switched_from",
             "events", "tested")
NUMBERS = ("u", "residual", "innovation", "sprt", "fault_estimate", "bound")


@pytest.fixture
def loading(monkeypatch):
    """The kernel "still loading": no decision published; yields a function that publishes the
    real decision (the load finishing)."""
    st = backend.load()
    if st.backend != "numba":
        pytest.fail(f"the compiled kernel did not load in the test process: {st.line}")
    monkeypatch.delenv(backend.ENV, raising=False)
    monkeypatch.setattr(backend, "_STATUS", None)
    monkeypatch.setattr(backend, "_LOADING", False)
    monkeypatch.setattr(backend, "_WHEN_NEEDED", [])
    backend.load_when_needed(lambda: None)

    def finish():
        backend._STATUS = st
        backend._LOADING = False
    yield finish


def test_a_core_built_during_the_load_flies_numpy_then_the_kernel(loading):
    rate = 100.0
    d = design(config.load(), rate)
    B = len(SPECS)
    veh = vehicle(d, fault_rows([config.parse_fault_spec(s) if s else None for s in SPECS]))
    assert backend.requested()
    late = Core(d, B)                       # built before the kernel loads: does not wait
    ref = Core(d, B, backend="numpy")
    assert late.backend == "numpy"
    rng = np.random.default_rng(5)
    std_v = np.asarray(d.cfg.sensor_noise.std, float)
    std_d = np.sqrt(np.asarray(d.cfg.disturbance.psd, float) * rate)
    hand_over = int(0.8 * rate)            # after the faults' onset: a state with a history
    peak = {k: 0.0 for k in NUMBERS}
    worst = {k: 0.0 for k in NUMBERS}
    declared = np.zeros(B, bool)
    for k in range(int(1.6 * rate)):
        if k == hand_over:
            loading()
        y = veh.output() + rng.standard_normal((B, d.model.m)) * std_v
        a, b = ref.step(y), late.step(y)
        assert late.backend == ("numpy" if k < hand_over else "numba"), k
        for name in DECISIONS:
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        for name in NUMBERS:
            va, vb = np.asarray(getattr(a, name), float), np.asarray(getattr(b, name), float)
            peak[name] = max(peak[name], float(np.max(np.abs(va), initial=0.0)))
            worst[name] = max(worst[name], float(np.max(np.abs(va - vb), initial=0.0)))
            if k < hand_over:
                np.testing.assert_array_equal(va, vb, err_msg=name)   # both the reference
        declared |= a.fault
        veh.advance(k, a.u, rng.standard_normal((B, 2)) * std_d)
    assert late.state.buffers is not None          # the kernel's flat state now
    for name in NUMBERS:
        assert worst[name] <= 1e-8 * max(peak[name], 1e-300), (name, worst[name], peak[name])
    assert declared[1:].all()                      # every faulted row declared its fault


def test_a_load_asked_for_starts_after_the_first_step(monkeypatch):
    """``backend.load_when_needed(start)``: the first core built calls ``start`` after its first
    step (not before: the first command is not delayed by the load), once, and flies on the
    numpy reference until the load has finished."""
    st = backend.load()
    if st.backend != "numba":
        pytest.fail(f"the compiled kernel did not load in the test process: {st.line}")
    monkeypatch.delenv(backend.ENV, raising=False)
    monkeypatch.setattr(backend, "_STATUS", None)
    monkeypatch.setattr(backend, "_WHEN_NEEDED", [])
    started = []
    backend.load_when_needed(lambda: started.append(1))
    d = design(config.load(), 100.0)
    core = Core(d, 1)
    assert core.backend == "numpy" and not started
    y = np.zeros((1, 5))
    core.step(y)
    assert not started
    core.step(y)
    assert started == [1] and backend.loading() and core.backend == "numpy"
    core.step(y)
    assert started == [1]
    monkeypatch.setattr(backend, "_STATUS", st)         # the load finished
    monkeypatch.setattr(backend, "_LOADING", False)
    core.step(y)
    assert core.backend == "numba"


def test_without_a_load_under_way_the_core_waits_for_the_decision():
    """Not loading (the evaluator, a test): the core loads the kernel itself and starts on it."""
    assert not backend.loading()
    d = design(config.load(), 100.0)
    assert Core(d, 1).backend == backend.load().backend
