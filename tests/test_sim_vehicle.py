"""The simulator's vehicle side driven directly, without sockets or a clock (sim_bridge.vehicle).

Commands are held and stamped as over MAVLink, faults scheduled and injected, the failsafe
engages and releases, the applied command is what SERVO_OUTPUT_RAW reports; the same calls fly
the linear ``thesis`` plant and a JSBSim Aerosonde (real JSBSim). The MAVLink adapter is fed
datagrams built with the shared codec (no socket either).
"""
from __future__ import annotations

import logging
import math

import pytest

import config
from aerosonde.airframe import AirframeError, command_limits_rad, resolve
from sim_bridge.adapter import MavlinkAdapter
from sim_bridge.mav import Codec, mavlink
from sim_bridge.plants import JSBSimVehiclePlant
from sim_bridge.sim import SimOptions, build_vehicle
from sim_bridge.vehicle import CommandResult, InjectResult, TelemetrySample

RATE = 100.0
LIM = 0.35


@pytest.fixture(autouse=True)
def quiet():
    logging.getLogger("sim_bridge").setLevel(logging.ERROR)
    yield
    logging.getLogger("sim_bridge").setLevel(logging.NOTSET)


@pytest.fixture(scope="module")
def cfg():
    return config.load()


def thesis(cfg, lockstep=True, noise=False, faults=(), seed=0):
    veh, desc = build_vehicle(cfg, SimOptions(rate_hz=RATE, lockstep=lockstep, noise=noise,
                                              seed=seed, faults=faults))
    assert "thesis" in desc
    return veh


def fly_answering(veh, norms):
    """Answer each sample with the next normalised command (lockstep); returns the samples."""
    out = [veh.start()]
    for w in norms:
        r = veh.apply_command(w, veh.stamp_usec(veh.k), veh.t_s)
        assert r == CommandResult(True, "", True)
        out.append(veh.fly_period())
    return out


# ------------------------------------------------------------------------ commands
def test_lockstep_commands_must_answer_the_pending_sample(cfg):
    veh = thesis(cfg)
    s0 = veh.start()
    assert isinstance(s0, TelemetrySample) and s0.k == 0 and s0.time_usec == 0
    assert veh.apply_command((0.5, 0.0), 10_000, 0.0) == CommandResult(False, "future_stamp")
    assert veh.apply_command((math.nan, 0.0), 0, 0.0) == CommandResult(False, "bad_value")
    assert veh.apply_command((0.5, -2.0), 0, 0.0) == CommandResult(True, "", True)
    s1 = veh.fly_period()
    assert (s1.k, s1.time_usec) == (1, 10_000)
    assert s1.applied_rad == (0.5 * LIM, -LIM)            # clipped to [-1, 1] of the limit
    assert veh.apply_command((0.1, 0.1), 0, s1.t_s) == CommandResult(False, "stale")
    # an unstamped command (RC override) is taken but answers nothing; None keeps a surface
    assert veh.apply_command((None, 0.2), None, s1.t_s) == CommandResult(True, "", False)
    s2 = veh.fly_period()
    assert s2.applied_rad == (0.5 * LIM, 0.2 * LIM)
    with pytest.raises(dataclasses_frozen()):
        s2.k = 5                                            # records are frozen


def dataclasses_frozen():
    import dataclasses
    return dataclasses.FrozenInstanceError


def test_real_time_command_takes_effect_at_the_next_sub_step(cfg):
    """Arrival at 3.5 ms into period 0 (1 ms sub-steps): sub-steps 0-3 hold the old command,
    4-9 the new one, and the applied command reported is their mean."""
    veh = thesis(cfg, lockstep=False)
    veh.start()
    assert veh.apply_command((1.0, 0.0), 0, 0.0035).accepted
    s1 = veh.fly_period()
    assert s1.applied_rad == pytest.approx((0.6 * LIM, 0.0), abs=1e-15)
    assert veh.act.delta[0] == LIM
    # in real time a stamp older than the last one of its stream is stale
    assert veh.apply_command((0.0, 0.0), 20_000, 0.015).accepted
    assert veh.apply_command((0.0, 0.0), 10_000, 0.016) == CommandResult(False, "stale")
    assert veh.apply_command((0.0, 0.0), 10_000, 0.016, source="sact").accepted


