"""JSBSim plant speed: physics steps per second and the real-time factor at 1 kHz physics.

    .venv/bin/python -m benchmarks.bench_jsbsim [--quick] [--seconds 20] [--rate 1000]
                                                [--repeat 3] [--airframes aerosonde jsbsim:c172p]

Each case builds an ``aerosonde.jsbsim_plant.JSBSimPlant`` (trim, autopilot design: not timed) and
flies ``--seconds`` of simulated time at ``--rate`` Hz physics through ``JSBSimPlant.step``, as
the simulator will: the lateral deflections change every 10 physics steps (a 100 Hz telemetry
period; a small sinusoid, so the command is re-sent to JSBSim each period), the longitudinal
autopilot runs at 100 Hz. Cases: calm air, and Dryden ``moderate`` turbulence with a 5 m/s
crosswind. Real-time factor = simulated s / wall s; the issue's target is >= 50 at 1 kHz for the
plant alone. Beside it: JSBSim's own ``FGFDMExec.run`` loop on the same aircraft (the floor the
Python plant adds to), and the factor from the process's CPU time (what the plant would reach on
an idle core: on a shared machine the wall-clock factor mostly measures the other processes).
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._common import Figure, header, load1, median, print_figures, spread  # noqa: E402

from aerosonde.jsbsim_plant import JSBSimPlant, PlantOptions  # noqa: E402

BENCH = "jsbsim"
TARGET = 50.0          # real-time factor at 1 kHz physics (issue 11)


def fly(pl: JSBSimPlant, steps: int) -> tuple[float, float]:
    """(wall s, CPU s) of ``steps`` plant steps, deflections changing every 10 steps."""
    step = pl.step
    w0, c0 = time.perf_counter(), time.process_time()
    k = 0
    while k < steps:
        a = 0.01 * math.sin(0.01 * k)
        r = 0.005 * math.cos(0.01 * k)
        for _ in range(10):
            step(a, r)
        k += 10
    return time.perf_counter() - w0, time.process_time() - c0


def raw(pl: JSBSimPlant, steps: int) -> float:
    """Wall s of ``steps`` bare ``FGFDMExec.run`` calls (no autopilot, no inputs)."""
    run = pl.fdm.run
    w0 = time.perf_counter()
    for _ in range(steps):
        run()
    return time.perf_counter() - w0


def run(args) -> list[Figure]:
    header("JSBSim plant: physics steps per second and real-time factor")
    repeat = args.repeat or (1 if args.quick else 3)
    seconds = args.seconds if args.seconds is not None else (5.0 if args.quick else 20.0)
    steps = int(round(seconds * args.rate))
    print(f"# {seconds:g} s simulated at {args.rate:g} Hz physics ({steps} steps) per case, "
          f"autopilot 100 Hz, {repeat} repetition(s)")
    figs: list[Figure] = []
    for name in args.airframes:
        for turb, wind in (("none", (0.0, 0.0)), ("moderate", (0.0, 5.0))):
            opts = PlantOptions(physics_rate_hz=args.rate, autopilot_rate_hz=100.0,
                                turbulence=turb, wind_ne_m_s=wind, seed=1)
            rtf, rtf_cpu, rtf_raw, loads = [], [], [], []
            for _ in range(repeat):
                pl = JSBSimPlant(name, opts)
                loads.append(load1())
                wall, cpu = fly(pl, steps)
                rtf.append(seconds / wall)
                rtf_cpu.append(seconds / cpu if cpu > 0 else float("nan"))
                if pl.crashed:
                    print(f"# warning: {name} crashed during the timed flight")
                rtf_raw.append(seconds / raw(pl, steps))      # controls frozen from here
            case = f"{name}, {turb}" + (", wind 0,5" if turb != "none" else "")
            m = median(rtf)
            print(f"  {case}: real-time factor {spread(rtf, '{:.1f}')} (steps/s "
                  f"{m * args.rate:.0f}); from CPU time {spread(rtf_cpu, '{:.1f}')}; bare "
                  f"FGFDMExec.run {spread(rtf_raw, '{:.1f}')}  (load {median(loads):.2f})",
                  flush=True)
            figs.append(Figure(
                BENCH, f"jsbsim plant {case} at {args.rate:g} Hz: real-time factor",
                round(m, 1), "x", f">= {TARGET:g}" if args.rate == 1000 else "",
                bool(m >= TARGET) if args.rate == 1000 else None, load=median(loads),
                note=f"{m * args.rate:.0f} steps/s; CPU-time factor {median(rtf_cpu):.1f}; "
                     f"bare run {median(rtf_raw):.1f}"))
    return figs


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="5 s per case, one repetition")
    ap.add_argument("--seconds", type=float, default=None,
                    help="simulated seconds per case (default 20)")
    ap.add_argument("--rate", type=float, default=1000.0, help="physics rate, Hz")
    ap.add_argument("--repeat", type=int, default=0, help="repetitions (default 3, quick 1)")
    ap.add_argument("--airframes", nargs="+", default=["aerosonde", "jsbsim:c172p"])
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    figs = run(args)
    print()
    print_figures(figs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
