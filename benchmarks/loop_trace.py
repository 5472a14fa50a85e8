"""Attribute the service's missed ticks: what overlapped each one (issue 13).

    .venv/bin/python -m benchmarks.loop_trace TRACE.json [--rate HZ]
    .venv/bin/python -m benchmarks.bench_loop --rates 1000 --seconds 30 --floor-seconds 0 \\
        --trace-dir DIR          # writes DIR/trace-1000-0.json and prints this for it

``TRACE.json`` is the service's per-tick trace (``FTC_LOOP_TRACE=FILE``,
:mod:`ftc_service.looptrace`). A tick is missed as the service's counter has it: its command
left more than one period after its sample reached the host (kernel receive time). Each missed
tick is split into ``wait`` (receive -> the tick began: the loop reading it late) and ``own``
(the tick began -> command sent: decode, ``core.step``, encode, send) and given the first cause
that applies, in this order:

* ``gc`` -- a garbage collection ran between its receive and its send;
* ``bus_thread`` -- the bus thread was serialising / publishing a status meanwhile (it holds
  the GIL: the loop thread waits for it, up to ``sys.getswitchinterval()``);
* ``loop_status`` / ``loop_timer`` -- the loop thread was taking a status snapshot / running the
  lag probe and watchdog when the sample came;
* ``backlog`` -- the previous tick's command left after this sample came (queued behind it);
* ``own_cpu`` -- the tick's own part was more than half a period;
* ``wake`` -- none of those: the loop thread woke late (the OS ran something else, another
  thread of the process held the GIL outside the traced work, or the epoll wake-up itself).
"""
from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

CAUSES = ("gc", "bus_thread", "loop_status", "loop_timer", "backlog", "own_cpu", "wake")


def attribute(trace: dict, rate_hz: float) -> dict:
    """The missed ticks of ``trace`` by cause (module docstring), with the latency figures."""
    T = 1.0 / rate_hz
    arrived = np.asarray(trace["arrived"], float)
    began = np.asarray(trace["began"], float)
    sent = np.asarray(trace["sent"], float)
    ok = arrived > 0
    lat = sent - arrived
    missed = np.flatnonzero(ok & (lat > T))
    ev: dict[str, list[tuple[float, float]]] = {}
    for kind, a, b in trace.get("events", []):
        key = "gc" if kind.startswith("gc") else kind
        ev.setdefault(key, []).append((a, b))
    iv = {k: np.asarray(v, float).reshape(-1, 2) for k, v in ev.items()}
    for k in iv:
        iv[k] = iv[k][np.argsort(iv[k][:, 0])]

    def overlaps(kind: str, t0: float, t1: float) -> bool:
        a = iv.get(kind)
        if a is None or not a.size:
            return False
        j = int(np.searchsorted(a[:, 0], t1))      # intervals starting before t1 ...
        return bool(j and (a[:j, 1] > t0).any())  # ... ending after t0
    causes: Counter[str] = Counter()
    for i in missed:
        t0, t1 = arrived[i], sent[i]
        if overlaps("gc", t0, t1):
            c = "gc"
        elif overlaps("bus_status", t0, t1):
            c = "bus_thread"
        elif overlaps("status", t0, began[i]):
            c = "loop_status"
        elif overlaps("timer", t0, began[i]):
            c = "loop_timer"
        elif i > 0 and sent[i - 1] > t0:
            c = "backlog"
        elif t1 - began[i] > 0.5 * T:
            c = "own_cpu"
        else:
            c = "wake"
        causes[c] += 1
    gc_ev = iv.get("gc", np.zeros((0, 2)))
    bus = iv.get("bus_status", np.zeros((0, 2)))
    st = iv.get("status", np.zeros((0, 2)))
    return {
        "ticks": int(ok.sum()), "missed": int(missed.size), "causes": dict(causes),
        "lat_p50_us": float(np.percentile(lat[ok], 50) * 1e6) if ok.any() else float("nan"),
        "lat_p99_us": float(np.percentile(lat[ok], 99) * 1e6) if ok.any() else float("nan"),
        "wait_p99_us": float(np.percentile((began - arrived)[ok], 99) * 1e6)
        if ok.any() else float("nan"),
        "own_p99_us": float(np.percentile((sent - began)[ok], 99) * 1e6)
        if ok.any() else float("nan"),
        "missed_wait_med_us": float(np.median((began - arrived)[missed]) * 1e6)
        if missed.size else float("nan"),
        "missed_own_med_us": float(np.median((sent - began)[missed]) * 1e6)
        if missed.size else float("nan"),
        "gc_n": int(gc_ev.shape[0]),
        "gc_max_us": float((gc_ev[:, 1] - gc_ev[:, 0]).max() * 1e6) if gc_ev.size else 0.0,
        "bus_status_n": int(bus.shape[0]),
        "bus_status_p50_us": float(np.median(bus[:, 1] - bus[:, 0]) * 1e6) if bus.size
        else float("nan"),
        "status_p50_us": float(np.median(st[:, 1] - st[:, 0]) * 1e6) if st.size
        else float("nan"),
    }


def line(a: dict) -> str:
    causes = ", ".join(f"{c} {a['causes'].get(c, 0)}" for c in CAUSES)
    return (f"{a['ticks']} ticks, missed {a['missed']} ({causes}); latency p50 "
            f"{a['lat_p50_us']:.0f} p99 {a['lat_p99_us']:.0f} us (wait p99 {a['wait_p99_us']:.0f},"
            f" own p99 {a['own_p99_us']:.0f}; missed ones: wait {a['missed_wait_med_us']:.0f} /"
            f" own {a['missed_own_med_us']:.0f} us median); gc {a['gc_n']} (max "
            f"{a['gc_max_us']:.0f} us), bus status puts {a['bus_status_n']} (p50 "
            f"{a['bus_status_p50_us']:.0f} us), loop status snapshots p50 "
            f"{a['status_p50_us']:.0f} us")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.loop_trace",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("trace", help="the service's FTC_LOOP_TRACE file")
    ap.add_argument("--rate", type=float, default=None,
                    help="telemetry rate (Hz; default: the trace's design rate)")
    a = ap.parse_args(argv)
    trace = json.loads(Path(a.trace).read_text())
    rate = a.rate or (trace.get("meta") or {}).get("rate_hz")
    if not rate:
        print("loop_trace: no --rate and none in the trace", file=sys.stderr)
        return 2
    print(line(attribute(trace, float(rate))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
