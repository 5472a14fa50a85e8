"""Where the chunks of an evaluation campaign run: in this process, in local worker processes,
or on an existing Dask distributed cluster (``--scheduler tcp://HOST:8786``).

A *chunk* is one call ``fn(*args)`` whose result depends on its arguments only: the campaigns
seed every chunk from the campaign seed and the chunk's own index, never from a global stream,
the worker or the time. :meth:`Executor.map` returns ``[fn(*a) for a in args]`` in chunk order
whatever ran where and finished when, so a campaign gives the same result in this process, on
``--jobs N`` processes and on a cluster (bit for bit when the workers run the same code, numpy
and BLAS as here; another CPU or BLAS build may round differently in the last bits).

Failures are reported, never papered over (:class:`ExecutorError`, one line):

* an unreachable scheduler: within ``connect_timeout_s`` (the message names ``--scheduler``
  and the address);
* no worker on the scheduler for ``workers_timeout_s`` (at the start or after all left);
* a worker lost mid-run (killed, machine gone): the scheduler re-runs the chunks it was running
  or held on the remaining or restarted workers. A chunk whose result this process has already
  fetched is kept. Dask's ``retries=`` is for exceptions a task raises, not worker deaths:
  a chunk is deterministic, an exception would repeat, so chunks are submitted with
  ``retries=0``; worker deaths are bounded by the scheduler's
  ``distributed.scheduler.allowed-failures`` (default 3): a chunk whose workers died that many
  times fails with ``KilledWorker``, reported as a failed chunk;
* a chunk that raised: the chunk's index, its name and the exception;
* the scheduler lost mid-run (its futures are cancelled): how many chunks are missing.

``map`` either returns every chunk's result or raises: a partial result is never returned.

The dask processes a test or benchmark starts on loopback (:func:`scheduler_command`,
:func:`worker_command`) bind every listening socket, the HTTP/diagnostics one included, to
127.0.0.1 (``--no-dashboard`` alone still serves HTTP on 0.0.0.0:8787).
"""
from __future__ import annotations

import asyncio
import gc
import logging
import os
import queue
import sys
import time
import uuid
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from config.errors import FtcError

__all__ = ["CONNECT_TIMEOUT_S", "PROGRESS_MODES", "WORKERS_TIMEOUT_S", "DaskCluster", "Executor",
           "ExecutorError", "InProcess", "LocalProcesses", "Progress", "add_arguments",
           "check_arguments", "open_executor", "scheduler_command", "worker_command"]

log = logging.getLogger(__name__)

CONNECT_TIMEOUT_S = 10.0       # reaching the scheduler
WORKERS_TIMEOUT_S = 60.0       # a scheduler without any worker for this long: give up
POLL_S = 0.5                   # health checks of the cluster while waiting for chunks
PROGRESS_MODES = ("auto", "bar", "lines", "off")
# what a call to a scheduler that has gone raises (CommClosedError is an OSError)
_GONE = (OSError, TimeoutError, RuntimeError, asyncio.CancelledError)


class ExecutorError(FtcError, RuntimeError):
    """A campaign could not be run completely; the message is one line for the user."""


# ------------------------------------------------------------------------------ progress
class Progress:
    """Chunks done / total on stderr.

    ``mode``: ``"bar"`` a tqdm bar; ``"lines"`` a plain line every ``every_s`` seconds and at
    the end (logs, CI); ``"off"`` nothing; ``"auto"`` the bar when ``stream`` is a terminal,
    else the lines. ``advance`` is called from the thread running :meth:`Executor.map`, and
    calls ``on_advance(done, total)`` (a hook for callers: tests, GUIs) whatever the mode.
    """

    def __init__(self, total: int, label: str = "chunks", mode: str = "auto", stream=None,
                 every_s: float = 10.0,
                 on_advance: Callable[[int, int], None] | None = None):
        if mode not in PROGRESS_MODES:
            raise ValueError(f"progress mode must be one of {PROGRESS_MODES}, not {mode!r}")
        self.total = int(total)
        self.done = 0
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        if mode == "auto":
            isatty = getattr(self.stream, "isatty", None)
            mode = "bar" if isatty is not None and isatty() else "lines"
        self.mode = mode
        self.every_s = every_s
        self.on_advance = on_advance
        self._t0 = time.monotonic()
        self._last = -float("inf")
        self._bar = None
        if mode == "bar":
            from tqdm import tqdm
            self._bar = tqdm(total=self.total, desc=label, unit="chunk", file=self.stream,
                             dynamic_ncols=True, leave=True)

    def advance(self, n: int = 1) -> None:
        self.done += n
        if self._bar is not None:
            self._bar.update(n)
        elif self.mode == "lines":
            now = time.monotonic()
            if now - self._last >= self.every_s or self.done >= self.total:
                self._last = now
                print(f"{self.label}: {self.done}/{self.total} chunks done, "
                      f"{now - self._t0:.0f} s", file=self.stream, flush=True)
        if self.on_advance is not None:
            self.on_advance(self.done, self.total)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


