"""The campaign's compound rows (issue 14): sensor faults and simultaneous surface faults.

Each scenario is a set of faults flown together on one row (``scenario.parse_scenario``: fault
SPECs joined by ``+``), ``Grid.runs`` seeds per scenario and rate, FTC on, through
:func:`~.scenario.run_batch` (sensor faults change the readings the core is given, never the
state: ``aerosonde.sensors``). A :class:`DeclarationLog` records every declaration (sample time,
surface and sensor the core named) so the detector can be measured on them:

* delay = first declaration after the first onset - that onset (missed: none within
  ``Grid.window_s`` of it), median / p95 over the detected runs; ``pre_onset_alarms``:
  declarations before the first sample that can show the first fault
  (``FaultRows.shows_after_s``: a sensor fault is in the reading of the sample at its onset, so
  its delay may be 0; a surface fault shows one sample after its onset at the earliest);
* sensor scenarios: ``named_sensor_frac`` (the first declaration names the faulty sensor) and
  ``named_surface_frac`` (it names a surface: a sensor fault blamed on a surface, 0 wanted),
  over the detected runs;
* the isolation matrix, over all runs: ``any_sensor_named_frac`` (some declaration of the run
  names a sensor: a surface fault blamed on a sensor in a surface or pair scenario, re-declarations
  included) and ``any_surface_named_frac`` (some declaration names a surface: a sensor fault
  blamed on a surface in a sensor scenario);
* single surface faults (``kind`` ``surface``: every kind on each surface, so that the matrix
  covers them): ``first_named_right_frac`` as for a pair;
* surface pairs: ``first_named_right_frac`` (the first declaration names the first surface;
  either, for a simultaneous pair),
  ``second_detected_frac`` / ``second_delay_s`` (a later declaration naming the other surface,
  within ``window_s`` of the second onset, delay from that onset; for a simultaneous pair the
  surface the first declaration did not name), over all runs;
* ``final_faults_right_frac``: the core's list of active faults at the end of the run
  (``StepResult.faults``, aileron, rudder, then the sensors) is exactly the injected set (null
  when the core does not report it).

False alarms per hour are the campaign's no-fault figure (same detector, same design).
JSON: ``compound``: [{``rate_hz``, ``scenario``, ``kind`` (``sensor`` | ``pair``), ``runs``,
``detected_frac``, ``delay_s`` {``median``, ``p95``, ``max``}, ``pre_onset_alarms``, the
fractions above}].
"""
from __future__ import annotations

import time

import numpy as np

import config

from ..core.design import design
from ..core.engine import EVENT_DETECTED
from .scenario import fault_rows, parse_scenario, run_batch

__all__ = ["SCENARIOS", "QUICK_SCENARIOS", "MAX_DECLARATIONS", "DeclarationLog", "duration_s",
           "phase", "summarise", "print_rows"]

# every surface fault kind on each surface (the isolation matrix: never named a sensor), aileron
# then rudder, both at once, and bias / drift / stuck of the roll-rate and roll sensors (rad,
# rad/s; sensor noise std 0.005 rad/s on p, 0.002 rad on phi by default), of r, beta and psi
_SURFACE_KINDS = ("abrupt@1.0:magnitude=0.1", "incipient@1.0:rate=0.1",
                  "intermittent@1.0:amplitude=0.2,period=1.0,width=0.08", "stuck@1.0",
                  "float@1.0", "loss@1.0:factor=0.5")
SCENARIOS = tuple(f"{s}:{k}" for s in ("aileron", "rudder") for k in _SURFACE_KINDS) + (
    "aileron:abrupt@1.0:magnitude=0.1 + rudder:abrupt@2.0:magnitude=0.1",
    "aileron:abrupt@1.0:magnitude=0.1 + rudder:abrupt@1.0:magnitude=0.1",
    "p:bias@1.0:magnitude=0.05",
    "p:bias@1.0:magnitude=0.02",
    "p:drift@1.0:rate=0.05",
    "p:stuck@1.0",
    "phi:bias@1.0:magnitude=0.05",
    "phi:drift@1.0:rate=0.05",
    "phi:stuck@1.0",
    "r:bias@1.0:magnitude=0.05",
    "r:stuck@1.0",
    "beta:bias@1.0:magnitude=0.05",
    "psi:bias@1.0:magnitude=0.05",
)
MAX_DECLARATIONS = 16      # declarations kept per row (the first ones)
QUICK_SCENARIOS = (
    "rudder:loss@0.5:factor=0.5",
    "aileron:abrupt@0.5:magnitude=0.1 + rudder:abrupt@1.0:magnitude=0.1",
    "p:bias@0.5:magnitude=0.05",
    "phi:drift@0.5:rate=0.05",
    "p:stuck@0.5",
)


