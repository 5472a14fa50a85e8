"""Setpoint tracking on the nonlinear JSBSim Aerosonde (issue 14), and the detector during turns.

The core designs on the Aerosonde's level-flight trim linearisation
(``aerosonde.linearise.airframe_config``) and flies the JSBSim aircraft in-process
(``scenario.run_batch(..., flight=Flight("aerosonde"))``, calm air), 100 Hz, no fault. Profiles
(``PROFILES``):

* ``heading`` -- a 30 deg heading step every ``STEP_EVERY_S`` s from 5 s: 0 -> 30 -> 0 -> -30 ->
  0 ... deg (each a ~25-30 deg bank turn of ~3 s, then level flight on the new heading);
* ``roll`` -- a 30 deg bank held, reversed every 12 s (+30 for 6 s, then -30, +30, ...):
  continuous turning at 30 deg of bank (the heading swings ~+-80 deg, never near +-180);
* ``changes`` -- the heading-change profile of ``ftc-eval robustness``'s turn cases
  (``robustness.heading_changes``: +60, -60, 0 deg every 10 s from 1 s).

``--turbulence moderate`` flies them in Dryden moderate turbulence with the 5 m/s crosswind of
the ``aerosonde-moderate`` cases (default calm); the alarms' bank angles are printed.

Settling: within 3 deg of the setpoint ``SETTLE_S`` after each heading step, and staying there
until the next step (true heading of the aircraft). The detector is judged by its false alarms
(``fault_detected`` with no fault flown) per hour of flight of each profile.

Measured (``python tests/test_turns_jsbsim.py --hours 3 --rows 6``, 2026-12-15, default config:
the JSBSim design's Kalman residual, calm air): ``heading`` 0 false alarms in 3 h, ``roll`` 0 in
3 h. The 540 heading steps: within 3 deg after median 2.82 s, max 2.85 s, peak bank 29.4 deg.

In moderate turbulence (``--profiles changes roll --turbulence moderate --hours 1 --rows 10``,
2026-12-15): ``changes`` 25 false alarms in 1 h (channels r 11, phi 14; 20 of 25 at a bank of
20 deg or more), ``roll`` 49 in 1 h (phi 41, r 8; median bank 36 deg): turning in gusts is where
the detector still false-alarmed. Those figures are of the service before the turn kinematics
as a known input (``core.heading.TurnKinematics``), the setpoint prefilter and the looser
sideslip weight of ``[tracking]`` (README "Reference tracking": 18.5 -> 1.5 per hour in
``ftc-eval robustness``'s moderate turn case).

Before (commit 33b5820, ``--hours 0.25``): ``heading`` 272/h, ``roll`` 3504/h, every one on the
heading channel (4). Why: the linear model's heading row is kinematics, psi_dot = A[4, 2] r,
while the aircraft flies psi_dot = (q sin(phi) + r cos(phi)) / cos(theta): at 30 deg of bank r is
only cos(30) = 0.87 of the turn rate and q carries the rest. The fix
(``ftc_service.core.heading``, used by the evaluator's JSBSim vehicles here and by the service
on a JSBSim airframe): the heading the core sees is the measured psi minus the integral of the
difference (known from the measured phi, theta, q: ATTITUDE carries pitch and pitchspeed), the
heading setpoint shifted by the same offset. ``test_no_false_alarm_in_a_30_deg_heading_turn``
is its acceptance test.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import pytest

import config
from ftc_service.core.design import design
from ftc_service.evaluation.scenario import Flight, fault_rows, run_batch

pytestmark = pytest.mark.slow

RATE_HZ = 100.0
STEP_EVERY_S = 20.0
SETTLE_S = 5.0
TOL_DEG = 3.0


def aerosonde_design():
    """The 100 Hz design on the Aerosonde's trim linearisation, with the detector the service
    uses on a JSBSim airframe (``aerosonde.linearise.airframe_config``)."""
    from aerosonde.linearise import airframe_config
    return design(airframe_config(config.load(), "aerosonde").cfg, RATE_HZ)


def profile(name: str, seconds: float) -> list[tuple[float, str | None, float]]:
    """The setpoints of profile ``name`` over ``seconds`` (module docstring)."""
    out: list[tuple[float, str | None, float]] = []
    if name == "heading":
        cycle = (30.0, 0.0, -30.0, 0.0)
        t, i = 5.0, 0
        while t < seconds:
            out.append((t, "heading", float(np.radians(cycle[i % 4]))))
            t, i = t + STEP_EVERY_S, i + 1
    elif name == "changes":
        from ftc_service.evaluation.robustness import heading_changes
        out.extend(heading_changes(seconds))
    elif name == "roll":
        out.append((5.0, "roll", float(np.radians(30.0))))
        t, sign = 11.0, -1.0
        while t < seconds:
            out.append((t, "roll", float(np.radians(30.0 * sign))))
            t, sign = t + 12.0, -sign
    else:
        raise ValueError(f"unknown profile {name!r}")
    return out


class _Alarms:
    """Monitor: the channels that fired at each declaration (``run_batch`` monitors)."""

    def __init__(self):
        self.channels: list[np.ndarray] = []
        self.times: list[float] = []

        self.bank_deg: list[float] = []

    def update(self, t, res, y, x):
        det = (res.events & 1) > 0
        for j in np.nonzero(det)[0]:
            self.channels.append(res.channels[j].copy())
            self.times.append(t)
            self.bank_deg.append(float(np.degrees(x[j, 3])))
        return det


def measure(name: str, rows: int, seconds: float, seed: int = 0,
            turbulence: str = "none") -> dict:
    """Fly profile ``name`` on ``rows`` aircraft for ``seconds``: false alarms per hour, the
    settling of each heading step, peak bank, channels that fired."""
    d = aerosonde_design()
    sps = profile(name, seconds)
    mon = _Alarms()
    tr = run_batch(d, fault_rows([None] * rows), seconds, seed=seed, record=True,
                   flight=Flight("aerosonde", turbulence,
                                 (0.0, 5.0) if turbulence != "none" else (0.0, 0.0)),
                   setpoints=sps, monitors=[mon])
    t = tr.t
    psi = np.degrees(tr.rec["psi"])
    settle = []
    if name == "heading":
        for i, (ts, _, v) in enumerate(sps):
            end = sps[i + 1][0] if i + 1 < len(sps) else seconds
            win = (t >= ts) & (t < end)
            err = (psi[win] - np.degrees(v) + 180.0) % 360.0 - 180.0
            tw = t[win]
            for j in range(rows):
                bad = np.nonzero(np.abs(err[:, j]) > TOL_DEG)[0]
                settle.append(0.0 if bad.size == 0 else
                              (tw[bad[-1]] + 1.0 / RATE_HZ - ts if bad[-1] < tw.size - 1
                               else np.inf))
    hours = rows * seconds / 3600.0
    det = int(tr.detections.sum())
    ch = np.array(mon.channels) if mon.channels else np.zeros((0, d.p), bool)
    return {"profile": name, "hours": hours, "detections": det,
            "per_hour": det / hours, "settle_s": np.array(settle),
            "peak_bank_deg": float(np.degrees(np.abs(tr.rec["phi"])).max()),
            "peak_abs_psi_deg": float(np.abs(psi).max()),
            "channel_counts": ch.sum(axis=0).tolist(), "alarm_times": mon.times,
            "alarm_bank_deg": mon.bank_deg}


def measure_mismatch(rows: int = 4, seconds: float = 30.0) -> dict:
    """The one-step prediction error of the design's linear model on the true JSBSim states
    (calm air, the ``changes`` profile, the deflections flown), (x_(k+1) - A_d x_k - B_d
    delta_k) / T per state row (rate units), sign-folded by the bank at 25-35 deg of bank, and
    the fit of each row's error on its known turn term (``core.heading.turn_rate_excess``
    eqs. 4-5: coefficient 1 = the term explains it). q and theta are read where the heading
    transform reads them (``scenario.HeadingKinematics.update``)."""
    from ftc_service.core.heading import inertial_coupling, turn_rate_excess
    from ftc_service.evaluation import scenario as sc
    d = aerosonde_design()
    qt: list[np.ndarray] = []
    base = sc.HeadingKinematics

    class Recording(base):                     # type: ignore[misc,valid-type]
        def update(self, q, r, phi, theta, dt_s):
            qt.append(np.stack([q, theta], -1).copy())
            return super().update(q, r, phi, theta, dt_s)

    class States:
        def __init__(self):
            self.x: list[np.ndarray] = []

        def update(self, t, res, y, x):
            self.x.append(x.copy())
            return np.zeros(x.shape[0], bool)
    mon = States()
    sc.HeadingKinematics = Recording           # type: ignore[misc]
    try:
        tr = run_batch(d, fault_rows([None] * rows), seconds, seed=1, record=True,
                       flight=Flight("aerosonde"), setpoints=profile("changes", seconds),
                       monitors=[mon])
    finally:
        sc.HeadingKinematics = base            # type: ignore[misc]
    x, q_th, dl = np.array(mon.x), np.array(qt), tr.rec["delta"]
    T = d.model.T_s
    err = (x[1:] - (x[:-1] @ d.model.A_d.T + dl[:-1] @ d.model.B_d.T)) / T
    phi = x[:-1, :, 3]
    w = turn_rate_excess(q_th[:-1, :, 0], x[:-1, :, 2], phi, q_th[:-1, :, 1],
                         np.asarray(d.cfg.model.A, float))
    w[..., 1:3] = inertial_coupling(x[:-1, :, 1], q_th[:-1, :, 0], x[:-1, :, 2],
                                    d.cfg.model.inertia_kg_m2)
    sel = (np.degrees(np.abs(phi)) >= 25) & (np.degrees(np.abs(phi)) < 35)
    sel[:20] = False
    sg = np.sign(phi[sel])[:, None]
    out = {"bank_mean_error": (err[sel] * sg).mean(axis=0), "fit": {},
           "bank_mean_left": ((err - w)[sel] * sg).mean(axis=0)}
    for i in (0, 1, 2, 3):
        f, e = w[..., i][20:].ravel(), err[20:, :, i].ravel()
        out["fit"][i] = float(f @ e / (f @ f))
    return out


PHASES = ("level", "entry", "steady", "exit")


def turn_phase(phi_rad: np.ndarray, p_rad_s: np.ndarray) -> np.ndarray:
    """Index in :data:`PHASES` per row: level |phi| < 5 deg, steady |phi| >= 22 deg, between
    them entry (rolling into the bank, phi p > 0) or exit."""
    ph = np.degrees(np.abs(phi_rad))
    return np.where(ph < 5.0, 0, np.where(ph >= 22.0, 2, np.where(phi_rad * p_rad_s > 0, 1, 3)))


class GlrStats:
    """Monitor: the service's GLR (``Core._glr``: ``design.glr_signatures`` on the whitened
    innovations, candidate onsets every ``glr_stride`` samples over ``glr_window_s``) shadowed
    on ``res.innovation``, per turn phase (:func:`turn_phase`, true state): per signature the
    whitened statistic z = sum / sqrt(den) of its oldest candidate once at least half a window
    old (N(0, 1) on the design's own noise model: its mean x sign(phi) and std), and per row
    the largest GLR (nats) reached in each phase. The alarms of the flight: (t, row, phase,
    phi deg, SPRT channels that fired, the kind and surface named)."""

    def __init__(self, d, rows: int):
        self.d = d
        N, J = d.glr_psi.shape[0], d.glr_psi.shape[1]
        G = -(-N // d.glr_stride)
        self.N, self.G, self.J = N, G, J
        self.num = np.zeros((rows, G, J))
        self.age = np.full((rows, G), -1)
        self.k = np.zeros(rows, int)
        self.zs, self.zz = np.zeros((4, J)), np.zeros((4, J))
        self.zn = np.zeros(4)
        self.glr_max = np.zeros((rows, 4, J))
        self.alarms: list[tuple] = []

    def update(self, t, res, y, x):
        d = self.d
        eta, run = np.asarray(res.innovation), np.asarray(res.tested)
        B = eta.shape[0]
        rows = np.nonzero(run & (self.k % d.glr_stride == 0))[0]
        slot = (self.k[rows] // d.glr_stride) % self.G
        self.num[rows, slot] = 0.0
        self.age[rows, slot] = 0
        live = (self.age >= 0) & run[:, None]
        a = np.clip(self.age, 0, self.N - 1)
        num = self.num + np.einsum("bgjp,bp->bgj", d.glr_psi[a], eta)
        self.num = np.where(live[..., None], num, self.num)
        lam = np.where(live[..., None], 0.5 * self.num ** 2 / d.glr_den[a], 0.0)
        ag = np.where(live, self.age, -1)
        age = np.where(live, self.age + 1, self.age)
        self.age = np.where(age >= self.N, -1, age)
        self.k = np.where(run, self.k + 1, self.k)
        ph = turn_phase(x[:, 3], x[:, 1])
        bi = np.arange(B)
        g = np.argmax(ag, axis=1)
        z = self.num[bi, g] / np.sqrt(d.glr_den[np.clip(ag[bi, g], 0, self.N - 1)])
        full = ag[bi, g] >= self.N // 2
        sg = np.sign(x[:, 3])
        for k in range(4):
            m = (ph == k) & full
            self.zs[k] += (z[m] * sg[m, None]).sum(0)
            self.zz[k] += (z[m] ** 2).sum(0)
            self.zn[k] += m.sum()
        self.glr_max[bi, ph] = np.maximum(self.glr_max[bi, ph], lam.max(axis=1))
        for j in np.nonzero(res.events & 1)[0]:
            self.alarms.append((round(float(t), 2), int(j), PHASES[ph[j]],
                                round(float(np.degrees(x[j, 3])), 1),
                                np.nonzero(res.channels[j])[0].tolist(), int(res.kind[j]),
                                int(res.actuator[j])))
        return np.zeros(B, bool)


def glr_stats(case_name: str = "aerosonde-turns-moderate", chunks: int = 2) -> dict:
    """Fly the first ``chunks`` no-fault chunks of ``ftc-eval robustness --quick``'s case
    ``case_name`` at 100 Hz (their rows, duration and seeds: 60 rows x 15 s each) with
    :class:`GlrStats`: detections, the z statistics per phase and signature, the rows whose
    GLR passed 10 / 14 nats per phase, the alarms."""
    from ftc_service.evaluation import robustness as rb
    ci = [i for i, c in enumerate(rb.CASES) if c.name == case_name][0]
    case = rb.CASES[ci]
    su = rb.case_setup(case, config.load(), [RATE_HZ])
    d = design(su.cfg, RATE_HZ)
    assert d.glr_psi is not None, "the JSBSim designs run the GLR ([sprt] glr_nats)"
    _, rows, dur = rb.QUICK.part(case)[0][RATE_HZ]
    det, mons = 0, []
    for j in range(chunks):
        mon = GlrStats(d, rows)
        tr = rb._fly(d, case, su.cfg, fault_rows([None] * rows), dur,
                     rb._seed(0, ci, 0, 1, j), rb._draw_seed(0, ci, 1, j), monitors=[mon])
        det += int(tr.detections.sum())
        mons.append(mon)
    zn = sum(m.zn for m in mons)
    mu = sum(m.zs for m in mons) / np.maximum(zn, 1)[:, None]
    sd = np.sqrt(sum(m.zz for m in mons) / np.maximum(zn, 1)[:, None] - mu ** 2)
    gm = np.concatenate([m.glr_max for m in mons])
    names = [f"{d.cfg.sprt.glr_shapes[s // 2]}-{('aileron', 'rudder')[s % 2]}"
             for s in range(d.glr_psi.shape[1])]
    return {"case": case_name, "hours": chunks * rows * dur / 3600.0, "detections": det,
            "names": names, "z_mean_x_sign": mu, "z_std": sd, "samples": zn,
            "rows_over_10": (gm > 10).sum(axis=0), "rows_over_14": (gm > 14).sum(axis=0),
            "alarms": [(j,) + al for j, m in enumerate(mons) for al in m.alarms]}


def test_heading_step_on_jsbsim_aerosonde_settles_within_3_deg():
    """A 30 deg heading step on the nonlinear Aerosonde: within 3 deg 5 s after the step and
    staying (measured ~2.5 s), bank under 35 deg, through whatever the detector does."""
    r = measure("heading", rows=1, seconds=5.0 + STEP_EVERY_S)
    assert r["settle_s"].size == 1
    assert r["settle_s"].max() <= SETTLE_S, r
    assert r["peak_bank_deg"] < 35.0, r


def test_no_false_alarm_in_a_30_deg_heading_turn():
    """Two aircraft, a 30 deg heading step each: no false alarm (the heading kinematics taken
    out of the heading, module docstring)."""
    r = measure("heading", rows=2, seconds=5.0 + STEP_EVERY_S)
    assert r["detections"] == 0, r


def test_robustness_turn_cases_fly_the_heading_change_profile():
    """``ftc-eval robustness`` cases ``aerosonde-turns-calm`` / ``-moderate``: every flight
    tracks ``robustness.heading_changes`` (turns of ~30 deg bank both ways), the JSON names the
    profile and the |phi| limit beyond the commanded bank; a short run fills the contract."""
    from ftc_service.evaluation import robustness as rb
    sps = rb.heading_changes(31.0)
    assert [t for t, _, _ in sps] == [1.0, 11.0, 21.0]
    assert [round(float(np.degrees(v))) for _, _, v in sps] == [60, -60, 0]
    cases = {c.name: c for c in rb.CASES if c.profile}
    assert set(cases) == {"aerosonde-turns-calm", "aerosonde-turns-moderate"}
    assert cases["aerosonde-turns-moderate"].turbulence == "moderate"
    case = cases["aerosonde-turns-calm"]
    d = aerosonde_design()
    phi = rb.PhiMax(np.zeros(2))
    tr = rb._fly(d, case, d.cfg, fault_rows([None] * 2), 16.0, 0, 0, monitors=[phi],
                 record=True)
    assert np.all(np.degrees(phi.max) > 25.0), phi.max            # banked turns were flown
    psi = np.degrees(tr.rec["psi"])
    assert np.all(np.abs(psi[tr.t.searchsorted(10.9)] - 60.0) < 3.0)   # first turn done
    tiny = rb.Budget(rates_hz=(100.0,), nofault={100.0: (1, 2, 3.0)},
                     calibration={100.0: (2, 3.0)}, fault_runs={100.0: 1},
                     jsbsim_fault_chunk=9)
    res = rb.robustness(config.load(), budget=tiny, quiet=True, cases=[case.name])
    c = res["cases"][0]
    assert c["profile"] == "heading-changes"
    assert c["phi_limit_deg"] == rb.PHI_LIMIT_DEG + rb.TURN_BANK_DEG
    assert [f["scenario"] for f in c["faults"]] == list(rb.FAULTS)
    assert isinstance(c["false_alarms"], int) and c["no_fault_hours"] > 0


if __name__ == "__main__":             # the long measurement of the module docstring
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=0.5, help="flight hours per profile")
    ap.add_argument("--rows", type=int, default=4)
    ap.add_argument("--profiles", nargs="+", default=["heading", "roll"],
                    choices=["heading", "roll", "changes"])
    ap.add_argument("--turbulence", default="none", choices=["none", "light", "moderate"])
    ap.add_argument("--mismatch", action="store_true",
                    help="print the linear model's one-step error in calm banked turns")
    ap.add_argument("--glr-stats", action="store_true",
                    help="the GLR's whitened statistics per turn phase on ftc-eval robustness's "
                         "no-fault chunks of --case (GlrStats)")
    ap.add_argument("--case", default="aerosonde-turns-moderate")
    ap.add_argument("--chunks", type=int, default=2, help="with --glr-stats: 0.25 h each")
    a = ap.parse_args()
    if a.glr_stats:
        t0 = time.time()
        gs = glr_stats(a.case, a.chunks)
        print(f"{gs['case']} {gs['hours']:.2f} h (ftc-eval robustness --quick's first "
              f"{a.chunks} no-fault chunks at 100 Hz): {gs['detections']} false alarms "
              f"[{time.time() - t0:.0f} s wall]")
        for k, ph in enumerate(PHASES):
            print(f"  {ph:6s} ({int(gs['samples'][k])} samples) z mean x sign(phi) / std: "
                  + ", ".join(f"{nm} {m:+.3f} / {v:.3f}" for nm, m, v in
                              zip(gs["names"], gs["z_mean_x_sign"][k], gs["z_std"][k],
                                  strict=True))
                  + "; rows with GLR > 10 / 14 nats: "
                  + ", ".join(f"{nm} {int(o10)} / {int(o14)}" for nm, o10, o14 in
                              zip(gs["names"], gs["rows_over_10"][k], gs["rows_over_14"][k],
                                  strict=True)))
        for al in gs["alarms"]:
            print("  alarm (chunk, t s, row, phase, phi deg, SPRT channels, kind, surface):", al)
        raise SystemExit(0)
    if a.mismatch:
        mm = measure_mismatch()
        e = mm["bank_mean_error"]
        print("one-step error of the linear model at 25-35 deg of bank (x sign(phi)): "
              + ", ".join(f"{n} {v:+.4f}" for n, v in zip(("v m/s^2", "p rad/s^2",
                                                             "r rad/s^2", "phi rad/s",
                                                             "psi rad/s"), e, strict=True))
              + f"; fitted coefficient of eq. (4) on the v row {mm['fit'][0]:.3f}, of eq. (5)"
              f" on the phi row {mm['fit'][3]:.3f}, of eq. (7) on the p row "
              f"{mm['fit'][1]:.3f} and the r row {mm['fit'][2]:.3f}; left with them: "
              + ", ".join(f"{v:+.4f}" for v in mm["bank_mean_left"]))
        raise SystemExit(0)
    secs = 3600.0 * a.hours / a.rows
    for prof in a.profiles:
        t0 = time.time()
        o = measure(prof, a.rows, secs, seed=1, turbulence=a.turbulence)
        st = o["settle_s"]
        fin = st[np.isfinite(st)]
        line = (f"{prof:8s} {o['hours']:.2f} h: "
                f"{o['detections']} false alarms ({o['per_hour']:.0f}/h), peak bank "
                f"{o['peak_bank_deg']:.1f} deg, |psi| <= {o['peak_abs_psi_deg']:.0f} deg, "
                f"channels fired {o['channel_counts']}")
        if st.size:
            line += (f"; heading steps {st.size}: within 3 deg after median "
                     f"{np.median(fin):.2f} s, max {st.max():.2f} s, "
                     f"{int((st <= SETTLE_S).sum())}/{st.size} within {SETTLE_S:g} s")
        if o["alarm_bank_deg"]:
            bank = np.abs(o["alarm_bank_deg"])
            line += (f"; alarms at |bank| median {np.median(bank):.0f} deg (min "
                     f"{bank.min():.0f}, {int((bank >= 20).sum())}/{bank.size} at >= 20 deg)")
        print(line + f" [{time.time() - t0:.0f} s wall]", flush=True)
