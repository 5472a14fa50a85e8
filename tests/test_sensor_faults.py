"""Sensor faults and overlapping faults on the simulator's vehicle (issue 14, vehicle side).

The grammar (``SENSOR:KIND@T[:key=value]``, config/faults.py) and its one-line refusals; the
vehicle (sim_bridge.vehicle, sans-IO, real JSBSim for the Aerosonde) applying a sensor fault to
the *measurement* only: flown beside a twin without the sensor faults (same seed, same commands,
same noise draws), every true state is bit-for-bit the twin's and every reading differs from the
twin's by exactly the fault (bias: its magnitude; drift: rate times the time since onset; stuck:
the first faulty reading repeated). The truth CSV records the sensor faults per sample.
Overlapping faults on both surfaces and on sensors are all applied. Over real loopback UDP
(tests/test_sim_udp.py style) the same holds for the telemetry a ground station receives.
"""
from __future__ import annotations

import logging
import math

import numpy as np
import pytest

import config
from aerosonde.sensors import SensorFaults
from sim_bridge.recording import TruthWriter
from sim_bridge.sim import SimOptions, build_vehicle

from simtools import read_truth

RATE = 100.0
LIM = 0.35
MEAS = ("beta_rad", "p_rad_s", "r_rad_s", "phi_rad", "psi_rad")


@pytest.fixture(autouse=True)
def quiet():
    logging.getLogger("sim_bridge").setLevel(logging.ERROR)
    yield
    logging.getLogger("sim_bridge").setLevel(logging.NOTSET)


# ------------------------------------------------------------------------ grammar
def test_sensor_specs_parse_with_their_defaults():
    s = config.parse_fault_spec("p:bias@4.0:magnitude=0.05")
    assert (s.sensor, s.actuator, s.kind, s.onset_s, s.params) == (
        "p", "", "bias", 4.0, (("magnitude", 0.05),))
    assert s.is_sensor and s.target == "p" and s.sensor_index == 1
    assert config.parse_fault_spec("phi:drift@1").params == (
        ("rate", config.SENSOR_FAULT_DEFAULTS["drift"]["rate"]),)
    assert config.parse_fault_spec("psi:stuck@2.5").params == ()
    assert [config.parse_fault_spec(f"{n}:stuck@0").sensor_index for n in config.SENSORS] == [
        0, 1, 2, 3, 4]
    a = config.parse_fault_spec("aileron:stuck@1")       # a surface stuck is still a surface
    assert not a.is_sensor and a.actuator_index == 0 and a.target == "aileron"
    with pytest.raises(ValueError, match="sensor fault"):
        _ = s.actuator_index
    with pytest.raises(ValueError, match="surface fault"):
        _ = a.sensor_index


