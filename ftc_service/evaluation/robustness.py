"""``ftc-eval robustness``: the detector on plants that are not its design model (issue 12).

Every case flies B Monte Carlo rows through the same batch-shaped :class:`~ftc_service.core.Core`
as the service (``scenario.run_batch``), the core designed on the configured model and never
told the case. Cases (:data:`CASES`, INTERFACES.md "Airframes"):

* ``nominal`` -- the flown plant is the design model (``thesis`` airframe);
* ``linear-dispersion-0.1`` / ``-0.2`` -- every row its own plant: every nonzero entry of A and
  B times 1 + U(-f, f) (``aerosonde.dispersion.disperse_linear``, row i drawn from
  ``dispersion_rng(seed_i)``, the same draw ``ftc-sim --dispersion f --seed seed_i`` flies);
* ``linear-gust`` -- gusts outside span(E), white, held per period: a side-velocity gust
  v_g of psd 1e-3 (m/s)^2 s and a rolling gust p_g of psd 2e-4 (rad/s)^2 s
  (``aerosonde.dispersion.GUSTS``);
* ``aerosonde-calm``, ``aerosonde-moderate`` (Dryden moderate, 5 m/s crosswind),
  ``aerosonde-moderate-dispersion-0.1`` -- the nonlinear JSBSim Aerosonde. **Not yet**: the
  JSBSim plant is not on main; these cases are listed with ``available: false`` and a note, no
  figures (:func:`case_available` is the one place to switch them on).

Per case and rate (100 / 250 / 1000 Hz) three kinds of batches:

1. calibration no-fault rows (their own seeds and dispersion draws): the largest fixed-threshold
   and CUSUM statistics, which become those detectors' thresholds (zero alarms there; the same
   calibration as ``ftc-eval campaign``, here per case: each baseline is given the case's
   plant family, the service is not);
2. no-fault rows (fresh seeds and draws): alarm events of every detector, and of the service's
   SPRT along its threshold sweep (``baselines.MainSprt``, the core's own bound); fraction of
   time a fault is declared;
3. fault rows (:data:`FAULTS`, onset ``ONSET_S``, fresh draws), flown twice on the same noise:
   with FTC (the service: delay, isolation at the end of the classification window and at
   declaration), and with the nominal LQG held (the baselines and the threshold sweeps: a
   vehicle with only that detector flies the nominal LQG), with the full-information bound
   (``campaign.InfoBound``: the steady-state Kalman predictor of the case's modelled plant, its
   gusts as process noise, threshold ln 1e9).

Definitions as in ``campaign``: delay = first alarm after onset - onset (one sample T is a hard
lower bound); missed = nothing within ``WINDOW_S``; false alarms per hour = alarm events in the
no-fault rows / their simulated hours. Detectors: ``ftc`` (the service), ``thesis_sprt``
(thesis 7.2.1: one-sided SPRT, alpha = beta = 0.2, M = 1 sigma, on the raw residual over its
sensor-noise-only stationary std: its E, its SPRT), ``fixed_threshold``, ``cusum`` (k = 0.5),
``px4_attitude`` (|phi| > 60 deg for 0.3 s).

``--json`` prints ``{"cases": [...], ...}``; each case (one per name and rate) has the
INTERFACES keys ``name``, ``airframe``, ``turbulence``, ``wind``, ``dispersion``,
``no_fault_hours``, ``false_alarms``, ``false_alarms_per_hour``, ``faults`` [{``scenario``,
``runs``, ``detected_frac``, ``delay_s_median``, ``delay_s_p95``, ``isolation_right_frac``}]
(the service), plus ``rate_hz``, ``available``, ``note``, ``gusts``, ``declared_frac``, per
fault ``isolation_right_at_declaration_frac``, ``pre_onset_alarms``, ``bound_s_median``;
``baselines`` {detector: {``threshold``, ``false_alarms``, ``false_alarms_per_hour``,
``faults`` [{``scenario``, ``runs``, ``detected_frac``, ``delay_s_median``, ``delay_s_p95``}]}};
``roc`` {detector: {``levels``, ``level_unit``, ``fa_per_hour``, ``detected_frac``}}.
Unavailable cases carry nulls and empty lists.
"""
from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import dataclass, replace

import numpy as np

import config
from aerosonde.dispersion import GUSTS, PlantVariant, linear_variants
from . import baselines as bl
from . import executor
from .campaign import InfoBound
from .executor import ExecutorError, Progress, open_executor
from .scenario import fault_rows, run_batch
from ..core.design import Design, design

__all__ = ["Case", "CASES", "FAULTS", "Budget", "FULL", "QUICK", "case_available",
           "case_plant", "robustness", "print_table", "write_report", "add_arguments",
           "run_cli", "ONSET_S", "WINDOW_S"]

ONSET_S = 2.0                  # fault onset in the fault rows, s
WINDOW_S = 2.5                 # detection window after onset, s
BOUND_THRESHOLD = math.log(1e9)   # the issue's full-information bound threshold, nats


@dataclass(frozen=True)
class Case:
    """A flown plant. ``gusts``: ((name, psd), ...) of ``aerosonde.dispersion.GUSTS``."""
    name: str
    airframe: str = "thesis"
    turbulence: str = "none"
    wind: tuple = (0.0, 0.0)           # steady wind N, E, m/s
    dispersion: float = 0.0
    gusts: tuple = ()


CASES = (
    Case("nominal"),
    Case("linear-dispersion-0.1", dispersion=0.1),
    Case("linear-dispersion-0.2", dispersion=0.2),
    Case("linear-gust", gusts=(("side", 1e-3), ("roll", 2e-4))),
    Case("aerosonde-calm", airframe="aerosonde"),
    Case("aerosonde-moderate", airframe="aerosonde", turbulence="moderate", wind=(0.0, 5.0)),
    Case("aerosonde-moderate-dispersion-0.1", airframe="aerosonde", turbulence="moderate",
         wind=(0.0, 5.0), dispersion=0.1),
)

