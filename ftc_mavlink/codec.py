"""The sans-IO MAVLink 2 codec both endpoints use.

pymavlink's ``MAVLink`` object (here :class:`~ftc_mavlink.signing.SignedMAVLink`) only packs
messages we hand it and parses bytes we hand it; all I/O belongs to the endpoint (asyncio).

Decoding is done one UDP datagram at a time: the parser's buffer is reset before and after
each datagram, so a truncated frame in one datagram can never swallow the start of the next
one, and one parser serves every peer (the signing state -- the streams' timestamps -- must be
one for all source addresses, or a replay from a new address would look like a new stream).

The tick's fast path (:mod:`ftc_mavlink.fast`, issue 13): a datagram made only of frames of the
message types named in ``fast`` (the service: ATTITUDE, AOA_SSA, SERVO_OUTPUT_RAW) is decoded
with precompiled ``struct`` formats, with exactly pymavlink's verdicts (tests/test_mavlink_fast.py);
any other datagram goes to pymavlink's parser untouched. :meth:`Codec.encode_fast` packs one
message from its field values, byte for byte what :meth:`Codec.encode` makes of it.

Every rejected part of a datagram is named by a drop reason (:data:`DROP_REASONS`). A datagram
from which nothing decodes yields exactly **one** reason (its first failure), so an endpoint
that counts reasons accounts for every datagram it could not use; junk next to good frames
yields one reason per bad part.
"""
from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Callable, Iterable, Sequence

from .dialect import mavlink
from .fast import FastDecoder, FastEncoder
from .signing import (
    RESERVE_10US,
    SIGNING_REASONS,
    SignedMAVLink,
    SigningSettings,
    TimestampStore,
    mavlink_time_now,
)

__all__ = ["Codec", "DROP_REASONS", "drop_reason_of_bad_data"]

log = logging.getLogger("ftc_mavlink.codec")

DROP_REASONS = ("bad_prefix", "bad_crc", "bad_length", "bad_flags", "malformed",
                "unknown_msgid", "truncated") + SIGNING_REASONS


def drop_reason_of_bad_data(reason: str) -> str:
    """Short counter name for a pymavlink ``MAVLink_bad_data`` reason string."""
    r = reason.lower()
    if r.startswith("signature "):
        why = r[len("signature "):]
        return why if why in SIGNING_REASONS else "bad_signature"
    if "prefix" in r:
        return "bad_prefix"
    if "crc" in r:
        return "bad_crc"
    if "length" in r or "unpack" in r:
        return "bad_length"
    if "incompat" in r:
        return "bad_flags"
    if "signature" in r:
        return "bad_signature"
    return "malformed"


