"""Start-up of ``ftc-service``: from the process start to its first command, and to the first
command the core computed (issue 13: <= 2 s with a warm kernel cache).

    .venv/bin/python -m benchmarks.bench_startup [--quick] [--repeat 5] [--rate 100] [--cold]

A minimal vehicle in this process sends the simulator's telemetry (ATTITUDE + AOA_SSA in one
datagram, real time at ``--rate``, from the moment the service is started) to ``ftc-service
--mavlink udpin:127.0.0.1:PORT`` (default configuration: rate taken from the telemetry, the first
samples answered with neutral commands while the design runs) and timestamps every
HIL_ACTUATOR_CONTROLS that comes back. Two figures per start: the first command (any), and the
first command with a non-zero surface (the core's: the neutral ones are exact zeros; the
telemetry carries a little noise). Compared in the same run:

* **compiled kernel, warm cache** (the default; the cache written by ``scripts/setup.sh``);
* **numpy reference** (``FTC_KERNEL=numpy``: numba not even imported) -- the floor without the
  compiled kernel;
* **compiled kernel, cold cache** (``--cold``: an empty ``NUMBA_CACHE_DIR``, so the kernel
  compiles at start-up, once; about a minute of CPU).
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

from benchmarks._common import Figure, bench_main, bench_parser, header, load1, median, spread  # noqa: E402
from harness import Proc, free_tcp_port, free_udp_port, py  # noqa: E402

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

BENCH = "startup"
TARGET_S = 2.0


def one_start(rate: float, env: dict, log_path: Path, timeout_s: float = 180.0
              ) -> tuple[float | None, float | None, str]:
    """(seconds to the first command, seconds to the first core command, kernel log line)."""
    port, zport = free_udp_port(), free_tcp_port()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    codec = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    parser = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    parser.robust_parsing = True
    rng = np.random.default_rng(0)
    period = 1.0 / rate
    first_any = first_core = None
    t0 = time.monotonic()
    child = Proc(py("-m", "ftc_service", "--mavlink", f"udpin:127.0.0.1:{port}",
                     "--zenoh-listen", f"tcp/127.0.0.1:{zport}", "--log-level", "INFO"),
                  log_path, env=env)
    try:
        k = 0
        while first_core is None and time.monotonic() - t0 < timeout_s:
            if child.poll() is not None:
                break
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
                        if first_any is None:
                            first_any = now
                        if first_core is None and (msg.controls[0] != 0.0
                                                   or msg.controls[2] != 0.0):
                            first_core = now
                    continue
                if time.monotonic() >= deadline:
                    break
                time.sleep(min(0.001, max(0.0, deadline - time.monotonic())))
    finally:
        child.stop()
        sock.close()
    line = next((ln.split(": ", 1)[-1] for ln in child.log().splitlines()
                 if "core kernel:" in ln), "no kernel line")
    return first_any, first_core, line


def run(args) -> list[Figure]:
    header("ftc-service start-up: process start to first command")
    repeat = args.repeat or (2 if args.quick else 5)
    base = {k: v for k, v in os.environ.items() if k not in ("FTC_KERNEL", "NUMBA_CACHE_DIR")}
    cases = {"compiled kernel, warm cache": dict(base),
             "numpy reference (FTC_KERNEL=numpy)": dict(base, FTC_KERNEL="numpy")}
    figs: list[Figure] = []
    tmp = Path(tempfile.mkdtemp(prefix="ftc-bench-startup-"))
    print(f"# telemetry at {args.rate:g} Hz from the moment of the start; {repeat} starts per "
          f"case, interleaved; figures: median (min-max)")
    res: dict[str, tuple[list, list, str]] = {c: ([], [], "") for c in cases}
    for i in range(repeat):
        for name, env in cases.items():
            a, c, line = one_start(args.rate, env, tmp / f"{i}-{len(res[name][0])}.log")
            res[name][0].append(a if a is not None else float("nan"))
            res[name][1].append(c if c is not None else float("nan"))
            res[name] = (res[name][0], res[name][1], line)
            print(f"  {name:<38} start {i + 1}: first command {a or float('nan'):6.2f} s, "
                  f"first core command {c or float('nan'):6.2f} s  (load {load1():.2f})",
                  flush=True)
    if args.cold:
        env = dict(base, NUMBA_CACHE_DIR=str(tmp / "numba-cache"))
        a, c, line = one_start(args.rate, env, tmp / "cold.log")
        res["compiled kernel, cold cache (compiles once)"] = ([a or float("nan")],
                                                              [c or float("nan")], line)
        print(f"  {'compiled kernel, cold cache':<38} start 1: first command "
              f"{a or float('nan'):6.2f} s, first core command {c or float('nan'):6.2f} s")
    for name, (anys, cores, line) in res.items():
        print(f"# {name}: first command {spread(anys, '{:.2f}')} s, first core command "
              f"{spread(cores, '{:.2f}')} s; {line}")
    warm = median(res["compiled kernel, warm cache"][1])
    ref = median(res["numpy reference (FTC_KERNEL=numpy)"][1])
    figs.append(Figure(BENCH, "ftc-service start to first core command, warm kernel cache",
                       round(warm, 2), "s", f"<= {TARGET_S:g} s", bool(warm <= TARGET_S),
                       note=f"numpy reference {ref:.2f} s; first command (neutral) "
                            f"{median(res['compiled kernel, warm cache'][0]):.2f} s"))
    figs.append(Figure(BENCH, "start-up cost of the compiled kernel (warm - numpy)",
                       round(warm - ref, 2), "s"))
    if args.cold:
        figs.append(Figure(BENCH, "ftc-service start to first core command, cold cache",
                           round(median(res["compiled kernel, cold cache (compiles once)"][1]),
                                 2), "s", note="compiles the kernel once"))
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
