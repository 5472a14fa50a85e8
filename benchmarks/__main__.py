"""Run every benchmark and print one table of figures against their targets.

    .venv/bin/python -m benchmarks                 # all, full length (about 15 minutes)
    .venv/bin/python -m benchmarks --quick         # all, short (about 4 minutes)
    .venv/bin/python -m benchmarks --only tick batch
    .venv/bin/python -m benchmarks --json-out out/bench.json --markdown

Issue 13's targets beside their floors, in one table: ``python -m benchmarks.targets``.

Run from the repository root (the ``benchmarks`` package is not installed). Each benchmark also
runs alone: ``python -m benchmarks.bench_tick`` (or ``python benchmarks/bench_tick.py``) with
its own flags (``--help``). The older scripts ``bench_core.py`` and ``bench_sim.py`` are not part
of this run.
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
    finish,
    git_state,
    loadavg,
    print_figures,
    run_benchmarks,
)

BENCHES = ("tick", "scaling", "batch", "startup", "lockstep", "zenoh", "loop")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short version of every benchmark")
    ap.add_argument("--only", nargs="+", choices=BENCHES, default=None,
                    help="run only these benchmarks")
    ap.add_argument("--json-out", metavar="FILE", default=None,
                    help="write the figures as JSON (default out/bench-<date>.json)")
    ap.add_argument("--markdown", action="store_true", help="also print the table as Markdown")
    a = ap.parse_args(argv)
    names = a.only or list(BENCHES)
    t_start = time.monotonic()
    print(f"# benchmarks {'(quick) ' if a.quick else ''}{', '.join(names)}; tree {git_state()}; "
          f"{os.cpu_count()} CPUs; load average {loadavg()}")
    figs, failed = run_benchmarks([(n, ["--quick"] if a.quick else []) for n in names])
    print(f"\n== all figures ({dt.datetime.now().isoformat(timespec='seconds')}, "
          f"{time.monotonic() - t_start:.0f} s, load average {loadavg()})")
    print_figures(figs)
    return finish(figs, failed, a.markdown, a.json_out, "bench",
                  {"quick": a.quick, "benches": names})


if __name__ == "__main__":
    sys.exit(main())
