"""The simulator (sim_bridge) and the offline evaluator (ftc_service.evaluation.scenario) fly the
same vehicle: for the same commands and faults they produce the same surface deflections,
sub-step by sub-step, for every fault kind (and the same states, up to round-off)."""
from __future__ import annotations

import dataclasses
import logging

import numpy as np
import pytest

import config
from ftc_service.core.design import design
from ftc_service.evaluation.scenario import fault_rows, run_batch, vehicle
from sim_bridge.sim import SimOptions, build_vehicle

RATE = 100.0
LIM = 0.35            # [actuators] limit_rad of the default configuration, both surfaces
# every kind, both surfaces, onsets on and off the sample grid (sub-steps are 1 ms)
SPECS = ["aileron:abrupt@0.2:magnitude=0.3",
         "rudder:incipient@0.205:rate=2.0",
         "aileron:intermittent@0.2:amplitude=0.3,period=0.05,width=0.0125",
         "rudder:intermittent@0.1037:amplitude=-0.2,period=0.031,width=0.004",
         "aileron:stuck@0.3",
         "rudder:stuck@0.3035",
         "rudder:float@0.25",
         "aileron:loss@0.2:factor=0.4",
         "rudder:abrupt@0.4437:magnitude=-0.1"]


def with_rate_limits(cfg, rl):
    return dataclasses.replace(cfg, actuators=dataclasses.replace(cfg.actuators,
                                                                  rate_limit_rad_s=rl))


def sim_replay(cfg, spec: str, norm: np.ndarray):
    """Fly the simulator's vehicle (sans-IO, lockstep timing, noise off) with the normalised
    commands ``norm`` (K, 2) (as HIL_ACTUATOR_CONTROLS carries them; the vehicle holds
    norm * limit), the one answering each sample; returns the sub-step deflections (K, N, 2)
    and states (K, n)."""
    logging.getLogger("sim_bridge").setLevel(logging.ERROR)
    veh, _ = build_vehicle(cfg, SimOptions(rate_hz=RATE, lockstep=True, noise=False,
                                           faults=[config.parse_fault_spec(spec)]))
    N = veh.N
    caught = []
    fly = veh.plant.fly

    def spy(deltas):
        caught.append(np.broadcast_to(np.asarray(deltas, float).reshape(-1, 2), (N, 2)).copy())
        return fly(deltas)

    veh.plant.fly = spy                 # type: ignore[method-assign]  # spy on this instance
    xs = []
    veh.start()
    for k, w in enumerate(norm):
        r = veh.apply_command((float(w[0]), float(w[1])), veh.stamp_usec(k), veh.t_of(k))
        assert r.accepted and r.answers
        veh.fly_period()
        xs.append(veh.plant.truth_state().copy())
    return np.array(caught), np.array(xs)


def evaluator_replay(d, specs, commands: np.ndarray):
    """Fly the evaluator's vehicle (the one run_batch builds) with ``commands`` (K, B, 2) and no
    disturbance; returns the sub-step deflections (K, B, N, 2) and states (K, B, n)."""
    veh = vehicle(d, fault_rows([config.parse_fault_spec(s) for s in specs]))
    N = veh.N
    period = veh.surfaces.period
    caught = []

    def spy(t, u):
        first, rows, seq = period(t, u)
        full = np.repeat(first[:, None, :], N, axis=1)
        full[rows] = seq.transpose(1, 0, 2)
        caught.append(full)
        return first, rows, seq

    veh.surfaces.period = spy           # type: ignore[method-assign]  # spy on this instance
    xs = []
    for k, u in enumerate(commands):
        veh.advance(k, u, np.zeros((len(specs), veh.plant.E.shape[1])))
        xs.append(veh.x.copy())
    return np.array(caught), np.array(xs)


