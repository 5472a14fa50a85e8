"""Setpoints end to end (issue 14, INTERFACES.md "Setpoints"): the real service, simulator
(lockstep, the thesis airframe, ``--no-noise``) and Zenoh, and a ground station on MAVLink.

One flight (ended by the test once the last setpoint has been flown for 16 s):

1. malformed and out-of-range setpoints over Zenoh (not JSON, an unknown key, NaN, a 45 deg
   roll) and a MAV_CMD_GUIDED_CHANGE_HEADING of course-over-ground type: each refused with a
   ``setpoint_refused`` alert naming why (and a COMMAND_ACK DENIED on MAVLink); the status still
   shows no setpoint, the aircraft is still regulated to 0;
2. ``{"heading_deg": 30}`` over Zenoh: the status carries it and the tracking error; the true
   heading is within 3 deg of 30 from 5 s after the put until the next setpoint;
3. MAV_CMD_GUIDED_CHANGE_HEADING -20 deg from a GCS (system 255): COMMAND_ACK ACCEPTED, the
   status shows it with source ``mavlink``; within 3 deg of -20 from 8 s after it to the end;
4. no fault alert in the whole flight.

A second flight (``test_mavlink_roll_setpoint_from_a_gcs_and_a_refusal_flood``, to 16 s after the
setpoint): a GCS
streams SET_ATTITUDE_TARGET with a 20 deg roll (MAVProxy's ``attitude`` message, mask 7) and the
true roll is within 3 deg of 20 from 5 s after it to the end; a flood of 2 x 300 bad ones
(attitude ignored, 45 deg beyond the limit) changes nothing and raises at most a few
``setpoint_refused`` alerts, per reason, whose counts add up to the 300 each (the counts held
when the flood ends are alerted after the interval, or when the service stops: see
tests/test_supervisor_setpoint.py).
"""
from __future__ import annotations

import csv
import json
import math
import socket
import time

import numpy as np
import pytest
import zenoh

from ftc_mavlink import Codec
from ftc_mavlink import mavlink as mavlink2
from ftc_service.bus import zenoh_config
from ftc_service.setpoint import MAV_CMD_GUIDED_CHANGE_HEADING
from harness import wait_for

pytestmark = pytest.mark.e2e      # processes, sockets, Zenoh (tests/conftest.py)

# The flights are ended by the test (SIGTERM) once the vehicle time it needs has been flown; a
# fixed --duration raced the test's own wall-clock steps (a status every 0.1 s wall, ACK round
# trips): a fast box flies lockstep at tens of times real time, so a setpoint sent at a given
# wall moment could land too late in a 40 s flight to be checked. This only bounds them.
FLIGHT_CAP_S = 600.0
# The refusal flood is sent in windows of this many pairs, each read by the service before the
# next is sent (Gcs.sync): 2 x 50 datagrams of 51 bytes take ~83 kB of the service's receive
# buffer (~830 B each on loopback), well within the ~416 kB a box whose net.core.rmem_max is
# the 212992 default grants (the kernel drops what does not fit: 512 of these at most). Back to
# back, 600 of them could be dropped in part while the lockstep loop was busy or descheduled.
FLOOD_WINDOW_PAIRS = 50


