"""Setpoint payloads (``ftc_service.setpoint``): what is accepted, what is refused and why."""
from __future__ import annotations

import math

import pytest

from ftc_demo.demo import setpoint_spec
from ftc_service.setpoint import (
    MAX_PAYLOAD_BYTES,
    REFUSAL_CODES,
    Refusal,
    RefusalAlerts,
    Setpoint,
    from_attitude_target,
    from_command,
    parse_json,
)

MAX_ROLL = math.radians(30.0)


@pytest.mark.parametrize("payload,mode,deg", [
    ('{"heading_deg": 30}', "heading", 30.0),
    ('{"heading_deg": -400.5}', "heading", -400.5),          # any heading (wrapped in use)
    ('{"roll_deg": -30}', "roll", -30.0),
    ('{"roll_deg": 12.5}', "roll", 12.5),
    (b'{"heading_deg": 0}', "heading", 0.0),
])
def test_accepted(payload, mode, deg):
    sp = parse_json(payload, MAX_ROLL)
    assert isinstance(sp, Setpoint) and sp.mode == mode and sp.source == "zenoh"
    assert sp.value_rad == pytest.approx(math.radians(deg))


def test_clear_is_regulation_to_zero():
    sp = parse_json('{"clear": true}', MAX_ROLL)
    assert isinstance(sp, Setpoint) and sp.mode is None and sp.as_status() is None


@pytest.mark.parametrize("payload,why", [
    ('{"roll_deg": 30.01}', "beyond the limit"),
    ('{"roll_deg": -45}', "beyond the limit"),
    ('{"heading_deg": NaN}', "finite"),
    ('{"heading_deg": Infinity}', "finite"),
    ('{"heading_deg": "30"}', "number"),
    ('{"heading_deg": true}', "number"),
    ('{"heading_deg": null}', "number"),
    ('{"heading_deg": 30, "roll_deg": 10}', "exactly one"),
    ('{"pitch_deg": 5}', "exactly one"),
    ("{}", "exactly one"),
    ('{"clear": false}', "exactly one"),
    ("[30]", "JSON object"),
    ("30", "JSON object"),
    ("heading 30", "not JSON"),
    (b"\xff\xfe", "not JSON"),
    ('{"heading_deg": 1' + "0" * MAX_PAYLOAD_BYTES + "}", "bytes"),
])
def test_refused(payload, why):
    r = parse_json(payload, MAX_ROLL)
    assert isinstance(r, Refusal) and why in r.reason, r
    assert "\n" not in r.reason and len(r.reason) < 200
    assert r.code in REFUSAL_CODES


def _quat(roll_deg: float, pitch_deg: float = 0.0, yaw_deg: float = 0.0) -> list[float]:
    """(w, x, y, z) of ZYX Euler angles (yaw, then pitch, then roll)."""
    r, p, y = (math.radians(v) / 2 for v in (roll_deg, pitch_deg, yaw_deg))
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y),
                              math.sin(y))
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


@pytest.mark.parametrize("roll,pitch,yaw", [(20.0, 0.0, 0.0), (-30.0, 0.0, 0.0),
                                            (15.0, 4.0, 130.0), (-25.0, -3.0, -170.0),
                                            (0.0, 0.0, 90.0)])
def test_mavlink_attitude_target_is_its_roll(roll, pitch, yaw):
    """SET_ATTITUDE_TARGET: the roll of the quaternion (setpoint.py eq. 1), whatever its pitch
    and yaw; MAVProxy's ``attitude`` mask 7 (rates ignored) and mask 0 alike."""
    for mask in (7, 0, 7 | 64):
        sp = from_attitude_target(mask, _quat(roll, pitch, yaw), MAX_ROLL)
        assert isinstance(sp, Setpoint) and sp.mode == "roll" and sp.source == "mavlink", sp
        assert sp.value_rad == pytest.approx(math.radians(roll), abs=1e-9)


