"""Start-up of ``ftc-service``: from the process start to its first command, and to the first
command the core computed (issue 13: <= 2 s with a warm kernel cache).

    .venv/bin/python -m benchmarks.bench_startup [--quick] [--repeat 5] [--rate 100] [--cold]

A minimal vehicle in this process sends the simulator's telemetry (ATTITUDE + AOA_SSA in one
datagram, real time at ``--rate``, from the moment the service is started) to ``ftc-service
--mavlink udpin:127.0.0.1:PORT`` (default configuration: rate taken from the telemetry, the first
samples answered with neutral commands while the design runs) and timestamps every
HIL_ACTUATOR_CONTROLS that comes back. Figures per start: the first command (any), the first
command with a non-zero surface (the core's: the neutral ones are exact zeros; the telemetry
carries a little noise) and the service's CPU time then (utime + stime of every thread: on a
shared machine the wall time is mostly waiting for a core), and the moment its log says which
implementation the core runs (the kernel loads in a thread beside the start-up; the first core
waits for it). Compared in the same run:

* **compiled kernel, warm cache** (the default; the cache written by ``scripts/setup.sh``);
* **numpy reference** (``FTC_KERNEL=numpy``: numba not even imported);
* **floor: a bare pymavlink responder** (``benchmarks._responder``: Python, pymavlink and a
  socket, no maths) -- start to its first answer, what any Python MAVLink process pays here;
* **compiled kernel, cold cache** (``--cold``: an empty ``NUMBA_CACHE_DIR``, so the kernel
  compiles once, about a minute of CPU, while the numpy reference flies).
"""
from __future__ import annotations

import argparse
import os
import socket
import sys
import tempfile
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import ftc_service  # noqa: E402,F401  (single-threaded BLAS before numpy is imported)

# isort: split

import numpy as np  # noqa: E402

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
from harness import Proc, free_tcp_port, free_udp_port, py  # noqa: E402

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

BENCH = "startup"
TARGET_S = 2.0


def one_start(rate: float, env: dict, log_path: Path, timeout_s: float = 180.0,
              responder: bool = False) -> dict:
    """One start: seconds from the process start to the first command (``any``), to the first
    core command (``core``), to the kernel log line (``kernel``: the service goes on with
    telemetry until it has logged which implementation its core runs); the process's CPU
    seconds (every thread, /proc) when the first core command arrived (``cpu``); the kernel log
    line (``line``)."""
    port, zport = free_udp_port(), free_tcp_port()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    codec = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    parser = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    parser.robust_parsing = True
    rng = np.random.default_rng(0)
    period = 1.0 / rate
    out: dict = {"any": None, "core": None, "kernel": None, "cpu": None, "line": ""}
    t0 = time.monotonic()
    argv = (py("-m", "benchmarks._responder", "--port", str(port)) if responder else
            py("-m", "ftc_service", "--mavlink", f"udpin:127.0.0.1:{port}",
               "--zenoh-listen", f"tcp/127.0.0.1:{zport}", "--log-level", "INFO"))
    child = Proc(argv, log_path, env=env)

    def done() -> bool:
        if responder:
            return out["any"] is not None
        return out["core"] is not None and out["kernel"] is not None

    try:
        k = 0
        while not done() and time.monotonic() - t0 < timeout_s:
            if child.poll() is not None:
                break
            if not responder and k % 5 == 0 and out["kernel"] is None \
                    and "core kernel:" in child.log():
                out["kernel"] = time.monotonic() - t0
            y = rng.standard_normal(5) * 1e-3
            t = k * period
            att = mavlink2.MAVLink_attitude_message(int(round(t * 1e3)), y[3], 0.0, y[4], y[1],
                                                    0.0, y[2])
            ssa = mavlink2.MAVLink_aoa_ssa_message(int(round(k * 1e6 / rate)), 0.0,
                                                   float(np.degrees(y[0])))
            gram = att.pack(codec)
            codec.seq = (codec.seq + 1) % 256
            gram += ssa.pack(codec)
            codec.seq = (codec.seq + 1) % 256
            try:
                sock.sendto(gram, ("127.0.0.1", port))
            except OSError:
                pass                          # not bound yet
            k += 1
            deadline = t0 + k * period
            while True:
                try:
                    data = sock.recv(65536)
                except (BlockingIOError, ConnectionRefusedError):
                    data = None
                if data:
                    now = time.monotonic() - t0
                    for msg in parser.parse_buffer(data) or []:
                        if msg.get_type() != "HIL_ACTUATOR_CONTROLS":
                            continue
                        if out["any"] is None:
                            out["any"] = now
                            if responder:
                                out["cpu"] = proc_cpu_s(child.pid)
                        if out["core"] is None and (msg.controls[0] != 0.0
                                                    or msg.controls[2] != 0.0):
                            out["core"] = now
                            out["cpu"] = proc_cpu_s(child.pid)
                    continue
                if time.monotonic() >= deadline:
                    break
                time.sleep(min(0.001, max(0.0, deadline - time.monotonic())))
    finally:
        child.stop()
        sock.close()
    out["line"] = next((ln.split(": ", 1)[-1] for ln in child.log().splitlines()
                        if "core kernel:" in ln), "" if responder else "no kernel line")
    return out


