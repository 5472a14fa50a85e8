"""The simulator driven over real loopback UDP by a small pymavlink client (tests/simtools.py).

Most runs are in lockstep (deterministic, fast); rate, RC override, failsafe and udpin runs are in
real time. The simulator runs in-process on its own event loop in a thread and is always stopped.
"""
from __future__ import annotations

import itertools
import math
import os
import random
import re
import time
from pathlib import Path

import numpy as np
import pytest

from harness import free_udp_port

from simtools import MavClient, SimThread, mavlink, read_truth

pytestmark = pytest.mark.e2e      # processes, sockets, Zenoh (tests/conftest.py)

RATE = 100.0
LIM = 0.35


def lockstep(client, tmp_path, extra, duration=1.0, policy=None, hooks=None, answer_with="hil",
             name="truth.csv", rate=RATE):
    truth = tmp_path / name
    argv = ["--mavlink", client.url, "--lockstep", "--rate", f"{rate:g}", "--duration",
            f"{duration:g}", "--truth", str(truth), *extra]
    with SimThread(argv) as st:
        seen = client.fly_lockstep(policy=policy, hooks=hooks, timeout=20.0,
                                   final_usec=int(round(duration * 1e6)),
                                   answer_with=answer_with)
        summary = st.join(15.0)
    return read_truth(truth), summary, seen


def k_of(tr, t):
    return int(np.argmin(np.abs(tr["t"] - t)))


