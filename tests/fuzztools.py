"""Hostile-input generators and drivers for the fuzz tests and ``benchmarks/fuzz_long.py``.

Two drivers, one per UDP endpoint, both over real loopback sockets and bounded in time:

* :func:`fuzz_service` plays the vehicle against an in-process ``ftc_service`` (real design and
  core, wrapped to record every ``y`` it is stepped with): per round a burst of hostile
  datagrams, then one legitimate telemetry sample, whose HIL_ACTUATOR_CONTROLS it waits for.
* :func:`fuzz_sim` plays the service against an in-process ``ftc-sim`` in lockstep: per sample
  a burst of hostile datagrams, then the legitimate command.

Every hostile datagram is built so that it *must* be rejected (bit flips: 1-3 bits in the part
covered by the CRC, where CRC-16/X.25 catches every such error, or in the signature; plausible
values from a wrong identity carry marker values no legitimate sample has), and each holds at
most one unit (one frame, or junk), so each rejected datagram costs exactly one drop reason.
"""
from __future__ import annotations

import math
import os
import socket
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ftc_mavlink import Codec, SigningSettings, mavlink, mavlink_time_now

SECRET = bytes(range(1, 33))
OTHER_SECRET = bytes(range(101, 133))
RATE = 100.0
MARK = 2.5                      # phi / controls of hostile-but-plausible frames


def f32(x: float) -> float:
    return float(np.float32(x))


def write_key(path, secret: bytes = SECRET, mode: int = 0o600, hex_form: bool = True) -> str:
    with open(path, "wb") as fh:
        fh.write((secret.hex() + "\n").encode() if hex_form else secret)
    os.chmod(path, mode)
    return str(path)


class Frames:
    """Encoder of one sender identity (optionally signing)."""

    def __init__(self, sysid: int, compid: int, secret: bytes | None = None, link_id: int = 0):
        self.codec = Codec(sysid, compid,
                           SigningSettings(secret, link_id) if secret is not None else None)

    def enc(self, msg, ts: int | None = None) -> bytes:
        """Encode ``msg``; with ``ts`` sign with exactly that timestamp (past or future)."""
        if ts is None:
            return self.codec.encode(msg)
        mav = self.codec.mav
        mav.signing.timestamp = ts
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        return buf


def flip_bits(rng, frame: bytes, signed: bool) -> bytes:
    b = bytearray(frame)
    # bytes 3..6 (compat flags, seq, sysid, compid) and 10.. (payload, CRC, signature): never the
    # marker, length, incompat flags or message id, which would re-frame the packet instead
    pos = [i for i in range(3, len(b)) if not 7 <= i <= 9]
    nbits = int(rng.integers(1, 4))
    bits: set[tuple[int, int]] = set()
    while len(bits) < nbits:
        bits.add((pos[int(rng.integers(0, len(pos)))], int(rng.integers(0, 8))))
    for i, j in bits:
        b[i] ^= 1 << j
    return bytes(b)


def random_bytes(rng) -> bytes:
    return rng.bytes(int(rng.integers(1, 300)))


def truncate(rng, frame: bytes) -> bytes:
    return frame[:int(rng.integers(1, len(frame)))]


# ===================================================================================== service
def legit_servo_us(k: int) -> tuple[int, int]:
    """(servo1_raw, servo4_raw) of legitimate sample k, within 1000..2000 us."""
    return 1000 + (37 * k) % 1001, 1000 + (53 * k + 500) % 1001


def legit_values(k: int) -> tuple[float, float, float, float, float]:
    """(phi, p, r, psi, ssa_deg) of legitimate sample k, float32-exact."""
    return (f32(0.2 * math.sin(0.05 * k)), f32(0.1 * math.cos(0.07 * k)),
            f32(0.05 * math.sin(0.03 * k)), f32(math.remainder(0.01 * k, 2 * math.pi)),
            f32(2.0 * math.sin(0.04 * k)))


def _gcs_heartbeat():
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                             0, 0, 0, 3)


