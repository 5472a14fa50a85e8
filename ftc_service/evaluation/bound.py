"""The full-information detection-delay bound (issue 12 "Targets").

An omniscient detector knows the plant's linear model, the turbulence model, the sensor noise
and the fault's signature; it runs the steady-state Kalman predictor of the lateral model
augmented with the MIL-F-8785C Dryden gust states and the optimal (Neyman-Pearson) sequential
test for the known signature. Its *mean* evidence reaching a threshold h (ln 1e9 = 20.7 nats)
is the delay no detector of the same measurements can beat on average: the physical limit the
measured delays are set beside.

Plant (state order [v, p, r, phi, psi], v the air-relative side velocity as the linearisation's,
inputs [aileron, rudder] rad). With the inertial side velocity v_i = v + v_g as the state, the
aerodynamics see the air-relative v_i - v_g, p - p_g, r - r_g, the kinematics the inertial
values, and the sideslip vane measures the air-relative beta (Etkin & Reid 1996 sec. 13; Beard
& McLain 2012 sec. 4.4)::

    x' = A x + B (u + f) - a_v v_g - a_p p_g - a_r r_g + E n        (x = [v_i, p, r, phi, psi])
    y  = C x - c_v v_g + e,                  e ~ N(0, R), R = diag(sensor_noise.std^2)

with a_v = A[:, 0] (only aerodynamic terms depend on v), a_p = [0, A11, A21, 0, 0] and
a_r = [0, A12, A22, 0, 0] (the roll and yaw damping and cross derivatives; the side force of p
and r, zero for the Aerosonde, and the kinematic -u0 r, g phi terms are not gust terms),
c_v = C[:, 0]. ``E n`` is the configured modelled disturbance (the linear plants; JSBSim's only
disturbance is its atmosphere).

Gusts (MIL-F-8785C, low altitude h < 1000 ft, SI units; :func:`dryden_lateral`)::

    sigma_w = 0.1 W20,  sigma_v = sigma_w / (0.177 + 0.000823 h_ft)^0.4
    L_v = h / (0.177 + 0.000823 h_ft)^1.2,  L_w = h
    v_g = H_v w_v,  H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) L_v s / V) / (1 + L_v s / V)^2
    p_g = H_p w_p,  H_p(s) = sigma_w sqrt(0.8 / V) (pi / (4 b))^(1/6)
                              / (L_w^(1/3) (1 + 4 b s / (pi V)))
    r_g = H_r v_g,  H_r(s) = (s / V) / (1 + 3 b s / (pi V))

driven by independent white noises w_v, w_p of two-sided intensity pi (the convention of the
milspec's spectra, sigma^2 = integral_0^inf Phi(Omega) dOmega; :func:`dryden_lateral` checks
var(v_g) = sigma_v^2). W20 = 15 / 30 / 45 kt (light / moderate / severe; JSBSim's 25 / 50 /
75 ft/s), b the wing span.

The augmented continuous system z = [x, gust states] is discretised exactly at T (ZOH for u,
Van Loan for the noise: Q_d = int_0^T e^(F s) G W G' e^(F' s) ds; the modelled disturbance held
per sample with variance psd / T as the simulator draws it). The steady-state predictor
(:func:`kalman_predictor`, DARE) has gain K = F_d P C_z' S^-1, S = C_z P C_z' + R. An additive
surface fault f_k (rad, held over period k) leaves the innovations white with covariance S and
mean mu_k = C_z s_k, where the signature obeys s_{k+1} = (F_d - K C_z) s_k + G_u f_k,
s_0 = 0 (G_u = [B_d; 0]). The log-likelihood ratio of the known signature,
sum_j (mu_j' S^-1 e_j - mu_j' S^-1 mu_j / 2), has mean

    D_k = 1/2 sum_{j <= k} mu_j' S^-1 mu_j

(half the cumulative signal-to-noise ratio). The bound is k T at the first k with D_k >= h
(:func:`delay_bound`; a fault at onset shows in the next sample, so T is a hard floor). For
additive faults (abrupt bias, drift = ``incipient`` ramp) the signature is known in advance
(:func:`fault_input`, the mean of f over each period); for stuck / float / loss it depends on
the flown command, so it is computed per run, online (:class:`InfoBound`).

``python -m ftc_service.evaluation.bound`` (or ``ftc-eval robustness --bound``) prints the table
of issue 12 (turbulence none / light / moderate / severe x aileron abrupt 0.05, 0.1, drift 0.05,
rudder abrupt 0.1) on the JSBSim Aerosonde's linearisation at V = 23 m/s, h = 100 m.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

import config

__all__ = ["TURBULENCE_W20_KT", "THRESHOLD_NATS", "Gusts", "Predictor", "dryden_lateral",
           "lateral_predictor", "design_predictor", "kalman_predictor", "fault_input",
           "delay_bound", "bound_table", "issue_table", "InfoBound"]

KT = 0.514444                 # m/s per knot
FT = 0.3048                   # m per ft
TURBULENCE_W20_KT = {"none": 0.0, "light": 15.0, "moderate": 30.0, "severe": 45.0}
THRESHOLD_NATS = math.log(1e9)          # the issue's threshold
ISSUE_FAULTS = ("aileron:abrupt@0:magnitude=0.05", "aileron:abrupt@0:magnitude=0.1",
                "aileron:incipient@0:rate=0.05", "rudder:abrupt@0:magnitude=0.1")
# issue 12's table (ms, 100 Hz), rows none/light/moderate/severe, columns ISSUE_FAULTS
ISSUE_TABLE_MS = {"none": (10, 10, 120, 20), "light": (20, 10, 480, 20),
                  "moderate": (50, 10, 490, 20), "severe": (60, 20, 500, 20)}


@dataclass(frozen=True)
class Gusts:
    """A continuous gust model: g' = Ag g + Bg w, [v_g, p_g, r_g] = Cg g (m/s, rad/s, rad/s),
    w white with two-sided intensity matrix W. ``sigma_v_m_s``, ``sigma_w_m_s``, ``L_v_m``,
    ``L_w_m`` the milspec's intensities and scales."""
    Ag: np.ndarray
    Bg: np.ndarray
    Cg: np.ndarray
    W: np.ndarray
    sigma_v_m_s: float
    sigma_w_m_s: float
    L_v_m: float
    L_w_m: float