def test_failsafe_engages_without_commands_and_releases(cfg):
    veh = thesis(cfg, lockstep=False)
    veh.start()
    veh.apply_command((0.4, 0.4), 0, 0.0)
    samples = [veh.fly_period() for _ in range(70)]          # 0.7 s, timeout 0.5 s
    fs = [s.failsafe for s in samples]
    k = fs.index(True)
    assert 50 <= k <= 51 and all(fs[k:])
    assert samples[-1].applied_rad == (0.0, 0.0)             # neutral
    n = veh.notices()
    assert [x.severity for x in n] == ["warning"] and "failsafe neutral" in n[0].text
    assert veh.failsafe_engaged == 1
    veh.apply_command((0.1, 0.0), 70_000, veh.t_s)
    s = veh.fly_period()
    assert not s.failsafe and s.applied_rad == (0.1 * LIM, 0.0)
    assert [x.text for x in veh.notices()] == ["t=0.700 failsafe released"]


# ------------------------------------------------------------------------ faults
def test_scheduled_and_injected_faults(cfg):
    spec = config.parse_fault_spec("aileron:abrupt@0.05:magnitude=0.1")
    veh = thesis(cfg, faults=[spec])
    fly_answering(veh, [(0.0, 0.0)] * 5)
    assert veh.act.delta[0] == 0.0 and veh.notices() == []
    fly_answering_more(veh, 1)
    assert veh.act.delta[0] == pytest.approx(0.1) and veh.fault_onsets == 1
    assert veh.notices()[0].text == "t=0.050 aileron abrupt magnitude=0.1"
    # MAV_CMD_INJECT_FAILURE: servo unit 102, STUCK (2) on instance 2 (rudder)
    assert veh.inject(102, 2, 2, (math.nan,) * 3, veh.t_s) == InjectResult("ACCEPTED")
    assert veh.inject(101, 2, 2, (), veh.t_s).result == "UNSUPPORTED"
    assert veh.inject(102, 3, 2, (), veh.t_s).result == "UNSUPPORTED"
    assert veh.inject(102, 2, 5, (), veh.t_s).result == "DENIED"
    assert veh.inject(102, 7, 1, (1.0, 0.1, 0.2), veh.t_s).result == "DENIED"  # width > period
    fly_answering_more(veh, 1, (0.0, 0.5))
    assert veh.act.active_kinds() == ("abrupt", "stuck")
    assert veh.act.delta[1] == 0.0                           # frozen where it was
    assert veh.inject(102, 0, 0, (), veh.t_s).result == "ACCEPTED"       # OK (0), all: clear
    fly_answering_more(veh, 1)
    assert veh.act.active_kinds() == ("", "") and veh.fault_clears == 2
    veh2, _ = build_vehicle(config.load(overrides={"sim": {"allow_fault_injection": False}}),
                            SimOptions(lockstep=True))
    assert veh2.inject(102, 2, 1, (), 0.0) == InjectResult("DENIED",
                                                           "sim.allow_fault_injection is false")


def fly_answering_more(veh, n, w=(0.0, 0.0)):
    for _ in range(n):
        assert veh.apply_command(w, veh.stamp_usec(veh.k), veh.t_s).answers
        veh.fly_period()


def test_thesis_vehicle_is_deterministic_for_a_seed(cfg):
    norms = [(0.3 * math.sin(0.1 * k), 0.2) for k in range(40)]
    a = fly_answering(thesis(cfg, noise=True, seed=4), norms)
    b = fly_answering(thesis(cfg, noise=True, seed=4), norms)
    c = fly_answering(thesis(cfg, noise=True, seed=5), norms)
    assert a == b and a != c
    assert a[10].meas.nav is None and a[10].meas.theta_rad == 0.0


