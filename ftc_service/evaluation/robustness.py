"""``ftc-eval robustness``: the detector on plants that are not its design model (issue 12).

Every case flies B Monte Carlo rows through the same batch-shaped :class:`~ftc_service.core.Core`
as the service (``scenario.run_batch``), the core designed on the configured model and never
told the case. Cases (:data:`CASES`, INTERFACES.md "Airframes"):

* ``nominal`` -- the flown plant is the design model (``thesis`` airframe);
* ``linear-dispersion-0.1`` / ``-0.2`` -- every row its own plant: every nonzero entry of A and
  B times 1 + U(-f, f) (``aerosonde.dispersion.disperse_linear``, row i drawn from
  ``dispersion_rng(seed_i)``, the same draw ``ftc-sim --dispersion f --seed seed_i`` flies);
* ``linear-gust`` -- gusts outside span(E), white, held per period: a side-velocity gust
  v_g of psd 1e-3 (m/s)^2 s and a rolling gust p_g of psd 2e-4 (rad/s)^2 s
  (``aerosonde.dispersion.GUSTS``);
* ``aerosonde-calm``, ``aerosonde-moderate`` (Dryden moderate, 5 m/s crosswind from the west),
  ``aerosonde-moderate-dispersion-0.1`` (and every aerodynamic coefficient of each row's
  aircraft x 1 + U(-0.1, 0.1)) -- the nonlinear JSBSim Aerosonde (``scenario.Flight``, one
  aircraft per row, seeded per row), JSBSim at ``JSBSIM_PHYSICS_HZ`` (1 kHz) at every rate; the
  service designs on the trim linearisation (``aerosonde.linearise.airframe_config``: its
  ``[robust]`` and disturbance model, whatever the core then does), never told the case;
* ``aerosonde-turns-calm``, ``aerosonde-turns-moderate`` (Dryden moderate, 5 m/s crosswind) --
  the JSBSim Aerosonde flying the heading-change profile (:func:`heading_changes`, issue 14:
  heading setpoints of +60, -60, 0 deg every ``TURN_EVERY_S`` s from ``TURN_FIRST_S`` s, so
  every row banks ~30 deg in sustained turns both ways and reverses; the fault rows' onset falls
  in the first turn) in every flight of the case: the false alarms per hour are those of a
  turning aircraft, where the trim linearisation's mismatch is largest. Their |phi| after a
  fault is judged against ``PHI_LIMIT_DEG`` beyond the commanded bank (``TURN_BANK_DEG``);
* ``aerosonde-moderate-headwind`` -- ``aerosonde-moderate`` flown into a 5 m/s wind from the
  north (the heading the rows hold): JSBSim rotates its rotary gusts by the wind's azimuth
  (``python -m aerosonde.gust_axes``), so along the wind the body roll gust is the milspec's
  low-pass xi_p and the yaw gust the side gust's rate, across it (the other cases) the
  vertical and longitudinal gusts' rates; the design is the same for both (the heading-vs-wind
  dependence of the gust model measured as a case).

Measure one case quickly: ``ftc-eval robustness --quick --case aerosonde-moderate --rates 100``
(``--case`` repeatable), ``--jobs 2`` or ``--scheduler ADDR`` to spread the chunks.
``--bound`` prints issue 12's bound table (:mod:`.bound`).

Per case and rate (100 / 250 / 1000 Hz) three kinds of batches:

1. calibration no-fault rows (their own seeds and dispersion draws): the largest fixed-threshold
   and CUSUM statistics, which become those detectors' thresholds (zero alarms there; the same
   calibration as ``ftc-eval campaign``, here per case: each baseline is given the case's
   plant family, the service is not);
2. no-fault rows (fresh seeds and draws): alarm events of every detector, and of the service's
   SPRT along its threshold sweep (``baselines.MainSprt``, the core's own bound); fraction of
   time a fault is declared;
3. fault rows (:data:`FAULTS`, onset ``ONSET_S``, fresh draws), flown twice on the same noise:
   with FTC (the service: delay, isolation at the end of the classification window and at
   declaration; the largest |phi| over RECOVERY_S after onset, and whether it stays within
   PHI_LIMIT_DEG (10 deg) in the runs the core did not call unrecoverable), and with the
   nominal LQG held (the baselines and the threshold sweeps: a
   vehicle with only that detector flies the nominal LQG), with the full-information bound
   (:class:`.bound.InfoBound`: the steady-state Kalman predictor of the case's modelled plant
   -- linear cases the design model with their gusts as process noise, JSBSim cases the trim
   linearisation with the gust states JSBSim flies (``Case.gust_axes``: its MIL-F-8785C forms
   rotated by the wind's azimuth; across the wind the roll and yaw gusts are the vertical and
   longitudinal gusts' rates) and, beside it, with MIL-F-8785C's gusts as written --
   threshold ln 1e9); issue 12's target: the median delay within ``BOUND_FACTOR`` (1.5) x
   the bound.

The chunks run in two stages: the calibration chunks and the FTC fault flights (which use no
calibrated threshold) first, then the no-fault chunks and the nominal fault flights with the
thresholds the calibration gave.

Definitions as in ``campaign``: delay = first alarm after onset - onset (one sample T is a hard
lower bound); missed = nothing within ``WINDOW_S``; false alarms per hour = alarm events in the
no-fault rows / their simulated hours. Detectors: ``ftc`` (the service), ``thesis_sprt``
(thesis 7.2.1: one-sided SPRT, alpha = beta = 0.2, M = 1 sigma, on the raw residual over its
sensor-noise-only stationary std: its E, its SPRT), ``fixed_threshold``, ``cusum`` (k = 0.5),
``px4_attitude`` (|phi| > 60 deg for 0.3 s).

``--json`` prints ``{"cases": [...], ...}``; each case (one per name and rate) has the
INTERFACES keys ``name``, ``airframe``, ``turbulence``, ``wind``, ``dispersion``,
``no_fault_hours``, ``false_alarms``, ``false_alarms_per_hour``, ``faults`` [{``scenario``,
``runs``, ``detected_frac``, ``delay_s_median``, ``delay_s_p95``, ``isolation_right_frac``}]
(the service), plus ``rate_hz``, ``available``, ``note``, ``gusts``, ``declared_frac``,
``calibration_hours``, ``rows_with_false_alarm_frac``, ``no_fault_hours_asked`` (the budget's;
more than ``no_fault_hours`` only when ``--time-limit`` stopped the run: ``note`` says so),
``bound_model`` (what the case's bound models), JSBSim cases ``trim`` {``airspeed_m_s``,
``altitude_m``, ``span_m``} and ``jsbsim_physics_hz``; per fault
``isolation_right_at_declaration_frac``, ``kind_right_at_declaration_frac`` (the kind the
first declaration named is the fault's: abrupt, incipient, stuck, loss), ``pre_onset_alarms``,
``bound_s_median`` (the case's plant's bound, median over the runs),
``bound_s_median_milspec`` (JSBSim cases: with MIL-F-8785C's gusts as written),
``bound_target_s`` (``BOUND_FACTOR`` 1.5 x the bound), ``within_bound_target``,
``issue_target_s`` and ``issue_target_met`` (issue 12's absolute targets of ``KEY_FAULTS``),
``unrecoverable_frac``, ``phi_max_deg_median``, ``phi_max_deg_max``, ``phi_within_limit_frac``
(the recoverable runs), ``second_surface_named_frac`` (the runs in which the core listed both
surfaces among its faults after this single one: a spurious pair, ``[isolation] second_fault``);
``pairs`` [{``scenario`` (:data:`PAIR_FAULTS`, two SPECs joined by " + "), ``runs``,
``detected_frac`` (the first fault, within ``WINDOW_S``), ``both_named_frac`` (both surfaces
among the core's faults at some sample), ``both_named_at_end_frac`` (still at the end, RECOVERY_S
after onset), ``second_delay_s_median``, ``second_delay_s_p95`` (from the second fault's onset
to both named), ``pair_model_at_end_frac`` (the pair's bank model flying at the end),
``unrecoverable_frac``, ``phi_max_deg_median``, ``phi_max_deg_max``, ``phi_within_limit_frac``
(from the first onset, the recoverable runs)}] (FTC flights only, seeds of their own);
``baselines`` {detector: {``threshold``, ``false_alarms``, ``false_alarms_per_hour``,
``faults`` [{``scenario``, ``runs``, ``detected_frac``, ``delay_s_median``, ``delay_s_p95``}]}};
``roc`` {detector: {``levels``, ``level_unit``, ``fa_per_hour``, ``detected_frac``}}.
Top level: ``detector_config`` (the given configuration's) and ``detector_config_by_case``
(what each case's design ran: a JSBSim case the airframe's).
"""
from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, fields, replace

import numpy as np

import config
from aerosonde.dispersion import GUSTS, PlantVariant, linear_variants

from ..core import sprt
from ..core.design import Design, design
from ..core.engine import EVENT_DETECTED
from ..core.isolation import KINDS
from . import baselines as bl
from . import cli_common as common
from .bound import (
    ISSUE_TARGETS_S,
    MILSPEC,
    GustAxes,
    InfoBound,
    Predictor,
    design_predictor,
    lateral_predictor,
)
from .executor import Progress, open_executor
from .scenario import Flight, fault_rows, parse_scenario, run_batch

__all__ = ["Case", "CASES", "FAULTS", "Budget", "FULL", "QUICK", "CaseSetup", "case_setup",
           "select_cases", "jsbsim_substeps", "case_plant", "robustness", "print_table",
           "summary_table", "fault_table", "key_table", "target_table", "BOUND_FACTOR",
           "write_report", "add_arguments", "run_cli", "ONSET_S", "WINDOW_S", "RECOVERY_S",
           "PHI_LIMIT_DEG", "heading_changes", "PAIR_FAULTS", "pair_table",
           "TURN_FIRST_S", "TURN_EVERY_S", "TURN_HEADINGS_DEG", "TURN_BANK_DEG"]

ONSET_S = 2.0                  # fault onset in the fault rows, s
WINDOW_S = 2.5                 # detection window after onset, s
BOUND_THRESHOLD = math.log(1e9)   # the issue's full-information bound threshold, nats
# the heading-change profile of the turn cases (issue 14; ftc_service.core.lqg "Tracking")
TURN_FIRST_S = 1.0             # first heading setpoint, s (before the fault rows' ONSET_S)
TURN_EVERY_S = 10.0            # a new heading setpoint every ..., s
TURN_HEADINGS_DEG = (60.0, -60.0, 0.0)   # cycled: right 60, left 120, right 60 deg, ...
TURN_BANK_DEG = 30.0           # the bank the profile's turns fly (tracking.heading_error_limit_rad)


def heading_changes(duration_s: float) -> list[tuple[float, str, float]]:
    """The heading-change profile over ``duration_s`` s: ``(t_s, "heading", psi_rad)`` every
    ``TURN_EVERY_S`` s from ``TURN_FIRST_S``, cycling ``TURN_HEADINGS_DEG`` (``run_batch``
    setpoints). On the JSBSim Aerosonde (calm, 100 Hz) each change is a ~30 deg bank turn at
    the tracking law's saturated heading error (~14 deg/s) that rolls out on the new heading."""
    out = []
    k = 0
    while TURN_FIRST_S + k * TURN_EVERY_S < duration_s:
        out.append((TURN_FIRST_S + k * TURN_EVERY_S, "heading",
                    math.radians(TURN_HEADINGS_DEG[k % len(TURN_HEADINGS_DEG)])))
        k += 1
    return out


