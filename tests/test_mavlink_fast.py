"""The tick's fast path (ftc_mavlink.fast) against pymavlink: the decoder accepts and rejects
exactly what pymavlink's parser (our SignedMAVLink) does, with the same messages, drop reasons
and signing state, over many random, malformed, truncated, bad-CRC, bad-signature and replayed
datagrams (the fuzz generators of tests/fuzztools.py plus frames aimed at the fast path's own
checks); the encoder makes pymavlink's bytes exactly."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from ftc_mavlink import Codec, SigningSettings, mavlink, mavlink_time_now
from ftc_mavlink.fast import TICK_TELEMETRY, FastDecoder, FastEncoder, crc_mcrf4xx

from fuzztools import OTHER_SECRET, SECRET, Frames, VehicleFuzz, flip_bits, truncate

N_ROUNDS = 400          # legitimate samples per stream; ~12 hostile datagrams each


def _key(v):
    """A field value compared bit for bit (NaN == NaN, -0.0 != 0.0)."""
    if isinstance(v, float):
        return ("f", struct.pack("<d", v))
    if isinstance(v, (list, tuple)):
        return tuple(_key(x) for x in v)
    return v


def _msg(m) -> tuple:
    return (m.get_type(), m.get_msgId(), m.get_srcSystem(), m.get_srcComponent(),
            bool(m._signed), m._link_id, m.get_seq(),
            tuple((f, _key(getattr(m, f))) for f in m.fieldnames))


def _signing_state(c: Codec) -> tuple:
    s = c.mav.signing
    return (s.timestamp, dict(s.stream_timestamps))


class Pair:
    """The same receiver twice: one with the fast path, one pymavlink only, same state."""

    def __init__(self, secret: bytes | None, **kw) -> None:
        sg = SigningSettings(secret, **kw) if secret is not None else None
        self.fast = Codec(1, 191, sg, fast=TICK_TELEMETRY)
        self.ref = Codec(1, 191, sg)
        if sg is not None:
            self.fast.mav.signing.timestamp = self.ref.mav.signing.timestamp
        self.hits = 0
        fd = self.fast._fast
        assert fd is not None
        decode = fd.decode

        def counted(data):
            out = decode(data)
            self.hits += out is not None
            return out
        fd.decode = counted                     # type: ignore[method-assign]

    def check(self, data: bytes) -> tuple[list, list[str]]:
        got = self.fast.decode_datagram(data)
        want = self.ref.decode_datagram(data)
        assert [_msg(m) for m in got[0]] == [_msg(m) for m in want[0]], data.hex()
        assert got[1] == want[1], data.hex()
        assert _signing_state(self.fast) == _signing_state(self.ref), data.hex()
        assert self.fast.counters == self.ref.counters
        return want


def _raw_frame(rng, cls, payload: bytes) -> bytes:
    """An unsigned frame of message class ``cls`` (system 1, component 1) carrying exactly
    ``payload`` (any length, valid CRC)."""
    hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, int(rng.integers(0, 256)), 1, 1,
                      cls.id & 0xFFFF, cls.id >> 16)
    crc = crc_mcrf4xx(bytes((cls.crc_extra,)), crc_mcrf4xx(hdr[1:] + payload))
    return hdr + payload + struct.pack("<H", crc)


_TICK_CLASSES = [mavlink.MAVLink_attitude_message, mavlink.MAVLink_aoa_ssa_message,
                 mavlink.MAVLink_servo_output_raw_message]


def _odd_payload(rng) -> bytes:
    """A tick message with random payload bytes, cut to any length from 0 to a few bytes past
    the message's size (pymavlink zero-extends a short one and ignores the excess)."""
    cls = _TICK_CLASSES[int(rng.integers(0, 3))]
    size = cls.unpacker.size
    body = bytearray(rng.bytes(size + 4))
    n = int(rng.integers(0, size + 5))
    if rng.random() < 0.5 and n > 0:
        body[n - 1] = 0                      # a trailing zero the sender did not trim
    return _raw_frame(rng, cls, bytes(body[:n]))


