"""Batch campaign throughput: simulated run-seconds per wall-second through ``run_batch``.

    .venv/bin/python -m benchmarks.bench_batch [--quick] [--runs 1000] [--duration 10]
                                               [--rate 100] [--repeat 3]

``ftc_service.evaluation.scenario.run_batch(design, faults, duration)`` with ``--runs`` rows (half of
them with an abrupt aileron fault at 5 s, the others fault-free), ``--duration`` simulated
seconds each at ``--rate`` Hz: plant (exact ZOH, noise, surfaces), the batch core (observer,
whitening, SPRT, isolation, MMST bank, LQG) and the bookkeeping, one ``Core.step`` per sample
for all rows at once. Throughput = runs x duration / wall time; target (issue 5) about 2e4
run-s per wall-s, i.e. the 1000 x 10 s batch in about 0.5 s.

Where the time goes: a second pass times ``Core.step`` inside the same batch (a wrapper on the
class method), so the share of the core and of the rest (plant, noise, bookkeeping) is printed.
"""
from __future__ import annotations

import argparse
import functools
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._common import Figure, header, load1, median, print_figures, spread  # noqa: E402

import config  # noqa: E402
from ftc_service.core import Core  # noqa: E402
from ftc_service.core.design import design  # noqa: E402
from ftc_service.evaluation.scenario import fault_rows, run_batch  # noqa: E402

BENCH = "batch"
TARGET = 2e4


def batch_rows(runs: int):
    spec = config.parse_fault_spec("aileron:abrupt@5:magnitude=0.3")
    return fault_rows([spec if i % 2 else None for i in range(runs)])


def timed_batch(d, runs: int, duration: float, seed: int = 1) -> float:
    fr = batch_rows(runs)
    t0 = time.perf_counter()
    run_batch(d, fr, duration, seed=seed)
    return time.perf_counter() - t0


def core_share(d, runs: int, duration: float) -> tuple[float, float, int]:
    """(wall of the batch, wall inside Core.step, steps) with a timing wrapper on Core.step."""
    spent = [0.0, 0]
    orig = Core.step

    @functools.wraps(orig)
    def step(self, *a, **k):
        t0 = time.perf_counter()
        try:
            return orig(self, *a, **k)
        finally:
            spent[0] += time.perf_counter() - t0
            spent[1] += 1
    Core.step = step
    try:
        wall = timed_batch(d, runs, duration)
    finally:
        Core.step = orig
    return wall, spent[0], spent[1]


def run(args) -> list[Figure]:
    header("batch campaign throughput through ftc_service.evaluation.scenario.run_batch")
    repeat = args.repeat or (1 if args.quick else 3)
    d = design(config.load(), args.rate)
    sim_s = args.runs * args.duration
    print(f"# {args.runs} runs x {args.duration:g} s at {args.rate:g} Hz (half with an abrupt "
          f"aileron fault at 5 s), {len(d.bank)} models, {repeat} repetition(s)")
    walls, loads = [], []
    for i in range(repeat):
        loads.append(load1())
        w = timed_batch(d, args.runs, args.duration, seed=1 + i)
        walls.append(w)
        print(f"  run {i + 1}: {w:.2f} s wall, {sim_s / w:.4g} run-s per wall-s  "
              f"(load {loads[-1]:.2f})", flush=True)
    wall = median(walls)
    thr = sim_s / wall
    print(f"# throughput {spread([sim_s / w for w in walls], '{:.4g}')} run-s per wall-s; "
          f"target {TARGET:.0e}: ratio {thr / TARGET:.3f}; the batch takes {wall:.2f} s "
          f"(target {sim_s / TARGET:.2f} s)")
    w2, in_core, steps = core_share(d, args.runs, args.duration)
    print(f"# where the time goes (a second, wrapped pass: {w2:.2f} s): Core.step "
          f"{in_core:.2f} s ({100 * in_core / w2:.0f} %, {1e3 * in_core / steps:.2f} ms per "
          f"batch step of {args.runs} rows = {1e6 * in_core / steps / args.runs:.2f} us per "
          f"row-step), plant + noise + bookkeeping {w2 - in_core:.2f} s "
          f"({100 * (w2 - in_core) / w2:.0f} %)")
    return [
        Figure(BENCH, f"batch {args.runs} x {args.duration:g} s at {args.rate:g} Hz: throughput",
               round(thr), "run-s/s", f">= {TARGET:.0e}", bool(thr >= TARGET),
               load=median(loads), note=f"{wall:.2f} s wall; ratio {thr / TARGET:.3f}"),
        Figure(BENCH, "batch: share of Core.step in the batch wall time",
               round(100 * in_core / w2), "%",
               note=f"{1e6 * in_core / steps / args.runs:.2f} us per row-step"),
    ]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one repetition")
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--repeat", type=int, default=0, help="repetitions (default 3, quick 1)")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    figs = run(args)
    print()
    print_figures(figs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