@dataclass(frozen=True)
class Case:
    """A flown plant. ``gusts``: ((name, psd), ...) of ``aerosonde.dispersion.GUSTS``;
    ``airframe`` ``thesis`` (the linear model) or a JSBSim airframe (``turbulence``, ``wind``
    N, E m/s, ``dispersion`` of every aerodynamic coefficient)."""
    name: str
    airframe: str = "thesis"
    turbulence: str = "none"
    wind: tuple = (0.0, 0.0)           # steady wind N, E, m/s
    dispersion: float = 0.0
    gusts: tuple = ()
    profile: str = ""                  # "" regulation to zero; "heading-changes" (turn cases)

    @property
    def jsbsim(self) -> bool:
        return self.airframe != "thesis"

    @property
    def gust_axes(self) -> GustAxes:
        """The gusts a JSBSim case's aircraft feels (:class:`.bound.GustAxes`): JSBSim's,
        rotated by chi = the wind's azimuth (the direction it blows to; FGWinds' psiw) + the
        heading, 0 at the start (every case starts north; the turn cases' heading then
        changes, so theirs is the start's). No wind: chi = 0 (JSBSim's psiw is then not
        defined; 0 and 180 deg give the same bound)."""
        wn, we = (float(w) for w in self.wind)
        return GustAxes("jsbsim", math.atan2(we, wn) if (wn or we) else 0.0)

    @property
    def phi_limit_deg(self) -> float:
        """The largest |phi| after a recoverable fault (deg): ``PHI_LIMIT_DEG``, beyond the
        commanded bank ``TURN_BANK_DEG`` in a turn case."""
        return PHI_LIMIT_DEG + (TURN_BANK_DEG if self.profile else 0.0)

    def setpoints(self, duration_s: float) -> list:
        """The setpoints every flight of the case tracks (``run_batch``): none, or the
        heading-change profile."""
        if not self.profile:
            return []
        if self.profile != "heading-changes":
            raise ValueError(f"unknown profile {self.profile!r}")
        return heading_changes(duration_s)

    def flight(self) -> Flight | None:
        """How a JSBSim case's rows fly (``scenario.Flight``); None for the linear cases."""
        if not self.jsbsim:
            return None
        return Flight(self.airframe, self.turbulence,
                      (float(self.wind[0]), float(self.wind[1])), float(self.dispersion))


CASES = (
    Case("nominal"),
    Case("linear-dispersion-0.1", dispersion=0.1),
    Case("linear-dispersion-0.2", dispersion=0.2),
    Case("linear-gust", gusts=(("side", 1e-3), ("roll", 2e-4))),
    Case("aerosonde-calm", airframe="aerosonde"),
    Case("aerosonde-moderate", airframe="aerosonde", turbulence="moderate", wind=(0.0, 5.0)),
    Case("aerosonde-moderate-dispersion-0.1", airframe="aerosonde", turbulence="moderate",
         wind=(0.0, 5.0), dispersion=0.1),
    Case("aerosonde-turns-calm", airframe="aerosonde", profile="heading-changes"),
    Case("aerosonde-turns-moderate", airframe="aerosonde", turbulence="moderate",
         wind=(0.0, 5.0), profile="heading-changes"),
    # last: a case's seeds follow its index here, so the cases above keep theirs
    Case("aerosonde-moderate-headwind", airframe="aerosonde", turbulence="moderate",
         wind=(-5.0, 0.0)),
)

# Fault rows (INTERFACES fault SPECs; "drift" is the grammar's `incipient`), onset ONSET_S.
FAULTS = tuple(s.format(t=ONSET_S) for s in (
    "aileron:abrupt@{t:g}:magnitude=0.05", "aileron:abrupt@{t:g}:magnitude=0.1",
    "aileron:abrupt@{t:g}:magnitude=0.3", "aileron:incipient@{t:g}:rate=0.05",
    "aileron:incipient@{t:g}:rate=0.2", "aileron:stuck@{t:g}", "aileron:loss@{t:g}:factor=0.5",
    "rudder:abrupt@{t:g}:magnitude=0.1", "rudder:incipient@{t:g}:rate=0.1"))
# Pairs of surface faults (issue 14; ``scenario.parse_scenario``: specs joined by " + "), flown
# with FTC only: the first at ONSET_S, the second 1 s later or with it. ``second_fault``
# (``[isolation]``) names the second surface; without it only the first is reported.
PAIR_FAULTS = tuple(s.format(t=ONSET_S, t2=ONSET_S + 1.0) for s in (
    "aileron:abrupt@{t:g}:magnitude=0.1 + rudder:abrupt@{t2:g}:magnitude=0.1",
    "aileron:abrupt@{t:g}:magnitude=0.1 + rudder:abrupt@{t:g}:magnitude=0.1",
    "aileron:abrupt@{t:g}:magnitude=0.3 + rudder:abrupt@{t2:g}:magnitude=0.1"))

DETECTORS = {
    "ftc": "the service's detector (the configured [sprt] and [robust])",
    "thesis_sprt": "thesis 7.2.1: one-sided SPRT, alpha=beta=0.2, M=1 sigma, raw residual / its "
                   "sensor-noise-only stationary std (its E, its SPRT)",
    "fixed_threshold": "max |residual| / stationary std > c, c calibrated to 0 alarms on the "
                       "case's calibration rows",
    "cusum": "two-sided CUSUM (k=0.5) on the whitened innovations, h calibrated to 0 alarms on "
             "the case's calibration rows",
    "px4_attitude": "PX4 FailureDetector roll check |phi| > 60 deg for 0.3 s",
}
BASELINES, LEVEL_UNITS = bl.BASELINES, bl.LEVEL_UNITS
# threshold sweeps for the ROC curves (the operating point is prepended)
# (kept short: every level of the service's SPRT is one more sprt.update per sample)
SWEEP = {"ftc": [9.0, 45.0],
         "thesis_sprt": [8.0, 30.0, 120.0],
         "fixed_threshold": [4.0, 6.0, 10.0, 16.0],
         "cusum": [6.0, 15.0, 40.0],
         "px4_attitude": [15.0, 30.0]}


@dataclass(frozen=True)
class Budget:
    """Per rate (Hz): ``nofault`` (chunks, rows, row duration s), ``calibration`` (rows, row
    duration s), ``fault_runs`` runs per fault row; the ``jsbsim_*`` ones for the JSBSim
    cases (None: the linear ones), whose fault rows run in chunks of ``jsbsim_fault_chunk``
    rows (the linear cases' in one)."""
    rates_hz: tuple
    nofault: dict
    calibration: dict
    fault_runs: dict
    jsbsim_nofault: dict | None = None
    jsbsim_calibration: dict | None = None
    jsbsim_fault_runs: dict | None = None
    jsbsim_fault_chunk: int = 18

    def part(self, case: Case) -> tuple[dict, dict, dict]:
        """(nofault, calibration, fault_runs) of ``case``."""
        if case.jsbsim:
            return (self.jsbsim_nofault or self.nofault,
                    self.jsbsim_calibration or self.calibration,
                    self.jsbsim_fault_runs or self.fault_runs)
        return self.nofault, self.calibration, self.fault_runs

    def with_hours(self, hours: float) -> Budget:
        """The same budget with at least ``hours`` of no-fault flight per case and rate (the
        number of no-fault chunks changed, each chunk as it was)."""
        def scale(nf):
            return {r: (max(1, math.ceil(hours * 3600.0 / (rows * dur) - 1e-9)), rows, dur)
                    for r, (_, rows, dur) in nf.items()}
        return replace(self, nofault=scale(self.nofault),
                       jsbsim_nofault=None if self.jsbsim_nofault is None
                       else scale(self.jsbsim_nofault))

    def hours(self, rate: float, case: Case | None = None) -> float:
        nf = self.nofault if case is None else self.part(case)[0]
        c, r, d = nf[rate]
        return c * r * d / 3600.0


# JSBSim: one aircraft per row in Python, ~100 simulated s per CPU-second at 1 kHz physics
# (JSBSIM_PHYSICS_HZ at every rate), so fewer, longer rows than the linear cases.
FULL = Budget(rates_hz=(100.0, 250.0, 1000.0),
              nofault={100.0: (4, 300, 30.0), 250.0: (4, 300, 12.0), 1000.0: (4, 300, 6.0)},
              calibration={100.0: (300, 24.0), 250.0: (300, 12.0), 1000.0: (300, 6.0)},
              fault_runs={100.0: 200, 250.0: 100, 1000.0: 50},          # 10 / 4 / 2 h no-fault
              jsbsim_nofault={100.0: (20, 60, 30.0), 250.0: (8, 60, 30.0),
                              1000.0: (4, 60, 30.0)},                      # 10 / 4 / 2 h
              jsbsim_calibration={100.0: (60, 30.0), 250.0: (60, 15.0), 1000.0: (60, 10.0)},
              jsbsim_fault_runs={100.0: 40, 250.0: 20, 1000.0: 10})
QUICK = Budget(rates_hz=(100.0, 250.0, 1000.0),
               nofault={100.0: (1, 300, 6.0), 250.0: (1, 450, 4.0), 1000.0: (1, 600, 3.0)},
               calibration={100.0: (100, 6.0), 250.0: (100, 4.0), 1000.0: (100, 2.0)},
               fault_runs={100.0: 8, 250.0: 6, 1000.0: 4},              # 0.5 h no-fault each
               jsbsim_nofault={100.0: (2, 60, 15.0), 250.0: (2, 60, 15.0),
                               1000.0: (2, 60, 15.0)},                     # 0.5 h each
               jsbsim_calibration={100.0: (30, 10.0), 250.0: (30, 6.0), 1000.0: (30, 4.0)},
               jsbsim_fault_runs={100.0: 4, 250.0: 4, 1000.0: 2})

JSBSIM_PHYSICS_HZ = 1000.0      # JSBSim's integration rate in every JSBSim case (>= the rate)
RECOVERY_S = 5.0                # the FTC fault flights run this long after onset (|phi| metric)
PHI_LIMIT_DEG = 10.0            # issue 12: |phi| <= 10 deg after every recoverable fault


def jsbsim_substeps(rate_hz: float) -> int:
    """Physics sub-steps per sample of a JSBSim case: JSBSim at ``JSBSIM_PHYSICS_HZ`` (the
    ``thesis`` command's 10 sub-steps at 100 Hz), one sub-step at rates at or above it."""
    return max(1, int(round(JSBSIM_PHYSICS_HZ / rate_hz)))


def case_plant(case: Case, cfg: config.Config, rows: int, seed0: int) -> PlantVariant | None:
    """The flown plants of ``rows`` runs of a linear case: row i dispersed from seed0 + i."""
    if case.jsbsim or (case.dispersion <= 0 and not case.gusts):
        return None
    A, B, *_ = cfg.model.arrays()
    return linear_variants(A, B, rows, case.dispersion, seed0, dict(case.gusts) or None)


@dataclass(frozen=True)
class CaseSetup:
    """What the chunks of one case need, computed once in the driver: ``cfg`` the design's
    configuration (a JSBSim case: the airframe's trim linearisation, as the service designs),
    ``predictors`` {rate: the full-information bound's predictor for the case's plant} (a
    JSBSim case: the trim linearisation with the gusts JSBSim flies, ``Case.gust_axes``;
    None: the linear cases build theirs from the design, :func:`_bound_design`),
    ``milspec`` {rate: the same with MIL-F-8785C's gusts as written} (JSBSim cases, shown
    beside), ``trim`` (airspeed m/s, altitude m, span m) of a JSBSim airframe, ``bound_model``
    what the case's bound models (one line)."""
    cfg: config.Config
    predictors: dict | None = None
    trim: tuple | None = None
    milspec: dict | None = None
    bound_model: str = "the design model, its disturbance as process noise"


