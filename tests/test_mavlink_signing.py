"""MAVLink 2 signing (ftc_mavlink.signing): key files, what is accepted and what is rejected
(and counted), the forged-future-timestamp attack on pymavlink's check_signature, timestamps
kept across restarts, and both endpoints flying signed over loopback UDP."""
from __future__ import annotations

import asyncio
import itertools
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from typing import IO

import pymavlink
import pytest

import config
from ftc_mavlink import Codec, SigningSettings, TimestampStore, mavlink, mavlink_time_now
from ftc_mavlink.signing import NEW_STREAM_WINDOW_10US, SignedMAVLink, read_signing_key
from ftc_service.telemetry import Sample
from harness import ROOT, free_udp_port, wait_for

from fuzztools import OTHER_SECRET, SECRET, Frames, write_key
from nettools import link_port

HOUR_10US = 3600 * 100_000


def att(k: int = 1, phi: float = 0.1):
    return mavlink.MAVLink_attitude_message(10 * k, phi, 0.0, 0.0, 0.0, 0.0, 0.0)


def heartbeat():
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_FIXED_WING,
                                             mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 4, 3)


def ts_of(frame: bytes) -> int:
    """Signing timestamp of a signed frame."""
    return int.from_bytes(frame[-12:-6], "little")


def rx(secret=SECRET, **kw) -> Codec:
    return Codec(1, 191, SigningSettings(secret, **kw))


def decode1(codec: Codec, data: bytes):
    good, bad = codec.decode_datagram(data)
    assert len(good) + len(bad) == 1, (good, bad)
    return (good[0], None) if good else (None, bad[0])


# ------------------------------------------------------------------------------------ key files
def mav_cfg(**kw) -> config.MavlinkConfig:
    return config.load(overrides={"mavlink": kw}).mavlink


def test_key_file_hex_or_raw_and_off_by_default(tmp_path):
    assert read_signing_key(config.load().mavlink.signing_key_file) is None
    assert SigningSettings.from_config(config.load().mavlink) is None
    hexkey = write_key(tmp_path / "hex.key", SECRET, hex_form=True)
    rawkey = write_key(tmp_path / "raw.key", SECRET, hex_form=False)
    for path in (hexkey, rawkey):
        s = SigningSettings.from_config(mav_cfg(signing_key_file=path, signing_link_id=7))
        assert s is not None
        assert s.secret == SECRET and s.link_id == 7 and not s.accept_unsigned_heartbeat
        assert SECRET.hex() not in repr(s)            # never printed
    # a raw key that happens to contain whitespace and newline bytes is still raw
    tricky = bytes([0x0A, 0x20] * 16)
    p = tmp_path / "tricky.key"
    p.write_bytes(tricky)
    os.chmod(p, 0o600)
    assert read_signing_key(str(p)) == tricky


@pytest.mark.parametrize("content,mode,what", [
    (SECRET.hex().encode(), 0o644, "group/others"),
    (SECRET.hex().encode(), 0o640, "group/others"),
    (SECRET.hex().encode(), 0o604, "group/others"),
    (SECRET.hex()[:-2].encode(), 0o600, "32-byte secret"),
    (b"zz" * 32, 0o600, "32-byte secret"),
    (SECRET[:31], 0o600, "32-byte secret"),
    (b"", 0o600, "32-byte secret"),
    (bytes(32), 0o600, "all-zero"),
])
def test_bad_key_files_are_refused_naming_the_key(tmp_path, content, mode, what):
    p = tmp_path / "k"
    p.write_bytes(content)
    os.chmod(p, mode)
    with pytest.raises(config.ConfigError) as ei:
        SigningSettings.from_config(mav_cfg(signing_key_file=str(p)))
    msg = str(ei.value)
    assert msg.startswith("config key mavlink.signing_key_file:") and what in msg
    assert "\n" not in msg


