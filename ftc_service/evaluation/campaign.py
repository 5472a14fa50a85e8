"""``ftc-eval campaign``: Monte Carlo detection / false-alarm / isolation / regulation statistics
of the FTC supervisor against baselines, through the same batch-shaped core as the service.

Grid (``FULL``; ``--quick`` = ``QUICK``): fault kind (abrupt, incipient, intermittent, stuck,
float, loss) x actuator (aileron, rudder) x magnitude (abrupt step rad, incipient rate rad/s,
intermittent amplitude rad with period 1 s and width 0.08 s, loss factor; none for stuck and
float) x onset time x telemetry rate (a ``design(cfg, rate)`` per rate) x seeds, plus long
no-fault batches. Per rate four batches (phases), a row per run, each cut into chunks of
``Grid.chunk_rows`` rows, one ``run_batch`` call per chunk:

1. calibration no-fault batch (FTC on): the largest fixed-threshold and CUSUM statistics, which
   become those detectors' thresholds (zero alarms on it: the main detector's false-alarm rate);
2. evaluation no-fault batch (fresh noise, FTC on): alarms per hour of every detector at its
   operating threshold and along its ROC threshold grid;
3. fault batch with FTC: detection delay of the service's detector, isolation, classification,
   ISE of phi and beta;
4. the same fault rows, same seed (same noise), with the nominal LQG held (``ftc=False``): ISE
   without reconfiguration; the baselines' delays (a vehicle that has only that detector flies
   the nominal LQG), every detector's ROC delays (thresholds swept online; the service's SPRT
   through a replica) and the full-information bound. Before the first detection runs 3 and 4
   are identical sample for sample, so the service's delay is the same in both.

Chunks and seeds: a chunk's noise seed comes from the campaign seed, the rate, the phase and
the chunk's index only (:func:`chunk_seed`; the fault chunks of 3 and 4 share theirs), and the
chunks of a phase are put back together in row order, so the result depends on ``--seed`` and
the grid (``chunk_rows`` included), not on where the chunks ran (this process, ``--jobs N``
processes, or a Dask cluster, ``--scheduler ADDR``: :mod:`.executor`) or in what order they
finished. The calibration and FTC chunks of every rate run first, then the no-fault and
nominal chunks that need the calibrated thresholds.

Definitions:

* delay = first alarm time after onset - onset (alarm at sample t_k; a fault starting at t_f
  shows in the sample after it, so one sample period T is a hard lower bound); a run is
  *missed* if nothing fires within ``window_s`` after onset. median / p95 / max over the
  detected runs of a group.
* isolation / classification accuracy: fraction of the detected runs whose isolated actuator /
  kind (as the core reports them at the end of the first detection's classification window)
  is the injected one. Isolation *at declaration*: the same fraction for the surface named by
  the first detection itself (what the ``fault_detected`` alert carries); a declaration that
  names no surface counts as wrong (``declared_without_surface`` counts them: 0 expected).
* false alarms per hour: alarm events in the evaluation no-fault batch / its simulated hours;
  pre-onset alarms: alarm events at t <= onset in the fault batches.
* ISE: sum of phi^2 T (resp. beta^2 T, true state) over [onset, onset + window_s).
* full-information bound (``InfoBound``): the nominal model's steady-state Kalman filter on all
  five outputs (``design.bank[0]``: A_d, C, M, S; it sees the disturbance as process noise) has
  innovations e_k ~ N(mu_k, S) where the fault signature obeys
  sig_{k+1} = A_d (I - M C) sig_k + B_d f_k, mu_k = C sig_k, with f_k = delta_k - u_k the
  equivalent additive surface fault actually applied (mean over the physics sub-steps; for
  stuck / float / loss it depends on the realised command, so it is computed per run, online).
  An omniscient detector that knows the signature has the log-likelihood ratio
  sum_j (mu_j' S^-1 e_j - mu_j' S^-1 mu_j / 2) with mean D_k = 1/2 sum_{j<=k} mu_j' S^-1 mu_j
  (half the cumulative SNR). The bound is t_k - onset at the first sample with
  D_k >= ln((1 - beta) / alpha) (the service's SPRT threshold, 20.7 nats by default): the delay
  at which even full information reaches the detector's evidence level on average. It is a
  reference, not a per-run guarantee (noise can make a run faster).

``--json`` keys (all times s, rates Hz):

* ``quick`` bool, ``seed``, ``config``, ``jobs``, ``executor``: {``kind`` (in-process,
  processes, dask), ``scheduler`` (address or null), ``workers`` (at the start), ``chunks``},
  ``grid``: {``kinds``, ``actuators``,
  ``magnitudes`` {kind: [levels] or [null]}, ``magnitude_unit`` {kind: unit}, ``onsets_s``,
  ``runs_per_cell`` (seeds per kind x actuator x magnitude x onset), ``duration_s``,
  ``window_s``, ``rates_hz``, ``chunk_rows``, ``fault_rows_per_rate``}
* ``detectors``: {name: description}; names ``ftc`` (the service), ``thesis_sprt``,
  ``fixed_threshold``, ``cusum``, ``px4_attitude``; ``nominal_lqg`` is the ftc=False flight.
* ``no_fault``: {``hours_total``, ``calibration_hours_total``, ``per_rate``: [{``rate_hz``,
  ``hours``, ``calibration_hours``, ``rows``, ``row_duration_s``, ``thresholds`` {detector:
  operating threshold}, ``alarms`` {detector: count}, ``alarms_per_hour`` {detector: rate}}]}
* ``groups``: one per (rate, kind, actuator, magnitude), pooled over onsets and seeds: {``rate_hz``,
  ``kind``, ``actuator``, ``magnitude`` (null for stuck/float), ``runs``,
  ``bound_one_sample_s``, ``bound_full_info_s`` {``median``, ``max``} (null if never reached),
  ``detectors`` {name: {``detected``, ``missed``, ``detected_frac``, ``delay_s`` {``median``,
  ``p95``, ``max``} (nulls if none), ``pre_onset_alarms``}}, ``isolation_correct_frac``,
  ``isolation_at_declaration_correct_frac``, ``classification_correct_frac`` (over detected
  runs; null if none), ``declared_without_surface`` (detected runs), ``kind_mode``,
  ``unrecoverable_frac``, ``nominal_max_abs_phi_deg`` {``median``, ``max``} (largest |phi| of
  each nominal-LQG run, what the PX4 check sees), ``ise_phi`` / ``ise_beta`` {``ftc_median``,
  ``nominal_median``, ``ftc_better_frac``}, ``delay_s_median_by_onset`` {onset: median of ftc}}
* ``pre_onset``: per rate {``hours``, ``alarms`` {detector: count}}
* ``isolation``: per rate {``rate_hz``, ``detected`` (fault runs detected within the window),
  ``at_declaration_correct_frac``, ``final_correct_frac``, ``declared_without_surface``}, all
  fault runs of the rate pooled
* ``roc``: [{``rate_hz``, ``detector``, ``levels`` (threshold values, ``operating`` index 0 is
  the operating point), ``level_unit``, ``fa_per_hour``, ``delay_s_median`` (over all fault
  rows of that rate, a miss counting as infinite; null when more than half are missed),
  ``detected_frac``}]
* ``compound``: sensor faults and simultaneous surface faults, FTC on (:mod:`.compound`: its
  rows, one per rate and scenario, and their fields)
* ``checks``: {rate: {``ftc_replica_matches_core``: fraction of fault rows where the ROC replica
  of the main SPRT at the operating threshold (nominal flight) first fires at the core's first
  detection (FTC flight); 1.0 expected}}
* ``wall_s``: {``total``, ``per_rate`` phase times: the sum of the phase's chunk times, where
  they ran}, ``report``: PNG paths (with ``--report``)
"""
from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

