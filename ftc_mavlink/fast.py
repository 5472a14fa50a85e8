"""The tick's fast path: MAVLink 2 frames of a few message types decoded and encoded with
precompiled ``struct`` formats, beside pymavlink's generic parser (issue 13: the service's CPU
per tick).

pymavlink parses a datagram byte stream one frame at a time through a generic state machine
and builds a full message object per frame (header object, buffer copies, field re-ordering);
on the three frames of a telemetry sample that is most of what a Python MAVLink loop costs.
Here, for the message types given (the tick's: ATTITUDE, AOA_SSA, SERVO_OUTPUT_RAW), a whole
datagram is checked in one pass, then decoded:

1. **Framing, all or nothing, no state touched.** Every frame from the first byte on must be
   MAVLink 2 (marker 0xFD), carry incompat flags 0 or ``MAVLINK_IFLAG_SIGNED`` only, be one of
   the fast message ids, lie whole in the datagram (10-byte header + payload + CRC + the
   13-byte signature block when flagged) and pass its CRC-16/MCRF4XX with the message's CRC
   extra (pymavlink's own dialect table: ``crc_extra``, the ``unpacker`` format). Anything
   else -- a bad prefix, a MAVLink 1 frame, a bad CRC, unknown or other message ids, bytes
   left over -- and :meth:`FastDecoder.decode` returns None before any state moved: the
   caller hands the datagram to pymavlink, which then decodes it exactly as if the fast path
   did not exist.
2. **Signatures, frame by frame, with pymavlink's (fixed) rules.** With a signing key, each
   frame goes through the very functions the pymavlink parser calls
   (:meth:`ftc_mavlink.signing.SignedMAVLink.check_signature`: HMAC first, then the stream
   ``(link id, system, component)`` timestamp newer than its last, or a new stream at most one
   minute behind ours; and the ``allow_unsigned_callback`` for unsigned frames), in frame
   order, so a frame's acceptance and the streams' timestamps come out as pymavlink's. A
   rejected frame is a drop reason (``unsigned``, ``bad_signature``, ``replayed``,
   ``stale_timestamp``); the others are still decoded, as pymavlink does. Without a key,
   signed frames are taken unverified (``_signed`` false), as pymavlink does.
3. **Payload.** MAVLink 2 trims trailing zero bytes: a short payload is zero-extended to the
   message's size, a longer one cut to it (pymavlink's rule), unpacked with the message's own
   ``struct`` format, in wire order.

A decoded frame is a :class:`FastMessage`: a tuple that reads like a pymavlink message for what
the endpoints use (``get_type``, ``get_msgId``, ``get_srcSystem``, ``get_srcComponent``,
``get_seq``, ``_signed``, ``_link_id``, every field by name). Message types with array or
character fields are refused at construction (their field order and string termination are
pymavlink's business). pymavlink's statistics counters (``total_packets_received``,
``signing.goodsig_count``, ...) are not advanced by frames decoded here.

:class:`FastEncoder` packs one message type from its field values in wire order exactly as
pymavlink's ``MAVLink_message._pack`` does (same ``struct`` format, trailing zeros trimmed down
to one byte, header, CRC with the CRC extra, and when signing the link id, the 48-bit
timestamp, the first 6 bytes of SHA-256(secret + frame), and the timestamp advanced by one);
``tests/test_mavlink_fast.py`` checks it byte for byte against pymavlink, and the decoder's
accept/reject against pymavlink's parser on random, malformed, truncated, bad-CRC,
bad-signature and replayed datagrams.
"""
from __future__ import annotations

import hashlib
import struct
from collections.abc import Callable, Iterable, Sequence
from operator import itemgetter
from typing import Any

from .dialect import mavlink

__all__ = ["FastDecoder", "FastEncoder", "FastMessage", "crc_mcrf4xx", "TICK_TELEMETRY"]

#: the telemetry messages of one sample (INTERFACES.md, MAVLink), decoded on the fast path
TICK_TELEMETRY = ("ATTITUDE", "AOA_SSA", "SERVO_OUTPUT_RAW")

_HDR = struct.Struct("<BBBBBBBHB")   # marker, len, incompat, compat, seq, sys, comp, msgid
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_SIG_BLOCK = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
_LINK_TS = struct.Struct("<BQ")
_MARKER_V2 = mavlink.PROTOCOL_MARKER_V2