def run(args) -> list[Figure]:
    header("ftc-service start-up: process start to first command")
    repeat = args.repeat or (2 if args.quick else 5)
    base = {k: v for k, v in os.environ.items() if k not in ("FTC_KERNEL", "NUMBA_CACHE_DIR")}
    warm_name, ref_name, floor_name = ("compiled kernel, warm cache",
                                       "numpy reference (FTC_KERNEL=numpy)",
                                       "floor: bare pymavlink responder")
    cases = {warm_name: (dict(base), False), ref_name: (dict(base, FTC_KERNEL="numpy"), False),
             floor_name: (dict(base), True)}
    figs: list[Figure] = []
    tmp = Path(tempfile.mkdtemp(prefix="ftc-bench-startup-"))
    print(f"# telemetry at {args.rate:g} Hz from the moment of the start; {repeat} starts per "
          f"case, interleaved; figures: median (min-max); CPU: the process's utime + stime "
          f"(every thread) when that command arrived")
    nan = float("nan")
    keys = ("any", "core", "kernel", "cpu")
    res: dict[str, dict] = {}

    def record(name: str, one: dict, i: int) -> None:
        r = res.setdefault(name, {k: [] for k in keys})
        for k in keys:
            r[k].append(nan if one[k] is None else one[k])
        r["line"] = one["line"]
        print(f"  {name:<38} start {i + 1}: first command {r['any'][-1]:6.2f} s, first core "
              f"command {r['core'][-1]:6.2f} s (CPU {r['cpu'][-1]:4.2f} s), kernel line "
              f"{r['kernel'][-1]:6.2f} s  (load {load1():.2f})", flush=True)

    for i in range(repeat):
        for name, (env, responder) in cases.items():
            record(name, one_start(args.rate, env, tmp / f"{i}-{name[:5]}.log",
                                   responder=responder), i)
    cold_name = "compiled kernel, cold cache (compiles once)"
    if args.cold:
        record(cold_name, one_start(args.rate, dict(base, NUMBA_CACHE_DIR=str(tmp / "nb")),
                                    tmp / "cold.log"), 0)
    for name, r in res.items():
        print(f"# {name}: first command {spread(r['any'], '{:.2f}')} s, first core command "
              f"{spread(r['core'], '{:.2f}')} s (CPU {spread(r['cpu'], '{:.2f}')} s), kernel "
              f"line {spread(r['kernel'], '{:.2f}')} s" + (f"; {r['line']}" if r["line"] else ""))
    warm = median(res[warm_name]["core"])
    ref = median(res[ref_name]["core"])
    floor = median(res[floor_name]["any"])
    cpu_w, cpu_ref, cpu_floor = (median(res[k]["cpu"]) for k in (warm_name, ref_name,
                                                                   floor_name))
    figs.append(Figure(BENCH, "ftc-service start to first core command, warm kernel cache",
                       round(warm, 2), "s", f"<= {TARGET_S:g} s", bool(warm <= TARGET_S),
                       note=f"floor (bare pymavlink responder: start to first answer) "
                            f"{floor:.2f} s = {warm / floor:.1f}x; numpy reference {ref:.2f} s; "
                            f"first command (neutral) {median(res[warm_name]['any']):.2f} s"))
    figs.append(Figure(BENCH, "ftc-service CPU to first core command, warm kernel cache",
                       round(cpu_w, 2), "s",
                       note=f"numpy reference {cpu_ref:.2f} s; floor responder {cpu_floor:.2f} s "
                            "(CPU does not count the waits for a core on a shared machine)"))
    figs.append(Figure(BENCH, "start-up cost of the compiled kernel (warm - numpy)",
                       round(warm - ref, 2), "s", note=f"CPU {cpu_w - cpu_ref:+.2f} s"))
    figs.append(Figure(BENCH, "ftc-service start to the compiled kernel in use (its log line)",
                       round(median(res[warm_name]["kernel"]), 2), "s",
                       note="the kernel loads in a thread beside the start-up"))
    if args.cold:
        figs.append(Figure(BENCH, "ftc-service start to first core command, cold cache",
                           round(median(res[cold_name]["core"]), 2), "s",
                           note=f"the kernel compiles once, in use after "
                                f"{median(res[cold_name]['kernel']):.1f} s"))
    return figs


def build_parser() -> argparse.ArgumentParser:
    ap = bench_parser(__doc__, "2 starts per case")
    ap.add_argument("--repeat", type=int, default=0, help="starts per case (default 5)")
    ap.add_argument("--rate", type=float, default=100.0, help="telemetry rate, Hz")
    ap.add_argument("--cold", action="store_true", help="also one start with an empty cache")
    return ap


def main(argv=None) -> int:
    return bench_main(build_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