import config

from ..core.design import Design, design
from ..core.isolation import KINDS
from . import baselines as bl
from . import cli_common as common
from . import compound
from .bound import InfoBound
from .executor import Progress, open_executor
from .scenario import FaultRows, fault_rows, run_batch

__all__ = ["Grid", "FULL", "QUICK", "InfoBound", "IseWindow", "Chunk", "chunks", "chunk_seed",
           "campaign", "print_table", "write_report", "add_arguments", "run_cli"]

DETECTORS = {
    "ftc": "the service: whitened residuals, two-sided Wald SPRT (alpha=1e-9, beta=1e-3, M=8)",
    "thesis_sprt": "thesis 7.2.1 settings: one-sided SPRT, alpha=beta=0.2, M=1 sigma, "
                   "residual / stationary std (no whitening)",
    "fixed_threshold": "max |residual| / stationary std > c, c calibrated to 0 alarms on a "
                       "separate no-fault batch",
    "cusum": "two-sided CUSUM (k=0.5) on the whitened innovations, h calibrated to 0 alarms "
             "on a separate no-fault batch",
    "px4_attitude": "PX4 FailureDetector roll check |phi| > 60 deg for 0.3 s (nominal LQG)",
}
BASELINES = ("thesis_sprt", "fixed_threshold", "cusum", "px4_attitude")
UNITS = {"abrupt": "rad", "incipient": "rad/s", "intermittent": "rad (period 1 s, width 0.08 s)",
         "stuck": "-", "float": "-", "loss": "effectiveness factor"}
LEVEL_UNITS = {"ftc": "SPRT upper threshold, nats", "thesis_sprt": "SPRT upper threshold, nats",
               "fixed_threshold": "|r|/sigma", "cusum": "CUSUM h",
               "px4_attitude": "roll limit, deg"}
# ROC threshold grids (the operating point is prepended)
SWEEP = {
    "ftc": [4.0, 7.0, 10.0, 14.0, 30.0, 45.0],          # one sprt.update per level: keep short
    "thesis_sprt": [3.0, 5.0, 8.0, 12.0, 20.0, 30.0, 50.0, 80.0],
    "fixed_threshold": [3.0, 3.5, 4.0, 4.5, 5.0, 6.0, 7.0, 8.0],
    "cusum": [3.0, 5.0, 7.0, 9.0, 12.0, 16.0, 22.0, 30.0],
    "px4_attitude": [15.0, 30.0, 45.0],
}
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


def _spec(kind: str, actuator: str, mag, onset: float) -> config.FaultSpec:
    key = {"abrupt": "magnitude", "incipient": "rate", "intermittent": "amplitude",
           "loss": "factor"}.get(kind)
    s = f"{actuator}:{kind}@{onset!r}"
    if key is not None:
        s += f":{key}={mag!r}"
    if kind == "intermittent":
        s += f",period={INTERMITTENT_PERIOD_S!r},width={INTERMITTENT_WIDTH_S!r}"
    return config.parse_fault_spec(s)


def cells(grid: Grid) -> list[tuple]:
    """(kind, actuator, magnitude, onset) of every cell, in row order."""
    return [(k, a, m, o) for k in grid.kinds for a in grid.actuators
            for m in grid.magnitudes[k] for o in grid.onsets_s]


# ------------------------------------------------------------------------------ monitors
class IseWindow:
    """Integral of phi^2 and beta^2 (true state) over [onset, onset + window) per row."""

    def __init__(self, design: Design, onset_s: np.ndarray, window_s: float):
        self.onset = np.asarray(onset_s, float)
        self.end = self.onset + window_s - 1e-9
        self.T = design.T_s
        self.c_beta = np.asarray(design.model.C[0], float)
        self.phi = np.zeros(self.onset.shape[0])
        self.beta = np.zeros(self.onset.shape[0])

    def update(self, t, res, y, x):
        w = (t >= self.onset - 1e-9) & (t < self.end)
        if w.any():
            self.phi += np.where(w, x[:, 3] ** 2, 0.0) * self.T
            self.beta += np.where(w, (x @ self.c_beta) ** 2, 0.0) * self.T
        return np.zeros(self.onset.shape[0], bool)


# ----------------------------------------------------------------------------- one rate
def _levels(name: str, operating: float) -> list[float]:
    return [operating] + SWEEP[name]


def _sweep_arrays(det) -> dict:
    sw = det.sweep
    return dict(levels=sw.levels.copy(), first_s=sw.first_s, count=sw.count,
                count_pre=sw.count_pre, stat_max=sw.stat_max)


def _fly(d: Design, fr: FaultRows, dur: float, seed: int, flight, row0: int, **kw):
    """``run_batch`` on the linear plant, or on JSBSim aircraft (``flight``; rows seeded from
    (seed, row0 + i), JSBSim at ``robustness.JSBSIM_PHYSICS_HZ``)."""
    if flight is None:
        return run_batch(d, fr, dur, seed=seed, **kw)
    from .robustness import jsbsim_substeps
    return run_batch(d, fr, dur, seed=seed, flight=flight, row0=row0,
                     substeps=jsbsim_substeps(d.rate_hz), **kw)


