"""Typed alert and status records: built by the supervisor, serialised only at the edge.

The supervisor (``supervisor.py``) builds these frozen records on the loop thread; the bus
thread (``bus.py``) turns them into the JSON of INTERFACES.md ("Zenoh": alert and status fields)
with :meth:`Alert.to_dict` / :meth:`Status.to_dict`. A record is immutable and holds only
copies (tuples, copied arrays and dicts), so the bus thread may serialise it while the loop
thread goes on (issue 10: the live fault dict used to be handed over). The heavy part of a
status, the loop percentiles over the tick window, is computed in :meth:`LoopStats.to_dict`,
i.e. off the loop (issue 13).

JSON field names and values are those of the dicts the service published before (the
Zenoh tests check them): alerts ``event``, ``vehicle``, ``t`` (vehicle time, s), ``seq``, then the
event's fields; status ``vehicle``, ``t``, ``seq``, ``mode``, ``controller``, ``residual``,
``sprt``, ``fault``, ``loop``, ``commands`` (rad), ``link``, ``setpoint`` and
``tracking_error_deg``.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

__all__ = ["Alert", "FaultInfo", "FaultDetected", "FaultUnrecoverable", "FaultCleared",
           "ControllerSwitched", "LinkLost", "LinkRestored", "SetpointRefused", "FaultRecord",
           "LoopStats",
           "Status", "as_json_dict"]


@dataclass(frozen=True)
class FaultInfo:
    """What the core says of a fault at one step: the surface named (``None`` only for a
    sensor fault), the sensor named (``None`` for a surface fault: ``beta``, ``p``, ``r``,
    ``phi``, ``psi``), its kind, whether the evidence is decisive for the surface or sensor,
    the residual channels that fired at the declaration and the fault estimate per surface
    (rad)."""
    actuator: str | None
    kind: str
    isolated: bool
    channels: tuple[int, ...]
    estimate: tuple[float, ...]
    sensor: str | None = None

    @property
    def name(self) -> str:
        """The faulty part: the surface or the sensor ("?" if neither is named)."""
        return self.actuator or self.sensor or "?"

    def to_dict(self) -> dict[str, Any]:
        return {"actuator": self.actuator, "sensor": self.sensor, "kind": self.kind,
                "isolated": self.isolated, "channels": list(self.channels),
                "estimate": list(self.estimate)}


# ------------------------------------------------------------------------------------ alerts
@dataclass(frozen=True, kw_only=True)
class Alert:
    """One alert: ``event`` (the class's), ``vehicle``, ``t`` (vehicle time, s, rounded to
    1 µs), ``seq`` (monotonic per service run)."""
    event: ClassVar[str] = ""
    vehicle: str
    t: float
    seq: int

    def fields(self) -> dict[str, Any]:
        """The event's own JSON fields, in their order."""
        return {}

    def to_dict(self) -> dict[str, Any]:
        """The alert's JSON object (INTERFACES.md "Zenoh")."""
        out: dict[str, Any] = {"event": self.event, "vehicle": self.vehicle, "t": self.t,
                               "seq": self.seq}
        out.update(self.fields())
        return out


@dataclass(frozen=True, kw_only=True)
class FaultDetected(Alert):
    """A fault declared (``fault_detected``)."""
    event: ClassVar[str] = "fault_detected"
    fault: FaultInfo

    def fields(self) -> dict[str, Any]:
        return self.fault.to_dict()


@dataclass(frozen=True, kw_only=True)
class FaultUnrecoverable(FaultDetected):
    """The fault needs more deflection than the surface has (``fault_unrecoverable``)."""
    event: ClassVar[str] = "fault_unrecoverable"