def test_missing_key_file_directory_and_other_keys(tmp_path):
    for path, what in ((str(tmp_path / "nope"), "cannot read"),
                       (str(tmp_path), "not a regular file")):
        with pytest.raises(config.ConfigError, match="mavlink.signing_key_file") as ei:
            SigningSettings.from_config(mav_cfg(signing_key_file=path))
        assert what in str(ei.value)
    with pytest.raises(config.ConfigError, match="mavlink.signing_link_id"):
        mav_cfg(signing_link_id=256)
    with pytest.raises(config.ConfigError, match="mavlink.signing_timestamp_file"):
        mav_cfg(signing_timestamp_file=str(tmp_path / "ts.json"))
    with pytest.raises(config.ConfigError, match="mavlink.accept_unsigned_heartbeat"):
        mav_cfg(accept_unsigned_heartbeat="yes")


# ------------------------------------------------------------------------ accept / reject
def test_signed_packets_pass_and_each_rejection_is_named():
    veh = Frames(1, 1, SECRET)
    r = rx()
    m, why = decode1(r, veh.enc(att(1)))
    assert why is None and m._signed and r.trusted(m)
    # unsigned (a plain MAVLink 2 frame, and a MAVLink 1 frame)
    assert decode1(r, Frames(1, 1).enc(att(2)))[1] == "unsigned"
    v1 = mavlink.MAVLink(None, 1, 1)
    assert decode1(r, att(2).pack(v1, force_mavlink1=True))[1] == "unsigned"
    # signed with another key
    assert decode1(r, Frames(1, 1, OTHER_SECRET).enc(att(2)))[1] == "bad_signature"
    # a genuine packet sent twice, and a genuine older one arriving after a newer one
    first = veh.enc(att(3))
    second = veh.enc(att(4))
    assert decode1(r, second)[1] is None
    assert decode1(r, second)[1] == "replayed"
    assert decode1(r, first)[1] == "replayed"
    # a stream we have not seen, more than a minute behind us
    old = Frames(1, 1, SECRET, link_id=9)
    stale = old.enc(att(5), ts=r.timestamp - NEW_STREAM_WINDOW_10US - 100)
    assert decode1(r, stale)[1] == "stale_timestamp"
    # ... but a new stream less than a minute behind is fine
    assert decode1(r, old.enc(att(5), ts=r.timestamp - NEW_STREAM_WINDOW_10US + 1000))[1] is None
    assert r.counters["signed_in"] == 3


def test_unsigned_heartbeat_only_when_configured_and_never_a_forged_one():
    plain = Frames(1, 1)
    strict = rx()
    assert decode1(strict, plain.enc(heartbeat()))[1] == "unsigned"
    lax = rx(accept_unsigned_heartbeat=True)
    m, why = decode1(lax, plain.enc(heartbeat()))
    assert why is None and m.get_type() == "HEARTBEAT" and not m._signed
    assert not lax.trusted(m), "an unsigned heartbeat must not steer the link"
    assert lax.counters["unsigned_heartbeat_in"] == 1
    assert decode1(lax, plain.enc(att(1)))[1] == "unsigned"            # only HEARTBEAT
    wrong = Frames(1, 1, OTHER_SECRET)
    assert decode1(lax, wrong.enc(heartbeat()))[1] == "bad_signature"  # signed but forged


def test_outgoing_signatures_carry_our_link_id_and_rising_timestamps():
    c = Codec(1, 191, SigningSettings(SECRET, link_id=42))
    frames = [c.encode(att(k)) for k in range(50)]
    ts = [ts_of(f) for f in frames]
    assert all(f[2] & mavlink.MAVLINK_IFLAG_SIGNED and f[-13] == 42 for f in frames)
    assert all(b > a for a, b in itertools.pairwise(ts))
    assert abs(ts[0] - mavlink_time_now()) < 100_000          # wall clock, 10 us units
    assert [f[4] for f in frames[:3]] == [0, 1, 2]              # sequence numbers advance