def dryden_lateral(w20_kt: float, airspeed_m_s: float, altitude_m: float, span_m: float
                   ) -> Gusts:
    """The lateral Dryden gusts of MIL-F-8785C at low altitude (module docstring) as a state
    model with states [v_g filter (2), p_g, r_g high-pass]. ``w20_kt`` the wind at 20 ft (kt)."""
    V, b = float(airspeed_m_s), float(span_m)
    h_ft = min(max(altitude_m / FT, 10.0), 1000.0)
    k = 0.177 + 0.000823 * h_ft
    sw = 0.1 * w20_kt * KT
    sv = sw / k ** 0.4
    Lv = h_ft / k ** 1.2 * FT
    Lw = h_ft * FT
    a = Lv / V
    # H_v = K (1 + sqrt(3) a s) / (1 + a s)^2 in controllable canonical form
    K = sv * math.sqrt(Lv / (math.pi * V))
    Av = np.array([[0.0, 1.0], [-1.0 / a ** 2, -2.0 / a]])
    Bv = np.array([0.0, 1.0])
    Cv = K / a ** 2 * np.array([1.0, math.sqrt(3.0) * a])
    tp = 4.0 * b / (math.pi * V)                          # p_g lag, s
    Kp = sw * math.sqrt(0.8 / V) * (math.pi / (4.0 * b)) ** (1.0 / 6.0) / Lw ** (1.0 / 3.0)
    tr = 3.0 * b / (math.pi * V)                          # r_g high-pass, s
    # states [g1, g2, p_g, q] with q' = (v_g - q) / tr, r_g = (v_g - q) / (V tr)
    Ag = np.zeros((4, 4))
    Ag[:2, :2] = Av
    Ag[2, 2] = -1.0 / tp
    Ag[3, :2] = Cv / tr
    Ag[3, 3] = -1.0 / tr
    Bg = np.zeros((4, 2))
    Bg[:2, 0] = Bv
    Bg[2, 1] = Kp / tp
    Cg = np.zeros((3, 4))
    Cg[0, :2] = Cv
    Cg[1, 2] = 1.0
    Cg[2, :2] = Cv / (V * tr)
    Cg[2, 3] = -1.0 / (V * tr)
    W = math.pi * np.eye(2)
    g = Gusts(Ag, Bg, Cg, W, sv, sw, Lv, Lw)
    if sw > 0:
        P = sla.solve_continuous_lyapunov(Ag, -Bg @ W @ Bg.T)
        var_v = float(Cg[0] @ P @ Cg[0])
        if not math.isclose(var_v, sv ** 2, rel_tol=1e-6):
            raise AssertionError(f"Dryden v_g variance {var_v:.6g} != sigma_v^2 {sv ** 2:.6g}")
    return g