# ------------------------------------------------------------------------ adapter
def test_adapter_accounts_every_message_without_a_socket(cfg):
    class Port:
        def __init__(self):
            self.sent, self.recorded = [], 0

        def send(self, d):
            self.sent.append(d)

        def record(self, p):
            self.recorded += 1

        def set_peer(self, addr):
            return False

    veh = thesis(cfg)
    port = Port()
    answered = []
    ad = MavlinkAdapter(veh, Codec(1, 1), 1, 1, port, lockstep=True,
                        on_answer=lambda: answered.append(veh.k))
    ad.send_sample(veh.start())
    rx = Codec(255, 0)
    msgs, bad = rx.decode_datagram(port.sent[0])
    assert [m.get_type() for m in msgs] == ["SERVO_OUTPUT_RAW", "ATTITUDE", "AOA_SSA"] and not bad
    svc = Codec(1, 191)
    hil = mavlink.MAVLink_hil_actuator_controls_message(0, [0.5] + [0.0] * 15, 0, 1)
    gcs_hil = mavlink.MAVLink_hil_actuator_controls_message(0, [0.5] + [0.0] * 15, 0, 1)
    other = mavlink.MAVLink_command_long_message(7, 1, 420, 0, 102, 4, 1, 0, 0.1, 0, 0)
    ad.on_datagram(svc.encode(hil) + rx.encode(gcs_hil) + rx.encode(other) + b"\x00junk",
                   ("127.0.0.1", 1), 0.0)
    st = ad.stats
    assert st.commands["hil"] == 1 and answered == [0]
    assert st.dropped.get("foreign_sysid") == 1 and st.dropped.get("not_for_us") == 1
    assert sum(st.dropped.values()) >= 3 and port.recorded == 3 + 3


# ------------------------------------------------------------------------ JSBSim airframes
@pytest.fixture(scope="module")
def aerosonde_vehicle(cfg):
    veh, desc = build_vehicle(cfg, SimOptions(rate_hz=RATE, lockstep=True, noise=False,
                                              airframe="aerosonde", seed=1))
    return veh, desc


def test_aerosonde_vehicle_flies_and_reports_a_real_aircraft(cfg, aerosonde_vehicle):
    veh, desc = aerosonde_vehicle
    assert "JSBSim" in desc and veh.N == 10                   # 1 kHz physics at 100 Hz
    assert veh.limits == (LIM, LIM)                           # config smaller than +/-30 deg
    s = fly_answering(veh, [(0.0, 0.0)] * 50)[-1]
    n = s.meas.nav
    assert n is not None
    assert 24.0 < n.airspeed_m_s < 26.0 and abs(n.alt_msl_m - 100.0) < 1.0
    assert 0.03 < s.meas.alpha_rad < 0.08 and abs(s.meas.theta_rad - s.meas.alpha_rad) < 0.01
    assert abs(n.lat_deg - 47.397742) < 0.01 and abs(n.lon_deg - 8.545594) < 0.01
    assert n.vn_m_s > 20 and (n.heading_deg < 5 or n.heading_deg > 355)
    # positive aileron rolls right (JSBSim/PX4 convention), through the same surfaces model
    phi0 = s.meas.phi_rad
    s = fly_answering(veh, [(0.3, 0.0)] * 30)[-1]
    assert s.meas.phi_rad > phi0 + 0.05 and s.meas.p_rad_s > 0
    assert s.applied_rad == (0.3 * LIM, 0.0)
    tr = veh.plant.truth_state()
    assert len(tr) == len(veh.plant.state_names) == 15
    names = veh.plant.state_names
    m = veh.plant.measure(veh.act.delta)                     # noise off: the aircraft's own
    assert (m.beta_rad, m.p_rad_s, m.r_rad_s, m.phi_rad, m.theta_rad) == tuple(
        tr[names.index(c)] for c in ("beta", "p", "r", "phi", "theta"))


