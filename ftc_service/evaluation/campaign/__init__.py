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

The package, a module per concept: :mod:`.grid` (the grid, its cells and fault rows),
:mod:`.monitors` (the detectors compared, their calibration, the ISE window), :mod:`.phases`
(the four batches on a range of rows), :mod:`.chunks` (seeding, running and merging the
chunks), :mod:`.summary` (one rate's statistics, a :class:`~.summary.RateSummary`),
:mod:`.table` and :mod:`.report` (text and PNG output); :func:`campaign` and the CLI here.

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

import sys
import time
from dataclasses import asdict

import config

from ...core.design import design
from .. import cli_common as common
from .. import compound
from ..bound import InfoBound
from ..executor import Progress, open_executor
from .chunks import Chunk, chunk_seed, chunks, merge, run_stage
from .grid import (
    FULL,
    INTERMITTENT_PERIOD_S,
    INTERMITTENT_WIDTH_S,
    JSBSIM_CHUNK_ROWS,
    QUICK,
    UNITS,
    Cell,
    Grid,
    cells,
    fault_grid,
)
from .monitors import DETECTORS, Calibration, IseWindow
from .phases import PHASES, calibrated
from .report import write_report
from .summary import RateSummary, RunDelays, summarise_rate
from .table import print_table

__all__ = ["Grid", "FULL", "QUICK", "Cell", "cells", "InfoBound", "IseWindow", "Chunk", "chunks",
           "chunk_seed", "merge", "PHASES", "RateSummary", "RunDelays", "campaign", "print_table",
           "write_report", "add_arguments", "run_cli"]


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
        from ..robustness import Case, case_setup
        case = Case("campaign", flight.airframe, flight.turbulence, tuple(flight.wind_ne_m_s),
                    flight.dispersion)
        preds = case_setup(case, cfg, grid.rates_hz, jsbsim_cfg=cfg).predictors
    stage1 = chunks(grid, ("calibration", "ftc") + (("compound",) if grid.compound else ()))
    stage2 = chunks(grid, ("nofault", "nominal"))     # need the calibrated thresholds
    total = len(stage1) + len(stage2)
    bar = Progress(total, "campaign", "off" if quiet else progress, on_advance=on_chunk)
    raw: dict[float, dict[str, dict]] = {r: {} for r in grid.rates_hz}
    calib: dict[float, Calibration] = {}
    try:
        with open_executor(scheduler, jobs) as ex:
            where = ex.describe()
            for (r, ph), m in run_stage(ex, stage1, cfg, grid, seed, {}, bar, flight,
                                        preds).items():
                if ph == "calibration":
                    calib[r] = calibrated(r, grid, m)
                else:
                    raw[r][ph] = m
            for (r, ph), m in run_stage(ex, stage2, cfg, grid, seed, calib, bar, flight,
                                        preds).items():
                raw[r][ph] = m
    finally:
        bar.close()
    for r in grid.rates_hz:
        rows, dur = grid.nofault[r]
        raw[r]["nofault"].update(hours=rows * dur / 3600, rows=rows, row_duration_s=dur)
    walls = {f"{r:g}": {"calibration": calib[r].wall,
                        **{p: raw[r][p]["wall"] for p in ("nofault", "ftc", "nominal")}}
             for r in grid.rates_hz}
    summaries = {r: summarise_rate(r, grid, calib[r], raw[r]["nofault"], raw[r]["ftc"],
                                   raw[r]["nominal"]) for r in grid.rates_hz}
    per_rate = list(summaries.values())
    nofault = [s.no_fault for s in per_rate]
    fr = fault_grid(grid).rows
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
        "groups": [g for s in per_rate for g in s.groups],
        "pre_onset": [s.pre_onset for s in per_rate],
        "isolation": [s.isolation for s in per_rate],
        "roc": [rc for s in per_rate for rc in s.roc],
        "checks": {f"{r:g}": s.checks for r, s in summaries.items()},
        "compound": [row for r in grid.rates_hz if "compound" in raw[r]
                     for row in compound.summarise(grid, r, raw[r]["compound"])],
        "wall_s": {"total": time.perf_counter() - t_start, "per_rate": walls},
    }
    if report:
        result["report"] = write_report(result, report,
                                        {r: s.runs for r, s in summaries.items()})
    if keep_raw:
        result["_raw"] = {r: {"calibration": calib[r], **raw[r]} for r in grid.rates_hz}
    return result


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