@dataclass(frozen=True, kw_only=True)
class FaultCleared(Alert):
    """The declared fault cleared (``fault_cleared``): what it was. ``reason`` (JSON only when
    set): why the service stopped tracking it without the detector seeing it clear
    (``vehicle_restarted``: the vehicle came back with its clock restarted, the core anew)."""
    event: ClassVar[str] = "fault_cleared"
    actuator: str | None
    kind: str | None
    channels: tuple[int, ...] = ()
    sensor: str | None = None
    reason: str | None = None

    def fields(self) -> dict[str, Any]:
        out: dict[str, Any] = {"actuator": self.actuator, "kind": self.kind,
                               "channels": list(self.channels)}
        if self.sensor is not None:
            out["sensor"] = self.sensor
        if self.reason is not None:
            out["reason"] = self.reason
        return out


@dataclass(frozen=True, kw_only=True)
class ControllerSwitched(Alert):
    """The MMST bank switched controllers (``controller_switched``: JSON ``from``, ``to``)."""
    event: ClassVar[str] = "controller_switched"
    from_model: str | None
    to_model: str | None

    def fields(self) -> dict[str, Any]:
        return {"from": self.from_model, "to": self.to_model}


@dataclass(frozen=True, kw_only=True)
class LinkLost(Alert):
    """No telemetry for ``silence_s`` (wall clock, s) > ``service.link_loss_periods`` periods
    (real time), or nothing from the vehicle, telemetry or HEARTBEAT, for ``silence_s`` >
    ``service.lockstep_link_loss_s`` (lockstep; ``Supervisor.loss_timeout_s``)."""
    event: ClassVar[str] = "link_lost"
    silence_s: float

    def fields(self) -> dict[str, Any]:
        return {"silence_s": self.silence_s}


@dataclass(frozen=True, kw_only=True)
class LinkRestored(Alert):
    """Telemetry back after ``outage_s`` (s)."""
    event: ClassVar[str] = "link_restored"
    outage_s: float

    def fields(self) -> dict[str, Any]:
        return {"outage_s": self.outage_s}


@dataclass(frozen=True, kw_only=True)
class SetpointRefused(Alert):
    """Setpoints not acted on (``setpoint_refused``): ``reason`` (one line, the latest),
    ``source`` (``zenoh`` or ``mavlink``; INTERFACES.md "Setpoints"), ``code`` (why, one of
    ``setpoint.REFUSAL_CODES``), ``count`` (the refusals of that source and code this alert
    stands for: at most one alert per ``tracking.refusal_alert_interval_s``)."""
    event: ClassVar[str] = "setpoint_refused"
    reason: str
    source: str
    code: str
    count: int = 1

    def fields(self) -> dict[str, Any]:
        return {"reason": self.reason, "source": self.source, "code": self.code,
                "count": self.count}


# ------------------------------------------------------------------------------------ status
@dataclass(frozen=True)
class FaultRecord:
    """The service's record of the latest fault (status ``fault``): the declaration's
    :class:`FaultInfo` as the core's latest view updates it, the declaration time ``t`` (s),
    ``active`` and, once cleared, ``cleared_t`` (s)."""
    info: FaultInfo
    t: float
    active: bool = True
    cleared_t: float | None = None

    def to_dict(self) -> dict[str, Any]:
        out = self.info.to_dict()
        out["t"] = self.t
        out["active"] = self.active
        if self.cleared_t is not None:
            out["cleared_t"] = self.cleared_t
        return out


def p99_max(a: np.ndarray) -> tuple[float, float]:
    """(99th percentile, maximum) of a 1-d float array (n >= 1): the percentile exactly as
    ``np.percentile(a, 99)`` (method "linear": virtual index v = 0.99 (n - 1), numpy's
    ``_lerp`` between the order statistics floor(v) and floor(v) + 1; NaN if any entry is),
    from one ``np.partition`` of a copy rather than ``np.percentile`` and ``max`` (~10x
    cheaper for the 2000-tick windows: the bus thread holds the GIL meanwhile, issue 13)."""
    n = a.size
    v = (n - 1) * 0.99
    lo = math.floor(v)
    hi = lo + 1
    if v >= n - 1:                      # at the top: the maximum (numpy's above-bounds rule)
        lo = hi = n - 1
    part = np.partition(a, sorted({lo, hi, n - 1}))
    mx = float(part[n - 1])             # NaN sorts last: NaN here iff a has one
    if math.isnan(mx):
        return math.nan, math.nan
    prev, nxt = float(part[lo]), float(part[hi])
    g = v - lo
    diff = nxt - prev
    p = nxt - diff * (1.0 - g) if g >= 0.5 else prev + diff * g
    return p, mx


