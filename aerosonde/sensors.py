"""Sensor faults of a batch of vehicles (thesis eq. 3.10, f_s): the one definition of what a
faulty lateral sensor reports. Pure, batch-shaped.

Used by the simulator (a batch of one, ``sim_bridge.sensors``) and by the offline evaluator (a
batch of Monte Carlo runs, ``ftc_service.evaluation.scenario``). Shapes: ``B`` rows, ``m``
sensors per row in the measurement order [beta rad, p rad/s, r rad/s, phi rad, psi rad]
(``config.SENSORS``). A sensor fault changes the measurement only, never the state.

Each (row, sensor) holds at most one fault: a kind (``config.SENSOR_FAULT_KINDS`` index, -1
none), an onset and one parameter ``p1``. The fault is **active** in a sample taken at t when
t >= onset - EPS. With y the healthy reading (true output plus sensor noise) and
tau = t - onset:

* ``bias``: y + magnitude;
* ``drift``: y + rate * tau;
* ``stuck``: the healthy reading of the first active sample, repeated by every later one
  (captured then; a stuck replacing a stuck keeps the value).

Samples must be applied in time order (the capture carries over between calls).
"""
from __future__ import annotations

import numpy as np

import config

__all__ = ["SensorFaults", "sensor_param", "SENSOR_KIND_CODE", "BIAS", "DRIFT", "STUCK", "NONE",
           "EPS"]

EPS = 1e-9  # time tolerance (s) of an onset on the sample grid (aerosonde.surfaces.EPS)
NONE = -1
SENSOR_KIND_CODE = {k: i for i, k in enumerate(config.SENSOR_FAULT_KINDS)}
BIAS, DRIFT, STUCK = (SENSOR_KIND_CODE[k] for k in ("bias", "drift", "stuck"))


def sensor_param(kind: str, params: dict) -> float:
    """p1 of a sensor fault of ``kind``: magnitude (bias), rate (drift), 0 (stuck); defaults
    from ``config.SENSOR_FAULT_DEFAULTS``."""
    full = dict(config.SENSOR_FAULT_DEFAULTS[kind])
    full.update(params)
    return float(full.get("magnitude", full.get("rate", 0.0)))


class SensorFaults:
    """The sensor faults of ``batch`` vehicles with ``m`` sensors each (module docstring)."""

    def __init__(self, batch: int = 1, m: int = len(config.SENSORS)) -> None:
        B, m = int(batch), int(m)
        self.B, self.m = B, m
        self.kind = np.full((B, m), NONE)
        self.onset = np.full((B, m), np.inf)
        self.p1 = np.zeros((B, m))
        self.frozen = np.full((B, m), np.nan)
        self.any = False

    def set_fault(self, i: int, kind, onset, p1=0.0, rows=None) -> None:
        """Put a fault of ``kind`` (code, NONE clears) on sensor i of ``rows`` (all if None),
        replacing any (a stuck replacing a stuck keeps its captured value)."""
        r = slice(None) if rows is None else rows
        keep = (self.kind[r, i] == STUCK) & (np.asarray(kind) == STUCK)
        self.frozen[r, i] = np.where(keep, self.frozen[r, i], np.nan)
        self.kind[r, i] = kind
        self.onset[r, i] = np.where(np.asarray(kind) == NONE, np.inf, onset)
        self.p1[r, i] = p1
        self.any = bool(np.any(self.kind != NONE))

    def clear_fault(self, i: int, rows=None) -> None:
        self.set_fault(i, NONE, np.inf, rows=rows)

    def set_rows(self, sensor, kind, onset, p1) -> None:
        """One fault (or none: sensor or kind -1) per row, each a (B,) array; replaces all."""
        sensor = np.asarray(sensor)
        kind = np.where(sensor >= 0, np.asarray(kind), NONE)
        for i in range(self.m):
            on = (sensor == i) & (kind != NONE)
            self.kind[:, i] = np.where(on, kind, NONE)
            self.onset[:, i] = np.where(on, onset, np.inf)
            self.p1[:, i] = np.where(on, p1, 0.0)
        self.frozen[:] = np.nan
        self.any = bool(np.any(self.kind != NONE))

    def active(self, t: float) -> np.ndarray:
        """(B, m) True where a fault is active in a sample at t."""
        return (self.kind != NONE) & (self.onset - EPS <= t)

    def apply(self, t: float, y: np.ndarray) -> np.ndarray:
        """The readings (B, m) of a sample taken at t whose healthy readings are ``y`` (B, m)
        (returned unchanged, not copied, when no fault is set). Captures stuck values."""
        if not self.any:
            return y
        y = np.asarray(y, float)
        on = self.active(t)
        if not on.any():
            return y
        k = self.kind
        tau = np.where(on, t - np.where(np.isfinite(self.onset), self.onset, 0.0), 0.0)
        out = y + np.where(on & (k == BIAS), self.p1, 0.0) \
            + np.where(on & (k == DRIFT), self.p1 * tau, 0.0)
        st = on & (k == STUCK)
        if st.any():
            cap = st & np.isnan(self.frozen)
            if cap.any():
                self.frozen = np.where(cap, y, self.frozen)
            out = np.where(st, self.frozen, out)
        return out