# Fault rows (INTERFACES fault SPECs; "drift" is the grammar's `incipient`), onset ONSET_S.
FAULTS = tuple(s.format(t=ONSET_S) for s in (
    "aileron:abrupt@{t:g}:magnitude=0.05", "aileron:abrupt@{t:g}:magnitude=0.1",
    "aileron:abrupt@{t:g}:magnitude=0.3", "aileron:incipient@{t:g}:rate=0.05",
    "aileron:incipient@{t:g}:rate=0.2", "aileron:stuck@{t:g}", "aileron:loss@{t:g}:factor=0.5",
    "rudder:abrupt@{t:g}:magnitude=0.1", "rudder:incipient@{t:g}:rate=0.1"))

DETECTORS = {
    "ftc": "the service's detector (the configured [sprt] and [robust])",
    "thesis_sprt": "thesis 7.2.1: one-sided SPRT, alpha=beta=0.2, M=1 sigma, raw residual / its "
                   "sensor-noise-only stationary std (its E, its SPRT)",
    "fixed_threshold": "max |residual| / stationary std > c, c calibrated to 0 alarms on the "
                       "case's calibration rows",
    "cusum": "two-sided CUSUM (k=0.5) on the whitened innovations, h calibrated to 0 alarms on "
             "the case's calibration rows",
    "px4_attitude": "PX4 FailureDetector roll check |phi| > 60 deg for 0.3 s",
}
BASELINES = ("thesis_sprt", "fixed_threshold", "cusum", "px4_attitude")
LEVEL_UNITS = {"ftc": "SPRT upper threshold, nats", "thesis_sprt": "SPRT upper threshold, nats",
               "fixed_threshold": "|r|/sigma", "cusum": "CUSUM h", "px4_attitude": "roll limit, deg"}
# threshold sweeps for the ROC curves (the operating point is prepended)
# (kept short: every level of the service's SPRT is one more sprt.update per sample)
SWEEP = {"ftc": [9.0, 45.0],
         "thesis_sprt": [8.0, 30.0, 120.0],
         "fixed_threshold": [4.0, 6.0, 10.0, 16.0],
         "cusum": [6.0, 15.0, 40.0],
         "px4_attitude": [15.0, 30.0]}


@dataclass(frozen=True)
class Budget:
    """Per rate (Hz): ``nofault`` (chunks, rows, row duration s), ``calibration`` (rows, row
    duration s), ``fault_runs`` runs per fault row."""
    rates_hz: tuple
    nofault: dict
    calibration: dict
    fault_runs: dict

    def hours(self, rate: float) -> float:
        c, r, d = self.nofault[rate]
        return c * r * d / 3600.0


FULL = Budget(rates_hz=(100.0, 250.0, 1000.0),
              nofault={100.0: (4, 300, 30.0), 250.0: (4, 300, 12.0), 1000.0: (4, 300, 6.0)},
              calibration={100.0: (300, 24.0), 250.0: (300, 12.0), 1000.0: (300, 6.0)},
              fault_runs={100.0: 200, 250.0: 100, 1000.0: 50})          # 10 / 4 / 2 h no-fault
QUICK = Budget(rates_hz=(100.0, 250.0, 1000.0),
               nofault={100.0: (1, 300, 6.0), 250.0: (1, 450, 4.0), 1000.0: (1, 600, 3.0)},
               calibration={100.0: (100, 6.0), 250.0: (100, 4.0), 1000.0: (100, 2.0)},
               fault_runs={100.0: 8, 250.0: 6, 1000.0: 4})              # 0.5 h no-fault each


def case_available(case: Case) -> tuple[bool, str]:
    """(available, note). The linear cases fly ``aerosonde.Plant``; the JSBSim cases need the
    nonlinear Aerosonde plant, which is not on main yet: add its batch flight here."""
    if case.airframe == "thesis":
        return True, ""
    return False, ("not yet: the JSBSim Aerosonde plant (aerosonde/, branch jsbsim) has not "
                   "landed; no figures are reported for this case")


def case_plant(case: Case, cfg: config.Config, rows: int, seed0: int) -> PlantVariant | None:
    """The flown plants of ``rows`` runs of a linear case: row i dispersed from seed0 + i."""
    if case.dispersion <= 0 and not case.gusts:
        return None
    A, B, *_ = cfg.model.arrays()
    return linear_variants(A, B, rows, case.dispersion, seed0, dict(case.gusts) or None)


def _bound_design(case: Case, cfg: config.Config, rate: float) -> Design:
    """The design whose nominal Kalman filter is the full-information reference of a case:
    the configured model with the case's gusts appended to E as modelled disturbances."""
    if not case.gusts:
        return design(cfg, rate)
    A, B, C, D, E = cfg.model.arrays()
    from aerosonde.dispersion import gust_matrix
    G = gust_matrix(A, [g for g, _ in case.gusts])
    psd = [float(v) for v in cfg.disturbance.psd] + [float(p) for _, p in case.gusts]
    presets = {name: {"psd": list(p.psd) + ([0.0] * len(case.gusts))}
               for name, p in cfg.disturbance.presets.items()}
    presets[cfg.disturbance.preset] = {"psd": psd}
    c2 = config.load_dict({"model": {"E": np.hstack([E, G]).tolist()},
                           "disturbance": {"presets": presets}},
                          source=cfg.source, base=_as_dict(cfg))
    return design(c2, rate)


def _as_dict(cfg: config.Config) -> dict:
    """The TOML-shaped dict of a Config (to lay overrides on it)."""
    import dataclasses

    def conv(v):
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        if isinstance(v, tuple):
            return [conv(x) for x in v]
        return v
    d = conv(cfg)
    d.pop("source", None)
    if d["model"].get("D") is None:
        d["model"].pop("D")
    return d


def _plain_design(cfg: config.Config, rate: float) -> Design:
    """The design with ``[robust]`` off: the thesis scheme's sensor-noise-only residual sigma."""
    c2 = cfg.replace(robust=replace(cfg.robust, uncertainty=0.0, bound_gain=0.0,
                                    process_psd=tuple(0.0 for _ in cfg.robust.process_psd)))
    return design(c2, rate)


