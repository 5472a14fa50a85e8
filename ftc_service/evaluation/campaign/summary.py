"""The campaign's statistics of one rate from its merged phases: the groups (kind, actuator,
magnitude) with every detector's delays, the no-fault alarm rates, the ROC, the pre-onset
alarms, the isolation pooled over the rate, the replica check, and the per-run delays the
report draws (definitions in the package docstring)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

import config

from ...core.isolation import KINDS
from .grid import Grid, fault_grid
from .monitors import BASELINES, DETECTORS, LEVEL_UNITS, Calibration, operating_thresholds

__all__ = ["RunDelays", "RateSummary", "summarise_rate", "stats", "fnone"]


@dataclass(frozen=True)
class RunDelays:
    """Per fault run of one rate (not part of the JSON; the report draws them): its kind and
    actuator, every detector's delay (s, nan = missed) and the full-information bound (s, nan
    = not reached within the window)."""
    kind: np.ndarray             # (rows,) str
    actuator: np.ndarray         # (rows,) str
    delay: dict[str, np.ndarray]  # detector -> (rows,)
    bound: np.ndarray            # (rows,)


@dataclass(frozen=True)
class RateSummary:
    """One rate's share of the campaign's JSON (each field the JSON key's items at this rate)
    and its per-run delays."""
    groups: list[dict[str, Any]]
    no_fault: dict[str, Any]
    roc: list[dict[str, Any]]
    pre_onset: dict[str, Any]
    checks: dict[str, float]
    runs: RunDelays
    isolation: dict[str, Any]


def stats(v: np.ndarray) -> dict:
    """median / p95 / max of the finite values of ``v`` (None each if there are none)."""
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"median": None, "p95": None, "max": None}
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "max": float(np.max(v))}


def fnone(v) -> float | None:
    """``v`` as a float, None for None and non-finite values."""
    return None if v is None or not np.isfinite(v) else float(v)


def summarise_rate(rate: float, grid: Grid, cal: Calibration, nf: dict, fa: dict,
                   nom: dict) -> RateSummary:
    """The statistics of one rate from its merged calibration (``cal``), no-fault (``nf``),
    FTC fault (``fa``) and nominal-LQG fault (``nom``) phases."""
    fg = fault_grid(grid)
    fr, cl, cell_idx = fg.rows, fg.cells, fg.cell_index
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
    keys: list[tuple[str, str, float | None]] = []
    for c in cl:
        if c.group not in keys:
            keys.append(c.group)
    cell_key = np.array([keys.index(c.group) for c in cl])
    row_key = cell_key[cell_idx]
    for gi, (k, a, m) in enumerate(keys):
        sel = row_key == gi
        n = int(sel.sum())
        g: dict[str, Any] = {"rate_hz": rate, "kind": k, "actuator": a, "magnitude": m,
                             "runs": n, "bound_one_sample_s": T}
        b = nom["bound"][sel]
        g["bound_full_info_s"] = {"median": fnone(np.median(b)) if np.isfinite(b).all() else
                                  (fnone(np.nanmedian(b)) if np.isfinite(b).mean() >= 0.5
                                   else None),
                                  "max": fnone(np.max(b)) if np.isfinite(b).all() else None,
                                  "reached_frac": float(np.isfinite(b).mean())}
        dd = {}
        for name, dl in det_delay.items():
            dsel = dl[sel]
            found = np.isfinite(dsel)
            dd[name] = {"detected": int(found.sum()), "missed": int(n - found.sum()),
                        "detected_frac": float(found.mean()), "delay_s": stats(dsel),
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
            u, cnt = np.unique(kinds, return_counts=True)
            g["kind_mode"] = str(u[np.argmax(cnt)])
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
            by_on[f"{o:g}"] = fnone(np.median(v[np.isfinite(v)])) if np.isfinite(v).any() \
                else None
        g["delay_s_median_by_onset"] = by_on
        groups.append(g)
    # no-fault rates
    thresholds = operating_thresholds(float(nf["sweeps"]["ftc"]["levels"][0]), cal)
    alarms = {name: int(nf["sweeps"][name]["count"][:, 0].sum()) for name in DETECTORS}
    alarms["ftc"] = nf["ftc_core_detections"]
    nfd = {"rate_hz": rate, "hours": nf["hours"], "calibration_hours": cal.hours,
           "rows": nf["rows"], "row_duration_s": nf["row_duration_s"],
           "thresholds": thresholds, "alarms": alarms,
           "alarms_per_hour": {k: v / nf["hours"] for k, v in alarms.items()},
           "calibration_ftc_detections": cal.ftc_detections}
    found = np.isfinite(det_delay["ftc"])
    truth = fr.actuator[found]
    iso_d = {"rate_hz": rate, "detected": int(found.sum()),
             "at_declaration_correct_frac": fnone(np.mean(fa["act_decl"][found] == truth))
             if found.any() else None,
             "final_correct_frac": fnone(np.mean(fa["act"][found] == truth))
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
                    "delay_s_median": [fnone(v) for v in med],
                    "detected_frac": [float(v) for v in np.isfinite(dl).mean(axis=0)]})
    rep = nom["sweeps"]["ftc"]["first_s"][:, 0]
    ok = (np.isnan(rep) & np.isnan(fa["first_det"])) | np.isclose(rep, fa["first_det"])
    checks = {"ftc_replica_matches_core": float(ok.mean())}
    runs = RunDelays(kind=np.array([c.kind for c in cl])[cell_idx],
                     actuator=np.array([c.actuator for c in cl])[cell_idx],
                     delay=det_delay, bound=np.where(nom["bound"] <= W, nom["bound"], np.nan))
    return RateSummary(groups=groups, no_fault=nfd, roc=roc, pre_onset=pre_d, checks=checks,
                       runs=runs, isolation=iso_d)
