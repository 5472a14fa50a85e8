"""The campaign's phases at one rate, each on a range of rows (a chunk): the calibration and
evaluation no-fault batches, the fault batch with FTC and the same rows with the nominal LQG
held (the baselines, ROC sweeps and the full-information bound on it). Each returns a dict of
per-row arrays (rows first), counts and its wall time, which :func:`.chunks.merge` puts back
together in row order."""
from __future__ import annotations

import time
from typing import Any

import numpy as np

import config

from ...core.design import Design, design
from .. import baselines as bl
from ..bound import InfoBound
from ..scenario import FaultRows, fault_rows, run_batch
from .grid import Grid, fault_grid, rows_of
from .monitors import DETECTORS, Calibration, IseWindow, detectors, sweep_arrays

__all__ = ["PHASES", "fly", "calibration", "calibrated", "nofault", "faults"]

PHASES = ("calibration", "nofault", "ftc", "nominal")


def fly(d: Design, fr: FaultRows, dur: float, seed: int, flight, row0: int, **kw):
    """``run_batch`` on the linear plant, or on JSBSim aircraft (``flight``; rows seeded from
    (seed, row0 + i), JSBSim at ``robustness.JSBSIM_PHYSICS_HZ``)."""
    if flight is None:
        return run_batch(d, fr, dur, seed=seed, **kw)
    from ..robustness import jsbsim_substeps
    return run_batch(d, fr, dur, seed=seed, flight=flight, row0=row0,
                     substeps=jsbsim_substeps(d.rate_hz), **kw)


def calibration(cfg: config.Config, rate: float, grid: Grid, seed: int, rows: tuple[int, int],
                flight=None) -> dict:
    """Phase 1 on ``rows``: the largest fixed-threshold and CUSUM statistics of a no-fault
    batch (FTC on), and the service's detections on it."""
    d = design(cfg, rate)
    n = rows[1] - rows[0]
    dur = grid.nofault[rate][1]
    fixed = bl.FixedThreshold(bl.residual_sigma(d), n, [np.inf])
    cus = bl.Cusum(d.p, n, [np.inf])
    t0 = time.perf_counter()
    tr = fly(d, fault_rows([None] * n), dur, seed, flight, rows[0], monitors=[fixed, cus])
    return dict(fixed_stat_max=fixed.sweep.stat_max, cusum_stat_max=cus.sweep.stat_max,
                ftc_detections=int(tr.detections.sum()), wall=time.perf_counter() - t0)


def calibrated(rate: float, grid: Grid, merged: dict) -> Calibration:
    """The calibrated thresholds from the merged calibration chunks of one rate."""
    rows, dur = grid.nofault[rate]
    return Calibration(fixed=bl.calibrated_threshold(merged["fixed_stat_max"]),
                       cusum=bl.calibrated_threshold(merged["cusum_stat_max"]),
                       ftc_detections=merged["ftc_detections"], hours=rows * dur / 3600,
                       wall=merged["wall"])


def nofault(cfg: config.Config, rate: float, grid: Grid, seed: int, calib: Calibration,
            rows: tuple[int, int], flight=None) -> dict:
    """Phase 2 on ``rows``: every detector along its threshold sweep on fresh no-fault noise
    (FTC on), and the service's own detections."""
    d = design(cfg, rate)
    n = rows[1] - rows[0]
    dur = grid.nofault[rate][1]
    dets = detectors(d, n, None, calib, DETECTORS)
    t0 = time.perf_counter()
    tr = fly(d, fault_rows([None] * n), dur, seed, flight, rows[0],
             monitors=list(dets.values()))
    return dict(ftc_core_detections=int(tr.detections.sum()),
                sweeps={k: sweep_arrays(v) for k, v in dets.items()},
                wall=time.perf_counter() - t0)


def faults(cfg: config.Config, rate: float, grid: Grid, seed: int, calib: Calibration | None,
           ftc: bool, rows: tuple[int, int], flight=None, pred=None) -> dict:
    """Phase 3 (``ftc``) or 4 (the nominal LQG held) on the fault ``rows``: ISE of phi and
    beta; with FTC the service's detections, isolation and kind; without, every detector's
    sweep and the full-information bound (``pred``: its predictor on JSBSim)."""
    d = design(cfg, rate)
    fr = rows_of(fault_grid(grid).rows, rows)
    B = fr.actuator.shape[0]
    ise = IseWindow(d, fr.onset_s, grid.window_s)
    mons: list[Any] = [ise]
    if ftc:
        dets = {}
    else:
        # every detector, the service's SPRT replica included, on the nominal flight: a
        # threshold other than the service's must not see data reconfigured by the service
        dets = detectors(d, B, fr.onset_s, calib, DETECTORS)
        if pred is None:
            bound = InfoBound(d, fr)
        else:
            from ..robustness import jsbsim_substeps
            bound = InfoBound(d, fr, substeps=jsbsim_substeps(rate), predictor=pred)
        mons.append(bound)
    mons += list(dets.values())
    t0 = time.perf_counter()
    tr = fly(d, fr, grid.duration_s, seed, flight, rows[0], ftc=ftc, monitors=mons)
    wall = time.perf_counter() - t0
    out = dict(ise_phi=ise.phi, ise_beta=ise.beta,
               sweeps={k: sweep_arrays(v) for k, v in dets.items()}, wall=wall)
    if ftc:
        out.update(first_det=tr.first_detection_s, pre_fa=tr.false_alarms,
                   act=tr.actuator_at_detection, act_decl=tr.actuator_at_declaration,
                   kind=tr.kind_final, unrec=tr.unrecoverable)
    else:
        out.update(bound=bound.bound_s)
    return out