class Codec:
    """Encode with our own sequence numbers (signed when signing is on); decode whole
    datagrams robustly.

    ``counters``: ``signed_in`` (frames with a verified signature), ``unsigned_heartbeat_in``
    (accepted under ``accept_unsigned_heartbeat``), ``timestamp_saves``, ``timestamp_save_errors``.

    Timestamps (with ``timestamp_file``): loaded at construction (and written once, so an
    unusable file is refused at start-up), then a snapshot every ``save_interval_s`` while we
    send, written by a thread, and a last synchronous write at :meth:`close`. Should our own
    timestamp reach the value stored in the file (more than :data:`RESERVE_10US` ahead of the
    last written snapshot), the next packet waits for a synchronous write.
    """

    def __init__(self, system_id: int, component_id: int,
                 signing: SigningSettings | None = None, *,
                 clock: Callable[[], float] = time.time,
                 monotonic: Callable[[], float] = time.monotonic,
                 fast: Iterable[str] = ()) -> None:
        self.mav = SignedMAVLink(system_id, component_id, signing)
        # datagrams made only of these message types skip pymavlink's parser (ftc_mavlink.fast)
        self._fast = FastDecoder(self.mav, fast) if fast else None
        self.fast_errors = 0                # datagrams the fast path failed on (a defect)
        self.signing = signing
        self.clock = clock
        self.monotonic = monotonic
        self._counters: Counter[str] = Counter()
        self.store: TimestampStore | None = None
        self._next_save = 0.0
        self._retry_at = 0.0                     # after a failed synchronous write
        self._closed = False
        if signing is not None:
            s = self.mav.signing
            s.timestamp = mavlink_time_now(clock)
            if signing.timestamp_file:
                self.store = TimestampStore(
                    signing.timestamp_file, f"{system_id}/{component_id}/{signing.link_id}",
                    signing.key_id)
                own, streams = self.store.load()
                s.timestamp = max(s.timestamp, own)
                s.stream_timestamps.update(streams)
                try:
                    self.save()
                except OSError as exc:
                    from config import ConfigError
                    raise ConfigError(f"config key mavlink.signing_timestamp_file: "
                                      f"{signing.timestamp_file!r}: cannot write: "
                                      f"{exc.strerror or exc}") from None
                log.info("signing timestamps from %s: own %d, %d stream(s)",
                         signing.timestamp_file, s.timestamp, len(streams))

    @classmethod
    def from_config(cls, mc, component_id: int, **kw) -> Codec:
        """The codec of an endpoint from ``config.MavlinkConfig`` (signing per its keys)."""
        return cls(mc.system_id, component_id, SigningSettings.from_config(mc), **kw)

    @property
    def signing_on(self) -> bool:
        return self.signing is not None

    def trusted(self, m) -> bool:
        """May this message change who we talk to? Signing off: yes; on: only if signed (an
        unsigned HEARTBEAT accepted under ``accept_unsigned_heartbeat`` is not)."""
        return self.signing is None or bool(getattr(m, "_signed", False))

    # ------------------------------------------------------------------ encoding
    def encode(self, msg) -> bytes:
        """One frame of a pymavlink message (signed when signing is on)."""
        self._before_packet()
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def encode_fast(self, encoder: FastEncoder, values: Sequence) -> bytes:
        """The frame :meth:`encode` makes of ``encoder``'s message with these field values
        (wire order, arrays flattened; ``ftc_mavlink.fast``), without a message object."""
        self._before_packet()
        buf = encoder.pack(self.mav, values)
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def _before_packet(self) -> None:
        """Signing: our timestamp at least the wall clock, and kept in the file in time."""
        if self.signing is not None:
            s = self.mav.signing
            now = mavlink_time_now(self.clock)
            if now > s.timestamp:
                s.timestamp = now
            st = self.store
            if st is not None:
                if s.timestamp + 1 >= st.durable_own:
                    if self.monotonic() >= self._retry_at:
                        self._save_quietly()        # out of reserve: write before sending
                elif self.monotonic() >= self._next_save:
                    st.submit(self._own_to_store(), dict(s.stream_timestamps))
                    self._next_save = self.monotonic() + self.signing.save_interval_s

    @property
    def timestamp(self) -> int:
        """The signing timestamp the next outgoing packet will carry (at least)."""
        return self.mav.signing.timestamp

    @property
    def counters(self) -> dict[str, int]:
        out = dict(self._counters)
        if self.store is not None:
            out["timestamp_saves"] = self.store.saves
            if self.store.errors:
                out["timestamp_save_errors"] = self.store.errors
        return out

    # ------------------------------------------------------------------ persistence
    def _own_to_store(self) -> int:
        s = self.mav.signing
        return max(s.timestamp, mavlink_time_now(self.clock)) + RESERVE_10US

    def save(self, clean: bool = False) -> None:
        """Write the signing timestamps now, synchronously (OSError on failure)."""
        if self.store is None:
            return
        assert self.signing is not None               # a store exists only with signing
        s = self.mav.signing
        self.store.save(self._own_to_store(), dict(s.stream_timestamps), clean=clean)
        self._next_save = self.monotonic() + self.signing.save_interval_s

    def _save_quietly(self, clean: bool = False) -> None:
        try:
            self.save(clean)
        except OSError as exc:
            st = self.store
            assert st is not None                         # save() raises only with a store
            st.errors += 1
            st.last_error = exc
            self._retry_at = self._next_save = self.monotonic() + 1.0
            if st.errors in (1, 10, 100, 1000):
                log.warning("cannot save signing timestamps to %s: %s (%d failures)",
                            st.path, exc, st.errors)

    def close(self) -> None:
        """Finish the writer thread and save the timestamps a last time (idempotent)."""
        if not self._closed:
            self._closed = True
            if self.store is not None:
                self.store.stop()
                self._save_quietly(clean=True)

    # ------------------------------------------------------------------ decoding
    def _reset(self) -> None:
        m = self.mav
        m.buf = bytearray()
        m.buf_index = 0
        m.expected_length = mavlink.HEADER_LEN_V1 + 2
        m.have_prefix_error = False

    def decode_datagram(self, data: bytes) -> tuple[list, list[str]]:
        """Decode one datagram: (good messages, drop reasons of the bad parts).

        Never raises on bad input: random bytes, truncated frames, bad CRCs, unknown message
        ids and signature failures all come back as drop reasons; a datagram without any good
        message gives exactly one reason.
        """
        fast = None
        if self._fast is not None:
            try:
                fast = self._fast.decode(data)
            except Exception:  # a defect of the fast path: say so, let pymavlink decode it
                self.fast_errors += 1
                if self.fast_errors in (1, 100, 10_000):
                    log.exception("fast MAVLink decode failed (%d times); pymavlink decodes",
                                  self.fast_errors)
        if fast is not None:
            good, bad = fast
        else:
            good, bad = self._parse(data)
        if self.signing is not None:
            for m in good:
                if m._signed:
                    self._counters["signed_in"] += 1
                else:
                    self._counters["unsigned_heartbeat_in"] += 1
        if not good and len(bad) > 1:
            del bad[1:]
        return good, bad

    def _parse(self, data: bytes) -> tuple[list, list[str]]:
        """pymavlink's parser on one datagram (its buffer reset before and after)."""
        self._reset()
        good: list = []
        bad: list[str] = []
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # pymavlink should not raise with robust_parsing; be safe
            msgs = []
            bad.append("malformed")
        for m in msgs:
            t = m.get_type()
            if t == "BAD_DATA":
                bad.append(drop_reason_of_bad_data(str(getattr(m, "reason", ""))))
            elif t.startswith("UNKNOWN_"):
                bad.append("unknown_msgid")
            else:
                good.append(m)
        if self.mav.buf_len() > 0:
            bad.append("truncated")
        self._reset()
        return good, bad
