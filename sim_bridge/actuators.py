"""Control surfaces: deflection limits, optional rate limit, faults and failsafe. Pure code.

Semantics (docs/DESIGN.md, INTERFACES.md fault grammar; angles rad, times s):

* the commanded deflection u is turned into a target by the active fault of that surface:
  ``abrupt`` u + magnitude; ``incipient`` u + rate * (t - onset); ``intermittent`` u + amplitude
  during [onset + j*period, onset + j*period + width), else u; ``loss`` factor * u;
* then the rate limit (if non-zero) and the mechanical limit apply;
* ``stuck``: the deflection is frozen at its value at onset (no limit applies, it is already in
  range); ``float``: deflection 0 and no moment.

The deflection returned is what the plant sees (B delta), so ``float`` and ``loss`` act through it.
Fault shapes are evaluated at the start of each physics sub-step by the caller.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import ftc_config

__all__ = ["Fault", "Actuators", "fault_target", "pulse_on", "fault_from_spec", "EPS"]

EPS = 1e-9  # time tolerance (s) for onsets and pulse edges on the sub-step grid

DEFAULTS = ftc_config.FAULT_DEFAULTS   # one table of kinds and default parameters


@dataclass
class Fault:
    """One active (or scheduled) fault on one surface."""
    kind: str
    onset: float
    params: dict = field(default_factory=dict)
    source: str = "schedule"     # "schedule" (--fault / sim.faults) or "inject" (MAVLink)
    frozen: float | None = None  # stuck: the deflection captured at onset

    def __post_init__(self) -> None:
        if self.kind not in DEFAULTS:
            raise ValueError(f"unknown fault kind {self.kind!r}")
        full = dict(DEFAULTS[self.kind])
        full.update(self.params)
        self.params = full

    def describe(self) -> str:
        ps = " ".join(f"{k}={v:g}" for k, v in sorted(self.params.items()))
        return f"{self.kind} {ps}".strip()


def fault_from_spec(spec) -> Fault:
    """A :class:`Fault` from an ``ftc_config.FaultSpec``."""
    return Fault(spec.kind, float(spec.onset_s), dict(spec.params), "schedule")


def pulse_on(tau: float, period: float, width: float) -> bool:
    """True inside the pulses of a train that starts at tau = 0."""
    if tau < -EPS:
        return False
    return math.fmod(tau + EPS, period) < width


def fault_target(fault: Fault | None, t: float, u: float) -> float:
    """Target deflection (before rate/mechanical limits) for additive/loss faults."""
    if fault is None:
        return u
    k = fault.kind
    p = fault.params
    tau = t - fault.onset
    if k == "abrupt":
        return u + p["magnitude"]
    if k == "incipient":
        return u + p["rate"] * max(tau, 0.0)
    if k == "intermittent":
        return u + (p["amplitude"] if pulse_on(tau, p["period"], p["width"]) else 0.0)
    if k == "loss":
        return p["factor"] * u
    if k == "float":
        return 0.0
    raise ValueError(f"fault_target: {k} is not a target fault")


class Actuators:
    """Two surfaces [aileron, rudder] with their faults. State: the current deflections."""

    def __init__(self, limits, rate_limits, h: float) -> None:
        self.limits = [float(v) for v in limits]
        self.rate_limits = [float(v) for v in rate_limits]
        self.h = float(h)
        self.delta = [0.0, 0.0]
        self.faults: list[Fault | None] = [None, None]

    def set_fault(self, j: int, fault: Fault) -> Fault | None:
        """Activate ``fault`` on surface j (replacing any active one); returns the old one."""
        old = self.faults[j]
        if fault.kind == "stuck":
            fault.frozen = self.delta[j]
        self.faults[j] = fault
        return old

    def clear_fault(self, j: int) -> Fault | None:
        old = self.faults[j]
        self.faults[j] = None
        return old

    def _one(self, j: int, t: float, u: float) -> float:
        f = self.faults[j]
        if f is not None:
            if f.kind == "stuck":
                return f.frozen if f.frozen is not None else self.delta[j]
            if f.kind == "float":
                return 0.0
        target = fault_target(f, t, u)
        rl = self.rate_limits[j]
        if rl > 0.0:
            step = rl * self.h
            prev = self.delta[j]
            target = min(max(target, prev - step), prev + step)
        lim = self.limits[j]
        return min(max(target, -lim), lim)

    def peek(self, t: float, u) -> tuple[float, float]:
        """Deflections that a sub-step starting at t with command u would use (no state change)."""
        return (self._one(0, t, float(u[0])), self._one(1, t, float(u[1])))

    def step(self, t: float, u) -> tuple[float, float]:
        """Deflections for the sub-step starting at t; updates the surface state."""
        d = self.peek(t, u)
        self.delta = [d[0], d[1]]
        return d

    def is_static(self) -> bool:
        """True when, for a constant command, the deflections cannot change between sub-steps
        (no time-varying fault, no rate limit)."""
        if self.rate_limits[0] > 0.0 or self.rate_limits[1] > 0.0:
            return False
        for f in self.faults:
            if f is not None and f.kind in ("incipient", "intermittent"):
                return False
        return True

    def active_kinds(self) -> tuple[str, str]:
        return tuple(f.kind if f is not None else "" for f in self.faults)  # type: ignore
