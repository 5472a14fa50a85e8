"""The fault grammar of ``--fault`` and the fault kinds (``../shared/INTERFACES.md``).

``SPEC = ACTUATOR:KIND@T[:key=value,...]``; :func:`parse_fault_spec` fills the defaults of
:data:`FAULT_DEFAULTS` (radians, rad/s, seconds) and raises ``ValueError`` with a message naming
the part of the spec at fault. Pure: no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["ACTUATORS", "FAULT_KINDS", "FAULT_DEFAULTS", "FaultSpec", "parse_fault_spec"]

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


@dataclass(frozen=True)
class FaultSpec:
    """One actuator fault: ``ACTUATOR:KIND@T[:key=value,...]`` (INTERFACES.md)."""
    actuator: str
    kind: str
    onset_s: float
    params: tuple[tuple[str, float], ...] = ()

    def param(self, name: str) -> float:
        return dict(self.params)[name]

    @property
    def actuator_index(self) -> int:
        return ACTUATORS.index(self.actuator)


def parse_fault_spec(spec: str) -> FaultSpec:
    """Parse the ``--fault`` grammar, filling defaults; raise ValueError with a clear message."""
    try:
        head, _, rest = spec.partition("@")
        actuator, _, kind = head.partition(":")
        onset_txt, _, kv = rest.partition(":")
    except AttributeError:
        raise ValueError(f"fault spec must be a string, got {spec!r}") from None
    if actuator not in ACTUATORS:
        raise ValueError(f"fault spec {spec!r}: actuator must be one of {ACTUATORS}")
    if kind not in FAULT_DEFAULTS:
        raise ValueError(f"fault spec {spec!r}: kind must be one of {FAULT_KINDS}")
    if not onset_txt:
        raise ValueError(f"fault spec {spec!r}: missing onset time '@T'")
    try:
        onset = float(onset_txt)
    except ValueError:
        raise ValueError(f"fault spec {spec!r}: onset {onset_txt!r} is not a number") from None
    if not math.isfinite(onset) or onset < 0:
        raise ValueError(f"fault spec {spec!r}: onset must be a finite time >= 0 s")
    params = dict(FAULT_DEFAULTS[kind])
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
    return FaultSpec(actuator, kind, onset, tuple(sorted(params.items())))