def _phase_calibration(cfg, rate, grid: Grid, seed, rows, flight=None):
    d = design(cfg, rate)
    n = rows[1] - rows[0]
    dur = grid.nofault[rate][1]
    fixed = bl.FixedThreshold(bl.residual_sigma(d), n, [np.inf])
    cus = bl.Cusum(d.p, n, [np.inf])
    t0 = time.perf_counter()
    tr = _fly(d, fault_rows([None] * n), dur, seed, flight, rows[0], monitors=[fixed, cus])
    return dict(fixed_stat_max=fixed.sweep.stat_max, cusum_stat_max=cus.sweep.stat_max,
                ftc_detections=int(tr.detections.sum()), wall=time.perf_counter() - t0)


def _calibration(rate, grid: Grid, merged: dict) -> dict:
    """The calibrated thresholds from the merged calibration chunks of one rate."""
    rows, dur = grid.nofault[rate]
    return dict(fixed=bl.calibrated_threshold(merged["fixed_stat_max"]),
                cusum=bl.calibrated_threshold(merged["cusum_stat_max"]),
                ftc_detections=merged["ftc_detections"], hours=rows * dur / 3600,
                wall=merged["wall"])


def _detectors(d: Design, B: int, onset, calib: dict, which) -> dict:
    sig = bl.residual_sigma(d)
    out: dict[str, Any] = {}
    if "ftc" in which:
        out["ftc"] = bl.MainSprt(d, B, _levels("ftc", d.sprt.upper), onset)
    if "thesis_sprt" in which:
        out["thesis_sprt"] = bl.ThesisSprt(sig, B, levels=_levels("thesis_sprt", math.log(4.0)),
                                           onset_s=onset)
    if "fixed_threshold" in which:
        out["fixed_threshold"] = bl.FixedThreshold(
            sig, B, _levels("fixed_threshold", calib["fixed"]), onset)
    if "cusum" in which:
        out["cusum"] = bl.Cusum(d.p, B, _levels("cusum", calib["cusum"]), onset_s=onset)
    if "px4_attitude" in which:
        out["px4_attitude"] = bl.Px4Attitude(B, _levels("px4_attitude", 60.0), onset_s=onset)
    return out


def _phase_nofault(cfg, rate, grid: Grid, seed, calib, rows, flight=None):
    d = design(cfg, rate)
    n = rows[1] - rows[0]
    dur = grid.nofault[rate][1]
    dets = _detectors(d, n, None, calib, DETECTORS)
    t0 = time.perf_counter()
    tr = _fly(d, fault_rows([None] * n), dur, seed, flight, rows[0],
              monitors=list(dets.values()))
    return dict(ftc_core_detections=int(tr.detections.sum()),
                sweeps={k: _sweep_arrays(v) for k, v in dets.items()},
                wall=time.perf_counter() - t0)


def _fault_rows(grid: Grid) -> tuple[FaultRows, list[tuple], np.ndarray]:
    """The fault rows of one rate (every cell x ``grid.runs``), their cells and row -> cell."""
    cl = cells(grid)
    specs, cell_idx = [], []
    for ci, (k, a, m, o) in enumerate(cl):
        specs += [_spec(k, a, m, o)] * grid.runs
        cell_idx += [ci] * grid.runs
    return fault_rows(specs), cl, np.array(cell_idx)


def _rows_of(fr: FaultRows, rows) -> FaultRows:
    """Rows [start, stop) of ``fr``."""
    sl = slice(*rows)
    return FaultRows(**{k: v[sl] for k, v in vars(fr).items()})


def _phase_faults(cfg, rate, grid: Grid, seed, calib, ftc: bool, rows, flight=None, pred=None):
    d = design(cfg, rate)
    fr = _rows_of(_fault_rows(grid)[0], rows)
    B = fr.actuator.shape[0]
    ise = IseWindow(d, fr.onset_s, grid.window_s)
    mons: list[Any] = [ise]
    if ftc:
        dets = {}
    else:
        # every detector, the service's SPRT replica included, on the nominal flight: a
        # threshold other than the service's must not see data reconfigured by the service
        dets = _detectors(d, B, fr.onset_s, calib, DETECTORS)
        if pred is None:
            bound = InfoBound(d, fr)
        else:
            from .robustness import jsbsim_substeps
            bound = InfoBound(d, fr, substeps=jsbsim_substeps(rate), predictor=pred)
        mons.append(bound)
    mons += list(dets.values())
    t0 = time.perf_counter()
    tr = _fly(d, fr, grid.duration_s, seed, flight, rows[0], ftc=ftc, monitors=mons)
    wall = time.perf_counter() - t0
    out = dict(ise_phi=ise.phi, ise_beta=ise.beta,
               sweeps={k: _sweep_arrays(v) for k, v in dets.items()}, wall=wall)
    if ftc:
        out.update(first_det=tr.first_detection_s, pre_fa=tr.false_alarms,
                   act=tr.actuator_at_detection, act_decl=tr.actuator_at_declaration,
                   kind=tr.kind_final, unrec=tr.unrecoverable)
    else:
        out.update(bound=bound.bound_s)
    return out


# ------------------------------------------------------------------------------- chunks
PHASES = ("calibration", "nofault", "ftc", "nominal")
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
    nofault = c.phase in ("calibration", "nofault")
    dur = grid.nofault[c.rate_hz][1] if nofault else grid.duration_s
    if c.phase == "compound":
        dur = compound.duration_s(grid)
    return (c.stop - c.start) * dur * c.rate_hz * _COST[c.phase]


def _run_chunk(c: Chunk, cfg, grid: Grid, seed: int, calib, flight=None, pred=None):
    """One chunk: its phase's batch on its rows with its own seed (``chunk_seed``);
    ``flight`` JSBSim aircraft (None: the linear plant), ``pred`` the bound's predictor."""
    s = chunk_seed(seed, c.rate_hz, c.phase, c.index)
    rows = (c.start, c.stop)
    if c.phase == "calibration":
        return _phase_calibration(cfg, c.rate_hz, grid, s, rows, flight)
    if c.phase == "nofault":
        return _phase_nofault(cfg, c.rate_hz, grid, s, calib, rows, flight)
    if c.phase == "compound":
        return compound.phase(cfg, c.rate_hz, grid, s, rows,
                              lambda d, fr, dur, **kw: _fly(d, fr, dur, s, flight, rows[0], **kw))
    return _phase_faults(cfg, c.rate_hz, grid, s, calib, c.phase == "ftc", rows, flight, pred)