class SenderFuzz:
    """The frame sets of one legitimate sender and what both drivers do with them.

    ``own`` is the sender (``sysid``/``compid``); beside it ``foreign`` (system 42, same
    component), ``other`` (same system, component ``other_compid``), ``gcs`` (a ground station,
    255/190) and, with a ``secret``: ``gcs_plain`` (that ground station without the key),
    ``unsigned``, ``wrongkey`` (another key) and ``stale`` (the right key on a stream with
    another link id), all as ``own``. Each hostile datagram is one category drawn uniformly from
    ``CATS`` (plus ``SIGNED_CATS`` when signing); :meth:`_shared` builds the categories both
    sides have, from ``marked(frames, ts)`` (a plausible frame with marker values from that
    sender, never legitimate).
    """

    CATS: tuple[str, ...] = ()
    SIGNED_CATS: tuple[str, ...] = ()

    def __init__(self, seed: int, secret: bytes | None, link_id: int, sysid: int, compid: int,
                 other_compid: int):
        self.rng = np.random.default_rng(seed)
        self.secret = secret
        self.own = Frames(sysid, compid, secret, link_id)
        self.foreign = Frames(42, compid, secret, link_id)
        self.other = Frames(sysid, other_compid, secret, link_id)
        self.gcs = Frames(255, 190, secret, link_id)
        self.cats = self.CATS
        if secret is not None:
            self.gcs_plain = Frames(255, 190)
            self.unsigned = Frames(sysid, compid)
            self.wrongkey = Frames(sysid, compid, OTHER_SECRET, link_id)
            self.stale = Frames(sysid, compid, secret, (link_id + 7) % 256)
            self.cats = self.CATS + self.SIGNED_CATS
        self.sent_legit: list[bytes] = []
        self.cat: Counter[str] = Counter()

    def _draw(self) -> str:
        c = self.cats[int(self.rng.integers(0, len(self.cats)))]
        self.cat[c] += 1
        return c

    def _shared(self, c: str, marked: Callable[..., bytes]) -> bytes | None:
        """The datagram of category ``c`` if both sides have it, else None."""
        rng = self.rng
        if c == "random":
            return random_bytes(rng)
        if c == "truncated":
            return truncate(rng, marked(self.own))
        if c == "bitflip":
            return flip_bits(rng, marked(self.own), self.secret is not None)
        if c == "foreign_sys":
            return marked(self.foreign)
        if c == "replay":               # one of the last 20 legitimate datagrams
            if not self.sent_legit:     # (none yet: random bytes instead)
                self.cat[c] -= 1
                self.cat["random"] += 1
                return random_bytes(rng)
            i = len(self.sent_legit) - 1 - int(rng.integers(0, min(20, len(self.sent_legit))))
            return self.sent_legit[i]
        if c == "gcs_heartbeat":        # never taken for the sender's
            return self.gcs.enc(_gcs_heartbeat())
        if c == "unsigned":
            return marked(self.unsigned)
        if c == "wrong_key":
            return marked(self.wrongkey)
        if c == "forged_future":
            return marked(self.wrongkey, mavlink_time_now() + 3600 * 100_000)
        if c == "stale_stream":
            return marked(self.stale, mavlink_time_now() - 120 * 100_000)
        return None


