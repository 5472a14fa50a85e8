"""A Zenoh subscriber process for the benchmarks: ``live`` (counts samples) or ``sleep`` (its
callback sleeps, a stalled ground station that keeps its session open).

    python -m benchmarks._subscriber --connect tcp/127.0.0.1:PORT [--mode live|sleep]
                                     [--sleep-s 5] [--prefix ftc]

Client mode (like ``ftc-monitor``), subscribed to ``<prefix>/*/status`` and ``<prefix>/*/alert``.
Prints ``ready`` once subscribed, ``first <key>`` at the first sample, and the counts at exit
(SIGTERM or SIGINT).
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--mode", choices=["live", "sleep"], default="live")
    ap.add_argument("--sleep-s", type=float, default=5.0)
    ap.add_argument("--prefix", default="ftc")
    a = ap.parse_args(argv)

    import zenoh

    from ftc_service.bus import zenoh_config

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    counts = {"status": 0, "alert": 0, "bytes": 0}
    first = threading.Event()

    def cb(sample):
        key = str(sample.key_expr)
        counts["status" if key.endswith("/status") else "alert"] += 1
        counts["bytes"] += len(sample.payload.to_bytes())
        if not first.is_set():
            first.set()
            print(f"first {key}", flush=True)
        if a.mode == "sleep":
            time.sleep(a.sleep_s)

    deadline = time.monotonic() + 30
    while True:
        try:
            session = zenoh.open(zenoh_config("client", connect=[a.connect]))
            break
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)
    subs = [session.declare_subscriber(f"{a.prefix}/*/status", cb),
            session.declare_subscriber(f"{a.prefix}/*/alert", cb)]
    print("ready", flush=True)
    while not stop.wait(0.2):
        pass
    print(f"counts status={counts['status']} alert={counts['alert']} bytes={counts['bytes']}",
          flush=True)
    for s in subs:
        try:
            s.undeclare()
        except Exception:
            pass
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
