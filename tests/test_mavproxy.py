"""A stock ground station, MAVProxy itself (``mavproxy.py`` from the test extra), with the real
``ftc-sim`` and ``ftc-service`` processes over loopback UDP (issue 9 part 2, INTERFACES.md
MAVLink: ground stations are other systems).

MAVProxy runs as a child with its prompt on a pipe (stdin; it reads prompt lines from a
non-terminal stdin when neither ``--daemon`` nor ``--non-interactive`` is given), its default
modules and system id 255, its logs and state in the test's tmp dir (``--state-basedir``, HOME,
cwd), no display (DISPLAY removed; no console or map module). Closing its stdin ends it; it is
terminated, then killed, if it does not. Every process a test starts is stopped, every wait is
bounded in time, and the flights through MAVProxy are in lockstep, so their outcome does not
depend on how loaded the machine is.

* MAVProxy routes between them (``--master udpin:`` for the simulator, ``--out udpout:`` to the
  service): the service flies the simulator through it (in lockstep the simulator advances only
  on the service's commands, which reach it only through MAVProxy), and a fault injected at the
  MAVProxy prompt (``long MAV_CMD_INJECT_FAILURE 102 4 1 0 0.15``) is detected and isolated.
* ``rc 1 1900`` at the prompt (RC_CHANNELS_OVERRIDE from system 255) moves the aileron, and the
  SERVO_OUTPUT_RAW that MAVProxy records shows it.
* With MAVLink signing on at both ends, MAVProxy without the key still routes the signed flight
  (it forwards frames unchanged), but its own unsigned RC override and injection are refused
  (``unsigned``), counted exactly.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import harness.stack
from harness import Proc, free_udp_port, processes, py, wait_for

from fuzztools import write_key
from nettools import ZenohObserver
from simtools import mavlink, read_truth

pytestmark = pytest.mark.e2e      # processes, sockets, Zenoh (tests/conftest.py)

MAVPROXY = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")
LIMIT = 0.35
INJECT = "long MAV_CMD_INJECT_FAILURE 102 4 1 0 0.15"      # WRONG (4) on the aileron: 0.15 rad


class MavProxy:
    """``mavproxy.py`` as a child process with its prompt on a pipe."""

    def __init__(self, tmp: Path, master: str, outs: tuple[str, ...] = (), name: str = "mavproxy"):
        assert Path(MAVPROXY).exists(), \
            f"{MAVPROXY} not found: MAVProxy is in the test extra (bash scripts/setup.sh)"
        self.dir = tmp / name
        self.dir.mkdir()
        self.state = self.dir / "state"
        self.log_path = self.dir / "mavproxy.log"
        env = dict(os.environ, HOME=str(self.dir), PYTHONUNBUFFERED="1")
        env.pop("DISPLAY", None)
        args = [sys.executable, MAVPROXY, "--master", master, "--state-basedir", str(self.state)]
        for o in outs:
            args += ["--out", o]
        self._fh = open(self.log_path, "wb")
        self.p = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=self._fh,
                                  stderr=subprocess.STDOUT, cwd=self.dir, env=env,
                                  start_new_session=True)

    def log(self) -> str:
        self._fh.flush()
        return self.log_path.read_text(errors="replace")

    def command(self, line: str) -> None:
        """Type one line at MAVProxy's prompt."""
        assert self.p.poll() is None, f"MAVProxy exited:\n{self.log()[-2000:]}"
        assert self.p.stdin is not None                   # started with stdin=PIPE
        self.p.stdin.write(line.encode() + b"\n")
        self.p.stdin.flush()

    def wait_output(self, text: str, timeout: float) -> None:
        wait_for(lambda: text in self.log(), timeout, interval=0.05,
                 what=f"MAVProxy to print {text!r}")

    def tlog(self) -> list:
        """Every message of MAVProxy's own tlog (what it received from and sent to the vehicle)."""
        from pymavlink import mavutil
        conn = mavutil.mavlink_connection(str(self.state / "mav.tlog"), dialect="ardupilotmega")
        out = []
        try:
            for _ in range(1_000_000):
                m = conn.recv_match()
                if m is None:
                    break
                out.append(m)
        finally:
            conn.close()
        return out

    def stop(self, timeout: float = 10.0) -> int | None:
        """Close its stdin (MAVProxy exits at end of input), then terminate, then kill."""
        try:
            if self.p.poll() is None:
                try:
                    if self.p.stdin is not None:
                        self.p.stdin.close()
                except OSError:
                    pass
                try:
                    self.p.wait(timeout=timeout)
                except subprocess.TimeoutExpired:
                    self.p.terminate()
                    try:
                        self.p.wait(timeout=5)
                    except subprocess.TimeoutExpired:
                        self.p.kill()
                        self.p.wait(timeout=5)
            return self.p.returncode
        finally:
            self._fh.close()


