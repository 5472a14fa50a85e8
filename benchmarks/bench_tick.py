"""Per-tick compute of the core at batch 1, beside the pymavlink floor of the same tick.

    .venv/bin/python -m benchmarks.bench_tick [--quick] [--rates 100 1000] [--repeat 5]

For each design rate:

* **core** -- ``Core(design, 1).step(y)`` (observer + whitening + SPRT + isolation + MMST bank
  of 9 models + LQG + authority), replaying the measurements of a closed-loop flight from
  ``scenario.run_batch`` (so the core sees the data it sees in flight): all ticks of a no-fault
  flight, and the ticks with a fault declared of a flight with an abrupt aileron fault at 2 s
  (the isolation/classification, bank switching and authority paths run then). Wall time
  (what the loop experiences, preemption by other processes included) and the thread's CPU
  time (compute only) of every tick; for the compiled kernel (the default, issue 13 target
  p99 <= 30 us in every state) and, in the same run, the numpy reference
  (``Core(..., backend="numpy")``).
* **MAVLink floor** -- what any Python MAVLink loop pays per tick with pymavlink, on the bytes
  the simulator really sends: decode of the datagram holding ATTITUDE + AOA_SSA (the service's
  parser: ``parse_buffer``, robust parsing) plus encode + pack of the HIL_ACTUATOR_CONTROLS
  answer (``hil_actuator_controls_encode(...).pack``). The ratio core / floor is printed.
* **service tick in-process** -- the service's whole per-sample path without sockets or the
  event loop: ``MavlinkLink.datagram_received`` -> pairer -> ``Service._on_sample`` ->
  ``Supervisor.on_sample`` -> ``core.step`` -> command encode -> transport (a no-op
  ``sendto``) -> loop statistics (``Supervisor.on_sent``).
* **where the core's time goes** -- each method of the numpy reference and each stage function
  it calls (``whitening.update``, ``sprt.update``, ``isolation.*``, ``mmst.*``) timed by a
  wrapper, inclusive and exclusive, per tick; and the number of Python-level C calls per tick
  (``sys.setprofile``) of the reference and of the kernel path: on 5x5..55x55 matrices a tick
  costs dispatch, not flops.

Each figure is the median over ``--repeat`` repetitions (min-max in brackets).
"""
from __future__ import annotations

import argparse
import asyncio
import collections
import dataclasses
import functools
import os
import sys
import time
from pathlib import Path
from typing import Any

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import ftc_service  # noqa: E402,F401  (single-threaded BLAS before numpy is imported)

# isort: split

import numpy as np  # noqa: E402

import config  # noqa: E402
from benchmarks._common import Figure, bench_main, bench_parser, header, load1, median, pct, spread  # noqa: E402
from ftc_service.core import Core  # noqa: E402
from ftc_service.core.design import design  # noqa: E402
from ftc_service.evaluation.scenario import fault_rows, run_batch  # noqa: E402

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

BENCH = "tick"
P99_TARGET_US = 30.0        # issue 13: core.step p99 at batch 1, every state
FAULT_SPEC = "aileron:abrupt@2:magnitude=0.3"


# ------------------------------------------------------------------------------ data
class _RecordY:
    """run_batch monitor that keeps the measurement of every sample (it observes only)."""

    def __init__(self):
        self.ys: list[np.ndarray] = []

    def update(self, t, res, y, x):
        self.ys.append(np.array(y, float))
        return np.zeros(y.shape[0], bool)


def flight_measurements(d, seconds: float, fault: bool, seed: int = 3) -> np.ndarray:
    """(steps, 1, 5) measurements of one closed-loop flight (run_batch, batch of one)."""
    spec = config.parse_fault_spec(FAULT_SPEC) if fault else None
    rec = _RecordY()
    run_batch(d, fault_rows([spec]), seconds, seed=seed, monitors=[rec])
    return np.stack(rec.ys)