class VehicleFuzz(SenderFuzz):
    """Datagrams a vehicle (system 1, component 1) might send, and hostile ones."""

    CATS = ("random", "truncated", "bitflip", "nan", "huge_value", "huge_time", "foreign_sys",
            "foreign_comp", "replay", "reorder", "gcs_heartbeat", "gcs_not_for_us",
            "servo_out_of_range", "servo_foreign", "servo_duplicate")
    SIGNED_CATS = ("unsigned", "unsigned_heartbeat", "wrong_key", "forged_future",
                   "stale_stream", "gcs_unsigned")

    def __init__(self, seed: int, secret: bytes | None = None, link_id: int = 0):
        super().__init__(seed, secret, link_id, sysid=1, compid=1, other_compid=190)
        self.expected: dict[int, tuple[float, float, float, float]] = {}
        self.expected_servo: dict[int, tuple[int, int]] = {}
        self.legit_count = 0

    @staticmethod
    def stamp(k: int) -> int:
        return int(round(k * 1e6 / RATE))

    def _att(self, f: Frames, k: int, phi, p, r, psi, ms=None, ts=None) -> bytes:
        ms = int(round(k * 1e3 / RATE)) if ms is None else ms
        return f.enc(mavlink.MAVLink_attitude_message(ms, phi, 0.0, psi, p, 0.0, r), ts)

    def _aoa(self, f: Frames, k: int, ssa, us=None, ts=None) -> bytes:
        us = self.stamp(k) if us is None else us
        return f.enc(mavlink.MAVLink_aoa_ssa_message(us, 0.0, ssa), ts)

    def _servo(self, f: Frames, k: int, us_a: int, us_r: int) -> bytes:
        return f.enc(mavlink.MAVLink_servo_output_raw_message(
            self.stamp(k) % 2**32, 0, us_a, 0, 0, us_r, 0, 0, 0, 0))

    def legit(self, k: int) -> bytes:
        phi, p, r, psi, ssa = legit_values(k)
        us = legit_servo_us(k)
        d = (self._servo(self.own, k, *us) + self._att(self.own, k, phi, p, r, psi)
             + self._aoa(self.own, k, ssa))
        self.sent_legit.append(d)
        self.expected[self.stamp(k)] = (math.radians(ssa), p, r, phi)
        self.expected_servo[self.stamp(k)] = us
        self.legit_count += 1
        return d

    def _marked(self, f: Frames, k: int, ts=None) -> bytes:
        """A plausible frame for sample k with marker values (never legitimate)."""
        if self.rng.random() < 0.5:
            return self._att(f, k, MARK, 0.5, 0.5, 0.0, ts=ts)
        return self._aoa(f, k, 45.0, ts=ts)

    def hostile(self, k: int, n: int) -> list[bytes]:
        """n hostile datagrams to send before legitimate sample k (k >= 3)."""
        rng = self.rng
        out = []
        for _ in range(n):
            c = self._draw()
            d = self._shared(c, lambda f, ts=None: self._marked(f, k, ts))
            if d is not None:
                pass
            elif c in ("nan", "huge_value"):
                if c == "nan":
                    v = (math.nan, math.inf, -math.inf)[int(rng.integers(0, 3))]
                else:
                    v = float(rng.choice([1e30, -1e30, 3.0e38, 1e4]))
                j = int(rng.integers(0, 4))
                if j == 3:
                    d = self._aoa(self.own, k, v)
                else:
                    vals = [0.0, 0.0, 0.0, 0.0]
                    vals[j] = v
                    d = self._att(self.own, k, *vals)
            elif c == "huge_time":
                if rng.random() < 0.5:
                    d = self._aoa(self.own, k, 1.0, us=int(rng.integers(2**40, 2**63)))
                else:
                    d = self._att(self.own, k, 0.1, 0, 0, 0, ms=int(rng.integers(2**31, 2**32)))
            elif c == "foreign_comp":
                d = self._marked(self.other, k)
            elif c == "reorder":
                j = int(rng.integers(1, min(k, 10) + 1))
                d = self._att(self.own, k - j, MARK, 0, 0, 0) + self._aoa(self.own, k - j, 45.0)
            elif c == "servo_out_of_range":
                d = self._servo(self.own, k, *((2500, 1500), (1500, 0))[int(rng.integers(0, 2))])
            elif c == "servo_foreign":
                d = self._servo(self.foreign, k, 1900, 1100)
            elif c == "servo_duplicate":     # for the sample already emitted (it had one)
                d = self._servo(self.own, k - 1, 1900, 1100)
            elif c == "gcs_not_for_us":      # a GCS's command to the vehicle, routed to us too
                d = self.gcs.enc(mavlink.MAVLink_command_long_message(
                    1, 1, 420, 0, 102.0, 4.0, 1.0, 0.0, 0.3, 0.0, 0.0))
            elif c == "gcs_unsigned":
                d = self.gcs_plain.enc(_gcs_heartbeat())
            elif c == "unsigned_heartbeat":
                d = self.unsigned.enc(mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 4, 3))
            else:  # pragma: no cover
                raise AssertionError(c)
            out.append(d)
        return out