# ------------------------------------------------------------------------------ executors
def _names(names: Sequence[str] | None, n: int) -> list[str]:
    return list(names) if names is not None else [f"#{i}" for i in range(n)]


def _first_line(exc: BaseException) -> str:
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def _chunk_failed(what: str, i: int, name: str, exc: BaseException, where: str = ""
                  ) -> ExecutorError:
    msg = str(exc).splitlines()[0] if str(exc) else ""
    return ExecutorError(f"{what} {i} ({name}) failed{where}: {type(exc).__name__}"
                         + (f": {msg}" if msg else ""))


class Executor:
    """Runs chunks; a context manager (``close`` releases workers / the cluster connection).

    Attributes: ``kind`` ("in-process", "processes", "dask"), ``address`` (the scheduler, or
    None), ``workers`` (parallel chunks at the start).
    """

    kind = ""
    address: str | None = None
    workers = 1

    def map(self, fn: Callable[..., Any], args: Sequence[tuple], what: str = "chunk",
            names: Sequence[str] | None = None, progress: Progress | None = None) -> list:
        """``[fn(*a) for a in args]`` in chunk order, or :class:`ExecutorError`.

        ``what`` / ``names`` (one per chunk) word the messages; ``progress.advance`` is called
        once per finished chunk, in the order they finish.
        """
        raise NotImplementedError

    def describe(self) -> dict:
        return {"kind": self.kind, "scheduler": self.address, "workers": self.workers}

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class InProcess(Executor):
    """Chunks one after the other in this process (``--jobs 1``)."""

    kind = "in-process"

    def map(self, fn, args, what="chunk", names=None, progress=None):
        names = _names(names, len(args))
        out = []
        for i, a in enumerate(args):
            try:
                out.append(fn(*a))
            except Exception as exc:
                raise _chunk_failed(what, i, names[i], exc) from exc
            if progress is not None:
                progress.advance()
        return out