def case_setup(case: Case, cfg: config.Config, rates, cache: dict | None = None,
               jsbsim_cfg: config.Config | None = None) -> CaseSetup:
    """The :class:`CaseSetup` of ``case`` (``cache`` {airframe: AirframeConfig, span});
    ``jsbsim_cfg``: the airframe's configuration already made (else from ``cfg``)."""
    if not case.jsbsim:
        return CaseSetup(cfg) if not case.gusts else CaseSetup(
            cfg, bound_model="the design model, its disturbance and the case's gusts as "
                             "process noise")
    cache = {} if cache is None else cache
    if case.airframe not in cache:
        from aerosonde.airframe import load_fdm, resolve
        from aerosonde.linearise import airframe_config
        ac = airframe_config(cfg, case.airframe)
        fdm, _ = load_fdm(resolve(case.airframe), 1.0 / 120.0)
        cache[case.airframe] = (ac, float(fdm["metrics/bw-ft"]) * 0.3048)
    ac, span = cache[case.airframe]
    c = ac.cfg if jsbsim_cfg is None else jsbsim_cfg
    A, B, C, _, _ = c.model.arrays()
    tp = ac.model.trim
    def preds(axes):
        return {float(r): lateral_predictor(A, B, C, c.sensor_noise.std, float(r),
                                            case.turbulence, tp.airspeed_m_s, tp.altitude_m,
                                            span, axes=axes) for r in rates}
    ax = case.gust_axes
    what = (f"the trim linearisation at {tp.airspeed_m_s:.3g} m/s + {case.turbulence} gusts, "
            f"{ax.label}" if case.turbulence != "none" else
            f"the trim linearisation at {tp.airspeed_m_s:.3g} m/s, no gusts")
    return CaseSetup(c, preds(ax), (float(tp.airspeed_m_s), float(tp.altitude_m), span),
                     milspec=preds(MILSPEC), bound_model=what)


def _bound_design(case: Case, cfg: config.Config, rate: float) -> Design:
    """The design whose nominal Kalman filter is the full-information reference of a case:
    the configured model with the case's gusts appended to E as modelled disturbances."""
    if not case.gusts:
        return design(cfg, rate)
    A, B, C, D, E = cfg.model.arrays()
    from aerosonde.dispersion import gust_matrix
    G = gust_matrix(A, [g for g, _ in case.gusts])
    psd = [float(v) for v in cfg.disturbance.psd] + [float(p) for _, p in case.gusts]
    presets = {name: {"psd": list(p.psd) + ([0.0] * len(case.gusts))}
               for name, p in cfg.disturbance.presets.items()}
    presets[cfg.disturbance.preset] = {"psd": psd}
    c2 = config.load_dict({"model": {"E": np.hstack([E, G]).tolist()},
                           "disturbance": {"presets": presets}},
                          source=cfg.source, base=_as_dict(cfg))
    return design(c2, rate)


def _as_dict(cfg: config.Config) -> dict:
    """The TOML-shaped dict of a Config (to lay overrides on it)."""
    import dataclasses

    def conv(v):
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        if isinstance(v, tuple):
            return [conv(x) for x in v]
        return v
    d = conv(cfg)
    d.pop("source", None)
    if d["model"].get("D") is None:
        d["model"].pop("D")
    return d


def _plain_design(cfg: config.Config, rate: float) -> Design:
    """The design with ``[robust]`` and ``[sprt] innovation_margin`` off: the thesis scheme's
    sensor-noise-only residual sigma."""
    c2 = cfg.replace(robust=replace(cfg.robust, uncertainty=0.0, bound_gain=0.0,
                                    process_psd=tuple(0.0 for _ in cfg.robust.process_psd)),
                     sprt=replace(cfg.sprt, innovation_margin=(1.0,)))
    return design(c2, rate)


# ------------------------------------------------------------------------------ seeds
def _seed(seed: int, ci: int, ri: int, phase: int, chunk: int) -> int:
    """Noise seed of one chunk (deterministic in its coordinates only)."""
    return (((seed * 16 + ci) * 4 + ri) * 4 + phase) * 1000 + chunk


def _draw_seed(seed: int, ci: int, phase: int, chunk: int) -> int:
    """First dispersion seed of a chunk's rows (row i: + i); the same plants at every rate."""
    return (((seed * 16 + ci) * 4 + phase) * 1000 + chunk) * 10000


# ----------------------------------------------------------------------------- chunks
def _detectors(cfg, d: Design, B: int, onset, thresholds: dict) -> dict:
    sig = bl.residual_sigma(_plain_design(cfg, d.rate_hz))
    return {
        "ftc": bl.MainSprt(d, B, [d.sprt.upper] + SWEEP["ftc"], onset),
        "thesis_sprt": bl.ThesisSprt(sig, B, levels=[math.log(4.0)] + SWEEP["thesis_sprt"],
                                     onset_s=onset),
        "fixed_threshold": bl.FixedThreshold(sig, B, [thresholds["fixed_threshold"]]
                                             + SWEEP["fixed_threshold"], onset),
        "cusum": bl.Cusum(d.p, B, [thresholds["cusum"]] + SWEEP["cusum"], onset_s=onset),
        "px4_attitude": bl.Px4Attitude(B, [60.0] + SWEEP["px4_attitude"], onset_s=onset),
    }


OUTPUT_NAMES = ("beta", "p", "r", "phi", "psi")   # the measured channels (the Kalman residual's)
ALARM_MEMORY_S = 1.0           # an attributed alarm's innovation mean is over the last ... s


class AlarmLog:
    """Every detection of the service in no-fault rows, attributed (issue 12: which test fired
    on which channel, in what state), as ``events`` (one dict each, :data:`ALARM_KEYS`).

    The test: ``sprt`` when a channel's SPRT fired (``channels``: the channels that did, by
    index and, on the Kalman residual, name; ``shift_sigma``: the shift M whose side reached
    Wald's upper threshold in a replica of the service's SPRT on the same innovations and
    bound, restarted where the service declared a fault -- the service's own test restarts
    with its declarations too), else ``glr`` (the generalised likelihood ratio; ``surface`` and
    ``kind`` are then the signature's surface and shape: abrupt = step, incipient = ramp).
    The state: the true ``phi_deg``, ``p_deg_s``, ``r_deg_s``, the measured ``beta_deg``, the
    command ``u_rad``; ``eta`` and ``bound`` (sigmas) at the alarm, ``eta_mean`` (the
    innovations' mean over the last ``ALARM_MEMORY_S`` s: a bias the design does not explain)
    and ``eta_rms`` (their rms over it: how rough the air is there)."""

    def __init__(self, d: Design, B: int, memory_s: float = ALARM_MEMORY_S):
        self.sprt = d.sprt
        self.names = OUTPUT_NAMES if d.cfg.observer.residual == "kalman" else None
        self.state = sprt.init(B, d.p, d.sprt.n_shifts)
        self.hist = np.zeros((B, max(1, int(round(memory_s * d.rate_hz))), d.p))
        self.n = np.zeros(B, int)
        self.k = 0
        self.events: list[dict] = []

    def update(self, t, res, y, x):
        eta = np.asarray(res.innovation, float)
        bnd = np.asarray(res.bound, float)
        tested = np.asarray(res.tested, bool)
        fired = ((sprt.trial(self.sprt, self.state, eta, bnd) >= self.sprt.upper)
                 & tested[:, None, None, None])                              # (B, p, S, 2)
        self.state = sprt.update(self.sprt, self.state, eta, tested, bnd)[0]
        self.hist[tested, self.k % self.hist.shape[1]] = eta[tested]
        self.n += tested
        self.k += 1
        det = np.nonzero((np.asarray(res.events) & EVENT_DETECTED) > 0)[0]
        for b in det:
            ch = np.nonzero(np.asarray(res.channels[b], bool))[0].tolist()
            h = self.hist[b, :min(int(self.n[b]), self.hist.shape[1])]
            sh = np.nonzero(fired[b].any(axis=(0, 2)))[0]
            self.events.append({
                "row": int(b), "t_s": float(t), "test": "sprt" if ch else "glr",
                "channels": ch,
                "channel_names": [self.names[c] for c in ch] if self.names else None,
                "shift_sigma": [float(self.sprt.shift[0, s]) for s in sh] if ch else None,
                "surface": ("aileron", "rudder")[int(res.actuator[b])]
                if 0 <= int(res.actuator[b]) < 2 else None,
                "kind": KINDS[int(res.kind[b])],
                "eta": np.asarray(eta[b]).round(3).tolist(),
                "bound": np.asarray(bnd[b]).round(3).tolist(),
                "eta_mean": (h.mean(axis=0) if h.size else np.zeros(eta.shape[1])
                             ).round(3).tolist(),
                "eta_rms": (np.sqrt((h ** 2).mean(axis=0)) if h.size
                            else np.zeros(eta.shape[1])).round(3).tolist(),
                "phi_deg": round(math.degrees(float(x[b, 3])), 2),
                "p_deg_s": round(math.degrees(float(x[b, 1])), 2),
                "r_deg_s": round(math.degrees(float(x[b, 2])), 2),
                "beta_deg": round(math.degrees(float(y[b, 0])), 2),
                "u_rad": np.asarray(res.u[b]).round(4).tolist()})
        declared = np.asarray(res.fault, bool)
        if declared.any():
            self.state[declared] = 0.0
        return np.zeros(eta.shape[0], bool)


ALARM_KEYS = ("chunk", "seed", "row", "t_s", "test", "channels", "channel_names",
              "shift_sigma", "surface", "kind", "eta", "bound", "eta_mean", "eta_rms",
              "phi_deg", "p_deg_s", "r_deg_s", "beta_deg", "u_rad")


class _Declared:
    """Samples with a fault declared (no-fault rows: the time the detector is latched)."""

    def __init__(self):
        self.n = 0
        self.total = 0

    def update(self, t, res, y, x):
        self.n += int(res.fault.sum())
        self.total += res.fault.shape[0]
        return np.zeros(res.fault.shape[0], bool)


def _fly(d: Design, case: Case, cfg, fr, dur: float, seed: int, draw: int, row0: int = 0,
         **kw):
    """``run_batch`` of the rows ``fr`` of a case: JSBSim aircraft (row seeds from (seed,
    row0 + i)) or the linear plants (row i dispersed from draw + row0 + i)."""
    fl = case.flight()
    if case.profile:
        kw["setpoints"] = case.setpoints(dur)
    if fl is not None:
        return run_batch(d, fr, dur, seed=seed, flight=fl, row0=row0,
                         substeps=jsbsim_substeps(d.rate_hz), **kw)
    return run_batch(d, fr, dur, seed=seed, plant=case_plant(case, cfg, fr.actuator.shape[0],
                                                              draw + row0), **kw)


class PhiMax:
    """Largest |phi| (true state, rad) per row at and after its fault onset."""

    def __init__(self, onset_s):
        self.onset = np.asarray(onset_s, float)
        self.max = np.zeros(self.onset.shape[0])

    def update(self, t, res, y, x):
        a = np.where(t >= self.onset - 1e-9, np.abs(x[:, 3]), 0.0)
        np.maximum(self.max, a, out=self.max)
        return np.zeros(self.onset.shape[0], bool)


class BothNamed:
    """Per row, the first sample time (s) at which the core lists both surfaces among its
    active faults (``StepResult.faults``: a pair named; nan: never), and whether it still does
    at the last sample."""

    def __init__(self, rows: int):
        self.t = np.full(rows, np.nan)
        self.end: np.ndarray = np.zeros(rows, bool)

    def update(self, t, res, y, x):
        both = np.zeros(self.t.shape[0], bool)
        if res.faults is not None:
            both[:] = np.asarray(res.faults)[:, :2].all(axis=1)
        self.t[both & np.isnan(self.t)] = t
        self.end = both
        return np.zeros(self.t.shape[0], bool)


