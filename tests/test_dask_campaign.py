"""Campaign chunks on a real Dask cluster on 127.0.0.1 (a ``dask scheduler`` and two
``dask worker`` processes): the same result as in this process, a worker SIGKILLed mid-run is a
re-run chunk and the same result, an unreachable scheduler is a one-line error, chunks that
cannot run are an error naming how many; and the executors' ordering and error contract."""
from __future__ import annotations

import itertools
import json
import os
import signal
import socket
import subprocess
import sys
import threading
from dataclasses import dataclass
from typing import TypedDict

import numpy as np
import pytest

import config
from ftc_service.evaluation import campaign as cp
from ftc_service.evaluation.executor import (
    DaskCluster,
    ExecutorError,
    InProcess,
    LocalProcesses,
    Progress,
    scheduler_command,
    worker_command,
)
from harness import Proc, free_tcp_port, processes, wait_for


class _Small(TypedDict):
    quick: bool
    rates: list[float]
    runs: int
    chunk_rows: int


# 100 Hz only, one seed per cell, 25-row chunks: 4 calibration + 4 no-fault + 1 FTC + 1
# nominal + 1 compound (sensor and simultaneous faults) chunks (11), about 5 s of CPU in all
SMALL: _Small = {"quick": True, "rates": [100.0], "runs": 1, "chunk_rows": 25}
START_S = 120.0               # a process of the cluster up (generous: 2 loaded cores)


def _stop(p: Proc) -> None:
    """Stop a dask process and whatever it started (the nanny's worker: same group)."""
    try:
        p.stop(timeout=10.0)
    finally:
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


def _start_scheduler(tmp, procs: list) -> tuple[str, Proc]:
    port = free_tcp_port()
    p = Proc(scheduler_command(port), tmp / "scheduler.log")
    procs.append(p)
    addr = f"tcp://127.0.0.1:{port}"
    wait_for(lambda: f"Scheduler at:     {addr}" in p.log() or p.poll() is not None,
             START_S, 0.1, "the dask scheduler to listen")
    assert p.poll() is None, p.log()[-2000:]
    return addr, p


@dataclass
class Cluster:
    address: str
    client: object              # a distributed.Client of the test, to look at the cluster
    scheduler: Proc
    workers: list


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    from distributed import Client
    tmp = tmp_path_factory.mktemp("dask")
    with processes() as procs:
        try:
            addr, sched = _start_scheduler(tmp, procs)
            workers = []
            for i in range(2):
                w = Proc(worker_command(addr, str(tmp / f"w{i}")), tmp / f"worker{i}.log")
                procs.append(w)
                workers.append(w)
            client = Client(addr, timeout=10, set_as_default=False)
            try:
                client.wait_for_workers(2, timeout=START_S)
                yield Cluster(addr, client, sched, workers)
            finally:
                client.close(timeout=10)
        finally:
            for p in reversed(procs):
                _stop(p)


@pytest.fixture(scope="module")
def local_result():
    return cp.campaign(config.load(), quiet=True, **SMALL)


def _comparable(res: dict) -> str:
    """The result without where and how long it ran."""
    return json.dumps({k: v for k, v in res.items() if k not in ("wall_s", "executor", "jobs")},
                      sort_keys=True)


def _campaign_tasks(client) -> dict:
    """{worker address: [keys of campaign chunks it is processing]}."""
    return {w: [k for k in ks if str(k).startswith("campaign-chunk")]
            for w, ks in client.processing().items()}