def _crc_fallback(data, initial: int = 0xFFFF) -> int:
    c = mavlink.x25crc()
    c.crc = initial
    c.accumulate(bytes(data))
    return int(c.crc)


#: CRC-16/MCRF4XX (MAVLink's X.25 checksum): fastcrc when pymavlink has it, else pymavlink's own
crc_mcrf4xx: Callable[..., int] = (mavlink.mcrf4xx if mavlink.mcrf4xx is not None
                                   else _crc_fallback)


def _message_class(cls: Any) -> Any:
    """pymavlink's class of a message type name or class."""
    if isinstance(cls, str):
        name = "MAVLink_" + cls.lower() + "_message"
        found = getattr(mavlink, name, None)
        if found is None:
            raise ValueError(f"no MAVLink message {cls!r} in the ardupilotmega dialect")
        cls = found
    return cls


class FastMessage(tuple):
    """A frame decoded on the fast path: ``(system, component, signed, link_id, seq, *fields
    in wire order)``, read like a pymavlink message (``get_type()``, fields by name)."""

    __slots__ = ()
    msgname = ""
    id = -1
    fieldnames: Sequence[str] = ()

    def get_type(self) -> str:
        return self.msgname

    def get_msgId(self) -> int:
        return self.id

    def get_srcSystem(self) -> int:
        return self[0]

    def get_srcComponent(self) -> int:
        return self[1]

    @property
    def _signed(self) -> bool:
        return self[2]

    @property
    def _link_id(self) -> int | None:
        return self[3]

    def get_signed(self) -> bool:
        return self[2]

    def get_link_id(self) -> int | None:
        return self[3]

    def get_seq(self) -> int:
        return self[4]

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"mavpackettype": self.msgname}
        for f in self.fieldnames:
            d[f] = getattr(self, f)
        return d

    def __repr__(self) -> str:
        return f"{self.msgname} {self.to_dict()}"


_HEAD = 5                               # entries before the fields in a FastMessage


class _Spec:
    """One message type of the fast path: id, CRC extra, payload format, message class."""

    __slots__ = ("id", "name", "extra", "unpacker", "size", "zeros", "cls")

    def __init__(self, cls: Any) -> None:
        cls = _message_class(cls)
        if any(n != 1 for n in cls.lengths) or "s" in cls.unpacker.format \
                or "c" in cls.unpacker.format:
            raise ValueError(f"{cls.msgname}: array or char fields are not on the fast path")
        self.id = int(cls.id)
        self.name = str(cls.msgname)
        self.extra = bytes((cls.crc_extra,))
        self.unpacker = cls.unpacker
        self.size = cls.unpacker.size
        self.zeros = bytes(self.size)
        attrs: dict[str, Any] = {"__slots__": (), "msgname": self.name, "id": self.id,
                                 "fieldnames": tuple(cls.fieldnames)}
        for k, f in enumerate(cls.ordered_fieldnames):
            attrs[f] = property(itemgetter(_HEAD + k), doc=f"{self.name}.{f}")
        self.cls = type(f"Fast_{self.name}", (FastMessage,), attrs)