class ActiveAtEnd:
    """Per row, the bank model (index into ``Design.bank``) flying at the last sample."""

    def __init__(self, rows: int):
        self.model = np.zeros(rows, int)

    def update(self, t, res, y, x):
        self.model = np.asarray(res.controller, int).copy()
        return np.zeros(self.model.shape[0], bool)


def _chunk_calibration(setup: CaseSetup, case: Case, rate: float, rows: int, dur: float,
                       seed: int, draw: int) -> dict:
    cfg = setup.cfg
    d = design(cfg, rate)
    sig = bl.residual_sigma(_plain_design(cfg, rate))
    fixed = bl.FixedThreshold(sig, rows, [np.inf])
    cus = bl.Cusum(d.p, rows, [np.inf])
    _fly(d, case, cfg, fault_rows([None] * rows), dur, seed, draw, monitors=[fixed, cus])
    return {"fixed_threshold": float(np.max(fixed.sweep.stat_max)),
            "cusum": float(np.max(cus.sweep.stat_max)), "hours": rows * dur / 3600}


def _chunk_nofault(setup: CaseSetup, case: Case, rate: float, rows: int, dur: float, seed: int,
                   draw: int, thresholds: dict, chunk: int = 0) -> dict:
    cfg = setup.cfg
    d = design(cfg, rate)
    dets = _detectors(cfg, d, rows, None, thresholds)
    dec = _Declared()
    log = AlarmLog(d, rows)
    tr = _fly(d, case, cfg, fault_rows([None] * rows), dur, seed, draw,
              monitors=list(dets.values()) + [dec, log])
    return {"hours": rows * dur / 3600, "ftc_detections": int(tr.detections.sum()),
            "alarms": [{"chunk": chunk, "seed": seed, **e} for e in log.events],
            "rows_with_alarm": int((tr.detections > 0).sum()), "rows": rows,
            "declared_frac": dec.n / max(dec.total, 1),
            "counts": {k: v.sweep.count.sum(axis=0).tolist() for k, v in dets.items()},
            "levels": {k: v.levels.tolist() for k, v in dets.items()}}


def _fault_kind(spec: str) -> str:
    """The kind of a fault SPEC (``SURFACE:KIND@T...``), in ``core.KINDS``."""
    return spec.split(":", 1)[1].split("@", 1)[0]


def _fault_specs(runs: int) -> list:
    return [config.parse_fault_spec(s) for s in FAULTS for _ in range(runs)]


def _chunk_faults(setup: CaseSetup, case: Case, rate: float, runs: int, rows: tuple, seed: int,
                  draw: int, thresholds: dict, ftc: bool) -> dict:
    """Fault rows [rows[0], rows[1]) of FAULTS x runs; ``ftc``: the service's flight (delays,
    isolation, |phi| over RECOVERY_S), else the nominal-LQG flight (baselines, bound)."""
    cfg = setup.cfg
    d = design(cfg, rate)
    fr = fault_rows(_fault_specs(runs)[rows[0]:rows[1]])
    B = fr.actuator.shape[0]
    if ftc:
        phi = PhiMax(fr.onset_s)
        both = BothNamed(B)
        tr = _fly(d, case, cfg, fr, ONSET_S + RECOVERY_S, seed, draw, rows[0],
                  monitors=[phi, both])
        return {"first": tr.first_detection_s.tolist(), "pre": tr.false_alarms.tolist(),
                "both_t": both.t.tolist(),
                "act_end": tr.actuator_at_detection.tolist(),
                "act_decl": tr.actuator_at_declaration.tolist(),
                "kind_decl": tr.kind_at_declaration.tolist(),
                "actuator": fr.actuator.tolist(), "unrecoverable": tr.unrecoverable.tolist(),
                "phi_max": phi.max.tolist()}
    dets = _detectors(cfg, d, B, fr.onset_s, thresholds)
    if setup.predictors is not None:
        pred: Predictor = setup.predictors[float(rate)]
        others = None if setup.milspec is None else {"milspec": setup.milspec[float(rate)]}
        bound = InfoBound(d, fr, substeps=jsbsim_substeps(rate), threshold=BOUND_THRESHOLD,
                          predictor=pred, others=others)
    else:
        bd = _bound_design(case, cfg, rate)
        bound = InfoBound(d, fr, threshold=BOUND_THRESHOLD, predictor=design_predictor(bd))
    _fly(d, case, cfg, fr, ONSET_S + WINDOW_S, seed, draw, rows[0], ftc=False,
         monitors=list(dets.values()) + [bound])
    return {"first": {k: v.sweep.first_s.tolist() for k, v in dets.items()},
            "pre": {k: v.sweep.count_pre[:, 0].tolist() for k, v in dets.items()},
            "bound": bound.bound_s.tolist(),
            **({"bound_milspec": bound.bounds_s["milspec"].tolist()}
               if "milspec" in bound.bounds_s else {})}


def _chunk_pairs(setup: CaseSetup, case: Case, rate: float, runs: int, seed: int,
                 draw: int) -> dict:
    """The FTC flights of PAIR_FAULTS x runs: the first detection, the surface it named, when
    both surfaces were first named (``BothNamed``) and whether they still are at the end, the
    second fault's onset."""
    cfg = setup.cfg
    d = design(cfg, rate)
    specs = [parse_scenario(s) for s in PAIR_FAULTS for _ in range(runs)]
    fr = fault_rows(specs)
    both = BothNamed(len(specs))
    phi = PhiMax(fr.onset_s)
    act = ActiveAtEnd(len(specs))
    tr = _fly(d, case, cfg, fr, ONSET_S + RECOVERY_S, seed, draw, monitors=[both, phi, act])
    return {"first": tr.first_detection_s.tolist(),
            "act_decl": tr.actuator_at_declaration.tolist(), "both_t": both.t.tolist(),
            "both_end": both.end.tolist(),
            "second_onset": np.max(np.asarray(fr.surface_onset_s), axis=1).tolist(),
            "pair_model_end": [d.bank[i].kind == "pair" for i in act.model.tolist()],
            "unrecoverable": tr.unrecoverable.tolist(), "phi_max": phi.max.tolist()}


def _pairs_summary(runs: int, pa: dict, phi_limit_deg: float = PHI_LIMIT_DEG) -> list[dict]:
    """Per PAIR_FAULTS entry: the first fault detected within WINDOW_S (fraction), both
    surfaces named (at any time after the first onset, and still at the end), the delay from
    the second fault's onset to both being named (median, p95, s), the pair's bank model
    flying at the end (fraction), the runs called unrecoverable, and the largest |phi| from
    the first onset to the end (deg) of the others (median, max, within ``phi_limit_deg``)."""
    first = np.asarray(pa["first"], float) - ONSET_S
    both = np.asarray(pa["both_t"], float) - np.asarray(pa["second_onset"], float)
    end = np.asarray(pa["both_end"], bool)
    n = end.shape[0]
    pair_end = np.asarray(pa.get("pair_model_end", np.zeros(n, bool)), bool)
    unrec = np.asarray(pa.get("unrecoverable", np.zeros(n, bool)), bool)
    phimax = np.degrees(np.asarray(pa.get("phi_max", np.full(n, np.nan)), float))
    out = []
    for i, spec in enumerate(PAIR_FAULTS):
        sl = slice(i * runs, (i + 1) * runs)
        det = np.isfinite(first[sl]) & (first[sl] > 0) & (first[sl] <= WINDOW_S + 1e-9)
        named = np.isfinite(both[sl])
        med, p95 = _stat(np.where(named & (both[sl] > 0), both[sl], np.nan))
        ph = phimax[sl][~unrec[sl]]
        ph = ph[np.isfinite(ph)]
        out.append({"scenario": spec, "runs": runs, "detected_frac": float(det.mean()),
                    "both_named_frac": float(named.mean()),
                    "both_named_at_end_frac": float(end[sl].mean()),
                    "second_delay_s_median": med, "second_delay_s_p95": p95,
                    "pair_model_at_end_frac": float(pair_end[sl].mean()),
                    "unrecoverable_frac": float(unrec[sl].mean()),
                    "phi_max_deg_median": float(np.median(ph)) if ph.size else None,
                    "phi_max_deg_max": float(np.max(ph)) if ph.size else None,
                    "phi_within_limit_frac": (float(np.mean(ph <= phi_limit_deg)) if ph.size
                                              else None)})
    return out


def _call(fn, *args):
    return fn(*args)


# ------------------------------------------------------------------------------ summaries
def _stat(v) -> tuple:
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    if not v.size:
        return None, None
    return float(np.median(v)), float(np.percentile(v, 95))


def _fault_rows_summary(first, onset_runs: int) -> list[np.ndarray]:
    """Per FAULTS entry, the delays (nan = missed) of its runs."""
    first = np.asarray(first, float)
    dl = first - ONSET_S
    dl = np.where(np.isfinite(dl) & (dl <= WINDOW_S + 1e-9) & (dl > 0), dl, np.nan)
    return [dl[i * onset_runs:(i + 1) * onset_runs] for i in range(len(FAULTS))]


def _summarise(case: Case, rate: float, runs: int, calib: list, nf: list, fa: dict,
               nom: dict) -> dict:
    hours = sum(c["hours"] for c in nf)
    fdet = sum(c["ftc_detections"] for c in nf)
    out = _case_head(case, rate)
    thr = _thresholds(calib)
    out.update(available=True, note="", no_fault_hours=hours, false_alarms=fdet,
               false_alarms_per_hour=fdet / hours,
               rows_with_false_alarm_frac=sum(c["rows_with_alarm"] for c in nf)
               / max(sum(c["rows"] for c in nf), 1),
               declared_frac=float(np.mean([c["declared_frac"] for c in nf])),
               calibration_hours=sum(c["hours"] for c in calib))
    act = np.asarray(fa["actuator"])
    delays = _fault_rows_summary(fa["first"], runs)
    end = np.asarray(fa["act_end"])
    decl = np.asarray(fa["act_decl"])
    kdecl = np.asarray(fa.get("kind_decl", np.full(decl.shape, -1)))
    pre = np.asarray(fa["pre"])
    both = np.asarray(fa["both_t"], float) if "both_t" in fa else None
    unrec = np.asarray(fa["unrecoverable"], bool)
    phimax = np.degrees(np.asarray(fa["phi_max"], float))
    bnd = np.asarray(nom["bound"], float)
    bnd_ms = np.asarray(nom["bound_milspec"], float) if "bound_milspec" in nom else None
    faults = []
    for i, spec in enumerate(FAULTS):
        sl = slice(i * runs, (i + 1) * runs)
        dl = delays[i]
        found = np.isfinite(dl)
        med, p95 = _stat(dl)
        b_med = _bound_median(bnd[sl], runs)
        rec = ~unrec[sl]
        ph = phimax[sl][rec]
        faults.append({
            "scenario": spec, "runs": runs, "detected_frac": float(found.mean()),
            "delay_s_median": med, "delay_s_p95": p95,
            "isolation_right_frac": (float(np.mean(end[sl][found] == act[sl][found]))
                                     if found.any() else None),
            "isolation_right_at_declaration_frac": (
                float(np.mean(decl[sl][found] == act[sl][found])) if found.any() else None),
            "kind_right_at_declaration_frac": (
                float(np.mean(kdecl[sl][found] == KINDS.index(_fault_kind(spec))))
                if found.any() else None),
            "pre_onset_alarms": int(pre[sl].sum()),
            # a second surface named after this single fault (``[isolation] second_fault``)
            "second_surface_named_frac": (float(np.isfinite(both[sl]).mean())
                                          if both is not None else None),
            "bound_s_median": b_med,
            "bound_s_median_milspec": (None if bnd_ms is None
                                       else _bound_median(bnd_ms[sl], runs)),
            **_targets(spec, float(found.mean()), med, p95, b_med),
            "unrecoverable_frac": float(unrec[sl].mean()),
            "phi_max_deg_median": float(np.median(ph)) if ph.size else None,
            "phi_max_deg_max": float(np.max(ph)) if ph.size else None,
            "phi_within_limit_frac": (float(np.mean(ph <= case.phi_limit_deg)) if ph.size
                                      else None)})
    out["faults"] = faults
    base = {}
    for name in BASELINES:
        counts = np.sum([c["counts"][name] for c in nf], axis=0)
        first = np.asarray(nom["first"][name], float)
        rows = []
        for i, spec in enumerate(FAULTS):
            dl = _fault_rows_summary(first[:, 0], runs)[i]
            med, p95 = _stat(dl)
            rows.append({"scenario": spec, "runs": runs,
                         "detected_frac": float(np.isfinite(dl).mean()),
                         "delay_s_median": med, "delay_s_p95": p95})
        base[name] = {"threshold": thr.get(name, nf[0]["levels"][name][0]),
                      "false_alarms": int(counts[0]),
                      "false_alarms_per_hour": float(counts[0] / hours), "faults": rows}
    out["baselines"] = base
    roc = {}
    for name in DETECTORS:
        counts = np.sum([c["counts"][name] for c in nf], axis=0)
        first = np.asarray(nom["first"][name], float)
        dl = first - ONSET_S
        det = (np.isfinite(dl) & (dl > 0) & (dl <= WINDOW_S + 1e-9)).mean(axis=0)
        roc[name] = {"levels": nf[0]["levels"][name], "level_unit": LEVEL_UNITS[name],
                     "fa_per_hour": (counts / hours).tolist(),
                     "detected_frac": det.tolist()}
    out["roc"] = roc
    return out


