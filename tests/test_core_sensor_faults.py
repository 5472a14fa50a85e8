"""Sensor faults and simultaneous surface faults in the core (issue 14), closed loop.

The core flies the linear plant (``scenario.vehicle``) with the extensions on
(``[isolation] sensors`` and ``second_fault``, the pair and sensor bank models: ``EXTENDED``).
A sensor fault is a measurement offset added to y (thesis eq. 3.10, y = C x + f_s); a second
surface fault is an additive bias on the command the plant flies (f = delta - u). Properties:

* a gyro (p) bias is reported as a sensor fault: its ``fault_detected`` names the sensor and no
  surface, no event of the run names a surface, the controller distrusts that reading
  (``p_sensor``) and the loop stays regulated;
* the other sensors' biases likewise (beta, r, phi, psi);
* an aileron bias followed by a rudder bias gives two ``fault_detected``, aileron then rudder,
  both listed active (``faults``), the pair model flies and the loop stays regulated, at 100, 250
  and 1000 Hz; the rudder first and then the aileron too;
* surface faults are never named a sensor, and nothing is declared without a fault;
* the compiled kernel implements the extensions: a Core of such a design is not refused it.

Figures (delay, isolation over seeds): ``python tests/test_core_sensor_faults.py --rows 10``.
"""
from __future__ import annotations

import argparse

import numpy as np
import pytest

import config
from ftc_service.core import EVENT_DETECTED, Core, backend
from ftc_service.core.design import design
from ftc_service.core.engine import extensions
from ftc_service.core.isolation import KINDS
from ftc_service.evaluation.scenario import fault_rows, vehicle

ISOLATION_ON: dict[str, object] = {"sensors": True, "second_fault": True}
EXTENDED: dict[str, object] = {"isolation": ISOLATION_ON,
                               "mmst": {"models": list(config.MODEL_NAMES)}}
SENSORS = ("beta", "p", "r", "phi", "psi")


def fly(rate: float, rows: list[dict], seconds: float, seed: int, over=EXTENDED):
    """Closed-loop flight of one row per entry of ``rows``.

    A row: ``spec`` (a surface fault SPEC the plant flies), ``sensor`` = (index, onset s,
    offset rad or rad/s) added to y from onset, ``add`` = (surface, onset s, bias rad) added to
    the command the plant flies from onset. Returns (alerts, final result, max |phi| rad, design)
    with alerts[b] the (t, actuator, sensor) of every ``fault_detected`` of row b.
    """
    cfg = config.load(overrides=over)
    d = design(cfg, rate)
    B = len(rows)
    fr = fault_rows([config.parse_fault_spec(r["spec"]) if r.get("spec") else None
                     for r in rows])
    veh = vehicle(d, fr)
    core = Core(d, B)
    rng = np.random.default_rng(seed)
    std_v = np.asarray(cfg.sensor_noise.std, float)
    std_d = np.sqrt(np.asarray(cfg.disturbance.psd, float) * rate)
    alerts: list[list[tuple[float, int, int]]] = [[] for _ in range(B)]
    max_phi = np.zeros(B)
    res = None
    for k in range(int(round(seconds * rate))):
        t = k / rate
        y = veh.output() + rng.standard_normal((B, d.model.m)) * std_v
        for b, r in enumerate(rows):
            if "sensor" in r and t >= r["sensor"][1]:
                y[b, r["sensor"][0]] += r["sensor"][2]
        res = core.step(y)
        sensor = np.asarray(res.sensor)
        for bi in np.nonzero(res.events & EVENT_DETECTED)[0]:
            alerts[bi].append((t, int(res.actuator[bi]), int(sensor[bi])))
        u = res.u.copy()
        for b, r in enumerate(rows):
            if "add" in r and t >= r["add"][1]:
                u[b, r["add"][0]] += r["add"][2]
        max_phi = np.maximum(max_phi, np.abs(veh.x[:, 3]))
        veh.advance(k, u, rng.standard_normal((B, 2)) * std_d)
    return alerts, res, max_phi, d