def test_command_limits_come_from_the_aircraft_unless_the_config_is_smaller():
    assert command_limits_rad("thesis", (0.35, 0.3)) == (0.35, 0.3)
    lim = command_limits_rad("jsbsim:c172p", (0.35, 0.35))
    assert lim[0] < 0.262 and lim[1] < 0.2793                  # c172p travel from its trim
    assert command_limits_rad("jsbsim:c172p", (0.1, 0.1)) == (0.1, 0.1)


def test_an_airframe_that_does_not_trim_is_refused_in_one_line(tmp_path, cfg):
    f = tmp_path / "slow.toml"
    f.write_text(f'[airframe]\njsbsim = "{resolve("aerosonde").xml}"\nairspeed_m_s = 4.0\n')
    with pytest.raises(AirframeError) as ei:
        build_vehicle(cfg, SimOptions(airframe=str(f)))
    msg = str(ei.value)
    assert "\n" not in msg and "does not trim" in msg and "4 m/s" in msg


@pytest.mark.parametrize("argv, flag", [
    (["--airframe", "nope"], "--airframe"),
    (["--airframe", "jsbsim:no_such_plane"], "--airframe"),
    (["--turbulence", "moderate"], "--turbulence"),          # thesis is linear
    (["--airframe", "aerosonde", "--wind", "0"], "--wind"),
    (["--airframe", "aerosonde", "--wind", "nan,1"], "--wind"),
    (["--airframe", "aerosonde", "--turbulence", "gale"], "--turbulence"),
    (["--dispersion", "1.5"], "--dispersion"),
])
def test_cli_plant_flags_refused_in_one_line(argv, flag):
    from sim_bridge.cli import UsageError, parse_options
    with pytest.raises(UsageError) as ei:
        parse_options(argv)
    assert flag in str(ei.value) and "\n" not in str(ei.value)


def test_cli_plant_flags_reach_the_options():
    from sim_bridge.cli import parse_options
    _, o, _ = parse_options(["--airframe", "aerosonde", "--turbulence", "moderate", "--wind",
                             "0,5", "--dispersion", "0.1", "--seed", "3"])
    assert (o.airframe, o.turbulence, o.wind_ne_m_s, o.dispersion, o.seed) == (
        "aerosonde", "moderate", (0.0, 5.0), 0.1, 3)


def test_jsbsim_vehicle_is_deterministic_for_a_seed_in_turbulence(cfg):
    """Dryden turbulence, crosswind and sensor noise seeded by --seed: the same seed and the
    same commands give the same samples (lockstep runs repeat), another seed other gusts."""
    def flight(seed):
        veh, _ = build_vehicle(cfg, SimOptions(rate_hz=RATE, lockstep=True, airframe="aerosonde",
                                               turbulence="moderate", wind_ne_m_s=(0.0, 5.0),
                                               seed=seed))
        return fly_answering(veh, [(0.1 * math.sin(0.05 * k), 0.0) for k in range(60)])
    a, b, c = flight(3), flight(3), flight(4)
    assert a == b
    assert a[-1].meas.phi_rad != c[-1].meas.phi_rad


def test_c172p_flies_in_the_vehicle_untouched(cfg):
    """``jsbsim:c172p`` with no hand tuning: trimmed at its own cruise, held by the designed
    autopilot, commands normalised over its own (smaller) surface travel."""
    veh, desc = build_vehicle(cfg, SimOptions(rate_hz=RATE, lockstep=True, noise=False,
                                              airframe="jsbsim:c172p", seed=1))
    assert isinstance(veh.plant, JSBSimVehiclePlant)
    tp = veh.plant.jp.trim
    assert veh.limits == command_limits_rad("jsbsim:c172p", cfg.actuators.limit_rad)
    assert veh.limits[0] < LIM and veh.limits[1] < LIM and "c172p" in desc
    s = fly_answering(veh, [(0.0, 0.0)] * 300)[-1]
    n = s.meas.nav
    assert abs(n.airspeed_m_s - tp.airspeed_m_s) < 0.05 * tp.airspeed_m_s
    assert abs(n.alt_msl_m - tp.altitude_m) < 5.0 and abs(s.meas.phi_rad) < 0.2