class Stack(harness.stack.Stack):
    """The service (udpin), MAVProxy (master udpin, out to the service) and the simulator
    (udpout to MAVProxy), with free loopback ports; started in that order."""

    def __init__(self, tmp: Path, procs: list):
        super().__init__(tmp, procs)
        self.mp_port = free_udp_port()

    def mavproxy(self, route: bool = True) -> MavProxy:
        outs = (f"udpout:127.0.0.1:{self.udp}",) if route else ()
        mp = MavProxy(self.tmp, f"udpin:127.0.0.1:{self.mp_port}", outs)
        self.procs.append(mp)
        return mp

    def sim(self, *extra: str, name: str = "sim") -> Proc:
        return self._start(py("-m", "sim_bridge", "--mavlink", f"udpout:127.0.0.1:{self.mp_port}",
                              "--truth", str(self.tmp / "truth.csv"),
                              "--summary-json", str(self.tmp / "sim.json"), *extra), name)

    def sim_summary(self) -> dict:
        return json.loads((self.tmp / "sim.json").read_text())


def _fly_until(obs: ZenohObserver, t_s: float, timeout: float) -> None:
    wait_for(lambda: (obs.last_status() or {}).get("t", 0) > t_s, timeout, interval=0.05,
             what=f"{t_s:g} s of flight")


def _accounted(s: dict) -> int:
    """Messages the simulator accounted for: each is in exactly one of these."""
    return (sum(s["commands"].values()) + sum(s["dropped"].values()) + sum(s["ignored"].values())
            + sum(s["injections"].values()) + s["heartbeats_in"])


def test_mavproxy_routes_the_flight_and_a_fault_injected_at_its_prompt_is_isolated(tmp_path):
    with processes() as procs:
        st = Stack(tmp_path, procs)
        try:
            svc = st.service("--lockstep", "--duration", "60")
            obs = st.observe()
            mp = st.mavproxy()
            sim = st.sim("--lockstep", "--duration", "61", "--seed", "5")
            mp.wait_output("Detected vehicle 1:1", 30)
            # lockstep: the simulator advances only on the service's commands, and they reach
            # it only through MAVProxy (the service's peer is MAVProxy's --out socket)
            _fly_until(obs, 2.0, 90)
            assert not obs.get_alerts(), obs.get_alerts()
            mp.command(INJECT)
            mp.wait_output("Got COMMAND_ACK: INJECT_FAILURE: ACCEPTED", 30)
            det, _ = obs.wait_alert("fault_detected", 60)
            sw, _ = obs.wait_alert("controller_switched", 60)
            t_det = det["t"]
            _fly_until(obs, t_det + 1.0, 60)            # a second of flight on the new controller
            status = obs.last_status()
            assert status is not None
            assert svc.poll() is None and sim.poll() is None
            svc.stop()
            sim.stop()                  # in lockstep the simulator waits for the next command
            mp.stop()
            s = st.sim_summary()
            alerts = obs.get_alerts()
        finally:
            st.close()
    tr = read_truth(tmp_path / "truth.csv")
    onset = float(tr["t"][np.flatnonzero(tr["fault_aileron"] == "abrupt")[0]])
    on = tr["t"] >= onset
    np.testing.assert_allclose(tr["delta_aileron"][on] - tr["cmd_aileron"][on], 0.15, atol=1e-9)
    # detected within a few samples of the onset (vehicle time), named the aileron, switched
    assert [a["event"] for a in alerts][:1] == ["fault_detected"], alerts
    assert det["actuator"] == "aileron" and det["channels"], det
    assert 0 < t_det - onset <= 0.05, (onset, det)
    assert sw["from"] == "nominal" and sw["to"].startswith("aileron"), sw
    assert not [a for a in alerts if a["event"] in ("link_lost", "fault_cleared")], alerts
    assert status["fault"]["actuator"] == "aileron"
    # the simulator: every command came through MAVProxy, its injection was taken from 255
    assert s["commands"]["hil"] >= round(t_det * 100) and s["injections"] == {"ACCEPTED": 1}
    assert set(s["dropped"]) <= {"not_for_us"}, s["dropped"]
    assert _accounted(s) == s["rx_datagrams"]