def _merge(parts: list[dict]) -> dict:
    """One phase's result from its chunks' results in row order: per-row arrays (rows first)
    concatenated, counts and wall times summed, sweep threshold ``levels`` (the same in every
    chunk) kept."""
    out = {}
    for k, v in parts[0].items():
        vs = [p[k] for p in parts]
        if k == "levels":
            out[k] = v
        elif isinstance(v, dict):
            out[k] = _merge(vs)
        elif isinstance(v, np.ndarray):
            out[k] = np.concatenate(vs, axis=0)
        elif isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
            out[k] = sum(vs)
        else:
            raise TypeError(f"chunk field {k!r} of type {type(v).__name__}: no merge rule")
    return out


def _run_stage(ex, cs: list[Chunk], cfg, grid: Grid, seed: int, calib: dict,
               progress, flight=None, preds=None) -> dict:
    """Run the chunks ``cs`` on executor ``ex`` (the costliest submitted first); returns
    {(rate, phase): merged result}, the chunks merged in row order."""
    order = sorted(range(len(cs)), key=lambda i: -_cost(cs[i], grid))
    args = [(cs[i], cfg, grid, seed, calib.get(cs[i].rate_hz), flight,
             None if preds is None else preds[cs[i].rate_hz]) for i in order]
    res = ex.map(_run_chunk, args, what="campaign chunk", names=[cs[i].name for i in order],
                 progress=progress)
    by: dict = {}
    for i, r in zip(order, res, strict=True):
        by.setdefault((cs[i].rate_hz, cs[i].phase), []).append((cs[i].index, r))
    return {k: _merge([r for _, r in sorted(v, key=lambda t: t[0])]) for k, v in by.items()}


# ------------------------------------------------------------------------------ summaries
def _stats(v: np.ndarray) -> dict:
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"median": None, "p95": None, "max": None}
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "max": float(np.max(v))}


def _fnone(v) -> float | None:
    return None if v is None or not np.isfinite(v) else float(v)


def _summarise_rate(rate, grid: Grid, cal, nf, fa, nom) -> tuple:
    fr, cl, cell_idx = _fault_rows(grid)
    T = 1.0 / rate
    W = grid.window_s + 1e-9
    onset = fr.onset_s

    def delays(first):
        dl = first - onset
        return np.where(np.isfinite(dl) & (dl <= W), dl, np.nan)

    det_delay = {"ftc": delays(fa["first_det"])}
    pre = {"ftc": fa["pre_fa"]}
    for name in BASELINES:
        det_delay[name] = delays(nom["sweeps"][name]["first_s"][:, 0])
        pre[name] = nom["sweeps"][name]["count_pre"][:, 0]
    # groups: (kind, actuator, magnitude), pooled over onsets
    groups = []
    keys = []
    for (k, a, m, _o) in cl:
        if (k, a, m) not in keys:
            keys.append((k, a, m))
    cell_key = np.array([keys.index((k, a, m)) for (k, a, m, o) in cl])
    row_key = cell_key[cell_idx]
    for gi, (k, a, m) in enumerate(keys):
        sel = row_key == gi
        n = int(sel.sum())
        g = {"rate_hz": rate, "kind": k, "actuator": a, "magnitude": m, "runs": n,
             "bound_one_sample_s": T}
        b = nom["bound"][sel]
        g["bound_full_info_s"] = {"median": _fnone(np.median(b)) if np.isfinite(b).all() else
                                  (_fnone(np.nanmedian(b)) if np.isfinite(b).mean() >= 0.5
                                   else None),
                                  "max": _fnone(np.max(b)) if np.isfinite(b).all() else None,
                                  "reached_frac": float(np.isfinite(b).mean())}
        dd = {}
        for name, dl in det_delay.items():
            dsel = dl[sel]
            found = np.isfinite(dsel)
            dd[name] = {"detected": int(found.sum()), "missed": int(n - found.sum()),
                        "detected_frac": float(found.mean()), "delay_s": _stats(dsel),
                        "pre_onset_alarms": int(pre[name][sel].sum())}
        g["detectors"] = dd
        found = np.isfinite(det_delay["ftc"][sel])
        ai = config.ACTUATORS.index(a)
        if found.any():
            iso = fa["act"][sel][found]
            decl = fa["act_decl"][sel][found]
            kinds = [KINDS[x] if x >= 0 else "unknown" for x in fa["kind"][sel][found]]
            g["isolation_correct_frac"] = float(np.mean(iso == ai))
            g["isolation_at_declaration_correct_frac"] = float(np.mean(decl == ai))
            g["classification_correct_frac"] = float(np.mean([x == k for x in kinds]))
            u, c = np.unique(kinds, return_counts=True)
            g["kind_mode"] = str(u[np.argmax(c)])
        else:
            g["isolation_correct_frac"] = g["classification_correct_frac"] = None
            g["isolation_at_declaration_correct_frac"] = None
            g["kind_mode"] = None
        g["declared_without_surface"] = int(np.sum(fa["act_decl"][sel][found] < 0))
        g["unrecoverable_frac"] = float(fa["unrec"][sel].mean())
        phimax = nom["sweeps"]["px4_attitude"]["stat_max"][sel]
        g["nominal_max_abs_phi_deg"] = {"median": float(np.median(phimax)),
                                        "max": float(np.max(phimax))}
        for q in ("phi", "beta"):
            f_, n_ = fa[f"ise_{q}"][sel], nom[f"ise_{q}"][sel]
            g[f"ise_{q}"] = {"ftc_median": float(np.median(f_)),
                             "nominal_median": float(np.median(n_)),
                             "ftc_better_frac": float(np.mean(f_ < n_))}
        by_on = {}
        for o in grid.onsets_s:
            s2 = sel & (onset == o)
            v = det_delay["ftc"][s2]
            by_on[f"{o:g}"] = _fnone(np.median(v[np.isfinite(v)])) if np.isfinite(v).any() \
                else None
        g["delay_s_median_by_onset"] = by_on
        groups.append(g)
    # no-fault rates
    thresholds = {"ftc": float(nf["sweeps"]["ftc"]["levels"][0]),
                  "thesis_sprt": math.log(4.0), "fixed_threshold": cal["fixed"],
                  "cusum": cal["cusum"], "px4_attitude": 60.0}
    alarms = {name: int(nf["sweeps"][name]["count"][:, 0].sum()) for name in DETECTORS}
    alarms["ftc"] = nf["ftc_core_detections"]
    nfd = {"rate_hz": rate, "hours": nf["hours"], "calibration_hours": cal["hours"],
           "rows": nf["rows"], "row_duration_s": nf["row_duration_s"],
           "thresholds": thresholds, "alarms": alarms,
           "alarms_per_hour": {k: v / nf["hours"] for k, v in alarms.items()},
           "calibration_ftc_detections": cal["ftc_detections"]}
    found = np.isfinite(det_delay["ftc"])
    truth = fr.actuator[found]
    iso_d = {"rate_hz": rate, "detected": int(found.sum()),
             "at_declaration_correct_frac": _fnone(np.mean(fa["act_decl"][found] == truth))
             if found.any() else None,
             "final_correct_frac": _fnone(np.mean(fa["act"][found] == truth))
             if found.any() else None,
             "declared_without_surface": int(np.sum(fa["act_decl"][found] < 0))}
    pre_hours = float(onset.sum() / 3600)
    pre_d = {"rate_hz": rate, "hours": pre_hours,
             "alarms": {name: int(v.sum()) for name, v in pre.items()}}
    # ROC
    roc = []
    for name in DETECTORS:
        first = nom["sweeps"][name]["first_s"]
        lv = nom["sweeps"][name]["levels"]
        dl = first - onset[:, None]
        dl = np.where(np.isfinite(dl) & (dl <= W), dl, np.inf)
        med = np.median(dl, axis=0)
        cnt = nf["sweeps"][name]["count"].sum(axis=0)
        roc.append({"rate_hz": rate, "detector": name, "levels": [float(v) for v in lv],
                    "operating": 0, "level_unit": LEVEL_UNITS[name],
                    "fa_per_hour": [float(c / nf["hours"]) for c in cnt],
                    "delay_s_median": [_fnone(v) for v in med],
                    "detected_frac": [float(v) for v in np.isfinite(dl).mean(axis=0)]})
    rep = nom["sweeps"]["ftc"]["first_s"][:, 0]
    ok = (np.isnan(rep) & np.isnan(fa["first_det"])) | np.isclose(rep, fa["first_det"])
    checks = {"ftc_replica_matches_core": float(ok.mean())}
    runs = {"kind": np.array([k for (k, a, m, o) in cl])[cell_idx],
            "actuator": np.array([a for (k, a, m, o) in cl])[cell_idx],
            "delay": det_delay, "bound": np.where(nom["bound"] <= W, nom["bound"], np.nan)}
    return groups, nfd, roc, pre_d, checks, runs, iso_d