BOUND_FACTOR = 1.5       # issue 12: the median delay within 1.5x the bound of its case


def _bound_median(b, runs: int) -> float | None:
    """The median bound (s) over a fault row's runs; None unless more than half reach it
    within the window."""
    b = np.asarray(b, float)
    b = b[np.isfinite(b) & (b <= WINDOW_S)]
    return float(np.median(b)) if b.size * 2 > runs else None


def _targets(spec: str, detected: float, med, p95, bound) -> dict:
    """Issue 12's targets of one fault row: ``bound_target_s`` = BOUND_FACTOR x the bound,
    ``within_bound_target`` (median delay of the detected runs at or below it, more than half
    detected; None without a bound); for the issue's target faults (``KEY_FAULTS``)
    ``issue_target_s`` and ``issue_target_met`` (median at or below it; the 0.05 rad aileron
    step also detected >= 99 % and p95 <= 150 ms), else None."""
    out: dict = {"bound_target_s": None if bound is None else BOUND_FACTOR * bound,
                 "within_bound_target": None, "issue_target_s": None, "issue_target_met": None}
    ok = med is not None and detected > 0.5
    if bound is not None:
        out["within_bound_target"] = bool(ok and med <= BOUND_FACTOR * bound + 1e-9)
    if spec in KEY_FAULTS:
        tgt = ISSUE_TARGETS_S[KEY_FAULTS.index(spec)]
        met = ok and med <= tgt + 1e-9
        if spec == KEY_FAULTS[0]:
            met = met and detected >= 0.99 and p95 is not None and p95 <= 0.150 + 1e-9
        out["issue_target_s"], out["issue_target_met"] = tgt, bool(met)
    return out


def _thresholds(calib: list) -> dict:
    return {"fixed_threshold": max(c["fixed_threshold"] for c in calib),
            "cusum": max(c["cusum"] for c in calib)}


def _case_head(case: Case, rate: float) -> dict:
    return {"name": case.name, "rate_hz": rate, "airframe": case.airframe,
            "turbulence": case.turbulence, "wind": list(case.wind),
            "dispersion": case.dispersion, "profile": case.profile or None,
            "phi_limit_deg": case.phi_limit_deg,
            "gusts": {g: {"psd": p, "unit": GUSTS[g].unit} for g, p in case.gusts}}


# ----------------------------------------------------------------------------- driver
def _merge_rows(parts: list[dict]) -> dict:
    """The fault chunks of one flight in row order: per-row lists concatenated (nested dicts
    per detector likewise)."""
    out: dict = {}
    for k, v in parts[0].items():
        if isinstance(v, dict):
            out[k] = _merge_rows([p[k] for p in parts])
        else:
            out[k] = [x for p in parts for x in p[k]]          # rows first
    return out


def _fault_chunks(case: Case, bud: Budget, rate: float) -> list[tuple[int, int]]:
    runs = bud.part(case)[2][rate]
    n = len(FAULTS) * runs
    step = bud.jsbsim_fault_chunk if case.jsbsim else n
    return [(a, min(n, a + step)) for a in range(0, n, step)]


def _ftc_fault_chunks(live, rates, bud: Budget, seed: int, setups: dict
                      ) -> tuple[list, list]:
    """The FTC flights of the fault rows of every live case and rate (keys ``(case, rate,
    "ftc")``) and of the pairs (``(case, rate, "pairs")``, one chunk): they need no calibrated
    threshold (only the baselines of the nominal flights and no-fault chunks do), so they run
    beside the calibration chunks, in stage 1 (with one calibration chunk per case and rate a
    second worker would otherwise wait; issue 13)."""
    t: list = []
    keys: list = []
    for ci, c in live:
        fault_runs = bud.part(c)[2]
        su = setups[c.name]
        for ri, r in enumerate(rates):
            for j, rr in enumerate(_fault_chunks(c, bud, r)):
                t.append((_chunk_faults, su, c, r, fault_runs[r], rr, _seed(seed, ci, ri, 2, j),
                          _draw_seed(seed, ci, 2, 0), {}, True))
                keys.append((c.name, r, "ftc"))
            # the pairs (PAIR_FAULTS): seeds and draws of their own (phase 3)
            t.append((_chunk_pairs, su, c, r, fault_runs[r], _seed(seed, ci, ri, 3, 0),
                      _draw_seed(seed, ci, 3, 0)))
            keys.append((c.name, r, "pairs"))
    return t, keys


def _stage2(live, rates, bud: Budget, seed: int, setups: dict, cal: list,
            chunks: frozenset | None = None) -> tuple[list, list]:
    """The no-fault chunks and the nominal flights of the fault rows of every live case and
    rate, with the thresholds the calibration chunks ``cal`` (one per case and rate, in that
    order) gave (the FTC flights: :func:`_ftc_fault_chunks`); ``chunks``: only the no-fault
    chunks of these indices (each seeded as in the whole run)."""
    t2: list = []
    keys: list = []
    k = 0
    for ci, c in live:
        nofault, _, fault_runs = bud.part(c)
        su = setups[c.name]
        for ri, r in enumerate(rates):
            thr = _thresholds([cal[k]])
            k += 1
            nch, rows, dur = nofault[r]
            for j in range(nch):
                if chunks is not None and j not in chunks:
                    continue
                t2.append((_chunk_nofault, su, c, r, rows, dur, _seed(seed, ci, ri, 1, j),
                           _draw_seed(seed, ci, 1, j), thr, j))
                keys.append((c.name, r, "nofault"))
            for j, rr in enumerate(_fault_chunks(c, bud, r)):
                t2.append((_chunk_faults, su, c, r, fault_runs[r], rr, _seed(seed, ci, ri, 2, j),
                           _draw_seed(seed, ci, 2, 0), thr, False))
                keys.append((c.name, r, "nominal"))
    return t2, keys


def _run_stage2(ex, t2: list, keys: list, bar, t0: float, time_limit_s: float | None
                ) -> tuple[list, list, list, bool]:
    """Run the stage-2 chunks on ``ex``: (chunks, keys, results, cut) of those flown.

    Without ``time_limit_s`` all in one map. With it: first the first W no-fault chunks of
    every case and rate (W the workers; timed), then the fault-row chunks, then the other
    no-fault chunks in waves of W, round-robin over the cases and rates by chunk index (so each
    flies its first chunks). No wave starts once the elapsed wall time (from ``t0``,
    perf_counter s) plus the expected wave time (the last wave's, before any: the first
    stage's per round of W) would pass the limit. ``cut``: some no-fault chunks not flown."""
    if time_limit_s is None:
        return t2, keys, ex.map(_call, t2, what="robustness chunk", progress=bar), False
    W = max(1, int(ex.workers or 1))
    seen: dict = {}
    head: list[tuple[int, int]] = []
    faults: list[int] = []
    rest: list[tuple[int, int]] = []
    for i, k in enumerate(keys):
        if k[2] == "nofault":
            j = seen[k] = seen.get(k, -1) + 1
            (head if j < W else rest).append((j, i))
        else:
            faults.append(i)
    flown: list[int] = []
    res: list = []

    def run(idx: list[int]) -> float:
        w0 = time.perf_counter()
        res.extend(ex.map(_call, [t2[i] for i in idx], what="robustness chunk", progress=bar))
        flown.extend(idx)
        return time.perf_counter() - w0

    first = [i for _, i in head]
    est = run(first) / max(1, math.ceil(len(first) / W))
    run(faults)
    todo = [i for _, i in sorted(rest)]
    while todo and time.perf_counter() - t0 + est <= time_limit_s:
        batch, todo = todo[:W], todo[W:]
        est = run(batch)
    back = sorted(range(len(flown)), key=lambda n: flown[n])      # chunk order again
    return ([t2[flown[n]] for n in back], [keys[flown[n]] for n in back],
            [res[n] for n in back], bool(todo))


def select_cases(names=None) -> list[Case]:
    """The cases named (all when None), in CASES order; ValueError naming unknown ones."""
    if names is None:
        return list(CASES)
    unknown = set(names) - {c.name for c in CASES}
    if unknown:
        raise ValueError(f"unknown case(s) {sorted(unknown)}; known: {[c.name for c in CASES]}")
    return [c for c in CASES if c.name in names]