class FastDecoder:
    """Decode datagrams made only of frames of the given message types (module docstring).

    ``mav``: the endpoint's parser (a :class:`ftc_mavlink.signing.SignedMAVLink`, or any
    pymavlink ``MAVLink``): its signing state and its signature functions are the ones used.
    """

    def __init__(self, mav: Any, types: Iterable[Any] = TICK_TELEMETRY) -> None:
        self.mav = mav
        self.specs: dict[int, _Spec] = {}
        for t in types:
            s = _Spec(t)
            self.specs[s.id] = s

    def decode(self, data: bytes) -> tuple[list, list[str]] | None:
        """(messages, drop reasons of the frames whose signature was refused), or None: not
        a datagram of fast frames only, nothing changed, decode it with pymavlink."""
        n = len(data)
        specs = self.specs
        unpack_hdr = _HDR.unpack_from
        crc = crc_mcrf4xx
        view = memoryview(data)
        checking = self.mav.signing.secret_key is not None
        frames = []
        good: list = []
        i = 0
        while i < n:
            if n - i < 12:
                return None
            magic, mlen, inc, _compat, seq, sysid, comp, lo, hi = unpack_hdr(data, i)
            if magic != _MARKER_V2 or inc & ~_SIGNED:
                return None
            spec = specs.get(lo | hi << 16)
            if spec is None:
                return None
            pend = i + 10 + mlen
            end = pend + 2 + (_SIG_BLOCK if inc else 0)
            if end > n:
                return None
            if crc(spec.extra, crc(view[i + 1:pend])) != data[pend] | data[pend + 1] << 8:
                return None
            if checking:
                frames.append((i, pend, end, inc, seq, sysid, comp, spec))
            else:                       # no state to move: decode in the same pass
                good.append(spec.cls((sysid, comp, False, None, seq)
                                     + self._values(spec, data, i, pend)))
            i = end
        if not checking:
            return good, []
        bad: list[str] = []
        for i, pend, end, inc, seq, sysid, comp, spec in frames:
            why = self._check(data[i:end], inc, sysid, comp, spec.id)
            if why is not None:
                bad.append(why)
                continue
            signed = bool(inc)
            good.append(spec.cls((sysid, comp, signed, data[end - _SIG_BLOCK] if signed else None,
                                  seq) + self._values(spec, data, i, pend)))
        return good, bad

    @staticmethod
    def _values(spec: _Spec, data: bytes, i: int, pend: int) -> tuple:
        """The fields (wire order) of the frame at ``data[i:]`` whose payload ends at pend."""
        mlen = pend - i - 10
        if mlen >= spec.size:                # longer than the message: the rest is ignored
            return spec.unpacker.unpack_from(data, i + 10)
        return spec.unpacker.unpack(data[i + 10:pend] + spec.zeros[mlen:])  # zeros trimmed

    def _check(self, frame: bytes, inc: int, sysid: int, comp: int, msgid: int) -> str | None:
        """pymavlink ``MAVLink.decode``'s signature decision on one frame (with a key): None if
        accepted, else the drop reason (``SignedMAVLink.sig_fail``; "bad_signature" when the
        parser object does not say why)."""
        mav = self.mav
        mav.sig_fail = None
        cb = mav.signing.allow_unsigned_callback
        if inc:
            ok = mav.check_signature(frame, sysid, comp)
            if not ok and cb is not None:
                ok = cb(mav, msgid)
        else:
            ok = cb is not None and cb(mav, msgid)
        if ok:
            return None
        why = getattr(mav, "sig_fail", None)
        return why if why is not None else "bad_signature"


class FastEncoder:
    """Pack one message type from its field values in wire order (``ordered_fieldnames``,
    arrays flattened), byte for byte as pymavlink's ``pack`` (module docstring)."""

    __slots__ = ("id", "name", "extra", "packer", "fields")

    def __init__(self, cls: Any) -> None:
        cls = _message_class(cls)
        self.id = int(cls.id)
        self.name = str(cls.msgname)
        self.extra = bytes((cls.crc_extra,))
        self.packer = cls.unpacker
        self.fields = tuple(cls.ordered_fieldnames)

    def pack(self, mav: Any, values: Sequence[Any]) -> bytes:
        """One MAVLink 2 frame with ``mav``'s sequence number, ids and signing state (the
        caller advances ``mav.seq``, as around pymavlink's ``pack``)."""
        payload = self.packer.pack(*values)
        p = payload.rstrip(b"\x00") or payload[:1]
        s = mav.signing
        sign = s.sign_outgoing
        msgid = self.id
        buf = _HDR.pack(_MARKER_V2, len(p), _SIGNED if sign else 0, 0, mav.seq, mav.srcSystem,
                        mav.srcComponent, msgid & 0xFFFF, msgid >> 16) + p
        c = crc_mcrf4xx(self.extra, crc_mcrf4xx(memoryview(buf)[1:]))
        buf += bytes((c & 0xFF, c >> 8))
        if sign:
            buf += _LINK_TS.pack(s.link_id, s.timestamp)[:7]
            buf += hashlib.sha256(s.secret_key + buf).digest()[:6]
            s.timestamp += 1
        return buf
