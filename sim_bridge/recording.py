"""Recording: pymavlink tlog of every packet in and out, and the ground-truth CSV.

tlog: each record is an 8-byte big-endian wall-clock timestamp in microseconds since the Unix
epoch followed by the raw MAVLink packet (the format pymavlink's ``mavutil.mavlink_connection``
and ``mavlogdump.py`` read). Only well-formed packets are recorded (garbage is counted instead).

truth CSV: one row per telemetry sample k, written when period [t_k, t_k+1) starts: the true
state x(t_k), the command in effect (rad), the surface deflections at t_k (rad), the active fault
kind per surface (``fault_aileron``, ``fault_rudder``) and per sensor (``fault_beta``,
``fault_p``, ``fault_r``, ``fault_phi``, ``fault_psi``: the faults in sample k's readings; empty =
none; the state columns are always the true, unfaulted state), the failsafe flag and the
disturbance n1 held over the period.
A JSBSim aircraft's state is v p r phi psi then theta q alpha beta (rad, rad/s), airspeed (m/s),
altitude (m above sea level), north east (m from the home), throttle (0..1), elevator (rad); it
has no n1 columns (its turbulence is in the air mass).
Floats are written with ``repr`` (round-trip exact), so identical runs give identical files.
"""
from __future__ import annotations

import struct
import time
from typing import IO

from config import SENSORS

__all__ = ["TlogWriter", "TruthWriter", "truth_columns"]

STATE_NAMES_5 = ("v", "p", "r", "phi", "psi")


class TlogWriter:
    def __init__(self, path: str) -> None:
        self.path = path
        self.fh: IO[bytes] = open(path, "wb")
        self.records = 0
        self._pack = struct.Struct(">Q").pack

    def write(self, packet: bytes, t_wall: float | None = None) -> None:
        if self.fh is None:
            return
        t = time.time() if t_wall is None else t_wall
        self.fh.write(self._pack(int(t * 1e6)) + bytes(packet))
        self.records += 1

    def close(self) -> None:
        if self.fh is not None:
            self.fh.close()
            self.fh = None  # type: ignore[assignment]


def truth_columns(n, q) -> list[str]:
    """Column names: ``n`` the state count (5: v p r phi psi) or the state names, ``q`` the
    disturbance count (n1_i) or names."""
    if isinstance(n, int):
        states = list(STATE_NAMES_5) if n == 5 else [f"x{i}" for i in range(n)]
    else:
        states = list(n)
    dist = [f"n1_{i}" for i in range(q)] if isinstance(q, int) else list(q)
    return (["t"] + states + ["cmd_aileron", "cmd_rudder", "delta_aileron", "delta_rudder",
                              "fault_aileron", "fault_rudder"]
            + [f"fault_{s}" for s in SENSORS] + ["failsafe"] + dist)


class TruthWriter:
    def __init__(self, path: str, n, q) -> None:
        self.path = path
        self.fh: IO[str] = open(path, "w", newline="")
        self.fh.write(",".join(truth_columns(n, q)) + "\n")
        self.rows = 0

    def write(self, t: float, x, cmd, delta, faults, failsafe: bool, d) -> None:
        if self.fh is None:
            return
        r = repr
        parts = [r(float(t))]
        parts += [r(float(v)) for v in x]
        parts += [r(float(cmd[0])), r(float(cmd[1])), r(float(delta[0])), r(float(delta[1]))]
        parts += list(faults)                   # kinds: [aileron, rudder] + SENSORS
        parts.append("1" if failsafe else "0")
        parts += [r(float(v)) for v in d]
        self.fh.write(",".join(parts) + "\n")
        self.rows += 1

    def close(self) -> None:
        if self.fh is not None:
            self.fh.close()
            self.fh = None  # type: ignore[assignment]