def _extra_cases(rng, fz: VehicleFuzz, k: int, secret: bytes | None) -> list[bytes]:
    """Datagrams aimed at the fast path's own checks (framing, lengths, mixtures, order)."""
    legit = fz.legit(k)                     # a legitimate sample (not sent as such)
    att = fz._att(fz.own, k, 0.1, 0.2, 0.3, 0.4)
    hb = fz.own.enc(mavlink.MAVLink_heartbeat_message(1, 8, 0, 0, 4, 3))
    zero = fz.own.enc(mavlink.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0))   # 1-byte payload
    v1 = mavlink.MAVLink_attitude_message(k, 0.1, 0, 0, 0, 0, 0).pack(
        mavlink.MAVLink(None, 1, 1), force_mavlink1=True)
    flags = bytearray(att)
    flags[2] |= 0x02                         # an incompat flag nobody knows
    cut = int(rng.integers(1, len(legit)))
    out = [
        legit[:cut],                         # truncated anywhere, also inside a later frame
        legit + legit[:int(rng.integers(1, 12))],   # a whole datagram and a stub
        att + hb,                            # a fast frame beside a pymavlink one
        hb + att,
        zero,
        v1,
        bytes(flags),
        att + att,                           # the same frame twice in one datagram
        _odd_payload(rng),
        _odd_payload(rng) + _odd_payload(rng),
        b"\xfd" + legit[1:],
        legit[:10] + legit[10:].replace(b"\x00", b"\x01", 1),
        flip_bits(rng, legit, secret is not None),
    ]
    # a bit flip anywhere, header included (it may re-frame the datagram)
    b = bytearray(legit)
    i = int(rng.integers(0, len(b)))
    b[i] ^= 1 << int(rng.integers(0, 8))
    out.append(bytes(b))
    if secret is not None:
        # two frames of one stream in one datagram, the second not newer: replayed
        f = fz.own
        ts = mavlink_time_now() + 1000 + k * 10
        first = f.enc(mavlink.MAVLink_aoa_ssa_message(k, 0, 1.0), ts=ts)
        out.append(first + f.enc(mavlink.MAVLink_aoa_ssa_message(k, 0, 1.0), ts=ts))
        out.append(truncate(rng, first))
        # a signed frame whose signature bytes are flipped; one with the wrong key beside a
        # good one
        sig = bytearray(f.enc(mavlink.MAVLink_attitude_message(k, 0.1, 0, 0, 0, 0, 0)))
        sig[-1 - int(rng.integers(0, 6))] ^= 0x01
        out.append(bytes(sig))
        out.append(Frames(1, 1, OTHER_SECRET).enc(mavlink.MAVLink_attitude_message(k, 0, 0, 0,
                                                                                    0, 0, 0))
                   + f.enc(mavlink.MAVLink_aoa_ssa_message(k, 0, 1.0)))
    return out


@pytest.mark.parametrize("secret,kw", [(None, {}), (SECRET, {}),
                                       (SECRET, {"accept_unsigned_heartbeat": True})],
                         ids=["unsigned", "signed", "signed-unsigned-heartbeat-ok"])
def test_fast_decode_accepts_and_rejects_exactly_what_pymavlink_does(secret, kw):
    rng = np.random.default_rng(13)
    fz = VehicleFuzz(7, secret)
    pair = Pair(secret, **kw)
    verdicts: dict[str, int] = {}
    legit_ok = 0
    total = 0
    for k in range(N_ROUNDS):
        if k >= 3:
            for d in fz.hostile(k, 8) + _extra_cases(rng, fz, k, secret):
                good, bad = pair.check(d)
                total += 1
                for why in bad:
                    verdicts[why] = verdicts.get(why, 0) + 1
        good, bad = pair.check(fz.legit(k))
        total += 1
        legit_ok += [m.get_type() for m in good] == ["SERVO_OUTPUT_RAW", "ATTITUDE", "AOA_SSA"] \
            and not bad
        if k % 50 == 0:                     # random bytes, plain
            pair.check(rng.bytes(int(rng.integers(1, 200))))
    assert legit_ok == N_ROUNDS
    # the comparison covered every kind of verdict, and the fast path really ran
    want = {"bad_prefix", "bad_crc", "truncated", "bad_flags"}
    if secret is not None:
        want |= {"unsigned", "bad_signature", "replayed", "stale_timestamp"}
    assert want <= set(verdicts), verdicts
    assert pair.hits > N_ROUNDS, (pair.hits, total)