class LocalProcesses(Executor):
    """``jobs`` worker processes on this machine (``--jobs N``). A worker process that dies
    breaks the pool: reported with the number of chunks missing (no retry locally)."""

    kind = "processes"

    def __init__(self, jobs: int):
        if jobs < 1:
            raise ValueError("jobs must be >= 1")
        self.workers = jobs
        self._pool = ProcessPoolExecutor(max_workers=jobs)

    def map(self, fn, args, what="chunk", names=None, progress=None):
        names = _names(names, len(args))
        futs = {self._pool.submit(fn, *a): i for i, a in enumerate(args)}
        out: list = [None] * len(args)
        got = 0
        pending = set(futs)
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    i = futs[f]
                    exc = f.exception()
                    if isinstance(exc, BrokenProcessPool):
                        raise ExecutorError(
                            f"a local worker process died: {len(args) - got} of {len(args)} "
                            f"{what}s missing") from exc
                    if exc is not None:
                        raise _chunk_failed(what, i, names[i], exc) from exc
                    out[i] = f.result()
                    got += 1
                    if progress is not None:
                        progress.advance()
        except BaseException:
            for f in pending:
                f.cancel()
            raise
        return out

    def close(self):
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskCluster(Executor):
    """An existing Dask distributed cluster reached through its scheduler's address."""

    kind = "dask"

    def __init__(self, address: str, connect_timeout_s: float = CONNECT_TIMEOUT_S,
                 workers_timeout_s: float = WORKERS_TIMEOUT_S):
        try:
            from distributed import Client
        except ImportError as exc:          # pragma: no cover - dask[distributed] is a dependency
            raise ExecutorError(f"--scheduler {address}: dask.distributed is not installed "
                                f"({exc})") from exc
        self.address = address
        self.workers_timeout_s = float(workers_timeout_s)
        # the client logs its reconnection attempts with tracebacks when the scheduler goes;
        # what happened is reported here, once (ExecutorError)
        self._quiet = logging.getLogger("distributed.client")
        self._level = self._quiet.level
        self._quiet.setLevel(logging.CRITICAL)
        err = None
        try:
            self.client = Client(address, timeout=connect_timeout_s, set_as_default=False)
        except (ValueError, TypeError) as exc:
            err = (f"--scheduler {address}: not a scheduler address ({_first_line(exc)}); "
                   "expected tcp://HOST:PORT")
        except (OSError, TimeoutError) as exc:
            err = (f"--scheduler {address}: cannot reach the Dask scheduler within "
                   f"{connect_timeout_s:g} s ({_first_line(exc)})")
        if err is not None:
            # raised outside the handler, unchained: a traceback that kept the half-built
            # client alive would have it closed at exit, after its event loop, in 2 x timeout
            self._quiet.setLevel(self._level)
            gc.collect()
            raise ExecutorError(err)
        self.workers = self._nworkers() or 0

    def _nworkers(self) -> int | None:
        """Workers the scheduler knows now, None if it cannot be asked."""
        if self.client.status != "running":
            return None
        try:
            return len(self.client.nthreads())
        except _GONE as exc:                # the scheduler went away under the call
            log.debug("asking the scheduler for its workers: %r", exc)
            return None

    def map(self, fn, args, what="chunk", names=None, progress=None):
        n = len(args)
        names = _names(names, n)
        tag = uuid.uuid4().hex[:8]
        done_q: queue.SimpleQueue = queue.SimpleQueue()
        futs = []
        for i, a in enumerate(args):
            f = self.client.submit(fn, *a, key=f"{what.replace(' ', '-')}-{tag}-{i}",
                                   pure=False, retries=0)
            futs.append(f)
        for i, f in enumerate(futs):
            f.add_done_callback(lambda _f, i=i: done_q.put(i))
        out: list = [None] * n
        have = [False] * n
        got = 0
        alone_since: float | None = None      # no worker (or no scheduler) since
        try:
            while got < n:
                try:
                    i = done_q.get(timeout=POLL_S)
                except queue.Empty:
                    nw = self._nworkers()
                    if nw:
                        alone_since = None
                        continue
                    now = time.monotonic()
                    alone_since = alone_since if alone_since is not None else now
                    if now - alone_since >= self.workers_timeout_s:
                        why = ("no worker on the scheduler" if nw == 0 else
                               "the scheduler is unreachable")
                        raise ExecutorError(f"--scheduler {self.address}: {why} for "
                                            f"{self.workers_timeout_s:g} s: {n - got} of {n} "
                                            f"{what}s missing") from None
                    continue
                if have[i]:
                    continue
                f = futs[i]
                st = f.status
                if st == "finished":
                    try:
                        out[i] = f.result(timeout=self.workers_timeout_s)
                    except TimeoutError:
                        # finished, then its worker died before the result came over: the
                        # scheduler recomputes it; wait for it to finish again
                        f.add_done_callback(lambda _f, i=i: done_q.put(i))
                        continue
                    have[i] = True
                    got += 1
                    f.release()             # the result lives here now, not on a worker
                    if progress is not None:
                        progress.advance()
                elif st == "error":
                    exc = f.exception()
                    raise _chunk_failed(what, i, names[i], exc,
                                        f" on the cluster at {self.address}") from exc
                elif st == "lost":
                    # finished on a worker that died before the result came over (its done
                    # callback was queued, then the scheduler reported the data lost): the
                    # scheduler recomputes a key this client still wants; wait for it again.
                    # A scheduler that is gone is caught by the no-worker timeout above.
                    f.add_done_callback(lambda _f, i=i: done_q.put(i))
                    continue
                elif st == "cancelled":
                    missing = n - got
                    raise ExecutorError(f"--scheduler {self.address}: lost the scheduler "
                                        f"(chunk {i} {st}): {missing} of {n} {what}s missing")
                else:                       # went back to pending (recomputation): wait again
                    f.add_done_callback(lambda _f, i=i: done_q.put(i))
        except BaseException:
            try:
                self.client.cancel([f for j, f in enumerate(futs) if not have[j]])
            except _GONE as exc:            # the scheduler may be gone already
                log.debug("cancelling the remaining chunks: %r", exc)
            raise
        if got != n:                        # unreachable by construction; never return less
            raise ExecutorError(f"--scheduler {self.address}: {n - got} of {n} {what}s missing")
        return out

    def close(self):
        try:
            self.client.close(timeout=CONNECT_TIMEOUT_S)
        except _GONE as exc:                # a scheduler that is gone: nothing left to close
            log.debug("closing the Dask client: %r", exc)
        finally:
            self._quiet.setLevel(self._level)