# ------------------------------------------------------------------------------ seeds
def _seed(seed: int, ci: int, ri: int, phase: int, chunk: int) -> int:
    """Noise seed of one chunk (deterministic in its coordinates only)."""
    return (((seed * 16 + ci) * 4 + ri) * 4 + phase) * 1000 + chunk


def _draw_seed(seed: int, ci: int, phase: int, chunk: int) -> int:
    """First dispersion seed of a chunk's rows (row i: + i); the same plants at every rate."""
    return (((seed * 16 + ci) * 4 + phase) * 1000 + chunk) * 10000


# ----------------------------------------------------------------------------- chunks
def _detectors(cfg, d: Design, B: int, onset, thresholds: dict) -> dict:
    sig = bl.residual_sigma(_plain_design(cfg, d.rate_hz))
    return {
        "ftc": bl.MainSprt(d, B, [d.sprt.upper] + SWEEP["ftc"], onset),
        "thesis_sprt": bl.ThesisSprt(sig, B, levels=[math.log(4.0)] + SWEEP["thesis_sprt"],
                                     onset_s=onset),
        "fixed_threshold": bl.FixedThreshold(sig, B, [thresholds["fixed_threshold"]]
                                             + SWEEP["fixed_threshold"], onset),
        "cusum": bl.Cusum(d.p, B, [thresholds["cusum"]] + SWEEP["cusum"], onset_s=onset),
        "px4_attitude": bl.Px4Attitude(B, [60.0] + SWEEP["px4_attitude"], onset_s=onset),
    }


class _Declared:
    """Samples with a fault declared (no-fault rows: the time the detector is latched)."""

    def __init__(self):
        self.n = 0
        self.total = 0

    def update(self, t, res, y, x):
        self.n += int(res.fault.sum())
        self.total += res.fault.shape[0]
        return np.zeros(res.fault.shape[0], bool)


def _chunk_calibration(cfg, case: Case, rate: float, rows: int, dur: float, seed: int,
                       draw: int) -> dict:
    d = design(cfg, rate)
    sig = bl.residual_sigma(_plain_design(cfg, rate))
    fixed = bl.FixedThreshold(sig, rows, [np.inf])
    cus = bl.Cusum(d.p, rows, [np.inf])
    run_batch(d, fault_rows([None] * rows), dur, seed=seed, monitors=[fixed, cus],
              plant=case_plant(case, cfg, rows, draw))
    return {"fixed_threshold": float(np.max(fixed.sweep.stat_max)),
            "cusum": float(np.max(cus.sweep.stat_max)), "hours": rows * dur / 3600}


def _chunk_nofault(cfg, case: Case, rate: float, rows: int, dur: float, seed: int, draw: int,
                   thresholds: dict) -> dict:
    d = design(cfg, rate)
    dets = _detectors(cfg, d, rows, None, thresholds)
    dec = _Declared()
    tr = run_batch(d, fault_rows([None] * rows), dur, seed=seed,
                   monitors=list(dets.values()) + [dec],
                   plant=case_plant(case, cfg, rows, draw))
    return {"hours": rows * dur / 3600, "ftc_detections": int(tr.detections.sum()),
            "rows_with_alarm": int((tr.detections > 0).sum()), "rows": rows,
            "declared_frac": dec.n / max(dec.total, 1),
            "counts": {k: v.sweep.count.sum(axis=0).tolist() for k, v in dets.items()},
            "levels": {k: v.levels.tolist() for k, v in dets.items()}}


def _chunk_faults(cfg, case: Case, rate: float, runs: int, seed: int, draw: int,
                  thresholds: dict, ftc: bool) -> dict:
    d = design(cfg, rate)
    specs = [config.parse_fault_spec(s) for s in FAULTS for _ in range(runs)]
    fr = fault_rows(specs)
    B = len(specs)
    plant = case_plant(case, cfg, B, draw)
    dur = ONSET_S + WINDOW_S
    if ftc:
        tr = run_batch(d, fr, dur, seed=seed, plant=plant)
        return {"first": tr.first_detection_s.tolist(), "pre": tr.false_alarms.tolist(),
                "act_end": tr.actuator_at_detection.tolist(),
                "act_decl": tr.actuator_at_declaration.tolist(),
                "actuator": fr.actuator.tolist()}
    dets = _detectors(cfg, d, B, fr.onset_s, thresholds)
    bound = InfoBound(_bound_design(case, cfg, rate), fr, threshold=BOUND_THRESHOLD)
    run_batch(d, fr, dur, seed=seed, plant=plant, ftc=False,
              monitors=list(dets.values()) + [bound])
    return {"first": {k: v.sweep.first_s.tolist() for k, v in dets.items()},
            "pre": {k: v.sweep.count_pre[:, 0].tolist() for k, v in dets.items()},
            "bound": bound.bound_s.tolist()}


def _call(fn, *args):
    return fn(*args)


# ------------------------------------------------------------------------------ summaries
def _stat(v) -> tuple:
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    if not v.size:
        return None, None
    return float(np.median(v)), float(np.percentile(v, 95))


def _fault_rows_summary(first, onset_runs: int) -> list[np.ndarray]:
    """Per FAULTS entry, the delays (nan = missed) of its runs."""
    first = np.asarray(first, float)
    dl = first - ONSET_S
    dl = np.where(np.isfinite(dl) & (dl <= WINDOW_S + 1e-9) & (dl > 0), dl, np.nan)
    return [dl[i * onset_runs:(i + 1) * onset_runs] for i in range(len(FAULTS))]


