"""Closed loop over loopback UDP: simulator in real time + ``ftc-service`` in real time.

    .venv/bin/python -m benchmarks.bench_loop [--quick] [--rates 100 400 1000] [--seconds 60]
                                              [--repeat 1] [--rt-priority N] [--floor-asyncio]
                                              [--variant 'KEY = VALUE'] [--trace-dir DIR]

For each rate: ``ftc-service`` is started as its own process (``python -m ftc_service``, a config
with ``service.rate_hz`` set so it designs before the first sample, Zenoh on a free port, no
subscriber), then the simulator (``python -m benchmarks._simtap``: the packaged ``ftc-sim``
with a latency tap, see that file) in real time for ``--seconds`` of simulated time.

Measured, over the samples after ``--warmup`` seconds:

* **latency** telemetry-sent -> command-received, on the simulator's side: from the moment the
  sample's datagram was handed to the kernel to the moment the simulator's event loop read the
  HIL_ACTUATOR_CONTROLS stamped with that sample (p50 / p99 / max). It therefore also contains
  the simulator's own delay in reading the answer when it is busy integrating the next period.
* **missed ticks**, counted two ways: by the vehicle (a sample whose command came more than one
  telemetry period after the sample left, or never: the service's latency plus the simulator's
  own delay in reading the answer), and by the service itself (its ``missed`` counter, from its
  exit summary line; the same counter its status ``loop.missed`` carries: a command that left
  more than a period after its sample's datagram reached the host, by the kernel's receive
  time). Beside them: the samples the simulator itself sent more than a period after their
  deadline (``sim_ovr``, its pacing), and the service's ``late_network`` (samples more than a
  period late on the vehicle's clock that it answered within a period).
* **service CPU %** of one core: utime + stime of the service process (all its threads: loop,
  Zenoh, logging) from /proc/<pid>/stat over the measured window; the simulator's too.

* **service CPU per tick flown** -- the service's CPU over the run divided by the ticks it
  flew: at rate R its demand is about R x this (plus its idle CPU, measured before the
  simulator starts: Zenoh runtime, watchdog and heartbeat timers).
* **floor** -- the same run with ``benchmarks._responder`` (pymavlink decode + encode in a
  blocking socket loop, no maths, no asyncio, no Zenoh) in place of the service
  (``--floor-seconds``; ``--floor-asyncio``: also its asyncio ``DatagramProtocol`` variant, the
  service's event loop with no work): the latency any Python MAVLink loop pays here. The
  responders count their misses **on the service's counter** (``_responder --rate``: an answer
  sent more than a period after the kernel's receive time of its datagram), so the
  ``svc_missed`` column and ``host_p99_ms`` (kernel receive -> answer sent, p99 over the run,
  from each peer's exit line) compare the service with both floors on one counter.
* ``--variant 'KEY = VALUE; ...'``: the service also with these ``[service]`` keys, the runs
  interleaved with the default's (A B A B ...) so a change of load hits them alike;
  ``--trace-dir DIR``: each service run traced (``FTC_LOOP_TRACE``) and its missed ticks
  attributed (``benchmarks.loop_trace``: gc, the bus thread, the loop's status / timer work,
  backlog, own CPU, a late wake-up).

Target (issue 5): 1 kHz with 0 missed ticks and p99 <= 1 ms.
"""
from __future__ import annotations

import argparse
import json
import os
import re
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
    Sampler,
    bench_main,
    bench_parser,
    header,
    load1,
    median,
    pct,
    proc_cpu_s,
)
from benchmarks.loop_trace import attribute  # noqa: E402
from benchmarks.loop_trace import line as trace_line  # noqa: E402
from harness import Proc, free_tcp_port, free_udp_port, processes, py  # noqa: E402

BENCH = "loop"
# the floor responders' exit line (benchmarks._responder: the service's missed-tick counter)
RESPONDER_RE = re.compile(r"answered (\d+), missed (\d+), latency p50 ([\d.None]+) p99 "
                          r"([\d.None]+)")
# the service's and the responders' host-side latency over the run (us)
RUN_LATENCY_RE = re.compile(r"latency p50 ([\d.None]+) p99 ([\d.None]+)")
SUMMARY_RE = re.compile(r"stopped: (\d+) ticks, vehicle time ([\d.]+) s, tick p99 ([\d.None]+) us, "
                        r"missed (\d+), predicted (\d+)")