# ------------------------------------------------------------------------------- campaign
def campaign(cfg: config.Config, quick: bool = False, seed: int = 0, quiet: bool = False,
             jobs: int = 1, rates=None, runs: int | None = None, report: str | None = None,
             keep_raw: bool = False, scheduler: str | None = None, progress: str = "auto",
             chunk_rows: int | None = None, on_chunk=None, flight=None) -> dict:
    """Run the whole campaign; return the JSON-ready result (see the module docstring).

    The batches are cut into chunks of ``grid.chunk_rows`` rows (``chunk_rows`` overrides it),
    each seeded by :func:`chunk_seed`; they run in this process (``jobs`` 1), on ``jobs`` local
    processes, or on the Dask cluster whose scheduler is at ``scheduler`` (``jobs`` must then
    be 1), with the same result (see :mod:`.executor`). ``progress``: chunks done on stderr,
    a mode of :class:`~.executor.Progress` (``quiet`` turns it off); ``on_chunk(done, total)``
    is called after every finished chunk. Raises :class:`~.executor.ExecutorError` when the
    chunks could not all be run.

    ``flight`` (a :class:`~.scenario.Flight`): every batch flies JSBSim aircraft, ``cfg`` then
    being the airframe's (``aerosonde.linearise.airframe_config``, as the service designs);
    chunks of ``JSBSIM_CHUNK_ROWS`` rows unless ``chunk_rows`` says, the bound on the trim
    linearisation with the flight's Dryden gusts (:func:`.bound.lateral_predictor`).
    """
    if scheduler and jobs > 1:
        raise ValueError("jobs and scheduler exclude each other (the cluster sets the workers)")
    grid = QUICK if quick else FULL
    if rates is not None:
        rows100, dur100 = grid.nofault[100.0]
        grid = Grid(**{**asdict(grid), "rates_hz": tuple(float(r) for r in rates),
                       "nofault": {float(r): grid.nofault.get(
                           float(r), (rows100, max(1.0, dur100 * 100.0 / float(r))))
                           for r in rates}})
    if runs is not None:
        grid = Grid(**{**asdict(grid), "runs": int(runs)})
    if chunk_rows is None and flight is not None:
        chunk_rows = JSBSIM_CHUNK_ROWS
    if chunk_rows is not None:
        grid = Grid(**{**asdict(grid), "chunk_rows": int(chunk_rows)})
    if grid.chunk_rows < 1 or seed < 0:
        raise ValueError("chunk_rows must be >= 1 and seed >= 0")
    for r in grid.rates_hz:
        design(cfg, r)                    # refuse a bad design before any batch runs
    t_start = time.perf_counter()
    preds = None
    if flight is not None:
        from .robustness import Case, case_setup
        case = Case("campaign", flight.airframe, flight.turbulence, tuple(flight.wind_ne_m_s),
                    flight.dispersion)
        preds = case_setup(case, cfg, grid.rates_hz, jsbsim_cfg=cfg).predictors
    stage1 = chunks(grid, ("calibration", "ftc") + (("compound",) if grid.compound else ()))
    stage2 = chunks(grid, ("nofault", "nominal"))     # need the calibrated thresholds
    total = len(stage1) + len(stage2)
    bar = Progress(total, "campaign", "off" if quiet else progress, on_advance=on_chunk)
    raw: dict = {r: {} for r in grid.rates_hz}
    walls: dict = {f"{r:g}": {} for r in grid.rates_hz}
    try:
        with open_executor(scheduler, jobs) as ex:
            where = ex.describe()
            for (r, ph), m in _run_stage(ex, stage1, cfg, grid, seed, {}, bar, flight,
                                         preds).items():
                raw[r][ph] = _calibration(r, grid, m) if ph == "calibration" else m
            calib = {r: raw[r]["calibration"] for r in grid.rates_hz}
            for (r, ph), m in _run_stage(ex, stage2, cfg, grid, seed, calib, bar, flight,
                                         preds).items():
                raw[r][ph] = m
    finally:
        bar.close()
    for r in grid.rates_hz:
        rows, dur = grid.nofault[r]
        raw[r]["nofault"].update(hours=rows * dur / 3600, rows=rows, row_duration_s=dur)
    groups, nofault, roc, pre, checks, runs_by_rate, isol = [], [], [], [], {}, {}, []
    for r in grid.rates_hz:
        for p in ("calibration", "nofault", "ftc", "nominal"):
            walls[f"{r:g}"][p] = raw[r][p]["wall"]
        g, nfd, rc, pr, ck, runs_by_rate[r], iso_r = _summarise_rate(
            r, grid, raw[r]["calibration"], raw[r]["nofault"], raw[r]["ftc"], raw[r]["nominal"])
        groups += g
        nofault.append(nfd)
        roc += rc
        pre.append(pr)
        isol.append(iso_r)
        checks[f"{r:g}"] = ck
    fr, cl, _ = _fault_rows(grid)
    result = {
        "quick": quick, "seed": seed, "config": cfg.source, "jobs": jobs,
        "airframe": "thesis" if flight is None else flight.airframe,
        "plant": "linear model" if flight is None else {
            "jsbsim": flight.airframe, "turbulence": flight.turbulence,
            "wind_ne_m_s": list(flight.wind_ne_m_s), "dispersion": flight.dispersion},
        "executor": {**where, "chunks": total},
        "grid": {"kinds": list(grid.kinds), "actuators": list(grid.actuators),
                 "magnitudes": {k: list(v) for k, v in grid.magnitudes.items()},
                 "magnitude_unit": UNITS, "onsets_s": list(grid.onsets_s),
                 "runs_per_cell": grid.runs, "duration_s": grid.duration_s,
                 "window_s": grid.window_s, "rates_hz": list(grid.rates_hz),
                 "chunk_rows": grid.chunk_rows,
                 "fault_rows_per_rate": int(fr.actuator.shape[0]),
                 "intermittent_period_s": INTERMITTENT_PERIOD_S,
                 "intermittent_width_s": INTERMITTENT_WIDTH_S},
        "detectors": dict(DETECTORS, nominal_lqg="the nominal LQG with no FDI or reconfiguration "
                          "(ftc=False, same noise): ISE reference"),
        "no_fault": {"hours_total": float(sum(x["hours"] for x in nofault)),
                     "calibration_hours_total": float(sum(x["calibration_hours"]
                                                          for x in nofault)),
                     "per_rate": nofault},
        "groups": groups, "pre_onset": pre, "isolation": isol, "roc": roc, "checks": checks,
        "compound": [row for r in grid.rates_hz if "compound" in raw[r]
                     for row in compound.summarise(grid, r, raw[r]["compound"])],
        "wall_s": {"total": time.perf_counter() - t_start, "per_rate": walls},
    }
    if report:
        result["report"] = write_report(result, report, runs_by_rate)
    if keep_raw:
        result["_raw"] = raw
    return result


