"""Setpoints in the supervisor, sans-IO (``Supervisor.on_setpoint``, ``on_heading_command``):
a refused setpoint is an alert and a log line and changes nothing; an accepted one reaches the
core (and a core designed later), the status carries it and the tracking error."""
from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

import config
from ftc_mavlink import mavlink as mavlink2
from ftc_service.core.design import design
from ftc_service.records import SetpointRefused
from ftc_service.supervisor import StartDesign, StatusText, Supervisor, default_core
from ftc_service.telemetry import Sample

RATE = 100.0
NO_SLEW = {"heading_slew_rad_s": 0.0, "roll_slew_rad_s": 0.0}   # the setpoint at once


@pytest.fixture(scope="module")
def d100():
    return design(config.load(), RATE)


def make(d, slew: bool = False) -> tuple[Supervisor, Callable[[Any], Any]]:
    """A supervisor on design ``d``; without ``slew`` the setpoint reaches the core at once
    (the prefilter is :func:`test_a_new_setpoint_reaches_the_core_through_the_prefilter`'s)."""
    cfg = config.load(overrides={"service": {"rate_hz": RATE},
                                 **({} if slew else {"tracking": NO_SLEW})})
    _, factory, consts = default_core()
    sup = Supervisor(cfg, "uavS", consts)
    assert sup.start() == [StartDesign(RATE)]
    sup.on_design_ready(d, factory(d), 0.0)
    return sup, factory


def fly(sup: Supervisor, k0: int, n: int, psi: float = 0.0) -> None:
    for k in range(k0, k0 + n):
        y = np.array([0.0, 0.0, 0.0, 0.0, psi])
        s = Sample(round(k * 1e6 / RATE), y, True, True, k / RATE, None)
        sup.on_sample(s, k / RATE)
        sup.on_sent(k / RATE, k / RATE, 50.0)


def test_refused_setpoints_alert_and_change_nothing(d100, caplog):
    sup, _ = make(d100)
    fly(sup, 0, 20)
    caplog.set_level(logging.WARNING, logger="ftc_service.service")
    for payload in (b"nope", b'{"roll_deg": 31}', b'{"heading_deg": 1, "roll_deg": 2}'):
        acts = sup.on_setpoint(payload, 1.0)
        assert len(acts) == 1 and isinstance(acts[0], SetpointRefused), acts
        j = acts[0].to_dict()
        assert j["event"] == "setpoint_refused" and j["source"] == "zenoh" and j["reason"]
        assert j["vehicle"] == "uavS" and j["t"] == pytest.approx(0.19)
    acts, ok = sup.on_heading_command(0.0, 30.0, 1.0)          # course over ground
    assert not ok and isinstance(acts[0], SetpointRefused) and acts[0].source == "mavlink"
    assert sup.setpoint is None and sup.core.setpoint(0) == (None, 0.0)
    assert sup.counters["setpoints_refused"] == 4
    assert "setpoint refused" in caplog.text
    st = sup.status(1.0).to_dict()
    assert st["setpoint"] is None and st["tracking_error_deg"] is None


def test_accepted_setpoint_reaches_the_core_and_the_status(d100):
    sup, factory = make(d100)
    fly(sup, 0, 10)
    acts = sup.on_setpoint(json.dumps({"heading_deg": 390}).encode(), 0.1)
    assert [type(a) for a in acts] == [StatusText]
    text = acts[0]
    assert isinstance(text, StatusText)
    assert text.severity == mavlink2.MAV_SEVERITY_NOTICE and "heading 30.0" in text.text
    assert sup.core.setpoint(0) == ("heading", pytest.approx(math.radians(390)))
    fly(sup, 10, 5, psi=math.radians(10.0))
    st = sup.status(0.2).to_dict()
    assert st["setpoint"] == {"heading_deg": pytest.approx(30.0), "source": "zenoh"}
    assert -25.0 < st["tracking_error_deg"] < -15.0           # psi ~10 deg, setpoint 30
    # a new core (a redesign) gets the setpoint too
    sup.on_design_ready(d100, factory(d100), 0.3)
    assert sup.core.setpoint(0)[0] == "heading"
    acts, ok = sup.on_heading_command(1.0, -20.0, 0.4)
    assert ok and sup.core.setpoint(0) == ("heading", pytest.approx(math.radians(-20.0)))
    assert sup.status(0.4).setpoint == {"heading_deg": pytest.approx(-20.0), "source": "mavlink"}
    sup.on_setpoint(b'{"clear": true}', 0.5)
    assert sup.core.setpoint(0) == (None, 0.0) and sup.status(0.5).setpoint is None
    assert sup.counters["setpoints"] == 3