def _summarise(case: Case, rate: float, runs: int, calib: list, nf: list, fa: dict,
               nom: dict) -> dict:
    hours = sum(c["hours"] for c in nf)
    fdet = sum(c["ftc_detections"] for c in nf)
    out = _case_head(case, rate)
    thr = _thresholds(calib)
    out.update(available=True, note="", no_fault_hours=hours, false_alarms=fdet,
               false_alarms_per_hour=fdet / hours,
               rows_with_false_alarm_frac=sum(c["rows_with_alarm"] for c in nf)
               / max(sum(c["rows"] for c in nf), 1),
               declared_frac=float(np.mean([c["declared_frac"] for c in nf])),
               calibration_hours=sum(c["hours"] for c in calib))
    act = np.asarray(fa["actuator"])
    delays = _fault_rows_summary(fa["first"], runs)
    end = np.asarray(fa["act_end"])
    decl = np.asarray(fa["act_decl"])
    pre = np.asarray(fa["pre"])
    bnd = np.asarray(nom["bound"], float)
    faults = []
    for i, spec in enumerate(FAULTS):
        sl = slice(i * runs, (i + 1) * runs)
        dl = delays[i]
        found = np.isfinite(dl)
        med, p95 = _stat(dl)
        b = bnd[sl]
        b = b[np.isfinite(b) & (b <= WINDOW_S)]
        faults.append({
            "scenario": spec, "runs": runs, "detected_frac": float(found.mean()),
            "delay_s_median": med, "delay_s_p95": p95,
            "isolation_right_frac": (float(np.mean(end[sl][found] == act[sl][found]))
                                     if found.any() else None),
            "isolation_right_at_declaration_frac": (
                float(np.mean(decl[sl][found] == act[sl][found])) if found.any() else None),
            "pre_onset_alarms": int(pre[sl].sum()),
            "bound_s_median": float(np.median(b)) if b.size * 2 > runs else None})
    out["faults"] = faults
    base = {}
    for name in BASELINES:
        counts = np.sum([c["counts"][name] for c in nf], axis=0)
        first = np.asarray(nom["first"][name], float)
        rows = []
        for i, spec in enumerate(FAULTS):
            dl = _fault_rows_summary(first[:, 0], runs)[i]
            med, p95 = _stat(dl)
            rows.append({"scenario": spec, "runs": runs,
                         "detected_frac": float(np.isfinite(dl).mean()),
                         "delay_s_median": med, "delay_s_p95": p95})
        base[name] = {"threshold": thr.get(name, nf[0]["levels"][name][0]),
                      "false_alarms": int(counts[0]),
                      "false_alarms_per_hour": float(counts[0] / hours), "faults": rows}
    out["baselines"] = base
    roc = {}
    for name in DETECTORS:
        counts = np.sum([c["counts"][name] for c in nf], axis=0)
        first = np.asarray(nom["first"][name], float)
        dl = first - ONSET_S
        det = (np.isfinite(dl) & (dl > 0) & (dl <= WINDOW_S + 1e-9)).mean(axis=0)
        roc[name] = {"levels": nf[0]["levels"][name], "level_unit": LEVEL_UNITS[name],
                     "fa_per_hour": (counts / hours).tolist(),
                     "detected_frac": det.tolist()}
    out["roc"] = roc
    return out


def _thresholds(calib: list) -> dict:
    return {"fixed_threshold": max(c["fixed_threshold"] for c in calib),
            "cusum": max(c["cusum"] for c in calib)}


def _case_head(case: Case, rate: float) -> dict:
    return {"name": case.name, "rate_hz": rate, "airframe": case.airframe,
            "turbulence": case.turbulence, "wind": list(case.wind),
            "dispersion": case.dispersion,
            "gusts": {g: {"psd": p, "unit": GUSTS[g].unit} for g, p in case.gusts}}


def _unavailable(case: Case, rate: float, note: str) -> dict:
    out = _case_head(case, rate)
    out.update(available=False, note=note, no_fault_hours=0.0, false_alarms=None,
               false_alarms_per_hour=None, declared_frac=None,
               faults=[{"scenario": s, "runs": 0, "detected_frac": None, "delay_s_median": None,
                        "delay_s_p95": None, "isolation_right_frac": None} for s in FAULTS],
               baselines={}, roc={})
    return out


# ----------------------------------------------------------------------------- driver
def _stage2(live, rates, bud: Budget, seed: int, cfg, cal: list) -> tuple[list, list]:
    """The no-fault and fault-row chunks of every live case and rate, with the thresholds the
    calibration chunks ``cal`` (one per case and rate, in that order) gave."""
    t2, keys = [], []
    k = 0
    for ci, c in live:
        for ri, r in enumerate(rates):
            thr = _thresholds([cal[k]])
            k += 1
            nch, rows, dur = bud.nofault[r]
            for j in range(nch):
                t2.append((_chunk_nofault, cfg, c, r, rows, dur, _seed(seed, ci, ri, 1, j),
                           _draw_seed(seed, ci, 1, j), thr))
                keys.append((c.name, r, "nofault"))
            runs = bud.fault_runs[r]
            for flight in ("ftc", "nominal"):
                t2.append((_chunk_faults, cfg, c, r, runs, _seed(seed, ci, ri, 2, 0),
                           _draw_seed(seed, ci, 2, 0), thr, flight == "ftc"))
                keys.append((c.name, r, flight))
    return t2, keys


