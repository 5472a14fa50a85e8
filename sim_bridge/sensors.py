"""The simulator's lateral sensors: runtime fault management over the shared sensor-fault model.

What a faulty sensor reports -- bias, drift, stuck -- is ``aerosonde.sensors.SensorFaults`` (a
batch of one here), the model the offline evaluator flies too; its docstring is the definition.
This module keeps what only a running simulator needs: the :class:`SensorFault` records
(scheduled with ``--fault`` / ``sim.faults`` or injected with MAV_CMD_INJECT_FAILURE, replacing
or clearing the active one) and their names for the log, the notices and the truth CSV.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

import config
from aerosonde.sensors import SENSOR_KIND_CODE, SensorFaults, sensor_param

from .actuators import FaultRecord

__all__ = ["SensorFault", "Sensors", "sensor_fault_from_spec"]

DEFAULTS = config.SENSOR_FAULT_DEFAULTS


@dataclass
class SensorFault(FaultRecord):
    """One active (or scheduled) fault on one sensor: ``kind`` of
    ``config.SENSOR_FAULT_KINDS``, ``onset`` s, ``params`` (defaults filled)."""
    DEFAULTS: ClassVar[dict] = DEFAULTS
    WHAT: ClassVar[str] = "sensor fault"


def sensor_fault_from_spec(spec) -> SensorFault:
    """A :class:`SensorFault` from a sensor ``config.FaultSpec``."""
    return SensorFault.from_spec(spec)


class Sensors:
    """The five lateral sensors [beta, p, r, phi, psi] of one vehicle with their faults."""

    def __init__(self) -> None:
        self.model = SensorFaults(1, len(config.SENSORS))
        self.faults: list[SensorFault | None] = [None] * len(config.SENSORS)

    @property
    def any(self) -> bool:
        return self.model.any

    def set_fault(self, i: int, fault: SensorFault) -> SensorFault | None:
        """Activate ``fault`` on sensor i (replacing any active one); returns the old one."""
        old = self.faults[i]
        self.model.set_fault(i, SENSOR_KIND_CODE[fault.kind], fault.onset,
                             sensor_param(fault.kind, fault.params))
        self.faults[i] = fault
        return old

    def clear_fault(self, i: int) -> SensorFault | None:
        old = self.faults[i]
        self.faults[i] = None
        self.model.clear_fault(i)
        return old

    def frozen(self, i: int) -> float:
        """The value a stuck sensor i repeats (nan before its first active sample)."""
        return float(self.model.frozen[0, i])

    def apply(self, t: float, y) -> list[float]:
        """The readings of a sample at t whose healthy readings are ``y`` (5 floats)."""
        return self.model.apply(t, np.asarray(y, float).reshape(1, -1))[0].tolist()

    def active_kinds(self) -> tuple[str, ...]:
        return tuple(f.kind if f is not None else "" for f in self.faults)