class Gcs:
    """A MAVLink ground station (system 255) on its own UDP socket, talking to the service."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.addr = ("127.0.0.1", port)
        self.codec = Codec(255, 190)

    def change_heading(self, heading_type: float, deg: float) -> None:
        msg = mavlink2.MAVLink_command_long_message(
            1, 191, MAV_CMD_GUIDED_CHANGE_HEADING, 0, heading_type, deg, 0, 0, 0, 0, 0)
        self.sock.sendto(self.codec.encode(msg), self.addr)

    def ack(self, timeout: float = 10.0, command: int = MAV_CMD_GUIDED_CHANGE_HEADING) -> int:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                data, _ = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            msgs, _ = self.codec.decode_datagram(data)
            for m in msgs:
                if m.get_type() == "COMMAND_ACK" and m.command == command:
                    assert m.target_system == 255
                    return int(m.result)
        raise AssertionError(f"no COMMAND_ACK of command {command}")

    def sync(self) -> None:
        """Wait until the service has read every datagram sent before: a command it does not
        support (MAV_CMD_REQUEST_MESSAGE), answered UNSUPPORTED in the order it reads them."""
        msg = mavlink2.MAVLink_command_long_message(
            1, 191, mavlink2.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0)
        self.sock.sendto(self.codec.encode(msg), self.addr)
        assert self.ack(command=mavlink2.MAV_CMD_REQUEST_MESSAGE) == \
            mavlink2.MAV_RESULT_UNSUPPORTED

    def attitude(self, type_mask: int, roll_deg: float) -> None:
        """SET_ATTITUDE_TARGET of a wings-tilted attitude (roll only), as MAVProxy sends it."""
        h = math.radians(roll_deg) / 2
        msg = mavlink2.MAVLink_set_attitude_target_message(
            0, 1, 191, type_mask, [math.cos(h), math.sin(h), 0.0, 0.0], 0.0, 0.0, 0.0, 0.5)
        self.sock.sendto(self.codec.encode(msg), self.addr)

    def close(self) -> None:
        self.sock.close()


def _truth(path, col: str = "psi") -> tuple[np.ndarray, np.ndarray]:
    """(t s, the true ``col`` in deg) of the simulator's truth CSV."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return (np.array([float(r["t"]) for r in rows]),
            np.degrees(np.array([float(r[col]) for r in rows])))


def _wait_t(obs, t: float, svc) -> dict:
    return wait_for(lambda: (lambda s: s if s and s["t"] >= t else None)(obs.last_status()),
                    120, what=f"vehicle time {t} s")


def test_setpoints_zenoh_and_mavlink_refusals_and_tracking(stack):
    svc = stack.service("--lockstep", "--duration", f"{FLIGHT_CAP_S:g}")
    obs = stack.observe()
    truth = stack.tmp / "truth.csv"
    sim = stack.sim("--lockstep", "--duration", f"{FLIGHT_CAP_S + 1:g}", "--seed", "3",
                    "--no-noise", "--truth", str(truth))
    z = zenoh.open(zenoh_config("client", connect=[stack.zep]))
    gcs = Gcs(stack.udp)
    try:
        key = "ftc/uav1/setpoint"
        _wait_t(obs, 2.0, svc)
        bad = ["heading 30", '{"yaw_deg": 3}', '{"heading_deg": NaN}', '{"roll_deg": 45}']
        for b in bad:
            z.put(key, b)
        wait_for(lambda: len(obs.get_alerts("setpoint_refused")) >= len(bad), 20,
                 what="the refusals")
        gcs.change_heading(0, 30.0)                      # course over ground: not tracked
        assert gcs.ack() == mavlink2.MAV_RESULT_DENIED
        ref = wait_for(lambda: (lambda a: a if len(a) > len(bad) else None)(
            obs.get_alerts("setpoint_refused")), 20, what="the MAVLink refusal")
        reasons = [a["reason"] for a in ref]
        assert "not JSON" in reasons[0] and "exactly one" in reasons[1]
        assert "finite" in reasons[2] and "beyond the limit" in reasons[3]
        assert ref[-1]["source"] == "mavlink" and "heading type" in ref[-1]["reason"]
        assert obs.last_status()["setpoint"] is None

        z.put(key, json.dumps({"heading_deg": 30}))
        st = wait_for(lambda: (lambda s: s if s and s.get("setpoint") else None)(
            obs.last_status()), 20, what="the setpoint in the status")
        t_put = st["t"]
        assert st["setpoint"] == {"heading_deg": 30.0, "source": "zenoh"}
        assert isinstance(st["tracking_error_deg"], float)
        _wait_t(obs, t_put + 15.0, svc)
        # the last vehicle time seen before the MAVLink setpoint is sent: the heading is held on
        # 30 deg until then (the status that shows the new setpoint arrives later, and in lockstep
        # the vehicle may have flown seconds of the new turn by then)
        t_before_cmd = obs.last_status()["t"]

        gcs.change_heading(1, -20.0)
        assert gcs.ack() == mavlink2.MAV_RESULT_ACCEPTED
        st = wait_for(lambda: (lambda s: s if s and (s.get("setpoint") or {}).get(
            "source") == "mavlink" else None)(obs.last_status()), 20, what="MAVLink setpoint")
        t_cmd = st["t"]
        assert st["setpoint"]["heading_deg"] == pytest.approx(-20.0)
        _wait_t(obs, t_cmd + 16.0, svc)
        assert svc.stop(30.0) == 0              # SIGTERM: a clean stop
        sim.stop()                              # (its truth CSV complete)
        last = obs.last_status()
        assert abs(last["tracking_error_deg"]) < 1.0
    finally:
        gcs.close()
        z.close()
    assert not obs.get_alerts("fault_detected"), obs.get_alerts("fault_detected")
    t, psi = _truth(truth)
    assert t[-1] > t_cmd + 15.0
    w1 = (t >= t_put + 5.0) & (t <= t_before_cmd)
    w2 = t >= t_cmd + 8.0
    assert np.abs(psi[w1] - 30.0).max() <= 3.0, np.abs(psi[w1] - 30.0).max()
    assert np.abs(psi[w2] + 20.0).max() <= 3.0, np.abs(psi[w2] + 20.0).max()
    assert math.isfinite(psi[-1])
    assert "setpoint refused" in svc.log() and "setpoint from zenoh" in svc.log()


