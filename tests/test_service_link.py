"""The service's MAVLink endpoint over real loopback UDP: pairing, units, unwrapping, half
samples, rejection with counters, heartbeat, replies; URL parsing and rate inference."""
from __future__ import annotations

import asyncio
import logging
import math
import time
from typing import Any

import numpy as np
import pytest

from ftc_service.link import (
    LinkURL,
    MavlinkLink,
    Pairer,
    RateLimitedLog,
    open_link,
    parse_url,
)
from ftc_service.service import infer_rate
from ftc_service.telemetry import Sample

from nettools import Vehicle, link_port, mavlink2


async def _until(pred, timeout=2.0):
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError("timed out")
        await asyncio.sleep(0.005)


async def _open(samples, **kw):
    kw.setdefault("system_id", 1)
    link = await open_link(LinkURL("udpin", "127.0.0.1", 0), on_sample=samples.append, **kw)
    port = link_port(link)
    return link, Vehicle(("127.0.0.1", port))


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 20))


@pytest.mark.e2e
def test_pairs_attitude_and_aoa_into_one_sample_with_units():
    async def body():
        samples: list[Sample] = []
        link, v = await _open(samples)
        try:
            v.attitude(0.01, phi=0.1, p=0.2, r=-0.3, psi=0.5)
            v.aoa(0.01, ssa_deg=2.0)
            await _until(lambda: len(samples) == 1)
            s = samples[0]
            assert s.complete and s.time_usec == 10_000
            np.testing.assert_allclose(s.y, [math.radians(2.0), 0.2, -0.3, 0.1, 0.5], rtol=1e-6)
            # AOA first, then ATTITUDE: same sample
            v.aoa(0.02, beta_rad=-0.01)
            v.attitude(0.02, phi=0.05)
            await _until(lambda: len(samples) == 2)
            assert samples[1].complete and samples[1].time_usec == 20_000
            assert samples[1].y[0] == pytest.approx(-0.01, rel=1e-5)
            assert link.counters.get("samples") == 2
            assert not any(k.startswith("drop_") for k in link.counters)
        finally:
            link.close()
            v.close()
    run(body())


@pytest.mark.e2e
def test_psi_is_unwrapped_across_pi():
    async def body():
        samples: list[Sample] = []
        link, v = await _open(samples)
        try:
            psis = [3.0, 3.1, -3.1, -3.0, 3.1]       # +pi crossing forwards then back
            for k, psi in enumerate(psis, start=1):
                v.sample(k * 0.01, psi=psi)
            await _until(lambda: len(samples) == len(psis))
            got = np.array([s.y[4] for s in samples])
            want = np.unwrap(np.array(psis, dtype=np.float32).astype(float))
            np.testing.assert_allclose(got, want, atol=1e-6)
            assert got[2] > math.pi
        finally:
            link.close()
            v.close()
    run(body())


@pytest.mark.e2e
def test_missing_half_is_emitted_alone_not_stalled():
    async def body():
        samples: list[Sample] = []
        link, v = await _open(samples)
        link.pairer.set_period(0.01)
        try:
            v.attitude(0.01, phi=0.1)                 # its AOA_SSA never comes
            v.sample(0.02, phi=0.2)                   # a newer sample flushes it at once
            await _until(lambda: len(samples) == 2)
            a, b = samples
            assert a.time_usec == 10_000 and a.have_att and not a.have_aoa
            assert np.isnan(a.y[0]) and a.y[3] == pytest.approx(0.1)
            assert b.complete
            # a lone half with nothing after it goes out after the pairing timeout (T/2)
            t0 = time.monotonic()
            v.aoa(0.03, beta_rad=0.02)
            await _until(lambda: len(samples) == 3, 1.0)
            assert time.monotonic() - t0 < 0.5
            c = samples[2]
            assert c.have_aoa and not c.have_att and np.all(np.isnan(c.y[1:]))
            # the late partner of an emitted half is dropped and counted
            v.attitude(0.03)
            await asyncio.sleep(0.05)
            assert len(samples) == 3
            assert link.counters["drop_late_half"] == 1
            assert link.counters["partial_no_aoa"] == 1 and link.counters["partial_no_att"] == 1
        finally:
            link.close()
            v.close()
    run(body())