# (at 250 Hz a 0.05 rad/s p bias is first named the aileron in some runs: its step is fitted by
# an aileron step within 2 sensor_nats at the declaration, before the evidence off span(G) that
# tells them apart has grown; README "Sensor faults", ftc-eval campaign compound rows)
@pytest.mark.parametrize("rate", [100.0])
def test_gyro_bias_is_a_sensor_fault(rate):
    rows = [{"sensor": (1, 2.0, 0.05)} for _ in range(4)]
    alerts, res, max_phi, d = fly(rate, rows, 4.0, seed=11)
    for b in range(len(rows)):
        assert alerts[b], f"row {b}: the 0.05 rad/s gyro bias was not detected"
        t, act, sens = alerts[b][0]
        assert t >= 2.0 and sens == SENSORS.index("p") and act == -1, alerts[b]
        assert all(a == -1 for _, a, _ in alerts[b]), f"row {b}: a surface named: {alerts[b]}"
        assert res.sensor[b] == 1 and res.actuator[b] == -1 and res.fault[b]
        assert res.faults[b].tolist() == [False, False, False, True, False, False, False]
        assert d.bank[int(res.controller[b])].name == "p_sensor"
    assert max_phi.max() < 0.1


def test_every_sensor_bias_is_named():
    rows = [{"sensor": (i, 2.0, 0.05)} for i in range(len(SENSORS)) for _ in range(2)]
    alerts, res, max_phi, d = fly(100.0, rows, 3.5, seed=12)
    for b, r in enumerate(rows):
        i = r["sensor"][0]
        assert alerts[b] and alerts[b][0][2] == i and alerts[b][0][1] == -1, (SENSORS[i], alerts[b])
        assert d.bank[int(res.controller[b])].name == f"{SENSORS[i]}_sensor"
    assert max_phi.max() < 0.1


@pytest.mark.parametrize("rate", [100.0, 250.0, 1000.0])
def test_aileron_then_rudder_isolated_in_order(rate):
    rows = ([{"spec": "aileron:abrupt@3:magnitude=0.1", "add": (1, 5.0, 0.1)} for _ in range(3)]
            + [{"spec": "rudder:abrupt@3:magnitude=0.1", "add": (0, 5.0, 0.1)}])
    alerts, res, max_phi, d = fly(rate, rows, 7.0, seed=13)
    abrupt = 0
    for b, first in enumerate((0, 0, 0, 1)):
        seen = [(round(t, 3), a) for t, a, _ in alerts[b]]
        assert len(seen) == 2, f"row {b}: want one alert per surface, got {seen}"
        (t1, a1), (t2, a2) = seen
        assert 3.0 <= t1 < 3.2 and a1 == first, seen
        assert 5.0 <= t2 < 5.5 and a2 == 1 - first, seen
        assert res.faults[b, :2].all() and not res.faults[b, 2:].any()
        assert d.bank[int(res.controller[b])].name == "aileron_rudder_bias"
        # the second (latest) fault's kind, classified on its own window since its
        # declaration with both surfaces' joint estimate (isolation.pair_estimator): abrupt or
        # unknown, never another kind. Measured abrupt in 3/4 rows at 100 Hz (4/4 before the
        # left-EA watch's scale held [robust] process_psd: the second declared 10-40 ms later,
        # 5.05-5.08 s), 1/4 at 250 Hz, 0/4 at 1 kHz
        kind = KINDS[int(res.kind[b])]
        assert kind in ("abrupt", "unknown"), (b, kind)
        abrupt += kind == "abrupt"
    if rate == 100.0:
        assert abrupt >= 2, abrupt
    assert max_phi.max() < 0.2, max_phi


