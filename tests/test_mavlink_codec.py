"""The shared MAVLink conventions (ftc_mavlink): URL forms, the sans-IO codec's per-datagram
decoding and drop reasons, and that both ends really use them."""
from __future__ import annotations

import pytest

import ftc_mavlink
from ftc_mavlink import Codec, Endpoint, drop_reason_of_bad_data, mavlink, parse_url


def test_parse_url_forms_and_errors():
    assert parse_url("udpin:127.0.0.1:14540") == Endpoint("udpin", "127.0.0.1", 14540)
    assert parse_url("udpout:localhost:1") == Endpoint("udpout", "localhost", 1)
    assert parse_url("udp:0.0.0.0:14550") == Endpoint("udpin", "0.0.0.0", 14550)
    assert parse_url("UDPOUT:h:2").mode == "udpout"
    assert parse_url("udpin:[::1]:5") == Endpoint("udpin", "::1", 5)
    assert str(parse_url("udpin:[::1]:5")) == "udpin:[::1]:5"
    assert parse_url("udpin:127.0.0.1:0").port == 0
    for bad in ("udp:1.2.3.4", "tcp:1.2.3.4:5", "udpin:1.2.3.4:x", "udpout:h:70000",
                "udpin::5", "udpout:h:0", "nocolon", "", None):
        with pytest.raises(ValueError):
            parse_url(bad)


def test_both_ends_share_one_implementation():
    import ftc_service.link as svc_link
    import sim_bridge.link as sim_link
    import sim_bridge.mav as sim_mav
    assert sim_link.parse_url is ftc_mavlink.parse_url and sim_link.Endpoint is Endpoint
    assert svc_link.LinkURL is Endpoint
    assert sim_mav.Codec is Codec and sim_mav.mavlink is mavlink is svc_link.mavlink2
    assert mavlink.WIRE_PROTOCOL_VERSION == "2.0"


def frames():
    c = Codec(1, 1)
    return c, c.encode(mavlink.MAVLink_attitude_message(10, 0.1, 0, 0.2, 0.3, 0, 0.4)), \
        c.encode(mavlink.MAVLink_aoa_ssa_message(10_000, 0, 1.5))


def test_decode_whole_datagrams_and_name_every_bad_part():
    c, att, aoa = frames()
    good, bad = c.decode_datagram(att + aoa)
    assert [m.get_type() for m in good] == ["ATTITUDE", "AOA_SSA"] and bad == []
    # nothing good: exactly one reason, the first failure
    assert c.decode_datagram(b"\x00garbage\xff" * 5) == ([], ["bad_prefix"])
    assert c.decode_datagram(att[:9]) == ([], ["truncated"])
    flipped = bytearray(att)
    flipped[12] ^= 0x10
    assert c.decode_datagram(bytes(flipped) + aoa[:5]) == ([], ["bad_crc"])
    # good frames and junk: the good ones come out, each bad part is named
    good, bad = c.decode_datagram(b"\x01\x02" + att + bytes(flipped) + aoa[:-3])
    assert [m.get_type() for m in good] == ["ATTITUDE"]
    assert bad == ["bad_prefix", "bad_crc", "truncated"]
    # a truncated frame never swallows the next datagram
    assert c.decode_datagram(aoa[:10]) == ([], ["truncated"])
    assert [m.get_type() for m in c.decode_datagram(att)[0]] == ["ATTITUDE"]
    # an unknown message id (valid framing)
    unknown = bytearray(att)
    unknown[7:10] = (0xFFFF00).to_bytes(3, "little")
    assert c.decode_datagram(bytes(unknown)) == ([], ["unknown_msgid"])
    assert c.decode_datagram(b"") == ([], [])


def test_sequence_numbers_and_reason_names():
    c, att, aoa = frames()
    assert att[4] == 0 and aoa[4] == 1
    assert drop_reason_of_bad_data("invalid MAVLink CRC in msgID 30") == "bad_crc"
    assert drop_reason_of_bad_data("signature replayed") == "replayed"
    assert drop_reason_of_bad_data("Invalid signature") == "bad_signature"
    assert drop_reason_of_bad_data("invalid incompat_flags 0x4") == "bad_flags"
    assert set(ftc_mavlink.SIGNING_REASONS) <= set(ftc_mavlink.DROP_REASONS)
