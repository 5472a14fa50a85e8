"""A batch of Aerosonde vehicles flying one telemetry period at a time with the command held.

The plant (:class:`~aerosonde.plant.Plant`) and the surfaces (:class:`~aerosonde.surfaces.Surfaces`)
together, for callers whose command is constant over each period (the offline evaluator; the
simulator drives the same two objects sub-step by sub-step because its commands and faults may
arrive inside a period). Rows whose deflections are constant over the period take one exact
closed-form step (``Plant.advance_period`` with one deflection); the others (a fault starting
inside the period, a ramp or pulse train, a slewing rate limit) have their sub-steps evaluated
and take the closed-form period with one deflection per sub-step. Both are exact ZOH.
"""
from __future__ import annotations

import numpy as np

from .plant import Plant, _mv
from .surfaces import Surfaces, substep_times

__all__ = ["Vehicle"]


class Vehicle:
    """``batch`` vehicles: plant matrices, surfaces and states ``x`` (B, n).

    A plant with one (A, B) per row (``Plant.per_row``) must have ``batch`` rows.

    Disturbance and sensor noise are the caller's to draw (so a caller keeps its own random
    streams); ``advance`` takes the disturbance of the period.
    """

    def __init__(self, plant: Plant, limits, rate_limits, batch: int, x0=None) -> None:
        self.plant = plant
        self.B = int(batch)
        if plant.per_row and plant.A.shape[0] != self.B:
            raise ValueError(f"plant has {plant.A.shape[0]} rows of matrices, batch is {self.B}")
        self.surfaces = Surfaces(limits, rate_limits, plant.h, self.B)
        n = plant.n
        x0 = np.zeros(n) if x0 is None or len(x0) != n else np.asarray(x0, float)
        self.x = np.tile(x0, (self.B, 1))
        self.rate_hz = float(plant.rate_hz)
        self.N = int(plant.substeps)

    def set_rows(self, actuator, kind, onset, p1, p2, p3) -> None:
        """One fault per row (see :meth:`Surfaces.set_rows`)."""
        self.surfaces.set_rows(actuator, kind, onset, p1, p2, p3)

    def times(self, k: int) -> np.ndarray:
        """Sub-step start times of period k (the simulator's grid)."""
        return substep_times(k, self.rate_hz, self.N)

    def output(self) -> np.ndarray:
        """Noise-free output (B, p) at the current state, with the deflection held."""
        return self.plant.output(self.x, self.surfaces.delta)

    def advance(self, k: int, u, d) -> np.ndarray:
        """Fly period k, [t_k, t_k+1), with commands u (B, 2) held and disturbance d (B, q);
        returns the mean deflection (B, 2) over the period's sub-steps."""
        p = self.plant
        first, rows, seq = self.surfaces.period(self.times(k), u)
        x = self.x
        x_next = _mv(p.AdN, x) + _mv(p.BdN, first) + _mv(p.EdN, d)
        mean = first.copy()
        if rows.size:
            x_next[rows] = p.rows(rows).advance_period(x[rows], seq.transpose(1, 0, 2), d[rows])
            mean[rows] = seq.mean(axis=0)
        self.x = x_next
        return mean
