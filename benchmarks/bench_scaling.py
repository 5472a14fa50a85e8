"""Scaling of the per-tick cost: against the bank size and against the number of vehicles.

    .venv/bin/python -m benchmarks.bench_scaling [--quick] [--vehicles 1 10 50] [--repeat 3]

* **Bank size** -- configurations with subsets of ``mmst.models`` (``config.load(overrides=
  {"mmst": {"models": [...]}})``: 1, 3, 5, 7 and 9 models, nominal first), designed at 100 Hz;
  ``Core(design, 1).step`` replaying a closed-loop no-fault flight flown with that design.
* **Vehicles per process** -- ``Core(design, B).step`` with B = 1, 10, 50 rows at 100 Hz, one
  row per vehicle, replaying B closed-loop flights (``run_batch`` with B rows): all rows
  fault-free, and every other row (row 0 included) with an abrupt aileron fault at 2 s (the
  fault-path stages then run every tick). Target (issue 5): p99 <= 2 ms at 50 vehicles.

  The service process today serves ONE vehicle (``Service`` builds ``Core(d, batch=1)``; one
  MAVLink link, one Zenoh key prefix). This figure is of the batch core a multi-vehicle service
  would step once per tick for all its vehicles; the per-vehicle MAVLink decode/encode (see
  bench_tick: the pymavlink floor, per vehicle) and the I/O shell would come on top.

Wall time (preemption included) and thread CPU time (compute only) per tick; median over
``--repeat`` repetitions.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import ftc_service  # noqa: E402,F401  (single-threaded BLAS before numpy is imported)

# isort: split

import numpy as np  # noqa: E402

import config  # noqa: E402
from benchmarks._common import Figure, bench_main, bench_parser, header, load1, median, pct, spread  # noqa: E402
from benchmarks.bench_tick import _RecordY, time_core  # noqa: E402
from ftc_service.core.design import design  # noqa: E402
from ftc_service.evaluation.scenario import fault_rows, run_batch  # noqa: E402

BENCH = "scaling"
ORDER = ["nominal", "aileron_bias", "rudder_bias", "aileron_drift", "rudder_drift",
         "aileron_pulse", "rudder_pulse", "aileron_stuck", "rudder_stuck"]
TARGET_US = 2000.0


def flights(d, B: int, seconds: float, faulted_half: bool, seed: int = 5) -> np.ndarray:
    spec = config.parse_fault_spec("aileron:abrupt@2:magnitude=0.3")
    rows = [spec if (faulted_half and i % 2 == 0) else None for i in range(B)]
    rec = _RecordY()
    run_batch(d, fault_rows(rows), seconds, seed=seed, monitors=[rec])
    return np.stack(rec.ys)                       # (steps, B, 5)


def measure(d, ys, repeat: int, fault_only: bool = False) -> dict:
    w50, w99, c50, c99 = [], [], [], []
    for _ in range(repeat):
        w, c = time_core(d, ys, batch=ys.shape[1], fault_only=fault_only)
        w50.append(pct(w, 50))
        w99.append(pct(w, 99))
        c50.append(pct(c, 50))
        c99.append(pct(c, 99))
    return {"w50": w50, "w99": w99, "c50": c50, "c99": c99}


HEAD = (f"{'':<34} {'wall_p50_us':>16} {'wall_p99_us':>16} {'cpu_p50_us':>16} "
        f"{'cpu_p99_us':>16}  load")


def line(label: str, m: dict) -> str:
    return (f"{label:<34} {spread(m['w50']):>16} {spread(m['w99']):>16} {spread(m['c50']):>16} "
            f"{spread(m['c99']):>16}  {load1():.2f}")


def run(args) -> list[Figure]:
    figs: list[Figure] = []
    repeat = args.repeat or (2 if args.quick else 3)
    seconds = 4.0 if args.quick else 10.0
    rate = args.rate
    header("scaling of the per-tick cost: bank size, and vehicles per process (batch core)")
    print(f"# {rate:g} Hz designs, {seconds:g} s flights ({int(seconds * rate)} ticks), "
          f"{repeat} repetitions; median (min-max)")
    print("# bank size: Core(design, 1).step, no-fault flight")
    print(HEAD)
    base = None
    for nm in args.models:
        names = ORDER[:nm]
        cfg = config.load(overrides={"mmst": {"models": names}})
        d = design(cfg, rate)
        nstate = int(sum(b.na for b in d.bank))
        ys = flights(d, 1, seconds, False)
        m = measure(d, ys, repeat)
        print(line(f"{nm} models (bank state {nstate})", m), flush=True)
        c50 = median(m["c50"])
        base = base or c50
        figs.append(Figure(BENCH, f"core tick, {nm} MMST models: p50 / p99 (wall)",
                           f"{median(m['w50']):.0f} / {median(m['w99']):.0f}", "us",
                           note=f"CPU p50 {c50:.0f} us, {c50 / base:.2f}x of 1 model"))

    print("# vehicles per process: Core(design, B).step, one row per vehicle (the service "
          "today serves one vehicle: this is the batch core a multi-vehicle service would step)")
    print(HEAD)
    d = design(config.load(), rate)
    b1 = None
    for B in args.vehicles:
        for half in (False, True):
            ys = flights(d, B, seconds, half)
            m = measure(d, ys, repeat)
            label = f"{B} vehicles" + (", every other one faulted" if half else ", no fault")
            print(line(label, m), flush=True)
            w99, c99 = median(m["w99"]), median(m["c99"])
            c50 = median(m["c50"])
            if not half and b1 is None:
                b1, B1 = c50, B
            is_t = B == 50
            figs.append(Figure(
                BENCH, f"batch core tick, {B} vehicles"
                       f"{', every other one faulted' if half else ', no fault'}: p99",
                round(w99), "us", "<= 2000 us" if is_t else "",
                bool(w99 <= TARGET_US) if is_t else None,
                note=f"p50 {median(m['w50']):.0f} us; CPU p99 {c99:.0f} us; "
                     f"{c50 / B:.0f} us CPU per vehicle"
                     + (f" ({c50 / b1:.1f}x the {B1}-vehicle tick)" if b1 else "")))
    return figs


def build_parser() -> argparse.ArgumentParser:
    ap = bench_parser(__doc__, "4 s flights, 2 repetitions")
    ap.add_argument("--vehicles", type=int, nargs="+", default=[1, 10, 50])
    ap.add_argument("--models", type=int, nargs="+", default=[1, 3, 5, 7, 9],
                    help="bank sizes (first N of: " + ", ".join(ORDER) + ")")
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--repeat", type=int, default=0, help="repetitions (default 3, quick 2)")
    return ap


def main(argv: list[str] | None = None) -> int:
    return bench_main(build_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
