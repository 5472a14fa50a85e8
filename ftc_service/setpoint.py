"""Setpoints from a ground station, parsed and checked before the core sees them (pure).

Three ways in (INTERFACES.md "Setpoints", docs/INTERFACES-extensions.md):

* Zenoh: a put on ``<prefix>/<id>/setpoint`` with the JSON object ``{"heading_deg": x}`` or
  ``{"roll_deg": x}`` (exactly one key; ``{"heading_deg": null}`` or ``{}`` is not accepted:
  regulation to zero is ``{"clear": true}``);
* MAVLink: COMMAND_LONG ``MAV_CMD_GUIDED_CHANGE_HEADING`` (43002) to the service's component,
  ``param1`` = ``HEADING_TYPE_HEADING`` (1; course over ground, 0, is refused: the service
  tracks the aircraft's heading psi), ``param2`` = the heading in degrees; ``param3`` (the
  maximum centripetal acceleration) is ignored: the tracking law limits the bank instead;
* MAVLink: SET_ATTITUDE_TARGET (82, common; what MAVProxy's ``attitude q0 q1 q2 q3 thrust``
  sends, with ``type_mask`` 7) to the service's component: a roll setpoint, the roll angle of
  the quaternion ``q`` = (w, x, y, z), body to local NED, read as ZYX Euler angles::

      phi = atan2(2 (w x + y z), 1 - 2 (x^2 + y^2))                                  (1)

  (the aerospace sequence; e.g. Beard & McLain, *Small Unmanned Aircraft*, appendix B). The
  quaternion must be a unit one within ``QUAT_NORM_TOL`` and ``type_mask`` must not carry
  ``ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE`` (128: a rates-only target is not a roll); its
  pitch and yaw, the body rates and the thrust are ignored (the service supervises the lateral
  axis; the vehicle's own autopilot holds airspeed and altitude). MAVLink has no ACK for it: a
  refusal is the ``setpoint_refused`` alert and a STATUSTEXT.

Limits (``[tracking]``): a heading is any finite number of degrees (wrapped: 390 is 30); a roll
must satisfy ``|roll_deg| <= degrees(max_roll_rad)`` (30 deg by default). Anything else -- not
JSON, not an object, an unknown or extra key, a non-number, NaN or infinity, a roll beyond the
limit, a payload over ``MAX_PAYLOAD_BYTES`` -- is a :class:`Refusal` with a one-line reason:
the service logs it and sends an ``alert`` event ``setpoint_refused``, and never acts on it.
Each refusal has a ``code`` (``REFUSAL_CODES``, one per reason whatever the values); a flood of
refusals raises at most one alert per source and code per interval (:class:`RefusalAlerts`),
carrying how many refusals it stands for.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass

__all__ = ["Setpoint", "Refusal", "parse_json", "from_command", "from_attitude_target",
           "RefusalAlerts", "REFUSAL_CODES", "MAX_PAYLOAD_BYTES", "MAV_CMD_GUIDED_CHANGE_HEADING",
           "HEADING_TYPE_HEADING", "ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE", "QUAT_NORM_TOL"]

MAX_PAYLOAD_BYTES = 1024
MAV_CMD_GUIDED_CHANGE_HEADING = 43002        # ardupilotmega dialect
HEADING_TYPE_HEADING = 1                     # HEADING_TYPE: 0 course over ground, 1 heading
ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE = 128   # common.xml ATTITUDE_TARGET_TYPEMASK bit 7
QUAT_NORM_TOL = 0.01                         # |  |q| - 1 | allowed in SET_ATTITUDE_TARGET
# why a setpoint is refused, one code per reason (the alert's ``code``; the rate limit's key)
REFUSAL_CODES = ("too_large", "not_json", "not_object", "keys", "not_number", "not_finite",
                 "roll_limit", "heading_type", "attitude_ignored", "not_unit_quaternion")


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
    """A setpoint that is not acted on: ``reason`` one line; ``source`` as for Setpoint;
    ``code`` one of ``REFUSAL_CODES``."""
    reason: str
    source: str
    code: str


def _check(mode: str, value, max_roll_rad: float, source: str) -> Setpoint | Refusal:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return Refusal(f"{mode}_deg must be a number, got {value!r:.40}", source, "not_number")
    v = float(value)
    if not math.isfinite(v):
        return Refusal(f"{mode}_deg must be finite, got {v!r}", source, "not_finite")
    if mode == "roll" and abs(math.radians(v)) > max_roll_rad:
        return Refusal(f"roll_deg {v:g} beyond the limit of +-{math.degrees(max_roll_rad):g} "
                       "deg (tracking.max_roll_rad)", source, "roll_limit")
    return Setpoint(mode, math.radians(v), source)


def parse_json(payload: bytes | str, max_roll_rad: float) -> Setpoint | Refusal:
    """The setpoint of a Zenoh payload (module docstring), or why it is refused."""
    src = "zenoh"
    if len(payload) > MAX_PAYLOAD_BYTES:
        return Refusal(f"payload of {len(payload)} bytes (at most {MAX_PAYLOAD_BYTES})", src,
                       "too_large")
    try:
        text = payload.decode("utf-8") if isinstance(payload, bytes) else payload
        obj = json.loads(text, parse_constant=lambda c: float(c))
    except (UnicodeDecodeError, ValueError) as exc:
        return Refusal(f"not JSON: {str(exc)[:80]}", src, "not_json")
    if not isinstance(obj, dict):
        return Refusal(f"expected a JSON object, got {type(obj).__name__}", src, "not_object")
    if obj == {"clear": True}:
        return Setpoint(None, 0.0, src)
    keys = set(obj)
    if len(keys) != 1 or not keys <= {"heading_deg", "roll_deg"}:
        return Refusal('expected exactly one of "heading_deg", "roll_deg" (or {"clear": true}), '
                       f"got keys {sorted(keys)!r:.80}", src, "keys")
    key = keys.pop()
    return _check(key[:-4], obj[key], max_roll_rad, src)


def from_command(param1: float, param2: float, max_roll_rad: float) -> Setpoint | Refusal:
    """The setpoint of a COMMAND_LONG MAV_CMD_GUIDED_CHANGE_HEADING (module docstring)."""
    src = "mavlink"
    if not (math.isfinite(param1) and int(param1) == param1
            and int(param1) == HEADING_TYPE_HEADING):
        return Refusal(f"MAV_CMD_GUIDED_CHANGE_HEADING param1 {param1!r}: only heading type "
                       f"{HEADING_TYPE_HEADING} (HEADING_TYPE_HEADING) is tracked", src,
                       "heading_type")
    return _check("heading", float(param2), max_roll_rad, src)


def from_attitude_target(type_mask: int, q, max_roll_rad: float) -> Setpoint | Refusal:
    """The roll setpoint of a SET_ATTITUDE_TARGET (module docstring, eq. 1): ``q`` = (w, x,
    y, z), or why it is refused."""
    src = "mavlink"
    if int(type_mask) & ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
        return Refusal(f"SET_ATTITUDE_TARGET type_mask {int(type_mask)} ignores the attitude "
                       "(bit 128): only an attitude (its roll) is tracked", src,
                       "attitude_ignored")
    try:
        w, x, y, z = (float(v) for v in q)
    except (TypeError, ValueError):
        return Refusal(f"SET_ATTITUDE_TARGET q must be 4 numbers, got {q!r:.60}", src,
                       "not_number")
    if not all(math.isfinite(v) for v in (w, x, y, z)):
        return Refusal(f"SET_ATTITUDE_TARGET q must be finite, got {(w, x, y, z)!r}", src,
                       "not_finite")
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if abs(norm - 1.0) > QUAT_NORM_TOL:
        return Refusal(f"SET_ATTITUDE_TARGET q of norm {norm:.4g} is not a unit quaternion "
                       f"(within {QUAT_NORM_TOL:g})", src, "not_unit_quaternion")
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    phi = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))      # eq. 1
    return _check("roll", math.degrees(phi), max_roll_rad, src)


class RefusalAlerts:
    """At most one ``setpoint_refused`` alert per (source, code) per ``interval_s`` (s of the
    caller's clock), each carrying ``count``: the refusals it stands for.

    The first refusal of a key alerts at once (count 1); later ones within the interval are
    counted, not alerted; the next refusal after the interval alerts with the count since the
    last alert, :meth:`due` (called periodically) alerts the count left over when a flood
    stops, and :meth:`flush` (when the caller stops) every count still held, so that no
    refusal goes uncounted in the alerts. Every refusal is still refused and counted by the
    caller: only the alerts are limited. ``interval_s`` 0 alerts every refusal."""

    def __init__(self, interval_s: float):
        self.interval_s = float(interval_s)
        self._last: dict[tuple[str, str], float] = {}            # key -> time of its alert
        self._held: dict[tuple[str, str], tuple[int, Refusal]] = {}  # key -> (count, latest)

    def refuse(self, r: Refusal, now: float) -> int:
        """A refusal at ``now``: the count to alert with now, or 0 (held for later)."""
        key = (r.source, r.code)
        n = self._held.pop(key, (0, r))[0] + 1
        last = self._last.get(key)
        if last is not None and now - last < self.interval_s:
            self._held[key] = (n, r)
            return 0
        self._last[key] = now
        return n

    @property
    def pending(self) -> bool:
        """Refusals are held for a later alert."""
        return bool(self._held)

    def due(self, now: float) -> list[tuple[Refusal, int]]:
        """(latest refusal, count) of every key whose interval has passed with refusals held."""
        out = []
        for key, (n, r) in list(self._held.items()):
            if now - self._last[key] >= self.interval_s:
                del self._held[key]
                self._last[key] = now
                out.append((r, n))
        return out

    def flush(self) -> list[tuple[Refusal, int]]:
        """(latest refusal, count) of every key with refusals held, whatever its interval: the
        last alerts, when the caller stops. Nothing is held afterwards."""
        out = [(r, n) for n, r in self._held.values()]
        self._held.clear()
        return out