def robustness(cfg: config.Config, quick: bool = False, seed: int = 0, jobs: int = 1,
               scheduler: str | None = None, quiet: bool = False, cases=None, rates=None,
               report: str | None = None, budget: Budget | None = None,
               progress: str = "auto") -> dict:
    """Run every case at every rate; the JSON-ready result (module docstring).

    The chunks (one batch each, seeded from their coordinates only) run in this process, on
    ``jobs`` local processes or on the Dask cluster at ``scheduler`` (``executor``), with the
    same result; ``progress`` a :class:`~.executor.Progress` mode (``quiet``: none)."""
    bud = budget or (QUICK if quick else FULL)
    rates = tuple(float(r) for r in (rates or bud.rates_hz))
    for r in rates:
        if r not in bud.nofault:
            raise config.ConfigError(f"no budget for rate {r:g} Hz (have {sorted(bud.nofault)})")
        design(cfg, r)                      # refuse a bad design before anything runs
    chosen = [c for c in CASES if cases is None or c.name in cases]
    if cases is not None:
        unknown = set(cases) - {c.name for c in CASES}
        if unknown:
            raise ValueError(f"unknown case(s) {sorted(unknown)}; known: "
                             f"{[c.name for c in CASES]}")
    t0 = time.perf_counter()
    live = [(ci, c) for ci, c in enumerate(CASES) if c in chosen and case_available(c)[0]]
    # stage 1: calibration
    t1 = []
    for ci, c in live:
        for ri, r in enumerate(rates):
            rows, dur = bud.calibration[r]
            t1.append((_chunk_calibration, cfg, c, r, rows, dur, _seed(seed, ci, ri, 0, 0),
                       _draw_seed(seed, ci, 0, 0)))
    bar = None
    ex = open_executor(scheduler, jobs)
    try:
        bar = Progress(len(t1), "robustness calibration", "off" if quiet else progress)
        cal = ex.map(_call, t1, what="robustness chunk", progress=bar)
        bar.close()
        t2, keys = _stage2(live, rates, bud, seed, cfg, cal)
        bar = Progress(len(t2), "robustness flights", "off" if quiet else progress)
        res2 = ex.map(_call, t2, what="robustness chunk", progress=bar)
        where = ex.describe()
    finally:
        if bar is not None:
            bar.close()
        ex.close()
    calib = {}
    k = 0
    for ci, c in live:
        for r in rates:
            calib[(c.name, r)] = [cal[k]]
            k += 1
    got: dict = {}
    for key, v in zip(keys, res2):
        got.setdefault(key, []).append(v)
    out_cases = []
    for c in chosen:
        ok, note = case_available(c)
        for r in rates:
            if not ok:
                out_cases.append(_unavailable(c, r, note))
                continue
            out_cases.append(_summarise(c, r, bud.fault_runs[r], calib[(c.name, r)],
                                        got[(c.name, r, "nofault")], got[(c.name, r, "ftc")][0],
                                        got[(c.name, r, "nominal")][0]))
    rc = cfg.robust
    result = {
        "quick": bool(quick), "seed": seed, "config": cfg.source, "rates_hz": list(rates),
        "executor": where,
        "onset_s": ONSET_S, "window_s": WINDOW_S, "detectors": DETECTORS,
        "bound": "full information: steady-state Kalman predictor of the case's modelled plant "
                 f"(gusts as process noise), mean log-likelihood ratio >= ln 1e9 "
                 f"({BOUND_THRESHOLD:.1f} nats)",
        "detector_config": {"sprt": {"alpha": cfg.sprt.alpha, "beta": cfg.sprt.beta,
                                     "shift_sigma": list(cfg.sprt.shift_sigma)},
                            "robust": {"uncertainty": rc.uncertainty,
                                       "bound_gain": rc.bound_gain,
                                       "process_psd": list(rc.process_psd)}},
        "cases": out_cases,
        "wall_s": time.perf_counter() - t0,
    }
    if report:
        result["report"] = write_report(result, report)
    return result


# ------------------------------------------------------------------------- the study
# The detector options of issue 12 measured side by side (``ftc-eval robustness --study``):
# each a configuration laid over the given one. "off" = the [robust] terms off.
_OFF = {"uncertainty": 0.0, "bound_gain": 0.0, "process_psd": [0.0] * 5}
STUDY_FAULTS = ("aileron:abrupt@{t:g}:magnitude=0.05", "aileron:abrupt@{t:g}:magnitude=0.1",
                "aileron:incipient@{t:g}:rate=0.05", "rudder:abrupt@{t:g}:magnitude=0.1")
STUDY_CASES = ("nominal", "linear-dispersion-0.1", "linear-dispersion-0.2", "linear-gust")


def study_options(cfg: config.Config, rate: float, seed: int = 0) -> list[tuple[str, dict]]:
    """(label, overrides) of every option; the Chen & Patton ones carry directions estimated
    from mismatch data (:func:`mismatch_directions`) or the gusts' own directions."""
    A, B, C, D, E = cfg.model.arrays()
    from aerosonde.dispersion import gust_matrix

    def fold(dirs):
        E2 = np.hstack([E, dirs])
        k = dirs.shape[1]
        presets = {n: {"psd": list(p.psd) + [0.0] * k} for n, p in cfg.disturbance.presets.items()}
        return {"model": {"E": E2.tolist()}, "disturbance": {"presets": presets},
                "robust": _OFF}
    svd = mismatch_directions(cfg, rate, 0.2, 2, seed=seed)
    return [
        ("before issue 12: SPRT 8/2/0.5 sigma, [robust] off", {"robust": _OFF}),
        ("SPRT 8 sigma only, [robust] off", {"sprt": {"shift_sigma": [8.0]}, "robust": _OFF}),
        ("Chen-Patton: 1 SVD mismatch direction into E", fold(svd[:, :1])),
        ("Chen-Patton: 2 SVD mismatch directions into E", fold(svd)),
        ("Chen-Patton: both gust directions into E", fold(gust_matrix(A, ["side", "roll"]))),
        ("bound 0.5 (unc 0.2), no process noise", {"robust": {"process_psd": [0.0] * 5}}),
        ("process noise, fixed, no bound", {"robust": {"bound_gain": 0.0, "adaptive": False}}),
        ("process noise, adaptive, no bound", {"robust": {"bound_gain": 0.0}}),
        ("bound 0.3 + adaptive process noise", {"robust": {"bound_gain": 0.3}}),
        ("bound 0.5 + adaptive process noise (default)", {}),
        ("bound 1.0 (worst case) + adaptive process noise", {"robust": {"bound_gain": 1.0}}),
    ]