# ---------------------------------------------------------------------------------- table
_ms = common.ms


def _mag(g) -> str:
    m = g["magnitude"]
    return "-" if m is None else f"{m:g}"


def _e(v) -> str:
    return f"{v:.1e}" if v is not None else "-"


def print_table(res: dict, out=None) -> None:
    out = out or sys.stdout
    p = lambda *a: print(*a, file=out)   # noqa: E731
    gr = res["grid"]
    p(f"FTC campaign{' (--quick)' if res['quick'] else ''}: {len(gr['kinds'])} kinds x "
      f"{len(gr['actuators'])} actuators x magnitudes x onsets {gr['onsets_s']} s x "
      f"{gr['runs_per_cell']} seeds = {gr['fault_rows_per_rate']} fault runs per rate, rates "
      f"{[f'{r:g}' for r in gr['rates_hz']]} Hz; no-fault {res['no_fault']['hours_total']:.2f} h "
      f"(+ {res['no_fault']['calibration_hours_total']:.2f} h calibration)")
    p(f"Delays in ms (alert - onset; missed = nothing within {gr['window_s']:g} s). Bounds: one "
      "sample T, and the full-information bound (median). decl / iso / cls: surface named by "
      "the declaration / surface and kind at the end of the classification window right, of "
      "the detected runs. preFA: alarms before onset. ISE (median) over the same window, "
      "rad^2 s.")
    for rate in gr["rates_hz"]:
        gs = [g for g in res["groups"] if g["rate_hz"] == rate]
        p("")
        p(f"== {rate:g} Hz (T = {1e3 / rate:g} ms) == main detector (the service) and regulation")
        hdr = (f"{'kind':<12} {'act':<7} {'mag':>5} | {'det':>7} {'med':>6} {'p95':>6} "
               f"{'max':>6} | {'T':>4} {'full':>5} | {'decl':>4} {'iso':>4} {'cls':>4} "
               f"{'kind mode':<12} "
               f"{'preFA':>5} | {'ISE phi FTC':>11} {'nominal':>8} | {'ISE beta FTC':>12} "
               f"{'nominal':>8}")
        p(hdr)
        p("-" * len(hdr))
        for g in gs:
            d = g["detectors"]["ftc"]
            bf = g["bound_full_info_s"]["median"]
            iso = g["isolation_correct_frac"]
            dec = g["isolation_at_declaration_correct_frac"]
            cls = g["classification_correct_frac"]
            p(f"{g['kind']:<12} {g['actuator']:<7} {_mag(g):>5} | "
              f"{d['detected']:>3}/{g['runs']:<3} {_ms(d['delay_s']['median']):>6} "
              f"{_ms(d['delay_s']['p95']):>6} {_ms(d['delay_s']['max']):>6} | "
              f"{_ms(g['bound_one_sample_s']):>4} {_ms(bf):>5} | "
              f"{'-' if dec is None else f'{100 * dec:.0f}%':>4} "
              f"{'-' if iso is None else f'{100 * iso:.0f}%':>4} "
              f"{'-' if cls is None else f'{100 * cls:.0f}%':>4} {str(g['kind_mode']):<12} "
              f"{d['pre_onset_alarms']:>5} | {_e(g['ise_phi']['ftc_median']):>11} "
              f"{_e(g['ise_phi']['nominal_median']):>8} | "
              f"{_e(g['ise_beta']['ftc_median']):>12} {_e(g['ise_beta']['nominal_median']):>8}")
        p("")
        p(f"-- {rate:g} Hz baselines on the same noise: median delay ms (detected of runs); "
          "residual baselines and PX4 on the nominal-LQG flight")
        names = ("ftc",) + BASELINES
        hdr = (f"{'kind':<12} {'act':<7} {'mag':>5} | " + " | ".join(f"{n:>17}" for n in names)
               + " | max|phi| nominal")
        p(hdr)
        p("-" * len(hdr))
        for g in gs:
            cellsx = []
            for n in names:
                d = g["detectors"][n]
                cellsx.append(f"{_ms(d['delay_s']['median']):>8} "
                              f"({d['detected']:>2}/{g['runs']:<2})")
            mp = g["nominal_max_abs_phi_deg"]["max"]
            p(f"{g['kind']:<12} {g['actuator']:<7} {_mag(g):>5} | " + " | ".join(
                f"{c:>17}" for c in cellsx) + f" | {mp:>8.1f} deg")
        nf = [x for x in res["no_fault"]["per_rate"] if x["rate_hz"] == rate][0]
        p(f"   thesis_sprt raises {nf['alarms_per_hour']['thesis_sprt']:.3g} alarms/h with no "
          "fault at all: its 'delay' is mostly the wait for its next false alarm.")
    p("")
    p("Isolation, all fault runs of a rate pooled (detected runs): the surface named by the "
      "declaration (the fault_detected alert) and at the end of the classification window")
    for iso in res.get("isolation", []):
        dec, fin = iso["at_declaration_correct_frac"], iso["final_correct_frac"]
        p(f"{iso['rate_hz']:>6g} Hz: {iso['detected']} detected, right at declaration "
          f"{'-' if dec is None else f'{100 * dec:.1f} %'}, final "
          f"{'-' if fin is None else f'{100 * fin:.1f} %'}, declared without a surface "
          f"{iso['declared_without_surface']}")
    p("")
    p("False alarms (evaluation no-fault batches, fresh noise; thresholds in brackets) and "
      "pre-onset alarms in the fault runs")
    names = ("ftc",) + BASELINES
    hdr = f"{'rate':>6} {'hours':>6} | " + " | ".join(f"{n:>22}" for n in names)
    p(hdr)
    p("-" * len(hdr))
    for nf, pr in zip(res["no_fault"]["per_rate"], res["pre_onset"], strict=True):
        cellsx = [f"{nf['alarms_per_hour'][n]:>9.3g}/h [{nf['thresholds'][n]:.3g}]" for n in names]
        p(f"{nf['rate_hz']:>6g} {nf['hours']:>6.2f} | " + " | ".join(f"{c:>22}" for c in cellsx))
        cellsx = [f"pre-onset {pr['alarms'][n]:>6}" for n in names]
        p(f"{'':>6} {pr['hours']:>6.2f} | " + " | ".join(f"{c:>22}" for c in cellsx))
    ck = res["checks"]
    p("")
    p("ROC sweeps (delay vs false-alarm rate): see --json 'roc' / --report roc.png. Check: the "
      "ROC replica of the main SPRT agrees with the core on "
      + ", ".join(f"{100 * v['ftc_replica_matches_core']:.1f} % ({k} Hz)" for k, v in ck.items())
      + " of fault runs.")
    compound.print_rows(res.get("compound", []), p)
    w = res["wall_s"]
    p(f"Wall time {w['total']:.1f} s.")