@pytest.mark.parametrize("spec, part", [
    ("q:bias@1", "target must be"),                 # not a lateral sensor
    ("p:abrupt@1", "kind of the sensor p"),          # a surface kind on a sensor
    ("aileron:bias@1", "kind of the actuator aileron"),
    ("p:bias", "missing onset"),
    ("p:bias@soon", "not a number"),
    ("p:bias@-1", ">= 0"),
    ("p:bias@1:rate=0.1", "bias takes keys ['magnitude']"),
    ("phi:drift@1:magnitude=0.1", "drift takes keys ['rate']"),
    ("r:stuck@1:magnitude=0.1", "stuck takes keys none"),
    ("beta:bias@1:magnitude=inf", "must be finite"),
    ("psi:drift@1:rate=x", "not a number"),
])
def test_bad_sensor_specs_are_refused_in_one_line(spec, part, capsys):
    with pytest.raises(ValueError) as ei:
        config.parse_fault_spec(spec)
    assert part in str(ei.value) and "\n" not in str(ei.value) and repr(spec) in str(ei.value)
    from sim_bridge.cli import main
    assert main(["--fault", spec, "--duration", "1"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ftc-sim: error: argument --fault:")
    assert part in lines[0]


def test_a_bad_sensor_spec_in_the_config_names_its_key():
    with pytest.raises(config.ConfigError) as ei:
        config.load(overrides={"sim": {"faults": ["p:bias@1", "phi:wobble@2"]}})
    msg = str(ei.value)
    assert "sim.faults[1]" in msg and "kind of the sensor phi" in msg and "\n" not in msg


# ------------------------------------------------------------------------ the shared model
def test_sensor_fault_model_bias_drift_stuck_and_replacement():
    sf = SensorFaults(2)
    y = np.array([[0.1, 0.2, 0.3, 0.4, 0.5], [1.0, 2.0, 3.0, 4.0, 5.0]])
    assert sf.apply(0.0, y) is y                                   # no fault: untouched
    sf.set_fault(1, 0, 1.0, 0.05, rows=[0])                        # bias on p of row 0
    sf.set_fault(3, 1, 1.0, 0.2)                                   # drift on phi, both rows
    sf.set_fault(2, 2, 1.5)                                        # stuck r, both rows
    np.testing.assert_array_equal(sf.apply(0.99, y), y)            # before onset
    out = sf.apply(2.0, y)
    assert out[0, 1] == pytest.approx(0.25) and out[1, 1] == 2.0
    np.testing.assert_allclose(out[:, 3], y[:, 3] + 0.2 * 1.0)
    np.testing.assert_array_equal(out[:, 2], y[:, 2])              # first stuck sample: itself
    out = sf.apply(2.5, y + 1.0)
    np.testing.assert_array_equal(out[:, 2], y[:, 2])              # then repeated
    sf.set_fault(2, 2, 3.0)                                        # stuck replacing stuck
    np.testing.assert_array_equal(sf.apply(3.5, y + 7.0)[:, 2], y[:, 2])
    sf.clear_fault(3)
    np.testing.assert_array_equal(sf.apply(4.0, y)[:, 3], y[:, 3])


# ------------------------------------------------------------------------ the vehicle
SENSOR_SPECS = ("p:bias@0.12:magnitude=0.05", "phi:drift@0.1:rate=0.2", "r:stuck@0.2",
                "beta:bias@0.3:magnitude=-0.01", "psi:drift@0.25:rate=-0.1")
SURFACE_SPECS = ("aileron:abrupt@0.05:magnitude=0.02", "rudder:abrupt@0.15:magnitude=0.03")


def fly(cfg, airframe, specs, tmp_path, name, steps=40, seed=3):
    """Lockstep flight with a fixed command sequence; returns (samples, truth columns, veh)."""
    faults = [config.parse_fault_spec(s) for s in specs]
    opts = SimOptions(rate_hz=RATE, lockstep=True, noise=True, seed=seed, faults=faults,
                      airframe=airframe)
    probe, _ = build_vehicle(cfg, opts)
    p = probe.plant
    truth = TruthWriter(str(tmp_path / name), p.state_names, p.disturbance_names)
    veh, _ = build_vehicle(cfg, opts, truth)
    out = [veh.start()]
    for k in range(steps):
        w = (0.3 * math.sin(0.2 * k), 0.1)
        assert veh.apply_command(w, veh.stamp_usec(veh.k), veh.t_s).answers
        out.append(veh.fly_period())
    veh.finish()
    truth.close()
    return out, read_truth(tmp_path / name), veh


@pytest.mark.parametrize("airframe", ["thesis", "aerosonde"])
def test_sensor_faults_change_the_readings_never_the_state(cfg, airframe, tmp_path):
    base, tb, _ = fly(cfg, airframe, SURFACE_SPECS, tmp_path, "a.csv")
    got, tf, veh = fly(cfg, airframe, SURFACE_SPECS + SENSOR_SPECS, tmp_path, "b.csv")
    # the true state, commands and deflections: bit for bit the twin's
    for col in tb:
        if not col.startswith("fault_") or col in ("fault_aileron", "fault_rudder"):
            np.testing.assert_array_equal(tf[col], tb[col], err_msg=col)
    assert set(tf["fault_aileron"][10:]) == {"abrupt"} and set(tf["fault_rudder"][20:]) == {
        "abrupt"}                                           # both surfaces faulted, overlapping
    t = np.array([s.t_s for s in got])
    y0 = np.array([[getattr(s.meas, f) for f in MEAS] for s in base])
    y1 = np.array([[getattr(s.meas, f) for f in MEAS] for s in got])
    d = y1 - y0
    assert np.all(d[t < 0.1 - 1e-9] == 0.0)
    on = t >= 0.12 - 1e-9
    np.testing.assert_allclose(d[on, 1], 0.05, atol=1e-15)
    assert np.all(d[~on, 1] == 0.0)
    on = t >= 0.1 - 1e-9
    np.testing.assert_allclose(d[on, 3], 0.2 * (t[on] - 0.1), atol=1e-15)
    on = t >= 0.2 - 1e-9
    assert np.all(y1[on, 2] == y0[np.argmax(on), 2]) and np.ptp(y0[on, 2]) > 0   # r frozen
    on = t >= 0.3 - 1e-9
    np.testing.assert_allclose(d[on, 0], -0.01, atol=1e-15)
    on = t >= 0.25 - 1e-9
    np.testing.assert_allclose(d[on, 4], -0.1 * (t[on] - 0.25), atol=1e-14)
    # the truth CSV's sensor columns: the faults in each sample's readings (row k = sample k)
    tt = tf["t"]
    for name, onset, kind in (("p", 0.12, "bias"), ("phi", 0.1, "drift"), ("r", 0.2, "stuck"),
                              ("beta", 0.3, "bias"), ("psi", 0.25, "drift")):
        col = tf[f"fault_{name}"]
        assert set(col[tt >= onset - 1e-9]) == {kind} and set(col[tt < onset - 1e-9]) == {""}
        assert set(tb[f"fault_{name}"]) == {""}
    assert veh.fault_onsets == 7
    texts = [n.text for n in veh.notices()]
    assert "t=0.120 p sensor bias magnitude=0.05" in texts
    assert "t=0.200 r sensor stuck" in texts


def test_a_later_sensor_fault_replaces_the_earlier_one(cfg, tmp_path):
    got, tf, veh = fly(cfg, "thesis", ("p:bias@0.1:magnitude=0.05", "p:drift@0.2:rate=1.0"),
                       tmp_path, "c.csv", steps=30)
    base, _, _ = fly(cfg, "thesis", (), tmp_path, "d.csv", steps=30)
    d = np.array([g.meas.p_rad_s - b.meas.p_rad_s for g, b in zip(got, base, strict=True)])
    t = np.array([g.t_s for g in got])
    np.testing.assert_allclose(d[(t > 0.1 - 1e-9) & (t < 0.2 - 1e-9)], 0.05, atol=1e-15)
    np.testing.assert_allclose(d[t > 0.2 - 1e-9], t[t > 0.2 - 1e-9] - 0.2, atol=1e-14)
    assert veh.fault_onsets == 2 and veh.fault_clears == 1
    assert list(tf["fault_p"][[9, 10, 19, 20]]) == ["", "bias", "bias", "drift"]


# ------------------------------------------------------------------------ over real UDP
@pytest.mark.e2e
def test_overlapping_surface_and_sensor_faults_over_udp(tmp_path):
    """``ftc-sim --lockstep`` over loopback UDP with an aileron bias at 3 s, a rudder bias at
    5 s and a roll-rate sensor bias at 4 s: both surfaces deflect by their bias from their
    onsets on (truth CSV), the telemetry's ``rollspeed`` is the true p plus 0.05 rad/s from
    4 s on, and the true state is the twin's flown without the sensor fault."""
    from simtools import MavClient
    from test_sim_udp import lockstep

    def run(extra, name):
        with MavClient() as c:
            tr, s, seen = lockstep(c, tmp_path, ["--no-noise", *extra], duration=6.0,
                                   policy=lambda t, a: (0.25, -0.125), name=name)
        att = {round(m.time_usec / 1e6, 4): a for m, a in seen.values()}
        return tr, s, att

    surf = ["--fault", "aileron:abrupt@3:magnitude=0.05",
            "--fault", "rudder:abrupt@5:magnitude=0.04"]
    tr, s, att = run(surf + ["--fault", "p:bias@4:magnitude=0.05"], "f.csv")
    tb, _, att_b = run(surf, "b.csv")
    t = tr["t"]
    np.testing.assert_allclose(tr["delta_aileron"], 0.25 * LIM + np.where(t >= 3, 0.05, 0.0),
                               atol=1e-12)
    np.testing.assert_allclose(tr["delta_rudder"], -0.125 * LIM + np.where(t >= 5, 0.04, 0.0),
                               atol=1e-12)
    assert set(tr["fault_aileron"][t >= 3]) == {"abrupt"}
    assert set(tr["fault_rudder"][t >= 5]) == {"abrupt"}
    assert set(tr["fault_p"][t >= 4]) == {"bias"} and set(tr["fault_p"][t < 4]) == {""}
    assert s["fault_onsets"] == 3
    for col in ("v", "p", "r", "phi", "psi"):                 # the state: the twin's
        np.testing.assert_array_equal(tr[col], tb[col], err_msg=col)
    ks = [k for k in range(len(t)) if round(t[k], 4) in att]
    assert len(ks) >= 590
    rs = np.array([att[round(t[k], 4)].rollspeed for k in ks])
    p_true = tr["p"][ks]
    bias = np.where(t[ks] >= 4 - 1e-9, 0.05, 0.0)
    np.testing.assert_allclose(rs, p_true + bias, atol=1e-6)   # float32 on the wire
    rb = np.array([att_b[round(t[k], 4)].rollspeed for k in ks])
    np.testing.assert_allclose(rb, p_true, atol=1e-6)


# ------------------------------------------------------------------------ MAV_CMD_INJECT_FAILURE
def answer(veh, n=1, w=(0.0, 0.0)):
    for _ in range(n):
        assert veh.apply_command(w, veh.stamp_usec(veh.k), veh.t_s).answers
        veh.fly_period()
    return veh.sample


def test_sensor_units_inject_bias_drift_stuck_and_clear(cfg):
    """GYRO (0) instance 1 = p, 3 = r, 0 both; ACCEL (1) phi; MAG (2) psi; AIRSPEED (8) beta;
    WRONG (4) bias param5, DRIFT (8) rate param5, STUCK (2), OK (0) clears. Each starts at the
    first sample measured after it arrived (lockstep: the next one)."""
    def pair():
        return [build_vehicle(cfg, SimOptions(rate_hz=RATE, lockstep=True, noise=True,
                                              seed=2))[0] for _ in range(2)]
    veh, twin = pair()
    veh.start()
    twin.start()
    nan = (math.nan,) * 3
    assert veh.inject(0, 4, 1, (0.05, 0, 0), veh.t_s).result == "ACCEPTED"     # p bias
    assert veh.inject(1, 8, 1, (0.5, 0, 0), veh.t_s).result == "ACCEPTED"      # phi drift
    assert veh.inject(2, 2, 0, nan, veh.t_s).result == "ACCEPTED"              # psi stuck
    assert veh.inject(8, 4, 1, nan, veh.t_s).result == "ACCEPTED"              # beta default
    s1, b1 = answer(veh, 1, (0.2, 0.1)), answer(twin, 1, (0.2, 0.1))
    assert s1.meas.p_rad_s == b1.meas.p_rad_s + 0.05
    assert s1.meas.phi_rad == b1.meas.phi_rad                     # drift: 0 at its onset
    assert s1.meas.beta_rad == b1.meas.beta_rad + config.SENSOR_FAULT_DEFAULTS["bias"][
        "magnitude"]
    s2, b2 = answer(veh, 10, (0.2, 0.1)), answer(twin, 10, (0.2, 0.1))
    assert s2.meas.phi_rad - b2.meas.phi_rad == pytest.approx(0.5 * 0.1, abs=1e-15)
    assert s2.meas.psi_rad == b1.meas.psi_rad != b2.meas.psi_rad  # frozen at its first sample
    assert veh.sens.active_kinds() == ("bias", "bias", "", "drift", "stuck")
    assert veh.inject(0, 4, 0, (0.01, 0, 0), veh.t_s).result == "ACCEPTED"     # p and r
    s3, b3 = answer(veh), answer(twin)
    assert (s3.meas.p_rad_s, s3.meas.r_rad_s) == (b3.meas.p_rad_s + 0.01, b3.meas.r_rad_s + 0.01)
    assert veh.inject(0, 0, 3, nan, veh.t_s).result == "ACCEPTED"              # OK: r clear
    assert veh.inject(2, 0, 1, nan, veh.t_s).result == "ACCEPTED"              # psi clear
    s4, b4 = answer(veh), answer(twin)
    assert s4.meas.r_rad_s == b4.meas.r_rad_s and s4.meas.psi_rad == b4.meas.psi_rad
    assert veh.sens.active_kinds() == ("bias", "bias", "", "drift", "")
    assert veh.plant.x.tolist() == twin.plant.x.tolist()          # the state: never touched
    texts = [n.text for n in veh.notices()]
    assert "t=0.010 p sensor bias magnitude=0.05" in texts
    assert any(x.endswith("psi sensor fault cleared") for x in texts)


@pytest.mark.parametrize("unit, ftype, inst, result", [
    (0, 1, 1, "UNSUPPORTED"),       # OFF is not a sensor fault here
    (0, 3, 1, "UNSUPPORTED"),       # GARBAGE
    (0, 7, 1, "UNSUPPORTED"),       # INTERMITTENT
    (0, 4, 2, "DENIED"),            # the gyro's y axis: q is not a lateral sensor
    (1, 4, 2, "DENIED"),            # one accelerometer reference
    (3, 4, 1, "UNSUPPORTED"),       # BARO
    (4, 4, 1, "UNSUPPORTED"),       # GPS
    (101, 4, 1, "UNSUPPORTED"),     # MOTOR
    (math.nan, 4, 1, "UNSUPPORTED"),
    (0, math.nan, 1, "UNSUPPORTED"),
    (0, 4, math.inf, "DENIED"),
    (0.5, 4, 1, "UNSUPPORTED"),
])
def test_unmapped_sensor_injections_are_refused(cfg, unit, ftype, inst, result):
    veh, _ = build_vehicle(cfg, SimOptions(rate_hz=RATE, lockstep=True, noise=False))
    veh.start()
    r = veh.inject(unit, ftype, inst, (0.1, 0, 0), 0.0)
    assert r.result == result and r.why
    answer(veh, 2)
    assert veh.sens.active_kinds() == ("",) * 5 and veh.fault_onsets == 0


def test_slow_servo_is_a_loss_of_effectiveness(cfg):
    """FAILURE_TYPE_SLOW (5) on a servo: loss of effectiveness, param5 the factor (default
    config.FAULT_DEFAULTS['loss']); outside [0, 1] DENIED."""
    veh, _ = build_vehicle(cfg, SimOptions(rate_hz=RATE, lockstep=True, noise=False))
    veh.start()
    assert veh.inject(102, 5, 1, (0.3, 0, 0), 0.0).result == "ACCEPTED"
    assert veh.inject(102, 5, 2, (math.nan,) * 3, 0.0).result == "ACCEPTED"
    assert veh.inject(102, 5, 1, (1.5, 0, 0), 0.0).result == "DENIED"
    assert veh.inject(102, 5, 1, (-0.1, 0, 0), 0.0).result == "DENIED"
    answer(veh, 2, (0.8, 0.4))
    assert veh.act.active_kinds() == ("loss", "loss")
    assert tuple(veh.act.delta) == pytest.approx((0.3 * 0.8 * LIM, 0.5 * 0.4 * LIM), abs=1e-15)


@pytest.mark.e2e
def test_sensor_and_loss_injection_over_udp(tmp_path):
    """MAV_CMD_INJECT_FAILURE over loopback UDP from a ground station (system 255): a gyro
    bias on p (unit GYRO 0, instance 1, WRONG 4, param5 0.05 rad/s), a stuck magnetometer
    (MAG 2, STUCK 2) and a loss of effectiveness on the aileron (servo 102, SLOW 5, param5 0.4)
    are ACCEPTED; an unmapped unit (BARO 3) and the gyro's y axis are refused. The telemetry a
    ground station receives carries the sensor faults from the sample after their arrival; the
    true state (truth CSV) is the twin's flown with the same loss but no sensor fault; the
    aileron flies at 0.4 of its command from the sample the loss arrived on."""
    from simtools import MavClient, mavlink
    from test_sim_udp import lockstep

    acks: list = []

    def run(sensor: bool, name: str):
        with MavClient() as c, MavClient(sysid=255, compid=190) as gcs:
            def hooks(cl, t):
                key = round(t, 4)
                msgs = []
                if key == 0.2:
                    msgs.append(gcs.inject(5, 1, 0.4))                   # aileron LoE
                if sensor and key == 0.3:
                    msgs += [gcs.inject(4, 1, 0.05, unit=0), gcs.inject(2, 1, unit=2),
                             gcs.inject(4, 1, 0.05, unit=3), gcs.inject(4, 2, 0.05, unit=0)]
                for m in msgs:             # loopback: queued before the answer
                    gcs.send_raw(m.pack(gcs.mav), cl.peer)
                    gcs.mav.seq = (gcs.mav.seq + 1) % 256
            tr, s, seen = lockstep(c, tmp_path, ["--no-noise"], duration=0.6,
                                   policy=lambda t, a: (0.5, 0.25), hooks=hooks, name=name)
            # the acks go to the telemetry peer, addressed to the ground station
            acks.extend((a.result, a.target_system) for a in c.received
                        if a.get_type() == "COMMAND_ACK")
        att = {round(m.time_usec / 1e6, 4): a for m, a in seen.values()}
        return tr, s, att

    tr, s, att = run(True, "f.csv")
    tb, sb, att_b = run(False, "b.csv")
    A, U, D = (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_UNSUPPORTED,
               mavlink.MAV_RESULT_DENIED)
    assert sorted(acks) == sorted([(A, 255)] * 4 + [(U, 255), (D, 255)])
    assert s["injections"] == {"ACCEPTED": 3, "UNSUPPORTED": 1, "DENIED": 1}
    t = tr["t"]
    np.testing.assert_allclose(tr["delta_aileron"], np.where(t >= 0.2 - 1e-9, 0.4, 1.0)
                               * 0.5 * LIM, atol=1e-12)
    assert set(tr["fault_aileron"][t >= 0.2 - 1e-9]) == {"loss"}
    for col in ("v", "p", "r", "phi", "psi", "delta_aileron", "delta_rudder"):
        np.testing.assert_array_equal(tr[col], tb[col], err_msg=col)
    # the sensor faults arrived while sample 0.30 was pending: from sample 0.31 on
    on = t >= 0.31 - 1e-9
    assert set(tr["fault_p"][on]) == {"bias"} and set(tr["fault_p"][~on]) == {""}
    assert set(tr["fault_psi"][on]) == {"stuck"} and set(tr["fault_r"]) == {""}
    ts = sorted(att)
    rs = np.array([att[k].rollspeed - att_b[k].rollspeed for k in ts])
    yaw = np.array([att[k].yaw for k in ts])
    tk = np.array(ts)
    np.testing.assert_allclose(rs[tk >= 0.31 - 1e-9], 0.05, atol=1e-6)
    assert np.all(rs[tk < 0.31 - 1e-9] == 0.0)
    assert np.all(yaw[tk >= 0.31 - 1e-9] == att_b[0.31].yaw)          # frozen magnetometer
    assert np.ptp([att_b[k].yaw for k in ts if k >= 0.31]) > 0         # the heading moved


# ------------------------------------------------------------------------ the offline evaluator
def test_fault_rows_hold_pairs_and_sensor_faults():
    from ftc_service.evaluation.scenario import FaultRows, fault_rows, parse_scenario
    pair = parse_scenario("aileron:abrupt@1:magnitude=0.1 + rudder:stuck@0.5")
    fr = fault_rows([None, config.parse_fault_spec("aileron:loss@2:factor=0.3"), pair,
                     parse_scenario("p:bias@0.7:magnitude=0.05"),
                     parse_scenario("phi:drift@0.3:rate=0.1 + aileron:abrupt@0.4")])
    # (the per-part fields are filled at construction)
    assert fr.sensor is not None and fr.surface_kind is not None and fr.sensor_kind is not None
    assert fr.surface_onset_s is not None and fr.surface_p is not None
    assert fr.sensor_p1 is not None
    # the first fault of each row: the earliest
    assert fr.actuator.tolist() == [-1, 0, 1, -1, -1] and fr.sensor.tolist() == [-1, -1, -1, 1, 3]
    assert fr.onset_s.tolist() == [np.inf, 2.0, 0.5, 0.7, 0.3]
    assert fr.surface_kind.tolist() == [[-1, -1], [5, -1], [0, 3], [-1, -1], [0, -1]]
    assert fr.surface_onset_s[2].tolist() == [1.0, 0.5] and fr.surface_p[2, 0, 0] == 0.1
    assert fr.sensor_kind[3].tolist() == [-1, 0, -1, -1, -1] and fr.sensor_p1[3, 1] == 0.05
    assert fr.sensor_kind[4, 3] == 1 and fr.sensor_p1[4, 3] == 0.1 and fr.has_sensor_faults
    # a sensor fault shows in the sample at its onset, a surface fault after it
    np.testing.assert_array_equal(fr.shows_after_s, [np.inf, 2.0, 0.5, 0.7 - 1e-6, 0.3 - 1e-6])
    sub = fr.rows(slice(2, 4))
    assert sub.surface_kind is not None and sub.sensor is not None
    assert sub.surface_kind.tolist() == [[0, 3], [-1, -1]] and sub.sensor.tolist() == [-1, 1]
    # six fields alone: the one fault per row they always meant
    old = FaultRows(*(getattr(fr, f)[:3] for f in ("actuator", "kind", "onset_s", "p1", "p2",
                                                    "p3")))
    assert old.surface_kind is not None
    assert old.surface_kind.tolist() == [[-1, -1], [5, -1], [-1, 3]] and not old.has_sensor_faults
    with pytest.raises(ValueError, match="two faults on the aileron"):
        fault_rows([parse_scenario("aileron:abrupt@1 + aileron:stuck@2")])
    with pytest.raises(ValueError, match="two faults on the p sensor"):
        fault_rows([parse_scenario("p:bias@1 + p:stuck@2")])
    with pytest.raises(ValueError, match="'x:bias@1'"):
        parse_scenario("p:bias@1 + x:bias@1")


class _Readings:
    """A run_batch monitor keeping the readings the core got and the true state."""

    def __init__(self):
        self.y, self.x = [], []

    def update(self, t, res, y, x):
        self.y.append(np.array(y))
        self.x.append(np.array(x))
        return np.zeros(y.shape[0], bool)


def test_the_evaluator_flies_sensor_faults_on_the_readings_and_both_faults_of_a_pair(d100):
    """run_batch (noise off): the core's readings are C x plus the sensor fault exactly, the
    state x the plant's; a pair row deflects both surfaces from their onsets; a pair batch
    flown in compiled stretches equals the period-by-period reference."""
    from ftc_service.evaluation.scenario import fault_rows, parse_scenario, run_batch
    scen = [None, "p:bias@0.2:magnitude=0.05", "phi:drift@0.2:rate=0.1", "r:stuck@0.2",
            "aileron:abrupt@0.2:magnitude=0.05 + rudder:abrupt@0.3:magnitude=0.05"]
    fr = fault_rows([None if s is None else parse_scenario(s) for s in scen])
    mon = _Readings()
    tr = run_batch(d100, fr, 0.6, noise=False, monitors=[mon], record=True)
    y, x = np.array(mon.y), np.array(mon.x)                      # (K, B, 5)
    C = np.asarray(d100.cfg.model.C, float)
    err = y - x @ C.T
    t = tr.t
    on = t >= 0.2 - 1e-9
    assert np.all(err[:, [0, 4]] == 0.0)                          # healthy rows: exact
    np.testing.assert_allclose(err[on, 1, 1], 0.05, atol=1e-15)
    np.testing.assert_allclose(err[on, 2, 3], 0.1 * (t[on] - 0.2), atol=1e-15)
    k0 = int(np.argmax(on))
    assert np.all(y[on, 3, 2] == y[k0, 3, 2])                     # the stuck reading
    assert np.all(err[~on] == 0.0)
    off = np.delete(err, [1, 2, 3], axis=2)                      # the other sensors untouched
    assert np.all(off[:, 1:4] == 0.0)
    f = tr.rec["delta"][:, 4] - tr.rec["u"][:, 4]                # the pair's surface faults
    np.testing.assert_allclose(f[:, 0], np.where(t >= 0.2 - 1e-9, 0.05, 0.0), atol=1e-12)
    np.testing.assert_allclose(f[:, 1], np.where(t >= 0.3 - 1e-9, 0.05, 0.0), atol=1e-12)
    # a gross sensor bias (100 sigma) is in the reading of the onset's sample: declared there,
    # not counted as a false alarm; with sensor naming on (the default) its alert, the
    # detection counted, waits for the sensor/surface decision (at most sensor_wait_s;
    # measured 20-40 ms here), and names the gyro
    big = run_batch(d100, fault_rows([parse_scenario("p:bias@0.5:magnitude=0.5")] * 3), 0.8,
                    seed=1)
    assert big.false_alarms.tolist() == [0] * 3
    wait = d100.cfg.isolation.sensor_wait_s if d100.cfg.isolation.sensors else 0.0
    assert np.all((big.first_detection_s >= 0.5 - 1e-9)
                  & (big.first_detection_s <= 0.5 + wait + 1e-9)), big.first_detection_s
    pair = scen[4]
    assert pair is not None
    pairs = fault_rows([parse_scenario(pair)] * 4)
    a = run_batch(d100, pairs, 1.0, seed=5)
    b = run_batch(d100, pairs, 1.0, seed=5, stretches=False)
    np.testing.assert_array_equal(a.first_detection_s, b.first_detection_s)
    np.testing.assert_allclose(a.ise_phi, b.ise_phi, rtol=1e-9, atol=1e-15)


def test_compound_campaign_rows_measure_the_detector(cfg):
    """The campaign's compound phase (quick scenarios, 100 Hz, 2 seeds), summarised: every
    scenario a row with its delays and isolation fractions; the 0.1 rad aileron step of the
    pair is declared and named within the window in every run."""
    import ftc_service.evaluation.campaign as cp
    from ftc_service.evaluation import compound
    grid = cp.Grid(**{**cp.QUICK.__dict__, "rates_hz": (100.0,), "runs": 2})
    n = len(grid.compound) * grid.runs
    parts = [compound.phase(cfg, 100.0, grid, 7, (0, 5)), compound.phase(cfg, 100.0, grid, 8,
                                                                         (5, n))]
    rows = compound.summarise(grid, 100.0, cp.merge(parts))
    assert [r["scenario"] for r in rows] == list(compound.QUICK_SCENARIOS)
    for r in rows:
        assert r["runs"] == 2 and 0.0 <= r["detected_frac"] <= 1.0
        assert r["kind"] == ("pair" if "+" in r["scenario"] else
                             "surface" if "rudder" in r["scenario"] else "sensor")
        if r["kind"] == "sensor":
            assert {"named_sensor_frac", "named_surface_frac"} <= set(r)
        else:                   # the isolation matrix: a surface fault never blamed on a sensor
            assert r["any_sensor_named_frac"] == 0.0, r
        med = r["delay_s"]["median"]
        # a surface fault shows one sample after its onset, a sensor fault in that sample
        assert med is None or med >= (0.0 if r["kind"] == "sensor" else 0.01 - 1e-9)
    pair = rows[1]
    assert pair["detected_frac"] == 1.0 and pair["first_named_right_frac"] == 1.0
    assert pair["pre_onset_alarms"] == 0 and "second_detected_frac" in pair
    import io
    buf = io.StringIO()
    compound.print_rows(rows, lambda *a: print(*a, file=buf))
    assert len(buf.getvalue().strip().splitlines()) == 2 + len(rows)


def test_compound_summary_counts_declarations_as_defined():
    """summarise on hand-made declaration logs (module docstring of .compound): delays from
    the first onset, a simultaneous pair named in either order, a sensor fault blamed on a
    surface counted as such, pre-onset alarms, the active-fault list."""
    import ftc_service.evaluation.campaign as cp
    from ftc_service.evaluation import compound
    grid = cp.Grid(**{**cp.QUICK.__dict__, "runs": 2, "window_s": 1.0,
                      "compound": ("aileron:abrupt@1:magnitude=0.1 + rudder:abrupt@1:magnitude=0.1",
                                   "p:bias@1:magnitude=0.05")})
    W = compound.MAX_DECLARATIONS
    t, a, s = np.full((4, W), np.nan), np.full((4, W), -2), np.full((4, W), -2)
    t[0, :2], a[0, :2], s[0, :2] = (1.05, 1.2), (1, 0), (-1, -1)     # rudder, then aileron
    t[1, :2], a[1, :2], s[1, :2] = (0.5, 1.0), (0, 0), (-1, -1)      # before a surface shows
    t[2, :1], a[2, :1], s[2, :1] = (1.1,), (-1,), (1,)               # p named: right
    t[3, :1], a[3, :1], s[3, :1] = (1.0,), (0,), (-1,)   # at the onset sample, on the aileron
    final = np.array([[1, 1, 0, 0, 0, 0, 0], [0] * 7, [0, 0, 0, 1, 0, 0, 0],
                      [1, 0, 0, 0, 0, 0, 0]])
    rows = compound.summarise(grid, 100.0, dict(decl_t=t, decl_act=a, decl_sen=s,
                                                final_faults=final))
    pair, sen = rows
    assert pair["kind"] == "pair" and pair["detected_frac"] == 0.5
    assert pair["delay_s"]["median"] == pytest.approx(0.05) and pair["pre_onset_alarms"] == 2
    assert pair["first_named_right_frac"] == 1.0 and pair["second_detected_frac"] == 0.5
    assert pair["second_delay_s"]["median"] == pytest.approx(0.2)
    assert pair["final_faults_right_frac"] == 0.5
    assert pair["any_sensor_named_frac"] == 0.0 and pair["any_surface_named_frac"] == 1.0
    assert sen["any_surface_named_frac"] == 0.5 and sen["any_sensor_named_frac"] == 0.5
    assert sen["kind"] == "sensor" and sen["detected_frac"] == 1.0
    assert sen["named_sensor_frac"] == 0.5 and sen["named_surface_frac"] == 0.5
    assert sen["delay_s"]["max"] == pytest.approx(0.1) and sen["pre_onset_alarms"] == 0
    assert sen["delay_s"]["median"] == pytest.approx(0.05)       # one of them 0: at the onset
    assert sen["final_faults_right_frac"] == 0.5


def test_real_time_sensor_injection_starts_at_the_next_sample(cfg):
    """In real time an injection arriving 3.5 ms into period 0 is in sample 1 (t = 10 ms, its
    onset), not in sample 0; a clock re-anchor moves a pending one with the other arrivals."""
    veh, _ = build_vehicle(cfg, SimOptions(rate_hz=RATE, lockstep=False, noise=False))
    twin, _ = build_vehicle(cfg, SimOptions(rate_hz=RATE, lockstep=False, noise=False))
    s0, b0 = veh.start(), twin.start()
    assert veh.inject(0, 4, 3, (0.02, 0, 0), 0.0035).result == "ACCEPTED"     # r bias
    for v in (veh, twin):
        v.apply_command((0.3, 0.2), 0, 0.0)
    s1, b1 = veh.fly_period(), twin.fly_period()
    assert s0.meas == b0.meas and s1.meas.r_rad_s == b1.meas.r_rad_s + 0.02
    assert veh.sens.faults[2] is not None and veh.sens.faults[2].onset == 0.01
    assert veh.inject(0, 0, 3, (math.nan,) * 3, 0.0305).result == "ACCEPTED"  # clear, pending
    veh.shift_pending(0.02)                     # now due at 10.5 ms: in sample 2, not 4
    s2, b2 = veh.fly_period(), twin.fly_period()
    assert s2.meas.r_rad_s == b2.meas.r_rad_s and veh.fault_clears == 1
    assert veh.sens.active_kinds() == ("",) * 5