@pytest.mark.e2e
def test_rejects_bad_input_with_a_counter_per_reason():
    async def body():
        samples: list[Sample] = []
        link, v = await _open(samples)
        try:
            v.sample(0.01)
            await _until(lambda: len(samples) == 1)
            v.attitude(0.02, phi=float("nan"))
            v.attitude(0.02, p=float("inf"))
            v.aoa(0.02, ssa_deg=float("nan"))
            v.attitude(0.02, phi=7.0)                             # not an angle
            v.aoa(0.02, ssa_deg=500.0)
            foreign = v.codec(system_id=42)
            v.attitude(0.02, codec=foreign)
            v.aoa(0.02, codec=foreign)
            other_comp = v.codec(system_id=1, component_id=190)
            v.attitude(0.02, codec=other_comp)
            v.send_raw(b"\x00garbage\xff" * 5)
            frame = bytearray(mavlink2.MAVLink(None, 1, 1).attitude_encode(20, 0, 0, 0, 0, 0, 0)
                              .pack(mavlink2.MAVLink(None, 1, 1)))
            frame[12] ^= 0x5A                                      # bit flips -> CRC fails
            v.send_raw(bytes(frame))
            v.send_raw(bytes(frame[:9]))                           # truncated
            v.sample(0.01)                                         # duplicate of sample 1
            v.sample(0.005)                                        # older: stale
            await asyncio.sleep(0.1)
            assert len(samples) == 1, "no rejected packet may produce a sample"
            c = link.counters
            assert c["drop_non_finite"] == 3
            assert c["drop_out_of_range"] == 2
            assert c["drop_foreign_system"] == 2
            assert c["drop_foreign_component"] == 1
            assert c["drop_bad_data"] >= 2
            assert c["drop_duplicate"] == 2 and c["drop_stale"] == 2
            assert c["drop_truncated"] == 1
            # and it still works afterwards
            v.sample(0.02, phi=0.3)
            await _until(lambda: len(samples) == 2)
            assert samples[1].complete and samples[1].y[3] == pytest.approx(0.3)
        finally:
            link.close()
            v.close()
    run(body())


@pytest.mark.e2e
def test_heartbeat_and_commands_reach_the_sender():
    async def body():
        samples: list[Sample] = []
        link, v = await _open(samples, component_id=191, heartbeat_hz=20.0)
        try:
            v.sample(0.01)                    # the link learns its peer from telemetry
            await _until(lambda: len(samples) == 1)
            link.send_command(10_000, 0.5, -0.25, lockstep=True)
            link.send_statustext(mavlink2.MAV_SEVERITY_CRITICAL, "FTC test")
            got: dict[str, Any] = {}
            deadline = time.monotonic() + 2
            while len(got) < 3 and time.monotonic() < deadline:
                for m in await asyncio.to_thread(v.poll, 0.05):
                    got.setdefault(m.get_type(), m)
            hb, cmd, txt = got["HEARTBEAT"], got["HIL_ACTUATOR_CONTROLS"], got["STATUSTEXT"]
            assert hb.type == mavlink2.MAV_TYPE_ONBOARD_CONTROLLER
            assert hb.autopilot == mavlink2.MAV_AUTOPILOT_INVALID
            assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 191
            assert cmd.time_usec == 10_000 and cmd.flags & 1
            assert cmd.controls[0] == pytest.approx(0.5) and cmd.controls[2] == pytest.approx(-0.25)
            assert txt.severity == mavlink2.MAV_SEVERITY_CRITICAL and "FTC test" in txt.text
        finally:
            link.close()
            v.close()
    run(body())


@pytest.mark.e2e
def test_udpout_sends_to_the_configured_address():
    async def body():
        samples: list[Sample] = []
        v = Vehicle(None)
        host, port = v.address
        link = await open_link(LinkURL("udpout", host, port), system_id=1,
                               on_sample=samples.append, heartbeat_hz=50.0)
        try:
            hb = await asyncio.to_thread(v.wait_message, "HEARTBEAT", 2.0)
            assert hb.get_srcComponent() == 191
            v.sample(0.01)                    # replies come back on the same socket
            await _until(lambda: len(samples) == 1)
        finally:
            link.close()
            v.close()
    run(body())


