"""The service's MAVLink endpoint on the shared codec: implausible time jumps, one account per
datagram, signing counters in the status, a peer chosen only by trusted messages."""
from __future__ import annotations

import asyncio
import socket

import numpy as np
import pytest

from ftc_mavlink import SigningSettings, mavlink
from ftc_service.link import MAX_TIME_JUMP_S, LinkURL, Pairer, open_link
from ftc_service.telemetry import Sample

from fuzztools import SECRET, Frames
from nettools import link_port


def _pairer():
    out: list[Sample] = []
    drops: list[str] = []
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


@pytest.mark.e2e
def test_every_datagram_is_accounted_once_and_only_signed_messages_pick_the_peer():
    async def body():
        samples: list[Sample] = []
        link = await open_link(LinkURL("udpin", "127.0.0.1", 0), system_id=1,
                               on_sample=samples.append,
                               signing=SigningSettings(SECRET, accept_unsigned_heartbeat=True))
        port = link_port(link)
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


@pytest.mark.e2e
def test_a_ground_station_is_another_system_and_may_route_the_vehicle():
    """MAVProxy-like setup without MAVProxy: the vehicle's telemetry reaches us from the router's
    address (taken: its source is the vehicle, 1/1, and it picks our peer); the GCS's own
    HEARTBEAT (255, MAV_TYPE_GCS) is not the vehicle's; the vehicle's COMMAND_ACK to the GCS is
    not for us; a command addressed to us (or broadcast) is a valid message we do not use."""
    async def body():
        samples: list[Sample] = []
        link = await open_link(LinkURL("udpin", "127.0.0.1", 0), system_id=1,
                               on_sample=samples.append)
        port = link_port(link)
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


# ------------------------------------------------------------------ the applied command
LIM = (0.35, 0.35)


def _servo(us_a, us_r, t32, port=0):
    return mavlink.MAVLink_servo_output_raw_message(t32, port, us_a, 0, 0, us_r, 0, 0, 0, 0)


def test_the_pairer_attaches_the_applied_command_without_waiting_for_it():
    p, out, drops = _pairer()
    a1 = np.array([0.1, -0.2])
    p.add_applied(10_000, a1, True)                 # before its sample's halves
    _sample(p, 1)
    assert out[-1].applied is a1 and out[-1].applied_exact
    _sample(p, 2)                                   # none for this one: emitted all the same
    assert out[-1].time_usec == 20_000 and out[-1].applied is None
    p.add_applied(20_000, a1, False)                # too late for its sample
    p.add_applied(10_000, a1, False)                # older still
    assert drops == ["late_applied", "stale"]
    p.add_attitude(30, 0.0, 0.0, 0.0, 0.0)          # between the halves
    p.add_applied(30_000, a1, False)
    p.add_applied(30_000, a1, False)
    p.add_aoa(30_000, 0.0)
    assert out[-1].applied is a1 and not out[-1].applied_exact
    assert drops[-1] == "duplicate"
    p.add_applied(30_000, a1, False)                # the vehicle re-sent its sample
    assert drops[-1] == "duplicate" and p.partial["applied"] == 1
    p.add_applied(2**31, a1, False)                 # 35 minutes ahead: broken or forged
    assert drops[-1] == "time_jump"
    p.add_applied(60_000, a1, False)                # kept, but its sample never comes
    _sample(p, 7)
    assert out[-1].applied is None and p.applied_unmatched == 1