@pytest.mark.parametrize("mask,q,code", [
    (7, _quat(31.0), "roll_limit"),
    (7, _quat(-150.0), "roll_limit"),
    (128, _quat(10.0), "attitude_ignored"),
    (128 | 7, _quat(10.0), "attitude_ignored"),
    (7, [0.0, 0.0, 0.0, 0.0], "not_unit_quaternion"),
    (7, [2.0, 0.0, 0.0, 0.0], "not_unit_quaternion"),
    (7, [float("nan"), 0.0, 0.0, 0.0], "not_finite"),
    (7, [1.0, 0.0, 0.0], "not_number"),
])
def test_mavlink_attitude_target_refused(mask, q, code):
    r = from_attitude_target(mask, q, MAX_ROLL)
    assert isinstance(r, Refusal) and r.code == code and r.source == "mavlink", r
    assert "\n" not in r.reason and len(r.reason) < 200


def test_refusal_alerts_one_per_reason_per_interval_with_the_count():
    """A flood: the first refusal of each (source, code) alerts at once, the rest of the
    interval is counted, the next refusal after it alerts the count, :meth:`due` the rest."""
    lim = RefusalAlerts(1.0)
    bad = Refusal("not JSON: x", "zenoh", "not_json")
    roll = Refusal("roll_deg 45 beyond the limit", "zenoh", "roll_limit")
    mav = Refusal("roll_deg 45 beyond the limit", "mavlink", "roll_limit")
    assert lim.refuse(bad, 0.0) == 1
    assert [lim.refuse(bad, 0.001 * k) for k in range(1, 100)] == [0] * 99
    assert lim.refuse(roll, 0.5) == 1 and lim.refuse(mav, 0.5) == 1   # other keys: at once
    assert lim.pending and lim.due(0.9) == []
    assert lim.refuse(bad, 1.2) == 100                  # 99 held + this one
    assert lim.refuse(bad, 1.3) == 0 and lim.refuse(roll, 1.3) == 0
    assert lim.due(1.45) == []                          # roll's interval (from 0.5) not over
    assert lim.due(2.1) == [(roll, 1)]                  # roll's over, bad's (from 1.2) not
    assert lim.due(2.2) == [(bad, 1)] and not lim.pending
    assert lim.refuse(bad, 10.0) == 1
    every = RefusalAlerts(0.0)
    assert [every.refuse(bad, 0.0) for _ in range(3)] == [1, 1, 1] and not every.pending


def test_status_form_wraps_heading():
    sp = parse_json('{"heading_deg": 390}', MAX_ROLL)
    assert isinstance(sp, Setpoint)
    st = sp.as_status()
    assert st is not None and st["heading_deg"] == pytest.approx(30.0)
    assert st["source"] == "zenoh"


def test_mavlink_change_heading():
    sp = from_command(1.0, 45.0, MAX_ROLL)
    assert isinstance(sp, Setpoint) and sp.mode == "heading" and sp.source == "mavlink"
    assert sp.value_rad == pytest.approx(math.radians(45.0))
    for p1, p2 in ((0.0, 45.0), (2.0, 45.0), (1.5, 45.0), (float("nan"), 45.0),
                   (1.0, float("nan")), (1.0, float("inf"))):
        assert isinstance(from_command(p1, p2, MAX_ROLL), Refusal), (p1, p2)


def test_demo_setpoint_spec():
    assert setpoint_spec("heading_deg=30@8") == (8.0, {"heading_deg": 30.0})
    assert setpoint_spec("roll_deg=-20@2.5") == (2.5, {"roll_deg": -20.0})
    assert setpoint_spec("clear@12") == (12.0, {"clear": True})
    for bad in ("heading_deg=30", "yaw=3@1", "heading_deg=x@1", "heading_deg=3@-1", "@1"):
        with pytest.raises(ValueError):
            setpoint_spec(bad)
