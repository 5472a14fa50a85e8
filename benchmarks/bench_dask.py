"""Dask campaigns: two workers against one on the same campaign, on a loopback cluster.

    .venv/bin/python -m benchmarks.bench_dask [--quick] [--workload campaign] [--rates 100 ...]
                                              [--runs N] [--chunk-rows N] [--no-local]
                                              [--hours H]

Starts a ``dask scheduler`` and one ``dask worker`` (one thread; the nanny gives it one BLAS
thread) on 127.0.0.1, runs the workload through ``--scheduler`` (the Python API,
``campaign(..., scheduler=ADDR)``), starts a second worker and runs it again. Before each timed
run every worker has imported the package and loaded the core's compiled kernel (no import or
kernel load in the figure; each worker still makes its own designs, as in any run). Figures:
wall time with one and with two workers, the speed-up (one / two), the workers' CPU during each
run (a loaded machine cannot give two workers two cores: the CPU says whether it did), and for
reference the same workload in this process (``--no-local`` skips it). Both cluster runs must
give the same result (and the local one too): checked, a mismatch is an error.

Workloads: ``campaign`` is ``ftc-eval campaign --quick`` (``--rates``, ``--runs`` and
``--chunk-rows`` resize it; the default 20-row chunks give 42 chunks, small enough to balance on
two workers). ``robustness`` is ``ftc-eval robustness --quick`` on the JSBSim cases
(``--cases``, default ``aerosonde-moderate``; ``--rates``, default 100 Hz): the workload that
needs a cluster, on which issue 13's target is set (two workers >= 1.8 x one); on the FTC
campaign the ratio is printed against it for reference only (no verdict). ``--hours H``
(robustness; default 1) flies at least H no-fault hours per case and rate (``Budget.with_hours``
of the ``--quick`` budget: 4 no-fault chunks of 60 aircraft x 15 s at 100 Hz, beside the
calibration chunk and 4 fault-row chunks), enough chunks to keep two workers busy; the
``--quick`` budget's 0.5 h (2 no-fault chunks) leaves the second worker idle part of the run
(``--hours 0.5``). The run claims nothing when the CPU was shared: the speed-up gets a verdict
only if the one worker got >= 90 % of a core over its run and the two workers together
>= 170 % over theirs (otherwise another process took the cores: "CPU-starved", no verdict).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import ftc_service  # noqa: E402,F401  (single-threaded BLAS before numpy is imported)

# isort: split

import config  # noqa: E402
from benchmarks._common import Figure, Sampler, bench_main, bench_parser, header, load1  # noqa: E402
from ftc_service.evaluation import campaign as cp  # noqa: E402
from ftc_service.evaluation.executor import scheduler_command, worker_command  # noqa: E402
from harness import Proc, free_tcp_port, processes  # noqa: E402

BENCH = "dask"
TARGET = 1.8
START_S = 120.0


def _campaign(args, scheduler: str | None) -> dict:
    kw = {"quick": True, "rates": args.rates, "runs": args.runs, "chunk_rows": args.chunk_rows}
    return cp.campaign(config.load(), quiet=True, scheduler=scheduler, **kw)


def _robustness(args, scheduler: str | None) -> dict:
    from ftc_service.evaluation import robustness as rb
    return rb.robustness(config.load(), quick=True, scheduler=scheduler, quiet=True,
                         cases=args.cases, rates=args.rates,
                         budget=rb.QUICK.with_hours(args.hours))


WORKLOADS = {"campaign": _campaign, "robustness": _robustness}


def _comparable(res: dict) -> str:
    return json.dumps({k: v for k, v in res.items() if k not in ("wall_s", "executor", "jobs")},
                      sort_keys=True)


def _warm() -> int:
    import os

    import ftc_service.evaluation.campaign  # noqa: F401
    import ftc_service.evaluation.robustness  # noqa: F401
    from ftc_service.core import backend
    backend.load()                          # the compiled kernel (from its cache)
    return os.getpid()


def _timed(fn, args, address, sampler: Sampler, pids: dict) -> tuple[float, dict, dict]:
    """(wall s, result, CPU % of each worker process over the run)."""
    t0 = time.monotonic()
    sampler.sample()
    w0 = time.perf_counter()
    res = fn(args, address)
    wall = time.perf_counter() - w0
    sampler.sample()
    t1 = time.monotonic()
    return wall, res, {n: sampler.cpu_percent(n, t0, t1) for n in pids}


def run(args) -> list[Figure]:
    from distributed import Client
    if __name__ != "__main__":
        # run by benchmarks.targets / benchmarks: the workers cannot import this package (it
        # is not installed), so _warm's code goes to them by value
        import cloudpickle  # type: ignore[import-untyped]
        cloudpickle.register_pickle_by_value(sys.modules[__name__])
    header(f"Dask: {args.workload} on 1 and 2 loopback workers")
    fn = WORKLOADS[args.workload]
    if (args.quick or args.workload == "robustness") and args.rates is None:
        args.rates = [100.0]
    what = (f"--quick budget with >= {args.hours:g} no-fault h per case and rate, cases "
            f"{' '.join(args.cases)}" if args.workload == "robustness" else
            f"--quick grid, runs {args.runs or 'default'}, {args.chunk_rows}-row chunks")
    print(f"# workload {args.workload}: {what}, rates {args.rates or 'default'}")
    figs: list[Figure] = []
    local = None
    if not args.no_local:
        ld = load1()
        w0 = time.perf_counter()
        local = fn(args, None)
        wall_local = time.perf_counter() - w0
        print(f"  in this process: {wall_local:.1f} s (load {ld:.2f})", flush=True)
        figs.append(Figure(BENCH, f"{args.workload}: in-process wall time", round(wall_local, 1),
                           "s", load=ld))
    logdir = Path(args.logdir)
    logdir.mkdir(parents=True, exist_ok=True)
    port = free_tcp_port()
    addr = f"tcp://127.0.0.1:{port}"
    sampler = Sampler(interval=0.5)
    with processes(stop_timeout=10.0) as procs:
        sched = Proc(scheduler_command(port), logdir / "scheduler.log")
        procs.append(sched)
        if not sched.wait_log(f"Scheduler at:     {addr}", START_S):
            raise RuntimeError(f"dask scheduler did not start: {sched.log()[-1000:]}")
        client = Client(addr, timeout=10, set_as_default=False)
        try:
            walls, cpus, results = {}, {}, {}
            for n in (1, 2):
                procs.append(Proc(worker_command(addr, str(logdir / f"w{n}")),
                                   logdir / f"worker{n}.log"))
                client.wait_for_workers(n, timeout=START_S)
                pids = {f"worker{i + 1}": pid for i, pid in
                        enumerate(sorted(client.run(_warm).values()))}
                for name, pid in pids.items():
                    sampler.watch(name, pid)
                ld = load1()
                walls[n], results[n], cpus[n] = _timed(fn, args, addr, sampler, pids)
                cpu = ", ".join(f"{v:.0f} %" for v in cpus[n].values())
                print(f"  {n} worker{'s' if n > 1 else ''}: {walls[n]:.1f} s, worker CPU {cpu} "
                      f"(load {ld:.2f})", flush=True)
                figs.append(Figure(BENCH, f"{args.workload} on {n} dask worker(s): wall time",
                                   round(walls[n], 1), "s", load=ld,
                                   note=f"worker CPU {cpu}"))
        finally:
            client.close(timeout=10)
    same = _comparable(results[1]) == _comparable(results[2])
    same_local = local is None or _comparable(local) == _comparable(results[1])
    if not (same and same_local):
        raise RuntimeError("the runs gave different results (1 vs 2 workers: "
                           f"{'same' if same else 'DIFFERENT'}; local vs cluster: "
                           f"{'same' if same_local else 'DIFFERENT'})")
    ratio = walls[1] / walls[2]
    n_chunks = results[2]["executor"].get("chunks")
    chunks = "" if n_chunks is None else f"; {n_chunks} chunks"
    cpu1 = sum(cpus[1].values())
    cpu2 = sum(cpus[2].values())
    starved = not (cpu1 >= 90.0 and cpu2 >= 170.0)     # nan (no sample) counts as starved
    if starved:
        print(f"# the one worker got {cpu1:.0f} % CPU (< 90 %?), the two {cpu2:.0f} % in all "
              "(< 170 %?): the machine did not give them a core each; the speed-up is the "
              "machine's, not the code's: no verdict")
    robust = args.workload == "robustness"
    print(f"# speed-up 2 workers / 1 worker: {ratio:.2f} x (target >= {TARGET} on the robustness "
          f"campaign){chunks}; results identical in every run")
    figs.append(Figure(BENCH, f"{args.workload}: 2 dask workers vs 1 (speed-up)", round(ratio, 2),
                       "x", f">= {TARGET}" + ("" if robust else " (robustness)"),
                       bool(ratio >= TARGET) if robust and not starved else None,
                       note=f"{walls[1]:.1f} s / {walls[2]:.1f} s{chunks}; worker CPU "
                            f"{cpu1:.0f} % alone, {cpu2:.0f} % the two"
                            + ("; CPU-STARVED, not valid" if starved else "")))
    return figs


def build_parser() -> argparse.ArgumentParser:
    ap = bench_parser(__doc__, "100 Hz only (a shorter campaign)")
    ap.add_argument("--workload", choices=sorted(WORKLOADS), default="campaign")
    ap.add_argument("--rates", type=float, nargs="+", default=None,
                    help="campaign rates, Hz (default: the --quick grid's 100 250 1000)")
    ap.add_argument("--runs", type=int, default=None, help="seeds per grid cell (campaign)")
    ap.add_argument("--cases", nargs="+", default=["aerosonde-moderate"],
                    help="robustness cases (default aerosonde-moderate, a JSBSim one)")
    ap.add_argument("--chunk-rows", type=int, default=20, help="rows per chunk (campaign)")
    ap.add_argument("--hours", type=float, default=1.0,
                    help="robustness: no-fault hours per case and rate, at least (default 1; "
                         "the --quick budget's is 0.5)")
    ap.add_argument("--no-local", action="store_true", help="skip the in-process reference")
    ap.add_argument("--logdir", default=str(Path(__file__).resolve().parents[1] / "out" /
                                          "bench_dask"),
                    help="scheduler / worker logs and scratch space")
    return ap


def main(argv: list[str] | None = None) -> int:
    return bench_main(build_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