def test_rc_override_from_mavproxy_default_id_moves_the_aileron(tmp_path):
    """``rc 1 1900`` from MAVProxy (system 255, no --source-system): 0.8 of the 0.35 rad limit
    on the aileron, the rudder (chan4 0: not overridden) untouched. Real time, MAVProxy alone;
    a 5 s command timeout so a stalled MAVProxy on a loaded machine cannot trip the failsafe."""
    cfg = tmp_path / "sim.toml"
    cfg.write_text("[sim]\ncommand_timeout_s = 5.0\n")
    with processes() as procs:
        st = Stack(tmp_path, procs)
        mp = st.mavproxy(route=False)
        sim = st.sim("--config", str(cfg), "--duration", "120", "--no-noise")
        mp.wait_output("Detected vehicle 1:1", 30)
        mp.command("rc 1 1900")
        # until MAVProxy has recorded half a second of the override applied (its tlog is
        # written as it runs), then stop the simulator (it writes its files on SIGTERM)
        wait_for(lambda: sum(getattr(m, "servo1_raw", 0) == 1900 for m in mp.tlog()) >= 50,
                 60, interval=0.5, what="SERVO_OUTPUT_RAW servo1 1900 in MAVProxy's tlog")
        assert sim.poll() is None
        assert sim.stop() == 0, sim.log()[-3000:]
        mp.stop()
        s = st.sim_summary()
        sent = [m for m in mp.tlog() if m.get_type() == "RC_CHANNELS_OVERRIDE"]
        shown = [m.servo1_raw for m in mp.tlog() if m.get_type() == "SERVO_OUTPUT_RAW"]
    tr = read_truth(tmp_path / "truth.csv")
    assert sent and {(m.get_srcSystem(), m.chan1_raw, m.chan4_raw, m.target_system)
                     for m in sent} == {(255, 1900, 0, 1)}
    assert s["commands"]["rc"] >= 1 and not s["dropped"], s
    moved = np.flatnonzero(tr["delta_aileron"] != 0.0)
    assert moved.size, "the aileron never moved"
    first = moved[0]
    np.testing.assert_allclose(tr["delta_aileron"][first + 1:], 0.8 * LIMIT, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tr["cmd_aileron"][first + 1:], 0.8 * LIMIT, rtol=0, atol=1e-12)
    assert np.all(tr["delta_rudder"] == 0.0) and not np.any(tr["failsafe"])
    # and the ground station sees it: SERVO_OUTPUT_RAW servo1 1900 us once the override holds
    assert shown[-1] == 1900 and set(shown) >= {1500, 1900}
    assert _accounted(s) == s["rx_datagrams"]


def test_signed_link_through_mavproxy_refuses_its_unsigned_traffic(tmp_path):
    """Signing on at the simulator and the service (one key); MAVProxy has none. It forwards
    their signed frames unchanged, so the service still flies; its own messages -- HEARTBEAT,
    the RC override, the injection, its requests -- are unsigned and refused, each counted as
    ``unsigned``: the simulator accounts for every datagram and no other drop occurs."""
    key = write_key(tmp_path / "link.key")
    cfg = tmp_path / "signed.toml"
    cfg.write_text(f'[mavlink]\nsigning_key_file = "{key}"\n')
    with processes() as procs:
        st = Stack(tmp_path, procs)
        try:
            svc = st.service("--config", str(cfg), "--lockstep", "--duration", "60")
            obs = st.observe()
            mp = st.mavproxy()
            sim = st.sim("--config", str(cfg), "--lockstep", "--duration", "61")
            mp.wait_output("Detected vehicle 1:1", 30)
            _fly_until(obs, 1.0, 90)
            mp.command(INJECT)
            mp.command("rc 1 1900")
            # MAVProxy has sent the injection and 10 overrides (10 Hz; its tlog records what
            # it sends) ...
            wait_for(lambda: sum(m.get_type() == "RC_CHANNELS_OVERRIDE" for m in mp.tlog()) >= 10,
                     60, interval=0.2, what="10 RC overrides sent by MAVProxy")
            # ... and the simulator has taken later commands from the same MAVProxy socket
            # (one FIFO path), so it has received all of them
            now = obs.last_status()
            assert now is not None
            t_end = now["t"] + 0.5                # vehicle time (lockstep: simulated)
            _fly_until(obs, t_end, 60)
            assert svc.poll() is None and sim.poll() is None
            svc.stop()
            sim.stop()
            mp.stop()
            s = st.sim_summary()
            alerts = obs.get_alerts()
            sent = [m for m in mp.tlog() if m.get_srcSystem() == 255]
        finally:
            st.close()
    tr = read_truth(tmp_path / "truth.csv")
    types = {m.get_type() for m in sent}
    assert {"HEARTBEAT", "RC_CHANNELS_OVERRIDE", "COMMAND_LONG"} <= types, types
    assert not alerts, alerts
    assert not any(tr["fault_aileron"]) and s["injections"] == {} and s["commands"]["rc"] == 0
    # the signed flight went on through it, past the overrides and the injection: in lockstep
    # every sample but the one the stopped service left is answered (counted in simulated
    # time: how many samples a wall-clock wait holds depends on the machine's load)
    assert s["samples_sent"] > t_end * 100, (s["samples_sent"], t_end)
    assert s["commands"]["hil"] >= s["samples_sent"] - 2, (s["commands"], s["samples_sent"])
    print(f"\nsigned through MAVProxy: {s['commands']['hil']} commands for {s['samples_sent']} "
          f"samples (to t = {t_end:.2f} s); unsigned refused {s['dropped']['unsigned']}")
    assert set(s["dropped"]) == {"unsigned"}, s["dropped"]
    assert s["dropped"]["unsigned"] >= 10 + 1           # the 10 overrides and the injection
    assert _accounted(s) == s["rx_datagrams"]


