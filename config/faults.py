"""The fault grammar of ``--fault`` and the fault kinds (``../shared/INTERFACES.md``).

Two families share one spec form, ``TARGET:KIND@T[:key=value,...]`` (T the onset, simulated s):

* surface faults, ``TARGET`` an actuator of :data:`ACTUATORS`, kinds and defaults in
  :data:`FAULT_DEFAULTS` (radians, rad/s, seconds);
* sensor faults (thesis eq. 3.10, f_s), ``TARGET`` a lateral sensor of :data:`SENSORS`
  (the measurement order [beta rad, p rad/s, r rad/s, phi rad, psi rad]), kinds and defaults in
  :data:`SENSOR_FAULT_DEFAULTS`: ``bias`` adds ``magnitude`` (the sensor's unit: rad or rad/s),
  ``drift`` adds ``rate`` (the sensor's unit per s) times the time since onset, ``stuck``
  repeats the reading of the first sample at or after onset. A sensor fault changes the
  measurement only, never the state.

:func:`parse_fault_spec` fills the defaults and raises ``ValueError`` with a one-line message
naming the part of the spec at fault. Pure: no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["ACTUATORS", "FAULT_KINDS", "FAULT_DEFAULTS", "SENSORS", "SENSOR_FAULT_KINDS",
           "SENSOR_FAULT_DEFAULTS", "FaultSpec", "parse_fault_spec"]

ACTUATORS = ("aileron", "rudder")
FAULT_KINDS = ("abrupt", "incipient", "intermittent", "stuck", "float", "loss")

# Parameters of each fault kind and their defaults (radians, seconds), INTERFACES.md grammar.
FAULT_DEFAULTS = {
    "abrupt": {"magnitude": 0.3},
    "incipient": {"rate": 1.0},
    "intermittent": {"amplitude": 1.0, "period": 2.0, "width": 0.08},
    "stuck": {},
    "float": {},
    "loss": {"factor": 0.5},
}

# The lateral sensors, in the measurement's order (y = [beta, p, r, phi, psi]).
SENSORS = ("beta", "p", "r", "phi", "psi")
SENSOR_FAULT_KINDS = ("bias", "drift", "stuck")
# Parameters of each sensor fault kind and their defaults: the sensor's unit (rad or rad/s),
# per second for a drift.
SENSOR_FAULT_DEFAULTS = {
    "bias": {"magnitude": 0.05},
    "drift": {"rate": 0.02},
    "stuck": {},
}


@dataclass(frozen=True)
class FaultSpec:
    """One fault: ``ACTUATOR:KIND@T[:key=value,...]`` or ``SENSOR:KIND@T[:key=value]``
    (INTERFACES.md). A surface fault has ``actuator`` set and ``sensor`` empty; a sensor fault
    has ``sensor`` set and ``actuator`` empty."""
    actuator: str
    kind: str
    onset_s: float
    params: tuple[tuple[str, float], ...] = ()
    sensor: str = ""

    def param(self, name: str) -> float:
        return dict(self.params)[name]

    @property
    def is_sensor(self) -> bool:
        return bool(self.sensor)

    @property
    def target(self) -> str:
        """The faulty part's name: the actuator or the sensor."""
        return self.sensor or self.actuator

    @property
    def actuator_index(self) -> int:
        if self.is_sensor:
            raise ValueError(f"{self.sensor}:{self.kind} is a sensor fault (no actuator)")
        return ACTUATORS.index(self.actuator)

    @property
    def sensor_index(self) -> int:
        """Index of the sensor in the measurement [beta, p, r, phi, psi]."""
        if not self.is_sensor:
            raise ValueError(f"{self.actuator}:{self.kind} is a surface fault (no sensor)")
        return SENSORS.index(self.sensor)


def parse_fault_spec(spec: str) -> FaultSpec:
    """Parse the ``--fault`` grammar, filling defaults; raise ValueError with a clear message."""
    try:
        head, _, rest = spec.partition("@")
        target, _, kind = head.partition(":")
        onset_txt, _, kv = rest.partition(":")
    except AttributeError:
        raise ValueError(f"fault spec must be a string, got {spec!r}") from None
    sensor = target in SENSORS
    if target not in ACTUATORS and not sensor:
        raise ValueError(f"fault spec {spec!r}: target must be an actuator {ACTUATORS} or a "
                         f"sensor {SENSORS}")
    table = SENSOR_FAULT_DEFAULTS if sensor else FAULT_DEFAULTS
    if kind not in table:
        what = f"sensor {target}" if sensor else f"actuator {target}"
        raise ValueError(f"fault spec {spec!r}: kind of the {what} must be one of "
                         f"{tuple(table)}")
    if not onset_txt:
        raise ValueError(f"fault spec {spec!r}: missing onset time '@T'")
    try:
        onset = float(onset_txt)
    except ValueError:
        raise ValueError(f"fault spec {spec!r}: onset {onset_txt!r} is not a number") from None
    if not math.isfinite(onset) or onset < 0:
        raise ValueError(f"fault spec {spec!r}: onset must be a finite time >= 0 s")
    params = dict(table[kind])
    if kv:
        for item in kv.split(","):
            k, eq, v = item.partition("=")
            k = k.strip()
            if not eq or k not in params:
                raise ValueError(f"fault spec {spec!r}: {kind} takes keys "
                                 f"{sorted(params) or 'none'}, got {item!r}")
            try:
                val = float(v)
            except ValueError:
                raise ValueError(f"fault spec {spec!r}: {k}={v!r} is not a number") from None
            if not math.isfinite(val):
                raise ValueError(f"fault spec {spec!r}: {k} must be finite")
            params[k] = val
    if kind == "intermittent" and not (0 < params["width"] < params["period"]):
        raise ValueError(f"fault spec {spec!r}: need 0 < width < period")
    if kind == "loss" and not (0 <= params["factor"] <= 1):
        raise ValueError(f"fault spec {spec!r}: factor must be in [0, 1]")
    items = tuple(sorted(params.items()))
    if sensor:
        return FaultSpec("", kind, onset, items, sensor=target)
    return FaultSpec(target, kind, onset, items)