# ------------------------------------------------------------------------ telemetry, units
def test_realtime_telemetry_rate_units_and_yaw_wrap(tmp_path, write_toml):
    cfg = write_toml("c.toml",
                     "[model]\ninitial_state = [2.0, 0.1, 0.6, 0.2, 3.0]\n")
    rate, dur = 200.0, 1.0
    with MavClient() as c:
        argv = ["--config", cfg, "--mavlink", c.url, "--rate", "200", "--duration", "1",
                "--no-noise", "--truth", str(tmp_path / "t.csv")]
        with SimThread(argv) as st:
            arrivals, msgs = [], []
            t0 = None
            end = time.monotonic() + 5.0
            while time.monotonic() < end:
                got = c.recv(0.5)
                if not got and st.summary is not None:
                    break
                for m in got:
                    msgs.append(m)
                    if m.get_type() == "AOA_SSA":
                        arrivals.append(time.monotonic())
                        t0 = st.sim.t0 if t0 is None else t0
                if any(m.get_type() == "AOA_SSA" and m.time_usec >= 1_000_000 for m in got):
                    break
            summary = st.join(10.0)
    tr = read_truth(tmp_path / "t.csv")
    ssa = [m for m in msgs if m.get_type() == "AOA_SSA"]
    att = [m for m in msgs if m.get_type() == "ATTITUDE"]
    hb = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    n = int(rate * dur) + 1
    assert summary["samples_sent"] == n
    assert len(ssa) == n and len(att) == n           # loopback: nothing lost
    us = np.array([m.time_usec for m in ssa])
    np.testing.assert_array_equal(np.diff(us), 5000)  # stamped from the simulated clock
    assert [m.time_boot_ms for m in att] == [int(round(u / 1000)) for u in us]
    _assert_paced(arrivals, t0, 1.0 / rate)             # paced by the wall clock
    # units: SSA in degrees of beta = 0.04 v; roll, yaw, rates in rad
    assert ssa[0].SSA == pytest.approx(math.degrees(0.04 * 2.0), rel=1e-6)
    assert ssa[0].AOA == 0.0
    a0 = att[0]
    assert (a0.roll, a0.rollspeed, a0.yawspeed) == pytest.approx((0.2, 0.1, 0.6), rel=1e-6)
    assert a0.pitch == 0.0 and a0.pitchspeed == 0.0
    # yaw wrapped to +-pi while the true heading passes pi
    assert tr["psi"].max() > math.pi + 0.05
    yaw = np.array([m.yaw for m in att])
    assert np.all(np.abs(yaw) <= math.pi + 1e-6) and yaw.min() < -math.pi + 0.2
    want = (tr["psi"] + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_allclose(yaw, want, atol=1e-5)
    np.testing.assert_allclose([m.SSA for m in ssa], np.degrees(0.04 * tr["v"]), atol=1e-4)
    assert hb and hb[0].type == mavlink.MAV_TYPE_FIXED_WING
    assert hb[0].autopilot == mavlink.MAV_AUTOPILOT_GENERIC
    assert hb[0].get_srcSystem() == 1 and hb[0].get_srcComponent() == 1
    # (how many samples leave more than a period late is the machine's as much as the
    # simulator's: 127 of 201 at load 18 here. The real-time rate it sustains is measured by
    # benchmarks/bench_sim.py: overruns and lateness per rate, against a trivial responder)
    assert summary["overruns"] >= 0 and "lateness_p99_ms" in summary     # reported


def _assert_paced(arrivals: list[float], t0: float | None, period_s: float) -> None:
    """No sample arrived before its deadline on the wall clock: sample k (s of
    ``time.monotonic``, the simulator's loop clock) not before ``t0 + k * period_s``, ``t0`` the
    simulator's clock origin (``Simulator.t0`` when sample 0 left; a re-anchoring after a slip
    only moves it later). How late they may be is the machine's: benchmarks/bench_sim.py (the
    real-time rate sustained: overruns, lateness, slips per rate, beside a trivial responder);
    a wall-clock upper bound here measured the load (a 0.5 s run at 1 kHz took over 0.9 s, or
    slipped a second, at load 15+)."""
    assert t0 is not None and len(arrivals) > 1
    deadlines = t0 + period_s * np.arange(len(arrivals))
    early = deadlines - np.asarray(arrivals)
    assert early.max() <= 0.0, (int(early.argmax()), float(early.max()))


def test_realtime_1khz_stamps_and_pacing(tmp_path):
    with MavClient() as c:
        argv = ["--mavlink", c.url, "--rate", "1000", "--duration", "0.5"]
        with SimThread(argv) as st:
            us: list[int] = []
            arrivals: list[float] = []
            t0 = None
            end = time.monotonic() + 10.0
            while time.monotonic() < end and len(us) < 501:
                for m in c.recv(0.5):
                    if m.get_type() == "AOA_SSA":
                        us.append(m.time_usec)
                        arrivals.append(time.monotonic())
                        t0 = st.sim.t0 if t0 is None else t0
            s = st.join(10.0)
    assert s["samples_sent"] == 501 and us == [1000 * k for k in range(501)]
    _assert_paced(arrivals, t0, 1e-3)
    assert s["wall_time_s"] >= 0.5 and s["slips"] >= 0      # (slips: reported, bench_sim's)


# ------------------------------------------------------------------------ commands
@pytest.mark.parametrize("answer_with", ["hil", "sact"])
def test_stamped_commands_move_the_surfaces(tmp_path, answer_with):
    with MavClient() as c:
        tr, s, _ = lockstep(c, tmp_path, ["--no-noise"], duration=0.5,
                            policy=lambda t, att: (0.5, -0.25) if t >= 0.2 else (0.0, 0.0),
                            answer_with=answer_with)
    k = k_of(tr, 0.2)
    assert np.all(tr["delta_aileron"][:k] == 0) and np.all(tr["delta_rudder"][:k] == 0)
    np.testing.assert_allclose(tr["delta_aileron"][k:], 0.5 * LIM)
    np.testing.assert_allclose(tr["delta_rudder"][k:], -0.25 * LIM)
    np.testing.assert_allclose(tr["cmd_aileron"][k:], 0.5 * LIM)
    assert s["commands"][answer_with] == 50
    assert tr["p"][k + 5] < 0     # the aileron (B[1,0] < 0) rolls the aircraft
    # SERVO_OUTPUT_RAW with each sample: the command applied over the period just flown
    servo = [m for m in c.received if m.get_type() == "SERVO_OUTPUT_RAW"]
    assert [m.time_usec for m in servo] == [10_000 * i for i in range(51)]
    assert [m.servo1_raw for m in servo] == [1500] * 21 + [1500 + 250] * 30
    assert [m.servo4_raw for m in servo] == [1500] * 21 + [1500 - 125] * 30
    assert {(m.port, m.servo2_raw, m.servo3_raw) for m in servo} == {(0, 0, 0)}


@pytest.mark.parametrize("sender", ["own_system", "gcs"])
def test_rc_channels_override_moves_the_surfaces(tmp_path, sender):
    """From our own system, and from a ground station with its own system id (MAVProxy's 255)
    on another socket: both address us, so both fly the surfaces."""
    truth = tmp_path / "rc.csv"
    with MavClient() as c, MavClient(sysid=255, compid=190) as gcs:
        src = c if sender == "own_system" else gcs
        argv = ["--mavlink", c.url, "--duration", "0.8", "--no-noise", "--truth", str(truth)]
        with SimThread(argv) as st:
            assert c.wait_for("AOA_SSA", 5.0) is not None
            rc = mavlink.MAVLink_rc_channels_override_message
            end = time.monotonic() + 0.5
            i = 0
            while time.monotonic() < end and i < 200:
                # first only the rudder (aileron ignored with 0), then only the aileron (65535)
                if i < 10:
                    msg = rc(1, 1, 0, 1500, 1500, 1250, 0, 0, 0, 0)
                else:
                    msg = rc(1, 1, 1750, 1500, 1500, 65535, 0, 0, 0, 0)
                src.send_raw(msg.pack(src.mav), c.peer)
                i += 1
                c.recv(0.02)
            s = st.join(10.0)
    tr = read_truth(truth)
    assert s["commands"]["rc"] == i and not s["dropped"]
    last = tr["t"] > 0.45
    np.testing.assert_allclose(tr["delta_aileron"][last], 0.5 * LIM)
    np.testing.assert_allclose(tr["delta_rudder"][last], -0.5 * LIM)   # kept from chan4


def test_foreign_system_and_wrong_target_are_dropped(tmp_path):
    """HIL_ACTUATOR_CONTROLS has no target: only our own system's is taken (foreign_sysid);
    a targeted message for another system is not_for_us whoever sends it."""
    with MavClient() as c:
        stranger = MavClient(sysid=42)
        try:
            def hooks(cl, t):
                stranger.send_raw(stranger.hil(int(round(t * 1e6)), 1.0, 1.0).pack(stranger.mav),
                                  cl.peer)
                cl.send(mavlink.MAVLink_rc_channels_override_message(
                    7, 1, 2000, 1500, 1500, 2000, 0, 0, 0, 0))
                stranger.send_raw(mavlink.MAVLink_rc_channels_override_message(
                    1, 5, 2000, 1500, 1500, 2000, 0, 0, 0, 0).pack(stranger.mav), cl.peer)
            tr, s, _ = lockstep(c, tmp_path, ["--no-noise"], duration=0.2,
                                policy=lambda t, a: (0.1, 0.1), hooks=hooks)
        finally:
            stranger.close()
    assert s["dropped"] == {"foreign_sysid": 20, "not_for_us": 40}
    np.testing.assert_allclose(tr["delta_aileron"][:-1], 0.1 * LIM)


def test_a_ground_station_injects_a_failure_and_gets_the_ack(tmp_path):
    """MAV_CMD_INJECT_FAILURE from system 255 (a GCS) on its own socket: accepted, the fault
    applied at the sample it arrived on, COMMAND_ACK addressed back to 255/190."""
    with MavClient() as c, MavClient(sysid=255, compid=190) as gcs:
        def hooks(cl, t):
            if round(t, 4) == 0.1:
                gcs.send_raw(gcs.inject(4, 1, 0.2).pack(gcs.mav), cl.peer)
                gcs.send_raw(mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
                    .pack(gcs.mav), cl.peer)   # loopback: queued before the answer below
        tr, s, _ = lockstep(c, tmp_path, ["--no-noise"], duration=0.3, hooks=hooks)
        acks = [m for m in c.received if m.get_type() == "COMMAND_ACK"]
    assert [(a.result, a.target_system, a.target_component) for a in acks] == [
        (mavlink.MAV_RESULT_ACCEPTED, 255, 190)]
    k = np.rint(tr["t"] * RATE).astype(int)
    assert np.all(tr["delta_aileron"][k < 10] == 0)
    np.testing.assert_allclose(tr["delta_aileron"][k >= 10], 0.2, atol=1e-12)
    assert s["injections"] == {"ACCEPTED": 1} and not s["dropped"]
    assert s["heartbeats_in"] == 1


# ------------------------------------------------------------------------ scheduled faults
def test_scheduled_abrupt_and_intermittent(tmp_path):
    with MavClient() as c:
        tr, s, _ = lockstep(c, tmp_path, [
            "--no-noise", "--fault", "aileron:abrupt@0.5:magnitude=0.3",
            "--fault", "rudder:intermittent@0.3:amplitude=0.2,period=0.25,width=0.05"],
            duration=1.2)
    k = np.rint(tr["t"] * RATE).astype(int)
    da, dr = tr["delta_aileron"], tr["delta_rudder"]
    assert np.all(da[k < 50] == 0) and np.all(np.abs(da[k >= 50] - 0.3) < 1e-12)
    assert list(tr["fault_aileron"][48:52]) == ["", "", "abrupt", "abrupt"]
    want = np.where((k >= 30) & ((k - 30) % 25 < 5), 0.2, 0.0)
    np.testing.assert_allclose(dr, want, atol=1e-12)
    assert s["fault_onsets"] == 2


def test_scheduled_stuck_and_incipient(tmp_path):
    with MavClient() as c:
        tr, s, _ = lockstep(c, tmp_path, ["--no-noise", "--fault", "aileron:stuck@0.4",
                                          "--fault", "rudder:incipient@0.2:rate=0.5"],
                            duration=1.2, policy=lambda t, a: (min(t, 1.0), 0.0))
    t, da, dr = tr["t"], tr["delta_aileron"], tr["delta_rudder"]
    k = k_of(tr, 0.4)
    np.testing.assert_allclose(da[:k], np.minimum(t[:k], 1.0) * LIM)
    assert np.all(da[k:] == da[k]) and da[k] == pytest.approx(0.39 * LIM)  # frozen at onset
    np.testing.assert_allclose(dr, np.clip(0.5 * (t - 0.2), 0.0, LIM), atol=1e-12)


def test_scheduled_float_and_loss_from_config(tmp_path, write_toml):
    cfg = write_toml("c.toml",
                     '[sim]\nfaults = ["rudder:float@0.3", "aileron:loss@0.3:factor=0.4"]\n')
    with MavClient() as c:
        tr, s, _ = lockstep(c, tmp_path, ["--config", cfg, "--no-noise"], duration=0.6,
                            policy=lambda t, a: (0.6, 0.8))
    k = k_of(tr, 0.3)
    np.testing.assert_allclose(tr["delta_aileron"][:k], 0.6 * LIM)
    np.testing.assert_allclose(tr["delta_aileron"][k:], 0.4 * 0.6 * LIM)
    np.testing.assert_allclose(tr["delta_rudder"][:k], 0.8 * LIM)
    assert np.all(tr["delta_rudder"][k:] == 0.0)
    assert set(tr["fault_rudder"][k:]) == {"float"} and set(tr["fault_aileron"][k:]) == {"loss"}


# ------------------------------------------------------------------------ injected faults
def test_injected_faults_ack_statustext_and_shapes(tmp_path):
    acks, texts = [], []
    plan = {  # sample time -> (failure type, instance, p5, p6, p7)
        0.10: (4, 1, 0.3, 0, 0),          # WRONG -> abrupt 0.3 on the aileron
        0.20: (7, 2, 0.2, 0.25, 0.05),    # INTERMITTENT on the rudder
        0.40: (0, 1, 0, 0, 0),            # OK clears the aileron
        0.50: (8, 1, 0.5, 0, 0),          # DRIFT -> incipient 0.5 rad/s
        0.70: (2, 1, 0, 0, 0),            # STUCK
        0.80: (1, 2, 0, 0, 0),            # OFF -> float on the rudder
    }

    def hooks(cl, t):
        key = round(t, 4)
        if key in plan:
            cl.send(cl.inject(*plan[key]))
        if key == 0.3:
            cl.send(cl.inject(2, 1, unit=101))   # another unit: UNSUPPORTED
            cl.send(cl.inject(3, 1))             # GARBAGE: UNSUPPORTED

    with MavClient() as c:
        tr, s, _ = lockstep(c, tmp_path, ["--no-noise", "--tlog", str(tmp_path / "x.tlog")],
                            duration=1.0, hooks=hooks, policy=lambda t, a: (0.0, 0.5))
        for m in c.received:
            if m.get_type() == "COMMAND_ACK":
                acks.append(m.result)
            elif m.get_type() == "STATUSTEXT":
                texts.append(m.text)
    k = np.rint(tr["t"] * RATE).astype(int)
    da, dr = tr["delta_aileron"], tr["delta_rudder"]
    assert acks.count(mavlink.MAV_RESULT_ACCEPTED) == 6
    assert acks.count(mavlink.MAV_RESULT_UNSUPPORTED) == 2
    # abrupt: 0.3 rad at the surface exactly from t = 0.10 until cleared at 0.40
    assert np.all(da[k < 10] == 0)
    np.testing.assert_allclose(da[(k >= 10) & (k < 40)], 0.3, atol=1e-12)
    assert np.all(da[(k >= 40) & (k < 50)] == 0)
    # incipient from 0.50, then stuck at its value at 0.70
    sel = (k >= 50) & (k < 70)
    np.testing.assert_allclose(da[sel], 0.5 * (tr["t"][sel] - 0.5), atol=1e-12)
    # stuck at the deflection held just before 0.70 (the last sub-step, h = 1 ms, of the ramp)
    np.testing.assert_allclose(da[k >= 70], 0.5 * (0.7 - 0.001 - 0.5), atol=1e-12)
    # rudder pulses (on top of 0.5 * LIM) from 0.20, period 25 samples, width 5, float at 0.8
    base = 0.5 * LIM
    want = np.where((k >= 20) & ((k - 20) % 25 < 5), min(base + 0.2, LIM), base)
    np.testing.assert_allclose(dr[k < 80], want[k < 80], atol=1e-12)
    assert np.all(dr[k >= 80] == 0.0)
    assert any(t.startswith("t=0.100 aileron abrupt") for t in texts)
    assert any(t.startswith("t=0.400 aileron fault cleared") for t in texts)
    assert any(t.startswith("t=0.800 rudder float") for t in texts)
    assert s["fault_onsets"] == 5 and s["injections"]["ACCEPTED"] == 6


def test_injection_denied_when_disabled(tmp_path, write_toml):
    cfg = write_toml("c.toml", "[sim]\nallow_fault_injection = false\n")
    with MavClient() as c:
        tr, s, _ = lockstep(c, tmp_path, ["--config", cfg, "--no-noise"], duration=0.2,
                            hooks=lambda cl, t: cl.send(cl.inject(4, 1, 0.3))
                            if round(t, 4) == 0.05 else None)
        acks = [m for m in c.received if m.get_type() == "COMMAND_ACK"]
    assert [a.result for a in acks] == [mavlink.MAV_RESULT_DENIED]
    assert acks[0].command == 420
    assert np.all(tr["delta_aileron"] == 0) and set(tr["fault_aileron"]) == {""}


# ------------------------------------------------------------------------ determinism
def test_lockstep_is_deterministic(tmp_path):
    def policy(t, att):   # a feedback policy on the (noisy) telemetry
        return (-2.0 * att.roll - 0.3 * att.rollspeed, -0.5 * att.yawspeed)

    out = []
    for i, seed in enumerate((7, 7, 8)):
        with MavClient() as c:
            name = f"t{i}.csv"
            lockstep(c, tmp_path, ["--seed", str(seed), "--fault",
                                   "aileron:intermittent@0.3:amplitude=0.1,period=0.2,width=0.05"],
                     duration=1.0, policy=policy, name=name)
            out.append((tmp_path / name).read_bytes())
    assert out[0] == out[1]
    assert out[0] != out[2]
    assert out[0].count(b"\n") == 102


# ------------------------------------------------------------------------ failsafe
@pytest.mark.parametrize("mode", ["neutral", "hold"])
def test_command_timeout_failsafe(tmp_path, write_toml, mode, caplog):
    cfg = write_toml("c.toml",
                     f'[sim]\ncommand_timeout_s = 0.3\nfailsafe = "{mode}"\n')
    truth = tmp_path / "fs.csv"
    caplog.set_level("WARNING", logger="sim_bridge")
    with MavClient() as c:
        argv = ["--config", cfg, "--mavlink", c.url, "--duration", "1.2", "--no-noise",
                "--truth", str(truth)]
        with SimThread(argv) as st:
            end = time.monotonic() + 5.0
            while time.monotonic() < end:   # answer samples until t = 0.4, then go silent
                m = c.wait_for("AOA_SSA", 1.0)
                if m is None or m.time_usec > 400_000:
                    break
                c.send(c.hil(m.time_usec, 0.5, 0.0, flags=0))
            texts = [m.text for m in c.collect(3.0, until=lambda m: m.get_type() == "STATUSTEXT")
                     if m.get_type() == "STATUSTEXT"]
            s = st.join(10.0)
    tr = read_truth(truth)
    t, fs, da = tr["t"], tr["failsafe"], tr["delta_aileron"]
    on = t[fs == 1]
    assert s["failsafe_engaged"] == 1 and len(on) > 0
    assert texts and f"failsafe {mode}" in texts[0]
    t_fs = float(texts[0].split()[0][2:])       # "t=0.701 failsafe neutral: no command"
    assert on[0] - 0.01 - 1e-3 <= t_fs <= on[0] + 1e-3
    # the timeout in simulated time: engaged 0.3 s (and at most a physics sub-step more) after
    # the last command arrived, which answered the sample of t <= 0.40 s, so not before 0.69 s.
    # (when it arrived is the machine's: the answers of a loaded client arrive late in real
    # time; "0.65 <= on[0] <= 0.8" assumed they did not)
    found = [re.search(r"failsafe engaged .*: no command for ([0-9.]+) s", r.getMessage())
             for r in caplog.records]
    quiet = [float(m.group(1)) for m in found if m is not None]
    assert len(quiet) == 1 and 0.3 - 5e-4 <= quiet[0] <= 0.3 + 0.01 + 5e-4, quiet  # (%.3f)
    assert on[0] >= 0.39 + 0.3 - 1e-3, on[0]
    assert np.all(fs[t > on[0]] == 1)
    np.testing.assert_allclose(da[(t > 0.1) & (t < 0.6)], 0.5 * LIM)
    if mode == "neutral":
        assert np.all(da[fs == 1] == 0.0)
    else:
        np.testing.assert_allclose(da[fs == 1], 0.5 * LIM)


# ------------------------------------------------------------------------ robustness
def test_garbage_datagrams_are_counted_and_survived(tmp_path):
    rng = random.Random(5)
    good = mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3)
    sent = {"n": 0}

    def hooks(cl, t):
        k = int(round(t * RATE))
        if k % 2:
            return
        sent["n"] += 3
        cl.send_raw(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
        frame = good.pack(cl.mav)
        cl.send_raw(frame[: rng.randrange(1, len(frame) - 1)])        # truncated frame
        bad = bytearray(frame)
        bad[-1] ^= 0x5A                                                # bad CRC
        cl.send_raw(bytes(bad))

    with MavClient() as c:
        tr, s, seen = lockstep(c, tmp_path, [], duration=0.6, hooks=hooks,
                               policy=lambda t, a: (0.2, 0.0))
    assert len(seen) == 61 and s["samples_sent"] == 61 and s["commands"]["hil"] == 60
    dropped = sum(s["dropped"].values())
    assert dropped >= sent["n"]
    assert s["dropped"]["truncated"] >= 30 and s["dropped"]["bad_crc"] >= 30
    # a truncated frame must not swallow the valid command in the next datagram
    np.testing.assert_allclose(tr["delta_aileron"][:-1], 0.2 * LIM)


def test_lockstep_waits_heartbeating_and_resends(write_toml, caplog):
    cfg = write_toml("c.toml", "[sim]\nlockstep_wait_log_s = 0.3\n")
    with MavClient() as c:
        argv = ["--config", cfg, "--mavlink", c.url, "--lockstep", "--duration", "0.05"]
        with caplog.at_level("INFO", logger="sim_bridge"):
            with SimThread(argv) as st:
                msgs = c.collect(1.3)       # do not answer
                ssa = [m for m in msgs if m.get_type() == "AOA_SSA"]
                assert len(ssa) >= 2 and {m.time_usec for m in ssa} == {0}  # no advance
                assert sum(m.get_type() == "HEARTBEAT" for m in msgs) >= 1
                seen = c.fly_lockstep(final_usec=50_000, timeout=10.0)
                s = st.join(10.0)
    assert len(seen) == 6 and s["sim_time_s"] == pytest.approx(0.05)
    assert any("lockstep: waiting" in r.getMessage() for r in caplog.records)


def test_udpin_replies_to_the_last_sender(tmp_path):
    port = free_udp_port()
    with MavClient() as c:
        argv = ["--mavlink", f"udpin:127.0.0.1:{port}", "--duration", "0.6", "--no-noise"]
        with SimThread(argv) as st:
            assert c.recv(0.2) == []    # nobody to talk to yet
            c.send_raw(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3).pack(c.mav),
                       ("127.0.0.1", port))
            m = c.wait_for("ATTITUDE", 2.0)
            s = st.join(10.0)
    assert m is not None
    assert s["tx_dropped"].get("no_peer", 0) > 0


