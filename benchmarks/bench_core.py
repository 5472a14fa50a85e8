"""Benchmark of the numerical core (issue 2 targets). Run: .venv/bin/python benchmarks/bench_core.py

Prints the per-tick cost of the core at batch 1 (p50 / p99, microseconds) and the batch
throughput of the offline evaluator (simulated run-seconds per wall-second) for 1000 runs x 10 s
at 100 Hz including plant, SPRT and the MMST bank, with the ratio to the target (0.5 s).
"""
from __future__ import annotations

import argparse
import time

import ftc_service  # noqa: F401  (sets single-threaded BLAS before numpy loads)

# isort: split
import numpy as np

import config
from ftc_service.core import Core
from ftc_service.core.design import design
from ftc_service.evaluation.scenario import fault_rows, run_batch


def tick_cost(d, n: int = 5000) -> tuple[float, float]:
    core = Core(d, 1)
    rng = np.random.default_rng(0)
    std = np.asarray(d.cfg.sensor_noise.std)
    times = np.empty(n)
    for k in range(n):
        y = rng.standard_normal((1, 5)) * std
        t0 = time.perf_counter_ns()
        core.step(y)
        times[k] = (time.perf_counter_ns() - t0) / 1e3
    return float(np.percentile(times, 50)), float(np.percentile(times, 99))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=100.0)
    args = ap.parse_args()
    d = design(config.load(), args.rate)
    p50, p99 = tick_cost(d)
    print(f"core tick, batch 1, {args.rate:g} Hz design, {len(d.bank)} models: "
          f"p50 {p50:.0f} us, p99 {p99:.0f} us  (1 kHz budget 1000 us: p99 ratio {p99 / 1000:.2f})")
    spec = config.parse_fault_spec("aileron:abrupt@5:magnitude=0.3")
    fr = fault_rows([spec if i % 2 else None for i in range(args.runs)])
    t0 = time.perf_counter()
    run_batch(d, fr, args.duration, seed=1)
    wall = time.perf_counter() - t0
    sim_s = args.runs * args.duration
    print(f"batch {args.runs} runs x {args.duration:g} s at {args.rate:g} Hz (half with a fault): "
          f"{wall:.2f} s wall, {sim_s / wall:.3g} run-s per wall-s "
          f"(target 2e4: ratio {sim_s / wall / 2e4:.3f})")


if __name__ == "__main__":
    main()