def open_executor(scheduler: str | None = None, jobs: int = 1,
                  connect_timeout_s: float = CONNECT_TIMEOUT_S,
                  workers_timeout_s: float = WORKERS_TIMEOUT_S) -> Executor:
    """The executor for ``--scheduler`` / ``--jobs``: a Dask cluster when ``scheduler`` is an
    address, ``jobs`` local processes when > 1, else this process. Raises
    :class:`ExecutorError` for an unreachable scheduler (within ``connect_timeout_s``)."""
    if scheduler:
        return DaskCluster(scheduler, connect_timeout_s, workers_timeout_s)
    if jobs > 1:
        return LocalProcesses(jobs)
    return InProcess()


# --------------------------------------------------------------------------------- CLI
def add_arguments(p) -> None:
    """``--jobs``, ``--scheduler`` and ``--progress`` of a command that runs chunks
    (``ftc-eval campaign``, ``ftc-eval robustness``); check them with :func:`check_arguments`
    and pass them to :func:`open_executor` and :class:`Progress`."""
    p.add_argument("--jobs", type=int, default=1,
                   help="local worker processes running the chunks (default 1: this process)")
    p.add_argument("--scheduler", metavar="ADDR", default=None,
                   help="run the chunks on the existing Dask cluster whose scheduler is at ADDR "
                        "(tcp://HOST:8786); its workers need this package installed. Same "
                        "seed, same result as locally")
    p.add_argument("--progress", choices=("auto", "bar", "lines"), default="auto",
                   help="chunks done on stderr: a bar, a plain line every 10 s, or auto (the "
                        "bar on a terminal, else the lines); --quiet: none")


def check_arguments(args) -> str | None:
    """The one-line complaint about ``--jobs`` / ``--scheduler``, or None."""
    if args.jobs < 1:
        return "--jobs must be >= 1"
    if args.scheduler is not None and not args.scheduler.strip():
        return "--scheduler needs an address (tcp://HOST:PORT)"
    if args.scheduler and args.jobs > 1:
        return "--jobs and --scheduler exclude each other (the cluster's workers run the chunks)"
    return None


# --------------------------------------------------------------------- loopback clusters
def _dask() -> str:
    """The ``dask`` console script beside this interpreter (the same environment)."""
    exe = os.path.join(os.path.dirname(sys.executable), "dask")
    return exe if os.path.exists(exe) else "dask"


def scheduler_command(port: int, host: str = "127.0.0.1") -> list[str]:
    """``dask scheduler`` on ``host:port``, its HTTP server on the same host (random port)."""
    return [_dask(), "scheduler", "--host", host, "--port", str(port), "--no-dashboard",
            "--dashboard-address", f"{host}:0"]


def worker_command(address: str, local_directory: str, host: str = "127.0.0.1",
                   nthreads: int = 1) -> list[str]:
    """One ``dask worker`` process (under its nanny, which restarts it if it dies) for the
    scheduler at ``address``, every socket on ``host``, scratch files in ``local_directory``.
    The nanny starts the worker with one BLAS / OpenMP thread (dask's default
    ``distributed.nanny.pre-spawn-environ``)."""
    return [_dask(), "worker", address, "--host", host, "--nworkers", "1", "--nthreads",
            str(nthreads), "--no-dashboard", "--dashboard-address", f"{host}:0",
            "--local-directory", local_directory]