def _set_fifo(pid: int, prio: int, all_threads: bool = False) -> str:
    """SCHED_FIFO for the main thread of ``pid`` (or every thread it has now)."""
    tids = [pid]
    if all_threads:
        try:
            tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
        except OSError:
            pass
    try:
        for tid in tids:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(prio))
        return f"SCHED_FIFO {prio} on {len(tids)} thread(s)"
    except (OSError, AttributeError) as exc:
        return f"SCHED_FIFO not applied ({exc})"


def run_closed_loop(rate: float, seconds: float, *, warmup: float = 1.0,
                    subscriber: str | None = None, sleep_s: float = 5.0,
                    rt_priority: int | None = None, status_hz: float | None = None,
                    idle_s: float = 3.0, keep_dir: str | None = None,
                    responder: bool = False, rt_all_threads: bool = False,
                    responder_asyncio: bool = False, trace: str | Path | None = None,
                    service_env: dict[str, str] | None = None,
                    service_lines: tuple[str, ...] | list[str] = ()) -> dict:
    """One closed-loop run; ``subscriber`` None, "live", "sleep" (callback sleeps ``sleep_s``)
    or "sigstop" (a live subscriber SIGSTOPped once it has received its first status).
    ``responder``: the trivial pymavlink responder (``_responder``) in place of the service
    (``responder_asyncio``: its asyncio DatagramProtocol variant, ``_responder --asyncio``).
    ``trace``: the service's per-tick trace to this file (``FTC_LOOP_TRACE``, see
    ``benchmarks.loop_trace``); ``service_env``: more environment for the service;
    ``service_lines``: more lines for its config's ``[service]`` table (``key = value``)."""
    tmp_ctx = tempfile.TemporaryDirectory(prefix="ftc-bench-")
    tmp = Path(keep_dir) if keep_dir else Path(tmp_ctx.name)
    tmp.mkdir(parents=True, exist_ok=True)
    udp, zport = free_udp_port(), free_tcp_port()
    cfg = tmp / "bench.toml"
    lines = ["[service]", f"rate_hz = {float(rate)!r}", *service_lines]
    if status_hz:
        lines.append(f"status_hz = {float(status_hz)!r}")
    cfg.write_text("\n".join(lines) + "\n")
    tap = tmp / "tap.json"
    out: dict = {"rate_hz": rate, "seconds": seconds, "subscriber": subscriber or "none",
                 "load_start": load1(), "status_hz": status_hz or 10.0,
                 "peer": ("responder-aio" if responder_asyncio else "responder") if responder
                 else "ftc-service", "service_lines": list(service_lines)}
    sampler = Sampler(interval=0.25, tcp_port=zport)
    try:
        with processes(stop_timeout=10.0) as procs:
            if responder:
                svc = Proc(py("-m", "benchmarks._responder", "--port", str(udp), "--rate",
                              f"{rate:g}", *(["--asyncio"] if responder_asyncio else [])),
                           tmp / "responder.log")
                ready = "ready"
            else:
                svc = Proc(py("-m", "ftc_service", "--config", str(cfg), "--mavlink",
                               f"udpin:127.0.0.1:{udp}", "--vehicle", "bench", "--zenoh-listen",
                               f"tcp/127.0.0.1:{zport}", "--log-level", "INFO"),
                            tmp / "service.log",
                            env={**(service_env or {}),
                                 **({"FTC_LOOP_TRACE": str(trace)} if trace else {})})
                ready = "design ready"
            procs.append(svc)
            if not svc.wait_log(ready, 180):
                raise RuntimeError(f"{svc.args[2]} did not become ready:\n{svc.log()[-2000:]}")
            if rt_priority is not None:
                out["service_sched"] = _set_fifo(svc.pid, rt_priority, rt_all_threads)
            sampler.watch("service", svc.pid)
            sub = None
            if subscriber:
                mode = "sleep" if subscriber == "sleep" else "live"
                sub = Proc(py("-m", "benchmarks._subscriber", "--connect",
                               f"tcp/127.0.0.1:{zport}", "--mode", mode, "--sleep-s",
                               str(sleep_s)), tmp / "subscriber.log")
                procs.append(sub)
                if not sub.wait_log("ready", 60):
                    raise RuntimeError(f"subscriber not ready:\n{sub.log()[-2000:]}")
                sampler.watch("subscriber", sub.pid)
            # the service's CPU with no telemetry (Zenoh runtime, watchdog, heartbeat timers)
            c0, t0 = proc_cpu_s(svc.pid), time.monotonic()
            time.sleep(idle_s)
            c1, t1 = proc_cpu_s(svc.pid), time.monotonic()
            out["svc_idle_cpu_pct"] = 100.0 * (c1 - c0) / (t1 - t0) if c0 is not None and \
                c1 is not None else float("nan")
            sim_args = ["-m", "benchmarks._simtap", "--tap-out", str(tap), "--mavlink",
                        f"udpout:127.0.0.1:{udp}", "--rate", f"{rate:g}", "--duration",
                        f"{seconds:g}", "--log-level", "WARNING"]
            if rt_priority is not None:
                sim_args += ["--rt-priority", str(rt_priority)]
            sampler.start()
            sim = Proc(py(*sim_args), tmp / "sim.log")
            procs.append(sim)
            sampler.watch("sim", sim.pid)
            if sub is not None:
                if not sub.wait_log("first ", 30):
                    raise RuntimeError(f"subscriber got no sample:\n{sub.log()[-2000:]}")
                out["subscriber_first_t"] = time.monotonic()
                if subscriber == "sigstop":
                    sub.sigstop()
            deadline = time.monotonic() + 2 * seconds + 120
            while sim.poll() is None and time.monotonic() < deadline:
                time.sleep(0.1)
            if sim.poll() is None:
                raise RuntimeError(f"simulator did not finish:\n{sim.log()[-2000:]}")
            sampler.sample()
            t_sim_end = time.monotonic()
            if sim.poll() != 0:
                raise RuntimeError(f"simulator failed ({sim.poll()}):\n{sim.log()[-2000:]}")
            out["load_end"] = load1()
            svc.stop()
            if sub is not None:
                sub.stop(timeout=3.0)
            m = SUMMARY_RE.search(svc.log())
            ma = RESPONDER_RE.search(svc.log())
            ml = RUN_LATENCY_RE.search(svc.log())
            if ml:      # kernel receive -> command sent, over the run (the service's counter)
                out["host_p50_ms"] = float(ml.group(1)) * 1e-3 if ml.group(1) != "None" \
                    else float("nan")
                out["host_p99_ms"] = float(ml.group(2)) * 1e-3 if ml.group(2) != "None" \
                    else float("nan")
            if responder and ma:
                out["svc_ticks"], out["svc_missed"] = int(ma.group(1)), int(ma.group(2))
            elif m:
                out["svc_ticks"], out["svc_missed"] = int(m.group(1)), int(m.group(4))
                out["svc_tick_p99_us"] = float(m.group(3)) if m.group(3) != "None" else None
                out["svc_predicted"] = int(m.group(5))
                mn = re.search(r"late_network (\d+), stalls (\d+)", svc.log())
                if mn:          # (a service from before these two were in its exit line)
                    out["svc_late_network"], out["svc_stalls"] = int(mn.group(1)), int(mn.group(2))
            else:
                out["svc_missed"] = None
                out["svc_log_tail"] = svc.log()[-1500:]
            if sub is not None:
                mm = re.search(r"counts status=(\d+) alert=(\d+) bytes=(\d+)", sub.log())
                out["sub_status"] = int(mm.group(1)) if mm else None
                out["sub_bytes"] = int(mm.group(3)) if mm else None
    finally:
        sampler.halt()
    data = json.loads(tap.read_text())
    send = np.asarray(data["send_t"], float)
    recv = np.asarray([np.nan if v is None else v for v in data["recv_t"]], float)
    T = 1.0 / rate
    t_first = send[0]
    win = (send >= t_first + warmup) & (send <= send[-1] - max(0.1, 5 * T))
    lat = (recv - send)[win]
    late = ~np.isfinite(lat) | (lat > T)
    s = data["summary"]
    t0w, t1w = t_first + warmup, send[-1]
    # are the late ticks phase-locked to the status period (the status task runs on the loop
    # thread)? share of them in the fullest tenth of the period; 0.1 if unrelated
    # (meaningful only when the status period spans many ticks)
    P = 1.0 / (status_hz or 10.0)
    ph = ((send[win][late] - t_first) % P) / P
    out["late_phase_peak"] = (float(np.bincount((ph * 10).astype(int).clip(0, 9),
                                                minlength=10).max()) / ph.size
                              if ph.size >= 5 and P >= 10 * T else float("nan"))
    out.update({
        "samples": int(win.sum()),
        "lat_p50_ms": pct(lat, 50) * 1e3, "lat_p99_ms": pct(lat, 99) * 1e3,
        "lat_max_ms": float(np.nanmax(lat)) * 1e3 if np.isfinite(lat).any() else float("nan"),
        "veh_missed": int(late.sum()), "veh_unanswered": int((~np.isfinite(lat)).sum()),
        "svc_cpu_pct": sampler.cpu_percent("service", t0w, t1w),
        "sim_cpu_pct": sampler.cpu_percent("sim", t0w, t1w),
        "sim_overruns": s.get("overruns"), "sim_slips": s.get("slips"),
        "sim_late_p99_ms": s.get("lateness_p99_ms"),
        "zenoh_server_txq_max": sampler.max_queue("server_tx"),
        "zenoh_client_rxq_max": sampler.max_queue("client_rx"),
    })
    if subscriber:
        out["sub_cpu_pct"] = sampler.cpu_percent("subscriber", t0w, t1w)
    # CPU the service spent per tick it flew: its demand at this rate is rate * this
    svc_rows = [(t, c["service"]) for t, c, _ in sampler.rows if c.get("service") is not None]
    if len(svc_rows) >= 2 and out.get("svc_ticks"):
        out["svc_cpu_us_per_tick"] = 1e6 * (svc_rows[-1][1] - svc_rows[0][1]) / out["svc_ticks"]
    else:
        out["svc_cpu_us_per_tick"] = float("nan")
    out["t_sim_end"] = t_sim_end
    tmp_ctx.cleanup()
    return out