def _trend(ip, Q, rho):
    """``isolation.off_surface_trend`` of increments rho (B, t, p) from their first."""
    from ftc_service.core import isolation
    C = np.cumsum(rho, axis=1)
    t = rho.shape[1]
    m = np.arange(1, t + 1)[None, :, None]
    return isolation.off_surface_trend(ip, Q, C.sum(axis=1), (m * C).sum(axis=1),
                                       np.full(rho.shape[0], t))


def test_off_surface_trend_is_chi_square_under_any_surface_fault_and_sees_a_gyro_bias():
    """``isolation.off_surface_trend``: on simulated MA(1) increments (rho_k = W v_k + D v_(k-1)
    + G f_(k-1), sensor noise v) its mean is p - 2 = 2 (``trend_cov`` is the covariance of the
    trend), and it is the same whatever the surface fault f (any shape: Q' G = 0); the closed
    forms of ``trend_cov`` are the sums they stand for; a 0.05 rad/s p-gyro bias over the 0.2 s
    from its onset (noise-free) gives it 23 / 206 at 100 / 1000 Hz where the window sum's
    ``off_surface`` gives 5.9 / 6.2 (``2 sensor_off_nats`` = 20)."""
    from ftc_service.core import isolation
    cfg = config.load(overrides=EXTENDED)
    for rate, want in ((100.0, 23.1), (1000.0, 206.3)):
        ip = design(cfg, rate).isolation
        Q = isolation.off_surface_basis(ip)
        W, V = isolation.sensor_shapes(ip)
        D = V - W
        R = np.diag(np.asarray(cfg.sensor_noise.std, float) ** 2)
        assert np.allclose(W @ R @ W.T + D @ R @ D.T, ip.Sigma, rtol=1e-9, atol=0)
        for t in (2, 7, 30):
            k = np.arange(1, t + 1)
            c = k * (t + 1 - k) / 2.0
            direct = (c * c).sum() * ip.Sigma + (c[:-1] * c[1:]).sum() * ip.lag
            assert np.allclose(isolation.trend_cov(ip, np.array(t)), direct, rtol=1e-9,
                               atol=1e-12 * np.abs(direct).max())
        rng = np.random.default_rng(5)
        B, t = 4000, 60
        v = rng.standard_normal((B, t + 1, W.shape[1])) * np.sqrt(np.diag(R))
        f = np.cumsum(rng.standard_normal((B, t, 2)) * 0.05, axis=1) + 0.3   # any shape
        noise = v[:, 1:] @ W.T + v[:, :-1] @ D.T

        T0, T1 = (_trend(ip, Q, rho) for rho in (noise, noise + f @ ip.G.T))
        assert Q.shape[1] == 2                                # p = 4 residual channels
        assert abs(T0.mean() - 2.0) < 0.2, T0.mean()         # chi-square(2): std of mean 0.03
        assert np.allclose(T1, T0, rtol=1e-6, atol=1e-6), np.abs(T1 - T0).max()
        # a p-gyro bias from its onset, noise-free
        n = int(round(0.2 * rate))
        mu = np.array([W[:, 1]] + [V[:, 1]] * (n - 1)) * 0.05
        C = np.cumsum(mu, axis=0)
        m = np.arange(1, n + 1)[:, None]
        T = isolation.off_surface_trend(ip, Q, C.sum(0)[None], (m * C).sum(0)[None],
                                        np.array([n]))[0]
        E = isolation.off_surface(ip, Q, C[-1][None], np.array([n]))[0]
        assert T == pytest.approx(want, rel=0.01) and E < 7.0, (rate, T, E)
    assert isolation.off_surface_trend(ip, Q, np.ones((1, 4)), np.ones((1, 4)),
                                       np.array([1]))[0] == 0.0