class DeclarationLog:
    """A ``run_batch`` monitor: every declaration (``EVENT_DETECTED``) of every row as
    (t s, surface named or -1, sensor named or -1), and the core's active-fault list at the
    latest sample (``StepResult.faults`` (B, 2 + m), None when the core has none)."""

    def __init__(self, batch: int) -> None:
        self.log: list[list[tuple[float, int, int]]] = [[] for _ in range(batch)]
        self.faults: np.ndarray | None = None

    def update(self, t, res, y, x):
        det = (res.events & EVENT_DETECTED) > 0
        sens = getattr(res, "sensor", None)
        for i in np.nonzero(det)[0]:
            self.log[i].append((float(t), int(res.actuator[i]),
                                -1 if sens is None else int(sens[i])))
        f = getattr(res, "faults", None)
        self.faults = None if f is None else np.asarray(f, bool).copy()
        return det


def duration_s(grid) -> float:
    """Row duration of the compound phase: the last onset + ``grid.window_s``."""
    last = max((s.onset_s for sc in grid.compound for s in parse_scenario(sc)), default=0.0)
    return last + grid.window_s


def _specs(grid):
    """One tuple of specs per row (every scenario x ``grid.runs``) and row -> scenario."""
    rows, idx = [], []
    for i, sc in enumerate(grid.compound):
        rows += [parse_scenario(sc)] * grid.runs
        idx += [i] * grid.runs
    return rows, np.array(idx, int)


def phase(cfg, rate, grid, seed, rows, fly=None) -> dict:
    """Rows [start, stop) of the compound batch at ``rate`` (a campaign chunk); ``fly(design,
    faults, duration_s, monitors=...)`` flies it (default: ``run_batch`` on the linear plant
    with ``seed``; the campaign's flies its JSBSim aircraft with ``--airframe``)."""
    d = design(cfg, rate)
    specs = _specs(grid)[0][rows[0]:rows[1]]
    fr = fault_rows(specs)
    B = len(specs)
    mon = DeclarationLog(B)
    t0 = time.perf_counter()
    if fly is None:
        run_batch(d, fr, duration_s(grid), seed=seed, monitors=[mon])
    else:
        fly(d, fr, duration_s(grid), monitors=[mon])
    wall = time.perf_counter() - t0
    n_out = 2 + len(config.SENSORS)
    # the first MAX_DECLARATIONS declarations of each row as arrays (rows first, one width:
    # the campaign's chunk merge concatenates them)
    W = MAX_DECLARATIONS
    t = np.full((B, W), np.nan)
    act = np.full((B, W), -2)
    sen = np.full((B, W), -2)
    for i, v in enumerate(mon.log):
        for j, (tj, aj, sj) in enumerate(v[:W]):
            t[i, j], act[i, j], sen[i, j] = tj, aj, sj
    final = np.full((B, n_out), -1, int) if mon.faults is None else \
        mon.faults[:, :n_out].astype(int)
    return dict(decl_t=t, decl_act=act, decl_sen=sen, final_faults=final, wall=wall)


def _frac(v: np.ndarray) -> float | None:
    return float(np.mean(v)) if v.size else None


def _delays(v: np.ndarray) -> dict:
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"median": None, "p95": None, "max": None}
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "max": float(v.max())}