def test_the_applied_stamp_is_matched_across_the_uint32_wrap():
    p, out, drops = _pairer()
    base = 2**32 - 10_000                          # sample k just before the wrap, 4295 s in
    a = [np.array([0.01 * i, 0.0]) for i in range(3)]
    for i in range(3):
        us = base + i * 10_000
        p.add_applied(us % 2**32, a[i], False)
        p.add_attitude(us // 1000, 0.0, 0.0, 0.0, 0.0)
        p.add_aoa(us, 0.0)
    assert [s.time_usec for s in out] == [base, base + 10_000, base + 20_000]
    assert [s.applied for s in out] == a and not drops


@pytest.mark.e2e
def test_the_link_decodes_servo_output_raw_and_reconciles_it_with_what_it_sent():
    """µs pair of a command we sent -> that command exactly; any other pair (a blend, a GCS's RC
    override, a failsafe) -> decoded at limit/500 rad per µs; garbage is dropped by reason."""
    async def body():
        samples: list[Sample] = []
        link = await open_link(LinkURL("udpin", "127.0.0.1", 0), system_id=1,
                               on_sample=samples.append, limits_rad=LIM)
        port = link_port(link)
        veh = Frames(1, 1)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        to = ("127.0.0.1", port)

        def sample(k, *extra, first=()):
            us = k * 10_000
            sock.sendto(b"".join(veh.enc(m) for m in first)
                        + veh.enc(mavlink.MAVLink_attitude_message(us // 1000, 0, 0, 0, 0, 0, 0))
                        + veh.enc(mavlink.MAVLink_aoa_ssa_message(us, 0, 0))
                        + b"".join(veh.enc(m) for m in extra), to)

        try:
            sample(1, _servo(1500, 1500, 10_000))               # initial command: neutral
            await asyncio.sleep(0.05)
            c1 = (0.123456789, -0.5)                             # a command we send for t_1
            link.send_command(10_000, *c1, lockstep=False)
            a1 = [float(np.float32(v)) * lim for v, lim in zip(c1, LIM, strict=True)]
            us1 = (1500 + round(500 * a1[0] / LIM[0]), 1500 + round(500 * a1[1] / LIM[1]))
            sample(2, _servo(*us1, 20_000))                      # applied as sent (after)
            link.send_command(20_000, 0.9, 0.9, lockstep=False)  # lost on the way
            sample(3, first=[_servo(*us1, 30_000)])              # held (before the halves)
            sample(4, _servo(1900, 1100, 40_000))                # a GCS's RC override
            sample(5, _servo(999, 1500, 50_000))                 # not a servo value
            sample(6, _servo(1500, 1500, 60_000, port=1))        # servos 9..16
            await asyncio.sleep(0.15)
            assert [s.time_usec for s in samples] == [k * 10_000 for k in range(1, 7)]
            got = {s.time_usec // 10_000: s for s in samples}
            np.testing.assert_array_equal(got[1].applied, [0.0, 0.0])
            assert not got[1].applied_exact
            for k in (2, 3):
                ak = got[k].applied
                assert got[k].applied_exact and ak is not None and list(ak) == a1
            assert not got[4].applied_exact
            a4 = got[4].applied
            assert a4 is not None
            np.testing.assert_allclose(a4, [0.8 * LIM[0], -0.8 * LIM[1]], rtol=1e-12)
            assert got[5].applied is None and got[6].applied is None
            c = link.counters
            assert c["applied_exact"] == 2 and c["applied_decoded"] == 2
            assert c["drop_out_of_range"] == 1 and c["other_SERVO_OUTPUT_RAW"] == 1
            assert c["partial_no_applied"] == 2 and c["datagrams_used"] == 6
        finally:
            link.close()
            sock.close()
    asyncio.run(asyncio.wait_for(body(), 20))


@pytest.mark.e2e
def test_without_limits_the_link_ignores_servo_output_raw():
    async def body():
        samples: list[Sample] = []
        link = await open_link(LinkURL("udpin", "127.0.0.1", 0), system_id=1,
                               on_sample=samples.append)
        port = link_port(link)
        veh = Frames(1, 1)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.sendto(veh.enc(_servo(1500, 1500, 10_000))
                        + veh.enc(mavlink.MAVLink_attitude_message(10, 0, 0, 0, 0, 0, 0))
                        + veh.enc(mavlink.MAVLink_aoa_ssa_message(10_000, 0, 0)),
                        ("127.0.0.1", port))
            await asyncio.sleep(0.05)
        try:
            assert len(samples) == 1 and samples[0].applied is None
            assert link.counters["other_SERVO_OUTPUT_RAW"] == 1
            assert "partial_no_applied" not in link.counters
        finally:
            link.close()
    asyncio.run(asyncio.wait_for(body(), 20))


def test_commands_are_rounded_to_float32_as_numpy_does():
    """link._float32 (the wire's float32, applied-command bookkeeping) is float(np.float32(x)),
    over the range, at float32's limits, beyond them (+/-inf), for NaN and signed zeros."""
    import math
    import warnings

    from ftc_service.link import _float32
    rng = np.random.default_rng(7)
    xs = [*rng.normal(0.0, 1.0, 20_000), *rng.normal(0.0, 1e39, 200), 3.4028235e38,
          3.4028236e38, 3.40282357e38, -3.4028236e38, 1e-46, -1e-46, 0.0, -0.0, math.inf,
          -math.inf, 1.0, -1.0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)         # numpy's overflow to inf
        want = [float(np.float32(x)) for x in xs]
    got = [_float32(float(x)) for x in xs]
    assert all(g == w and math.copysign(1.0, g) == math.copysign(1.0, w)
               for g, w in zip(got, want, strict=True))
    assert math.isnan(_float32(math.nan))