def test_drop_log_is_rate_limited(caplog):
    now = [0.0]
    rl = RateLimitedLog(logging.getLogger("t"), interval_s=5.0, clock=lambda: now[0])
    with caplog.at_level(logging.WARNING, logger="t"):
        for i in range(1000):
            now[0] = i * 0.01                 # 10 s of drops at 100 Hz
            rl("non_finite", "x")
    assert rl.counts["non_finite"] == 1000
    assert 2 <= len(caplog.records) <= 3
    assert "more since last report" in caplog.records[-1].getMessage()


def test_parse_url():
    assert parse_url("udpin:127.0.0.1:14540") == LinkURL("udpin", "127.0.0.1", 14540)
    assert parse_url("udpout:localhost:1") == LinkURL("udpout", "localhost", 1)
    for bad in ("udp:1.2.3.4", "tcp:1.2.3.4:5", "udpin:1.2.3.4:x", "udpout:h:70000", "udpin::5"):
        with pytest.raises(ValueError):
            parse_url(bad)


def test_pairer_snaps_attitude_only_samples_onto_the_grid():
    out: list[Sample] = []
    drops: list[tuple] = []
    p = Pairer(out.append, lambda *a: drops.append(a))
    p.set_period(1 / 300)
    p.add_attitude(3, 0, 0, 0, 0)              # t_1 = 3333 us, ATTITUDE says 3 ms
    p.add_attitude(7, 0, 0, 0, 0)              # t_2 = 6667 us, says 7 ms -> flushes t_1
    p.add_aoa(6667, 0.0)                       # pairs with t_2
    assert [s.time_usec for s in out] == [3333, 6667]
    assert out[1].complete and not drops


def test_infer_rate():
    assert infer_rate([0, 10_000, 20_000, 30_000, 40_000]) == 100.0
    assert infer_rate([0, 10_000, 30_000, 40_000, 50_000]) == 100.0          # one lost
    assert infer_rate([round(k / 300 * 1e6) for k in range(6)]) == 300.0
    assert infer_rate([0, 1000, 2000, 3000, 4000]) == 1000.0
    with pytest.raises(ValueError):
        infer_rate([5, 5])


@pytest.mark.e2e
def test_random_and_mangled_datagrams_never_make_samples_or_kill_the_link():
    async def body():
        samples: list[Sample] = []
        link, v = await _open(samples)
        rng = np.random.default_rng(1)
        codec = mavlink2.MAVLink(None, 1, 1)
        good = codec.attitude_encode(10, 0.1, 0, 0.2, 0.3, 0, 0.4).pack(codec)
        try:
            for i in range(3000):
                kind = i % 3
                if kind == 0:
                    data = rng.bytes(int(rng.integers(1, 300)))
                elif kind == 1:
                    b = bytearray(good)
                    for _ in range(int(rng.integers(1, 4))):
                        j = int(rng.integers(1, len(b)))      # keep the 0xFD marker
                        b[j] ^= 1 << int(rng.integers(0, 8))
                    data = bytes(b)
                else:
                    data = good[:int(rng.integers(1, len(good)))]
                v.send_raw(data)
                if i % 50 == 0:
                    await asyncio.sleep(0.002)
            await _until(lambda: link.counters.get("datagrams_in", 0) >= 2900, 5.0)
            await asyncio.sleep(0.05)
            c = link.counters
            drops = sum(n for k, n in c.items() if k.startswith("drop_"))
            # a bit flip can only pass the CRC-16 by chance: everything else is dropped and counted
            assert c.get("samples", 0) <= 1 and len(samples) == c.get("samples", 0)
            assert drops >= 2900
            v.sample(0.5, phi=0.2)
            await _until(lambda: any(s.time_usec == 500_000 for s in samples))
        finally:
            link.close()
            v.close()
    run(body())


# ------------------------------------------------------------- the applied command, real sim
LIMITS = (0.35, 0.35)