def test_a_new_setpoint_reaches_the_core_through_the_prefilter(d100):
    """Default ``[tracking]`` slews (``core.heading.SetpointSlew``): a heading setpoint starts
    from the measured heading and moves toward the setpoint by ``heading_slew_rad_s`` per
    second of samples (the shorter way), then holds it; a roll one likewise from the measured
    roll; the status shows the setpoint asked for throughout."""
    sup, _ = make(d100, slew=True)
    rate = sup.cfg.tracking.heading_slew_rad_s
    fly(sup, 0, 10, psi=math.radians(350.0))            # unwrapped heading 350 deg
    sup.on_setpoint(json.dumps({"heading_deg": 20}).encode(), 0.1)
    assert sup.core.setpoint(0) == ("heading", pytest.approx(math.radians(350.0)))
    fly(sup, 10, 50, psi=math.radians(350.0))
    assert sup.core.setpoint(0)[1] == pytest.approx(math.radians(350.0) + 50 * rate / RATE)
    assert sup.status(0.6).setpoint == {"heading_deg": pytest.approx(20.0), "source": "zenoh"}
    fly(sup, 60, 300, psi=math.radians(350.0))          # 30 deg at 15 deg/s: reached, held
    assert sup.core.setpoint(0)[1] == pytest.approx(math.radians(20.0))    # (error wrapped)
    fly(sup, 360, 5)                                    # roll: from the measured 0
    sup.on_setpoint(json.dumps({"roll_deg": 20}).encode(), 3.7)
    assert sup.core.setpoint(0) == ("roll", pytest.approx(0.0))
    fly(sup, 365, 10)
    assert sup.core.setpoint(0)[1] == pytest.approx(10 * sup.cfg.tracking.roll_slew_rad_s / RATE)
    fly(sup, 375, 100)
    assert sup.core.setpoint(0) == ("roll", pytest.approx(math.radians(20.0)))


def test_heading_kinematics_shift_the_setpoint_and_restart_with_the_estimators(d100):
    """On a JSBSim airframe (``heading_kinematics``) the psi the core sees is the measured psi
    minus the integrated kinematic excess (``ftc_service.core.heading``) and the heading
    setpoint is shifted by the same offset (the core holds the true heading); a resync
    restarts the offset at 0. Off (the thesis airframe), nothing is shifted."""
    from ftc_service.core.heading import heading_rate_excess
    # no start-up window: a detection here (a turn the thesis model does not fly) is an alert,
    # not an estimator restart
    cfg = config.load(overrides={"service": {"rate_hz": RATE, "settle_s": 0.0},
                                 "tracking": NO_SLEW})
    _, factory, consts = default_core()
    phi, theta, omega = math.radians(30.0), math.radians(3.0), 0.05     # a steady turn
    q = omega * math.sin(phi) * math.cos(theta)
    r = omega * math.cos(phi) * math.cos(theta)
    d = float(heading_rate_excess(q, r, phi, theta, float(d100.model.A[4, 2])))
    ref = math.radians(30.0)
    for on in (True, False):
        sup = Supervisor(cfg, "uavK", consts, heading_kinematics=on)
        assert sup.start() == [StartDesign(RATE)]
        sup.on_design_ready(d100, factory(d100), 0.0)
        sup.on_setpoint(json.dumps({"heading_deg": 30}).encode(), 0.0)
        assert sup.core.setpoint(0)[1] == pytest.approx(ref, rel=0, abs=1e-12)
        n = 51
        for k in range(n):
            y = np.array([0.0, 0.0, r, phi, math.radians(10.0)])
            sup.on_sample(Sample(round(k * 1e6 / RATE), y, True, True, k / RATE, None, False,
                                 theta, q), k / RATE)
            sup.on_sent(k / RATE, k / RATE, 50.0)
        c = d * (n - 1) / RATE if on else 0.0            # trapezoid of a constant d, 0.5 s
        mode, value = sup.core.setpoint(0)
        assert mode == "heading" and value == pytest.approx(ref - c, rel=0, abs=1e-12)
        if on:
            assert c > 1e-3
    # a gap longer than the prediction allows: the estimators resync, the offset restarts
    sup = Supervisor(cfg, "uavK", consts, heading_kinematics=True)
    sup.start()
    sup.on_design_ready(d100, factory(d100), 0.0)
    sup.on_setpoint(json.dumps({"heading_deg": 30}).encode(), 0.0)
    for k in list(range(20)) + [20 + cfg.service.max_predicted_periods + 5]:
        y = np.array([0.0, 0.0, r, phi, 0.0])
        sup.on_sample(Sample(round(k * 1e6 / RATE), y, True, True, k / RATE, None, False,
                             theta, q), k / RATE)
        sup.on_sent(k / RATE, k / RATE, 50.0)
    assert sup.counters["resyncs"] == 1
    assert sup.core.setpoint(0)[1] == pytest.approx(ref, rel=0, abs=1e-12)


