"""The campaign's grid: which faults, magnitudes, onsets, seeds and rates it flies (``FULL``,
``--quick`` = ``QUICK``), its cells and the fault rows of one rate built from them."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import config

from .. import compound
from ..scenario import FaultRows, fault_rows

__all__ = ["Grid", "FULL", "QUICK", "Cell", "FaultGrid", "cells", "fault_grid", "rows_of",
           "UNITS", "INTERMITTENT_PERIOD_S", "INTERMITTENT_WIDTH_S", "JSBSIM_CHUNK_ROWS"]

UNITS = {"abrupt": "rad", "incipient": "rad/s", "intermittent": "rad (period 1 s, width 0.08 s)",
         "stuck": "-", "float": "-", "loss": "effectiveness factor"}
INTERMITTENT_PERIOD_S = 1.0
JSBSIM_CHUNK_ROWS = 24         # rows per chunk when flying JSBSim (one aircraft per row)
INTERMITTENT_WIDTH_S = 0.08


@dataclass(frozen=True)
class Grid:
    kinds: tuple
    actuators: tuple
    magnitudes: dict             # kind -> tuple of levels ((None,) for stuck / float)
    onsets_s: tuple
    runs: int                    # seeds per cell
    window_s: float              # detection horizon and ISE window after onset
    rates_hz: tuple
    nofault: dict                # rate -> (rows, row duration s); calibration batch the same
    chunk_rows: int = 240        # rows per chunk (a worker's unit of work, seeded alone): FULL
                                 # batches of 1200 and 960 rows in 5 and 4 chunks (54 in all)
    compound: tuple = ()         # sensor and simultaneous-fault scenarios (.compound), FTC on

    @property
    def duration_s(self) -> float:
        return max(self.onsets_s) + self.window_s


FULL = Grid(
    kinds=config.FAULT_KINDS, actuators=config.ACTUATORS,
    magnitudes={"abrupt": (0.01, 0.03, 0.1, 0.3), "incipient": (0.02, 0.1, 1.0),
                "intermittent": (0.05, 0.2, 1.0), "stuck": (None,), "float": (None,),
                "loss": (0.75, 0.5, 0.25)},
    onsets_s=(1.0, 2.0), runs=16, window_s=2.5, rates_hz=(100.0, 250.0, 1000.0),
    nofault={100.0: (1200, 21.0), 250.0: (1200, 7.5), 1000.0: (1200, 2.4)},   # 7 + 2.5 + 0.8 h
    compound=compound.SCENARIOS)

QUICK = Grid(
    kinds=config.FAULT_KINDS, actuators=config.ACTUATORS,
    magnitudes={"abrupt": (0.1,), "incipient": (0.1,), "intermittent": (0.2,), "stuck": (None,),
                "float": (None,), "loss": (0.5,)},
    onsets_s=(0.5,), runs=3, window_s=1.5, rates_hz=(100.0, 250.0, 1000.0),
    nofault={100.0: (100, 6.0), 250.0: (100, 3.0), 1000.0: (100, 1.2)},
    compound=compound.QUICK_SCENARIOS)


@dataclass(frozen=True)
class Cell:
    """One cell of the grid: a fault kind on a surface at a magnitude (None for stuck and
    float; unit ``UNITS[kind]``) starting at ``onset_s``; ``Grid.runs`` rows (seeds) fly it."""
    kind: str
    actuator: str
    magnitude: float | None
    onset_s: float

    @property
    def group(self) -> tuple[str, str, float | None]:
        """(kind, actuator, magnitude): the summary's group, the onsets pooled."""
        return (self.kind, self.actuator, self.magnitude)

    def spec(self) -> config.FaultSpec:
        """The fault of this cell as the fault grammar parses it."""
        key = {"abrupt": "magnitude", "incipient": "rate", "intermittent": "amplitude",
               "loss": "factor"}.get(self.kind)
        s = f"{self.actuator}:{self.kind}@{self.onset_s!r}"
        if key is not None:
            s += f":{key}={self.magnitude!r}"
        if self.kind == "intermittent":
            s += f",period={INTERMITTENT_PERIOD_S!r},width={INTERMITTENT_WIDTH_S!r}"
        return config.parse_fault_spec(s)


def cells(grid: Grid) -> list[Cell]:
    """Every cell of ``grid``, in row order."""
    return [Cell(k, a, m, o) for k in grid.kinds for a in grid.actuators
            for m in grid.magnitudes[k] for o in grid.onsets_s]


@dataclass(frozen=True)
class FaultGrid:
    """The fault rows of one rate (every cell x ``grid.runs``), their cells and, per row, the
    index of its cell."""
    rows: FaultRows
    cells: list[Cell]
    cell_index: np.ndarray       # (rows,) int


def fault_grid(grid: Grid) -> FaultGrid:
    """The fault rows of one rate of ``grid``."""
    cl = cells(grid)
    specs: list[config.FaultSpec] = []
    cell_idx: list[int] = []
    for ci, c in enumerate(cl):
        specs += [c.spec()] * grid.runs
        cell_idx += [ci] * grid.runs
    return FaultGrid(fault_rows(specs), cl, np.array(cell_idx))


def rows_of(fr: FaultRows, rows: tuple[int, int]) -> FaultRows:
    """Rows [start, stop) of ``fr``."""
    sl = slice(*rows)
    return FaultRows(**{k: v[sl] for k, v in vars(fr).items()})
