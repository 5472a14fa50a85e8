"""The turbulence schedule of the Kalman residual (``[disturbance] schedule``, core.schedule).

On the thesis model with moment gusts (E = [e_p, e_r]) and the Kalman residual, flown by the
design model itself (numpy, no simulator): the calm predictor the core carries as a difference
from the rough one is the steady-state Kalman predictor of the calm design (to round-off, across
a gap, a re-seed and an applied-input report); calm air arms the calm test, rough air never
does; a small aileron step in calm air is found sooner than by the rough design alone on the
same noise; and the compiled kernel runs it (tests/test_kernel.py holds it to the reference).
"""
from __future__ import annotations

import numpy as np
import pytest

import config
from ftc_service.core import engine, schedule
from ftc_service.core.design import design
from ftc_service.core.engine import Core

RATE_HZ = 100.0
# the rough design's disturbance: roll and yaw moment gusts (E = e_p, e_r), (rad/s^2)^2 s
E_MOMENTS = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 0.0], [0.0, 0.0]]
ROUGH_PSD = [0.1, 0.1]


def _cfg(on: bool = True, start: str = "steady", **sched) -> config.Config:
    return config.load_dict({
        "observer": {"residual": "kalman", "kalman_start": start},
        "robust": {"bound_gain": 0.0, "uncertainty": 0.0},
        "isolation": {"sensors": False},
        "model": {"E": E_MOMENTS},
        "disturbance": {"schedule": on, "presets": {"default": {"psd": ROUGH_PSD}}, **sched}})


def _fly(core: Core, psd, n: int, seed: int, fault_at: int | None = None,
         fault_rad: float = 0.05, gap_at: int | None = None, report_at: int | None = None):
    """Fly the design model (the core's commands, disturbance of intensity ``psd`` held per
    period, the assumed sensor noise) for n samples; return the per-sample first-alarm flags
    and the core's (xhat + dc) before each step (the calm predictor's prior)."""
    d = core.design
    md = d.model
    rng = np.random.default_rng(seed)
    x = np.zeros(md.n)
    u = np.zeros(2)
    std_w = np.sqrt(np.asarray(psd, float) / md.T_s)
    fault = np.zeros(n, bool)
    for k in range(n):
        y = md.C @ x + md.noise_std * rng.standard_normal(md.m)
        valid = np.array([gap_at is None or k != gap_at])
        ua = None
        if report_at is not None and k == report_at:
            ua = (u + 0.01)[None, :]       # the vehicle flew a little more than commanded
            u_fly = u + 0.01
        else:
            u_fly = u
        res = core.step(y[None, :], valid=valid, u_applied=ua)
        fault[k] = bool(res.fault[0])
        uf = u_fly.copy()
        if fault_at is not None and k >= fault_at:
            uf[0] += fault_rad
        x = md.A_d @ x + md.B_d @ uf + md.E_d @ (std_w * rng.standard_normal(md.E_d.shape[1]))
        u = res.u[0].copy()
    return fault


@pytest.mark.parametrize("start", ["steady", "exact"])
def test_calm_predictor_is_the_calm_kalman_filter(start):
    """xhat + dc follows the calm design's own predictor x' = A x + B u + L_c,k (y - C x) (its
    time-varying gain by tested samples k since the seed, ``schedule.startup``), seeded C^+ y
    wherever the core re-seeds (the start, after a gap or a cleared fault), never from the
    rough estimate (also not where the calm test is armed), with the applied-input report's
    correction; also while the FDI observer runs its own time-varying start (``[observer]
    kalman_start = "exact"``)."""
    d = design(_cfg(start=start), RATE_HZ)
    assert (d.start_L is not None) == (start == "exact")
    core = Core(d, backend="numpy")
    md, par = d.model, d.schedule
    assert par is not None
    rng = np.random.default_rng(3)
    x = np.zeros(md.n)
    xc = None
    u = np.zeros(2)
    worst = 0.0
    arming = 0
    age = 0
    assert par.settle > 10        # a seed's error is far above the calm steady state
    for k in range(400):
        y = md.C @ x + md.noise_std * rng.standard_normal(md.m)
        valid = k != 150
        ua = (u + 0.01)[None, :] if k == 250 else None
        if ua is not None and xc is not None:
            xc = xc + d.obs_B_d @ (ua[0] - u)
        if not core.seeded[0]:      # the core re-seeds here (a start, a gap, a cleared fault)
            xc = None
        was = bool(core.schedule_armed[0])
        res = core.step(y[None, :], valid=np.array([valid]), u_applied=ua)
        arming += int(core.schedule_armed[0] and not was)
        if not valid:
            xc = None
        else:
            if xc is None:        # the seed sample: no innovation; its age starts at 0
                xc, age = d.obs_C_pinv @ y, 0
                xc = d.obs_A_d @ xc + d.obs_B_d @ res.u[0]
            else:                 # a tested sample: the gain of its age
                xc = (d.obs_A_d @ xc + d.obs_B_d @ res.u[0]
                      + par.L[min(age, par.settle)] @ (y - d.obs_C @ xc))
                age += 1
            worst = max(worst, float(np.max(np.abs(core.xhat[0] + core.sch_dc[0] - xc))))
        x = md.A_d @ x + md.B_d @ (u if ua is None else ua[0])
        u = res.u[0].copy()
    assert worst < 1e-9
    assert arming >= 1