# ------------------------------------------------------------------------------ cluster
@pytest.mark.e2e
def test_cluster_runs_the_chunks_on_both_workers_with_the_local_result(cluster, local_result):
    from distributed import get_task_stream
    with get_task_stream(client=cluster.client) as ts:
        res = cp.campaign(config.load(), quiet=True, scheduler=cluster.address, **SMALL)
    assert res["executor"] == {"kind": "dask", "scheduler": cluster.address, "workers": 2,
                               "chunks": 11}
    ran = {t["worker"] for t in ts.data if str(t["key"]).startswith("campaign-chunk")}
    assert len(ran) == 2, ran
    assert _comparable(res) == _comparable(local_result)
    # and what the result holds is the campaign's (not an empty shell that happens to match)
    ab = next(g for g in res["groups"] if g["kind"] == "abrupt" and g["actuator"] == "aileron")
    assert ab["detectors"]["ftc"]["detected"] == 1
    assert res["no_fault"]["per_rate"][0]["rows"] == cp.QUICK.nofault[100.0][0]


@pytest.mark.e2e
def test_a_worker_killed_mid_run_is_a_rerun_chunk_and_the_same_result(cluster, local_result):
    killed: dict = {}

    def kill_one(done: int, total: int) -> None:
        if killed or done < 1:
            return
        busy = {w: ks for w, ks in _campaign_tasks(cluster.client).items() if ks}
        if not busy:
            return                  # try again after the next chunk
        addr, keys = min(busy.items())
        pid = cluster.client.run(os.getpid, workers=[addr])[addr]
        os.kill(pid, signal.SIGKILL)
        killed.update(addr=addr, pid=pid, keys=keys, done=done)

    res = cp.campaign(config.load(), quiet=True, scheduler=cluster.address, on_chunk=kill_one,
                      **SMALL)
    assert killed, "no worker was processing a chunk after the first chunk finished"
    assert killed["done"] < 10
    assert _comparable(res) == _comparable(local_result)
    # the scheduler dropped the killed worker (its chunk went to another); the nanny restarts it
    wait_for(lambda: f"Remove worker addr: {killed['addr']}" in cluster.scheduler.log(),
             START_S, 0.1, "the scheduler to remove the killed worker")
    cluster.client.wait_for_workers(2, timeout=START_S)