def mismatch_directions(cfg: config.Config, rate: float, frac: float, k: int, rows: int = 40,
                        dur: float = 20.0, seed: int = 0) -> np.ndarray:
    """Chen & Patton (1999) ch. 4: the k dominant directions (n, k) of the state error the model
    mismatch excites, from data. Fly ``rows`` dispersed plants (+-frac) under the nominal design,
    collect m_k = (A'_d - A_d) x_k + (B'_d - B_d) u_k, remove its component in span(E) (already
    decoupled) and take the leading right singular vectors of the stacked m (the optimal rank-k
    approximation of the mismatch in the least-squares sense)."""
    from aerosonde.plant import zoh
    d = design(cfg, rate)
    A, B, C, D, E = cfg.model.arrays()
    pv = linear_variants(A, B, rows, frac, 10_000 + seed)

    class Collect:
        def __init__(self):
            self.x, self.u = [], []

        def update(self, t, res, y, x):
            self.x.append(x.copy())
            self.u.append(res.u.copy())
            return np.zeros(x.shape[0], bool)
    col = Collect()
    run_batch(d, fault_rows([None] * rows), dur, seed=seed, plant=pv, monitors=[col])
    X, U = np.array(col.x), np.array(col.u)
    M = []
    for i in range(rows):
        Ad, Bd, _ = zoh(pv.A[i], pv.B[i], E, d.T_s)
        M.append(X[:, i] @ (Ad - d.model.A_d).T + U[:, i] @ (Bd - d.model.B_d).T)
    M = np.concatenate(M)
    Q, _ = np.linalg.qr(E)
    Q = Q[:, :np.linalg.matrix_rank(E)]
    M = M - (M @ Q) @ Q.T
    _, _, Vt = np.linalg.svd(M, full_matrices=False)
    return Vt[:k].T


def _chunk_study(cfg, case: Case, rate: float, rows: int, dur: float, runs: int, seed: int,
                 draw: int) -> dict:
    d = design(cfg, rate)
    tr = run_batch(d, fault_rows([None] * rows), dur, seed=seed,
                   plant=case_plant(case, cfg, rows, draw))
    out = {"hours": rows * dur / 3600, "false_alarms": int(tr.detections.sum()), "delays": {}}
    if runs:
        specs = [s.format(t=ONSET_S) for s in STUDY_FAULTS]
        fr = fault_rows([config.parse_fault_spec(s) for s in specs for _ in range(runs)])
        tr = run_batch(d, fr, ONSET_S + WINDOW_S, seed=seed + 1,
                       plant=case_plant(case, cfg, len(specs) * runs, draw + 5000))
        dl = tr.first_detection_s - ONSET_S
        for i, s in enumerate(specs):
            v = dl[i * runs:(i + 1) * runs]
            ok = np.isfinite(v) & (v > 0) & (v <= WINDOW_S)
            out["delays"][s] = {"median": float(np.median(v[ok])) if ok.any() else None,
                                "detected_frac": float(ok.mean())}
    return out


def study(cfg: config.Config, rate: float = 100.0, hours: float = 1.0, runs: int = 40,
          seed: int = 0, jobs: int = 1, scheduler: str | None = None, quiet: bool = False,
          progress: str = "auto") -> dict:
    """The trade-off table of issue 12: false alarms per hour (``hours`` of no-fault flight per
    case) against the delays of the target faults (``runs`` per fault; not on the 0.1
    dispersion), for every option of :func:`study_options`, at ``rate``."""
    opts = study_options(cfg, rate, seed)
    rows = 200
    dur = hours * 3600 / rows
    tasks, keys = [], []
    for oi, (label, over) in enumerate(opts):
        c2 = config.load_dict(over, source=f"{cfg.source} + {label}", base=_as_dict(cfg))
        for ci, name in enumerate(STUDY_CASES):
            case = [c for c in CASES if c.name == name][0]
            tasks.append((_chunk_study, c2, case, rate, rows, dur,
                          0 if name == "linear-dispersion-0.1" else runs,
                          _seed(seed, ci, 0, 3, 0), _draw_seed(seed, ci, 3, 0)))
            keys.append((oi, name))
    bar = Progress(len(tasks), "robustness study", "off" if quiet else progress)
    with open_executor(scheduler, jobs) as ex:
        res = ex.map(_call, tasks, what="study chunk", progress=bar)
    bar.close()
    table = []
    for oi, (label, over) in enumerate(opts):
        row = {"option": label, "overrides": over, "cases": {}}
        for (o, name), r in zip(keys, res):
            if o == oi:
                row["cases"][name] = {"hours": r["hours"], "false_alarms": r["false_alarms"],
                                      "false_alarms_per_hour": r["false_alarms"] / r["hours"],
                                      "delays": r["delays"]}
        table.append(row)
    return {"rate_hz": rate, "hours_per_case": hours, "runs_per_fault": runs, "seed": seed,
            "faults": [s.format(t=ONSET_S) for s in STUDY_FAULTS], "options": table}


def study_table(st: dict) -> list[str]:
    """Markdown: per option, false alarms / h per case and median delays (detected)."""
    fs = st["faults"]
    head = ("| option | FA/h nominal | FA/h disp 0.1 | FA/h disp 0.2 | FA/h gust | "
            + " | ".join(f"{_short(f)} nom / 0.2 / gust" for f in fs) + " |")
    lines = [head, "|---|---|---|---|---|" + "---|" * len(fs)]
    for row in st["options"]:
        cs = row["cases"]
        fa = [f"{cs[n]['false_alarms_per_hour']:.3g}" for n in STUDY_CASES]
        cells = []
        for f in fs:
            parts = []
            for n in ("nominal", "linear-dispersion-0.2", "linear-gust"):
                dd = cs[n]["delays"][f]
                parts.append(f"{_ms(dd['median'])}" + ("" if dd["detected_frac"] >= 0.995
                                                       else f" ({_pct(dd['detected_frac'])})"))
            cells.append(" / ".join(parts))
        lines.append(f"| {row['option']} | " + " | ".join(fa) + " | " + " | ".join(cells) + " |")
    return lines


# -------------------------------------------------------------------------------- output
def _ms(v) -> str:
    return "-" if v is None else (f"{1e3 * v:.0f}" if v >= 0.0995 else f"{1e3 * v:.1f}")


def _pct(v) -> str:
    return "-" if v is None else f"{100 * v:.0f}%"


