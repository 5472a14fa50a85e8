"""Batch campaign throughput: simulated run-seconds per wall-second through ``run_batch``.

    .venv/bin/python -m benchmarks.bench_batch [--quick] [--runs 1000] [--duration 10]
                                               [--rate 100] [--repeat 3] [--no-numpy]

``ftc_service.evaluation.scenario.run_batch(design, faults, duration)`` with ``--runs`` rows
(half of them with an abrupt aileron fault at 5 s, the others fault-free), ``--duration``
simulated seconds each at ``--rate`` Hz: plant (exact ZOH, noise, surfaces), the batch core
(observer, whitening, SPRT, isolation, MMST bank of 9 models, LQG) and the bookkeeping.
Throughput = runs x duration / wall time. Both sides fly the same plant work: the same
``scenario.vehicle`` plant and surfaces, the same noise draws in the same order (the compiled
side flies the static periods' exact ZOH map inside ``kernel.fly``, the reference through
``Vehicle.advance``, which takes the same one closed-form step for such rows). Measured in
the same run:

* **reference** (the floor, issue 13): the same plant and noise with a plain numpy observer +
  whitening + SPRT (the core's own stage functions, vectorised over the rows) and the nominal
  LQR on the observer's estimate -- no isolation, no bank, no bookkeeping. Target: the full
  detector and bank at >= 1x its throughput;
* **compiled** (the default): the compiled core, the static stretches of periods flown in one
  compiled call each (``scenario.static_periods``, ``kernel.fly``: the rows 128 at a time,
  ``scenario._ROW_CHUNK``, each chunk through the whole stretch with its state in buffers of
  its own, stepped by the same ``kernel.step``);
* **compiled, period by period** (``stretches=False``): one compiled core step per period, the
  plant and bookkeeping in numpy;
* **numpy reference core** (``--no-numpy`` skips it; one repetition): what the batch cost before
  the compiled kernel;
* ``--chunks 32 64``: the compiled path again with those row-chunk sizes (same bits).

Where the compiled path's time goes, stage by stage: ``python -m benchmarks.bench_batch_stages``.
"""
from __future__ import annotations

import argparse
import functools
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import ftc_service  # noqa: E402,F401  (single-threaded BLAS before numpy is imported)

# isort: split

import numpy as np  # noqa: E402

import config  # noqa: E402
from benchmarks._common import Figure, bench_main, bench_parser, header, load1, median, spread  # noqa: E402
from ftc_service.core import kernel_status, sprt, whitening  # noqa: E402
from ftc_service.core.design import design  # noqa: E402
from ftc_service.evaluation import scenario  # noqa: E402
from ftc_service.evaluation.scenario import fault_rows, run_batch, vehicle  # noqa: E402

BENCH = "batch"
TARGET = 2e4              # issue 5
REF_RATIO_TARGET = 1.0    # issue 13: >= 1x the plain numpy observer + SPRT


def batch_rows(runs: int):
    spec = config.parse_fault_spec("aileron:abrupt@5:magnitude=0.3")
    return fault_rows([spec if i % 2 else None for i in range(runs)])


def reference_batch(d, faults, duration_s: float, seed: int = 1) -> np.ndarray:
    """The floor: ``run_batch``'s plant and noise stream with a plain numpy FDI (observer
    residual, whitening, SPRT: the core's stage functions) and u = -K xhat (nominal LQR).
    Returns the alarms per row (so nothing is optimised away)."""
    cfg, model = d.cfg, d.model
    T = model.T_s
    B = faults.actuator.shape[0]
    veh = vehicle(d, faults)
    ne = veh.plant.E.shape[1]
    rng = np.random.default_rng(seed)
    std_v = np.asarray(cfg.sensor_noise.std, float)
    std_d = np.sqrt(cfg.disturbance.psd / T)
    lim = model.limit_rad
    K = d.bank[0].K
    C, W, L, Ad, Bd = model.C, d.obs.W, d.obs.L, model.A_d, model.B_d
    s_hat, P = whitening.init(d.whitening, B)
    st = sprt.init(B, d.p, d.sprt.n_shifts)
    xhat = None
    alarms = np.zeros(B, int)
    for k in range(int(round(duration_s / T))):
        y = veh.output() + rng.standard_normal((B, model.m)) * std_v
        if xhat is None:
            xhat = y @ d.C_pinv.T
        innov = y - xhat @ C.T
        r = innov @ W.T
        eta, s_hat, P, _ = whitening.update(d.whitening, s_hat, P, r)
        st, alarm, _, _ = sprt.update(d.sprt, st, eta)
        alarms += alarm.any(axis=1)
        u = np.clip(-(xhat @ K.T), -lim, lim)
        xhat = xhat @ Ad.T + u @ Bd.T + innov @ L.T
        veh.advance(k, u, rng.standard_normal((B, ne)) * std_d)
    return alarms


def timed(fn) -> tuple[float, float]:
    """(wall, process CPU) seconds of ``fn()``."""
    c0 = time.process_time()
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0, time.process_time() - c0


def _chunked(rows: int, d, fr, duration_s: float, i: int):
    """``run_batch`` with ``scenario._ROW_CHUNK`` = ``rows`` (restored after)."""
    orig = scenario._ROW_CHUNK
    scenario._ROW_CHUNK = rows
    try:
        return run_batch(d, fr, duration_s, seed=1 + i)
    finally:
        scenario._ROW_CHUNK = orig


