"""The JSBSim plant of issue 11: the Aerosonde aircraft file, trim, lateral linearisation,
autopilot, turbulence seeding, dispersion, and any JSBSim airframe (c172p) with no hand tuning.

Real JSBSim throughout (the installed ``jsbsim`` package); no timing assertions (speed is
``benchmarks/bench_jsbsim.py``).

The check that the aircraft file is right: its finite-difference lateral linearisation at the
25 m/s trim agrees with Beard & McLain's analytic lateral model (2012, table 5.1) built from the
published parameters, entry by entry within 1 % (measured: <= 0.16 %, the largest being the
gravity term, JSBSim's WGS84 gravity vs the local g read back), once the one structural
difference is accounted for: JSBSim evaluates drag in wind axes, so the side-force derivative Y_v
also carries -rho S V C_D / (2 m) (4.7 % of Y_v at cruise), which the analytic model is given.
"""
from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

import config
from aerosonde.airframe import FT, AirframeError, Dispersion, load_fdm, resolve
from aerosonde.jsbsim_plant import JSBSimPlant, PlantOptions
from aerosonde.linearise import (
    LateralModel,
    LinearisationError,
    beard_mclain_lateral,
    check_design,
    linearise,
    model_toml,
)
from aerosonde.trim import TrimError, hold_at, trim

RHO_SLUG_FT3_TO_KG_M3 = 515.378818


@pytest.fixture(scope="module")
def aerosonde_25():
    """(fdm, LateralModel) of the Aerosonde trimmed at 25 m/s, 100 m."""
    af = resolve("aerosonde")
    fdm, _ = load_fdm(af, 1.0 / 120.0)
    return fdm, linearise(af, 25.0, fdm=fdm)


@pytest.fixture(scope="module")
def c172p_model():
    return linearise(resolve("jsbsim:c172p"))


def _analytic(fdm, m: LateralModel, with_drag: bool):
    tp = m.trim
    hold_at(fdm, tp.state, tp.controls)
    rho = fdm["atmosphere/rho-slugs_ft3"] * RHO_SLUG_FT3_TO_KG_M3
    g = fdm["accelerations/gravity-ft_sec2"] * FT
    qs = fdm["aero/qbar-psf"] * fdm["metrics/Sw-sqft"]
    cd = sum(fdm[f"aero/coefficient/{k}"] for k in ("CD0", "CDalpha", "CDde")) / qs
    return beard_mclain_lateral(rho, tp.state.u_m_s, tp.state.w_m_s, tp.state.theta_rad, g=g,
                                C_D=cd if with_drag else None)


def _rel_err(M, R, floor):
    """Entry-wise |M - R| / |R| where |R| > floor, else |M - R| (absolute)."""
    M, R = np.asarray(M), np.asarray(R)
    return np.where(np.abs(R) > floor, np.abs(M - R) / np.maximum(np.abs(R), floor), np.abs(M - R))


# ------------------------------------------------------------------------------ the file
def test_aerosonde_trims_level_at_cruise(aerosonde_25):
    _, m = aerosonde_25
    tp = m.trim
    assert tp.airspeed_m_s == 25.0 and tp.altitude_m == 100.0
    assert max(abs(v) for v in tp.residual) < 1e-6
    # lift = weight: alpha near (C_L - C_L0) / C_L_alpha with C_L = W / (q S) (elevator lift aside)
    assert 0.03 < tp.alpha_rad < 0.08
    assert tp.theta_rad == tp.alpha_rad                       # level flight path
    assert -0.3 < tp.elevator_rad < 0.0                       # trailing edge up holds the nose
    assert 0.0 < tp.throttle_norm < 1.0
    # symmetric aircraft: only the Earth's rotation (Coriolis) asks for a sideslip / aileron
    assert abs(tp.beta_rad) < 1e-3 and abs(tp.aileron_rad) < 1e-3 and abs(tp.rudder_rad) < 1e-3


