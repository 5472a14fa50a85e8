"""Service process CPU per tick at 1 kHz lockstep, beside a bare pymavlink responder's (issue 13:
<= 2x the responder's).

    .venv/bin/python -m benchmarks.bench_lockstep [--quick] [--seconds 20] [--rate 1000]
                                                  [--repeat 3] [--fault SPEC]

``ftc-sim --lockstep --rate RATE`` (the thesis plant, noise on, ``--fault`` optional) flies
``--seconds`` of simulated time against, in turn (interleaved, ``--repeat`` rounds):

* **ftc-service --lockstep** (default configuration, rate given in a small ``--config`` so the
  design is made before the flight, and ``FTC_KERNEL=numba`` so the compiled kernel is loaded
  at start-up rather than beside the first ticks): the window measured starts once its log says
  the kernel is loaded and the design ready, so start-up work is not counted;
* **the floor: benchmarks._responder** (pymavlink decode of every datagram + encode of the
  answer, a blocking socket, no maths, no asyncio, no Zenoh).

Figure: CPU time (utime + stime of every thread, /proc) of each process over the flight divided
by the samples the simulator sent (its ``--summary-json``), and their ratio; the simulator's own
CPU per sample and the real-time factor are printed beside. Lockstep makes the pair serial (one
UDP round trip per sample), so the CPU per tick does not depend on preemption by other processes
the way wall time does (cache pollution by them still counts).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._common import (  # noqa: E402
    Figure,
    bench_main,
    bench_parser,
    header,
    load1,
    median,
    proc_cpu_s,
    spread,
)
from harness import Proc, free_tcp_port, free_udp_port, processes, py  # noqa: E402

BENCH = "lockstep"
TARGET_X = 2.0


def one_flight(tmp: Path, rate: float, seconds: float, responder: bool,
               fault: str | None, tag: str) -> dict:
    """One lockstep flight; the simulator's summary plus ``cpu_s`` of the answering process."""
    udp = free_udp_port()
    summary = tmp / f"sim-{tag}.json"
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["FTC_KERNEL"] = "numba"
    cfg = tmp / "rate.toml"
    cfg.write_text(f"[service]\nrate_hz = {rate:g}\n")
    with processes(stop_timeout=10.0) as procs:
        if responder:
            ans = Proc(py("-m", "benchmarks._responder", "--port", str(udp)), tmp / f"{tag}.log")
            ready: tuple[str, ...] = ("ready",)
        else:
            ans = Proc(py("-m", "ftc_service", "--mavlink", f"udpin:127.0.0.1:{udp}",
                          "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}", "--lockstep",
                          "--config", str(cfg), "--log-level", "INFO"),
                       tmp / f"{tag}.log", env=env)
            ready = ("core kernel:", "design ready", "MAVLink udpin")
        procs.append(ans)
        for text in ready:
            if not ans.wait_log(text, 240):
                raise RuntimeError(f"{tag}: no {text!r} in its log: {ans.log()[-1500:]}")
        time.sleep(0.3)                     # the last start-up work (threads) settles
        sim_args = ["--mavlink", f"udpout:127.0.0.1:{udp}", "--lockstep", "--rate", f"{rate:g}",
                    "--duration", f"{seconds:g}", "--seed", "1", "--log-level", "WARNING",
                    "--summary-json", str(summary)]
        if fault:
            sim_args += ["--fault", fault]
        cpu0 = proc_cpu_s(ans.pid) or 0.0
        sim = Proc(py("-m", "sim_bridge", *sim_args), tmp / f"sim-{tag}.log")
        procs.append(sim)
        cpu = None
        end = time.monotonic() + 120 + 20 * seconds
        while sim.poll() is None and time.monotonic() < end:
            c = proc_cpu_s(ans.pid)
            cpu = None if c is None else c - cpu0
            time.sleep(0.05)
        if sim.poll() is None:
            raise RuntimeError(f"{tag}: the simulator did not finish in time")
        if sim.poll() != 0:
            raise RuntimeError(f"{tag}: the simulator failed: {sim.log()[-1500:]}")
    s = json.loads(summary.read_text())
    s["cpu_s"] = cpu
    return s


def run(args) -> list[Figure]:
    header(f"service CPU per tick, {args.rate:g} Hz lockstep, beside a bare pymavlink responder")
    seconds = args.seconds or (5.0 if args.quick else 20.0)
    repeat = args.repeat or (1 if args.quick else 3)
    print(f"# ftc-sim --lockstep --rate {args.rate:g}, {seconds:g} s simulated per flight"
          + (f", --fault {args.fault}" if args.fault else "") + f"; {repeat} interleaved rounds; "
          "CPU = utime + stime of the answering process over the flight / samples sent")
    per: dict[str, list[float]] = {"service": [], "responder": [], "ratio": [], "sim": [],
                                   "rtf_service": [], "rtf_responder": []}
    loads = []
    with tempfile.TemporaryDirectory(prefix="ftc-bench-lockstep-") as tmpd:
        tmp = Path(tmpd)
        for i in range(repeat):
            got = {}
            for who in ("responder", "service"):
                ld = load1()
                s = one_flight(tmp, args.rate, seconds, who == "responder", args.fault,
                               f"{who}-{i}")
                n = max(int(s["samples_sent"]), 1)
                us = 1e6 * s["cpu_s"] / n if s.get("cpu_s") else float("nan")
                got[who] = us
                per[who].append(us)
                per["rtf_" + who].append(float(s["speedup"]))
                if who == "service":
                    per["sim"].append(float(s["cpu_us_per_sample"]))
                loads.append(ld)
                print(f"  round {i + 1} {who:<9}: {us:6.1f} us CPU per tick ({n} samples, "
                      f"real-time factor {s['speedup']:.1f}, simulator "
                      f"{s['cpu_us_per_sample']:.0f} us/sample)  (load {ld:.2f})", flush=True)
            per["ratio"].append(got["service"] / got["responder"])
    svc, flo, ratio = (median(per[k]) for k in ("service", "responder", "ratio"))
    print(f"# service {spread(per['service'], '{:.1f}')} us/tick, responder "
          f"{spread(per['responder'], '{:.1f}')} us/tick, ratio {spread(per['ratio'], '{:.2f}')}")
    ld = median(loads)
    return [
        Figure(BENCH, f"service CPU per tick, {args.rate:g} Hz lockstep", round(svc, 1), "us",
               load=ld, note=f"floor: bare pymavlink responder {flo:.1f} us/tick; simulator "
                             f"{median(per['sim']):.0f} us/sample"),
        Figure(BENCH, f"service / responder CPU per tick, {args.rate:g} Hz lockstep",
               round(ratio, 2), "x", f"<= {TARGET_X:g}x", bool(ratio <= TARGET_X), load=ld,
               note=f"median of {repeat} interleaved rounds; real-time factor service "
                    f"{median(per['rtf_service']):.1f}, responder "
                    f"{median(per['rtf_responder']):.1f}"),
    ]


def build_parser() -> argparse.ArgumentParser:
    ap = bench_parser(__doc__, "5 s flights, one round")
    ap.add_argument("--seconds", type=float, default=0.0,
                    help="simulated seconds per flight (default 20, quick 5)")
    ap.add_argument("--rate", type=float, default=1000.0, help="telemetry rate, Hz")
    ap.add_argument("--repeat", type=int, default=0, help="rounds (default 3, quick 1)")
    ap.add_argument("--fault", default=None, help="a --fault SPEC for the simulator")
    return ap


def main(argv=None) -> int:
    return bench_main(build_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