def run(args) -> list[Figure]:
    header("batch campaign throughput through ftc_service.evaluation.scenario.run_batch")
    repeat = args.repeat or (1 if args.quick else 3)
    d = design(config.load(), args.rate)
    sim_s = args.runs * args.duration
    fr = batch_rows(args.runs)
    st = kernel_status()
    print(f"# {args.runs} runs x {args.duration:g} s at {args.rate:g} Hz (half with an abrupt "
          f"aileron fault at 5 s), {len(d.bank)} models, {repeat} repetition(s); {st.line}")
    paths = {
        "reference: plain numpy observer + SPRT": lambda i: reference_batch(
            d, fr, args.duration, seed=1 + i),
        "compiled core, static stretches in one call": lambda i: run_batch(
            d, fr, args.duration, seed=1 + i),
        "compiled core, period by period": lambda i: run_batch(
            d, fr, args.duration, seed=1 + i, stretches=False),
    }
    for bc in args.chunks:           # the same compiled path at other row-chunk sizes
        paths[f"compiled core, chunks of {bc} rows"] = functools.partial(
            _chunked, bc, d, fr, args.duration)
    scenario._flight_kernel()        # loaded (from numba's cache) before any timing
    run_batch(d, batch_rows(2), 0.1)
    walls: dict[str, list[float]] = {k: [] for k in paths}
    cpus: dict[str, list[float]] = {k: [] for k in paths}
    loads = []
    for i in range(repeat):          # interleaved, so load changes hit every path alike
        for name, fn in paths.items():
            loads.append(load1())
            w, c = timed(lambda fn=fn, i=i: fn(i))
            walls[name].append(w)
            cpus[name].append(c)
            print(f"  {name:<46} run {i + 1}: {w:7.2f} s wall ({c:6.2f} s CPU), "
                  f"{sim_s / w:9.4g} run-s per wall-s  (load {loads[-1]:.2f})", flush=True)
    np_wall = None
    if args.numpy:
        orig = scenario.Core
        # swapped for this run, restored below
        scenario.Core = functools.partial(orig, backend="numpy")  # type: ignore[misc,assignment]
        try:
            loads.append(load1())
            np_wall, np_cpu = timed(lambda: run_batch(d, fr, args.duration, seed=1))
        finally:
            scenario.Core = orig        # type: ignore[misc]
        print(f"  {'numpy reference core (before the kernel)':<46} run 1: {np_wall:7.2f} s "
              f"wall ({np_cpu:6.2f} s CPU), {sim_s / np_wall:9.4g} run-s per wall-s  "
              f"(load {loads[-1]:.2f})")
    thr = {k: sim_s / median(v) for k, v in walls.items()}
    cthr = {k: sim_s / median(v) for k, v in cpus.items()}
    ref = thr["reference: plain numpy observer + SPRT"]
    fast = thr["compiled core, static stretches in one call"]
    per = thr["compiled core, period by period"]
    cref = cthr["reference: plain numpy observer + SPRT"]
    for k, v in walls.items():
        print(f"# {k}: {spread([sim_s / w for w in v], '{:.4g}')} run-s per wall-s, "
              f"{thr[k] / ref:.2f}x the reference; per CPU-s {cthr[k]:.4g}, "
              f"{cthr[k] / cref:.2f}x the reference")
    if np_wall is not None:
        print(f"# numpy reference core: {sim_s / np_wall:.4g} run-s per wall-s, "
              f"{sim_s / np_wall / ref:.2f}x the reference; compiled / numpy core: "
              f"{fast * np_wall / sim_s:.1f}x")
    figs = [
        Figure(BENCH, f"batch {args.runs} x {args.duration:g} s at {args.rate:g} Hz: throughput",
               round(fast), "run-s/s", f">= {TARGET:.0e}", bool(fast >= TARGET),
               load=median(loads),
               note=f"compiled core + static stretches; "
                    f"{median(walls['compiled core, static stretches in one call']):.2f} s wall"),
        Figure(BENCH, "batch: ratio to the plain numpy observer + SPRT (same run)",
               round(fast / ref, 2), "x", f">= {REF_RATIO_TARGET:g}x",
               bool(fast / ref >= REF_RATIO_TARGET), load=median(loads),
               note=f"reference {ref:.4g} run-s/s; in CPU time "
                    f"{cthr['compiled core, static stretches in one call'] / cref:.2f}x"),
        Figure(BENCH, "batch: compiled core period by period, ratio to the reference",
               round(per / ref, 2), "x", note=f"{per:.4g} run-s/s"),
    ]
    if np_wall is not None:
        figs.append(Figure(BENCH, "batch: numpy core (before), ratio to the reference",
                           round(sim_s / np_wall / ref, 2), "x",
                           note=f"{sim_s / np_wall:.4g} run-s/s, one run"))
    return figs


def build_parser() -> argparse.ArgumentParser:
    ap = bench_parser(__doc__, "one repetition")
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--repeat", type=int, default=0, help="repetitions (default 3, quick 1)")
    ap.add_argument("--chunks", type=int, nargs="*", default=[], metavar="ROWS",
                    help="also time the compiled path with these row-chunk sizes "
                         "(scenario._ROW_CHUNK; the default path uses its own)")
    ap.add_argument("--no-numpy", dest="numpy", action="store_false",
                    help="skip the (slow) run with the numpy reference core")
    return ap


def main(argv: list[str] | None = None) -> int:
    return bench_main(build_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
