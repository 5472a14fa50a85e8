"""Setpoint payloads (``ftc_service.setpoint``): what is accepted, what is refused and why."""
from __future__ import annotations

import math

import pytest

from ftc_demo.demo import setpoint_spec
from ftc_service.setpoint import MAX_PAYLOAD_BYTES, Refusal, Setpoint, from_command, parse_json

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
