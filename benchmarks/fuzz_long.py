"""One million hostile datagrams against both UDP endpoints (not part of the test suite).

    .venv/bin/python benchmarks/fuzz_long.py                  # 1,000,000 datagrams (~4 min)
    .venv/bin/python benchmarks/fuzz_long.py --n 100000       # shorter
    .venv/bin/python -m benchmarks.fuzz_long --json-out out/fuzz_long.json

The same drivers and the same checks as ``tests/test_fuzz_service.py`` and
``tests/test_fuzz_sim.py`` (``tests/fuzztools.py``), at length: a quarter of the datagrams each
to the service unsigned, the service signed, the simulator unsigned, the simulator signed, over
loopback UDP. Every run must pass the checks (no crash, every legitimate sample answered once
and nothing else, the core never sees a non-finite or rejected value, the simulator flies only
legitimate commands, every datagram accounted once). Prints datagrams/s and the counters.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for p in (ROOT, ROOT / "tests"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

import ftc_service  # noqa: E402,F401  (single-threaded BLAS before numpy is imported)

import fuzztools as F  # noqa: E402
import test_fuzz_service  # noqa: E402
import test_fuzz_sim  # noqa: E402


def _loadavg() -> float:
    try:
        return os.getloadavg()[0]
    except OSError:
        return float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1_000_000, help="datagrams in all (default 1e6)")
    ap.add_argument("--burst", type=int, default=50,
                    help="hostile datagrams before each legitimate one (default 50)")
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--json-out", metavar="FILE")
    args = ap.parse_args(argv)
    quarter = max(args.n // 4, 1000)
    runs = [("service", False), ("service", True), ("sim", False), ("sim", True)]
    out = {"n": 4 * quarter, "burst": args.burst, "runs": []}
    total_sent = 0
    total_s = 0.0
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        for i, (endpoint, signed) in enumerate(runs):
            d = os.path.join(tmp, f"run{i}")
            os.makedirs(d)
            secret = F.SECRET if signed else None
            t0 = time.monotonic()
            if endpoint == "service":
                res = F.fuzz_service(quarter, seed=args.seed + i, secret=secret, burst=args.burst,
                                     tmpdir=d, timeout_s=3600)
                check = test_fuzz_service.check
            else:
                res = F.fuzz_sim(quarter, seed=args.seed + i, secret=secret, burst=args.burst,
                                 tmpdir=d, timeout_s=3600)
                check = test_fuzz_sim.check
            wall = time.monotonic() - t0
            try:
                check(res, signed)
                verdict = "checks passed"
            except AssertionError as exc:
                ok = False
                verdict = f"CHECK FAILED: {exc}"
            total_sent += res.sent
            total_s += res.seconds
            if endpoint == "service":
                c = res.counters
                counters = {"datagrams_in": c["datagrams_in"],
                            "datagrams_used": c["datagrams_used"],
                            "unused": {k[7:]: v for k, v in sorted(c.items())
                                       if k.startswith("unused_")}}
            else:
                c = res.counters
                counters = {"rx_datagrams": c["rx_datagrams"], "commands": c["commands"]["hil"],
                            "dropped": dict(sorted(c["dropped"].items()))}
            name = f"{endpoint} {'signed' if signed else 'unsigned'}"
            print(f"{name:18s} {res.sent:8d} datagrams ({res.hostile} hostile, {res.legit} "
                  f"legitimate) in {res.seconds:6.1f} s: {res.rate:7.0f} datagrams/s "
                  f"(load {_loadavg():.2f}); {verdict}")
            print(f"{'':18s} counters {json.dumps(counters)}")
            print(f"{'':18s} categories {json.dumps(dict(sorted(res.categories.items())))}")
            out["runs"].append({"endpoint": endpoint, "signed": signed, "sent": res.sent,
                                "hostile": res.hostile, "legit": res.legit,
                                "seconds": res.seconds, "wall_s": wall, "rate": res.rate,
                                "counters": counters, "categories": res.categories,
                                "verdict": verdict})
            sys.stdout.flush()
    out["total_sent"] = total_sent
    out["rate"] = total_sent / total_s if total_s else float("nan")
    print(f"total {total_sent} datagrams in {total_s:.1f} s of fuzzing: {out['rate']:.0f} "
          f"datagrams/s; {'all checks passed' if ok else 'SOME CHECKS FAILED'}")
    if args.json_out:
        Path(args.json_out).parent.mkdir(parents=True, exist_ok=True)
        with open(args.json_out, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