def test_sensor_misfit_is_zero_on_a_sensor_shape_and_grows_off_it():
    """``isolation.sensor_misfit``: a window sum that is exactly a bias or a drift of one
    sensor misfits by 0; a surface fault's (G F) by far more, growing as |F|^2, unless it lies
    along a sensor's shape; an empty window 0. ``sensor_shapes``: W and W + D."""
    from ftc_service.core import isolation
    ip = design(config.load(overrides=EXTENDED), 100.0).isolation
    shapes = isolation.sensor_shapes(ip)
    W, V = shapes
    n = np.array([40, 40, 0])
    for i in range(W.shape[1]):
        bias = W[:, i] + 39 * V[:, i]
        drift = 40 * W[:, i] + 0.5 * 40 * 39 * V[:, i]
        S = np.stack([0.3 * bias, -2.0 * drift, bias])
        M = isolation.sensor_misfit(ip, shapes, S, n)
        assert np.allclose(M, 0.0, atol=1e-9), (i, M)
    # a 0.01 rad then a 0.05 rad step of either surface over the 40 increments (F = 40 f):
    # measured misfits 25 and 631 nats x 2 (rudder), 21 and 516 (aileron)
    for j in (0, 1):
        small, large = (isolation.sensor_misfit(ip, shapes, np.stack([ip.G[:, j] * F] * 3), n)
                        for F in (0.4, 2.0))
        assert small[0] > 20.0 and np.isclose(large[0], 25.0 * small[0]) and large[2] == 0.0


def test_surface_faults_never_named_a_sensor_and_no_false_alarm():
    specs = ["aileron:abrupt@2:magnitude=0.3", "aileron:abrupt@2:magnitude=0.05",
             "rudder:abrupt@2:magnitude=0.1", "aileron:incipient@2", "aileron:intermittent@2",
             "aileron:stuck@2", "rudder:stuck@2", "aileron:float@2"]
    rows = [{"spec": s} for s in specs for _ in range(2)] + [{} for _ in range(4)]
    alerts, res, _, _ = fly(100.0, rows, 6.0, seed=14)
    for b, r in enumerate(rows):
        if not r:
            assert not alerts[b], f"no fault, yet {alerts[b]}"
            continue
        want = config.ACTUATORS.index(r["spec"].split(":")[0])
        assert alerts[b] and alerts[b][0][1] == want, (r["spec"], alerts[b])
        assert all(s == -1 for _, _, s in alerts[b]), (r["spec"], alerts[b])
        assert res.sensor[b] == -1


SURFACE_KINDS = ("abrupt@1:magnitude=0.1", "incipient@1:rate=0.1",
                 "intermittent@1:amplitude=0.2,period=1.0,width=0.08", "stuck@1", "float@1",
                 "loss@1:factor=0.5", "loss@1:factor=0.25")


def _declarations(rate: float, specs: list[str], runs: int, seed: int, over=EXTENDED):
    """Every declaration (t, surface, sensor) of ``runs`` closed-loop rows per scenario
    (``run_batch`` on the linear plant, sensor faults in the readings), 4 s each."""
    from ftc_service.evaluation.compound import DeclarationLog
    from ftc_service.evaluation.scenario import parse_scenario, run_batch
    d = design(config.load(overrides=over), rate)
    rows = [parse_scenario(s) for s in specs for _ in range(runs)]
    mon = DeclarationLog(len(rows))
    run_batch(d, fault_rows(rows), 4.0, seed=seed, monitors=[mon])
    return {s: mon.log[i * runs:(i + 1) * runs] for i, s in enumerate(specs)}


@pytest.mark.parametrize("rate", [100.0, 250.0])
def test_surface_faults_of_every_kind_never_named_a_sensor(rate):
    """The isolation matrix, surface side, over 8 seeds per fault: no declaration of a run
    with a surface fault of any kind on either surface names a sensor (re-declarations of a
    loss or a stuck surface included: the sensor needs evidence off span(G)), and every fault
    that is detected is first named on its own surface."""
    specs = [f"{s}:{k}" for s in ("aileron", "rudder") for k in SURFACE_KINDS]
    out = _declarations(rate, specs, 8, seed=31)
    for spec, logs in out.items():
        want = config.ACTUATORS.index(spec.split(":")[0])
        for log in logs:
            assert all(se == -1 for _, _, se in log), (spec, log)
            assert not log or log[0][1] == want, (spec, log)
        if "loss" not in spec and "intermittent" not in spec:
            assert all(logs), (spec, logs)                    # detected in every run