ROW_HEAD = (f"{'rate':>6} {'peer':>11} {'subscriber':>10} {'samples':>8} {'lat_p50_ms':>10} "
            f"{'lat_p99_ms':>10} {'lat_max_ms':>10} {'veh_missed':>10} {'svc_missed':>10} "
            f"{'svc_latenet':>11} {'host_p99_ms':>11} "
            f"{'svc_cpu_%':>9} {'sim_cpu_%':>9} {'sim_ovr':>7} {'cpu_us/tick':>11} "
            f"{'late@phase':>10}  load")


def row(r: dict) -> str:
    return (f"{r['rate_hz']:6g} {r['peer']:>11} {r['subscriber']:>10} {r['samples']:8d} "
            f"{r['lat_p50_ms']:10.3f} {r['lat_p99_ms']:10.3f} {r['lat_max_ms']:10.2f} "
            f"{r['veh_missed']:10d} {str(r.get('svc_missed')):>10} "
            f"{str(r.get('svc_late_network', '-')):>11} "
            f"{r.get('host_p99_ms', float('nan')):11.3f} {r['svc_cpu_pct']:9.1f} "
            f"{r['sim_cpu_pct']:9.1f} {str(r['sim_overruns']):>7} "
            f"{r['svc_cpu_us_per_tick']:11.0f} {r['late_phase_peak']:10.2f}  "
            f"{r['load_start']:.2f}->{r.get('load_end', float('nan')):.2f}")