@dataclass(frozen=True)
class Predictor:
    """A steady-state Kalman predictor's fault-signature dynamics: s' = Phi s + Gu f,
    mu = C s, innovation covariance S (``Sinv`` its inverse), sample period T_s, state
    dimension n; ``what`` says what it models."""
    Phi: np.ndarray
    Gu: np.ndarray
    C: np.ndarray
    Sinv: np.ndarray
    T_s: float
    what: str

    @property
    def n(self) -> int:
        return self.Phi.shape[0]


def kalman_predictor(F: np.ndarray, Q: np.ndarray, Cz: np.ndarray, R: np.ndarray,
                     Gu: np.ndarray, T_s: float, what: str) -> Predictor:
    """The steady-state predictor of x_{k+1} = F x_k + w_k (cov Q), y_k = Cz x_k + e_k (cov R)
    (DARE for the prediction covariance P; K = F P Cz' S^-1, Phi = F - K Cz)."""
    n = F.shape[0]
    Qr = 0.5 * (Q + Q.T) + 1e-14 * np.eye(n)           # a floor for modes with no noise
    P = sla.solve_discrete_are(F.T, Cz.T, Qr, R)
    S = Cz @ P @ Cz.T + R
    Sinv = np.linalg.inv(S)
    K = F @ P @ Cz.T @ Sinv
    return Predictor(F - K @ Cz, Gu, Cz, 0.5 * (Sinv + Sinv.T), float(T_s), what)