def test_calm_tables_are_the_kalman_start_recursion():
    """One time-varying Kalman recursion (``observer.kalman_recursion``): the calm predictor's
    start-up gains and whitening are those ``observer.kalman_start`` gives the calm preset's
    own design (``[observer] kalman_start = "exact"``, ``disturbance.preset`` the schedule's
    "none"), over the ages both tables hold."""
    par = design(_cfg(), RATE_HZ).schedule
    calm = design(config.load_dict({
        "observer": {"residual": "kalman", "kalman_start": "exact"},
        "robust": {"bound_gain": 0.0, "uncertainty": 0.0}, "isolation": {"sensors": False},
        "model": {"E": E_MOMENTS},
        "disturbance": {"preset": "none", "presets": {"default": {"psd": ROUGH_PSD}}}}),
        RATE_HZ)
    assert par is not None and calm.start_L is not None and calm.start_W is not None
    k = min(par.settle, calm.start_L.shape[0])
    assert k > 10
    tol_L = 1e-12 * float(np.abs(par.L).max())
    assert float(np.max(np.abs(par.L[:k] - calm.start_L[:k]))) <= tol_L
    assert float(np.max(np.abs(par.W[:k] - calm.start_W[:k]))) <= 1e-12 * float(
        np.abs(par.W).max())


def test_rough_tables_follow_the_observers_start():
    """With the FDI observer's time-varying start (``[observer] kalman_start = "exact"``) the
    rough predictor's innovation covariances at each age are that start's (its whitening
    S_k^-1/2 = ``Design.start_W``), the tables at least as long; without it the fixed gain's
    (larger at the start: the steady gain from a seed's large error)."""
    exact = design(_cfg(start="exact"), RATE_HZ)
    steady = design(_cfg(), RATE_HZ)
    par, par0 = exact.schedule, steady.schedule
    assert par is not None and par0 is not None and exact.start_W is not None
    n = exact.start_W.shape[0]
    assert par.settle >= n
    scale = float(np.abs(exact.start_W).max())
    assert float(np.max(np.abs(par.W_rough[:n] - exact.start_W))) <= 1e-9 * scale
    # the calm side does not depend on the rough predictor's gain
    k = min(par.settle, par0.settle)
    assert np.allclose(par.L[:k], par0.L[:k], rtol=0, atol=1e-12 * float(np.abs(par.L).max()))
    # the same prior at the first tested sample; from the next on the fixed gain's
    # innovations are larger (det S_k larger, det W_k smaller) than the optimal start's
    assert np.allclose(par0.W_rough[0], par.W_rough[0], rtol=1e-12, atol=0.0)
    assert np.linalg.det(par0.W_rough[1]) < 0.99 * np.linalg.det(par.W_rough[1])


def test_calm_air_arms_rough_air_does_not():
    d = design(_cfg(), RATE_HZ)
    par = d.schedule
    assert par is not None
    calm = Core(d, backend="numpy")
    _fly(calm, [0.0, 0.0], 1500, seed=1)
    assert calm.schedule_armed[0] and calm.schedule_llr[0] >= par.enter
    rough = Core(d, backend="numpy")
    armed = []
    for s in range(3):
        _fly(rough, ROUGH_PSD, 500, seed=10 + s)
        armed.append(bool(rough.schedule_armed[0]))
    assert not any(armed) and rough.schedule_llr[0] < par.leave


def test_small_step_found_sooner_in_calm_air():
    """Same noise, same 0.02 rad aileron step after 12 s of calm air: the scheduled core
    declares it in fewer samples than the rough design alone (and neither before onset)."""
    onset = 1200
    delays = {}
    for on in (False, True):
        core = Core(design(_cfg(on), RATE_HZ), backend="numpy")
        f = _fly(core, [0.0, 0.0], 1700, seed=5, fault_at=onset, fault_rad=0.02)
        assert not f[:onset].any()
        assert f.any(), f"schedule {on}: the step was not found in 5 s"
        delays[on] = int(np.argmax(f)) - onset
    assert delays[True] < delays[False]