def robustness(cfg: config.Config, quick: bool = False, seed: int = 0, jobs: int = 1,
               scheduler: str | None = None, quiet: bool = False, cases=None, rates=None,
               report: str | None = None, budget: Budget | None = None,
               progress: str = "auto", time_limit_s: float | None = None,
               chunks=None) -> dict:
    """Run every case (``cases``: names, default all) at every rate; the JSON-ready result
    (module docstring).

    The chunks (one batch each, seeded from their coordinates only) run in this process, on
    ``jobs`` local processes or on the Dask cluster at ``scheduler`` (``executor``), with the
    same result; ``progress`` a :class:`~.executor.Progress` mode (``quiet``: none).
    ``time_limit_s``: no new no-fault chunk starts once the run would pass this wall time
    (:func:`_run_stage2`); every case and rate then reports the hours it flew (the first
    chunks of each, as a shorter ``--hours`` run flies them), ``no_fault_hours_asked`` and a
    ``note`` saying so. ``chunks``: fly only the no-fault chunks of these indices (0 the first;
    each seeded from its coordinates, so a chunk of a 10 h run flies again alone: the slice
    holding an alarm of ``false_alarm_events``)."""
    bud = budget or (QUICK if quick else FULL)
    only = None if chunks is None else frozenset(int(j) for j in chunks)
    rates = tuple(float(r) for r in (rates or bud.rates_hz))
    chosen = select_cases(cases)
    for r in rates:
        if r not in bud.nofault:
            raise config.ConfigError(f"no budget for rate {r:g} Hz (have {sorted(bud.nofault)})")
        design(cfg, r)                      # refuse a bad design before anything runs
    t0 = time.perf_counter()
    live = [(ci, c) for ci, c in enumerate(CASES) if c in chosen]
    cache: dict = {}
    setups = {c.name: case_setup(c, cfg, rates, cache) for _, c in live}
    for _, c in live:
        for r in rates:
            design(setups[c.name].cfg, r)
    # stage 1: calibration
    t1 = []
    for ci, c in live:
        calibration = bud.part(c)[1]
        for ri, r in enumerate(rates):
            rows, dur = calibration[r]
            t1.append((_chunk_calibration, setups[c.name], c, r, rows, dur,
                       _seed(seed, ci, ri, 0, 0), _draw_seed(seed, ci, 0, 0)))
    n_cal = len(t1)
    t_ftc, keys_ftc = _ftc_fault_chunks(live, rates, bud, seed, setups)
    bar = None
    ex = open_executor(scheduler, jobs)
    try:
        bar = Progress(len(t1) + len(t_ftc), "robustness calibration + FTC fault flights",
                       "off" if quiet else progress)
        res1 = ex.map(_call, t1 + t_ftc, what="robustness chunk", progress=bar)
        cal, res_ftc = res1[:n_cal], res1[n_cal:]
        bar.close()
        t2, keys = _stage2(live, rates, bud, seed, setups, cal, only)
        bar = Progress(len(t2), "robustness flights", "off" if quiet else progress)
        t2, keys, res2, cut = _run_stage2(ex, t2, keys, bar, t0, time_limit_s)
        where = ex.describe()
    finally:
        if bar is not None:
            bar.close()
        ex.close()
    calib = {}
    k = 0
    for _ci, c in live:
        for r in rates:
            calib[(c.name, r)] = [cal[k]]
            k += 1
    got: dict = {}
    for key, v in zip(keys_ftc + keys, res_ftc + res2, strict=True):
        got.setdefault(key, []).append(v)
    out_cases = []
    for c in chosen:
        for r in rates:
            summ = _summarise(c, r, bud.part(c)[2][r], calib[(c.name, r)],
                              got[(c.name, r, "nofault")], _merge_rows(got[(c.name, r, "ftc")]),
                              _merge_rows(got[(c.name, r, "nominal")]))
            summ["pairs"] = _pairs_summary(bud.part(c)[2][r], got[(c.name, r, "pairs")][0],
                                           c.phi_limit_deg)
            summ["no_fault_hours_asked"] = bud.hours(r, c)
            summ["false_alarm_events"] = [e for ch in got.get((c.name, r, "nofault"), [])
                                          for e in ch["alarms"]]
            if only is not None:
                summ["note"] = (f"no-fault chunks {sorted(only)} only "
                                f"({summ['no_fault_hours']:.2f} h)")
            if cut:
                summ["note"] = (f"--time-limit {time_limit_s:g} s: {summ['no_fault_hours']:.2f} "
                                f"of the {summ['no_fault_hours_asked']:.2f} no-fault hours "
                                "asked flown (the first chunks)")
            su = setups[c.name]
            summ["bound_model"] = su.bound_model
            if su.trim is not None:
                summ["trim"] = {"airspeed_m_s": su.trim[0], "altitude_m": su.trim[1],
                                "span_m": su.trim[2]}
                summ["jsbsim_physics_hz"] = r * jsbsim_substeps(r)
            out_cases.append(summ)
    rc = cfg.robust
    result = {
        "quick": bool(quick), "seed": seed, "config": cfg.source, "rates_hz": list(rates),
        "executor": where,
        "onset_s": ONSET_S, "window_s": WINDOW_S, "recovery_s": RECOVERY_S,
        "phi_limit_deg": PHI_LIMIT_DEG, "detectors": DETECTORS,
        "bound": "full information (ftc_service.evaluation.bound): steady-state Kalman "
                 "predictor of the case's modelled plant (linear cases: the design model, its "
                 "disturbance and gusts as process noise; JSBSim cases: the trim linearisation "
                 "+ the gust states JSBSim flies, its MIL-F-8785C forms rotated into the body "
                 "by the wind azimuth, at the trim airspeed and altitude; "
                 "bound_s_median_milspec: the same with MIL-F-8785C's gusts as written), the "
                 f"fault's realised input, mean log-likelihood ratio >= ln 1e9 "
                 f"({BOUND_THRESHOLD:.1f} nats); target: median delay within "
                 f"{BOUND_FACTOR:g}x the bound",
        "detector_config": {"sprt": {"alpha": cfg.sprt.alpha, "beta": cfg.sprt.beta,
                                     "shift_sigma": list(cfg.sprt.shift_sigma)},
                            "robust": {"uncertainty": rc.uncertainty,
                                       "bound_gain": rc.bound_gain,
                                       "process_psd": list(rc.process_psd)}},
        "detector_config_by_case": {c.name: _detector_config(setups[c.name].cfg)
                                    for c in chosen},
        "cases": out_cases,
        "wall_s": time.perf_counter() - t0,
    }
    if report:
        result["report"] = write_report(result, report)
    return result


def _detector_config(cfg: config.Config) -> dict:
    rc = cfg.robust
    return {"sprt": {"alpha": cfg.sprt.alpha, "beta": cfg.sprt.beta,
                     "shift_sigma": list(cfg.sprt.shift_sigma)},
            "robust": {f.name: (list(v) if isinstance(v := getattr(rc, f.name), tuple) else v)
                       for f in fields(rc)}}


# ------------------------------------------------------------------------- the study
# The detector options of issue 12 measured side by side (``ftc-eval robustness --study``):
# each a configuration laid over the given one. "off" = the [robust] terms off.
_OFF = {"uncertainty": 0.0, "bound_gain": 0.0, "process_psd": [0.0] * 5}
STUDY_FAULTS = ("aileron:abrupt@{t:g}:magnitude=0.05", "aileron:abrupt@{t:g}:magnitude=0.1",
                "aileron:incipient@{t:g}:rate=0.05", "rudder:abrupt@{t:g}:magnitude=0.1")
STUDY_CASES = ("nominal", "linear-dispersion-0.1", "linear-dispersion-0.2", "linear-gust")


def study_options(cfg: config.Config, rate: float, seed: int = 0) -> list[tuple[str, dict]]:
    """(label, overrides) of every option; the Chen & Patton ones carry directions estimated
    from mismatch data (:func:`mismatch_directions`) or the gusts' own directions."""
    A, B, C, D, E = cfg.model.arrays()
    from aerosonde.dispersion import gust_matrix

    def fold(dirs):
        E2 = np.hstack([E, dirs])
        k = dirs.shape[1]
        presets = {n: {"psd": list(p.psd) + [0.0] * k} for n, p in cfg.disturbance.presets.items()}
        return {"model": {"E": E2.tolist()}, "disturbance": {"presets": presets},
                "robust": _OFF}
    svd = mismatch_directions(cfg, rate, 0.2, 2, seed=seed)
    return [
        ("before issue 12: SPRT 8/2/0.5 sigma, [robust] off", {"robust": _OFF}),
        ("SPRT 8 sigma only, [robust] off", {"sprt": {"shift_sigma": [8.0]}, "robust": _OFF}),
        ("Chen-Patton: 1 SVD mismatch direction into E", fold(svd[:, :1])),
        ("Chen-Patton: 2 SVD mismatch directions into E", fold(svd)),
        ("Chen-Patton: both gust directions into E", fold(gust_matrix(A, ["side", "roll"]))),
        ("bound 0.5 (unc 0.2), no process noise", {"robust": {"process_psd": [0.0] * 5}}),
        ("process noise, fixed, no bound", {"robust": {"bound_gain": 0.0, "adaptive": False}}),
        ("process noise, adaptive, no bound", {"robust": {"bound_gain": 0.0}}),
        ("bound 0.3 + adaptive process noise", {"robust": {"bound_gain": 0.3}}),
        ("bound 0.5 + adaptive process noise (default)", {}),
        ("bound 1.0 (worst case) + adaptive process noise", {"robust": {"bound_gain": 1.0}}),
    ]


def mismatch_directions(cfg: config.Config, rate: float, frac: float, k: int, rows: int = 40,
                        dur: float = 20.0, seed: int = 0) -> np.ndarray:
    """Chen & Patton (1999) ch. 4: the k dominant directions (n, k) of the state error the model
    mismatch excites, from data. Fly ``rows`` dispersed plants (+-frac) under the nominal design,
    collect m_k = (A'_d - A_d) x_k + (B'_d - B_d) u_k, remove its component in span(E) (already
    decoupled) and take the leading right singular vectors of the stacked m (the optimal rank-k
    approximation of the mismatch in the least-squares sense)."""
    from aerosonde.plant import zoh
    d = design(cfg, rate)
    A, B, C, D, E = cfg.model.arrays()
    pv = linear_variants(A, B, rows, frac, 10_000 + seed)

    class Collect:
        def __init__(self):
            self.x, self.u = [], []

        def update(self, t, res, y, x):
            self.x.append(x.copy())
            self.u.append(res.u.copy())
            return np.zeros(x.shape[0], bool)
    col = Collect()
    run_batch(d, fault_rows([None] * rows), dur, seed=seed, plant=pv, monitors=[col])
    X, U = np.array(col.x), np.array(col.u)
    assert pv.A is not None and pv.B is not None          # linear_variants disperses both
    parts = []
    for i in range(rows):
        Ad, Bd, _ = zoh(pv.A[i], pv.B[i], E, d.T_s)
        parts.append(X[:, i] @ (Ad - d.model.A_d).T + U[:, i] @ (Bd - d.model.B_d).T)
    M = np.concatenate(parts)
    Q, _ = np.linalg.qr(E)
    Q = Q[:, :np.linalg.matrix_rank(E)]
    M = M - (M @ Q) @ Q.T
    _, _, Vt = np.linalg.svd(M, full_matrices=False)
    return Vt[:k].T


def _chunk_study(cfg, case: Case, rate: float, rows: int, dur: float, runs: int, seed: int,
                 draw: int) -> dict:
    d = design(cfg, rate)
    tr = run_batch(d, fault_rows([None] * rows), dur, seed=seed,
                   plant=case_plant(case, cfg, rows, draw))
    delays: dict[str, dict] = {}
    out = {"hours": rows * dur / 3600, "false_alarms": int(tr.detections.sum()), "delays": delays}
    if runs:
        specs = [s.format(t=ONSET_S) for s in STUDY_FAULTS]
        fr = fault_rows([config.parse_fault_spec(s) for s in specs for _ in range(runs)])
        tr = run_batch(d, fr, ONSET_S + WINDOW_S, seed=seed + 1,
                       plant=case_plant(case, cfg, len(specs) * runs, draw + 5000))
        dl = tr.first_detection_s - ONSET_S
        for i, s in enumerate(specs):
            v = dl[i * runs:(i + 1) * runs]
            ok = np.isfinite(v) & (v > 0) & (v <= WINDOW_S)
            delays[s] = {"median": float(np.median(v[ok])) if ok.any() else None,
                         "detected_frac": float(ok.mean())}
    return out