# ------------------------------------------------------------------- the forged-future attack
def test_forged_future_timestamp_does_not_block_the_legitimate_stream():
    """A forged packet (wrong key) carrying the legitimate stream's (link, system, component)
    and a timestamp an hour ahead. pymavlink 2.4.50 moves the stream's timestamp before it
    checks the signature, so every later genuine packet looks replayed; ours must not."""
    veh = Frames(1, 1, SECRET, link_id=3)
    forger = Frames(1, 1, OTHER_SECRET, link_id=3)

    stock = mavlink.MAVLink(None, 1, 191)
    stock.robust_parsing = True
    stock.signing.secret_key = SECRET
    stock.signing.timestamp = mavlink_time_now()
    ours = SignedMAVLink(1, 191, SigningSettings(SECRET))

    def accepted(mav, frame) -> bool:
        mav.buf, mav.buf_index = bytearray(), 0
        return [m.get_type() for m in mav.parse_buffer(frame) or []] == ["ATTITUDE"]

    legit = [veh.enc(att(k)) for k in range(1, 12)]
    forged = forger.enc(att(99, phi=2.5), ts=ts_of(legit[0]) + HOUR_10US)
    stock_ok: list[bool] = []
    ours_ok: list[bool] = []
    for mav, out in ((stock, stock_ok), (ours, ours_ok)):
        out.append(accepted(mav, legit[0]))
        out.append(accepted(mav, forged))
        out.extend(accepted(mav, f) for f in legit[1:])
    assert ours_ok == [True, False] + [True] * 10
    assert ours.signing.stream_timestamps[(3, 1, 1)] == ts_of(legit[-1])
    assert ours.signing.timestamp < ts_of(forged)              # our own clock not dragged
    if pymavlink.__version__ == "2.4.50":
        # the upstream defect this guards against (if it changes, pymavlink has fixed it)
        assert stock_ok == [True, False] + [False] * 10


@pytest.mark.e2e
def test_forged_future_timestamp_over_udp_against_the_service_link():
    from ftc_service.link import LinkURL, open_link

    async def body():
        samples: list[Sample] = []
        link = await open_link(LinkURL("udpin", "127.0.0.1", 0), system_id=1,
                               on_sample=samples.append, signing=SigningSettings(SECRET))
        port = link_port(link)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        veh = Frames(1, 1, SECRET)
        forger = Frames(1, 1, OTHER_SECRET)
        loop = asyncio.get_running_loop()

        def sample(k, f=veh, ts=None, phi=0.1):
            d = (f.enc(mavlink.MAVLink_attitude_message(10 * k, phi, 0, 0, 0, 0, 0), ts)
                 + f.enc(mavlink.MAVLink_aoa_ssa_message(10_000 * k, 0, 1.0), ts))
            s.sendto(d, ("127.0.0.1", port))

        async def until(pred, timeout=2.0):
            end = loop.time() + timeout
            while not pred():
                assert loop.time() < end, "timed out"
                await asyncio.sleep(0.005)
        try:
            sample(1)
            await until(lambda: len(samples) == 1)
            sample(2, forger, ts=mavlink_time_now() + HOUR_10US, phi=2.5)
            for k in range(3, 13):
                sample(k)
            await until(lambda: len(samples) == 11)
            assert [x.time_usec for x in samples] == [10_000] + [10_000 * k for k in range(3, 13)]
            assert all(abs(x.y[3] - 0.1) < 1e-6 for x in samples)
            c = link.counters
            # one datagram, nothing good in it: one reason
            assert c["unused_bad_signature"] == 1 and c["drop_bad_signature"] == 1
            # the service answers signed, to the sender
            link.send_command(120_000, 0.1, 0.0, False)
            await asyncio.sleep(0.05)
            data = s.recv(4096)
            m, why = decode1(Codec(1, 1, SigningSettings(SECRET)), data)
            assert why is None and m._signed and m.time_usec == 120_000
        finally:
            link.close()
            s.close()
    asyncio.run(asyncio.wait_for(body(), 20))


# ------------------------------------------------------------------------ persisted timestamps
class FakeClock:
    def __init__(self, t: float):
        self.t = t

    def __call__(self) -> float:
        return self.t