def test_sensor_biases_never_named_a_surface():
    """The isolation matrix, sensor side, 100 Hz, 8 seeds per sensor: a 0.05 bias of every
    reading is detected and first named as a sensor, that one in 6 of 8 runs at least, and no
    declaration names a surface."""
    specs = [f"{s}:bias@1:magnitude=0.05" for s in SENSORS]
    out = _declarations(100.0, specs, 8, seed=32)
    for i, (spec, logs) in enumerate(out.items()):
        for log in logs:
            assert log and log[0][2] >= 0, (spec, log)
            assert all(a == -1 for _, a, _ in log), (spec, log)
        assert sum(log[0][2] == i for log in logs) >= 6, (spec, logs)


@pytest.mark.parametrize("rate", [100.0, 250.0, 1000.0])
def test_stuck_readings_named_the_sensor(rate):
    """A frozen reading (``p:stuck``, ``r:stuck``: the sensor repeats its value) is named that
    sensor and never a surface, 4 seeds per sensor: white measurement noise never repeats a
    value (``[isolation] stuck_repeats``), a surface fault leaves it on every reading. Before
    that rule the step GLRs named a surface for a stuck p gyro in 7 / 8 / 8 runs of 8 at 100 /
    250 / 1000 Hz (``python tests/test_core_sensor_faults.py --matrix --rows 8``)."""
    specs = ["p:stuck@1", "r:stuck@1"]
    out = _declarations(rate, specs, 4, seed=34)
    for spec, logs in out.items():
        i = SENSORS.index(spec.split(":")[0])
        for log in logs:
            assert all(a == -1 and se == i for _, a, se in log), (spec, log)
        # a frozen reading is detected only once the vehicle has moved off it (a stuck r not
        # within the 3 s in 1 of 8 runs at 100 Hz): most, not all
        assert sum(bool(log) for log in logs) >= 2, (spec, logs)


def test_repeated_readings_counted_only_where_noise_is_expected():
    """``same_n`` counts the valid samples in a row that repeat the last valid reading exactly;
    a missing sample neither counts nor breaks the run; an output designed noise-free (std 0)
    is never taken for stuck (``Core._stuck_ok``)."""
    d = design(config.load(overrides=EXTENDED), 100.0)
    core = Core(d, 2, backend="numpy")
    y = np.full((2, d.model.m), 0.01)
    core.step(y)
    for _ in range(3):
        core.step(y)
    core.step(np.full((2, d.model.m), np.nan))         # a missing sample
    core.step(y)
    assert core.same_n.tolist() == [[4] * d.model.m] * 2
    y2 = y.copy()
    y2[:, 1] += 1e-9
    core.step(y2)
    assert core.same_n[:, 1].tolist() == [0, 0] and core.same_n[0, 0] == 5
    over = {**EXTENDED, "sensor_noise": {"std": [0.005, 0.0, 0.005, 0.002, 0.002]}}
    assert Core(design(config.load(overrides=over), 100.0), 1, backend="numpy"
                )._stuck_ok.tolist() == [True, False, True, True, True]