def run(args) -> list[Figure]:
    header("closed loop over loopback UDP: simulator real time + ftc-service real time")
    seconds = args.seconds if args.seconds else (10.0 if args.quick else 60.0)
    repeat = args.repeat or 1
    print(f"# {seconds:g} s simulated per run, first {args.warmup:g} s discarded, {repeat} run(s) "
          f"per rate; latency = sample datagram sent -> its HIL_ACTUATOR_CONTROLS read, on the "
          f"simulator's clock" + (f"; both processes SCHED_FIFO {args.rt_priority}"
                                  if args.rt_priority is not None else ""))
    print(ROW_HEAD)
    figs: list[Figure] = []
    variants = [[]] + [[ln.strip() for ln in v.split(";") if ln.strip()]
                       for v in (args.variant or [])]
    tdir = Path(args.trace_dir) if args.trace_dir else None
    if tdir is not None:
        tdir.mkdir(parents=True, exist_ok=True)
    for rate in args.rates:
        runs: list[dict] = []
        others: list[list[dict]] = [[] for _ in variants[1:]]
        for i in range(repeat):
            # the variants interleaved (A B A B ...): a change of load hits them alike
            for j, lines in enumerate(variants):
                trace = tdir / f"trace-{rate:g}-{j}-{i}.json" if tdir is not None else None
                r = run_closed_loop(rate, seconds, warmup=args.warmup,
                                    rt_priority=args.rt_priority, status_hz=args.status_hz,
                                    rt_all_threads=args.rt_all_threads, trace=trace,
                                    service_lines=lines)
                (runs if j == 0 else others[j - 1]).append(r)
                print(row(r) + (f"  [{'; '.join(lines)}]" if lines else ""), flush=True)
                if trace is not None and trace.exists():
                    att = attribute(json.loads(trace.read_text()), rate)
                    print(f"#   attribution: {trace_line(att)}", flush=True)
        tag = f"{rate:g} Hz"
        if args.rt_priority is not None:
            tag += f", FIFO {args.rt_priority}" + (" all threads" if args.rt_all_threads else "")
        if args.status_hz:
            tag += f", status {args.status_hz:g} Hz"
        floor = aio = None
        if args.floor_seconds > 0:
            floor = run_closed_loop(rate, min(seconds, args.floor_seconds), warmup=args.warmup,
                                    rt_priority=args.rt_priority, responder=True, idle_s=0.5)
            print(row(floor), flush=True)
            if args.floor_asyncio:
                aio = run_closed_loop(rate, min(seconds, args.floor_seconds),
                                      warmup=args.warmup, rt_priority=args.rt_priority,
                                      responder=True, responder_asyncio=True, idle_s=0.5)
                print(row(aio), flush=True)
        p50 = median([r["lat_p50_ms"] for r in runs])
        p99 = median([r["lat_p99_ms"] for r in runs])
        vm = median([r["veh_missed"] for r in runs])
        sm = median([r["svc_missed"] for r in runs if r.get("svc_missed") is not None])
        n = median([r["samples"] for r in runs])
        hp99 = [r.get("host_p99_ms", float("nan")) for r in runs]
        for lines, vr in zip(variants[1:], others, strict=True):
            print(f"# variant [{'; '.join(lines)}] vs default, medians of {len(vr)} interleaved "
                  f"run(s): service-counter missed {median([r['svc_missed'] for r in vr])} vs "
                  f"{median([r['svc_missed'] for r in runs])}, host p99 "
                  f"{median([r.get('host_p99_ms', float('nan')) for r in vr]):.3f} vs "
                  f"{median(hp99):.3f} ms, vehicle-side p99 "
                  f"{median([r['lat_p99_ms'] for r in vr]):.3f} vs "
                  f"{median([r['lat_p99_ms'] for r in runs]):.3f} ms, CPU/tick "
                  f"{median([r['svc_cpu_us_per_tick'] for r in vr]):.0f} vs "
                  f"{median([r['svc_cpu_us_per_tick'] for r in runs]):.0f} us", flush=True)
        cpu = median([r["svc_cpu_pct"] for r in runs])
        load = median([r["load_start"] for r in runs])
        is_target = abs(rate - 1000.0) < 1e-9
        figs += [
            Figure(BENCH, f"closed loop {tag}: latency p50", round(p50, 3), "ms", load=load,
                   note=(f"pymavlink-only responder: p50 {floor['lat_p50_ms']:.3f} / p99 "
                         f"{floor['lat_p99_ms']:.3f} ms, missed {floor['veh_missed']}"
                         if floor else "")),
            Figure(BENCH, f"closed loop {tag}: latency p99", round(p99, 3), "ms",
                   "<= 1 ms" if is_target else "", bool(p99 <= 1.0) if is_target else None,
                   load=load),
            Figure(BENCH, f"closed loop {tag}: missed ticks (vehicle side)", int(vm), "ticks",
                   "0" if is_target else "", bool(vm == 0) if is_target else None, load=load,
                   note=f"of {int(n)} samples ({100 * vm / max(n, 1):.2f} %); "
                        f"{100 * median([r['late_phase_peak'] for r in runs]):.0f} % of them in "
                        f"one tenth of the status period (10 % if unrelated); the simulator "
                        f"itself sent {median([r['sim_overruns'] or 0 for r in runs]):.0f} "
                        f"samples > 1 period late"
                        + (f"; responder beside it: {floor['veh_missed']} missed by the "
                           f"vehicle, simulator {floor['sim_overruns']} late" if floor else "")),
            Figure(BENCH, f"closed loop {tag}: missed ticks (service counter)",
                   int(sm) if np.isfinite(sm) else float("nan"), "ticks",
                   "0" if is_target else "", bool(sm == 0) if is_target else None, load=load,
                   note="answered > 1 period after the sample reached the host (kernel "
                        "receive time); samples late on the vehicle's clock but answered in "
                        f"time (late_network): "
                        f"{median([r.get('svc_late_network', np.nan) for r in runs]):.0f}; "
                        f"kernel receive -> command sent p99 {median(hp99):.3f} ms"
                        + "".join(f"; {f['peer']} on the same counter: {f.get('svc_missed')} "
                                  f"missed of {f.get('svc_ticks')}, p99 "
                                  f"{f.get('host_p99_ms', float('nan')):.3f} ms"
                                  for f in (floor, aio) if f is not None)),
            *([Figure(BENCH, f"closed loop {tag}: missed ticks, floor on the service's counter",
                      int(floor["svc_missed"]), "ticks", load=floor["load_start"],
                      note=f"the blocking pymavlink responder, {floor['seconds']:g} s: answered "
                           f"> 1 period after the kernel's receive time; p99 "
                           f"{floor.get('host_p99_ms', float('nan')):.3f} ms"
                           + (f"; asyncio responder {aio['svc_missed']} missed, p99 "
                              f"{aio.get('host_p99_ms', float('nan')):.3f} ms"
                              if aio is not None and aio.get("svc_missed") is not None
                              else ""))]
              if floor is not None and floor.get("svc_missed") is not None else []),
            *([Figure(BENCH, f"closed loop {tag}: asyncio responder CPU per tick over the "
                          f"blocking one", round(aio["svc_cpu_us_per_tick"]
                                                 - floor["svc_cpu_us_per_tick"]), "us",
                          load=load,
                          note=f"the event loop's cost: {aio['svc_cpu_us_per_tick']:.0f} vs "
                               f"{floor['svc_cpu_us_per_tick']:.0f} us; latency p50 / p99 "
                               f"{aio['lat_p50_ms']:.3f} / {aio['lat_p99_ms']:.3f} ms vs "
                               f"{floor['lat_p50_ms']:.3f} / {floor['lat_p99_ms']:.3f}, missed "
                               f"{aio['veh_missed']} vs {floor['veh_missed']}")]
              if aio is not None and floor is not None else []),
            Figure(BENCH, f"closed loop {tag}: service CPU", round(cpu, 1), "% core",
                   load=load,
                   note=f"sim {median([r['sim_cpu_pct'] for r in runs]):.0f} %; "
                        f"service idle {median([r['svc_idle_cpu_pct'] for r in runs]):.1f} %; "
                        f"service {median([r['svc_cpu_us_per_tick'] for r in runs]):.0f}"
                        f" us CPU per tick flown"),
        ]
    return figs