def test_restart_refuses_replays_and_never_sends_older_timestamps(tmp_path):
    ts_file = str(tmp_path / "signing-ts.json")
    st = SigningSettings(SECRET, timestamp_file=ts_file)
    veh = Frames(1, 1, SECRET)
    seen = [veh.enc(att(k)) for k in range(1, 21)]
    svc = Codec(1, 191, st)
    for f in seen:
        assert decode1(svc, f)[1] is None
    mine = [svc.encode(att(k)) for k in range(5)]
    svc.close()
    entry = json.loads(open(ts_file).read())["endpoints"]["1/191/0"]
    assert entry["clean"] and entry["streams"]["0/1/1"] == ts_of(seen[-1])
    assert os.stat(ts_file).st_mode & 0o077 == 0

    # restarted with the wall clock set an hour back: the file still rules
    back = FakeClock(time.time() - 3600)
    svc2 = Codec(1, 191, st, clock=back)
    assert [decode1(svc2, f)[1] for f in seen] == ["replayed"] * len(seen)
    assert decode1(svc2, veh.enc(att(30)))[1] is None            # the live stream goes on
    assert ts_of(svc2.encode(att(0))) > max(ts_of(f) for f in mine)
    svc2.close()

    # a restart without the file forgets: replays within the last minute get through
    fresh = Codec(1, 191, SigningSettings(SECRET))
    assert decode1(fresh, seen[-1])[1] is None


def test_a_crash_between_saves_never_makes_our_timestamps_go_back(tmp_path):
    ts_file = str(tmp_path / "ts.json")
    mono = FakeClock(0.0)
    st = SigningSettings(SECRET, timestamp_file=ts_file, save_interval_s=0.1)
    a = Codec(1, 1, st, monotonic=mono)
    veh = Frames(1, 191, SECRET)
    early = [veh.enc(att(k)) for k in range(5)]
    for f in early:
        assert decode1(a, f)[1] is None
    mono.t = 0.2
    a.encode(att(0))                                   # a periodic snapshot is taken here...
    assert a.store is not None
    assert a.store.flush()                             # ...and written by the writer thread
    saves = a.counters["timestamp_saves"]
    assert saves == 2                                  # (the first at start-up)
    sent = [a.encode(att(k)) for k in range(2000)]     # then 2000 packets and no save...
    assert a.counters["timestamp_saves"] == saves
    del a                                              # ...and a crash (no close)
    b = Codec(1, 1, st)
    assert ts_of(b.encode(att(0))) > max(ts_of(f) for f in sent)
    assert [decode1(b, f)[1] for f in early] == ["replayed"] * 5
    # a genuine peer an hour ahead drags our timestamp past what the file holds: the next
    # packet waits for a synchronous write, so even a crash right after it cannot go back
    ahead = veh.enc(att(9), ts=mavlink_time_now() + HOUR_10US)
    assert decode1(b, ahead)[1] is None
    saves = b.counters["timestamp_saves"]
    last = b.encode(att(1))
    assert ts_of(last) >= ts_of(ahead) and b.counters["timestamp_saves"] == saves + 1
    del b
    c = Codec(1, 1, st)
    assert ts_of(c.encode(att(0))) > ts_of(last)
    c.close()


