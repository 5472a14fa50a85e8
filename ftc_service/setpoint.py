"""Setpoints from a ground station, parsed and checked before the core sees them (pure).

Two ways in (INTERFACES.md "Setpoints"):

* Zenoh: a put on ``<prefix>/<id>/setpoint`` with the JSON object ``{"heading_deg": x}`` or
  ``{"roll_deg": x}`` (exactly one key; ``{"heading_deg": null}`` or ``{}`` is not accepted:
  regulation to zero is ``{"clear": true}``);
* MAVLink: COMMAND_LONG ``MAV_CMD_GUIDED_CHANGE_HEADING`` (43002) to the service's component,
  ``param1`` = ``HEADING_TYPE_HEADING`` (1; course over ground, 0, is refused: the service
  tracks the aircraft's heading psi), ``param2`` = the heading in degrees; ``param3`` (the
  maximum centripetal acceleration) is ignored: the tracking law limits the bank instead.

Limits (``[tracking]``): a heading is any finite number of degrees (wrapped: 390 is 30); a roll
must satisfy ``|roll_deg| <= degrees(max_roll_rad)`` (30 deg by default). Anything else -- not
JSON, not an object, an unknown or extra key, a non-number, NaN or infinity, a roll beyond the
limit, a payload over ``MAX_PAYLOAD_BYTES`` -- is a :class:`Refusal` with a one-line reason:
the service logs it and sends an ``alert`` event ``setpoint_refused``, and never acts on it.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass

__all__ = ["Setpoint", "Refusal", "parse_json", "from_command", "MAX_PAYLOAD_BYTES",
           "MAV_CMD_GUIDED_CHANGE_HEADING", "HEADING_TYPE_HEADING"]

MAX_PAYLOAD_BYTES = 1024
MAV_CMD_GUIDED_CHANGE_HEADING = 43002        # ardupilotmega dialect
HEADING_TYPE_HEADING = 1                     # HEADING_TYPE: 0 course over ground, 1 heading


@dataclass(frozen=True)
class Setpoint:
    """A checked setpoint: ``mode`` "heading" / "roll" (None: regulate to zero), ``value_rad``,
    ``source`` where it came from (``zenoh`` or ``mavlink``)."""
    mode: str | None
    value_rad: float
    source: str

    def as_status(self) -> dict | None:
        """The status's ``setpoint`` field: None, or ``{"heading_deg": x}`` / ``{"roll_deg": x}``
        (heading wrapped to [-180, 180))."""
        if self.mode is None:
            return None
        deg = math.degrees(self.value_rad)
        if self.mode == "heading":
            deg = (deg + 180.0) % 360.0 - 180.0
        return {f"{self.mode}_deg": deg, "source": self.source}


@dataclass(frozen=True)
class Refusal:
    """A setpoint that is not acted on: ``reason`` one line; ``source`` as for Setpoint."""
    reason: str
    source: str


def _check(mode: str, value, max_roll_rad: float, source: str) -> Setpoint | Refusal:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return Refusal(f"{mode}_deg must be a number, got {value!r:.40}", source)
    v = float(value)
    if not math.isfinite(v):
        return Refusal(f"{mode}_deg must be finite, got {v!r}", source)
    if mode == "roll" and abs(math.radians(v)) > max_roll_rad:
        return Refusal(f"roll_deg {v:g} beyond the limit of +-{math.degrees(max_roll_rad):g} "
                       "deg (tracking.max_roll_rad)", source)
    return Setpoint(mode, math.radians(v), source)


def parse_json(payload: bytes | str, max_roll_rad: float) -> Setpoint | Refusal:
    """The setpoint of a Zenoh payload (module docstring), or why it is refused."""
    src = "zenoh"
    if len(payload) > MAX_PAYLOAD_BYTES:
        return Refusal(f"payload of {len(payload)} bytes (at most {MAX_PAYLOAD_BYTES})", src)
    try:
        text = payload.decode("utf-8") if isinstance(payload, bytes) else payload
        obj = json.loads(text, parse_constant=lambda c: float(c))
    except (UnicodeDecodeError, ValueError) as exc:
        return Refusal(f"not JSON: {str(exc)[:80]}", src)
    if not isinstance(obj, dict):
        return Refusal(f"expected a JSON object, got {type(obj).__name__}", src)
    if obj == {"clear": True}:
        return Setpoint(None, 0.0, src)
    keys = set(obj)
    if len(keys) != 1 or not keys <= {"heading_deg", "roll_deg"}:
        return Refusal('expected exactly one of "heading_deg", "roll_deg" (or {"clear": true}), '
                       f"got keys {sorted(keys)!r:.80}", src)
    key = keys.pop()
    return _check(key[:-4], obj[key], max_roll_rad, src)


def from_command(param1: float, param2: float, max_roll_rad: float) -> Setpoint | Refusal:
    """The setpoint of a COMMAND_LONG MAV_CMD_GUIDED_CHANGE_HEADING (module docstring)."""
    src = "mavlink"
    if not (math.isfinite(param1) and int(param1) == param1
            and int(param1) == HEADING_TYPE_HEADING):
        return Refusal(f"MAV_CMD_GUIDED_CHANGE_HEADING param1 {param1!r}: only heading type "
                       f"{HEADING_TYPE_HEADING} (HEADING_TYPE_HEADING) is tracked", src)
    return _check("heading", float(param2), max_roll_rad, src)
