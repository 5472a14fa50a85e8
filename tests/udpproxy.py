"""A small, seeded UDP proxy for lossy-link tests: drops, delays (with jitter), duplicates and
reorders datagrams between a client (the simulator, ``udpout``) and a server (the service,
``udpin``). Loopback only; one daemon thread; every counter is kept per direction.

    client --(up)--> [listen socket]  proxy  [upstream socket] --(up)--> server
    client <-(down)- [listen socket]  proxy  [upstream socket] <-(down)- server

Each datagram of a direction independently (a seeded ``random.Random`` per direction):

- is dropped with probability ``loss``;
- otherwise leaves after ``delay_s + U(0, jitter_s)`` (so a jitter larger than the datagram
  interval reorders them);
- with probability ``reorder`` is held back ``reorder_hold_s`` more (an explicit reordering even
  without jitter);
- with probability ``dup`` is sent a second time, ``dup_gap_s`` after the first copy.

The impairments of a direction can be changed while the proxy runs (``proxy.up.loss = 1.0``
cuts the link). The client is the last address that sent to the listen socket (like ``udpin``).
``record=True`` keeps every delivered datagram as ``(monotonic time, bytes)`` so a test can tell
which samples actually reached the other side.
"""
from __future__ import annotations

import dataclasses
import heapq
import random
import selectors
import socket
import threading
import time
from collections import Counter

__all__ = ["Impairment", "UdpProxy"]


@dataclasses.dataclass
class Impairment:
    loss: float = 0.0            # probability a datagram is dropped
    delay_s: float = 0.0         # fixed delay
    jitter_s: float = 0.0        # extra uniform delay in [0, jitter_s]
    dup: float = 0.0             # probability a datagram is sent twice
    dup_gap_s: float = 0.001     # the second copy leaves this much after the first
    reorder: float = 0.0         # probability a datagram is held back reorder_hold_s more
    reorder_hold_s: float = 0.015


class _Direction:
    def __init__(self, name: str, imp: Impairment, seed: int, record: bool):
        self.name = name
        self.imp = imp
        self.rng = random.Random(f"{seed}:{name}")
        self.counters: Counter[str] = Counter()
        self.record = record
        self.delivered: list[tuple[float, bytes]] = []
        self._next_seq = 0          # arrival order
        self._max_sent_seq = -1     # highest arrival number sent so far (reordering count)

    def plan(self, now: float) -> list[tuple[float, int]]:
        """Departure times (and arrival number) of one arriving datagram; [] if dropped."""
        imp, rng = self.imp, self.rng
        self.counters["received"] += 1
        seq = self._next_seq
        self._next_seq += 1
        # draw every random number for every datagram, so the decisions of datagram i depend
        # only on the seed and i (not on the impairment values of earlier datagrams)
        u_loss, u_jit, u_reo, u_dup = rng.random(), rng.random(), rng.random(), rng.random()
        if u_loss < imp.loss:
            self.counters["dropped"] += 1
            return []
        t = now + imp.delay_s + u_jit * imp.jitter_s
        if u_reo < imp.reorder:
            t += imp.reorder_hold_s
            self.counters["held_back"] += 1
        out = [(t, seq)]
        if u_dup < imp.dup:
            out.append((t + imp.dup_gap_s, seq))
            self.counters["duplicated"] += 1
        if t > now + 1e-4:
            self.counters["delayed"] += 1
        return out

    def sent(self, seq: int, data: bytes, now: float) -> None:
        self.counters["sent"] += 1
        if seq < self._max_sent_seq:
            self.counters["reordered"] += 1
        self._max_sent_seq = max(self._max_sent_seq, seq)
        if self.record:
            self.delivered.append((now, data))


