"""The campaign cut into chunks: rows of one phase's batch at one rate, each seeded alone
(:func:`chunk_seed`), run on an executor (this process, local processes or Dask) and merged
back in row order, so the result depends on the seed and the grid only."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import config

from .. import compound
from .grid import Grid, cells
from .monitors import Calibration
from .phases import PHASES, calibration, faults, fly, nofault

__all__ = ["Chunk", "chunk_seed", "chunks", "run_chunk", "merge", "run_stage"]

# noise stream of each phase: the FTC and nominal-LQG fault flights share theirs (same noise)
_STREAM = {"calibration": 1, "nofault": 2, "ftc": 3, "nominal": 3, "compound": 4}
# rough cost of a row-sample of each phase (its monitors), to start the longest chunks first
_COST = {"calibration": 1.0, "nofault": 1.5, "ftc": 1.5, "nominal": 5.0, "compound": 1.5}


@dataclass(frozen=True)
class Chunk:
    """Rows [start, stop) of one phase's batch at one rate; ``index`` counts from 0 in it."""
    phase: str
    rate_hz: float
    index: int
    start: int
    stop: int

    @property
    def name(self) -> str:
        return f"{self.rate_hz:g} Hz {self.phase} rows {self.start}-{self.stop - 1}"


def chunk_seed(seed: int, rate_hz: float, phase: str, index: int) -> int:
    """Noise seed of one chunk, from the campaign seed, the rate (in mHz), the phase's noise
    stream and the chunk's index only (``numpy.random.SeedSequence``): a chunk's result does
    not depend on where or when it ran, nor on which other rates the campaign has."""
    ss = np.random.SeedSequence([seed, round(rate_hz * 1000), _STREAM[phase], index])
    return int(ss.generate_state(1, np.uint64)[0])


def chunks(grid: Grid, phases=PHASES) -> list[Chunk]:
    """The chunks of ``phases`` at every rate of ``grid``, in (rate, phase, row) order."""
    out = []
    n_fault = len(cells(grid)) * grid.runs
    for r in grid.rates_hz:
        for ph in phases:
            n = grid.nofault[r][0] if ph in ("calibration", "nofault") else n_fault
            if ph == "compound":
                n = len(grid.compound) * grid.runs
            for i, a in enumerate(range(0, n, grid.chunk_rows)):
                out.append(Chunk(ph, r, i, a, min(n, a + grid.chunk_rows)))
    return out


def _cost(c: Chunk, grid: Grid) -> float:
    no_fault = c.phase in ("calibration", "nofault")
    dur = grid.nofault[c.rate_hz][1] if no_fault else grid.duration_s
    if c.phase == "compound":
        dur = compound.duration_s(grid)
    return (c.stop - c.start) * dur * c.rate_hz * _COST[c.phase]


def run_chunk(c: Chunk, cfg: config.Config, grid: Grid, seed: int, calib: Calibration | None,
              flight=None, pred=None) -> dict:
    """One chunk: its phase's batch on its rows with its own seed (``chunk_seed``);
    ``flight`` JSBSim aircraft (None: the linear plant), ``pred`` the bound's predictor."""
    s = chunk_seed(seed, c.rate_hz, c.phase, c.index)
    rows = (c.start, c.stop)
    if c.phase == "calibration":
        return calibration(cfg, c.rate_hz, grid, s, rows, flight)
    if c.phase == "nofault":
        assert calib is not None, "the no-fault phase runs after the calibration"
        return nofault(cfg, c.rate_hz, grid, s, calib, rows, flight)
    if c.phase == "compound":
        return compound.phase(cfg, c.rate_hz, grid, s, rows,
                              lambda d, fr, dur, **kw: fly(d, fr, dur, s, flight, rows[0], **kw))
    return faults(cfg, c.rate_hz, grid, s, calib, c.phase == "ftc", rows, flight, pred)


def merge(parts: list[dict]) -> dict:
    """One phase's result from its chunks' results in row order: per-row arrays (rows first)
    concatenated, counts and wall times summed, sweep threshold ``levels`` (the same in every
    chunk) kept."""
    out = {}
    for k, v in parts[0].items():
        vs = [p[k] for p in parts]
        if k == "levels":
            out[k] = v
        elif isinstance(v, dict):
            out[k] = merge(vs)
        elif isinstance(v, np.ndarray):
            out[k] = np.concatenate(vs, axis=0)
        elif isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
            out[k] = sum(vs)
        else:
            raise TypeError(f"chunk field {k!r} of type {type(v).__name__}: no merge rule")
    return out


def run_stage(ex, cs: list[Chunk], cfg: config.Config, grid: Grid, seed: int,
              calib: dict[float, Calibration], progress, flight=None,
              preds=None) -> dict[tuple[float, str], dict]:
    """Run the chunks ``cs`` on executor ``ex`` (the costliest submitted first); returns
    {(rate, phase): merged result}, the chunks merged in row order."""
    order = sorted(range(len(cs)), key=lambda i: -_cost(cs[i], grid))
    args = [(cs[i], cfg, grid, seed, calib.get(cs[i].rate_hz), flight,
             None if preds is None else preds[cs[i].rate_hz]) for i in order]
    res = ex.map(run_chunk, args, what="campaign chunk", names=[cs[i].name for i in order],
                 progress=progress)
    by: dict[tuple[float, str], list[tuple[int, dict]]] = {}
    for i, r in zip(order, res, strict=True):
        by.setdefault((cs[i].rate_hz, cs[i].phase), []).append((cs[i].index, r))
    return {k: merge([r for _, r in sorted(v, key=lambda t: t[0])]) for k, v in by.items()}