def test_mavlink_roll_setpoint_from_a_gcs_and_a_refusal_flood(stack):
    svc = stack.service("--lockstep", "--duration", f"{FLIGHT_CAP_S:g}")
    obs = stack.observe()
    truth = stack.tmp / "truth.csv"
    sim = stack.sim("--lockstep", "--duration", f"{FLIGHT_CAP_S + 1:g}", "--seed", "3",
                    "--no-noise", "--truth", str(truth))
    gcs = Gcs(stack.udp)
    try:
        _wait_t(obs, 2.0, svc)
        gcs.attitude(7, 20.0)
        st = wait_for(lambda: (lambda s: s if s and s.get("setpoint") else None)(
            obs.last_status()), 20, what="the roll setpoint in the status")
        t_cmd = st["t"]
        assert st["setpoint"] == {"roll_deg": pytest.approx(20.0), "source": "mavlink"}
        t0 = time.monotonic()
        for k in range(300):                       # a flood of bad ones, two reasons
            gcs.attitude(128, 20.0)                 # attitude ignored (rates only)
            gcs.attitude(7, 45.0)                   # beyond the 30 deg limit
            if k % FLOOD_WINDOW_PAIRS == FLOOD_WINDOW_PAIRS - 1:
                gcs.sync()      # at most 2 x FLOOD_WINDOW_PAIRS datagrams unread at a time
        flood_s = time.monotonic() - t0             # until the service read the last one

        def counted():
            by: dict = {}
            for a in obs.get_alerts("setpoint_refused"):
                by.setdefault(a["code"], []).append(a["count"])
            return by if all(sum(by.get(c, [])) >= 300 for c in ("attitude_ignored",
                                                                  "roll_limit")) else None
        by = wait_for(counted, 30, what="every refusal counted in the alerts")
        for code in ("attitude_ignored", "roll_limit"):
            assert sum(by[code]) == 300, by
            # one at once, then at most one per interval (1 s) while it lasts, and the rest
            assert len(by[code]) <= 2 + math.ceil(flood_s), (by, flood_s)
        for _ in range(5):                          # the GCS keeps streaming the good one
            gcs.attitude(7, 20.0)
        gcs.sync()
        _wait_t(obs, t_cmd + 16.0, svc)
        assert svc.stop(30.0) == 0                  # SIGTERM: a clean stop
        sim.stop()                                  # (its truth CSV complete)
        last = obs.last_status()
        assert last["setpoint"] == {"roll_deg": pytest.approx(20.0), "source": "mavlink"}
    finally:
        gcs.close()
    assert not obs.get_alerts("fault_detected"), obs.get_alerts("fault_detected")
    t, phi = _truth(truth, "phi")
    assert t[-1] > t_cmd + 15.0
    w = t >= t_cmd + 5.0
    assert np.abs(phi[w] - 20.0).max() <= 3.0, np.abs(phi[w] - 20.0).max()
    log = svc.log()
    assert "setpoint from mavlink" in log and "setpoint refused (mavlink)" in log
