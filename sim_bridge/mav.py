"""MAVLink 2 codec (pymavlink ``ardupilotmega`` dialect) used sans-IO.

The pymavlink ``MAVLink`` object is used only to encode (``msg.pack``) and to decode bytes we
hand it; all I/O is ours (asyncio, see :mod:`sim_bridge.link`). Decoding is done one UDP datagram
at a time: the parser's buffer is reset before and after each datagram, so a truncated frame in
one datagram can never swallow the start of the next one.
"""
from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # before any pymavlink import (mavutil reads it)

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

__all__ = ["mavlink", "Codec", "drop_reason_of_bad_data"]


def drop_reason_of_bad_data(reason: str) -> str:
    """Short counter name for a pymavlink ``MAVLink_bad_data`` reason string."""
    r = reason.lower()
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
    """Encode with our own sequence numbers; decode whole datagrams robustly."""

    def __init__(self, system_id: int, component_id: int) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True

    def encode(self, msg) -> bytes:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def _reset(self) -> None:
        m = self.mav
        m.buf = bytearray()
        m.buf_index = 0
        m.expected_length = mavlink.HEADER_LEN_V1 + 2
        m.have_prefix_error = False

    def decode_datagram(self, data: bytes) -> tuple[list, list[str]]:
        """Decode one datagram: (good messages, list of drop reasons for the bad parts).

        Never raises on bad input: random bytes, truncated frames, bad CRCs and unknown message
        ids all come back as drop reasons.
        """
        self._reset()
        good: list = []
        bad: list[str] = []
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception as exc:  # pymavlink should not raise with robust_parsing; be safe
            msgs = []
            bad.append("malformed")
            del exc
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
