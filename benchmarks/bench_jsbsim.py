"""JSBSim speed: the plant's real-time factor at 1 kHz physics, and the closed loop's.

    .venv/bin/python -m benchmarks.bench_jsbsim [--quick] [--seconds 20] [--rate 1000]
                                                [--repeat 3] [--airframes aerosonde jsbsim:c172p]
                                                [--loop-seconds 60] [--no-plant] [--no-loop]

Each case builds an ``aerosonde.jsbsim_plant.JSBSimPlant`` (trim, autopilot design: not timed) and
flies ``--seconds`` of simulated time at ``--rate`` Hz physics through ``JSBSimPlant.step``, as
the simulator will: the lateral deflections change every 10 physics steps (a 100 Hz telemetry
period; a small sinusoid, so the command is re-sent to JSBSim each period), the longitudinal
autopilot runs at 100 Hz. Cases: calm air, and Dryden ``moderate`` turbulence with a 5 m/s
crosswind. Real-time factor = simulated s / wall s; the issue's target is >= 50 at 1 kHz for the
plant alone.

Closed loop (issue 11's second target, >= 10x real time): ``python -m ftc_service --lockstep``
and ``python -m sim_bridge --lockstep --airframe NAME --turbulence moderate --wind 0,5`` (100 Hz
telemetry, 1 kHz physics) as two processes over loopback UDP, the service designing on the
airframe's trim linearisation (``--airframe NAME`` when the service takes it, else ``--config``
with the ``[model]`` of ``aerosonde.linearise.model_toml``: the same matrices). The factor is the
simulator's own (its exit summary: simulated s / wall s of its run loop, from sample 0 to the
last; the trim and the service's design are before it), with each process's CPU per sample.
Beside it: JSBSim's own ``FGFDMExec.run`` loop on the same aircraft (the floor the Python plant
adds to), and the factor from the process's CPU time (what the plant would reach on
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

import ftc_service  # noqa: E402,F401  (single-threaded BLAS before numpy is imported)

# isort: split

from aerosonde.jsbsim_plant import JSBSimPlant, PlantOptions  # noqa: E402
from benchmarks._common import Figure, bench_parser, header, load1, median, print_figures, spread  # noqa: E402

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


LOOP_TARGET = 10.0     # closed-loop real-time factor, lockstep 100 Hz (issue 11)


def _service_takes_airframe() -> bool:
    import subprocess
    out = subprocess.run([sys.executable, "-m", "ftc_service", "--help"], capture_output=True,
                         text=True, timeout=120).stdout
    return "--airframe" in out


def closed_loop(name: str, seconds: float, tmp: Path, airframe_flag: bool,
                rt_priority: int | None = None) -> dict:
    """One closed-loop lockstep flight of ``seconds`` on ``name``; the simulator's summary
    plus the service's CPU s. ``rt_priority``: both processes under ``chrt -f N`` (SCHED_FIFO,
    needs root: what the pair reaches when other processes do not take its cores)."""
    import json

    from harness import Proc, free_tcp_port, free_udp_port, processes, py
    svc_args = []
    sim_extra = []
    if name != "thesis":
        sim_extra = ["--airframe", name, "--turbulence", "moderate", "--wind", "0,5"]
        if airframe_flag:
            svc_args = ["--airframe", name]
        else:
            from aerosonde.airframe import resolve
            from aerosonde.linearise import linearise, model_toml
            cfgp = tmp / f"design-{name.replace(':', '_')}.toml"
            cfgp.write_text(model_toml(linearise(resolve(name))))
            svc_args = ["--config", str(cfgp)]
    udp = free_udp_port()
    zep = f"tcp/127.0.0.1:{free_tcp_port()}"
    sj = tmp / f"sim-{name.replace(':', '_')}.json"
    from benchmarks._common import proc_cpu_s
    pre = [] if rt_priority is None else ["chrt", "-f", str(rt_priority)]
    with processes(stop_timeout=10.0) as procs:
        svc = Proc(pre + py("-m", "ftc_service", "--mavlink", f"udpin:127.0.0.1:{udp}",
                            "--zenoh-listen", zep, "--lockstep", "--duration",
                            f"{seconds + 30:g}", "--log-level", "INFO", *svc_args),
                   tmp / "service.log")
        procs.append(svc)
        if not svc.wait_log("MAVLink udpin", 180):
            raise RuntimeError(f"service did not start: {svc.log()[-1500:]}")
        sim = Proc(pre + py("-m", "sim_bridge", "--mavlink", f"udpout:127.0.0.1:{udp}",
                            "--lockstep", "--rate", "100", "--duration", f"{seconds:g}",
                            "--seed", "1", "--log-level", "WARNING", "--summary-json", str(sj),
                            *sim_extra),
                   tmp / "sim.log")
        procs.append(sim)
        cpu0 = proc_cpu_s(svc.pid) or 0.0       # the service's start-up (imports, design)
        cpu_svc = None
        end = time.monotonic() + 60 + 10 * seconds
        while sim.poll() is None and time.monotonic() < end:
            c = proc_cpu_s(svc.pid)
            cpu_svc = None if c is None else c - cpu0
            time.sleep(0.05)
        if sim.poll() is None:
            raise RuntimeError("simulator did not finish in time")
        if sim.poll() != 0:
            raise RuntimeError(f"simulator failed: {sim.log()[-1500:]}")
    s = json.loads(sj.read_text())
    s["service_cpu_s"] = cpu_svc
    s["service_kernel"] = next((ln.split("INFO ftc_service.cli: ", 1)[-1] for ln in
                                svc.log().splitlines() if "core kernel" in ln), "?")
    return s


def run_loop(args) -> list[Figure]:
    import tempfile
    header("closed loop: ftc-sim + ftc-service, lockstep, 100 Hz telemetry")
    flag = _service_takes_airframe()
    print(f"# service designs with {'--airframe' if flag else '--config [model] (linearise)'}; "
          f"{args.loop_seconds:g} s simulated per case; moderate turbulence, wind 0,5 on JSBSim"
          + ("" if args.rt_priority is None else
             f"; both processes SCHED_FIFO {args.rt_priority}"))
    figs: list[Figure] = []
    for name in args.loop_airframes:
        with tempfile.TemporaryDirectory() as tmp:
            ld = load1()
            s = closed_loop(name, args.loop_seconds, Path(tmp), flag, args.rt_priority)
        n = max(s["samples_sent"], 1)
        svc_us = (1e6 * s["service_cpu_s"] / n) if s.get("service_cpu_s") else float("nan")
        print(f"  {name}: real-time factor {s['speedup']:.1f} ({s['sim_time_s']:g} s simulated "
              f"in {s['wall_time_s']:.2f} s); sim CPU {s['cpu_us_per_sample']:.0f} us/sample, "
              f"service CPU {svc_us:.0f} us/sample; commands "
              f"{s['commands']['hil']}, dropped {s['dropped']}  (load {ld:.2f}); service "
              f"{s['service_kernel']}", flush=True)
        target = name != "thesis"
        figs.append(Figure(
            BENCH, f"closed loop {name}, lockstep 100 Hz"
            + ("" if args.rt_priority is None else ", SCHED_FIFO") + ": real-time factor",
            round(s["speedup"], 1), "x", f">= {LOOP_TARGET:g}" if target else "",
            bool(s["speedup"] >= LOOP_TARGET) if target else None, load=ld,
            note=f"sim {s['cpu_us_per_sample']:.0f} us/sample CPU; service {svc_us:.0f} "
                 f"us/sample CPU"))
    return figs


def build_parser() -> argparse.ArgumentParser:
    ap = bench_parser(__doc__, "5 s per case, one repetition")
    ap.add_argument("--seconds", type=float, default=None,
                    help="simulated seconds per case (default 20)")
    ap.add_argument("--rate", type=float, default=1000.0, help="physics rate, Hz")
    ap.add_argument("--repeat", type=int, default=0, help="repetitions (default 3, quick 1)")
    ap.add_argument("--airframes", nargs="+", default=["aerosonde", "jsbsim:c172p"])
    ap.add_argument("--loop-seconds", type=float, default=None,
                    help="simulated seconds per closed-loop case (default 60, quick 20)")
    ap.add_argument("--loop-airframes", nargs="+", default=["aerosonde", "thesis"])
    ap.add_argument("--no-plant", action="store_true", help="skip the plant-alone cases")
    ap.add_argument("--rt-priority", type=int, default=None,
                    help="closed loop: run both processes under SCHED_FIFO N (chrt; root)")
    ap.add_argument("--no-loop", action="store_true", help="skip the closed-loop cases")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.loop_seconds is None:
        args.loop_seconds = 20.0 if args.quick else 60.0
    figs = [] if args.no_plant else run(args)
    if not args.no_loop:
        figs += run_loop(args)
    print()
    print_figures(figs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