def test_disarm_restarts_the_calm_test_without_an_alarm():
    """A sample the calm model cannot explain disarms at once (ll below leave) and holds the
    calm test at 0: the switch itself raises nothing."""
    d = design(_cfg(schedule_leave_nats=50.0, schedule_enter_nats=60.0,
                    schedule_cap_nats=60.0), RATE_HZ)
    par = d.schedule
    assert par is not None
    B, p = 1, d.p
    dc = np.zeros((B, d.obs_A_d.shape[0]))
    st = np.full((B, p, d.sprt.n_shifts, 2), 0.5)
    innov = np.zeros((B, d.model.m))
    innov[0, 1] = 0.2          # 40 sigma of a 0.005 rad/s roll-rate noise: nothing calm
    y = np.zeros((B, d.model.m))
    evS = np.ones((B, p, d.sprt.n_shifts, 2, p))
    evn = np.ones((B, p, d.sprt.n_shifts, 2), np.int64)
    out = schedule.test(par, d.obs_C, dc, np.array([55.0]), np.array([True]), np.array([1000]),
                        st, evS, evn, np.array([10 ** 6]), y, innov, np.array([True]),
                        np.array([False]))
    _, ll, armed, _, st2, evS2, evn2, _, alarm, _, _ = out
    assert not armed[0] and ll[0] < par.leave
    assert not alarm.any() and np.all(st2 == 0.0)
    assert np.all(evS2 == 0.0) and np.all(evn2 == 0)


def test_the_kernel_runs_it():
    """The compiled kernel implements the schedule (tests/test_kernel.py holds it to the
    reference): nothing refused."""
    d = design(_cfg(), RATE_HZ)
    assert engine.extensions(d) == []
    assert Core(d).kernel_refused == ""


@pytest.mark.parametrize("keys, key", [
    ({"schedule_enter_nats": 10.0, "schedule_leave_nats": 20.0}, "schedule_enter_nats"),
    ({"schedule_cap_nats": 30.0}, "schedule_enter_nats"),
    ({"schedule_memory_s": 0.0}, "schedule_memory_s"),
    ({"schedule_level_bank_rad": -0.1}, "schedule_level_bank_rad"),
    ({"schedule_preset": "gale"}, "schedule_preset"),
])
def test_bad_keys_refused_naming_them(keys, key):
    with pytest.raises(config.ConfigError, match=f"disturbance.{key}"):
        _cfg(**keys)


def test_a_bank_disarms_at_once_and_the_hold_delays_rearming():
    """|phi| beyond schedule_level_bank_rad disarms (with ll at the cap); back level, the calm
    test re-arms only after schedule_level_hold_s of level samples."""
    d = design(_cfg(schedule_level_bank_rad=0.05, schedule_level_hold_s=0.5), RATE_HZ)
    par = d.schedule
    assert par is not None and par.level_hold == 50
    m, n_o = d.model.m, d.obs_A_d.shape[0]
    dc, st = np.zeros((1, n_o)), np.zeros((1, d.p, d.sprt.n_shifts, 2))
    phi = np.linalg.pinv(np.asarray(d.model.C))[3]      # y with this bank: phi * C e_phi
    y_bank = (d.model.C @ np.eye(d.model.n)[3] * 0.1)[None, :]
    assert abs(float(y_bank[0] @ phi) - 0.1) < 1e-12
    ll, armed, lv = np.array([par.cap]), np.array([True]), np.array([1000])
    on = np.array([True])
    age = np.array([10 ** 6])
    evS = np.zeros((1, d.p, d.sprt.n_shifts, 2, d.p))
    evn = np.zeros((1, d.p, d.sprt.n_shifts, 2), np.int64)
    args = (np.zeros((1, m)), on, on)
    _, ll, armed, lv, st, evS, evn, _, _, _, _ = schedule.test(par, d.obs_C, dc, ll, armed, lv,
                                                               st, evS, evn, age, y_bank, *args)
    assert not armed[0] and lv[0] == 0
    steps = 0
    while not armed[0]:
        _, ll, armed, lv, st, evS, evn, _, _, _, _ = schedule.test(
            par, d.obs_C, dc, np.array([par.cap]), armed, lv, st, evS, evn, age,
            np.zeros((1, m)), *args)
        steps += 1
        assert steps < 1000
    assert steps == par.level_hold + 1