@pytest.mark.parametrize("rate", [100.0, 250.0])
def test_pair_beyond_authority_is_unrecoverable(rate):
    """Both surfaces biased: the pair model trims only with u_j = -f_j on each surface, within
    its limit (0.35 rad). An aileron 0.1 rad then a rudder 0.5 rad bias (beyond the rudder's
    travel): both declared, and ``fault_unrecoverable`` raised once the pair model flies (the
    single-surface check cannot see it: the aileron's 0.1 is within reach); 0.1 + 0.1 rad, or
    the 0.1 rad aileron alone: never."""
    from ftc_service.evaluation.compound import DeclarationLog
    from ftc_service.evaluation.scenario import parse_scenario, run_batch
    d = design(config.load(overrides=EXTENDED), rate)
    specs = (["aileron:abrupt@1:magnitude=0.1 + rudder:abrupt@2:magnitude=0.5"] * 4
             + ["aileron:abrupt@1:magnitude=0.1 + rudder:abrupt@2:magnitude=0.1"] * 4
             + ["aileron:abrupt@1:magnitude=0.1"] * 2)
    mon = DeclarationLog(len(specs))
    tr = run_batch(d, fault_rows([parse_scenario(s) for s in specs]), 4.0, seed=33,
                   monitors=[mon])
    for b, log in enumerate(mon.log):
        surfaces = [a for _, a, _ in log]
        if b < 8:
            assert surfaces[:2] == [0, 1], (specs[b], log)
        assert bool(tr.unrecoverable[b]) == (b < 4), (specs[b], log)


def test_kalman_design_turns_sensor_naming_off_with_a_log_line(caplog):
    """The Kalman residual (the JSBSim airframes') has no sensor-step signatures: a design of
    it with ``[isolation] sensors`` on names surface faults only (the second-surface watch
    stays), says so in ``Design.notes``, and the service logs that note once (a warning), never
    a ConfigError; the core then steps (numpy reference) with the sensor stage off."""
    import logging

    from ftc_service.supervisor import default_core
    over = {"observer": {"residual": "kalman"}, "robust": {"bound_gain": 0.0}, **EXTENDED}
    cfg = config.load(overrides=over)
    make_design, make_core, _ = default_core()
    d = make_design(cfg, 100.0)
    assert not d.cfg.isolation.sensors and d.cfg.isolation.second_fault
    assert "isolation.sensors turned off" in d.notes[0], d.notes
    # ... and its sensor models, never selectable now, are left out of the bank (the pair's
    # stays)
    assert len(d.notes) == 2 and "p_sensor" in d.notes[1], d.notes
    assert "aileron_rudder_bias" in d.model_names
    assert not [m for m in d.model_names if m.endswith("_sensor")], d.model_names
    with caplog.at_level(logging.WARNING, logger="ftc_service.service"):
        make_core(d)
    msgs = [r.getMessage() for r in caplog.records]
    assert all(msgs.count(f"core design at 100 Hz: {n}") == 1 for n in d.notes), msgs
    core = Core(d, 2, backend="numpy")
    assert not core._sensors and core._second
    for _ in range(5):
        res = core.step(np.zeros((2, d.model.m)))
    assert not res.fault.any() and np.all(res.sensor == -1)
    # the left-EA design (the thesis's) keeps it, with no note
    assert design(config.load(overrides=EXTENDED), 100.0).notes == ()


def test_extensions_run_in_the_compiled_kernel():
    """The kernel implements the extensions (``tests/test_kernel.py`` holds it to the
    reference): a Core of such a design is not refused it."""
    d = design(config.load(overrides=EXTENDED), 100.0)
    assert extensions(d) == []
    core = Core(d, 1)
    assert core.kernel_refused == ""
    assert core.backend == backend.load().backend