def _short(spec: str) -> str:
    """'aileron:abrupt@2:magnitude=0.05' -> 'aileron abrupt 0.05'."""
    head, _, rest = spec.partition("@")
    val = rest.partition(":")[2].partition("=")[2]
    return head.replace(":", " ") + (f" {val}" if val else "")


def case_table(res: dict) -> list[str]:
    """Markdown lines: one row per case and rate, the service's figures."""
    names = [_short(s) for s in FAULTS]
    lines = ["| case | rate Hz | no-fault h | false alarms (/h) | declared | "
             + " | ".join(names) + " |",
             "|---|---|---|---|---|" + "---|" * len(names)]
    for c in res["cases"]:
        if not c["available"]:
            lines.append(f"| {c['name']} | {c['rate_hz']:g} | not yet | - | - | "
                         + " | ".join("-" for _ in names) + " |")
            continue
        cells = []
        for f in c["faults"]:
            cells.append(f"{_ms(f['delay_s_median'])} / {_ms(f['delay_s_p95'])} ms, "
                         f"{_pct(f['detected_frac'])}, iso {_pct(f['isolation_right_frac'])}"
                         f" (decl {_pct(f.get('isolation_right_at_declaration_frac'))})"
                         f", bound {_ms(f.get('bound_s_median'))}")
        lines.append(f"| {c['name']} | {c['rate_hz']:g} | {c['no_fault_hours']:.2f} | "
                     f"{c['false_alarms']} ({c['false_alarms_per_hour']:.3g}) | "
                     f"{_pct(c['declared_frac'])} | " + " | ".join(cells) + " |")
    return lines


def baseline_table(res: dict) -> list[str]:
    """Markdown lines: false alarms per hour and median delays of every detector per case."""
    dets = ("ftc",) + BASELINES
    sel = [s for s in FAULTS if "abrupt" in s or "incipient" in s]
    lines = ["| case | rate Hz | detector | false alarms /h | "
             + " | ".join(_short(s) for s in sel) + " |",
             "|---|---|---|---|" + "---|" * len(sel)]
    for c in res["cases"]:
        if not c["available"]:
            continue
        for dname in dets:
            if dname == "ftc":
                fah, rows = c["false_alarms_per_hour"], c["faults"]
            else:
                b = c["baselines"][dname]
                fah, rows = b["false_alarms_per_hour"], b["faults"]
            by = {f["scenario"]: f for f in rows}
            cells = [f"{_ms(by[s]['delay_s_median'])} ({_pct(by[s]['detected_frac'])})"
                     for s in sel]
            lines.append(f"| {c['name']} | {c['rate_hz']:g} | {dname} | {fah:.3g} | "
                         + " | ".join(cells) + " |")
    return lines


def print_table(res: dict, out=None) -> None:
    out = out or sys.stdout
    p = lambda *a: print(*a, file=out)   # noqa: E731
    dc = res["detector_config"]
    p(f"ftc-eval robustness{' --quick' if res['quick'] else ''}: the detector on plants that "
      f"are not its model; fault onset {res['onset_s']:g} s, window {res['window_s']:g} s; "
      f"[sprt] shifts {dc['sprt']['shift_sigma']}, [robust] {dc['robust']}")
    p("Service: median / p95 delay, detected, isolation right at the end of the window "
      "(at declaration), full-information bound (median).")
    for line in case_table(res):
        p(line)
    p("")
    p("Beside it, on the same runs (baselines on the nominal-LQG flight): false alarms per hour, "
      "median delay (detected)")
    for line in baseline_table(res):
        p(line)
    notes = {c["name"]: c["note"] for c in res["cases"] if not c["available"]}
    for name, note in notes.items():
        p(f"{name}: {note}")
    p(f"Wall time {res['wall_s']:.0f} s.")