def study(cfg: config.Config, rate: float = 100.0, hours: float = 1.0, runs: int = 40,
          seed: int = 0, jobs: int = 1, scheduler: str | None = None, quiet: bool = False,
          progress: str = "auto") -> dict:
    """The trade-off table of issue 12: false alarms per hour (``hours`` of no-fault flight per
    case) against the delays of the target faults (``runs`` per fault; not on the 0.1
    dispersion), for every option of :func:`study_options`, at ``rate``."""
    opts = study_options(cfg, rate, seed)
    rows = 200
    dur = hours * 3600 / rows
    tasks, keys = [], []
    for oi, (label, over) in enumerate(opts):
        c2 = config.load_dict(over, source=f"{cfg.source} + {label}", base=_as_dict(cfg))
        for ci, name in enumerate(STUDY_CASES):
            case = [c for c in CASES if c.name == name][0]
            tasks.append((_chunk_study, c2, case, rate, rows, dur,
                          0 if name == "linear-dispersion-0.1" else runs,
                          _seed(seed, ci, 0, 3, 0), _draw_seed(seed, ci, 3, 0)))
            keys.append((oi, name))
    bar = Progress(len(tasks), "robustness study", "off" if quiet else progress)
    with open_executor(scheduler, jobs) as ex:
        res = ex.map(_call, tasks, what="study chunk", progress=bar)
    bar.close()
    table = []
    for oi, (label, over) in enumerate(opts):
        cases: dict[str, dict] = {}
        row = {"option": label, "overrides": over, "cases": cases}
        for (o, name), r in zip(keys, res, strict=True):
            if o == oi:
                cases[name] = {"hours": r["hours"], "false_alarms": r["false_alarms"],
                               "false_alarms_per_hour": r["false_alarms"] / r["hours"],
                               "delays": r["delays"]}
        table.append(row)
    return {"rate_hz": rate, "hours_per_case": hours, "runs_per_fault": runs, "seed": seed,
            "faults": [s.format(t=ONSET_S) for s in STUDY_FAULTS], "options": table}


def study_table(st: dict) -> list[str]:
    """Markdown: per option, false alarms / h per case and median delays (detected)."""
    fs = st["faults"]
    head = ("| option | FA/h nominal | FA/h disp 0.1 | FA/h disp 0.2 | FA/h gust | "
            + " | ".join(f"{_short(f)} nom / 0.2 / gust" for f in fs) + " |")
    lines = [head, "|---|---|---|---|---|" + "---|" * len(fs)]
    for row in st["options"]:
        cs = row["cases"]
        fa = [f"{cs[n]['false_alarms_per_hour']:.3g}" for n in STUDY_CASES]
        cells = []
        for f in fs:
            parts = []
            for n in ("nominal", "linear-dispersion-0.2", "linear-gust"):
                dd = cs[n]["delays"][f]
                parts.append(f"{_ms(dd['median'])}" + ("" if dd["detected_frac"] >= 0.995
                                                       else f" ({_pct(dd['detected_frac'])})"))
            cells.append(" / ".join(parts))
        lines.append(f"| {row['option']} | " + " | ".join(fa) + " | " + " | ".join(cells) + " |")
    return lines


# -------------------------------------------------------------------------------- output
_ms, _pct = common.ms, common.pct


def _short(spec: str) -> str:
    """'aileron:abrupt@2:magnitude=0.05' -> 'aileron abrupt 0.05'."""
    head, _, rest = spec.partition("@")
    val = rest.partition(":")[2].partition("=")[2]
    return head.replace(":", " ").replace("incipient", "drift") + (f" {val}" if val else "")


def summary_table(res: dict) -> list[str]:
    """Markdown: per case and rate, the no-fault hours flown and every detector's false alarms
    per hour there (the service: count and rate), the time the service had a fault declared."""
    lines = ["| case | rate Hz | no-fault h | ftc false alarms (/h) | "
             + " | ".join(f"{b} /h" for b in BASELINES) + " | declared |",
             "|---|---|---|---|" + "---|" * len(BASELINES) + "---|"]
    for c in res["cases"]:
        base = " | ".join(f"{c['baselines'][b]['false_alarms_per_hour']:.3g}" for b in BASELINES)
        lines.append(f"| {c['name']} | {c['rate_hz']:g} | {c['no_fault_hours']:.2f} | "
                     f"{c['false_alarms']} ({c['false_alarms_per_hour']:.3g}) | {base} | "
                     f"{_pct(c['declared_frac'])} |")
    return lines


def fault_table(c: dict) -> list[str]:
    """Markdown: one case and rate, a row per fault: the service's delays, detection,
    isolation, the bound, |phi| after the fault; the baselines' median delays (detected)."""
    lines = [f"{c['name']} at {c['rate_hz']:g} Hz ({c['faults'][0]['runs']} runs per fault)", "",
             "| fault | ftc median / p95 ms | detected | isolation right (at declaration) | "
             "second surface named | kind right at declaration | "
             "bound ms (MIL-F-8785C's gusts in brackets) | "
             f"median within {BOUND_FACTOR:g}x bound | max abs(phi) deg median / max | within "
             f"{c.get('phi_limit_deg', PHI_LIMIT_DEG):g} deg | unrecoverable | "
             + " | ".join(BASELINES) + " |",
             "|---|---|---|---|---|---|---|---|---|---|---|" + "---|" * len(BASELINES)]
    by = {b: {f["scenario"]: f for f in c["baselines"][b]["faults"]} for b in BASELINES}
    for f in c["faults"]:
        s = f["scenario"]
        ph = f.get("phi_max_deg_median")
        phs = "-" if ph is None else f"{ph:.1f} / {f['phi_max_deg_max']:.1f}"
        base = " | ".join(f"{_ms(by[b][s]['delay_s_median'])} ({_pct(by[b][s]['detected_frac'])})"
                          for b in BASELINES)
        lines.append(f"| {_short(s)} | {_ms(f['delay_s_median'])} / {_ms(f['delay_s_p95'])} | "
                     f"{_pct(f['detected_frac'])} | {_pct(f['isolation_right_frac'])} "
                     f"({_pct(f.get('isolation_right_at_declaration_frac'))}) | "
                     f"{_pct(f.get('second_surface_named_frac'))} | "
                     f"{_pct(f.get('kind_right_at_declaration_frac'))} | "
                     f"{_bound_cell(f)} | {_yes(f.get('within_bound_target'))} | {phs} | "
                     f"{_pct(f.get('phi_within_limit_frac'))} | "
                     f"{_pct(f.get('unrecoverable_frac'))} | {base} |")
    return lines


def pair_table(c: dict) -> list[str]:
    """Markdown: one case and rate, a row per pair of surface faults (PAIR_FAULTS): the first
    detected, both surfaces named (and still at the end), the delay from the second fault's
    onset to both named."""
    lines = [f"{c['name']} at {c['rate_hz']:g} Hz, pairs of surface faults", "",
             "| pair | first detected | both named (at the end) | second named after its "
             "onset, median / p95 ms | pair model at the end | max abs(phi) median / max "
             "deg | phi ok | unrecoverable |", "|---|---|---|---|---|---|---|---|"]
    for f in c.get("pairs", []):
        parts = [x.strip() for x in f["scenario"].split("+")]
        name = " + ".join(f"{_short(x)} @{x.partition('@')[2].partition(':')[0]} s"
                          for x in parts)
        ph = f.get("phi_max_deg_median")
        phs = "-" if ph is None else f"{ph:.1f} / {f['phi_max_deg_max']:.1f}"
        lines.append(f"| {name} | "
                     f"{_pct(f['detected_frac'])} | {_pct(f['both_named_frac'])} "
                     f"({_pct(f['both_named_at_end_frac'])}) | "
                     f"{_ms(f['second_delay_s_median'])} / {_ms(f['second_delay_s_p95'])} | "
                     f"{_pct(f.get('pair_model_at_end_frac'))} | {phs} | "
                     f"{_pct(f.get('phi_within_limit_frac'))} | "
                     f"{_pct(f.get('unrecoverable_frac'))} |")
    return lines


def _yes(v) -> str:
    return "-" if v is None else ("yes" if v else "no")


def _bound_cell(f: dict) -> str:
    """The case's bound (ms), the milspec gusts' in brackets where the case has one."""
    b = _ms(f.get("bound_s_median"))
    if f.get("bound_s_median_milspec") is None:
        return b
    return f"{b} ({_ms(f['bound_s_median_milspec'])})"


def target_table(res: dict) -> list[str]:
    """Markdown: per case and rate, the issue's target faults: the service's median delay, the
    target BOUND_FACTOR x the case's bound and whether the median is within it, the issue's
    absolute target and whether it is met (ms)."""
    lines = ["| case | rate Hz | bound of | " + " | ".join(
        f"{_short(s)}: median; {BOUND_FACTOR:g}x bound (within); issue target (met)"
        for s in KEY_FAULTS) + " |", "|---|---|---|" + "---|" * len(KEY_FAULTS)]
    for c, cells in _key_fault_cells(res, lambda f: (
            f"{_ms(f['delay_s_median'])}; {_ms(f.get('bound_target_s'))} "
            f"({_yes(f.get('within_bound_target'))}); "
            f"{_ms(f.get('issue_target_s'))} ({_yes(f.get('issue_target_met'))})")):
        lines.append(f"| {c['name']} | {c['rate_hz']:g} | {c.get('bound_model', '-')} | "
                     + " | ".join(cells) + " |")
    return lines


def _key_fault_cells(res: dict, cell: Callable[[dict], str]) -> Iterator[tuple[dict, list[str]]]:
    """Per case of ``res``: the case and one ``cell(fault row)`` per :data:`KEY_FAULTS`."""
    for c in res["cases"]:
        by = {f["scenario"]: f for f in c["faults"]}
        yield c, [cell(by[s]) for s in KEY_FAULTS]


KEY_FAULTS = tuple(s.format(t=ONSET_S) for s in (
    "aileron:abrupt@{t:g}:magnitude=0.05", "aileron:abrupt@{t:g}:magnitude=0.1",
    "aileron:incipient@{t:g}:rate=0.05", "rudder:abrupt@{t:g}:magnitude=0.1"))


def key_table(res: dict) -> list[str]:
    """Markdown: per case and rate, the issue's target faults: the service's median / p95 delay
    (detected, isolation right) beside the bound of the case's plant (a JSBSim case: the
    gusts JSBSim flies; MIL-F-8785C's as written in brackets), all ms."""
    lines = ["| case | rate Hz | " + " | ".join(f"{_short(s)}: ftc median / p95 (det, iso); "
                                                 "bound" for s in KEY_FAULTS) + " |",
             "|---|---|" + "---|" * len(KEY_FAULTS)]
    for c, cells in _key_fault_cells(res, lambda f: (
            f"{_ms(f['delay_s_median'])} / {_ms(f['delay_s_p95'])} "
            f"({_pct(f['detected_frac'])}, {_pct(f['isolation_right_frac'])}); "
            f"{_bound_cell(f)}")):
        lines.append(f"| {c['name']} | {c['rate_hz']:g} | " + " | ".join(cells) + " |")
    return lines