def test_aerosonde_file_matches_beard_mclain_table_5_1(aerosonde_25):
    fdm, m = aerosonde_25
    A_bm, B_bm = _analytic(fdm, m, with_drag=True)
    ea = _rel_err(m.A, A_bm, 1e-6)
    eb = _rel_err(m.B, B_bm, 1e-6)
    assert ea.max() < 0.01, f"A relative errors:\n{np.array2string(ea, precision=4)}"
    assert eb.max() < 0.01, f"B relative errors:\n{np.array2string(eb, precision=4)}"
    # without the wind-axes drag term only Y_v differs, by C_D / |C_Y_beta| (4-5 %)
    A_raw, _ = _analytic(fdm, m, with_drag=False)
    raw = _rel_err(m.A, A_raw, 1e-6)
    assert 0.03 < raw[0, 0] < 0.06
    raw[0, 0] = 0.0
    assert raw.max() < 0.01


def test_product_of_inertia_sign_shows_in_the_rudder_roll_coupling(aerosonde_25):
    """L_delta_r = q S b (G3 C_l_dr + G4 C_n_dr): with B&M's Jxz > 0 it is negative (the yaw
    moment couples into roll through Jxz); the opposite ixz sign would make it positive."""
    _, m = aerosonde_25
    assert m.B[1, 1] < 0
    assert m.B[1, 0] > 0 and m.B[2, 1] < 0 and m.B[0, 1] > 0


def test_aerosonde_lateral_modes(aerosonde_25):
    _, m = aerosonde_25
    poles = m.poles
    dutch = poles[np.abs(poles.imag) > 1e-6]
    assert len(dutch) == 2 and np.all(dutch.real < 0)
    real = np.sort(poles[np.abs(poles.imag) <= 1e-6].real)
    assert real[0] < -10                                       # roll subsidence
    assert np.sum(np.abs(real) < 1e-4) == 1                    # heading integrator
    check_design(m)


def test_thesis_matrices_close_to_the_file_at_23_m_s_with_aileron_flipped():
    """Issue 11's note: the thesis's [model] is near Beard & McLain's model at about 23 m/s,
    with the aileron sign flipped (its positive aileron rolls left). Measured at 23 m/s:
    |dA| / |A| = 8 % and |dB| / |B| = 4.6 % (Frobenius, dynamic rows v, p, r), the largest
    differences N_p (-2.68 vs -0.10: the thesis's C_n_p is the MATLAB set's -0.069), L_v and
    L_delta_r (+1.98 vs -1.46)."""
    At, Bt, *_ = config.load().model.arrays()
    m = linearise(resolve("aerosonde"), 23.0)
    B = m.B.copy()
    assert np.sign(B[1, 0]) == -np.sign(Bt[1, 0])             # the aileron sign is flipped
    B[:, 0] *= -1.0
    ra = np.linalg.norm(m.A[:3] - At[:3]) / np.linalg.norm(At[:3])
    rb = np.linalg.norm(B - Bt) / np.linalg.norm(Bt)
    assert ra < 0.12 and rb < 0.08, (ra, rb)