def test_tlog_is_readable_by_pymavlink(tmp_path):
    from pymavlink import mavutil
    tlog = tmp_path / "run.tlog"
    with MavClient() as c:
        lockstep(c, tmp_path, ["--tlog", str(tlog)], duration=0.3,
                 hooks=lambda cl, t: cl.send(cl.inject(4, 2, 0.1)) if round(t, 4) == 0.1
                 else None)
    conn = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    counts: dict = {}
    stamps = []
    for _ in range(10000):
        m = conn.recv_match()
        if m is None:
            break
        counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
        stamps.append(m._timestamp)
    conn.close()
    assert counts["ATTITUDE"] == 31 and counts["AOA_SSA"] == 31
    assert counts["SERVO_OUTPUT_RAW"] == 31
    assert counts["HIL_ACTUATOR_CONTROLS"] == 30           # packets in are recorded too
    assert counts["HEARTBEAT"] >= 1 and counts["COMMAND_LONG"] == 1
    assert counts["COMMAND_ACK"] == 1 and counts["STATUSTEXT"] == 1
    assert all(b >= a for a, b in itertools.pairwise(stamps))
    assert abs(stamps[0] - time.time()) < 60
    # and pymavlink's own log dumper reads it
    import shutil
    import subprocess
    import sys
    dump = shutil.which("mavlogdump.py") or str(Path(sys.executable).parent / "mavlogdump.py")
    r = subprocess.run([sys.executable, dump, "--types", "AOA_SSA", str(tlog)],
                       capture_output=True, text=True, timeout=30,
                       env={**os.environ, "MAVLINK20": "1", "MAVLINK_DIALECT": "ardupilotmega"})
    assert r.returncode == 0, r.stderr
    assert sum("AOA_SSA" in line for line in r.stdout.splitlines()) == 31


