"""The service's MAVLink endpoint on the shared codec: implausible time jumps, one account per
datagram, signing counters in the status, a peer chosen only by trusted messages."""
from __future__ import annotations

import asyncio
import socket

from ftc_mavlink import Codec, SigningSettings, mavlink
from ftc_service.link import MAX_TIME_JUMP_S, LinkURL, Pairer, open_link
from fuzztools import SECRET, Frames


def _pairer():
    out, drops = [], []
    p = Pairer(out.append, lambda reason, *a: drops.append(reason))
    p.set_period(0.01)
    return p, out, drops


def _sample(p, k, us=None):
    us = k * 10_000 if us is None else us
    p.add_attitude(us // 1000, 0.0, 0.0, 0.0, 0.0)
    p.add_aoa(us, 0.0)


def test_a_stamp_far_ahead_is_a_time_jump_even_after_a_reset():
    p, out, drops = _pairer()
    _sample(p, 1)
    assert len(out) == 1
    p.add_aoa(2**40, 0.0)                                   # broken or forged: 12 days ahead
    p.add_attitude(2**31, 0.0, 0.0, 0.0, 0.0)
    assert drops == ["time_jump", "time_jump"]
    _sample(p, 2)                                           # the stream goes on
    assert [s.time_usec for s in out] == [10_000, 20_000]
    p.add_aoa(20_000 + int((MAX_TIME_JUMP_S - 0.1) * 1e6), 0.0)   # a plausible gap is fine
    assert drops == ["time_jump"] * 2
    p.reset()                                               # link lost
    p.add_aoa(2**40, 0.0)
    assert drops[-1] == "time_jump", "a lost link must not be captured by one broken stamp"
    _sample(p, 0)                                           # the vehicle restarted: back to 0
    assert out[-1].time_usec == 0 and out[-1].complete
    p.reset()
    _sample(p, 40)                                          # or it simply went on
    assert out[-1].time_usec == 400_000


def test_every_datagram_is_accounted_once_and_only_signed_messages_pick_the_peer():
    async def body():
        samples = []
        link = await open_link(LinkURL("udpin", "127.0.0.1", 0), system_id=1,
                               on_sample=samples.append,
                               signing=SigningSettings(SECRET, accept_unsigned_heartbeat=True))
        port = link.transport.get_extra_info("sockname")[1]
        veh = Frames(1, 1, SECRET)
        plain = Frames(1, 1)
        socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
        for s in socks:
            s.bind(("127.0.0.1", 0))
        attacker, vehicle = socks
        hb = mavlink.MAVLink_heartbeat_message(1, 8, 0, 0, 4, 3)
        try:
            attacker.sendto(plain.enc(hb), ("127.0.0.1", port))        # unsigned heartbeat
            await asyncio.sleep(0.05)
            assert link.peer is None, "an unsigned heartbeat must not choose our peer"
            assert link.counters["heartbeat_in"] == 1
            good = (veh.enc(mavlink.MAVLink_attitude_message(10, 0.1, 0, 0, 0, 0, 0))
                    + veh.enc(mavlink.MAVLink_aoa_ssa_message(10_000, 0, 1.0)))
            vehicle.sendto(good + b"\x00junk", ("127.0.0.1", port))    # good + junk
            vehicle.sendto(b"\xfd\x09", ("127.0.0.1", port))          # junk only
            vehicle.sendto(plain.enc(mavlink.MAVLink_command_ack_message(0, 0, 0, 0, 1, 191))
                           , ("127.0.0.1", port))                      # unsigned, not a HB
            vehicle.sendto(veh.enc(mavlink.MAVLink_command_ack_message(0, 0, 0, 0, 1, 191)),
                           ("127.0.0.1", port))                        # signed, of no use
            await asyncio.sleep(0.1)
            assert link.peer == vehicle.getsockname()
            c = link.counters
            assert len(samples) == 1 and c["datagrams_in"] == 5
            assert c["datagrams_used"] == 2                            # heartbeat, sample
            unused = {k: v for k, v in c.items() if k.startswith("unused_")}
            assert unused == {"unused_truncated": 1, "unused_unsigned": 1, "unused_ignored": 1}
            assert c["drop_bad_data"] == 1                             # the junk after a sample
            assert c["signing_signed_in"] == 3 and c["signing_unsigned_heartbeat_in"] == 1
        finally:
            link.close()
            for s in socks:
                s.close()
    asyncio.run(asyncio.wait_for(body(), 20))


def test_the_link_takes_signing_from_the_mavlink_config(tmp_path):
    import config
    from ftc_service.link import MavlinkLink
    from fuzztools import write_key
    key = write_key(tmp_path / "k.key")
    mc = config.load(overrides={"mavlink": {"signing_key_file": key,
                                                "signing_link_id": 5}}).mavlink
    link = MavlinkLink(LinkURL("udpin", "127.0.0.1", 0), 1, lambda s: None, mavlink_cfg=mc)
    assert link.codec.signing_on and link.codec.mav.signing.link_id == 5
    frame = link.codec.encode(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
    assert frame[2] & mavlink.MAVLINK_IFLAG_SIGNED and frame[-13] == 5
    off = MavlinkLink(LinkURL("udpin", "127.0.0.1", 0), 1, lambda s: None,
                      mavlink_cfg=config.load().mavlink)
    assert not off.codec.signing_on


def test_a_ground_station_is_another_system_and_may_route_the_vehicle():
    """MAVProxy-like setup without MAVProxy: the vehicle's telemetry reaches us from the router's
    address (taken: its source is the vehicle, 1/1, and it picks our peer); the GCS's own
    HEARTBEAT (255, MAV_TYPE_GCS) is not the vehicle's; the vehicle's COMMAND_ACK to the GCS is
    not for us; a command addressed to us (or broadcast) is a valid message we do not use."""
    async def body():
        samples = []
        link = await open_link(LinkURL("udpin", "127.0.0.1", 0), system_id=1,
                               on_sample=samples.append)
        port = link.transport.get_extra_info("sockname")[1]
        veh, gcs = Frames(1, 1), Frames(255, 190)
        router = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        router.bind(("127.0.0.1", 0))
        to = ("127.0.0.1", port)
        hb_gcs = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS,
                                                   mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
        try:
            router.sendto(gcs.enc(hb_gcs), to)
            await asyncio.sleep(0.05)
            assert link.peer is None and link.last_heartbeat is None
            router.sendto(veh.enc(mavlink.MAVLink_heartbeat_message(1, 8, 0, 0, 4, 3)), to)
            router.sendto(veh.enc(mavlink.MAVLink_attitude_message(10, 0.1, 0, 0, 0, 0, 0))
                          + veh.enc(mavlink.MAVLink_aoa_ssa_message(10_000, 0, 1.0)), to)
            router.sendto(veh.enc(mavlink.MAVLink_command_ack_message(420, 0, 0, 0, 255, 190)),
                          to)
            router.sendto(gcs.enc(mavlink.MAVLink_command_long_message(
                1, 1, 420, 0, 102, 4, 1, 0, 0.15, 0, 0)), to)               # for the vehicle
            router.sendto(gcs.enc(mavlink.MAVLink_command_long_message(
                1, 191, 400, 0, 1, 0, 0, 0, 0, 0, 0)), to)                  # for us
            router.sendto(gcs.enc(mavlink.MAVLink_command_long_message(
                0, 0, 400, 0, 1, 0, 0, 0, 0, 0, 0)), to)                    # broadcast
            router.sendto(gcs.enc(mavlink.MAVLink_attitude_message(20, 2.5, 0, 0, 0, 0, 0)), to)
            await asyncio.sleep(0.1)
            assert link.peer == router.getsockname()
            assert len(samples) == 1 and samples[0].complete
            assert link.last_heartbeat is not None
            c = link.counters
            assert c["datagrams_in"] == 8 and c["datagrams_used"] == 2
            assert c["heartbeat_in"] == 1 and c["heartbeat_other"] == 1
            unused = {k: v for k, v in c.items() if k.startswith("unused_")}
            assert unused == {"unused_other_heartbeat": 1, "unused_not_for_us": 2,
                              "unused_ignored": 2, "unused_foreign_system": 1}
            assert c["drop_not_for_us"] == 2 and c["drop_foreign_system"] == 1
        finally:
            link.close()
            router.close()
    asyncio.run(asyncio.wait_for(body(), 20))
