"""Issue 13's targets, each beside its floor measured in the same run: one command, one table.

    .venv/bin/python -m benchmarks.targets [--quick] [--skip loop dask] [--markdown]
                                           [--json-out FILE]

Runs, in this order (each is also a benchmark of its own, with its flags):

==========  ===================================================  ==================================
bench       target (issue 13)                                    floor / reference, same run
==========  ===================================================  ==================================
tick        ``core.step`` p99 <= 30 us, batch 1, every state     pymavlink decode + encode of the
            (no fault / fault declared; 100 Hz and 1 kHz         same tick; the numpy reference
            designs)                                             core
startup     start to first core command <= 2 s, warm cache       a bare pymavlink responder's start
                                                                 to its first answer; the numpy
                                                                 reference (``FTC_KERNEL=numpy``)
lockstep    service CPU per tick at 1 kHz lockstep <= 2x         the bare pymavlink responder's
batch       batch >= 1x the plain numpy observer + SPRT          that reference, same plant/noise
loop        1 kHz real time: 0 missed in 60 s, p99 <= 1 ms       the bare responder in its place
dask        2 local workers >= 1.8x one, JSBSim robustness       one worker (and the CPU the two
                                                                 got: a starved run has no verdict)
==========  ===================================================  ==================================

Every figure carries the 1-minute load average when it was taken. The table says ``quiet`` only
for a wall-time figure taken at a load below :data:`QUIET_LOAD` (the issue's figures were taken
at load < 0.3): on a shared machine those targets are not measured quietly, whatever the verdict
(CPU-time figures and ratios to a floor measured in the same run travel better).
"""
from __future__ import annotations

import argparse
import datetime as dt
import os
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._common import (  # noqa: E402
    Figure,
    finish,
    git_state,
    loadavg,
    print_figures,
    run_benchmarks,
)

QUIET_LOAD = 1.0
# bench -> (argv of its parser, full run; argv, --quick), chosen for issue 13's targets
PLAN: dict[str, tuple[list[str], list[str]]] = {
    "tick": (["--rates", "100", "1000"], ["--quick", "--rates", "100", "1000"]),
    "startup": (["--repeat", "5"], ["--repeat", "3"]),
    "lockstep": ([], ["--quick"]),
    "batch": (["--no-numpy"], ["--quick", "--no-numpy"]),
    "loop": (["--rates", "1000", "--seconds", "60", "--floor-seconds", "60", "--floor-asyncio"],
             ["--rates", "1000", "--seconds", "20", "--floor-seconds", "20", "--floor-asyncio"]),
    "dask": (["--workload", "robustness", "--no-local"],
             ["--workload", "robustness", "--no-local", "--quick"]),
}
WALL_TIME = ("p99", "missed", "start", "dask", "latency")   # figures that wall time decides


def _quiet(f: Figure) -> str:
    if f.met is None:
        return ""
    if f.unit in ("x",) and f.bench in ("lockstep", "batch"):
        return "ratio"
    if any(w in f.name for w in WALL_TIME) or f.bench == "dask":
        return "quiet" if f.load < QUIET_LOAD else f"NOT quiet (load {f.load:.1f})"
    return ""


def table(figs: list[Figure]) -> str:
    out = ["| target figure | measured | target | met? | measured quietly? | load | floor / "
           "reference and notes (same run) |", "|---|---|---|---|---|---|---|"]
    for f in figs:
        if f.met is None:
            continue
        v = f"{f.value:.4g}" if isinstance(f.value, float) else str(f.value)
        verdict = "**met**" if f.met else "**missed**"
        out.append(f"| {f.name} | {v} {f.unit} | {f.target} | {verdict} | {_quiet(f)} | "
                   f"{f.load:.2f} | {f.note} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.targets",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the short version of every benchmark")
    ap.add_argument("--skip", nargs="+", default=[], choices=sorted(PLAN),
                    help="benchmarks to leave out")
    ap.add_argument("--markdown", action="store_true", help="also print the tables as Markdown")
    ap.add_argument("--json-out", metavar="FILE", default=None,
                    help="write the figures as JSON (default out/targets-<date>.json)")
    a = ap.parse_args(argv)
    t_start = time.monotonic()
    load_start = loadavg()
    print(f"# issue 13 targets{' (quick)' if a.quick else ''}; tree {git_state()}; "
          f"{os.cpu_count()} CPUs; load average {load_start}", flush=True)
    figs, failed = run_benchmarks([(name, quick if a.quick else full)
                                   for name, (full, quick) in PLAN.items() if name not in a.skip])
    print(f"\n== all figures ({dt.datetime.now().isoformat(timespec='seconds')}, "
          f"{time.monotonic() - t_start:.0f} s; load average at the start {load_start}, "
          f"at the end {loadavg()})")
    print_figures(figs)
    print("\n== issue 13 targets")
    print(table(figs))
    return finish(figs, failed, a.markdown, a.json_out, "targets",
                  {"quick": a.quick, "skip": a.skip, "load_start": load_start,
                   "load_end": loadavg()})


if __name__ == "__main__":
    sys.exit(main())
