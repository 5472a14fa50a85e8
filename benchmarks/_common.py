"""Shared helpers of the benchmark scripts: machine context, percentiles, figures, process
sampling. Ports and child processes are the shared ``harness`` package (as in the tests).

Every figure is printed with the 1-minute load average at the moment it was measured (the
machines here are small and shared); ``Figure`` records are collected by ``python -m
benchmarks`` into one table of figures against their targets.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:          # `python benchmarks/x.py` puts benchmarks/ first
    sys.path.insert(0, str(ROOT))

import ftc_service  # noqa: E402,F401  (single-threaded BLAS before numpy is imported)

# isort: split
import numpy as np  # noqa: E402

CLK_TCK = os.sysconf("SC_CLK_TCK")


# ------------------------------------------------------------------------------ context
def load1() -> float:
    return os.getloadavg()[0]


def loadavg() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def git_state() -> str:
    """Commit of the tree measured, with '+dirty' when package code differs from it."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, text=True,
                              capture_output=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "ftc_service",
                                "sim_bridge", "config"], cwd=ROOT, text=True,
                               capture_output=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def header(title: str) -> None:
    print(f"\n== {title}")
    print(f"# {_dt.datetime.now().isoformat(timespec='seconds')}, {os.cpu_count()} CPUs, "
          f"python {platform.python_version()}, numpy {np.__version__}, tree {git_state()}, "
          f"load average {loadavg()}", flush=True)


def pct(a, q) -> float:
    a = np.asarray(a, float)
    a = a[np.isfinite(a)]
    return float(np.percentile(a, q)) if a.size else float("nan")


def median(vals) -> float:
    v = [x for x in vals if x is not None and np.isfinite(x)]
    return float(np.median(v)) if v else float("nan")


def spread(vals, fmt="{:.0f}") -> str:
    """'median (min-max)' of repeated figures."""
    v = [x for x in vals if x is not None and np.isfinite(x)]
    if not v:
        return "n/a"
    if len(v) == 1:
        return fmt.format(v[0])
    return f"{fmt.format(np.median(v))} ({fmt.format(min(v))}-{fmt.format(max(v))})"


# ------------------------------------------------------------------------------ figures
@dataclass
class Figure:
    """One measured figure, optionally against a target."""
    bench: str
    name: str
    value: float | str                   # a number, or "p50 / p99" style text
    unit: str
    target: str = ""
    met: bool | None = None              # None: no target
    load: float = field(default_factory=load1)
    note: str = ""

    def line(self) -> str:
        verdict = "" if self.met is None else ("MET" if self.met else "MISSED")
        v = f"{self.value:.4g}" if isinstance(self.value, float) else str(self.value)
        return (f"{self.name:<58} {v:>10} {self.unit:<10} {self.target:<18} {verdict:<7} "
                f"load {self.load:.2f}  {self.note}")


def print_figures(figs: list[Figure]) -> None:
    print(f"{'figure':<58} {'value':>10} {'unit':<10} {'target':<18} {'':<7}")
    for f in figs:
        print(f.line())


def figures_json(figs: list[Figure]) -> list[dict]:
    return [asdict(f) for f in figs]


def write_json(path: str | Path, figs: list[Figure], extra: dict | None = None) -> None:
    out = {"date": _dt.datetime.now().isoformat(timespec="seconds"), "tree": git_state(),
           "cpus": os.cpu_count(), "figures": figures_json(figs)}
    if extra:
        out.update(extra)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(out, indent=1, default=float))


def markdown(figs: list[Figure]) -> str:
    """The figures as a Markdown table."""
    out = ["| figure | value | target | met? | load (1 min) | note |",
           "|---|---|---|---|---|---|"]
    for f in figs:
        v = f"{f.value:.4g}" if isinstance(f.value, float) else str(f.value)
        verdict = "" if f.met is None else ("**met**" if f.met else "**missed**")
        out.append(f"| {f.name} | {v} {f.unit} | {f.target} | {verdict} | {f.load:.2f} | "
                   f"{f.note} |")
    return "\n".join(out)


# ------------------------------------------------------------------------------ runners
def run_benchmarks(plan: list[tuple[str, list[str]]]) -> tuple[list[Figure], list[str]]:
    """Run ``benchmarks.bench_<name>`` with its arguments for every (name, argv) of ``plan``,
    in order, each timed on stdout; returns the figures and the names of the benchmarks that
    raised (their traceback printed: one broken benchmark must not hide the others')."""
    import importlib
    figs: list[Figure] = []
    failed: list[str] = []
    for name, argv in plan:
        mod = importlib.import_module(f"benchmarks.bench_{name}")
        args = mod.build_parser().parse_args(argv)
        t0 = time.monotonic()
        try:
            figs += mod.run(args)
        except Exception:
            failed.append(name)
            traceback.print_exc()
        print(f"# {name}: {time.monotonic() - t0:.0f} s, load average {loadavg()}", flush=True)
    return figs, failed