def test_lockstep_jsbsim_aerosonde_over_udp_with_fault_truth_and_tlog(tmp_path):
    """The JSBSim Aerosonde through the whole driver: lockstep over loopback UDP, a scheduled
    aileron fault applied by the same surfaces model at the physics sub-steps, the truth CSV
    with the aircraft's extra states, a tlog pymavlink reads, VFR_HUD / GLOBAL_POSITION_INT at
    10 Hz beside the 100 Hz samples; the same seed and answers give the same truth file."""
    from pymavlink import mavutil

    def run(name):
        tlog = tmp_path / f"{name}.tlog"
        with MavClient() as c:
            tr, s, seen = lockstep(c, tmp_path, ["--airframe", "aerosonde", "--turbulence",
                                                 "light", "--seed", "2", "--tlog", str(tlog),
                                                 "--fault", "aileron:abrupt@0.5:magnitude=0.05"],
                                   duration=1.0, name=f"{name}.csv",
                                   policy=lambda t, att: (0.0, 0.0))
            got = list(c.received)
        return tr, s, got, tlog

    tr, s, got, tlog = run("a")
    assert s["samples_sent"] == 101 and s["commands"]["hil"] == 100 and not s["dropped"]
    assert not s["crashed"] and s["airframe"] == "aerosonde"
    for col in ("theta", "q", "alpha", "beta", "airspeed", "altitude", "north", "east"):
        assert col in tr
    assert "n1_0" not in tr
    on = tr["t"] >= 0.5 - 1e-9
    np.testing.assert_allclose(tr["delta_aileron"][on], 0.05, atol=1e-12)
    assert np.all(tr["delta_aileron"][~on] == 0.0)
    assert np.all(np.abs(tr["airspeed"] - 25.0) < 1.0) and np.all(np.abs(tr["altitude"] - 100) < 1)
    assert tr["phi"][-1] > tr["phi"][k_of(tr, 0.5)]            # positive aileron rolls right
    types = [m.get_type() for m in got]
    # the client stops at sample 100's datagram; its nav datagram follows it (in the tlog)
    assert types.count("AOA_SSA") == 101 and types.count("VFR_HUD") >= 10
    assert types.count("GLOBAL_POSITION_INT") >= 10
    ssa = [m for m in got if m.get_type() == "AOA_SSA"]
    # SSA (degrees) is the aircraft's beta plus sensor noise (std 0.005 rad = 0.29 deg)
    e = np.array([m.SSA for m in ssa]) - np.degrees(tr["beta"])
    assert abs(e.mean()) < 0.15 and 0.15 < e.std() < 0.45, (e.mean(), e.std())
    conn = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    n: dict[str, int] = {}
    try:
        for _ in range(100_000):
            m = conn.recv_match()
            if m is None:
                break
            n[m.get_type()] = n.get(m.get_type(), 0) + 1
    finally:
        conn.close()
    assert n["ATTITUDE"] == 101 and n["HIL_ACTUATOR_CONTROLS"] == 100
    assert n["VFR_HUD"] == n["GLOBAL_POSITION_INT"] == 11      # samples 0, 10, ..., 100
    tr2, *_ = run("b")
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()


def test_a_crashed_jsbsim_aircraft_ends_the_run(tmp_path, caplog):
    """Full aileron and rudder held: the Aerosonde spirals into the terrain; the simulator says
    so in one log line and stops (summary ``crashed``) instead of flying a state below ground."""
    with MavClient() as c:
        tr, s, _ = lockstep(c, tmp_path, ["--airframe", "aerosonde", "--no-noise"],
                            duration=60.0, policy=lambda t, att: (1.0, 1.0))
    assert s["crashed"] and 1.0 < s["sim_time_s"] < 60.0
    assert tr["altitude"][-1] <= 0.0 < tr["altitude"][-2] or not np.isfinite(tr["altitude"][-1])
    assert any("below the terrain" in r.getMessage() for r in caplog.records)