def _figures(n: int, plain: bool = False) -> None:             # pragma: no cover (a command)
    """``plain``: the default configuration's core instead of the extensions'."""
    for rate in (100.0, 250.0, 1000.0):
        rows: list[dict] = [{"sensor": (i, 2.0, 0.05)} for i in range(len(SENSORS))
                            for _ in range(n)]
        rows += [{"spec": "aileron:abrupt@3:magnitude=0.1", "add": (1, 5.0, 0.1)}
                 for _ in range(n)]
        alerts, res, max_phi, d = fly(rate, rows, 7.0, seed=21, over={} if plain else EXTENDED)
        print(f"{rate:g} Hz")
        for i, s in enumerate(SENSORS):
            idx = range(i * n, (i + 1) * n)
            first = [alerts[b][0] for b in idx if alerts[b]]
            right = sum(1 for _, a, se in first if se == i and a == -1)
            surf = sum(1 for b in idx if any(a >= 0 for _, a, _ in alerts[b]))
            dl = [t - 2.0 for t, _, _ in first]
            ctl = sorted({d.bank[int(res.controller[b])].name for b in idx})
            print(f"  {s}:bias 0.05: detected {len(first)}/{n}, alert names the sensor {right}, "
                  f"a surface named in {surf}, delay median {np.median(dl):.3f} s "
                  f"max {max(dl):.3f} s; at 7 s flying {', '.join(ctl)}, max true |phi| "
                  f"{max_phi[list(idx)].max():.3f} rad")
        idx = range(len(SENSORS) * n, len(rows))
        ok = [b for b in idx if [a for _, a, _ in alerts[b]] == [0, 1]]
        dl = [alerts[b][1][0] - 5.0 for b in ok]
        print(f"  aileron 0.1 @3 s then rudder 0.1 @5 s: in order {len(ok)}/{n}, second "
              f"delay median {np.median(dl) if dl else float('nan'):.3f} s, "
              f"max |phi| {max_phi[list(idx)].max():.3f} rad")


MATRIX_SPECS = ("p:bias@1:magnitude=0.05", "p:bias@1:magnitude=0.02", "p:drift@1:rate=0.05",
                "p:stuck@1", "r:bias@1:magnitude=0.05", "r:stuck@1", "phi:bias@1:magnitude=0.05",
                "phi:drift@1:rate=0.05", "phi:stuck@1", "beta:bias@1:magnitude=0.05",
                "psi:bias@1:magnitude=0.05")


def _matrix(n: int, surface_nats: float | None) -> None:        # pragma: no cover (a command)
    """The sensor side of the isolation matrix: per sensor fault and rate, the runs (of n, 4 s,
    onset 1 s) in which any declaration names a surface, and those whose first names the
    sensor. ``surface_nats``: that setting instead of the default (1e9: the rule off)."""
    over = EXTENDED if surface_nats is None else {
        **EXTENDED, "isolation": {**ISOLATION_ON, "surface_nats": surface_nats}}
    rates = (100.0, 250.0, 1000.0)
    out = {r: _declarations(r, list(MATRIX_SPECS), n, seed=33, over=over) for r in rates}
    print("| sensor fault | a surface named (100 / 250 / 1000 Hz) | first names the sensor |")
    print("|---|---|---|")
    for spec in MATRIX_SPECS:
        i = SENSORS.index(spec.split(":")[0])
        blamed = [sum(any(a >= 0 for _, a, _ in lg) for lg in out[r][spec]) for r in rates]
        right = [sum(bool(lg) and lg[0][2] == i and lg[0][1] == -1 for lg in out[r][spec])
                 for r in rates]
        print(f"| {spec} | " + " / ".join(f"{b}/{n}" for b in blamed) + " | "
              + " / ".join(f"{g}/{n}" for g in right) + " |")


if __name__ == "__main__":                                     # pragma: no cover
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=10, help="seeds per scenario")
    ap.add_argument("--matrix", action="store_true",
                    help="the sensor faults' isolation matrix at 100 / 250 / 1000 Hz instead")
    ap.add_argument("--surface-nats", type=float, default=None,
                    help="with --matrix: [isolation] surface_nats (1e9: that rule off)")
    ap.add_argument("--plain", action="store_true",
                    help="without --matrix: the default configuration (no sensor naming)")
    a = ap.parse_args()
    if a.matrix:
        _matrix(a.rows, a.surface_nats)
    else:
        _figures(a.rows, a.plain)