def _van_loan(F: np.ndarray, GWG: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^(F T), int_0^T e^(F s) GWG e^(F' s) ds)."""
    n = F.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -F
    M[:n, n:] = GWG
    M[n:, n:] = F.T
    E = sla.expm(M * T)
    Fd = E[n:, n:].T
    return Fd, Fd @ E[:n, n:]


def lateral_predictor(A, B, C, sensor_std, rate_hz: float, turbulence: str = "none",
                      airspeed_m_s: float = 23.0, altitude_m: float = 100.0,
                      span_m: float = 2.8956, E=None, psd=None) -> Predictor:
    """The full-information predictor of the lateral model (A, B, C) with the Dryden gusts of
    ``turbulence`` (a key of :data:`TURBULENCE_W20_KT`) at ``airspeed_m_s``, ``altitude_m``
    and wing span ``span_m``, sensor noise std per output ``sensor_std`` (per sample), and
    optionally the modelled disturbance E (n, q) with two-sided psd (q,) held per sample."""
    A, B, C = (np.asarray(M, float) for M in (A, B, C))
    n = A.shape[0]
    T = 1.0 / float(rate_hz)
    w20 = TURBULENCE_W20_KT[turbulence]
    if w20 > 0:
        g = dryden_lateral(w20, airspeed_m_s, altitude_m, span_m)
        ng = g.Ag.shape[0]
        a_v = A[:, 0]
        a_p = np.zeros(n)
        a_p[1:3] = A[1:3, 1]
        a_r = np.zeros(n)
        a_r[1:3] = A[1:3, 2]
        Gx = -np.column_stack([a_v, a_p, a_r])          # (n, 3) on [v_g, p_g, r_g]
        F = np.zeros((n + ng, n + ng))
        F[:n, :n] = A
        F[:n, n:] = Gx @ g.Cg
        F[n:, n:] = g.Ag
        Gw = np.vstack([np.zeros((n, 2)), g.Bg])
        Cz = np.hstack([C, -np.outer(C[:, 0], g.Cg[0])])
        GWG = Gw @ g.W @ Gw.T
    else:
        ng = 0
        F, Cz, GWG = A, C, np.zeros((n, n))
    N = n + ng
    Fd, Qd = _van_loan(F, GWG, T)
    # ZOH of the surfaces (and of the modelled disturbance)
    Bz = np.vstack([B, np.zeros((ng, B.shape[1]))])
    Mz = np.zeros((N + 2, N + 2))
    Mz[:N, :N] = F
    Mz[:N, N:] = Bz
    Gu = sla.expm(Mz * T)[:N, N:]
    what = f"lateral model + Dryden {turbulence}" if w20 > 0 else "lateral model, no gusts"
    if E is not None and psd is not None and np.any(np.asarray(psd) > 0):
        E = np.asarray(E, float)
        Ez = np.vstack([E, np.zeros((ng, E.shape[1]))])
        Me = np.zeros((N + E.shape[1],) * 2)
        Me[:N, :N] = F
        Me[:N, N:] = Ez
        Ed = sla.expm(Me * T)[:N, N:]
        Qd = Qd + Ed @ np.diag(np.asarray(psd, float) / T) @ Ed.T
        what += " + modelled disturbance"
    R = np.diag(np.asarray(sensor_std, float) ** 2)
    return kalman_predictor(Fd, Qd, Cz, R, Gu, T, what)


def design_predictor(design) -> Predictor:
    """The predictor of a design's nominal Kalman filter (``design.bank[0]``: A_d, M, C, S; it
    sees the configured disturbance as process noise): Phi = A_d (I - M C)."""
    b0 = design.bank[0]
    n = design.model.n
    Phi = b0.A[:n, :n] @ (np.eye(n) - b0.M[:n] @ b0.C[:, :n])
    return Predictor(Phi, design.model.B_d, b0.C[:, :n], np.linalg.inv(b0.S), design.T_s,
                     "the design's nominal Kalman filter")


def fault_input(spec: config.FaultSpec, T_s: float, periods: int) -> np.ndarray | None:
    """(periods, 2) the additive surface fault f_k (rad) over the periods after onset (the
    period mean of a ramp) for ``abrupt`` and ``incipient``; None for the kinds whose effect
    depends on the flown command. Surface limits are not applied (a bound)."""
    f = np.zeros((periods, 2))
    j = spec.actuator_index
    if spec.kind == "abrupt":
        f[:, j] = spec.param("magnitude")
    elif spec.kind == "incipient":
        f[:, j] = spec.param("rate") * (np.arange(periods) + 0.5) * T_s
    else:
        return None
    return f


def delay_bound(pred: Predictor, f: np.ndarray, threshold: float = THRESHOLD_NATS
                ) -> float | None:
    """k T at the first sample k >= 1 after onset with D_k >= threshold (module docstring), for
    the fault input f (periods, 2) starting at sample 0; None if not reached within it."""
    s = np.zeros(pred.n)
    D = 0.0
    for k in range(1, f.shape[0] + 1):
        s = pred.Phi @ s + pred.Gu @ f[k - 1]
        mu = pred.C @ s
        D += 0.5 * float(mu @ pred.Sinv @ mu)
        if D >= threshold:
            return k * pred.T_s
    return None


def bound_table(pred_by_level: dict, specs, horizon_s: float = 5.0,
                threshold: float = THRESHOLD_NATS) -> dict:
    """{level: {spec: bound s or None}} for the additive fault SPECs ``specs``."""
    out = {}
    for lvl, pred in pred_by_level.items():
        K = int(round(horizon_s / pred.T_s))
        row = {}
        for s in specs:
            f = fault_input(config.parse_fault_spec(s), pred.T_s, K)
            row[s] = None if f is None else delay_bound(pred, f, threshold)
        out[lvl] = row
    return out


def aerosonde_model(cfg: config.Config, airspeed_m_s: float):
    """(A, B, C, span m, trim) of the JSBSim Aerosonde's lateral linearisation at
    ``airspeed_m_s``, C = diag(1/V, 1, 1, 1, 1) (``aerosonde.linearise.airframe_config``)."""
    from aerosonde.airframe import load_fdm, resolve
    from aerosonde.linearise import linearise
    af = resolve("aerosonde")
    fdm, _ = load_fdm(af, 1.0 / 120.0)
    m = linearise(af, airspeed_m_s, fdm=fdm)
    C = np.eye(5)
    C[0, 0] = 1.0 / m.trim.airspeed_m_s
    return m.A, m.B, C, float(fdm["metrics/bw-ft"]) * FT, m.trim


def issue_table(cfg: config.Config, rate_hz: float = 100.0, airspeed_m_s: float = 23.0,
                altitude_m: float = 100.0, threshold: float = THRESHOLD_NATS) -> dict:
    """Issue 12's bound table recomputed: the JSBSim Aerosonde's lateral linearisation at
    ``airspeed_m_s`` (trim altitude 100 m, the default), sensor noise as configured, Dryden
    none / light / moderate / severe at ``altitude_m``, threshold ln 1e9; beside the issue's."""
    A, B, C, span, tp = aerosonde_model(cfg, airspeed_m_s)
    preds = {lvl: lateral_predictor(A, B, C, cfg.sensor_noise.std, rate_hz, lvl,
                                    tp.airspeed_m_s, altitude_m, span)
             for lvl in TURBULENCE_W20_KT}
    tab = bound_table(preds, ISSUE_FAULTS, threshold=threshold)
    return {"rate_hz": rate_hz, "airspeed_m_s": tp.airspeed_m_s, "altitude_m": altitude_m,
            "span_m": span, "threshold_nats": threshold,
            "sensor_noise_std": list(cfg.sensor_noise.std), "faults": list(ISSUE_FAULTS),
            "bound_s": {lvl: [tab[lvl][s] for s in ISSUE_FAULTS] for lvl in tab},
            "issue_ms": {lvl: list(v) for lvl, v in ISSUE_TABLE_MS.items()}}


def issue_table_lines(t: dict) -> list[str]:
    """Markdown: ours (the issue's) in ms per level and fault."""
    def ms(v):
        return "not reached" if v is None else f"{1e3 * v:.0f}"
    names = [s.split("@")[0].replace(":", " ").replace("incipient", "drift") + " "
             + s.split("=")[-1] for s in t["faults"]]
    lines = ["| turbulence | " + " | ".join(names) + " |",
             "|---|" + "---|" * len(names)]
    for lvl, row in t["bound_s"].items():
        lines.append(f"| {lvl} | " + " | ".join(f"{ms(v)} ({i})" for v, i
                                                  in zip(row, t["issue_ms"][lvl], strict=True))
                     + " |")
    return lines


class InfoBound:
    """Full-information delay bound per row of a batch, computed online (``run_batch``
    monitor): the fault's actual input f_k = (mean deflection - command) over each period, from
    the surfaces of the vehicle ``run_batch`` flies (same faults, same commands), drives the
    predictor's signature (module docstring). ``predictor``: default the design's nominal
    Kalman filter (:func:`design_predictor`); ``threshold`` default the service's SPRT upper
    threshold. ``bound_s`` (B,): delay, nan if not reached."""

    def __init__(self, design, faults, substeps: int = 10, threshold: float | None = None,
                 predictor: Predictor | None = None):
        from .scenario import vehicle
        self.pred = predictor or design_predictor(design)
        self.T = design.T_s
        self.h = design.sprt.upper if threshold is None else threshold
        self.faults = faults
        self.vehicle = vehicle(design, faults, substeps)
        B = faults.actuator.shape[0]
        self.sig = np.zeros((B, self.pred.n))
        self.D = np.zeros(B)
        self.bound_s = np.full(B, np.nan)

    def update(self, t, res, y, x):
        fr, p = self.faults, self.pred
        mu = self.sig @ p.C.T
        self.D += 0.5 * np.einsum("bi,ij,bj->b", mu, p.Sinv, mu)
        new = np.isnan(self.bound_s) & (self.D >= self.h) & (t > fr.onset_s)
        self.bound_s[new] = t - fr.onset_s[new]
        u = res.u
        first, rows, seq = self.vehicle.surfaces.period(self.vehicle.times(int(round(t / self.T))),
                                                        u)
        f = first - u
        if rows.size:
            f[rows] = seq.mean(axis=0) - u[rows]
        self.sig = self.sig @ p.Phi.T + f @ p.Gu.T
        return np.zeros(fr.actuator.shape[0], bool)


def main(argv=None) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="python -m ftc_service.evaluation.bound",
                                 description="issue 12's full-information bound table")
    ap.add_argument("--config")
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--airspeed", type=float, default=23.0)
    a = ap.parse_args(argv)
    t = issue_table(config.load(a.config), a.rate, a.airspeed)
    print(f"Full-information bound, ms (issue 12's in brackets): JSBSim Aerosonde "
          f"linearised at {t['airspeed_m_s']:g} m/s, Dryden at {t['altitude_m']:g} m, span "
          f"{t['span_m']:.3f} m, {t['rate_hz']:g} Hz, sensor noise {t['sensor_noise_std']}, "
          f"threshold {t['threshold_nats']:.1f} nats")
    for line in issue_table_lines(t):
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
