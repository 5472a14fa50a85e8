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
import traceback
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._common import Figure, git_state, loadavg, print_figures, write_json  # noqa: E402

BENCHES = ("tick", "scaling", "batch", "startup", "lockstep", "zenoh", "loop")


def _module(name: str):
    import importlib
    return importlib.import_module(f"benchmarks.bench_{name}")


def markdown(figs: list[Figure]) -> str:
    out = ["| figure | value | target | met? | load (1 min) | note |",
           "|---|---|---|---|---|---|"]
    for f in figs:
        v = f"{f.value:.4g}" if isinstance(f.value, float) else str(f.value)
        verdict = "" if f.met is None else ("**met**" if f.met else "**missed**")
        out.append(f"| {f.name} | {v} {f.unit} | {f.target} | {verdict} | {f.load:.2f} | "
                   f"{f.note} |")
    return "\n".join(out)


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
    figs: list[Figure] = []
    failed: list[str] = []
    for name in names:
        mod = _module(name)
        args = mod.build_parser().parse_args(["--quick"] if a.quick else [])
        t0 = time.monotonic()
        try:
            figs += mod.run(args)
        except Exception:          # one broken benchmark must not hide the others' figures
            failed.append(name)
            traceback.print_exc()
        print(f"# {name}: {time.monotonic() - t0:.0f} s", flush=True)
    print(f"\n== all figures ({dt.datetime.now().isoformat(timespec='seconds')}, "
          f"{time.monotonic() - t_start:.0f} s, load average {loadavg()})")
    print_figures(figs)
    missed = [f for f in figs if f.met is False]
    print(f"# targets: {sum(f.met is True for f in figs)} met, {len(missed)} missed"
          + (": " + "; ".join(f.name for f in missed) if missed else ""))
    if failed:
        print(f"# FAILED benchmarks: {', '.join(failed)}")
    if a.markdown:
        print()
        print(markdown(figs))
    path = a.json_out or str(Path(__file__).resolve().parents[1] / "out" /
                             f"bench-{dt.datetime.now():%Y%m%d-%H%M%S}.json")
    write_json(path, figs, {"quick": a.quick, "benches": names, "failed": failed})
    print(f"# figures written to {path}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