class UdpProxy:
    """``UdpProxy(server_port)``; the client sends to ``proxy.port``. Use as a context manager
    or call ``start()`` / ``close()``."""

    def __init__(self, server: tuple[str, int] | int, *, up: Impairment | None = None,
                 down: Impairment | None = None, seed: int = 0, record: bool = False,
                 listen: tuple[str, int] = ("127.0.0.1", 0)):
        self.server = ("127.0.0.1", server) if isinstance(server, int) else tuple(server)
        self._up = _Direction("up", up or Impairment(), seed, record)
        self._down = _Direction("down", down or Impairment(), seed, record)
        self.client_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.client_sock.bind(listen)
        self.server_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.server_sock.bind(("127.0.0.1", 0))
        for s in (self.client_sock, self.server_sock):
            s.setblocking(False)
            try:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            except OSError:
                pass
        self.client: tuple | None = None
        self._heap: list[tuple[float, int, int, str, bytes]] = []   # (due, tie, seq, dir, data)
        self._tie = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._thread: threading.Thread | None = None
        self.errors: Counter[str] = Counter()

    # ------------------------------------------------------------------ public
    @property
    def port(self) -> int:
        return self.client_sock.getsockname()[1]

    @property
    def up(self) -> Impairment:
        """Impairments client -> server (telemetry); mutable while running."""
        return self._up.imp

    @property
    def down(self) -> Impairment:
        """Impairments server -> client (commands); mutable while running."""
        return self._down.imp

    def counters(self) -> dict[str, dict[str, int]]:
        with self._lock:
            return {"up": dict(self._up.counters), "down": dict(self._down.counters)}

    def delivered(self, direction: str = "up") -> list[tuple[float, bytes]]:
        d = self._up if direction == "up" else self._down
        with self._lock:
            return list(d.delivered)

    def start(self) -> UdpProxy:
        self._thread = threading.Thread(target=self._run, name="udpproxy", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        for s in (self.client_sock, self.server_sock, self._wake_r, self._wake_w):
            try:
                s.close()
            except OSError:
                pass

    def __enter__(self) -> UdpProxy:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ thread
    def _schedule(self, d: _Direction, data: bytes, now: float) -> None:
        with self._lock:
            for due, seq in d.plan(now):
                heapq.heappush(self._heap, (due, self._tie, seq, d.name, data))
                self._tie += 1

    def _recv_all(self, sock: socket.socket, d: _Direction, now: float) -> None:
        for _ in range(256):                 # bounded per wake-up
            try:
                data, addr = sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:           # e.g. ICMP port unreachable from a dead peer
                self.errors[f"recv_{d.name}_{type(exc).__name__}"] += 1
                continue
            if d is self._up:
                self.client = addr
            self._schedule(d, data, now)

    def _send_due(self, now: float) -> None:
        while True:
            with self._lock:
                if not self._heap or self._heap[0][0] > now:
                    return
                _, _, seq, name, data = heapq.heappop(self._heap)
            d = self._up if name == "up" else self._down
            try:
                if name == "up":
                    self.server_sock.sendto(data, self.server)
                elif self.client is not None:
                    self.client_sock.sendto(data, self.client)
                else:
                    self.errors["down_no_client"] += 1
                    continue
            except OSError as exc:
                self.errors[f"send_{name}_{type(exc).__name__}"] += 1
                continue
            with self._lock:
                d.sent(seq, data, now)

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.client_sock, selectors.EVENT_READ, self._up)
        sel.register(self.server_sock, selectors.EVENT_READ, self._down)
        sel.register(self._wake_r, selectors.EVENT_READ, None)
        try:
            while not self._stop.is_set():
                with self._lock:
                    due = self._heap[0][0] if self._heap else None
                now = time.monotonic()
                timeout = 0.05 if due is None else min(0.05, max(0.0, due - now))
                for key, _ in sel.select(timeout):
                    now = time.monotonic()
                    if key.data is None:
                        try:
                            self._wake_r.recv(64)
                        except OSError:
                            pass
                        continue
                    sock = self.client_sock if key.data is self._up else self.server_sock
                    self._recv_all(sock, key.data, now)
                self._send_due(time.monotonic())
        finally:
            sel.close()