def finish(figs: list[Figure], failed: list[str], as_markdown: bool, json_out: str | None,
           stem: str, extra: dict) -> int:
    """A runner's tail: targets met and missed, failed benchmarks, the Markdown table (if
    asked), the JSON file (``json_out``, default ``out/<stem>-<date>.json``, with ``extra``).
    Returns the exit status: 1 if a benchmark failed."""
    missed = [f.name for f in figs if f.met is False]
    print(f"# targets: {sum(f.met is True for f in figs)} met, {len(missed)} missed"
          + (": " + "; ".join(missed) if missed else ""))
    if failed:
        print(f"# FAILED benchmarks: {', '.join(failed)}")
    if as_markdown:
        print()
        print(markdown(figs))
    path = json_out or str(Path(__file__).resolve().parents[1] / "out" /
                           f"{stem}-{_dt.datetime.now():%Y%m%d-%H%M%S}.json")
    write_json(path, figs, {**extra, "failed": failed})
    print(f"# figures written to {path}")
    return 1 if failed else 0


# ------------------------------------------------------------------------------ entry points
def bench_parser(doc: str | None, quick_help: str) -> argparse.ArgumentParser:
    """The parser every benchmark starts from: its docstring's first line and ``--quick`` (the
    short version ``python -m benchmarks --quick`` runs)."""
    ap = argparse.ArgumentParser(description=(doc or "").splitlines()[0])
    ap.add_argument("--quick", action="store_true", help=quick_help)
    return ap


def bench_main(build_parser: Callable[[], argparse.ArgumentParser],
               run: Callable[[argparse.Namespace], list[Figure]], argv: list[str] | None) -> int:
    """``main`` of one benchmark run alone: parse, run, print its figures."""
    args = build_parser().parse_args(argv)
    figs = run(args)
    print()
    print_figures(figs)
    return 0


# ------------------------------------------------------------------------------ processes
def proc_cpu_s(pid: int) -> float | None:
    """utime + stime of a process (all threads), seconds; None if it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / CLK_TCK    # fields 14, 15 of stat(5)


def tcp_queues(port: int) -> dict:
    """Sum of tx_queue / rx_queue bytes of the IPv4/6 loopback TCP sockets with local port
    ``port`` (the server side) and with remote port ``port`` (the clients)."""
    out = {"server_tx": 0, "server_rx": 0, "client_tx": 0, "client_rx": 0, "conns": 0}
    for path in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(path).read_text().splitlines()[1:]
        except OSError:
            continue
        for ln in lines:
            f = ln.split()
            if len(f) < 5 or f[3] != "01":          # ESTABLISHED only
                continue
            lport = int(f[1].rsplit(":", 1)[1], 16)
            rport = int(f[2].rsplit(":", 1)[1], 16)
            tx, rx = (int(v, 16) for v in f[4].split(":"))
            if lport == port:
                out["server_tx"] += tx
                out["server_rx"] += rx
                out["conns"] += 1
            elif rport == port:
                out["client_tx"] += tx
                out["client_rx"] += rx
    return out


class Sampler(threading.Thread):
    """Samples (monotonic time, CPU seconds of each pid, tcp queues of a port) periodically."""

    def __init__(self, interval: float = 0.25, tcp_port: int | None = None):
        super().__init__(daemon=True, name="bench-sampler")
        self.interval = interval
        self.tcp_port = tcp_port
        self.pids: dict[str, int] = {}
        self.rows: list[tuple[float, dict, dict | None]] = []
        self._halt = threading.Event()

    def watch(self, name: str, pid: int) -> None:
        self.pids[name] = pid

    def sample(self) -> tuple[float, dict, dict | None]:
        t = time.monotonic()
        cpu = {n: proc_cpu_s(p) for n, p in list(self.pids.items())}
        q = tcp_queues(self.tcp_port) if self.tcp_port else None
        row = (t, cpu, q)
        self.rows.append(row)
        return row

    def run(self) -> None:
        while not self._halt.wait(self.interval):
            self.sample()

    def halt(self) -> None:
        self._halt.set()
        self.join(timeout=5)

    def cpu_percent(self, name: str, t0: float, t1: float) -> float:
        """CPU % of one core used by ``name`` between the samples nearest t0 and t1."""
        rows = [(t, v) for t, c, _ in self.rows if (v := c.get(name)) is not None]
        if len(rows) < 2:
            return float("nan")
        a = min(rows, key=lambda r: abs(r[0] - t0))
        b = min(rows, key=lambda r: abs(r[0] - t1))
        if b[0] <= a[0]:
            return float("nan")
        return 100.0 * (b[1] - a[1]) / (b[0] - a[0])

    def max_queue(self, key: str, t0: float = -1e18, t1: float = 1e18) -> int:
        vals = [q[key] for t, _, q in self.rows if q is not None and t0 <= t <= t1]
        return max(vals) if vals else 0