def test_a_flood_of_bad_setpoints_is_refused_every_time_alerted_once_per_interval(d100):
    """1000 bad setpoints in 0.5 s of loop time: every one refused and counted, one alert per
    source and reason (the first at once, count 1); the watchdog after the interval alerts the
    count left (``tracking.refusal_alert_interval_s``, 1 s); a good setpoint still goes in."""
    sup, _ = make(d100)
    fly(sup, 0, 10)
    alerts = []
    for k in range(1000):
        payload = b"nope" if k % 2 else f'{{"roll_deg": {40 + k}}}'.encode()
        alerts += [a for a in sup.on_setpoint(payload, 1.0 + k * 5e-4)
                   if isinstance(a, SetpointRefused)]
    assert sup.counters["setpoints_refused"] == 1000 and sup.setpoint is None
    assert [(a.code, a.count) for a in alerts] == [("roll_limit", 1), ("not_json", 1)]

    def refusals(acts):
        return [a for a in acts if isinstance(a, SetpointRefused)]
    assert refusals(sup.on_watchdog(1.9, 1.9)) == []    # interval not over
    late = refusals(sup.on_watchdog(2.01, 2.01))
    assert sorted((a.code, a.count) for a in late) == [("not_json", 499), ("roll_limit", 499)]
    assert all(a.to_dict()["count"] == a.count and a.source == "zenoh" for a in late)
    assert refusals(sup.on_watchdog(3.5, 3.5)) == []
    acts = sup.on_setpoint(b'{"roll_deg": 10}', 3.6)
    assert [type(a) for a in acts] == [StatusText] and sup.setpoint is not None


def test_refusals_held_when_the_service_stops_are_alerted_at_stop(d100):
    """A flood that the service's stop cuts short (``--duration`` reached within the interval,
    in lockstep on a fast box): ``on_stop`` alerts every count still held, so the alerts' counts
    add up to every refusal; a MAVLink one also as STATUSTEXT; nothing is left after it."""
    sup, _ = make(d100)
    fly(sup, 0, 10)
    half = math.radians(45.0) / 2
    q = [math.cos(half), math.sin(half), 0.0, 0.0]
    alerts = []
    for k in range(300):                            # 0.3 s of loop time: within the interval
        alerts += sup.on_attitude_target(128, q, 1.0 + k * 1e-3)
        alerts += sup.on_attitude_target(7, q, 1.0 + k * 1e-3)
        alerts += sup.on_setpoint(b"nope", 1.0 + k * 1e-3)
    assert sup.counters["setpoints_refused"] == 900
    acts = sup.on_stop(1.4)                         # well before the interval's end
    refused = [a for a in alerts + acts if isinstance(a, SetpointRefused)]
    by: dict = {}
    for a in refused:
        by.setdefault((a.source, a.code), []).append(a.count)
    assert by == {("mavlink", "attitude_ignored"): [1, 299], ("mavlink", "roll_limit"): [1, 299],
                  ("zenoh", "not_json"): [1, 299]}, by
    texts = [a.text for a in acts if isinstance(a, StatusText)]
    assert sorted(texts) == ["FTC setpoint refused x299: attitude_ignored",
                             "FTC setpoint refused x299: roll_limit"], texts
    assert sup.on_stop(1.5) == [] and not sup._refusals.pending
    assert not [a for a in sup.on_watchdog(3.0, 3.0) if isinstance(a, SetpointRefused)]


def test_mavlink_attitude_target_sets_the_roll_and_a_stream_changes_nothing(d100):
    """SET_ATTITUDE_TARGET (``on_attitude_target``): the quaternion's roll is tracked; the same
    target streamed again is taken silently; a refused one is an alert and a STATUSTEXT (no
    ACK in MAVLink), rate-limited like every refusal."""
    sup, _ = make(d100)
    fly(sup, 0, 10)
    half = math.radians(20.0) / 2
    q = [math.cos(half), math.sin(half), 0.0, 0.0]
    acts = sup.on_attitude_target(7, q, 0.1)
    assert [type(a) for a in acts] == [StatusText]
    text = acts[0]
    assert isinstance(text, StatusText) and "roll 20.0" in text.text
    assert sup.core.setpoint(0) == ("roll", pytest.approx(math.radians(20.0)))
    assert sup.status(0.1).setpoint == {"roll_deg": pytest.approx(20.0), "source": "mavlink"}
    for k in range(50):                                 # a GCS streaming it at 50 Hz
        assert sup.on_attitude_target(7, q, 0.12 + k * 0.02) == []
    assert sup.counters["setpoints_repeated"] == 50
    acts = sup.on_attitude_target(128, q, 1.2)          # attitude ignored: refused
    assert [type(a) for a in acts] == [SetpointRefused, StatusText], acts
    refused, text = acts
    assert isinstance(refused, SetpointRefused) and isinstance(text, StatusText)
    assert refused.code == "attitude_ignored" and refused.source == "mavlink"
    assert text.severity == mavlink2.MAV_SEVERITY_WARNING
    assert sup.on_attitude_target(128, q, 1.3) == []    # within the interval: counted only
    assert sup.core.setpoint(0) == ("roll", pytest.approx(math.radians(20.0)))
    assert sup.counters["setpoints_refused"] == 2