COLD_BYTES = 16 << 20      # what time_core / time_service(cold=True) write between ticks


def time_core(d, ys: np.ndarray, batch: int = 1, fault_only: bool = False, backend=None,
              cold: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Step a fresh core through ``ys`` (steps, B, 5); per-step (wall, thread CPU) time in
    microseconds, the step and the reading of ``u`` and ``events`` (what every caller reads each
    tick: the kernel's result slices a field when it is first read). Wall time includes
    preemption by other processes; CPU time does not.
    ``fault_only``: keep only the ticks that end with a fault declared (row 0).
    ``backend``: None the compiled kernel (the default), "numpy" the reference.
    ``cold``: the caches flushed before each step, as in :func:`time_service`."""
    core = Core(d, batch, backend=backend)
    junk = np.ones(COLD_BYTES // 8) if cold else None
    wall = np.empty(len(ys))
    cpu = np.empty(len(ys))
    keep = np.ones(len(ys), bool)
    clock = time.perf_counter_ns
    tclock = time.thread_time_ns
    for k, y in enumerate(ys):
        if junk is not None:
            junk += 1.0
        c0 = tclock()
        t0 = clock()
        res = core.step(y)
        _read = (res.u, res.events)  # what every tick reads (the kernel's fields are lazy)
        t1 = clock()
        cpu[k] = (tclock() - c0) * 1e-3
        wall[k] = (t1 - t0) * 1e-3
        keep[k] = bool(res.fault[0])
    if fault_only:
        if not keep.any():
            raise RuntimeError("the fault flight declared no fault")
        return wall[keep], cpu[keep]
    return wall, cpu


def tiny_op_us(n: int = 20000) -> float:
    """Wall time of one numpy call on (1, 5) arrays (np.where): the machine's dispatch unit."""
    a = np.zeros((1, 5))
    m = np.ones(1, bool)[:, None]
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter_ns()
        for _ in range(n):
            np.where(m, a, a)
        best = min(best, (time.perf_counter_ns() - t0) / n * 1e-3)
    return best


# ------------------------------------------------------------------------------ MAVLink floor
def sim_datagram(codec, k: int, rate: float, y) -> bytes:
    """The datagram the simulator sends for sample k: ATTITUDE + AOA_SSA frames, bundled."""
    t = k / rate
    att = mavlink2.MAVLink_attitude_message(int(round(t * 1e3)), y[3], 0.0, y[4], y[1], 0.0, y[2])
    ssa = mavlink2.MAVLink_aoa_ssa_message(int(round(k * 1e6 / rate)), 0.0, float(np.degrees(y[0])))
    bufs = []
    for m in (att, ssa):
        bufs.append(m.pack(codec))
        codec.seq = (codec.seq + 1) % 256
    return b"".join(bufs)


def time_mavlink(n: int, rate: float, ys: np.ndarray) -> dict[str, np.ndarray]:
    """Per-tick decode (2 messages) and encode+pack (1 message) times, microseconds."""
    sim = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    grams = [sim_datagram(sim, k, rate, ys[k % len(ys), 0]) for k in range(n)]
    parser = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    parser.robust_parsing = True
    codec = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    controls = [0.0] * 16
    dec = np.empty(n)
    enc = np.empty(n)
    clock = time.perf_counter_ns
    for k, g in enumerate(grams):
        t0 = clock()
        msgs = parser.parse_buffer(g)
        t1 = clock()
        controls[0] = 0.01 * (k % 7)
        buf = codec.hil_actuator_controls_encode(int(k * 1e6 / rate), controls, 0, 0).pack(codec)
        t2 = clock()
        dec[k] = (t1 - t0) * 1e-3
        enc[k] = (t2 - t1) * 1e-3
        if k == 0:
            assert [m.get_type() for m in msgs] == ["ATTITUDE", "AOA_SSA"], msgs
            assert len(buf) > 0
    return {"decode": dec, "encode": enc, "both": dec + enc}


# ------------------------------------------------------------------------------ offline service
class _NullTransport(asyncio.DatagramTransport):
    """Counts what the link would send (no socket)."""

    def __init__(self):
        super().__init__()
        self.sent = 0

    def sendto(self, data, addr=None):
        self.sent += 1

    def get_write_buffer_size(self):
        return 0


def offline_service(d, rate: float):
    """A ``Service`` wired to a ``MavlinkLink`` with a no-op transport (no sockets, no loop
    running): feed it datagrams with ``link.datagram_received(data, addr)``."""
    from ftc_service.link import LinkURL, MavlinkLink
    from ftc_service.service import Service
    cfg = d.cfg
    # lockstep: the replay runs at its own pace, so the vehicle-clock lateness (a real-time
    # stall detector) must not kick in; the tick path is otherwise the same
    cfg = dataclasses.replace(cfg, service=dataclasses.replace(cfg.service, rate_hz=rate))
    svc = Service(cfg, LinkURL("udpin", "127.0.0.1", 9), "bench", lockstep=True)
    loop = asyncio.new_event_loop()          # only its clock is used
    svc.loop = loop
    svc._stop = asyncio.Event()
    # the supervisor's own start: a configured rate designs at once (here: this design)
    assert [type(a).__name__ for a in svc.sup.start()] == ["StartDesign"]
    svc.sup.on_design_ready(d, Core(d, 1), loop.time())
    mc = cfg.mavlink
    link = MavlinkLink(svc.url, system_id=mc.system_id, on_sample=svc._on_sample,
                       component_id=mc.service_component, vehicle_component=mc.vehicle_component)
    link.transport = _NullTransport()
    link.peer = ("127.0.0.1", 9)
    link.pairer.set_period(1.0 / rate)
    svc.link = link
    return svc, loop


def time_service(d, rate: float, ys: np.ndarray, cold: bool = False) -> np.ndarray:
    """Per-sample wall time of the service's in-process path, microseconds. ``cold``: a
    :data:`COLD_BYTES` array is written between samples (outside the timing), so each tick
    starts with its caches flushed, as in the real loop, where the simulator and other
    processes run between two ticks."""
    import logging
    logging.getLogger("ftc_service").setLevel(logging.ERROR)
    svc, loop = offline_service(d, rate)
    sim = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    grams = [sim_datagram(sim, k, rate, ys[k, 0]) for k in range(len(ys))]
    addr = ("127.0.0.1", 14555)
    out = np.empty(len(grams))
    clock = time.perf_counter_ns
    junk = np.ones(COLD_BYTES // 8) if cold else None
    try:
        for k, g in enumerate(grams):
            if junk is not None:
                junk += 1.0
            t0 = clock()
            svc.link.datagram_received(g, addr)
            out[k] = (clock() - t0) * 1e-3
        assert svc.link.transport.sent == len(grams), (svc.link.transport.sent, len(grams))
    finally:
        loop.close()
    return out


# ------------------------------------------------------------------------------ breakdown
class _Prof:
    """Inclusive / exclusive wall time of wrapped functions, with a call stack."""

    def __init__(self):
        self.incl: collections.Counter[str] = collections.Counter()
        self.excl: collections.Counter[str] = collections.Counter()
        self.calls: collections.Counter[str] = collections.Counter()
        self.parent: dict[str, str] = {}
        self.stack: list[list] = []       # [name, child time]

    def wrap(self, name: str, fn):
        prof = self
        clock = time.perf_counter_ns

        @functools.wraps(fn)
        def w(*a, **k):
            prof.stack.append([name, 0])
            t0 = clock()
            try:
                return fn(*a, **k)
            finally:
                dt = clock() - t0
                _, child = prof.stack.pop()
                prof.incl[name] += dt
                prof.excl[name] += dt - child
                prof.calls[name] += 1
                if prof.stack:
                    prof.stack[-1][1] += dt
                    prof.parent.setdefault(name, prof.stack[-1][0])
        return w


def breakdown(d, ys: np.ndarray) -> tuple[list[tuple], float, tuple[float, float]]:
    """[(name, parent, incl_us, excl_us, calls) per tick], step_us per tick, C calls per tick."""
    from ftc_service.core import isolation, mmst, sprt, whitening
    prof = _Prof()
    saved: list[tuple[Any, str, Any]] = []      # (owner, name, original) to restore
    # the Core methods the step calls (whatever the current structure of core.py is)
    skip = {"__init__", "_fresh_state", "_initial", "reset", "y_pred", "_step_kernel"}
    for name, fn in list(vars(Core).items()):
        if callable(fn) and not name.startswith("__") and name not in skip:
            saved.append((Core, name, fn))
            setattr(Core, name, prof.wrap(f"Core.{name}", fn))
    for mod in (whitening, sprt, isolation, mmst):
        for name in ("update", "estimate", "classify", "index_update", "select"):
            fn = getattr(mod, name, None)
            if fn is not None and callable(fn):
                saved.append((mod, name, fn))
                setattr(mod, name, prof.wrap(f"{mod.__name__.rsplit('.', 1)[1]}.{name}", fn))
    try:
        core = Core(d, 1, backend="numpy")
        for y in ys:
            core.step(y)
    finally:
        for owner, name, fn in saved:
            setattr(owner, name, fn)
    # C-level calls per tick (numpy functions and methods, builtins; operators such as @, +,
    # indexing are not reported by the profiler hook) in a second, unwrapped pass
    n_c = [0, 0]
    sub = ys[: min(len(ys), 2000)]
    for i, backend in enumerate(("numpy", None)):
        core2 = Core(d, 1, backend=backend)

        def count(frame, event, arg, i=i):
            if event == "c_call":
                n_c[i] += 1
        sys.setprofile(count)
        try:
            for y in sub:
                core2.step(y)
        finally:
            sys.setprofile(None)
    n = len(ys)
    step_us = prof.incl["Core.step"] / n * 1e-3
    rows = []
    for name in prof.incl:
        rows.append((name, prof.parent.get(name, ""), prof.incl[name] / n * 1e-3,
                     prof.excl[name] / n * 1e-3, prof.calls[name] / n))
    rows.sort(key=lambda r: -r[2])
    return rows, step_us, (n_c[0] / len(sub), n_c[1] / len(sub))


# ------------------------------------------------------------------------------ main
def run(args) -> list[Figure]:
    figs: list[Figure] = []
    header("per-tick compute of the core at batch 1, and the pymavlink floor")
    cfg = config.load()
    seconds = 4.0 if args.quick else 10.0
    repeat = args.repeat or (2 if args.quick else 5)
    for rate in args.rates:
        d = design(cfg, rate)
        steps_note = f"{len(d.bank)} models, bank state {int(sum(b.na for b in d.bank))}"
        flights = {"no fault": flight_measurements(d, seconds, False),
                   "fault declared": flight_measurements(d, seconds, True)}
        n = len(flights["no fault"])
        print(f"# design {rate:g} Hz ({steps_note}); replaying {n} samples ({seconds:g} s) "
              f"of each flight, {repeat} repetitions; figures: median (min-max) of repetitions")
        print(f"{'path':<44} {'p50_us':>16} {'p99_us':>16} {'max_us':>10}  load")
        res: dict[str, tuple[list, list]] = {}

        def show(label, p50s, p99s, mx, res=res):
            res[label] = (p50s, p99s)
            print(f"{label:<44} {spread(p50s):>16} {spread(p99s):>16} {max(mx):10.0f}  "
                  f"{load1():.2f}", flush=True)

        for fname, ys in flights.items():
            for backend, what in ((None, ""), ("numpy", " (numpy reference)")):
                p50s, p99s, mx, c50s, c99s, cmx = [], [], [], [], [], []
                for _ in range(repeat):
                    t, c = time_core(d, ys, fault_only=fname == "fault declared",
                                     backend=backend)
                    p50s.append(pct(t, 50))
                    p99s.append(pct(t, 99))
                    mx.append(float(t.max()))
                    c50s.append(pct(c, 50))
                    c99s.append(pct(c, 99))
                    cmx.append(float(c.max()))
                show(f"core.step{what}, {fname}", p50s, p99s, mx)
                show("  (thread CPU time of the same ticks)", c50s, c99s, cmx)
                res[f"cpu{what} {fname}"] = (c50s, c99s)
                if backend is None and fname == "no fault":
                    cold = [time_core(d, ys, backend=backend, cold=True)[0]
                            for _ in range(repeat)]
                    show(f"  same, {COLD_BYTES >> 20} MB written between ticks (cold)",
                         [pct(t, 50) for t in cold], [pct(t, 99) for t in cold],
                         [float(t.max()) for t in cold])
        m50: dict[str, list[float]] = {k: [] for k in ("decode", "encode", "both")}
        m99: dict[str, list[float]] = {k: [] for k in ("decode", "encode", "both")}
        mmx: dict[str, list[float]] = {k: [] for k in ("decode", "encode", "both")}
        for _ in range(repeat):
            tm = time_mavlink(n, rate, flights["no fault"])
            for k, v in tm.items():
                m50[k].append(pct(v, 50))
                m99[k].append(pct(v, 99))
                mmx[k].append(float(v.max()))
        show("pymavlink decode ATTITUDE+AOA_SSA", m50["decode"], m99["decode"], mmx["decode"])
        show("pymavlink encode HIL_ACTUATOR_CONTROLS", m50["encode"], m99["encode"],
             mmx["encode"])
        show("pymavlink floor (decode + encode)", m50["both"], m99["both"], mmx["both"])
        sp50, sp99, smx = [], [], []
        for _ in range(repeat):
            t = time_service(d, rate, flights["no fault"])
            sp50.append(pct(t, 50))
            sp99.append(pct(t, 99))
            smx.append(float(t.max()))
        show("service tick in-process (no fault)", sp50, sp99, smx)
        cp50, cp99, cmx2 = [], [], []
        for _ in range(repeat):
            t = time_service(d, rate, flights["no fault"], cold=True)
            cp50.append(pct(t, 50))
            cp99.append(pct(t, 99))
            cmx2.append(float(t.max()))
        show(f"  same, {COLD_BYTES >> 20} MB written between ticks (cold)", cp50, cp99, cmx2)

        c50 = median(res["core.step, no fault"][0])
        c99 = median(res["core.step, no fault"][1])
        f50 = median(res["pymavlink floor (decode + encode)"][0])
        f99 = median(res["pymavlink floor (decode + encode)"][1])
        k50 = median(res["core.step, fault declared"][0])
        k99 = median(res["core.step, fault declared"][1])
        s50, s99 = median(sp50), median(sp99)
        cc99 = median(res["cpu no fault"][1])
        kc99 = median(res["cpu fault declared"][1])
        n50 = median(res["core.step (numpy reference), no fault"][0])
        n99 = median(res["core.step (numpy reference), no fault"][1])
        nk50 = median(res["core.step (numpy reference), fault declared"][0])
        nk99 = median(res["core.step (numpy reference), fault declared"][1])
        period = 1e6 / rate
        print(f"# ratio core / pymavlink floor: p50 {c50 / f50:.1f}x, p99 {c99 / f99:.1f}x; "
              f"service in-process / core: p50 {s50 / c50:.2f}x; "
              f"core p99 / period ({period:.0f} us): {c99 / period:.2f}; numpy reference / "
              f"kernel: p50 {n50 / c50:.1f}x (no fault), {nk50 / k50:.1f}x (fault declared)")
        tag = f"{rate:g} Hz design"
        figs += [
            Figure(BENCH, f"core tick batch 1 p50, no fault ({tag})", round(c50, 1), "us",
                   note=f"numpy reference {n50:.0f} us"),
            Figure(BENCH, f"core tick batch 1 p99, no fault ({tag})", round(c99, 1), "us",
                   f"<= {P99_TARGET_US:g} us", bool(c99 <= P99_TARGET_US),
                   note=f"{c99 / period:.2f} of a period (wall time, preemption included); "
                        f"numpy reference {n99:.0f} us"),
            Figure(BENCH, f"core tick batch 1 p99 CPU time, no fault ({tag})", round(cc99, 1),
                   "us", note="excludes preemption"),
            Figure(BENCH, f"core tick batch 1 p50, fault declared ({tag})", round(k50, 1), "us",
                   note=f"numpy reference {nk50:.0f} us"),
            Figure(BENCH, f"core tick batch 1 p99, fault declared ({tag})", round(k99, 1), "us",
                   f"<= {P99_TARGET_US:g} us", bool(k99 <= P99_TARGET_US),
                   note=f"{k99 / period:.2f} of a period (wall time, preemption included); "
                        f"numpy reference {nk99:.0f} us"),
            Figure(BENCH, f"core tick batch 1 p99 CPU time, fault declared ({tag})", round(kc99, 1),
                   "us", note="excludes preemption"),
            Figure(BENCH, f"pymavlink decode+encode p50 / p99 ({tag})",
                   f"{f50:.0f} / {f99:.0f}", "us"),
            Figure(BENCH, f"ratio core / pymavlink floor, p50 ({tag})", round(c50 / f50, 2), "x"),
            Figure(BENCH, f"service tick in-process p50 / p99 ({tag})",
                   f"{s50:.0f} / {s99:.0f}", "us",
                   note=f"caches flushed between ticks ({COLD_BYTES >> 20} MB written): "
                        f"{median(cp50):.0f} / {median(cp99):.0f} us"),
        ]

    # where the time goes (at the last rate; the cost does not depend on the rate)
    d = design(cfg, args.rates[-1])
    ys = flight_measurements(d, seconds, True)
    rows, step_us, (c_calls, k_calls) = breakdown(d, ys)
    op = tiny_op_us()
    nbank = int(sum(b.na for b in d.bank))
    print(f"\n# where the numpy reference's time goes ({args.rates[-1]:g} Hz design, flight with "
          f"the fault, {len(ys)} ticks; wrapper overhead included): step {step_us:.0f} us/tick; "
          f">= {c_calls:.0f} numpy/builtin calls per tick (operators not counted; the compiled "
          f"kernel's path: {k_calls:.0f}, one of them the kernel); one numpy "
          f"call on a (1,5) array costs {op:.2f} us on this machine now; the largest product "
          f"is (1x{nbank})(x{nbank}x{nbank}) = {nbank * nbank} multiply-adds")
    print(f"{'function':<28} {'inside':<24} {'incl_us/tick':>12} {'excl_us/tick':>12} "
          f"{'calls/tick':>10}")
    for name, parent, incl, excl, calls in rows:
        print(f"{name:<28} {parent:<24} {incl:12.1f} {excl:12.1f} {calls:10.2f}")
    figs.append(Figure(BENCH, "numpy/builtin calls per core tick (lower bound)", round(c_calls),
                       "calls", note=f"numpy reference; one tiny numpy call = {op:.2f} us now; "
                                     f"kernel path {k_calls:.0f}"))
    return figs


def build_parser() -> argparse.ArgumentParser:
    ap = bench_parser(__doc__, "shorter flights, 2 repetitions")
    ap.add_argument("--rates", type=float, nargs="+", default=[100.0, 1000.0],
                    help="design rates in Hz (default 100 1000)")
    ap.add_argument("--repeat", type=int, default=0, help="repetitions (default 5, quick 2)")
    return ap


def main(argv: list[str] | None = None) -> int:
    return bench_main(build_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
