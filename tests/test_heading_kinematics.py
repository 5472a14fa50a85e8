"""The heading-kinematics transform in front of the core (``ftc_service.core.heading``): d of
eq. (2) is 0 in level flight, a steady coordinated turn integrates the offset eq. (3) says,
non-finite or extreme inputs stay bounded, and a restart starts from 0."""
from __future__ import annotations

import numpy as np
import pytest

from ftc_service.core.heading import (
    MAX_D_RAD_S,
    HeadingKinematics,
    heading_offset_step,
    heading_rate_excess,
)


def coordinated_turn(omega_rad_s: float, phi: float, theta: float) -> tuple[float, float]:
    """(q, r) rad/s of a steady turn at heading rate omega, bank phi, pitch theta (the Euler
    kinematics inverted: q = omega sin(phi) cos(theta), r = omega cos(phi) cos(theta))."""
    return (omega_rad_s * np.sin(phi) * np.cos(theta), omega_rad_s * np.cos(phi) * np.cos(theta))


def test_level_flight_has_no_excess():
    r = np.linspace(-0.5, 0.5, 11)
    assert np.all(heading_rate_excess(0.0, r, 0.0, 0.0, 1.0) == 0.0)
    # the thesis airframe's linear plant is off entirely (it flies psi_dot = r)
    hk = HeadingKinematics(3, 1.0, enabled=False)
    for _ in range(10):
        c = hk.update(np.full(3, 0.1), np.full(3, 0.2), np.full(3, 0.5), np.zeros(3), 0.01)
    assert np.all(c == 0.0)


def test_steady_coordinated_turn_integrates_the_offset():
    omega, phi, theta, a42, dt, n = 0.2, np.radians(30.0), np.radians(3.0), 1.0 / np.cos(
        np.radians(3.0)), 0.01, 1001
    q, r = coordinated_turn(omega, phi, theta)
    d = heading_rate_excess(q, r, phi, theta, a42)
    assert np.isclose(d, omega - a42 * r, rtol=0, atol=1e-14)     # psi_dot of (1) is omega
    hk = HeadingKinematics(2, a42)     # row 1: the mirror turn (q > 0 in both)
    for _ in range(n):
        c = hk.update(np.array([q, q]), np.array([r, -r]), np.array([phi, -phi]),
                      np.full(2, theta), dt)
    want = (omega - a42 * omega * np.cos(phi) * np.cos(theta)) * (n - 1) * dt   # 10 s turning
    assert np.allclose(c, [want, -want], rtol=1e-12, atol=0)
    assert 0.2 < want < 0.3          # ~ omega (1 - cos 30 deg) 10 s = 0.27 rad
    # the psi the core sees then turns at a42 r, as the design model says
    psi = omega * (n - 1) * dt
    assert np.isclose(psi - c[0], a42 * r * (n - 1) * dt, rtol=1e-12)
    hk.reset(np.array([True, False]))
    assert hk.offset_rad[0] == 0.0 and np.isclose(hk.offset_rad[1], -want, rtol=1e-12, atol=0)
    c = hk.update(np.array([q, q]), np.array([r, -r]), np.array([phi, -phi]),
                  np.full(2, theta), dt)
    assert c[0] == 0.0                   # no previous d after a restart: nothing integrated


def test_trapezoid_and_bounds():
    c, d = heading_offset_step(np.zeros(1), np.full(1, np.nan), 0.1, 0.0, 0.5, 0.0, 0.01)
    assert c[0] == 0.0 and np.isclose(float(d), 0.1 * np.sin(0.5))
    c2, _ = heading_offset_step(c, d, 0.3, 0.0, 0.5, 0.0, 0.01)
    assert np.isclose(c2[0], 0.5 * (0.1 + 0.3) * np.sin(0.5) * 0.01)
    bad = heading_rate_excess(np.array([np.nan, np.inf, 1e9, 1.0]), 0.0, 1.0,
                              np.array([0.0, 0.0, 0.0, np.pi / 2]))
    assert np.all(np.isfinite(bad)) and np.all(np.abs(bad) <= MAX_D_RAD_S)
    assert bad[0] == 0.0 and bad[1] == 0.0


# --- the turn kinematics as a known input (heading.TurnKinematics, Core.shift_prediction)

def test_turn_rate_excess_is_zero_level_and_the_gravity_and_roll_terms_in_a_bank():
    """w of eqs. (4)-(5): 0 at phi = 0 (q = r = 0 too: the trim); in a 30 deg bank at
    theta0 the v row gets g cos(theta) sin(phi) - A[0, 3] phi and the phi row the roll
    kinematics; non-finite rows are 0."""
    from ftc_service.core.heading import G0_M_S2, turn_rate_excess
    th0 = 0.054
    A = np.zeros((5, 5))
    A[0, 3], A[3, 1], A[3, 2], A[4, 2] = G0_M_S2 * np.cos(th0), 1.0, np.tan(th0), 1 / np.cos(th0)
    assert np.all(turn_rate_excess(0.0, 0.0, 0.0, th0, A) == 0.0)
    phi = np.radians(30.0)
    q, r = coordinated_turn(0.246, phi, th0)
    w = turn_rate_excess(q, r, phi, th0, A)[0]
    assert w[0] == pytest.approx(G0_M_S2 * np.cos(th0) * (np.sin(phi) - phi), rel=1e-12)
    assert -0.25 < w[0] < -0.2                         # m/s^2: the measured v-row error
    assert w[3] == pytest.approx(np.tan(th0) * (q * np.sin(phi) + r * np.cos(phi) - r))
    assert w[1] == w[2] == w[4] == 0.0
    assert np.all(turn_rate_excess([np.nan], [0.1], [0.5], [0.0], A) == 0.0)
    assert np.all(np.isfinite(turn_rate_excess(1e300, 1e300, 1.0, 1.5707963, A)))


