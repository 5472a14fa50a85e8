"""The heading-kinematics transform in front of the core (``ftc_service.core.heading``): d of
eq. (2) is 0 in level flight, a steady coordinated turn integrates the offset eq. (3) says,
non-finite or extreme inputs stay bounded, and a restart starts from 0."""
from __future__ import annotations

import numpy as np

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