def test_startup_statistics_are_the_calm_innovations():
    """After a seed the calm predictor's innovations, whitened at their age
    (``schedule.startup``), have unit variance on the calm design's own air (no gusts, the
    white model error ``[robust] process_psd`` it assumes; 200 rows x 5 channels over the first
    40 samples and over the first 5: mean square within 10 % of 1), where the steady-state
    whitening alone gives more over the first 5 (a seed's error above the calm steady state;
    on the JSBSim Aerosonde, whose beta sensor is noisier, ~10x on p and r for a second)."""
    from ftc_service.core import observer
    cfg = _cfg()
    d = design(cfg, RATE_HZ)
    par, md = d.schedule, d.model
    assert par is not None
    _, _, Q, _ = observer.augment_gusts(md.A, md.B, md.E, [0.0, 0.0], (), cfg.robust.process_psd,
                                        md.T_s)
    mu, U = np.linalg.eigh(Q[:md.n, :md.n])
    Q_half = U * np.sqrt(np.maximum(mu, 0.0))          # w = Q_half z, Cov w = Q
    B, K = 200, 40
    core = Core(d, batch=B, backend="numpy")
    rng = np.random.default_rng(11)
    x = np.zeros((B, md.n))
    tab, ss = [], []
    orig = schedule.test

    def spy(par_, C_o, dc, ll, armed, lv, st, evS, evn, age, y, innov, run, allow):
        innov_c = innov - dc @ C_o.T
        k = np.minimum(age, par_.settle)
        e = np.einsum("bij,bj->bi", par_.W[k], innov_c)
        tab.append(np.where(run[:, None], e, np.nan))
        ss.append(np.where(run[:, None], innov_c @ par_.W[-1].T, np.nan))
        return orig(par_, C_o, dc, ll, armed, lv, st, evS, evn, age, y, innov, run, allow)

    schedule.test = spy
    try:
        for _ in range(K + 1):
            y = x @ md.C.T + md.noise_std * rng.standard_normal((B, md.m))
            res = core.step(y)
            x = x @ md.A_d.T + res.u @ md.B_d.T + rng.standard_normal((B, md.n)) @ Q_half.T
    finally:
        schedule.test = orig
    e_tab = np.array(tab[1:])          # the first step seeds (not tested)
    e_ss = np.array(ss[1:])
    assert np.isfinite(e_tab).mean() > 0.9     # (a row the core re-seeds skips a sample)
    ms = float(np.nanmean(e_tab ** 2))
    assert 0.9 < ms < 1.1, ms
    first = float(np.nanmean(e_tab[:5] ** 2))          # 5000 values: sd of the mean ~0.02
    assert 0.9 < first < 1.1, first
    assert float(np.nanmean(e_ss[:5] ** 2)) > 1.15     # (1.26 measured: the seed's error)


def test_inert_on_the_linear_cases_left_ea_residual():
    """The linear robustness cases (nominal, linear-dispersion-0.1 / -0.2, linear-gust) design
    the thesis airframe's left-EA residual (``robustness.case_setup``: the configuration as
    given): there ``schedule = true`` builds nothing (a design note says so) and the core steps
    bit for bit as without it, a fault and its declaration included."""
    from ftc_service.evaluation import robustness
    cfg_on = config.load_dict({"disturbance": {"schedule": True}})
    cfg_off = config.load_dict({})
    for case in robustness.CASES:
        if case.jsbsim:
            continue
        on = design(robustness.case_setup(case, cfg_on, [RATE_HZ]).cfg, RATE_HZ)
        assert on.cfg.observer.residual == "left-ea" and on.schedule is None, case.name
        assert any(n.startswith("disturbance.schedule ignored") for n in on.notes)
    d_on, d_off = design(cfg_on, RATE_HZ), design(cfg_off, RATE_HZ)
    cores = [Core(d_on, backend="numpy"), Core(d_off, backend="numpy")]
    md = d_off.model
    rng = np.random.default_rng(7)
    x = np.zeros(md.n)
    std_w = np.sqrt(np.asarray(d_off.cfg.disturbance.psd, float) / md.T_s)
    declared = False
    for k in range(600):
        y = md.C @ x + md.noise_std * rng.standard_normal(md.m)
        a, b = (c.step(y[None, :]) for c in cores)
        for f in ("u", "residual", "sprt", "fault", "actuator", "events"):
            assert np.array_equal(getattr(a, f), getattr(b, f)), (k, f)
        declared |= bool(a.fault[0])
        uf = a.u[0] + (np.array([0.1, 0.0]) if k >= 300 else 0.0)
        x = md.A_d @ x + md.B_d @ uf + md.E_d @ (std_w * rng.standard_normal(md.E_d.shape[1]))
    assert declared
