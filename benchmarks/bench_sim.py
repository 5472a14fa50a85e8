"""Benchmark of ftc-sim: the real-time rate it sustains and its lockstep speed-up.

    .venv/bin/python benchmarks/bench_sim.py                   # defaults below
    .venv/bin/python benchmarks/bench_sim.py --rates 100 1000 --rt-seconds 3 --ls-seconds 20
    .venv/bin/python benchmarks/bench_sim.py --rt-priority 10   # both sides SCHED_FIFO (root)

Each case starts ``python -m sim_bridge`` as a subprocess sending to a UDP port of this process,
which plays a trivial responder: it answers every AOA_SSA sample with a HIL_ACTUATOR_CONTROLS
(zero surfaces) stamped with the sample's time_usec, decoding with pymavlink's codec. The sim's
own exit summary (``--summary-json``) gives overruns and lateness; the responder counts samples.
An overrun is a sample sent more than one telemetry period after its deadline.
"""
from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def respond(sock: socket.socket, proc: subprocess.Popen, wall_limit: float) -> dict:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    mav.robust_parsing = True
    controls = [0.0] * 16
    peer = None
    samples = 0
    answered = 0
    end = time.monotonic() + wall_limit
    sock.settimeout(0.2)
    while time.monotonic() < end:
        try:
            data, peer = sock.recvfrom(65536)
        except TimeoutError:
            if proc.poll() is not None:
                break
            continue
        # fast path: only samples (ATTITUDE 30 + AOA_SSA 11020 in one datagram) need decoding;
        # the MAVLink 2 msgid of the first frame is at bytes 7..9
        if len(data) < 10 or data[0] != 0xFD or (data[7] | data[8] << 8 | data[9] << 16) not in (
                30, 11020):
            continue
        if data[7] == 30 and len(data) > data[1] + 12:   # skip the ATTITUDE frame (unsigned)
            data = data[data[1] + 12:]
        mav.buf = bytearray()
        mav.buf_index = 0
        for m in mav.parse_buffer(data) or ():
            if m.get_type() == "AOA_SSA":
                samples += 1
                buf = mavlink.MAVLink_hil_actuator_controls_message(
                    m.time_usec, controls, 0, 1).pack(mav)
                mav.seq = (mav.seq + 1) % 256
                sock.sendto(buf, peer)
                answered += 1
    return {"samples_seen": samples, "answered": answered}


def run_case(rate: float, seconds: float, lockstep: bool, noise: bool = True,
             rt_priority: int | None = None) -> dict:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    with tempfile.TemporaryDirectory() as tmp:
        sj = Path(tmp) / "summary.json"
        cmd = [sys.executable, "-m", "sim_bridge", "--mavlink", f"udpout:127.0.0.1:{port}",
               "--rate", f"{rate:g}", "--duration", f"{seconds:g}", "--log-level", "WARNING",
               "--summary-json", str(sj)]
        if lockstep:
            cmd.append("--lockstep")
        if not noise:
            cmd.append("--no-noise")
        if rt_priority is not None:
            cmd += ["--rt-priority", str(rt_priority)]
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        try:
            client = respond(sock, proc, wall_limit=seconds * (1 if lockstep else 1) + 60)
            out, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
            sock.close()
        if proc.returncode != 0:
            raise RuntimeError(f"ftc-sim failed ({proc.returncode}): {err.strip()[-500:]}")
        s = json.loads(sj.read_text())
    s.update(client)
    return s


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", type=float, nargs="+", default=[100, 400, 1000, 2000, 4000])
    ap.add_argument("--rt-seconds", type=float, default=4.0)
    ap.add_argument("--ls-rates", type=float, nargs="+", default=[100, 1000])
    ap.add_argument("--ls-seconds", type=float, default=30.0)
    ap.add_argument("--repeat", type=int, default=1,
                    help="run each real-time case N times (the machine may be shared)")
    ap.add_argument("--rt-priority", type=int, default=None,
                    help="pass --rt-priority N to ftc-sim (and use SCHED_FIFO N for the responder)")
    ap.add_argument("--json", action="store_true", help="print one JSON object per case")
    a = ap.parse_args(argv)
    if a.rt_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(a.rt_priority))
        except OSError as exc:
            print(f"# responder: SCHED_FIFO not applied ({exc})")

    print(f"# {os.cpu_count()} CPUs, load average before: "
          + " ".join(f"{v:.2f}" for v in os.getloadavg()))
    print(f"# real time, {a.rt_seconds:g} s each, trivial responder in a second process")
    print(f"{'rate_hz':>8} {'sent':>7} {'seen':>7} {'overruns':>9} {'ovr_%':>6} "
          f"{'late_p50_ms':>11} {'late_p99_ms':>11} {'late_max_ms':>11} {'slips':>5} "
          f"{'cpu_us/s':>8}")
    for r in a.rates:
        for _ in range(a.repeat):
            s = run_case(r, a.rt_seconds, lockstep=False, rt_priority=a.rt_priority)
            if a.json:
                print(json.dumps({"case": "realtime", **s}))
            n = max(s["samples_sent"], 1)
            print(f"{r:8g} {s['samples_sent']:7d} {s['samples_seen']:7d} {s['overruns']:9d} "
                  f"{100 * s['overruns'] / n:6.2f} {s['lateness_p50_ms']:11.3f} "
                  f"{s['lateness_p99_ms']:11.3f} {s['lateness_max_ms']:11.3f} {s['slips']:5d} "
                  f"{s['cpu_us_per_sample']:8.0f}   load {os.getloadavg()[0]:.2f}", flush=True)
    print(f"# lockstep, {a.ls_seconds:g} s simulated each, same responder")
    print(f"{'rate_hz':>8} {'samples':>8} {'wall_s':>8} {'sim_s/wall_s':>12} {'samples/s':>10} "
          f"{'cpu_us/s':>8}")
    for r in a.ls_rates:
        s = run_case(r, a.ls_seconds, lockstep=True, rt_priority=a.rt_priority)
        if a.json:
            print(json.dumps({"case": "lockstep", **s}))
        print(f"{r:8g} {s['samples_sent']:8d} {s['wall_time_s']:8.2f} {s['speedup']:12.1f} "
              f"{s['samples_sent'] / s['wall_time_s']:10.0f} {s['cpu_us_per_sample']:8.0f}",
              flush=True)
    print("# load average after: " + " ".join(f"{v:.2f}" for v in os.getloadavg()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