def test_fast_messages_read_like_pymavlink_messages():
    c = Codec(1, 191, fast=TICK_TELEMETRY)
    veh = Codec(1, 1)
    d = veh.encode(mavlink.MAVLink_servo_output_raw_message(7, 0, 1100, 0, 0, 1900, 0, 0, 0, 0))
    (m,), bad = c.decode_datagram(d)
    assert bad == [] and m.get_type() == "SERVO_OUTPUT_RAW" and m.servo1_raw == 1100
    assert m.servo4_raw == 1900 and m.port == 0 and m.time_usec == 7
    assert not hasattr(m, "target_system") and m.get_srcSystem() == 1
    assert m.to_dict()["servo16_raw"] == 0
    with pytest.raises(ValueError, match="array or char"):
        FastDecoder(c.mav, ["HIL_ACTUATOR_CONTROLS"])
    with pytest.raises(ValueError, match="no MAVLink message"):
        FastEncoder("NO_SUCH_MESSAGE")


def _hil_values(rng) -> tuple[int, list, int, int]:
    pick = rng.integers(0, 5)
    controls = [float(x) for x in rng.normal(0, 0.5, 16)]
    if pick == 0:
        controls = [0.0] * 16                         # all zero: payload trimmed to 1 byte
        if rng.random() < 0.5:
            return 0, controls, 0, 0
    elif pick == 1:
        controls[int(rng.integers(0, 16))] = float(rng.choice([math.nan, math.inf, -math.inf,
                                                               -0.0, 1e-45, 3.4e38]))
    elif pick == 2:
        controls[int(rng.integers(1, 16)):] = [0.0] * 16      # trailing zeros trimmed
    time_usec = int(rng.integers(0, 2**63)) if rng.random() < 0.5 else int(rng.integers(0, 10**7))
    return time_usec, controls[:16], int(rng.integers(0, 3)), int(rng.integers(0, 2))


@pytest.mark.parametrize("signing", [None, SigningSettings(SECRET, link_id=5)],
                         ids=["unsigned", "signed"])
def test_fast_encode_is_byte_for_byte_pymavlinks(signing):
    rng = np.random.default_rng(5)
    ref = Codec(1, 191, signing, clock=lambda: 1.7e9)
    fast = Codec(1, 191, signing, clock=lambda: 1.7e9)
    if signing is not None:
        fast.mav.signing.timestamp = ref.mav.signing.timestamp
    hil = FastEncoder("HIL_ACTUATOR_CONTROLS")
    att = FastEncoder(mavlink.MAVLink_attitude_message)
    for _ in range(3000):
        t, controls, mode, flags = _hil_values(rng)
        want = ref.encode(mavlink.MAVLink_hil_actuator_controls_message(t, controls, mode, flags))
        got = fast.encode_fast(hil, (t, flags, *controls, mode))
        assert got == want
        vals = [int(rng.integers(0, 2**32))] + [float(x) for x in rng.normal(0, 1, 6)]
        want = ref.encode(mavlink.MAVLink_attitude_message(*vals))
        assert fast.encode_fast(att, vals) == want
    assert fast.mav.seq == ref.mav.seq
    if signing is not None:
        assert fast.timestamp == ref.timestamp
    # what the receiving end decodes of it is the command sent
    rx = Codec(1, 1, signing, clock=lambda: 1.7e9)
    (m,), bad = rx.decode_datagram(fast.encode_fast(hil, (42, 1, 0.25, 0, -0.5) + (0.0,) * 13
                                                    + (0,)))
    assert bad == [] and m.time_usec == 42 and m.flags == 1 and m.controls[:3] == [0.25, 0, -0.5]
    # out of range for the wire: the same error pymavlink raises
    with pytest.raises(struct.error):
        fast.encode_fast(hil, (-1, 0) + (0.0,) * 16 + (0,))


def test_a_defect_of_the_fast_path_falls_back_to_pymavlink(caplog):
    c = Codec(1, 191, fast=TICK_TELEMETRY)
    fd = c._fast
    assert fd is not None

    def broken(data):
        raise RuntimeError("defect")
    fd.decode = broken                          # type: ignore[method-assign]
    d = Codec(1, 1).encode(mavlink.MAVLink_aoa_ssa_message(5, 0.0, 1.0))
    (m,), bad = c.decode_datagram(d)
    assert bad == [] and m.get_type() == "AOA_SSA" and m.time_usec == 5
    assert c.fast_errors == 1 and "fast MAVLink decode failed" in caplog.text