# ------------------------------------------------------------------------- no result
@pytest.mark.e2e
def test_unreachable_scheduler_is_a_one_line_error():
    # a port held bound but not listening: refused, and no other process can take it meanwhile
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as held:
        held.bind(("127.0.0.1", 0))
        addr = f"tcp://127.0.0.1:{held.getsockname()[1]}"
        out = subprocess.run([sys.executable, "-m", "ftc_service.evaluation.evaluate", "campaign",
                              "--quick", "--rates", "100", "--runs", "1", "--scheduler", addr],
                             capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 2, out.stderr[-2000:]
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr[-2000:]
    assert "--scheduler" in lines[0] and addr in lines[0]
    assert out.stdout == ""


@pytest.mark.e2e
def test_jobs_and_scheduler_together_are_refused():
    out = subprocess.run([sys.executable, "-m", "ftc_service.evaluation.evaluate", "campaign",
                          "--quick", "--jobs", "2", "--scheduler", "tcp://127.0.0.1:8786"],
                         capture_output=True, text=True, timeout=60, check=False)
    assert out.returncode == 2
    assert "--jobs" in out.stderr and "--scheduler" in out.stderr


@pytest.mark.e2e
def test_chunks_that_cannot_run_are_an_error_naming_how_many(tmp_path):
    """A scheduler without workers, then a scheduler that dies mid-run: never a result."""
    with processes() as procs:
        try:
            addr, sched = _start_scheduler(tmp_path, procs)
            with DaskCluster(addr, workers_timeout_s=2.0) as ex:
                assert ex.workers == 0
                with pytest.raises(ExecutorError, match=r"no worker .* 3 of 3 chunks missing"):
                    ex.map(abs, [(-1,), (-2,), (-3,)])
            with DaskCluster(addr, workers_timeout_s=60.0) as ex:
                t = threading.Timer(1.0, os.kill, (sched.pid, signal.SIGKILL))
                t.start()
                try:
                    with pytest.raises(ExecutorError, match=r"3 of 3 chunks missing") as ei:
                        ex.map(abs, [(-1,), (-2,), (-3,)])
                finally:
                    t.cancel()
                assert addr in str(ei.value)
        finally:
            for p in reversed(procs):
                _stop(p)


# ------------------------------------------------------------------ executors, no dask
def _slow_square(x: int, delay_s: float) -> int:
    import time
    time.sleep(delay_s)
    return x * x


def _fails_on_one(x: int) -> int:
    if x == 1:
        raise ValueError(f"bad chunk {x}")
    return x


@pytest.mark.e2e
def test_local_processes_return_chunk_order_not_finish_order():
    args = [(i, 0.3 * (3 - i)) for i in range(4)]          # the last finishes first
    seen = []
    prog = Progress(4, mode="off", on_advance=lambda d, t: seen.append((d, t)))
    with LocalProcesses(2) as ex:
        assert ex.map(_slow_square, args, progress=prog) == [0, 1, 4, 9]
    assert seen == [(1, 4), (2, 4), (3, 4), (4, 4)]


@pytest.mark.parametrize("make", [pytest.param(InProcess, id="in-process"),
                                  pytest.param(lambda: LocalProcesses(2), id="processes",
                                               marks=pytest.mark.e2e)])
def test_a_failing_chunk_is_an_error_naming_it(make):
    with make() as ex, pytest.raises(ExecutorError,
                                     match=r"chunk 1 \(b\) failed: ValueError: bad chunk 1$"):
        ex.map(_fails_on_one, [(0,), (1,), (2,)], names=["a", "b", "c"])


def test_progress_lines_count_chunks():
    import io
    buf = io.StringIO()
    p = Progress(3, "campaign", mode="auto", stream=buf, every_s=3600.0)
    assert p.mode == "lines"                  # not a terminal
    for _ in range(3):
        p.advance()
    p.close()
    assert buf.getvalue().splitlines()[0].startswith("campaign: 1/3 chunks done")
    assert buf.getvalue().splitlines()[-1].startswith("campaign: 3/3 chunks done")


def test_progress_bar_when_asked_even_off_a_terminal():
    import io
    buf = io.StringIO()
    p = Progress(2, "campaign", mode="bar", stream=buf)
    p.advance()
    p.advance()
    p.close()
    assert "campaign" in buf.getvalue() and "2/2" in buf.getvalue()


def test_chunk_seeds_come_from_seed_rate_phase_and_index_only():
    s = cp.chunk_seed
    assert s(0, 100.0, "ftc", 2) == s(0, 100.0, "nominal", 2)      # same noise, both flights
    keys = [(0, 100.0, "calibration", 0), (0, 100.0, "nofault", 0), (0, 100.0, "ftc", 0),
            (0, 100.0, "ftc", 1), (0, 250.0, "ftc", 0), (1, 100.0, "ftc", 0)]
    assert len({s(*k) for k in keys}) == len(keys)
    grid = cp.Grid(**{**cp.QUICK.__dict__, "rates_hz": (100.0,), "chunk_rows": 30})
    cs = cp.chunks(grid)
    for ph in cp.PHASES:
        rows = [(c.start, c.stop) for c in cs if c.phase == ph]
        assert rows[0][0] == 0 and all(a[1] == b[0] for a, b in itertools.pairwise(rows))
        assert [c.index for c in cs if c.phase == ph] == list(range(len(rows)))
    assert cs[-1].stop == len(cp.cells(grid)) * grid.runs
    m = cp.merge([{"x": np.arange(2), "n": 1, "sweeps": {"a": {"levels": np.ones(3),
                                                                 "count": np.zeros((2, 3))}}},
                   {"x": np.arange(2, 5), "n": 2, "sweeps": {"a": {"levels": np.ones(3),
                                                                    "count": np.ones((3, 3))}}}])
    assert m["x"].tolist() == [0, 1, 2, 3, 4] and m["n"] == 3
    assert m["sweeps"]["a"]["levels"].shape == (3,) and m["sweeps"]["a"]["count"].shape == (5, 3)