def build_parser() -> argparse.ArgumentParser:
    ap = bench_parser(__doc__, "10 s per rate instead of 60 s")
    ap.add_argument("--rates", type=float, nargs="+", default=[100.0, 400.0, 1000.0])
    ap.add_argument("--seconds", type=float, default=0.0,
                    help="simulated seconds per run (default 60, quick 10)")
    ap.add_argument("--warmup", type=float, default=1.0, help="seconds discarded at the start")
    ap.add_argument("--repeat", type=int, default=0, help="runs per rate (default 1)")
    ap.add_argument("--floor-seconds", type=float, default=20.0,
                    help="also run the trivial pymavlink responder in place of the service for "
                         "min(--seconds, this) per rate (0: skip)")
    ap.add_argument("--floor-asyncio", action="store_true",
                    help="also run the responder as an asyncio DatagramProtocol on the default "
                         "event loop (_responder --asyncio): the event loop's cost per tick")
    ap.add_argument("--rt-all-threads", action="store_true",
                    help="with --rt-priority: every thread of the service (bus, Zenoh, logging) "
                         "SCHED_FIFO, not only its main thread")
    ap.add_argument("--variant", action="append", metavar="'KEY = VALUE; ...'",
                    help="also run the service with these [service] keys (repeatable; the "
                         "runs interleaved with the default's; figures: the default's)")
    ap.add_argument("--trace-dir", default=None,
                    help="trace the service's ticks (FTC_LOOP_TRACE) into this directory and "
                         "print the missed ticks' attribution (benchmarks.loop_trace); a traced "
                         "run costs a few array appends per tick")
    ap.add_argument("--status-hz", type=float, default=None,
                    help="service.status_hz for the service (default: the config's, 10)")
    ap.add_argument("--rt-priority", type=int, default=None,
                    help="SCHED_FIFO priority N for the simulator (its --rt-priority) and the "
                         "service's main thread (root); off by default")
    return ap


def main(argv: list[str] | None = None) -> int:
    return bench_main(build_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
