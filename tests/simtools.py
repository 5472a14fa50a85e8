"""Test helpers for the simulator: a tiny blocking pymavlink client and sim runners.

The client is a plain UDP socket plus pymavlink's MAVLink object as codec (no mavutil).
Every loop here is bounded in count and in wall time.
"""
from __future__ import annotations

import csv
import os
import socket
import subprocess
import sys
import threading
import time

import numpy as np

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from harness import ROOT  # noqa: E402


class MavClient:
    """Plays the ground side: bound on 127.0.0.1 (the sim sends to it with udpout)."""

    def __init__(self, port: int = 0, sysid: int = 1, compid: int = 191) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(("127.0.0.1", port))
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.peer = None
        self.received: list = []

    @property
    def url(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def close(self) -> None:
        self.sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -------------------------------------------------------------------------- io
    def send(self, msg) -> None:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.send_raw(buf)

    def send_raw(self, data: bytes, peer=None) -> None:
        dest = peer or self.peer
        if dest is None:
            raise ValueError("no destination: no peer given and none heard from yet")
        self.sock.sendto(data, dest)

    def recv(self, timeout: float) -> list:
        """Messages of one datagram, or [] on timeout."""
        self.sock.settimeout(max(timeout, 1e-4))
        try:
            data, addr = self.sock.recvfrom(65536)
        except (TimeoutError, BlockingIOError):
            return []
        self.peer = addr
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        msgs = [m for m in (self.mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
        self.received.extend(msgs)
        return msgs

    def wait_for(self, typ: str, timeout: float = 5.0, pred=None):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for m in self.recv(end - time.monotonic()):
                if m.get_type() == typ and (pred is None or pred(m)):
                    return m
        return None

    def collect(self, seconds: float, until=None, max_msgs: int = 200000) -> list:
        """All messages for ``seconds`` (or until ``until(msg)`` is true)."""
        out: list = []
        end = time.monotonic() + seconds
        while time.monotonic() < end and len(out) < max_msgs:
            for m in self.recv(end - time.monotonic()):
                out.append(m)
                if until is not None and until(m):
                    return out
        return out

    # -------------------------------------------------------------------------- commands
    def hil(self, time_usec: int, aileron: float, rudder: float, flags: int = 1):
        c = [0.0] * 16
        c[0], c[2] = aileron, rudder
        return mavlink.MAVLink_hil_actuator_controls_message(time_usec, c, 0, flags)

    def inject(self, ftype: int, instance: int, p5=0.0, p6=0.0, p7=0.0, unit: int = 102,
               target: int = 1):
        return mavlink.MAVLink_command_long_message(target, 1, 420, 0, float(unit),
                                                    float(ftype), float(instance), 0.0,
                                                    float(p5), float(p6), float(p7))

    def fly_lockstep(self, policy=None, hooks=None, max_samples: int = 100000,
                     timeout: float = 30.0, idle: float = 1.0, answer_with="hil",
                     final_usec: int | None = None) -> dict:
        """Answer every new AOA_SSA sample with a command until ``final_usec`` is seen or the
        sim goes quiet for ``idle`` s. ``policy(t, att) -> (a, r)`` normalised;
        ``hooks(client, t)`` may send extra messages before the answer. Returns samples seen."""
        seen: dict[int, tuple] = {}
        last_att = None
        last_answer = None
        end = time.monotonic() + timeout
        last_rx = time.monotonic()
        while time.monotonic() < end and len(seen) < max_samples:
            msgs = self.recv(min(idle, end - time.monotonic()))
            if not msgs:
                # quiet for ``idle`` s once it has started (a slow start only counts to timeout)
                if seen and time.monotonic() - last_rx >= idle:
                    break
                continue
            last_rx = time.monotonic()
            for m in msgs:
                typ = m.get_type()
                if typ == "ATTITUDE":
                    last_att = m
                elif typ == "AOA_SSA" and last_answer and m.time_usec == last_answer[0]:
                    self.send(last_answer[1])    # the sim re-sent its pending sample: re-answer
                elif typ == "AOA_SSA" and m.time_usec not in seen:
                    t = m.time_usec / 1e6
                    seen[m.time_usec] = (m, last_att)
                    if final_usec is not None and m.time_usec >= final_usec:
                        return seen
                    if hooks is not None:
                        hooks(self, t)
                    a, r = policy(t, last_att) if policy is not None else (0.0, 0.0)
                    if answer_with == "hil":
                        ans = self.hil(m.time_usec, a, r)
                    else:
                        c = [0.0] * 8
                        c[0], c[2] = a, r
                        ans = mavlink.MAVLink_set_actuator_control_target_message(
                            m.time_usec, 0, 1, 1, c)
                    self.send(ans)
                    last_answer = (m.time_usec, ans)
        return seen


class SimThread:
    """Runs the simulator in-process on its own event loop in a thread (always stopped)."""

    def __init__(self, argv: list[str]) -> None:
        from sim_bridge.cli import parse_options
        self.cfg, self.opts, _ = parse_options(argv)
        self.summary: dict | None = None
        self.error: BaseException | None = None
        self.sim = None
        self._started = threading.Event()
        self._stop = None
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        from sim_bridge.sim import run_simulator
        try:
            self.summary = run_simulator(self.cfg, self.opts, started=self._on_start,
                                         stopper=self._set_stopper)
        except BaseException as exc:  # reported by join()
            self.error = exc
        finally:
            self._started.set()

    def _on_start(self, sim) -> None:
        self.sim = sim
        self._started.set()

    def _set_stopper(self, fn) -> None:
        self._stop = fn

    def start(self) -> SimThread:
        self.thread.start()
        assert self._started.wait(10.0), "simulator did not start"
        if self.error is not None:
            raise self.error
        return self

    def stop(self) -> None:
        if self._stop is not None and self.thread.is_alive():
            self._stop()

    def join(self, timeout: float = 20.0) -> dict:
        self.thread.join(timeout)
        if self.thread.is_alive():
            self.stop()
            self.thread.join(5.0)
            raise AssertionError("simulator did not finish in time")
        if self.error is not None:
            raise self.error
        assert self.summary is not None
        return self.summary

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
        self.thread.join(10.0)


def run_cli(args: list[str], timeout: float = 30.0) -> subprocess.CompletedProcess:
    """``python -m sim_bridge ARGS`` to completion (killed on timeout)."""
    proc = subprocess.Popen([sys.executable, "-m", "sim_bridge", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f"ftc-sim {args} timed out; stderr:\n{err}") from exc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def read_truth(path) -> dict[str, np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    cols: dict[str, np.ndarray] = {}
    for name in rows[0]:
        vals = [r[name] for r in rows]
        if name.startswith("fault_"):
            cols[name] = np.array(vals, dtype=object)
        else:
            cols[name] = np.array([float(v) for v in vals])
    return cols