# --------------------------------------------------------------------------------- report
def write_report(res: dict, out_dir: str, runs: dict) -> list[str]:
    """PNG figures (matplotlib Agg) into ``out_dir``; returns their paths.

    ``runs`` {rate: {"kind", "actuator", "delay" {detector: (rows,)}, "bound"}}: per-run
    delays (nan = missed) from the campaign (not part of the JSON).
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.lines
    import matplotlib.patches
    import matplotlib.pyplot as plt
    os.makedirs(out_dir, exist_ok=True)
    files = []
    gr = res["grid"]
    rates = gr["rates_hz"]
    names = ("ftc",) + BASELINES
    colors = common.COLORS

    def save(fig, name, rect=(0, 0, 1, 1)):
        path = os.path.join(out_dir, name)
        fig.tight_layout(rect=rect)
        fig.savefig(path, dpi=90)
        plt.close(fig)
        files.append(path)

    # 1. delay distributions per kind: boxes of the per-run delays (detected runs) of every
    # detector, grouped by rate; and the main detector's empirical CDF including the misses
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.5))
    nd = len(names)
    for ax, kind in zip(axes.flat, gr["kinds"], strict=False):
        for ri, rate in enumerate(rates):
            rr = runs[rate]
            sel = rr["kind"] == kind
            for ni, n in enumerate(names):
                v = rr["delay"][n][sel]
                x = ri * (nd + 1) + ni
                found = v[np.isfinite(v)] * 1e3
                if found.size:
                    bp = ax.boxplot([found], positions=[x], widths=0.7, whis=(5, 95),
                                    showfliers=True, flierprops=dict(ms=2), patch_artist=True)
                    for box in bp["boxes"]:
                        box.set_facecolor(colors[n])
                        box.set_alpha(0.6)
                ax.text(x, 0.01, f"{100 * np.isfinite(v).mean():.0f}%", fontsize=6,
                        ha="center", va="bottom", transform=ax.get_xaxis_transform(),
                        rotation=90, color=colors[n])
            ax.plot([ri * (nd + 1) - 0.5, ri * (nd + 1) + nd - 0.5], [1e3 / rate] * 2, "k:",
                    lw=0.8)
        ax.set_yscale("log")
        ax.set_xticks([ri * (nd + 1) + (nd - 1) / 2 for ri in range(len(rates))])
        ax.set_xticklabels([f"{r:g} Hz" for r in rates])
        ax.set_title(kind)
        ax.set_ylabel("delay (ms), box 25-75 %, whiskers 5-95 %")
    handles: list[Any] = [matplotlib.patches.Patch(color=colors[n], alpha=0.6, label=n)
                          for n in names]
    handles.append(matplotlib.lines.Line2D([], [], color="k", ls=":", label="one sample"))
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8)
    fig.suptitle("Detection delay per kind, actuators and magnitudes pooled (boxes: detected "
                 "runs; percentages at the bottom: detected within the window). Residual "
                 "baselines and PX4 on the nominal-LQG flight.", fontsize=9)
    save(fig, "delay_by_kind.png", rect=(0, 0.04, 1, 1))

    fig, axes = plt.subplots(2, 3, figsize=(15, 8))
    for ax, kind in zip(axes.flat, gr["kinds"], strict=False):
        for ri, rate in enumerate(rates):
            rr = runs[rate]
            for ai, act in enumerate(gr["actuators"]):
                sel = (rr["kind"] == kind) & (rr["actuator"] == act)
                for key, ls in (("ftc", "-"), ("bound", "--")):
                    v = (rr["delay"]["ftc"] if key == "ftc" else rr["bound"])[sel]
                    if not v.size:
                        continue
                    xs = np.sort(v[np.isfinite(v)]) * 1e3
                    ys = np.arange(1, xs.size + 1) / v.size
                    ax.step(np.r_[xs, gr["window_s"] * 1e3], np.r_[ys, ys[-1] if ys.size else 0],
                            where="post", color=f"C{ri}", ls=ls, lw=1.4 if ai == 0 else 0.8,
                            alpha=1.0 if ai == 0 else 0.7,
                            label=(f"{rate:g} Hz {act}" if key == "ftc" else None))
        ax.set_xscale("log")
        ax.set_ylim(0, 1.02)
        ax.set_title(kind)
        ax.set_xlabel("delay (ms)")
        ax.set_ylabel("fraction of runs detected")
    axes.flat[0].plot([], [], "k--", label="full-information bound")
    axes.flat[0].legend(fontsize=6)
    fig.suptitle("Service detector: CDF of the detection delay per kind (thick aileron, thin "
                 "rudder; a curve ending below 1 = missed runs)", fontsize=9)
    save(fig, "delay_cdf_by_kind.png")

    # 2. delay vs magnitude, one figure per rate
    mkinds = [k for k in gr["kinds"] if gr["magnitudes"][k][0] is not None]
    for rate in rates:
        fig, axes = plt.subplots(len(gr["actuators"]), len(mkinds),
                                 figsize=(4 * len(mkinds), 3.5 * len(gr["actuators"])),
                                 squeeze=False)
        for ai, act in enumerate(gr["actuators"]):
            for ki, kind in enumerate(mkinds):
                ax = axes[ai, ki]
                gs = [g for g in res["groups"] if g["rate_hz"] == rate and g["kind"] == kind
                      and g["actuator"] == act]
                mags = [g["magnitude"] for g in gs]
                for n in names:
                    med = [g["detectors"][n]["delay_s"]["median"] for g in gs]
                    ax.plot(mags, [np.nan if v is None else 1e3 * v for v in med], "o-",
                            color=colors[n], label=n, ms=4)
                bf = [g["bound_full_info_s"]["median"] for g in gs]
                ax.plot(mags, [np.nan if v is None else 1e3 * v for v in bf], "k--",
                        label="full-information bound")
                ax.axhline(1e3 / rate, color="k", ls=":", lw=0.8, label="one sample")
                if kind != "loss":
                    ax.set_xscale("log")
                ax.set_yscale("log")
                ax.set_xlabel(f"{kind} magnitude ({UNITS[kind]})", fontsize=8)
                ax.set_ylabel("median delay (ms)")
                ax.set_title(f"{act} {kind}", fontsize=9)
        axes[0, 0].legend(fontsize=6)
        fig.suptitle(f"Median detection delay vs magnitude at {rate:g} Hz (missing point: "
                     "no detection)")
        save(fig, f"delay_vs_magnitude_{rate:g}Hz.png")

    # 3. ROC
    fig, axes = plt.subplots(1, len(rates), figsize=(5 * len(rates), 4.2), squeeze=False)
    for ax, rate in zip(axes[0], rates, strict=True):
        hours = [x["hours"] for x in res["no_fault"]["per_rate"] if x["rate_hz"] == rate][0]
        curves = [{"detector": rc["detector"], "fa_per_hour": rc["fa_per_hour"],
                   "y": [None if v is None else 1e3 * v for v in rc["delay_s_median"]]}
                  for rc in res["roc"] if rc["rate_hz"] == rate]
        common.plot_roc(ax, curves, hours, "median delay over all fault runs (ms)", log_y=True)
        ax.set_title(f"ROC at {rate:g} Hz (* operating point)")
    axes[0, 0].legend(fontsize=7)
    save(fig, "roc.png")

    # 4. ISE bars, FTC vs nominal, at the largest magnitude of each kind
    fig, axes = plt.subplots(len(rates), 2, figsize=(14, 3.3 * len(rates)), squeeze=False)
    for ri, rate in enumerate(rates):
        for qi, q in enumerate(("phi", "beta")):
            ax = axes[ri, qi]
            labels, f_, n_ = [], [], []
            for kind in gr["kinds"]:
                mag = gr["magnitudes"][kind]
                m = None if mag[0] is None else max(mag, key=lambda v: abs(v - 1.0)
                                                    if kind == "loss" else v)
                for act in gr["actuators"]:
                    g = [g for g in res["groups"] if g["rate_hz"] == rate and g["kind"] == kind
                         and g["actuator"] == act and g["magnitude"] == m][0]
                    labels.append(f"{kind}\n{act}" + ("" if m is None else f" {m:g}"))
                    f_.append(g[f"ise_{q}"]["ftc_median"])
                    n_.append(g[f"ise_{q}"]["nominal_median"])
            pos = np.arange(len(labels))
            ax.bar(pos - 0.2, f_, 0.4, label="FTC")
            ax.bar(pos + 0.2, n_, 0.4, label="nominal LQG")
            ax.set_yscale("log")
            ax.set_xticks(pos)
            ax.set_xticklabels(labels, fontsize=6)
            ax.set_ylabel(f"median ISE {q} (rad^2 s)")
            ax.set_title(f"{rate:g} Hz, ISE of {q} over {gr['window_s']:g} s after onset "
                         "(largest magnitude)", fontsize=9)
            ax.legend(fontsize=7)
    save(fig, "ise_bars.png")
    return files


# -------------------------------------------------------------------------------- the CLI
def add_arguments(p) -> None:
    common.add_arguments(p, "small grid and short no-fault batches (under a minute)",
                         "write PNG figures into DIR")
    p.add_argument("--runs", type=int, default=None, help="seeds per grid cell")


def run_cli(args, cfg: config.Config, flight=None) -> int:
    """``ftc-eval campaign``; ``flight``: JSBSim aircraft (``--airframe`` a JSBSim one)."""
    if args.runs is not None and args.runs < 1:
        print("ftc-eval: error: --runs must be >= 1", file=sys.stderr)
        return 2
    return common.run(args, lambda: campaign(
        cfg, quick=args.quick, seed=args.seed, quiet=args.quiet, jobs=args.jobs,
        rates=args.rates, runs=args.runs, report=args.report, scheduler=args.scheduler,
        progress=args.progress, flight=flight), print_table, "PNG files")