def test_one_file_serves_both_ends_and_bad_files_are_refused(tmp_path):
    ts_file = str(tmp_path / "ts.json")
    sim = Codec(1, 1, SigningSettings(SECRET, timestamp_file=ts_file))
    svc = Codec(1, 191, SigningSettings(SECRET, timestamp_file=ts_file))
    m, why = decode1(svc, sim.encode(att(1)))
    assert why is None
    assert decode1(sim, svc.encode(att(1)))[1] is None
    sim.close()
    svc.close()
    eps = json.loads(open(ts_file).read())["endpoints"]
    assert set(eps) == {"1/1/0", "1/191/0"}
    assert "0/1/1" in eps["1/191/0"]["streams"] and "0/1/191" in eps["1/1/0"]["streams"]
    # another key: the stored streams are not ours to trust, start afresh (still no error)
    other = Codec(1, 191, SigningSettings(OTHER_SECRET, timestamp_file=ts_file))
    assert other.mav.signing.stream_timestamps == {}
    other.close()
    # a corrupt file is refused at start-up, naming the key
    with open(ts_file, "w") as fh:
        fh.write("{not json")
    with pytest.raises(config.ConfigError, match="mavlink.signing_timestamp_file"):
        Codec(1, 191, SigningSettings(SECRET, timestamp_file=ts_file))
    # an unwritable place too
    with pytest.raises(config.ConfigError, match="mavlink.signing_timestamp_file"):
        Codec(1, 191, SigningSettings(SECRET, timestamp_file=str(tmp_path / "no" / "ts.json")))
    assert TimestampStore(str(tmp_path / "absent.json"), "1/1/0", "x").load() == (0, {})


# ------------------------------------------------------------------ the endpoints, signed
def _mavlink_toml(**mav) -> str:
    """A config file's text with these ``[mavlink]`` keys."""
    return "\n".join(["[mavlink]"] + [f"{k} = {json.dumps(v)}" for k, v in mav.items()]) + "\n"


def _run_service_thread(cfg, port, lockstep=True):
    from ftc_service.link import LinkURL
    from ftc_service.service import Service
    svc = Service(cfg, LinkURL("udpin", "127.0.0.1", port), "uavS", lockstep=lockstep)
    box: dict[str, int | BaseException] = {}     # "rc" or "exc"

    def run():
        try:
            box["rc"] = asyncio.run(svc.run())
        except BaseException as exc:  # noqa: BLE001
            box["exc"] = exc
    th = threading.Thread(target=run, daemon=True)
    th.start()
    wait_for(lambda: (svc.link is not None and svc.link.transport is not None) or box, 20,
             what="service link")
    return svc, th, box


def _stop_service(svc, th):
    if svc.loop is not None and th.is_alive():
        svc.loop.call_soon_threadsafe(svc.stop)
    th.join(15)
    assert not th.is_alive()


@pytest.mark.e2e
@pytest.mark.timeout(120)
def test_simulator_and_service_fly_signed_and_refuse_an_unsigned_vehicle(tmp_path, write_toml):
    from simtools import SimThread
    key = write_key(tmp_path / "k.key")
    cfgfile = write_toml("c.toml", _mavlink_toml(
        signing_key_file=key, signing_timestamp_file=str(tmp_path / "ts.json")))
    cfg = config.load(cfgfile, overrides={"service": {"rate_hz": 100.0}})
    port = free_udp_port()
    svc, th, box = _run_service_thread(cfg, port)
    try:
        with SimThread(["--config", cfgfile, "--mavlink", f"udpout:127.0.0.1:{port}",
                        "--lockstep", "--duration", "1.0"]) as st:
            s = st.join(60)
        # (a loaded machine can make the simulator re-send a pending sample, answered again)
        assert s["samples_sent"] == 101 and 100 <= s["commands"]["hil"] <= 102
        assert not s["dropped"], s["dropped"]
        c = svc.link.counters
        # (a heartbeat to the finished simulator may come back as ICMP: drop_socket_error)
        assert c["samples"] >= 100
        assert not [k for k in c if k.startswith("drop_") and k != "drop_socket_error"], c
        assert c["signing_signed_in"] >= 202
    finally:
        _stop_service(svc, th)
    eps = json.loads(open(tmp_path / "ts.json").read())["endpoints"]
    assert {"1/1/0", "1/191/0"} <= set(eps)

    # the same service against a vehicle that does not sign: nothing is flown
    port = free_udp_port()
    svc, th, box = _run_service_thread(cfg, port, lockstep=False)
    try:
        with SimThread(["--mavlink", f"udpout:127.0.0.1:{port}", "--duration", "0.5"]) as st:
            s = st.join(30)
        c = svc.link.counters
        assert c.get("samples", 0) == 0 and c["drop_unsigned"] >= 45
        assert c.get("datagrams_used", 0) == 0
        assert s["commands"]["hil"] == 0
    finally:
        _stop_service(svc, th)