def test_shift_prediction_moves_every_plant_prediction_alike_in_both_backends():
    """``Core.shift_prediction`` adds dx to the first n states of the observer's and every
    bank model's prediction, the numpy reference and the compiled kernel alike (one state);
    the next step's innovation shows it; non-finite or deselected rows are untouched."""
    import config
    from aerosonde.linearise import airframe_config
    from ftc_service.core import Core, backend
    from ftc_service.core.design import design
    from ftc_service.core.heading import TurnKinematics
    d = design(airframe_config(config.load(), "aerosonde").cfg, 100.0)
    tk = TurnKinematics(np.asarray(d.cfg.model.A, float), d.model.T_s)
    dx = tk.increment(np.full(3, 0.12), np.full(3, 0.21), np.full(3, 0.52), np.full(3, 0.06))
    assert np.abs(dx[:, 0]).max() > 1e-3 and np.all(dx[0] == dx[1])
    dx[2] = np.nan
    outs = []
    kernel = backend.load().backend == "numba"
    for be in ["numpy"] + (["numba"] if kernel else []):
        core = Core(d, 3, backend="numpy" if be == "numpy" else None)
        assert core.backend == be
        y = np.zeros((3, 5))
        for _ in range(3):
            core.step(y)
        x0, X0 = core.xhat.copy(), core.X.copy()
        core.shift_prediction(dx, rows=np.array([True, False, True]))
        n = d.model.n
        assert np.allclose(core.xhat[0, :n] - x0[0, :n], dx[0], rtol=0, atol=1e-15)
        assert np.all(core.xhat[1:] == x0[1:]) and np.all(core.X[1:] == X0[1:])
        assert np.all(core.xhat[0, n:] == x0[0, n:])         # the gust states: not moved
        outs.append(core.step(y).innovation.copy())
    for o in outs[1:]:
        assert np.allclose(o, outs[0], rtol=0, atol=1e-12)
    assert np.abs(outs[0][0] - outs[0][1]).max() > 1e-3         # the shifted row saw it


def test_inertial_coupling_of_a_steady_turn_from_the_aircraft_inertias():
    """w_p, w_r of eq. (7) (``inertial_coupling``): 0 without rates, the Beard & McLain
    Gamma terms with them (the Aerosonde's inertias: in a 30 deg bank turn at 23 m/s, w_p
    ~ -0.02 rad/s^2), 0 for non-finite readings; ``TurnKinematics`` puts them on the p and r
    rows only with inertias and a roll rate, and not at all when disabled."""
    from ftc_service.core.heading import TurnKinematics, inertial_coupling
    J = (0.8244, 1.135, 1.759, 0.1204)
    assert np.all(inertial_coupling(0.0, 0.0, 0.0, J) == 0.0)
    gam = J[0] * J[2] - J[3] ** 2
    g1 = J[3] * (J[0] - J[1] + J[2]) / gam
    g2 = (J[2] * (J[2] - J[1]) + J[3] ** 2) / gam
    g7 = ((J[0] - J[1]) * J[0] + J[3] ** 2) / gam
    p, q, r = 0.05, *coordinated_turn(9.80665 * np.tan(np.radians(30)) / 23.0,
                                      np.radians(30), 0.0)
    w = inertial_coupling(p, q, r, J)[0]
    assert w[0] == pytest.approx(g1 * p * q - g2 * q * r, rel=1e-12)
    assert w[1] == pytest.approx(g7 * p * q - g1 * q * r, rel=1e-12)
    assert -0.025 < inertial_coupling(0.0, q, r, J)[0, 0] < -0.015
    assert np.all(inertial_coupling([np.nan], [0.1], [0.2], J) == 0.0)
    A = -np.eye(5)
    with_j = TurnKinematics(A, 0.01, inertia_kg_m2=J)
    dx = with_j.increment(q, r, np.radians(30), 0.0, p)
    dx0 = TurnKinematics(A, 0.01).increment(q, r, np.radians(30), 0.0, p)
    G = with_j.G
    assert np.allclose(dx - dx0, np.array([0.0, w[0], w[1], 0.0, 0.0]) @ G.T, rtol=0,
                       atol=1e-15)
    assert np.all(with_j.increment(q, r, np.radians(30), 0.0) == dx0)    # no p: left out
    assert np.all(TurnKinematics(A, 0.01, enabled=False, inertia_kg_m2=J).increment(
        q, r, 0.5, 0.0, p) == 0.0)


def test_the_jsbsim_design_carries_the_aircraft_inertias():
    """``aerosonde.linearise`` exports the Aerosonde's body inertias (its aircraft file:
    Jx 0.8244, Jy 1.135, Jz 1.759, Jxz 0.1204 kg m^2 in Beard & McLain's signs) into the
    design's ``[model] inertia_kg_m2``; the thesis configuration has none; a bad tensor is
    refused naming the key."""
    import config
    from aerosonde.linearise import airframe_config
    J = airframe_config(config.load(), "aerosonde").cfg.model.inertia_kg_m2
    assert np.allclose(J, (0.8244, 1.135, 1.759, 0.1204), rtol=2e-3, atol=0)
    assert config.load().model.inertia_kg_m2 == ()
    with pytest.raises(config.ConfigError, match="inertia_kg_m2"):
        config.load(overrides={"model": {"inertia_kg_m2": [1.0, 1.0, 1.0, 2.0]}})

