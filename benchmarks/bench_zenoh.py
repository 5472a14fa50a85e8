"""Zenoh: the cost of a status publish as the service makes it, and whether a stalled
subscriber moves the loop's p99.

    .venv/bin/python -m benchmarks.bench_zenoh [--quick] [--rate 100] [--seconds 30]
                                               [--status-hz 10 200] [--repeat 1]

1. **Publish cost, in-process.** A ``Service`` fed telemetry without sockets (as in bench_tick)
   with a real ``Bus`` opened on a free port, timed call by call:
   - on the event-loop thread, what the status task does each status period:
     ``Service.status()`` (payload dict, loop statistics over the 2000-tick window) and
     ``Bus.publish_status()`` (hand-off to the bus thread); and ``Bus.publish_alert()`` (what a
     tick with an event calls);
   - on the bus thread (not the loop thread, but it competes for the GIL and the CPU):
     ``bus.dumps()`` of the payload and the Zenoh ``put`` of the status publisher, without and
     with a subscriber process connected.
2. **Stalled subscriber, closed loop.** bench_loop's closed loop (simulator + ``ftc-service`` in
   real time, latency measured on the simulator side) at ``--rate`` with:
   ``none`` (no subscriber), ``live`` (a subscriber process that reads everything), ``sleep``
   (its callback sleeps 5 s per sample: a stuck ground station whose session stays up) and
   ``sigstop`` (a subscriber SIGSTOPped after its first sample), at each ``--status-hz``: 10 Hz
   is the service's default; at 200 Hz the stalled subscriber's socket buffers fill within
   seconds, so Zenoh's congestion control (DROP for status) is reached during the run -- the
   TCP queues of the Zenoh connection are sampled to show it did. Criterion (stated, not from
   the issue): the stall does not move the p99 if the median p99(stalled) <= 1.5 x the median
   p99(none) + 0.2 ms (on a shared machine the run-to-run spread of p99 is that large; run
   ``--repeat 3`` to get medians); missed ticks are printed beside it, without a verdict.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import ftc_service  # noqa: E402,F401  (single-threaded BLAS before numpy is imported)

# isort: split

import numpy as np  # noqa: E402

import config  # noqa: E402
from benchmarks._common import Figure, bench_main, bench_parser, header, load1, median, pct  # noqa: E402
from benchmarks.bench_loop import ROW_HEAD, row, run_closed_loop  # noqa: E402
from benchmarks.bench_tick import flight_measurements, offline_service, sim_datagram  # noqa: E402
from ftc_service.bus import Bus, dumps  # noqa: E402
from ftc_service.core.design import design  # noqa: E402
from harness import Proc, free_tcp_port, processes, py  # noqa: E402

BENCH = "zenoh"


def _timeit(fn, n: int, pace_s: float = 0.0) -> np.ndarray:
    out = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        fn()
        out[i] = (clock() - t0) * 1e-3
        if pace_s:
            time.sleep(pace_s)
    return out


def publish_costs(n: int) -> dict:
    """Per-call costs (us arrays) of the status/alert publish path; payload size."""
    import logging
    logging.getLogger("ftc_service").setLevel(logging.ERROR)
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2
    d = design(config.load(), 100.0)
    svc, loop = offline_service(d, 100.0)
    ys = flight_measurements(d, 25.0, False)            # fills the 2000-tick window
    sim = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    for k in range(len(ys)):
        svc.link.datagram_received(sim_datagram(sim, k, 100.0, ys[k, 0]), ("127.0.0.1", 14555))
    port = free_tcp_port()
    bus = Bus("bench", listen=[f"tcp/127.0.0.1:{port}"])
    out: dict = {}
    try:
        bus.open()
        svc.bus = bus
        st = svc.status()
        payload = dumps(st)
        out["payload_bytes"] = len(payload.encode())
        out["status()"] = _timeit(svc.status, n, 0.002)
        out["publish_status()"] = _timeit(lambda: bus.publish_status(st), n, 0.002)
        alert = {"event": "fault_detected", "vehicle": "bench", "t": 1.0, "seq": 1,
                 "actuator": "aileron", "kind": "abrupt", "channels": [1, 2],
                 "estimate": [0.3, 0.0]}
        out["publish_alert()"] = _timeit(lambda: bus.publish_alert(dict(alert)), min(n, 300),
                                         0.002)
        out["dumps(status)"] = _timeit(lambda: dumps(st), n)
        pub = bus._status_pub       # the bus thread's own call (private: measured as used)
        out["put, no subscriber"] = _timeit(lambda: pub.put(payload), n, 0.001)
        with tempfile.TemporaryDirectory() as tmp, processes(stop_timeout=10.0) as procs:
            sub = Proc(py("-m", "benchmarks._subscriber", "--connect",
                           f"tcp/127.0.0.1:{port}"), Path(tmp) / "sub.log")
            procs.append(sub)
            if not sub.wait_log("ready", 60):
                raise RuntimeError(f"subscriber not ready: {sub.log()[-1000:]}")
            time.sleep(0.5)
            out["put, live subscriber"] = _timeit(lambda: pub.put(payload), n, 0.001)
    finally:
        bus.close()
        loop.close()
    return out


def run(args) -> list[Figure]:
    figs: list[Figure] = []
    header("Zenoh: status publish cost on the service's path; stalled subscriber vs loop p99")
    n = 300 if args.quick else 2000
    costs = publish_costs(n)
    print(f"# in-process, {n} calls each; status payload {costs['payload_bytes']} bytes")
    print(f"{'call':<28} {'thread':<12} {'p50_us':>8} {'p99_us':>8} {'max_us':>8}  load")
    where = {"status()": "loop", "publish_status()": "loop", "publish_alert()": "loop (tick)",
             "dumps(status)": "bus", "put, no subscriber": "bus", "put, live subscriber": "bus"}
    for k, v in costs.items():
        if k == "payload_bytes":
            continue
        print(f"{k:<28} {where[k]:<12} {pct(v, 50):8.1f} {pct(v, 99):8.1f} {v.max():8.0f}  "
              f"{load1():.2f}", flush=True)
    on_loop = pct(costs["status()"], 50) + pct(costs["publish_status()"], 50)
    off_loop = pct(costs["dumps(status)"], 50) + pct(costs["put, live subscriber"], 50)
    print(f"# per status period the loop thread spends {on_loop:.0f} us (status() + "
          f"publish_status(), p50), i.e. {on_loop * 10 / 1e4:.2f} % of the loop at 10 Hz; the "
          f"bus thread {off_loop:.0f} us (dumps + put)")
    figs += [
        Figure(BENCH, "status publish on the loop thread: status() + publish_status() p50",
               round(on_loop, 1), "us",
               note=f"p99 {pct(costs['status()'], 99) + pct(costs['publish_status()'], 99):.0f} us;"
                    f" once per status period (10 Hz), between ticks"),
        Figure(BENCH, "publish_status() alone (hand-off) p50 / p99",
               f"{pct(costs['publish_status()'], 50):.1f} / "
               f"{pct(costs['publish_status()'], 99):.1f}",
               "us"),
        Figure(BENCH, "publish_alert() on a tick with an event p50 / p99",
               f"{pct(costs['publish_alert()'], 50):.1f} / {pct(costs['publish_alert()'], 99):.1f}",
               "us"),
        Figure(BENCH, "bus thread: dumps + Zenoh put (live subscriber) p50", round(off_loop, 1),
               "us", note=f"payload {costs['payload_bytes']} B"),
    ]

    seconds = args.seconds or (10.0 if args.quick else 30.0)
    conds = args.conditions or (["none", "sleep", "sigstop"] if args.quick
                                else ["none", "live", "sleep", "sigstop"])
    shz = args.status_hz or ([200.0] if args.quick else [10.0, 200.0])
    repeat = args.repeat or 1
    print(f"\n# closed loop at {args.rate:g} Hz, {seconds:g} s per run, subscribers: "
          f"{', '.join(conds)}; status at {', '.join(f'{h:g}' for h in shz)} Hz; "
          f"{repeat} round(s), conditions interleaved; zenoh_txq / sub_rxq = max bytes queued "
          f"in the service's / the subscriber's TCP socket of the Zenoh link")
    for hz in shz:
        print(f"# status_hz = {hz:g}")
        print(ROW_HEAD + f" {'zenoh_txq':>9} {'sub_rxq':>8} {'sub_got':>7}")
        res: dict[str, list[dict]] = {c: [] for c in conds}
        for _ in range(repeat):
            for c in conds:
                r = run_closed_loop(args.rate, seconds, warmup=1.0,
                                    subscriber=None if c == "none" else c, status_hz=hz)
                res[c].append(r)
                print(row(r) + f" {r['zenoh_server_txq_max']:9d} {r['zenoh_client_rxq_max']:8d} "
                      f"{str(r.get('sub_status', '-')):>7}", flush=True)
        base99 = median([r["lat_p99_ms"] for r in res["none"]]) if "none" in res else None
        base_m = median([r["veh_missed"] for r in res["none"]]) if "none" in res else None
        for c in conds:
            p99 = median([r["lat_p99_ms"] for r in res[c]])
            miss = median([r["veh_missed"] for r in res[c]])
            nsamp = median([r["samples"] for r in res[c]])
            txq = max(r["zenoh_server_txq_max"] for r in res[c])
            rxq = max(r["zenoh_client_rxq_max"] for r in res[c])
            ld = median([r["load_start"] for r in res[c]])
            if c == "none" or base99 is None or base_m is None:
                figs.append(Figure(BENCH, f"loop {args.rate:g} Hz, status {hz:g} Hz, no subscriber:"
                                          f" latency p99", round(p99, 3), "ms", load=ld,
                                   note=f"missed {int(miss)} of {int(nsamp)}"))
                continue
            ok = None
            if c in ("sleep", "sigstop"):
                ok = bool(p99 <= 1.5 * base99 + 0.2)
            figs.append(Figure(
                BENCH, f"loop {args.rate:g} Hz, status {hz:g} Hz, subscriber {c}: latency p99",
                round(p99, 3), "ms", "p99 not moved" if ok is not None else "", ok, load=ld,
                note=f"none: {base99:.3f} ms; missed {int(miss)} (none {int(base_m)}) of "
                     f"{int(nsamp)}; max queued: service tx {txq} B, subscriber rx {rxq} B"))
    return figs


def build_parser() -> argparse.ArgumentParser:
    ap = bench_parser(__doc__, "300 calls; 10 s runs, status 200 Hz, none/sleep/sigstop")
    ap.add_argument("--rate", type=float, default=100.0, help="telemetry rate (default 100)")
    ap.add_argument("--seconds", type=float, default=0.0, help="per run (default 30, quick 10)")
    ap.add_argument("--status-hz", type=float, nargs="+", default=None,
                    help="service.status_hz values (default 10 200; quick 200)")
    ap.add_argument("--conditions", nargs="+", default=None,
                    choices=["none", "live", "sleep", "sigstop"])
    ap.add_argument("--repeat", type=int, default=0, help="rounds of all conditions (default 1)")
    return ap


def main(argv: list[str] | None = None) -> int:
    return bench_main(build_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