def summarise(grid, rate, merged: dict) -> list[dict]:
    """The JSON rows (module docstring) of one rate from its merged compound phase."""
    specs, idx = _specs(grid)
    shows = fault_rows(specs).shows_after_s
    T, A, S = merged["decl_t"], merged["decl_act"], merged["decl_sen"]
    final = merged["final_faults"]
    out = []
    for si, sc in enumerate(grid.compound):
        rows = np.nonzero(idx == si)[0]
        faults = specs[rows[0]]
        onsets = sorted(s.onset_s for s in faults)
        t0, win = onsets[0], grid.window_s
        first = min(faults, key=lambda s: s.onset_s)
        # the surface faults in onset order (ties: as given): a pair's first and second
        surf = sorted((s for s in faults if not s.is_sensor), key=lambda s: s.onset_s)
        together = len(surf) == 2 and surf[0].onset_s == surf[1].onset_s
        truth = np.zeros(2 + len(config.SENSORS), int)
        for s in faults:
            truth[2 + s.sensor_index if s.is_sensor else s.actuator_index] = 1
        delay = np.full(rows.size, np.nan)
        pre = 0
        named_act, named_sen = np.full(rows.size, -2), np.full(rows.size, -2)
        second = np.full(rows.size, np.nan)
        for n, r in enumerate(rows):
            t = T[r]
            ok = np.isfinite(t)
            pre += int(np.sum(ok & (t <= shows[r])))
            post = np.nonzero(ok & (t > shows[r]) & (t <= t0 + win))[0]
            if post.size:
                j = post[0]
                delay[n], named_act[n], named_sen[n] = t[j] - t0, A[r, j], S[r, j]
            if len(surf) == 2:
                ts = surf[1].onset_s
                # the other surface than the first named (a simultaneous pair: either order)
                want = (1 - named_act[n] if together and named_act[n] in (0, 1)
                        else surf[1].actuator_index)
                hit = np.nonzero(ok & (t > ts) & (t <= ts + win) & (A[r] == want)
                                 & (np.arange(t.size) > (post[0] if post.size else -1)))[0]
                if hit.size:
                    second[n] = t[hit[0]] - ts
        det = np.isfinite(delay)
        ok = np.isfinite(T[rows])
        row = {"rate_hz": float(rate), "scenario": sc,
               "kind": "sensor" if first.is_sensor else ("pair" if len(surf) == 2
                                                         else "surface"),
               "runs": int(rows.size),
               "detected_frac": float(np.mean(det)), "delay_s": _delays(delay),
               "pre_onset_alarms": pre,
               "any_sensor_named_frac": float(np.mean((ok & (S[rows] >= 0)).any(axis=1))),
               "any_surface_named_frac": float(np.mean((ok & (A[rows] >= 0)).any(axis=1)))}
        if first.is_sensor:
            row["named_sensor_frac"] = _frac(named_sen[det] == first.sensor_index)
            row["named_surface_frac"] = _frac(named_act[det] >= 0)
        else:
            right = (np.isin(named_act[det], (0, 1)) if together
                     else named_act[det] == first.actuator_index)
            row["first_named_right_frac"] = _frac(right)
            if len(surf) == 2:
                row["second_detected_frac"] = float(np.mean(np.isfinite(second)))
                row["second_delay_s"] = _delays(second)
        fin = final[rows]
        row["final_faults_right_frac"] = None if np.any(fin < 0) else float(
            np.mean(np.all(fin == truth, axis=1)))
        out.append(row)
    return out


def _f(v) -> str:
    return "-" if v is None else f"{100 * v:.0f}%"


def _ms(d: dict) -> str:
    return "-" if d["median"] is None else f"{1e3 * d['median']:.0f}/{1e3 * d['p95']:.0f}"


def print_rows(rows: list[dict], p) -> None:
    """The compound rows as a table through ``p`` (a print function)."""
    if not rows:
        return
    p("\nCompound faults (issue 14): delay median/p95 ms from the first onset; sensor rows: "
      "first declaration names the sensor / a surface; surface and pair rows: first named "
      "right, second surface declared (median ms from its onset); blamed: runs in which any "
      "declaration named the wrong family (a sensor for a surface fault, a surface for a "
      "sensor fault); final: the active-fault list exact")
    p(f"{'rate':>6} {'scenario':<62} {'det':>5} {'delay':>11} {'pre':>4} {'named':>13} "
      f"{'second':>12} {'blamed':>6} {'final':>6}")
    for r in rows:
        if r["kind"] == "sensor":
            named = f"{_f(r['named_sensor_frac'])}/{_f(r['named_surface_frac'])}"
            sec = "-"
        else:
            named = _f(r["first_named_right_frac"])
            sd = r.get("second_delay_s")
            sec = "-" if sd is None else (f"{_f(r['second_detected_frac'])} "
                                          + ("-" if sd["median"] is None
                                             else f"{1e3 * sd['median']:.0f}"))
        blamed = r["any_surface_named_frac" if r["kind"] == "sensor"
                   else "any_sensor_named_frac"]
        p(f"{r['rate_hz']:>6g} {r['scenario']:<62} {_f(r['detected_frac']):>5} "
          f"{_ms(r['delay_s']):>11} {r['pre_onset_alarms']:>4} {named:>13} {sec:>12} "
          f"{_f(blamed):>6} {_f(r['final_faults_right_frac']):>6}")