def _fly_sim(tmp_path, argv, policy, skip=lambda k: False, timeout=30.0):
    """The real simulator (in-process thread) answered by a real MavlinkLink: each sample k is
    answered with ``policy(k)`` (normalised) unless ``skip(k)``. Returns (samples, sent, truth)."""
    from simtools import SimThread, read_truth
    truth = tmp_path / "truth.csv"
    lockstep = "--lockstep" in argv

    async def body():
        samples: list[Sample] = []
        sent: dict[int, tuple[float, float]] = {}
        link: MavlinkLink | None = None

        def on_sample(s):
            samples.append(s)
            k = round(s.time_usec * 100 / 1e6)
            if not skip(k):
                sent[k] = policy(k)
                assert link is not None          # samples come once the link is open
                link.send_command(s.time_usec, *sent[k], lockstep=lockstep)
        link = await open_link(LinkURL("udpin", "127.0.0.1", 0), system_id=1,
                               on_sample=on_sample, limits_rad=LIMITS)
        port = link_port(link)
        st = SimThread(["--mavlink", f"udpout:127.0.0.1:{port}", "--rate", "100",
                        "--truth", str(truth), "--no-noise", *argv])
        try:
            st.start()
            deadline = time.monotonic() + timeout
            while st.thread.is_alive() and time.monotonic() < deadline:
                await asyncio.sleep(0.02)
            await asyncio.sleep(0.05)                   # the last datagrams
            st.join(5.0)
        finally:
            st.stop()
            link.close()
        return samples, sent, link.counters
    samples, sent, counters = asyncio.run(asyncio.wait_for(body(), timeout + 20))
    return samples, sent, counters, read_truth(truth)


@pytest.mark.e2e
def test_lockstep_every_sample_reports_exactly_the_command_that_answered_the_one_before(tmp_path):
    def policy(k):
        return (math.sin(0.37 * k), 0.6 * math.cos(0.23 * k))  # every command a new value
    samples, sent, c, tr = _fly_sim(tmp_path, ["--lockstep", "--duration", "0.5"], policy)
    assert len(samples) == 51 and all(s.applied is not None for s in samples)
    np.testing.assert_array_equal(samples[0].applied, [0.0, 0.0])     # the initial command
    for s in samples[1:]:
        k = round(s.time_usec / 1e4)
        want = [float(np.float32(v)) * lim for v, lim in zip(sent[k - 1], LIMITS, strict=True)]
        assert s.applied_exact and list(s.applied) == want, (k, s.applied, want)
        # and it is what the simulator flew
        assert list(s.applied) == [tr["cmd_aileron"][k - 1], tr["cmd_rudder"][k - 1]]
    assert c["applied_exact"] == 50 and c["applied_decoded"] == 1


@pytest.mark.e2e
def test_real_time_a_lost_command_is_reported_as_the_one_held(tmp_path):
    """Commands change every 10 samples; the answer to the first sample of each new value is
    never sent, so the vehicle holds the previous one over that period. Wherever the command in
    effect was the same at both ends of a period (the truth file), the report of that period is
    exactly that command, matched to the one we sent; where it changed inside the period the
    report lies between the two (to half a µs)."""
    def policy(k):
        return (0.1 * (k // 10 % 5) - 0.2, -0.15 * (k // 10 % 3))
    samples, sent, _, tr = _fly_sim(tmp_path, ["--duration", "1.5"], policy,
                                    skip=lambda k: k % 10 == 0)
    half_us = [0.5 * lim / 500 for lim in LIMITS]
    cmd = np.column_stack([tr["cmd_aileron"], tr["cmd_rudder"]])
    sent_rad = {j: tuple(float(np.float32(v)) * lim for v, lim in zip(u, LIMITS, strict=True))
                for j, u in sent.items()}
    held = blended = skipped_held = 0
    for s in samples:
        k = round(s.time_usec / 1e4)
        if s.applied is None or k == 0 or k >= len(cmd):
            continue
        a, b = cmd[k - 1], cmd[k]            # in effect at the start / end of the period
        if np.array_equal(a, b):
            assert list(s.applied) == list(a), (k, s.applied, a)
            earlier = {sent_rad[j] for j in sent_rad if j < k}      # matched: sent before
            assert s.applied_exact == (tuple(a) in earlier), (k, a)   # (not the initial 0)
            held += 1
            skipped_held += (k - 1) % 10 == 0
        else:
            lo, hi = np.minimum(a, b) - half_us, np.maximum(a, b) + half_us
            assert np.all(lo <= s.applied) and np.all(s.applied <= hi), (k, s.applied, a, b)
            blended += 1
    assert skipped_held >= 1 and held + blended >= 100