def test_model_toml_is_a_valid_model_section(aerosonde_25):
    _, m = aerosonde_25
    text = model_toml(m)
    data = tomllib.loads(text)
    cfg = config.load_dict({"model": data["model"]}, source="linearise")
    A, B, C, _, E = cfg.model.arrays()
    np.testing.assert_allclose(A, m.A, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(B, m.B, rtol=1e-9, atol=1e-12)
    assert C[0, 0] == pytest.approx(1.0 / 25.0)
    np.testing.assert_allclose(E[:, 0], [1, 0, 0, 0, 0])            # side gust
    np.testing.assert_allclose(E[1:3, 1], m.A[1:3, 1], rtol=1e-9)   # roll gust moments
    for j in range(2):                                              # no surface in span(E)
        assert np.linalg.matrix_rank(np.hstack([E, B[:, j:j + 1]])) == 3
    assert "aerosonde" in text.splitlines()[0]
    assert len(m.inertia_kg_m2) == 4                                # body inertias exported
    assert cfg.model.inertia_kg_m2 == pytest.approx(m.inertia_kg_m2, rel=1e-5)


def test_uncontrollable_or_unobservable_models_are_refused(aerosonde_25):
    _, m = aerosonde_25
    no_rudder = LateralModel(m.airframe, m.trim, m.A, np.column_stack([m.B[:, 0], 0 * m.B[:, 0]]),
                             m.method)
    check_design(no_rudder)                    # the aileron alone still reaches every state
    dead = LateralModel(m.airframe, m.trim, m.A, np.zeros((5, 2)), m.method)
    with pytest.raises(LinearisationError) as ei:
        check_design(dead)
    msg = str(ei.value)
    assert "\n" not in msg and msg.startswith("airframe aerosonde:") and "controllable" in msg
    with pytest.raises(LinearisationError, match="not observable"):
        check_design(m, C=np.eye(5)[:1])       # beta alone does not see the heading


def test_airframe_that_does_not_trim_names_the_cause():
    with pytest.raises(TrimError) as ei:
        trim(resolve("aerosonde"), 5.0)
    msg = str(ei.value)
    assert msg.startswith("airframe aerosonde does not trim at 5 m/s: ")
    assert "\n" not in msg and "lift" in msg


def test_unknown_airframes_are_refused_in_one_line():
    for bad, frag in (("concorde-ish", "unknown"), ("jsbsim:no_such_plane", "no aircraft"),
                      ("jsbsim:../c172p", "MODEL must be")):
        with pytest.raises(AirframeError) as ei:
            resolve(bad)
        assert frag in str(ei.value) and "\n" not in str(ei.value)


# ------------------------------------------------------------------------------ flying
def test_trimmed_aerosonde_holds_level_for_10_s():
    pl = JSBSimPlant("aerosonde", PlantOptions(airspeed_m_s=25.0))
    h0, v0 = pl.telemetry().altitude_m, pl.telemetry().airspeed_m_s
    assert h0 == pytest.approx(100.0, abs=1e-6) and v0 == pytest.approx(25.0, abs=1e-6)
    worst_h = worst_v = 0.0
    for _ in range(100):
        pl.advance(np.zeros((100, 2)))
        tl = pl.telemetry()
        worst_h = max(worst_h, abs(tl.altitude_m - 100.0))
        worst_v = max(worst_v, abs(tl.airspeed_m_s - 25.0))
    assert pl.t_s == pytest.approx(10.0)
    assert worst_h < 1.0 and worst_v < 0.5 and not pl.crashed
    assert np.all(np.abs(pl.lateral()[:4]) < 0.01)


def test_autopilot_captures_new_altitude_and_airspeed():
    """The loops are real: a 10 m climb and a 2 m/s speed-up are flown and held."""
    pl = JSBSimPlant("aerosonde")
    pl.autopilot.altitude_m += 10.0
    pl.autopilot.airspeed_m_s += 2.0
    for _ in range(400):                       # 40 s
        pl.advance(np.zeros((100, 2)))
    tl = pl.telemetry()
    assert tl.altitude_m == pytest.approx(110.0, abs=1.0)
    assert tl.airspeed_m_s == pytest.approx(27.0, abs=0.5)
    assert abs(tl.climb_m_s) < 0.5


@pytest.mark.parametrize("name", ["aerosonde", "jsbsim:c172p"])
def test_positive_aileron_rolls_right(name):
    pl = JSBSimPlant(name)
    for _ in range(300):                       # 0.3 s of +0.05 rad
        pl.step(0.05, 0.0)
    v, p, r, phi, psi = pl.lateral()
    assert p > 0.05 and phi > 0.005


def test_positive_rudder_yaws_left():
    pl = JSBSimPlant("aerosonde")
    for _ in range(300):
        pl.step(0.0, 0.05)
    assert pl.lateral()[2] < -0.01


def _turbulent_run(seed: int, n: int = 3000) -> np.ndarray:
    pl = JSBSimPlant("aerosonde", PlantOptions(turbulence="moderate", wind_ne_m_s=(0.0, 5.0),
                                               seed=seed))
    out = []
    for _ in range(n // 100):
        pl.advance(np.zeros((100, 2)))
        out.append(pl.lateral())
    return np.array(out)


def test_turbulence_is_seeded():
    a, b, c = _turbulent_run(1), _turbulent_run(1), _turbulent_run(2)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    assert np.std(a[:, 0]) > 0.01                    # the gusts move the side velocity


def test_turbulence_levels_and_wind_are_set():
    pl = JSBSimPlant("aerosonde", PlantOptions(turbulence="severe", wind_ne_m_s=(3.0, -4.0)))
    f = pl.fdm
    assert f["atmosphere/turb-type"] == 3
    assert f["atmosphere/turbulence/milspec/severity"] == 6
    assert f["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] == 75.0
    assert f["atmosphere/wind-north-fps"] * FT == pytest.approx(3.0)
    assert f["atmosphere/wind-east-fps"] * FT == pytest.approx(-4.0)
    assert pl.telemetry().airspeed_m_s == pytest.approx(25.0, abs=1e-3)   # trim is air-relative
    with pytest.raises(AirframeError, match="turbulence"):
        PlantOptions(turbulence="stormy")


def test_dispersion_scales_every_coefficient_within_frac():
    af = resolve("aerosonde")
    frac = 0.2
    nominal, f0 = load_fdm(af, 1e-3)
    dispersed, factors = load_fdm(af, 1e-3, Dispersion(frac, seed=3))
    again, factors2 = load_fdm(af, 1e-3, Dispersion(frac, seed=3))
    _, other = load_fdm(af, 1e-3, Dispersion(frac, seed=4))
    assert f0 == {}
    assert factors == factors2 and factors != other
    assert len(factors) == 25                       # every <function> of every <axis>
    ks = np.array(list(factors.values()))
    assert np.all(np.abs(ks - 1.0) <= frac) and np.std(ks) > 0.01
    tp = trim(af, 25.0, fdm=nominal)
    for f in (nominal, dispersed):                  # the same held state and controls
        hold_at(f, tp.state, tp.controls)
        f["fcs/aileron-cmd-norm"] = 0.1
        f["fcs/rudder-cmd-norm"] = 0.1
        f["ic/p-rad_sec"] = 0.1
        f["ic/r-rad_sec"] = 0.1
        f["ic/q-rad_sec"] = 0.1
        f["ic/v-fps"] = 3.0
        f.run_ic()
    for name, k in factors.items():
        a, b = nominal[name], dispersed[name]
        assert a != 0.0, name
        assert b / a == pytest.approx(k, rel=1e-9), name
        assert abs(b / a - 1.0) <= frac + 1e-12


def test_dispersed_plant_trims_its_own_aircraft():
    pl = JSBSimPlant("aerosonde", PlantOptions(dispersion=0.1, seed=5))
    assert pl.dispersion_factors and max(abs(v) for v in pl.trim.residual) < 1e-6
    nominal = trim(resolve("aerosonde"), 25.0)
    assert pl.trim.alpha_rad != nominal.alpha_rad


def test_nonfinite_deflection_holds_trim_and_logs(caplog):
    pl = JSBSimPlant("aerosonde")
    with caplog.at_level("WARNING", logger="aerosonde.jsbsim"):
        for _ in range(50):
            pl.step(math.nan, 0.0)
    assert "non-finite deflection" in caplog.text
    assert pl.fdm["fcs/aileron-cmd-norm"] == pytest.approx(pl.trim.controls.aileron_norm)
    assert not pl.crashed


# ------------------------------------------------------------------------------ any airframe
def test_c172p_trims_and_linearises_with_no_hand_tuning(c172p_model):
    m = c172p_model
    tp = m.trim
    assert tp.airspeed_m_s == pytest.approx(46.2, abs=0.5)        # C_L = 0.4 cruise rule
    assert max(abs(v) for v in tp.residual) < 1e-6
    assert abs(tp.aileron_rad) > 1e-3                             # propeller torque trimmed out
    check_design(m)                                               # controllable, observable
    poles = m.poles
    dutch = poles[np.abs(poles.imag) > 1e-6]
    assert len(dutch) == 2 and np.all(dutch.real < 0)             # a damped Dutch roll
    wn = abs(dutch[0])
    zeta = -dutch[0].real / wn
    assert 0.5 < wn < 5.0 and 0.05 < zeta < 0.7
    assert m.B[1, 0] > 0 and m.B[2, 1] < 0                        # same sign conventions


def test_c172p_flies_level_under_its_autopilot():
    pl = JSBSimPlant("jsbsim:c172p")
    for _ in range(100):
        pl.advance(np.zeros((100, 2)))
    tl = pl.telemetry()
    assert abs(tl.altitude_m - pl.trim.altitude_m) < 1.0
    assert abs(tl.airspeed_m_s - pl.trim.airspeed_m_s) < 0.5
    lim_a, lim_r = pl.surface_limits_rad
    assert 0.2 < lim_a < 0.3 and 0.2 < lim_r < 0.3                # its own FCS travel


def test_user_airframe_file(tmp_path):
    """FILE.toml: [airframe] jsbsim = an aircraft file (relative to the TOML) or a JSBSim model."""
    src = resolve("aerosonde").xml
    assert src is not None                     # a JSBSim airframe has its aircraft file
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "mine.xml").write_text(src.read_text())
    f = tmp_path / "mine.toml"
    f.write_text('[airframe]\njsbsim = "mine/mine.xml"\nairspeed_m_s = 24.0\naltitude_m = 150.0\n')
    af = resolve(str(f))
    assert af.is_jsbsim and af.model == "mine" and af.default_airspeed_m_s() == 24.0
    tp = trim(af)
    assert tp.airspeed_m_s == 24.0 and tp.altitude_m == 150.0
    g = tmp_path / "cessna.toml"
    g.write_text('[airframe]\njsbsim = "c172p"\n')
    assert resolve(str(g)).xml == resolve("jsbsim:c172p").xml
    bad = tmp_path / "bad.toml"
    bad.write_text('[airframe]\njsbsim = "c172p"\nspeed = 3\n')
    with pytest.raises(AirframeError, match="unknown key airframe.speed"):
        resolve(str(bad))


def test_surfaces_model_sits_in_front_of_the_plant():
    """aerosonde.surfaces hands the plant one deflection per physics sub-step: an abrupt aileron
    bias of +0.05 rad at 0.1 s under a zero command rolls the aircraft right."""
    from aerosonde.surfaces import ABRUPT, Surfaces, substep_times
    pl = JSBSimPlant("aerosonde")
    rate_hz, n_sub = 100.0, int(round(pl.opt.physics_rate_hz / 100.0))
    surf = Surfaces((0.35, 0.35), (0.0, 0.0), pl.h_s, batch=1)
    surf.set_fault(0, ABRUPT, 0.1, p1=0.05)
    u = np.zeros((1, 2))
    for k in range(50):                                  # 0.5 s of telemetry periods
        seq = surf.deflect(substep_times(k, rate_hz, n_sub), u)   # (N, 1, 2)
        pl.advance(seq[:, 0, :])
        if k == 9:
            assert abs(pl.lateral()[1]) < 1e-3           # before onset: level
    assert pl.t_s == pytest.approx(0.5)
    assert pl.lateral()[1] > 0.05 and pl.lateral()[3] > 0.005


def test_hold_flies_exactly_what_the_same_steps_fly():
    """``JSBSimPlant.hold(a, r, n)`` (the evaluator's loop) is ``n`` calls of ``step(a, r)``:
    bit for bit the same aircraft, autopilot phase and step count, across periods whose
    deflection changes, with turbulence on and a period length the autopilot's does not
    divide."""
    opts = PlantOptions.at_sample_rate(100.0, 10, turbulence="moderate", wind_ne_m_s=(0.0, 5.0),
                                       seed=5)
    a, b = JSBSimPlant("aerosonde", opts), JSBSimPlant("aerosonde", opts)
    for k, n in enumerate((10, 10, 7, 3, 13, 10, 1, 10)):
        ail, rud = 0.02 * math.sin(0.7 * k), -0.01 * (k % 3)
        for _ in range(n):
            a.step(ail, rud)
        b.hold(ail, rud, n)
        assert np.array_equal(a.lateral(), b.lateral())
        assert a.telemetry() == b.telemetry()
        assert (a.steps, a._ap_countdown) == (b.steps, b._ap_countdown)