class RecordingCore:
    """Wraps the real core: counts steps, non-finite inputs, and keeps the valid rows."""

    def __init__(self, core):
        self._core = core
        self.steps = 0
        self.nonfinite = 0
        self.rows: list[tuple[float, ...]] = []
        self.applied: list[tuple[float, ...]] = []     # applied inputs handed to the core

    def step(self, y, valid, **kw):
        y = np.asarray(y, dtype=float)
        self.steps += 1
        if not np.all(np.isfinite(y)):
            self.nonfinite += 1
        v = np.asarray(valid, dtype=bool)
        for row in y[v]:
            self.rows.append(tuple(float(x) for x in row))
        if kw.get("u_applied") is not None:
            for row in np.asarray(kw["u_applied"], float).reshape(-1, 2):
                self.applied.append(tuple(float(x) for x in row))
        return self._core.step(y, valid, **kw)

    def __getattr__(self, name):
        return getattr(self._core, name)


@dataclass
class FuzzResult:
    sent: int = 0
    hostile: int = 0
    legit: int = 0
    seconds: float = 0.0
    counters: dict = field(default_factory=dict)
    categories: dict = field(default_factory=dict)
    answers: list = field(default_factory=list)       # time_usec of every command received
    unsigned_answers: int = 0
    extra: dict = field(default_factory=dict)

    @property
    def rate(self) -> float:
        return self.sent / self.seconds if self.seconds > 0 else float("nan")


def _recv_until(sock: socket.socket, rx: Codec, pred, timeout: float, sink: list) -> bool:
    """Decode datagrams into ``sink`` until ``pred(msg)`` holds or ``timeout``; True if it did."""
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        sock.settimeout(left)
        try:
            data, addr = sock.recvfrom(65536)
        except (TimeoutError, BlockingIOError):
            return False
        msgs, _ = rx.decode_datagram(data)
        hit = False
        for m in msgs:
            sink.append((m, addr))
            if pred(m):
                hit = True
        if hit:
            return True