def _p99(a: np.ndarray) -> float | None:
    return round(p99_max(a)[0], 1) if a.size else None


def _max(a: np.ndarray) -> float | None:
    return round(float(a.max()), 1) if a.size else None


# the loop counters reported in status ``loop`` (after the window figures), in their order
LOOP_COUNTERS = ("missed", "late_network", "ticks", "predicted", "filled", "resyncs",
                 "settle_resets", "applied", "applied_held", "predicted_late", "late_reported")


@dataclass(frozen=True, eq=False)
class LoopStats:
    """The loop figures (status ``loop``) as copied from the loop: the sliding windows of tick
    compute time, sample-to-command latency and lateness (µs, the filled part only, copies),
    the tick rate measured over the last second (Hz), the design rate (Hz) and the counters.
    :meth:`to_dict` computes the percentiles (off the loop)."""
    rate_hz: float
    design_hz: float | None
    tick_us: np.ndarray
    lat_us: np.ndarray
    late_us: np.ndarray
    counters: Mapping[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        c = self.counters
        tick_p99 = tick_max = None
        if self.tick_us.size:
            tick_p99, tick_max = (round(v, 1) for v in p99_max(self.tick_us))
        out: dict[str, Any] = {
            "rate_hz": round(self.rate_hz, 2),
            "design_hz": self.design_hz,
            "tick_us_p99": tick_p99,
            "tick_us_max": tick_max,
            "latency_us_p99": _p99(self.lat_us),
            "late_us_max": _max(self.late_us),
        }
        for k in LOOP_COUNTERS:
            out[k] = int(c.get(k, 0))
        return out


@dataclass(frozen=True, eq=False)
class Status:
    """One status snapshot (INTERFACES.md "Zenoh" status fields), copies only."""
    vehicle: str
    t: float
    seq: int
    mode: str
    controller: str | None
    residual: tuple[float, ...]
    sprt: tuple[float, ...]
    fault: FaultRecord | None
    loop: LoopStats
    commands: tuple[float, float]          # aileron, rudder (rad)
    link: Mapping[str, int] | None = None  # the MAVLink link's counters (a copy)
    # the setpoint tracked (``setpoint.Setpoint.as_status``: {"heading_deg" | "roll_deg": x,
    # "source"}), None: regulation to zero; its tracking error (deg; None without a setpoint)
    setpoint: Mapping[str, Any] | None = None
    tracking_error_deg: float | None = None
    faults: tuple[FaultRecord, ...] = ()   # every active fault, oldest first (issue 14)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "vehicle": self.vehicle, "t": self.t, "seq": self.seq, "mode": self.mode,
            "controller": self.controller, "residual": list(self.residual),
            "sprt": list(self.sprt),
            "fault": None if self.fault is None else self.fault.to_dict(),
            "faults": [f.to_dict() for f in self.faults],
            "loop": self.loop.to_dict(),
            "commands": {"aileron": self.commands[0], "rudder": self.commands[1]},
        }
        if self.link is not None:
            out["link"] = dict(self.link)
        out["setpoint"] = None if self.setpoint is None else dict(self.setpoint)
        out["tracking_error_deg"] = self.tracking_error_deg
        return out


def as_json_dict(obj: Any) -> Any:
    """The JSON object of a record (``to_dict``); anything else as it is (a dict)."""
    to_dict = getattr(obj, "to_dict", None)
    return to_dict() if callable(to_dict) else obj