def write_report(res: dict, out_dir: str) -> list[str]:
    """ROC curves per case (PNG), delay bars (PNG) and the tables (markdown) into ``out_dir``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    os.makedirs(out_dir, exist_ok=True)
    files = []
    colors = {"ftc": "C0", "thesis_sprt": "C3", "fixed_threshold": "C2", "cusum": "C1",
              "px4_attitude": "C4"}
    live = [c for c in res["cases"] if c["available"]]
    names = list(dict.fromkeys(c["name"] for c in live))
    rates = res["rates_hz"]
    if live:
        fig, axes = plt.subplots(len(names), len(rates), figsize=(4.6 * len(rates),
                                 3.6 * len(names)), squeeze=False)
        for i, name in enumerate(names):
            for j, rate in enumerate(rates):
                ax = axes[i, j]
                c = [x for x in live if x["name"] == name and x["rate_hz"] == rate]
                if not c:
                    ax.axis("off")
                    continue
                c = c[0]
                floor = 0.5 / c["no_fault_hours"]
                for dname, rc in c["roc"].items():
                    fa = np.array(rc["fa_per_hour"])
                    det = np.array(rc["detected_frac"])
                    o = np.argsort(fa, kind="stable")
                    fa_p = np.where(fa > 0, fa, floor)
                    ax.plot(fa_p[o], det[o], ".-", color=colors[dname], label=dname)
                    ax.plot([fa_p[0]], [det[0]], "*", ms=11, color=colors[dname])
                ax.axvline(floor, color="0.6", lw=0.6, ls=":")
                ax.set_xscale("log")
                ax.set_ylim(-0.02, 1.02)
                ax.set_title(f"{name}, {rate:g} Hz", fontsize=9)
                ax.set_xlabel(f"false alarms / h ({c['no_fault_hours']:.1f} h; 0 at "
                              f"{floor:.2g})", fontsize=8)
                ax.set_ylabel("fault runs detected within window", fontsize=8)
        axes[0, 0].legend(fontsize=7)
        fig.suptitle("ROC per case: detection vs false alarms per hour along each detector's "
                     "threshold (* operating point)", fontsize=10)
        fig.tight_layout(rect=(0, 0, 1, 0.97))
        path = os.path.join(out_dir, "roc.png")
        fig.savefig(path, dpi=80)
        plt.close(fig)
        files.append(path)
        # delay bars: the service's median delay per fault row and case (100 Hz-first rate)
        fig, axes = plt.subplots(1, len(rates), figsize=(6 * len(rates), 4.5), squeeze=False)
        for j, rate in enumerate(rates):
            ax = axes[0, j]
            cs = [x for x in live if x["rate_hz"] == rate]
            w = 0.8 / max(len(cs), 1)
            for k, c in enumerate(cs):
                med = [np.nan if f["delay_s_median"] is None else 1e3 * f["delay_s_median"]
                       for f in c["faults"]]
                ax.bar(np.arange(len(FAULTS)) + k * w, med, w, label=c["name"])
                bd = [np.nan if f.get("bound_s_median") is None else 1e3 * f["bound_s_median"]
                      for f in c["faults"]]
                ax.plot(np.arange(len(FAULTS)) + k * w, bd, "k_", ms=8)
            ax.set_yscale("log")
            ax.set_xticks(np.arange(len(FAULTS)) + 0.4 - w / 2)
            ax.set_xticklabels([_short(s) for s in FAULTS], rotation=60, ha="right", fontsize=7)
            ax.set_ylabel("median delay (ms); - = full-information bound")
            ax.set_title(f"{rate:g} Hz")
            ax.legend(fontsize=7)
        fig.tight_layout()
        path = os.path.join(out_dir, "delays.png")
        fig.savefig(path, dpi=80)
        plt.close(fig)
        files.append(path)
    path = os.path.join(out_dir, "robustness.md")
    with open(path, "w") as fh:
        fh.write("# ftc-eval robustness\n\n")
        fh.write(f"Detector: {json.dumps(res['detector_config'])}. Fault onset "
                 f"{res['onset_s']:g} s, window {res['window_s']:g} s. Bound: {res['bound']}.\n\n")
        fh.write("## The service, per case\n\n" + "\n".join(case_table(res)) + "\n\n")
        fh.write("## Beside it (same runs)\n\n" + "\n".join(baseline_table(res)) + "\n\n")
        for c in res["cases"]:
            if not c["available"]:
                fh.write(f"- {c['name']} ({c['rate_hz']:g} Hz): {c['note']}\n")
        fh.write("\n![ROC](roc.png)\n\n![delays](delays.png)\n")
    files.append(path)
    return files


# -------------------------------------------------------------------------------- CLI
def add_arguments(p) -> None:
    p.add_argument("--quick", action="store_true",
                   help="0.5 h of no-fault flight per case and rate, few fault runs (< 5 min)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rates", type=float, nargs="+", default=None,
                   help="telemetry rates, Hz (default 100 250 1000)")
    p.add_argument("--cases", nargs="+", default=None, metavar="NAME",
                   help=f"cases to run (default all: {', '.join(c.name for c in CASES)})")
    executor.add_arguments(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of the tables")
    p.add_argument("--json-out", metavar="FILE", help="also write the JSON into FILE")
    p.add_argument("--report", metavar="DIR",
                   help="ROC curves and delay tables (PNG + markdown) into DIR")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument("--study", action="store_true",
                   help="instead: the trade-off table of the detector options (false alarms "
                        "per hour vs delays; 100 Hz, --study-hours per case)")
    p.add_argument("--study-hours", type=float, default=1.0, metavar="H",
                   help="no-fault hours per case and option in --study (default 1)")


def run_cli(args, cfg: config.Config) -> int:
    bad = executor.check_arguments(args)
    if bad:
        print(f"ftc-eval: {bad}", file=sys.stderr)
        return 2
    if args.rates is not None and not all(math.isfinite(r) and r > 0 for r in args.rates):
        print("ftc-eval: --rates must be > 0 Hz", file=sys.stderr)
        return 2
    if args.cases is not None:
        bad = [c for c in args.cases if c not in {x.name for x in CASES}]
        if bad:
            print(f"ftc-eval: --cases: unknown {bad}; known: {[c.name for c in CASES]}",
                  file=sys.stderr)
            return 2
    if args.study:
        if not (math.isfinite(args.study_hours) and 0 < args.study_hours <= 100):
            print("ftc-eval: --study-hours must be in (0, 100]", file=sys.stderr)
            return 2
        try:
            st = study(cfg, rate=float((args.rates or [100.0])[0]), hours=args.study_hours,
                       seed=args.seed, jobs=args.jobs, scheduler=args.scheduler,
                       quiet=args.quiet, progress=args.progress)
        except (config.ConfigError, ExecutorError) as exc:
            print(f"ftc-eval: {exc}", file=sys.stderr)
            return 2
        if args.json_out:
            with open(args.json_out, "w") as fh:
                json.dump(st, fh, indent=1)
        if args.json:
            print(json.dumps(st, indent=1))
        else:
            print(f"Detector options at {st['rate_hz']:g} Hz: {st['hours_per_case']:g} h "
                  f"no-fault per case, {st['runs_per_fault']} runs per fault (median delay ms, "
                  "detected when < 100 %)")
            for line in study_table(st):
                print(line)
        return 0
    bud = QUICK if args.quick else FULL
    if args.rates is not None:
        bad = [r for r in args.rates if float(r) not in bud.nofault]
        if bad:
            print(f"ftc-eval: --rates: {bad} not in {list(bud.rates_hz)}", file=sys.stderr)
            return 2
    try:
        res = robustness(cfg, quick=args.quick, seed=args.seed, jobs=args.jobs,
                         scheduler=args.scheduler, quiet=args.quiet, cases=args.cases,
                         rates=args.rates, report=args.report, progress=args.progress)
    except (config.ConfigError, ExecutorError) as exc:
        print(f"ftc-eval: {exc}", file=sys.stderr)
        return 2
    if args.json_out:
        with open(args.json_out, "w") as fh:
            json.dump(res, fh, indent=1)
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        print_table(res)
        if "report" in res:
            print(f"Report: {len(res['report'])} files in {args.report}")
    return 0
