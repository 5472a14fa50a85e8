"""The simulator's control surfaces: runtime fault management over the shared surface model.

The deflection arithmetic -- fault shapes, stuck / float, mechanical and rate limits -- is
``aerosonde.surfaces.Surfaces`` (a batch of one here), the same model the offline evaluator flies;
its docstring is the definition of every fault kind. This module keeps what only a running
simulator needs: the :class:`Fault` records (scheduled with ``--fault`` / ``sim.faults`` or
injected with MAV_CMD_INJECT_FAILURE, replacing or clearing the active one), and the sub-step
bookkeeping of a telemetry period (the first sub-step evaluated at once, the rest queued and
evaluated together, in order, before anything reads or changes the surfaces).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Self

import numpy as np

import config
from aerosonde.surfaces import EPS, KIND_CODE, TIME_VARYING, Surfaces, fault_params

__all__ = ["Fault", "FaultRecord", "Actuators", "fault_from_spec", "EPS"]

DEFAULTS = config.FAULT_DEFAULTS   # one table of kinds and default parameters


@dataclass
class FaultRecord:
    """One active (or scheduled) fault of a part (a surface here, a sensor in ``sensors``):
    ``kind`` of the class's ``DEFAULTS`` table, ``onset`` s, ``params`` (defaults filled)."""
    kind: str
    onset: float
    params: dict = field(default_factory=dict)
    source: str = "schedule"     # "schedule" (--fault / sim.faults) or "inject" (MAVLink)

    DEFAULTS: ClassVar[dict] = DEFAULTS
    WHAT: ClassVar[str] = "fault"  # the error line's name of the record

    def __post_init__(self) -> None:
        if self.kind not in self.DEFAULTS:
            raise ValueError(f"unknown {self.WHAT} kind {self.kind!r}")
        full = dict(self.DEFAULTS[self.kind])
        full.update(self.params)
        self.params = full

    def describe(self) -> str:
        ps = " ".join(f"{k}={v:g}" for k, v in sorted(self.params.items()))
        return f"{self.kind} {ps}".strip()

    @classmethod
    def from_spec(cls, spec) -> Self:
        """The record of a scheduled ``config.FaultSpec``."""
        return cls(spec.kind, float(spec.onset_s), dict(spec.params), "schedule")


@dataclass
class Fault(FaultRecord):
    """One active (or scheduled) fault on one surface."""
    frozen: float | None = None  # stuck: the deflection it freezes (for the log)


def fault_from_spec(spec) -> Fault:
    """A :class:`Fault` from an ``config.FaultSpec``."""
    return Fault.from_spec(spec)


class Actuators:
    """Two surfaces [aileron, rudder] of one vehicle with their faults.

    ``begin(t, u)`` starts a period with the sub-step starting at t (``step`` does the same and
    evaluates it at once); ``queue(t, u)`` adds a later sub-step of the same period and
    ``period_deltas()`` returns the period's deflections (N, 2). Queued sub-steps are evaluated
    together, in order, before anything reads the surfaces (``delta``, ``peek``, ``is_static``
    under a rate limit) or changes a fault.
    """

    def __init__(self, limits, rate_limits, h: float) -> None:
        self.surfaces = Surfaces(limits, rate_limits, h, 1)
        self.faults: list[Fault | None] = [None, None]
        self._tv = False
        self._rows: list[np.ndarray] = []     # evaluated sub-steps of the period, (1, 2) each
        self._qt: list[float] = []
        self._qu: list = []

    # ------------------------------------------------------------------ faults
    def set_fault(self, j: int, fault: Fault) -> Fault | None:
        """Activate ``fault`` on surface j (replacing any active one); returns the old one."""
        self._flush()
        old = self.faults[j]
        s = self.surfaces
        if fault.kind == "stuck":
            # what aerosonde freezes: the deflection held over the sub-step before onset
            fault.frozen = float(s.delta[0, j])
        s.set_fault(j, KIND_CODE[fault.kind], fault.onset,
                    *fault_params(fault.kind, fault.params))
        self.faults[j] = fault
        self._update_tv()
        return old

    def clear_fault(self, j: int) -> Fault | None:
        self._flush()
        old = self.faults[j]
        self.faults[j] = None
        self.surfaces.clear_fault(j)
        self._update_tv()
        return old

    def _update_tv(self) -> None:
        self._tv = any(f is not None and KIND_CODE[f.kind] in TIME_VARYING for f in self.faults)

    # ------------------------------------------------------------------ deflections
    @property
    def delta(self) -> np.ndarray:
        """Deflections (2,) held over the latest sub-step (a view: do not modify)."""
        if self._qt:
            self._flush()
        return self.surfaces.delta[0]

    def begin(self, t: float, u) -> None:
        """Start a period with its first sub-step (starting at t, command u), evaluated when
        first needed: a period with a ramp or pulse train is evaluated in one call."""
        if self._qt:
            self._flush()
        self._rows = []
        self._qt.append(t)
        self._qu.append(u)

    def step(self, t: float, u) -> tuple[float, float]:
        """Deflections for the sub-step starting at t with command u; starts a new period."""
        if self._qt:
            self._flush()
        d = self.surfaces.deflect((t,), (u,))[0]
        self._rows = [d]
        return tuple(d[0].tolist())

    def queue(self, t: float, u) -> None:
        """The next sub-step of the period (starting at t, command u), evaluated later."""
        self._qt.append(t)
        self._qu.append(u)

    def period_deltas(self) -> np.ndarray:
        """Deflections (N, 2) of the sub-steps since the last ``step``, in order."""
        if self._qt:
            self._flush()
        rows = self._rows
        return rows[0] if len(rows) == 1 else np.concatenate(rows, axis=0)

    def _flush(self) -> None:
        if not self._qt:
            return
        u = np.array(self._qu, float)                           # (S, 2)
        if len(self._qt) == 1:                                   # one sub-step: u is (b=1, 2)
            self._rows.append(self.surfaces.deflect(self._qt, u)[0])
        else:
            self._rows.append(self.surfaces.deflect(self._qt, u[:, None, :])[:, 0, :])
        self._qt = []
        self._qu = []

    def peek(self, t: float, u) -> tuple[float, float]:
        """Deflections that a sub-step starting at t with command u would use (no state change)."""
        if self._qt:
            self._flush()
        return tuple(self.surfaces.deflect((t,), (u,), commit=False)[0, 0].tolist())

    def is_static(self) -> bool:
        """True when, for a constant command, the deflections cannot change after the latest
        sub-step (no ramp or pulse train active, no rate limit slewing)."""
        if self._tv:
            return False
        if not self.surfaces.rate_on:
            return True
        if self._qt:
            self._flush()
        return not self.surfaces.slewing[0]

    def active_kinds(self) -> tuple[str, str]:
        return tuple(f.kind if f is not None else "" for f in self.faults)  # type: ignore