def fuzz_service(n_datagrams: int, *, seed: int = 1, secret: bytes | None = None,
                 burst: int = 50, tmpdir=None, timeout_s: float = 120.0) -> FuzzResult:
    """Fuzz an in-process service (udpin on a free loopback port) with ``n_datagrams``."""
    import asyncio

    import config
    from ftc_service import core as core_mod
    from ftc_service.core.design import design
    from ftc_service.link import LinkURL
    from ftc_service.service import Service

    # no link loss: a loaded machine may pause the fuzzer for longer than 25 periods, and after
    # a link loss an unsigned link accepts any plausible timeline (a reordered old sample)
    over: dict[str, dict[str, Any]] = {
        "service": {"rate_hz": RATE, "link_loss_periods": 1_000_000}}
    if secret is not None:
        over["mavlink"] = {"signing_key_file": write_key(os.path.join(tmpdir, "svc.key"), secret)}
    cfg = config.load(overrides=over)
    cores: list[RecordingCore] = []

    def make_core(d):
        c = RecordingCore(core_mod.Core(d, batch=1))
        cores.append(c)
        return c
    consts = {"KINDS": tuple(core_mod.KINDS), "EVENT_DETECTED": core_mod.EVENT_DETECTED,
              "EVENT_CLEARED": core_mod.EVENT_CLEARED, "EVENT_SWITCHED": core_mod.EVENT_SWITCHED,
              "EVENT_UNRECOVERABLE": core_mod.EVENT_UNRECOVERABLE}
    svc = Service(cfg, LinkURL("udpin", "127.0.0.1", 0), "uavF",
                  core_api=(design, make_core, consts))
    box: dict = {}

    def run():
        try:
            box["rc"] = asyncio.run(svc.run())
        except BaseException as exc:  # noqa: BLE001 - reported below
            box["exc"] = exc
    th = threading.Thread(target=run, daemon=True)
    th.start()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    res = FuzzResult()
    try:
        t_end = time.monotonic() + 30
        while not (svc.link is not None and svc.link.transport is not None and svc.sup.core):
            assert "exc" not in box, box.get("exc")
            assert time.monotonic() < t_end, "service did not start"
            time.sleep(0.01)
        # the applied command on (until the service passes its limits to the link itself)
        if svc.link.limits_rad is None:
            lim = cfg.actuators.limit_rad
            svc.link.limits_rad = (float(lim[0]), float(lim[1]))
        applied: list = []
        emit = svc.link.on_sample

        def record(sample):
            applied.append((sample.time_usec, sample.applied, sample.applied_exact))
            emit(sample)
        svc.link.on_sample = record
        target = svc.link.transport.get_extra_info("sockname")[:2]
        rx = Codec(255, 0, SigningSettings(secret) if secret is not None else None)
        fz = VehicleFuzz(seed, secret)
        got: list = []
        k = 0
        t0 = time.monotonic()
        deadline = t0 + timeout_s
        while res.sent < n_datagrams:
            assert time.monotonic() < deadline, f"fuzz_service: out of time after {res.sent}"
            if k >= 3:
                for d in fz.hostile(k, min(burst, n_datagrams - res.sent - 1)):
                    sock.sendto(d, target)
                    res.sent += 1
                    res.hostile += 1
            want = fz.stamp(k)
            sock.sendto(fz.legit(k), target)
            res.sent += 1
            res.legit += 1
            ok = _recv_until(sock, rx, lambda m, want=want: m.get_type() ==
                             "HIL_ACTUATOR_CONTROLS" and m.time_usec == want, 5.0, got)
            assert ok, f"no command answered legitimate sample {k} (t={want} us)"
            k += 1
        res.seconds = time.monotonic() - t0
        # a quiet moment for the last datagrams to be counted
        _recv_until(sock, rx, lambda m: False, 0.05, got)
        res.counters = dict(svc.link.counters)
        res.categories = dict(fz.cat)
        res.answers = [m.time_usec for m, _ in got if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
        res.unsigned_answers = sum(1 for m, _ in got if secret is not None
                                   and not getattr(m, "_signed", False))
        core = cores[-1] if cores else None
        res.extra = {"expected": fz.expected, "core_steps": core.steps if core else 0,
                     "core_nonfinite": core.nonfinite if core else 0,
                     "core_rows": core.rows if core else [], "legit_samples": fz.legit_count,
                     "core_applied": core.applied if core else [],
                     "service_counters": dict(svc.sup.counters),
                     "last_heartbeat": svc.link.last_heartbeat,
                     "applied": applied, "expected_servo": fz.expected_servo,
                     "limits_rad": svc.link.limits_rad}
    finally:
        if svc.loop is not None and th.is_alive():
            svc.loop.call_soon_threadsafe(svc.stop)
        th.join(15)
        sock.close()
    assert not th.is_alive(), "service did not stop"
    if "exc" in box:
        raise box["exc"]
    return res


# ========================================================================================= sim
def legit_command(k: int) -> tuple[float, float]:
    return f32(0.5 * math.sin(0.1 * k)), f32(0.3 * math.cos(0.13 * k))


class ServiceSideFuzz(SenderFuzz):
    """Commands a service (system 1, component 191) might send to the simulator, and hostile
    ones."""

    CATS = ("random", "truncated", "bitflip", "nan", "huge_time", "future", "stale", "replay",
            "foreign_sys", "own_comp", "not_for_us", "bad_group", "cmd_not_for_us",
            # a ground station (system 255): addressed elsewhere, or to us but harmless
            "gcs_not_for_us", "gcs_cmd_not_for_us", "gcs_rc_release", "gcs_heartbeat",
            "gcs_inject_clear", "gcs_unsupported_cmd")
    SIGNED_CATS = ("unsigned", "wrong_key", "forged_future", "stale_stream", "gcs_unsigned")

    def __init__(self, seed: int, secret: bytes | None = None, link_id: int = 0):
        super().__init__(seed, secret, link_id, sysid=1, compid=191, other_compid=1)

    @staticmethod
    def hil(time_usec: int, a: float, r: float):
        c = [0.0] * 16
        c[0], c[2] = a, r
        return mavlink.MAVLink_hil_actuator_controls_message(time_usec, c, 0, 1)

    def legit(self, time_usec: int, k: int) -> bytes:
        d = self.own.enc(self.hil(time_usec, *legit_command(k)))
        self.sent_legit.append(d)
        return d

    def hostile(self, time_usec: int, n: int) -> list[bytes]:
        rng = self.rng
        per = int(round(1e6 / RATE))
        out = []
        for _ in range(n):
            c = self._draw()
            mark = self.hil(time_usec, MARK, -MARK)
            d = self._shared(c, lambda f, ts=None, mark=mark: f.enc(mark, ts))
            if d is not None:
                pass
            elif c == "nan":
                v = (math.nan, math.inf, -math.inf)[int(rng.integers(0, 3))]
                d = self.own.enc(self.hil(time_usec, v, 0.0) if rng.random() < 0.5
                                 else self.hil(time_usec, 0.0, v))
            elif c == "huge_time":
                d = self.own.enc(self.hil(int(rng.integers(2**40, 2**63)), 0.9, 0.9))
            elif c == "future":
                d = self.own.enc(self.hil(time_usec + per * int(rng.integers(1, 6)), 0.9, 0.9))
            elif c == "stale":           # needs time_usec >= one period (not sample 0)
                j = int(rng.integers(1, min(5, time_usec // per) + 1))
                d = self.own.enc(self.hil(time_usec - per * j, 0.9, 0.9))
            elif c == "own_comp":
                d = self.other.enc(mark)
            elif c == "not_for_us":
                ctl = [MARK, 0, MARK, 0, 0, 0, 0, 0]
                d = self.own.enc(mavlink.MAVLink_set_actuator_control_target_message(
                    time_usec, 0, 9, 1, ctl))
            elif c == "bad_group":
                ctl = [MARK, 0, MARK, 0, 0, 0, 0, 0]
                d = self.own.enc(mavlink.MAVLink_set_actuator_control_target_message(
                    time_usec, 2, 1, 1, ctl))
            elif c == "cmd_not_for_us":
                d = self.own.enc(mavlink.MAVLink_command_long_message(
                    9, 1, 420, 0, 102.0, 4.0, 1.0, 0.0, 0.3, 0.0, 0.0))
            elif c == "gcs_not_for_us":
                d = self.gcs.enc(mavlink.MAVLink_rc_channels_override_message(
                    9, 1, 1900, 1500, 1500, 1100, 0, 0, 0, 0))
            elif c == "gcs_cmd_not_for_us":
                d = self.gcs.enc(mavlink.MAVLink_command_long_message(
                    1, 50, 420, 0, 102.0, 4.0, 1.0, 0.0, 0.3, 0.0, 0.0))
            elif c == "gcs_rc_release":        # for us, but no channel overridden
                d = self.gcs.enc(mavlink.MAVLink_rc_channels_override_message(
                    1, 1, 0, 0, 0, 0, 0, 0, 0, 0))
            elif c == "gcs_inject_clear":      # FAILURE_TYPE OK: clears (nothing is active)
                d = self.gcs.enc(mavlink.MAVLink_command_long_message(
                    1, 1, 420, 0, 102.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0))
            elif c == "gcs_unsupported_cmd":   # MAV_CMD_COMPONENT_ARM_DISARM: UNSUPPORTED
                d = self.gcs.enc(mavlink.MAVLink_command_long_message(
                    1, 0, 400, 0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
            elif c == "gcs_unsigned":          # a GCS without the key, flying the aileron
                d = self.gcs_plain.enc(mavlink.MAVLink_rc_channels_override_message(
                    1, 1, 1900, 1500, 1500, 1100, 0, 0, 0, 0))
            else:  # pragma: no cover
                raise AssertionError(c)
            out.append(d)
        return out


def fuzz_sim(n_datagrams: int, *, seed: int = 2, secret: bytes | None = None, burst: int = 50,
             tmpdir=None, timeout_s: float = 120.0) -> FuzzResult:
    """Fuzz an in-process simulator (lockstep, udpout to our socket) with ``n_datagrams``;
    returns the result with the simulator's summary and truth rows in ``extra``."""
    from sim_bridge.cli import parse_options
    from sim_bridge.sim import run_simulator

    # sample 0 is answered alone, each later one after up to ``burst`` hostile datagrams:
    # exactly n_datagrams in all
    n_rounds = 1 + -(-(n_datagrams - 1) // (burst + 1))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    port = sock.getsockname()[1]
    truth = os.path.join(tmpdir, "fuzz_truth.csv")
    argv = ["--mavlink", f"udpout:127.0.0.1:{port}", "--lockstep", "--duration",
            f"{n_rounds / RATE:.6f}", "--rate", f"{RATE:g}", "--truth", truth]
    if secret is not None:
        cfgp = os.path.join(tmpdir, "sim.toml")
        key = write_key(os.path.join(tmpdir, "sim.key"), secret)
        with open(cfgp, "w") as fh:
            fh.write(f'[mavlink]\nsigning_key_file = "{key}"\n')
        argv += ["--config", cfgp]
    cfg, opts, _ = parse_options(argv)
    box: dict = {}
    started = threading.Event()

    def on_started(sim) -> None:
        box["sim"] = sim
        started.set()

    def run():
        try:
            box["summary"] = run_simulator(cfg, opts, started=on_started,
                                           stopper=lambda fn: box.update(stop=fn))
        except BaseException as exc:  # noqa: BLE001
            box["exc"] = exc
        finally:
            started.set()
    th = threading.Thread(target=run, daemon=True)
    th.start()
    res = FuzzResult()
    rx = Codec(255, 0, SigningSettings(secret) if secret is not None else None)
    fz = ServiceSideFuzz(seed, secret)
    try:
        assert started.wait(20), "simulator did not start"
        if "exc" in box:
            raise box["exc"]
        t0 = time.monotonic()
        deadline = t0 + timeout_s
        answered: set[int] = set()
        k_of: dict[int, int] = {}
        unsigned_in = 0
        final = int(round(n_rounds * 1e6 / RATE))
        peer = None
        while True:
            assert time.monotonic() < deadline, f"fuzz_sim: out of time after {res.sent}"
            sock.settimeout(min(2.0, max(deadline - time.monotonic(), 0.01)))
            try:
                data, peer = sock.recvfrom(65536)
            except TimeoutError:
                if not th.is_alive():
                    break
                continue
            msgs, _ = rx.decode_datagram(data)
            for m in msgs:
                if secret is not None and not getattr(m, "_signed", False):
                    unsigned_in += 1
                if m.get_type() != "AOA_SSA":
                    continue
                t = m.time_usec
                if t >= final:
                    break
                if t in answered:            # the sim re-sent its sample: answer afresh
                    sock.sendto(fz.legit(t, k_of[t]), peer)
                    res.sent += 1
                    res.legit += 1
                    res.extra["reanswers"] = res.extra.get("reanswers", 0) + 1
                    continue
                k = len(answered)
                n = min(burst, n_datagrams - res.sent - 1) if t > 0 else 0
                for d in fz.hostile(t, max(n, 0)):
                    sock.sendto(d, peer)
                    res.sent += 1
                    res.hostile += 1
                answered.add(t)
                k_of[t] = k
                sock.sendto(fz.legit(t, k), peer)
                res.sent += 1
                res.legit += 1
            else:
                continue
            break
        res.seconds = time.monotonic() - t0
        th.join(20)
        assert not th.is_alive(), "simulator did not finish"
        if "exc" in box:
            raise box["exc"]
        sim = box["sim"]
        s = box["summary"]
        res.counters = {"rx_datagrams": sim.link.rx_datagrams if sim.link else None,
                        "dropped": dict(s["dropped"]), "commands": dict(s["commands"]),
                        "ignored": dict(s["ignored"]), "signing": dict(sim.codec.counters),
                        "injections": dict(s["injections"]),
                        "heartbeats_in": s["heartbeats_in"]}
        res.categories = dict(fz.cat)
        res.unsigned_answers = unsigned_in
        res.extra.update(summary=s, truth=truth, rounds=len(answered))
    finally:
        if th.is_alive() and "stop" in box:
            box["stop"]()
            th.join(10)
        sock.close()
    return res
