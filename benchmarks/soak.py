"""Soak: simulator + service in lockstep for one simulated hour at 100 Hz, no fault.

    .venv/bin/python benchmarks/soak.py                    # 3600 s simulated (full soak)
    .venv/bin/python benchmarks/soak.py --duration 120     # short run
    .venv/bin/python benchmarks/soak.py --json-out out/soak.json
    .venv/bin/python benchmarks/soak.py --rt-priority 10     # both under SCHED_FIFO (root)

Starts ``python -m ftc_service --lockstep --duration D`` and ``python -m sim_bridge --lockstep``
on free loopback ports, with a Zenoh subscriber on the service's alerts and status. Samples the
resident memory (VmRSS) of both processes every ``--sample-s`` seconds of wall time and compares
the median RSS of the first samples after the warm-up (``--warmup`` fraction of the run, at least
60 simulated seconds) with the median of the last ones. Passes (exit 0) when both processes grew
by less than ``--max-growth`` (5 %), no fault alert (nor any other alert) was raised and the
service missed no tick; prints every figure either way. A tick is missed when its command
left more than one period after its sample arrived: on a small shared machine another process
can preempt the loop that long; ``--rt-priority N`` runs both processes under SCHED_FIFO N.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from harness import Proc, free_tcp_port, free_udp_port, processes, py, wait_ready  # noqa: E402
from harness.observer import ZenohObserver  # noqa: E402


def rss_kib(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def median(v: list[float]) -> float:
    s = sorted(v)
    n = len(s)
    return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="soak", description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=3600.0, help="simulated seconds (3600)")
    ap.add_argument("--rate", type=float, default=100.0, help="telemetry rate, Hz (100)")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--sample-s", type=float, default=2.0, help="RSS sampling period, wall s")
    ap.add_argument("--warmup", type=float, default=0.1, help="fraction of the run (0.1)")
    ap.add_argument("--max-growth", type=float, default=0.05, help="allowed RSS growth (0.05)")
    ap.add_argument("--logs", default=None, help="directory for the two process logs")
    ap.add_argument("--json-out", default=None)
    ap.add_argument("--rt-priority", type=int, default=None, metavar="N",
                    help="run both processes under SCHED_FIFO priority N (needs root)")
    args = ap.parse_args(argv)

    logs = Path(args.logs) if args.logs else Path(
        os.environ.get("TMPDIR", "/tmp")) / f"ftc-soak-{os.getpid()}"
    logs.mkdir(parents=True, exist_ok=True)
    udp, zport = free_udp_port(), free_tcp_port()
    zep = f"tcp/127.0.0.1:{zport}"

    def rt():                       # in the child, before exec: every thread inherits it
        if args.rt_priority is not None:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
    watch = None
    samples: list[tuple[float, float, int, int]] = []     # (wall s, sim t, rss svc, rss sim)
    t_start = time.monotonic()
    try:
        # on leaving, the simulator is stopped, then the service (SIGTERM, SIGKILL after 10 s)
        with processes(stop_timeout=10.0) as procs:
            svc = Proc(py("-m", "ftc_service", "--mavlink", f"udpin:127.0.0.1:{udp}",
                          "--zenoh-listen", zep, "--vehicle", "soak", "--lockstep",
                          "--duration", f"{args.duration:g}", "--log-level", "WARNING"),
                       logs / "service.log", preexec_fn=rt)
            procs.append(svc)
            watch = ZenohObserver(zep, "soak", proc=svc)
            wait_ready(lambda: watch.is_alive("soak"), svc, "the service's liveliness")
            sim = Proc(py("-m", "sim_bridge", "--mavlink", f"udpout:127.0.0.1:{udp}",
                          "--lockstep", "--rate", f"{args.rate:g}",
                          "--duration", f"{args.duration + 5:g}", "--seed", str(args.seed),
                          "--log-level", "WARNING"),
                       logs / "sim.log", preexec_fn=rt)
            procs.append(sim)
            t_start = time.monotonic()
            last_print = t_start
            while svc.poll() is None:
                time.sleep(args.sample_s)
                a, b = rss_kib(svc.pid), rss_kib(sim.pid)
                t_sim = (watch.last_status() or {}).get("t", 0.0)
                if a and b:
                    samples.append((time.monotonic() - t_start, t_sim, a, b))
                if time.monotonic() - last_print > 60:
                    last_print = time.monotonic()
                    print(f"  soak: t={t_sim:7.1f} s simulated, wall "
                          f"{last_print - t_start:6.0f} s, RSS service {a} KiB, sim {b} KiB, "
                          f"alerts {len(watch.alerts)}", flush=True)
                if sim.poll() is not None:
                    break
            rc = svc.wait(timeout=60)
            wall = time.monotonic() - t_start
            time.sleep(0.5)                      # the last status / alerts in flight
    finally:
        if watch is not None:
            alerts, st = watch.get_alerts(), watch.last_status()
            watch.close()
        else:
            alerts, st = [], None

    lp = (st or {}).get("loop", {})
    t_end = (st or {}).get("t", 0.0)
    warm_t = max(60.0, args.warmup * args.duration) if args.duration > 120 else \
        args.warmup * args.duration
    after = [s for s in samples if s[1] >= warm_t]
    k = max(1, len(after) // 10)
    figs = {"duration_sim_s": t_end, "wall_s": round(wall, 1),
            "speedup": round(t_end / wall, 2) if wall > 0 else None,
            "service_rc": rc, "samples": len(samples), "warmup_sim_s": warm_t}
    ok = rc == 0 and t_end >= args.duration - 1.0 and len(after) >= 2
    for i, name in ((2, "service"), (3, "sim")):
        if len(after) >= 2:
            r0 = median([s[i] for s in after[:k]])
            r1 = median([s[i] for s in after[-k:]])
            growth = (r1 - r0) / r0
            figs[f"{name}_rss_warm_kib"] = r0
            figs[f"{name}_rss_end_kib"] = r1
            figs[f"{name}_rss_max_kib"] = max(s[i] for s in samples)
            figs[f"{name}_rss_growth"] = round(growth, 4)
            ok &= growth < args.max_growth
    faults = [a for a in alerts if a.get("event") in ("fault_detected", "fault_unrecoverable")]
    figs.update(alerts=len(alerts), fault_alerts=len(faults), missed=lp.get("missed"),
                ticks=lp.get("ticks"), tick_us_p99=lp.get("tick_us_p99"),
                tick_us_max=lp.get("tick_us_max"), predicted=lp.get("predicted"),
                resyncs=lp.get("resyncs"), load_avg=round(os.getloadavg()[0], 2),
                rt_priority=args.rt_priority)
    ok &= not alerts and lp.get("missed") == 0
    figs["pass"] = bool(ok)
    print(f"soak {args.duration:g} s simulated at {args.rate:g} Hz (lockstep): "
          + ", ".join(f"{k}={v}" for k, v in figs.items()))
    if alerts:
        print("alerts:", alerts[:10])
    if args.json_out:
        Path(args.json_out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json_out).write_text(json.dumps(figs, indent=2))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
