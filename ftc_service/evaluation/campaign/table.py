"""The campaign's text tables (``ftc-eval campaign`` without ``--json``), from its JSON-ready
result."""
from __future__ import annotations

import sys

from .. import cli_common as common
from .. import compound
from .monitors import BASELINES

__all__ = ["print_table"]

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