def _sim_proc(args, log):
    return subprocess.Popen([sys.executable, "-m", "sim_bridge", *args], cwd=ROOT,
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


@pytest.mark.e2e
@pytest.mark.timeout(120)
def test_ftc_sim_restarted_keeps_its_timestamps_and_refuses_old_commands(tmp_path, write_toml):
    """ftc-sim with signing and a timestamp file: commands it accepted are refused as replays
    by the next run (stopped cleanly), and its own timestamps never go back, even after a
    SIGKILL."""
    key = write_key(tmp_path / "k.key")
    cfgfile = write_toml("c.toml", _mavlink_toml(
        signing_key_file=key, signing_timestamp_file=str(tmp_path / "ts.json")))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    url = f"udpout:127.0.0.1:{sock.getsockname()[1]}"
    rxc = Codec(1, 191, SigningSettings(SECRET))
    svc = Frames(1, 191, SECRET)
    procs: list[tuple[subprocess.Popen, IO[bytes]]] = []

    def fly(extra, seconds, answer=True, replay=(), until_stamps=None):
        """Run ftc-sim; answer its samples (or replay given frames); stamps of what it sent.
        Returns after ``seconds``, when it exits, or once ``until_stamps`` datagrams came."""
        log = open(tmp_path / f"sim{len(procs)}.log", "wb")
        p = _sim_proc(["--config", cfgfile, "--mavlink", url, *extra], log)
        procs.append((p, log))
        stamps: list[int] = []
        sent: list[bytes] = []
        end = time.monotonic() + seconds
        replay = list(replay)
        while time.monotonic() < end and p.poll() is None and (
                until_stamps is None or len(stamps) < until_stamps):
            try:
                data, peer = sock.recvfrom(65536)
            except TimeoutError:
                continue
            good, bad = rxc.decode_datagram(data)
            assert not bad, bad
            stamps.append(ts_of(data))          # the signature of its last frame
            for m in good:
                if m.get_type() == "AOA_SSA":
                    if replay:
                        sock.sendto(replay.pop(0), peer)
                    elif answer:
                        f = svc.enc(mavlink.MAVLink_hil_actuator_controls_message(
                            m.time_usec, [0.1] + [0.0] * 15, 0, 0))
                        sent.append(f)
                        sock.sendto(f, peer)
        return p, stamps, sent

    try:
        summary1 = tmp_path / "s1.json"
        p1, stamps1, sent1 = fly(["--duration", "1.5", "--summary-json", str(summary1)], 20)
        assert p1.wait(20) == 0
        s1 = json.loads(summary1.read_text())
        assert s1["commands"]["hil"] >= 100 and len(sent1) >= 100
        summary2 = tmp_path / "s2.json"
        p2, stamps2, _ = fly(["--duration", "1.5", "--summary-json", str(summary2)], 20, False,
                             replay=sent1[:100])
        assert p2.wait(20) == 0
        s2 = json.loads(summary2.read_text())
        assert s2["commands"]["hil"] == 0
        assert s2["dropped"].get("replayed", 0) == 100
        assert min(stamps2) > max(stamps1)
        # SIGKILL mid-run (between two saves), then a restart
        p3, stamps3, _ = fly([], 20, until_stamps=65)
        assert len(stamps3) == 65
        p3.send_signal(signal.SIGKILL)
        p3.wait(10)
        p4, stamps4, _ = fly(["--duration", "0.3"], 10)
        assert p4.wait(20) == 0
        assert stamps3 and stamps4 and min(stamps4) > max(stamps3), (
            min(stamps4) - max(stamps3), (tmp_path / "ts.json").read_text())
    finally:
        for p, log in procs:
            if p.poll() is None:
                p.kill()
                p.wait(5)
            log.close()
        sock.close()