def commands(K: int, B: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(K)[:, None, None] / RATE
    u = 0.25 * np.sin(2 * np.pi * (1.0 + rng.uniform(0, 3, (1, B, 2))) * t)
    return np.clip(u + rng.normal(0, 0.05, (K, B, 2)), -0.35, 0.35)


@pytest.mark.parametrize("rate_limits", [None, (1.5, 0.8)], ids=["no-rate-limit", "rate-limit"])
def test_same_deflections_sub_step_by_sub_step(cfg, d100, rate_limits):
    c = cfg if rate_limits is None else with_rate_limits(cfg, rate_limits)
    d = d100 if rate_limits is None else design(c, RATE)
    K = 60
    w = commands(K, len(SPECS), seed=1) / LIM
    ev_d, ev_x = evaluator_replay(d, SPECS, w * LIM)          # the commands the vehicle holds
    for i, spec in enumerate(SPECS):
        sim_d, sim_x = sim_replay(c, spec, w[:, i])
        np.testing.assert_array_equal(sim_d, ev_d[:, i], err_msg=spec)
        np.testing.assert_allclose(sim_x, ev_x[:, i], rtol=1e-11, atol=1e-13, err_msg=spec)
        assert np.ptp(sim_d[:, :, 0]) + np.ptp(sim_d[:, :, 1]) > 0.1     # not a trivial flight
    if rate_limits is not None:     # the rate limit did bind (a float drops to 0 at once)
        moving = [i for i, s in enumerate(SPECS) if ":float@" not in s]
        steps = np.abs(np.diff(ev_d[:, moving].transpose(1, 0, 2, 3).reshape(len(moving), -1, 2),
                               axis=1))
        assert np.isclose(steps[..., 0].max(), 1.5e-3) and np.isclose(steps[..., 1].max(), 8e-4)


def test_stuck_is_the_deflection_held_before_onset_on_both_sides(cfg, d100):
    """The one definition: a stuck at a sample boundary freezes what the previous period flew
    (the evaluator used to freeze the command at onset)."""
    K = 50
    u = np.zeros((K, 1, 2))
    u[:, 0, 0] = (np.linspace(-0.3, 0.3, K) / LIM) * LIM     # what the vehicle holds
    spec = "aileron:stuck@0.3"
    ev_d, _ = evaluator_replay(d100, [spec], u)
    sim_d, _ = sim_replay(cfg, spec, u[:, 0] / LIM)
    k = 30
    assert np.all(ev_d[k:, 0, :, 0] == u[k - 1, 0, 0]) and u[k - 1, 0, 0] != u[k, 0, 0]
    np.testing.assert_array_equal(sim_d, ev_d[:, 0])


@pytest.mark.parametrize("noise", [True, False], ids=["noise", "noise-free"])
def test_run_batch_commands_replayed_in_the_simulator(cfg, noise):
    """run_batch's own closed loop (core in the loop): its recorded commands, flown by the
    simulator, give the mean deflections run_batch recorded (and, noise-free, its roll angle)."""
    c = dataclasses.replace(cfg, model=dataclasses.replace(
        cfg.model, initial_state=[0.5, 0.05, -0.02, 0.04, 0.0]))   # excite a noise-free flight
    d = design(c, RATE)
    tr = run_batch(d, fault_rows([config.parse_fault_spec(s) for s in SPECS]), 0.6, seed=3,
                   noise=noise, record=True)
    for i, spec in enumerate(SPECS):
        sim_d, sim_x = sim_replay(c, spec, tr.rec["u"][:, i] / LIM)
        np.testing.assert_allclose(sim_d.mean(axis=1), tr.rec["delta"][:, i], rtol=0, atol=1e-15,
                                   err_msg=spec)
        if not noise:
            np.testing.assert_allclose(sim_x[:, 3], tr.rec["phi"][:, i], rtol=1e-10, atol=1e-13,
                                       err_msg=spec)
        assert np.abs(tr.rec["u"][:, i]).max() > 1e-3