def alarm_table(res: dict) -> list[str]:
    """Markdown: every no-fault alarm of the service (``false_alarm_events``, :class:`AlarmLog`)
    per case: where (chunk, row, time), which test, the state, the innovations (sigmas)."""
    lines = ["| case | chunk | row | t s | test | channel / shift | named | phi deg | "
             "p, r deg/s | beta deg | eta at alarm | eta mean 1 s | eta rms 1 s | bound |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]

    def v(a) -> str:
        return " ".join(f"{x:+.2f}" for x in a)
    for c in res["cases"]:
        for e in c.get("false_alarm_events", []):
            ch = e["channel_names"] or e["channels"]
            what = (f"{','.join(map(str, ch))} / {','.join(f'{m:g}' for m in e['shift_sigma'])}"
                    if e["test"] == "sprt" else "-")
            lines.append(
                f"| {c['name']} | {e['chunk']} | {e['row']} | {e['t_s']:.2f} | {e['test']} | "
                f"{what} | {e['surface'] or '-'} {e['kind']} | {e['phi_deg']:+.1f} | "
                f"{e['p_deg_s']:+.1f}, {e['r_deg_s']:+.1f} | {e['beta_deg']:+.2f} | "
                f"{v(e['eta'])} | {v(e['eta_mean'])} | {v(e['eta_rms'])} | {v(e['bound'])} |")
    return lines


def print_table(res: dict, out=None) -> None:
    out = out or sys.stdout

    def p(*a):
        print(*a, file=out)
    dc = res["detector_config"]
    p(f"ftc-eval robustness{' --quick' if res['quick'] else ''}: the detector on plants that "
      f"are not its model; fault onset {res['onset_s']:g} s, detection window "
      f"{res['window_s']:g} s, |phi| over {res['recovery_s']:g} s after onset; "
      f"[sprt] shifts {dc['sprt']['shift_sigma']}, [robust] {dc['robust']}")
    p("False alarms per hour of no-fault flight (baselines on the same rows, calibrated on the "
      "case's own calibration rows):")
    for line in summary_table(res):
        p(line)
    p("")
    p("Target faults: the service's delay (ms) beside the full-information bound of the case's "
      "plant (JSBSim cases: JSBSim's gusts; MIL-F-8785C's as written in brackets):")
    for line in key_table(res):
        p(line)
    p("")
    p(f"Issue 12's targets: median delay within {BOUND_FACTOR:g}x the case's bound, and the "
      "absolute targets (0.05 rad step also detected >= 99 %, p95 <= 150 ms):")
    for line in target_table(res):
        p(line)
    for c in res["cases"]:
        p("")
        for line in fault_table(c):
            p(line)
        if c.get("pairs"):
            p("")
            for line in pair_table(c):
                p(line)
    if res.get("alarms"):
        p("")
        p("No-fault alarms of the service, attributed (chunk: `--chunks J` flies it again; "
          "channels [beta, p, r, phi, psi]):")
        for line in alarm_table(res):
            p(line)
    for c in res["cases"]:
        if c.get("note"):
            p(f"{c['name']} at {c['rate_hz']:g} Hz: {c['note']}")
    p(f"Wall time {res['wall_s']:.0f} s ({res['executor'].get('kind', '?')}).")


def write_report(res: dict, out_dir: str) -> list[str]:
    """ROC curves per case (PNG), delay bars (PNG) and the tables (markdown) into ``out_dir``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    os.makedirs(out_dir, exist_ok=True)
    files = []
    cs = res["cases"]
    names = list(dict.fromkeys(c["name"] for c in cs))
    rates = res["rates_hz"]
    fig, axes = plt.subplots(len(names), len(rates), figsize=(4.6 * len(rates),
                             3.6 * len(names)), squeeze=False)
    for i, name in enumerate(names):
        for j, rate in enumerate(rates):
            ax = axes[i, j]
            c = [x for x in cs if x["name"] == name and x["rate_hz"] == rate]
            if not c:
                ax.axis("off")
                continue
            curves = [{"detector": k, "fa_per_hour": rc["fa_per_hour"],
                       "y": rc["detected_frac"]} for k, rc in c[0]["roc"].items()]
            common.plot_roc(ax, curves, c[0]["no_fault_hours"],
                            "fault runs detected within window", log_y=False)
            ax.set_ylim(-0.02, 1.02)
            ax.set_title(f"{name}, {rate:g} Hz", fontsize=9)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("ROC per case: detection vs false alarms per hour along each detector's "
                 "threshold (* operating point)", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    path = os.path.join(out_dir, "roc.png")
    fig.savefig(path, dpi=80)
    plt.close(fig)
    files.append(path)
    # delay bars: the service's median delay per fault row and case, the bound as a tick
    fig, axes = plt.subplots(1, len(rates), figsize=(6 * len(rates), 4.5), squeeze=False)
    for j, rate in enumerate(rates):
        ax = axes[0, j]
        cr = [x for x in cs if x["rate_hz"] == rate]
        w = 0.8 / max(len(cr), 1)
        for k, c in enumerate(cr):
            med = [np.nan if f["delay_s_median"] is None else 1e3 * f["delay_s_median"]
                   for f in c["faults"]]
            ax.bar(np.arange(len(FAULTS)) + k * w, med, w, label=c["name"])
            bd = [np.nan if f.get("bound_s_median") is None else 1e3 * f["bound_s_median"]
                  for f in c["faults"]]
            ax.plot(np.arange(len(FAULTS)) + k * w, bd, "k_", ms=8)
            ax.plot(np.arange(len(FAULTS)) + k * w, [BOUND_FACTOR * v for v in bd], "r_",
                    ms=6)
        ax.set_yscale("log")
        ax.set_xticks(np.arange(len(FAULTS)) + 0.4 - w / 2)
        ax.set_xticklabels([_short(s) for s in FAULTS], rotation=60, ha="right", fontsize=7)
        ax.set_ylabel(f"median delay (ms); black - = the case's bound, red - = "
                      f"{BOUND_FACTOR:g}x it", fontsize=7)
        ax.set_title(f"{rate:g} Hz")
        ax.legend(fontsize=7)
    fig.tight_layout()
    path = os.path.join(out_dir, "delays.png")
    fig.savefig(path, dpi=80)
    plt.close(fig)
    files.append(path)
    path = os.path.join(out_dir, "robustness.md")
    with open(path, "w") as fh:
        fh.write("# ftc-eval robustness\n\n")
        fh.write(f"Detector: {json.dumps(res['detector_config'])}. Fault onset "
                 f"{res['onset_s']:g} s, window {res['window_s']:g} s. Bound: {res['bound']}.\n\n")
        fh.write("## False alarms per case\n\n" + "\n".join(summary_table(res)) + "\n\n")
        fh.write("## Target faults beside the bound\n\n" + "\n".join(key_table(res)) + "\n\n")
        fh.write(f"## Issue 12's targets ({BOUND_FACTOR:g}x the bound; absolute)\n\n"
                 + "\n".join(target_table(res)) + "\n\n")
        fh.write("## Delay tables per case\n\n")
        for c in cs:
            fh.write("\n".join(fault_table(c)) + "\n\n")
        fh.write("![ROC](roc.png)\n\n![delays](delays.png)\n")
    files.append(path)
    return files


# -------------------------------------------------------------------------------- CLI
def add_arguments(p) -> None:
    common.add_arguments(p, "0.5 h of no-fault flight per case and rate, few fault runs "
                            "(about 5 min on 2 quiet cores)",
                         "ROC curves and delay tables (PNG + markdown) into DIR")
    p.add_argument("--case", action="append", default=None, metavar="NAME", dest="case",
                   help="a case to run (repeatable; default all: "
                        f"{', '.join(c.name for c in CASES)})")
    p.add_argument("--cases", nargs="+", default=None, metavar="NAME",
                   help="cases to run (the same as repeating --case)")
    p.add_argument("--hours", type=float, default=None, metavar="H",
                   help="no-fault hours per case and rate (default: 10 at 100 Hz in the full "
                        "run, 0.5 with --quick)")
    p.add_argument("--time-limit", type=float, default=None, metavar="S", dest="time_limit",
                   help="start no no-fault chunk once the run would pass S s of wall time; "
                        "each case then reports the hours it flew (no_fault_hours, beside "
                        "no_fault_hours_asked, and a note)")
    p.add_argument("--alarms", action="store_true",
                   help="also print every no-fault alarm of the service, attributed: chunk, "
                        "row, time, test (SPRT channel and shift, or GLR surface and shape), "
                        "state, innovations (the JSON has them always: false_alarm_events)")
    p.add_argument("--chunks", type=int, nargs="+", default=None, metavar="J",
                   help="fly only the no-fault chunks J (0 the first; seeded as in the whole "
                        "run, so a --hours 10 run's alarm flies again in its chunk alone)")
    p.add_argument("--bound", action="store_true",
                   help="instead: print issue 12's full-information bound table (turbulence x "
                        "target faults, per gust model: MIL-F-8785C as written, JSBSim's across "
                        "and along the wind, with air data; at each of --rates; "
                        "ftc_service.evaluation.bound) and exit")
    p.add_argument("--study", action="store_true",
                   help="instead: the trade-off table of the detector options (false alarms "
                        "per hour vs delays; 100 Hz, --study-hours per case)")
    p.add_argument("--study-hours", type=float, default=1.0, metavar="H",
                   help="no-fault hours per case and option in --study (default 1)")


def _study_print(st: dict) -> None:
    print(f"Detector options at {st['rate_hz']:g} Hz: {st['hours_per_case']:g} h "
          f"no-fault per case, {st['runs_per_fault']} runs per fault (median delay ms, "
          "detected when < 100 %)")
    for line in study_table(st):
        print(line)


def _bound_print(t: dict) -> None:
    from .bound import print_issue_table
    print_issue_table(t)


def run_cli(args, cfg: config.Config) -> int:
    names = None
    if args.case or args.cases:
        names = list(dict.fromkeys((args.case or []) + (args.cases or [])))
        bad = [c for c in names if c not in {x.name for x in CASES}]
        if bad:
            flag = "--case" if args.case and set(bad) & set(args.case) else "--cases"
            print(f"ftc-eval: error: {flag}: unknown {bad}; known: {[c.name for c in CASES]}",
                  file=sys.stderr)
            return 2
    if args.bound:
        from .bound import issue_table
        rates = [float(r) for r in (args.rates or [100.0])]
        return common.run(args, lambda: issue_table(cfg, rates_hz=rates), _bound_print)
    if args.study:
        if not (math.isfinite(args.study_hours) and 0 < args.study_hours <= 100):
            print("ftc-eval: error: --study-hours must be in (0, 100]", file=sys.stderr)
            return 2
        return common.run(args, lambda: study(
            cfg, rate=float((args.rates or [100.0])[0]), hours=args.study_hours, seed=args.seed,
            jobs=args.jobs, scheduler=args.scheduler, quiet=args.quiet,
            progress=args.progress), _study_print)
    bud = QUICK if args.quick else FULL
    if args.hours is not None:
        if not (math.isfinite(args.hours) and 0 < args.hours <= 1000):
            print("ftc-eval: error: --hours must be in (0, 1000]", file=sys.stderr)
            return 2
        bud = bud.with_hours(args.hours)
    if args.time_limit is not None and not (math.isfinite(args.time_limit)
                                            and args.time_limit > 0):
        print("ftc-eval: error: --time-limit must be > 0 s", file=sys.stderr)
        return 2
    if args.rates is not None:
        bad = [r for r in args.rates if float(r) not in bud.nofault]
        if bad:
            print(f"ftc-eval: error: --rates: {bad} not in {list(bud.rates_hz)}",
                  file=sys.stderr)
            return 2
    if args.chunks is not None:
        most = min(bud.part(c)[0][float(r)][0] for c in select_cases(names)
                   for r in (args.rates or bud.rates_hz))
        bad = [j for j in args.chunks if not 0 <= j < most]
        if bad:
            print(f"ftc-eval: error: --chunks: {bad} not in 0..{most - 1} (the no-fault chunks "
                  "of this budget; --hours sets their number)", file=sys.stderr)
            return 2

    def run():
        res = robustness(cfg, quick=args.quick, seed=args.seed, jobs=args.jobs,
                         scheduler=args.scheduler, quiet=args.quiet, cases=names,
                         rates=args.rates, report=args.report, budget=bud,
                         progress=args.progress, time_limit_s=args.time_limit,
                         chunks=args.chunks)
        res["alarms"] = bool(args.alarms)
        return res
    return common.run(args, run, print_table)