def test_mavproxy_sees_a_flying_jsbsim_aerosonde(tmp_path):
    """``ftc-sim --airframe aerosonde --turbulence moderate --wind 0,5`` (real time, no service:
    the lateral failsafe holds the surfaces neutral, the aircraft's own autopilot holds airspeed
    and altitude): MAVProxy detects the vehicle and records, in its own tlog, HEARTBEATs of a
    fixed wing, ATTITUDE with pitch, VFR_HUD and GLOBAL_POSITION_INT with the values of a
    trimmed Aerosonde at 25 m/s, 100 m, near the fixed home (PX4 SITL's, 47.397742 N 8.545594 E),
    heading north, drifting east in the 5 m/s crosswind."""
    with processes() as procs:
        st = Stack(tmp_path, procs)
        mp = st.mavproxy(route=False)
        sim = st.sim("--airframe", "aerosonde", "--turbulence", "moderate", "--wind", "0,5",
                     "--seed", "2", "--duration", "120")
        mp.wait_output("Detected vehicle 1:1", 60)
        wait_for(lambda: sum(m.get_type() == "GLOBAL_POSITION_INT" for m in mp.tlog()) >= 30,
                 90, interval=0.5, what="30 GLOBAL_POSITION_INT in MAVProxy's tlog")
        assert sim.poll() is None
        assert sim.stop() == 0, sim.log()[-3000:]
        mp.stop()
        msgs = [m for m in mp.tlog() if m.get_srcSystem() == 1]
    by: dict[str, list] = {}
    for m in msgs:
        by.setdefault(m.get_type(), []).append(m)
    hb = by["HEARTBEAT"]
    assert {(m.type, m.autopilot) for m in hb} == {(mavlink.MAV_TYPE_FIXED_WING,
                                                   mavlink.MAV_AUTOPILOT_GENERIC)}
    hud, pos, att, ssa = by["VFR_HUD"], by["GLOBAL_POSITION_INT"], by["ATTITUDE"], by["AOA_SSA"]
    assert len(att) >= 10 * len(pos) - 20                    # attitude 100 Hz, position 10 Hz
    for h in hud:
        assert 20.0 < h.airspeed < 30.0 and 15.0 < h.groundspeed < 35.0, h
        assert 80.0 < h.alt < 120.0 and abs(h.climb) < 5.0 and 0 < h.throttle <= 100, h
        assert h.heading < 60 or h.heading > 300, h
    lat0, lon0 = 47.397742, 8.545594
    for p in pos:
        assert abs(p.lat / 1e7 - lat0) < 0.05 and abs(p.lon / 1e7 - lon0) < 0.05, p
        assert 80_000 < p.alt < 120_000 and 80_000 < p.relative_alt < 120_000, p
        assert 15.0 < math.hypot(p.vx, p.vy) / 100.0 < 35.0 and abs(p.vz) < 500, p
    # it moved: north at about the airspeed, and the crosswind carried it east
    first, last = pos[0], pos[-1]
    dt = (last.time_boot_ms - first.time_boot_ms) / 1000.0
    dn = (last.lat - first.lat) / 1e7 * math.pi / 180 * 6378137.0
    assert dt > 2.5 and 15.0 < dn / dt < 32.0, (dt, dn)
    assert last.lon > first.lon
    assert max(abs(m.pitch) for m in att) > 0.0 and max(abs(m.AOA) for m in ssa) > 1.0
    assert all(abs(m.roll) < 1.0 for m in att)                # wings held near level
