"""Baseline fault detectors for ``ftc-eval campaign``: pure, batch-shaped monitors.

Each class is a ``run_batch`` monitor
(``ftc_service.evaluation.scenario.run_batch(..., monitors=[...])``):
``update(t, res, y, x) -> alarm (B,) bool`` is called at every sample with the core's
:class:`~ftc_service.core.StepResult` ``res``; it returns one *alarm event* per row (True at the
sample the detector raises an alarm; a detector that stays above its threshold raises one event,
not one per sample). They read the residual / innovation the core computed (no second observer
or whitening filter) and never change the loop.

Every detector runs a whole vector of thresholds at once, ``levels`` (L,), ``levels[0]`` the
operating point whose events ``update`` returns; the others feed ROC curves. Per row and level
the online bookkeeping (:class:`Sweep`) keeps the first event after the row's fault onset
(``first_s`` (B, L), nan if none), the events before onset (``count_pre``) and all events
(``count``); ``stat_max`` (B,) is the running maximum of the operating statistic before any
reset (with ``levels[0] = inf`` this is the calibration statistic: the smallest threshold that
would have raised no alarm). Nothing per sample is stored.

Detectors:

* :class:`ThesisSprt` -- the thesis's own settings (ch. 7.2.1): a *one-sided* SPRT for a
  positive mean shift M = 1 sigma, alpha = beta = 0.2, on the raw decoupled residual of each
  channel divided by its stationary std (no whitening), restarted after each decision.
  Reading: the thesis tests H0: mean 0 against H1: mean +M (the log-likelihood ratio of eq. 7.20
  with sigma = 1 after normalisation) with thresholds ln((1 - beta)/alpha) = ln 4 and
  ln(beta/(1 - alpha)) = -ln 4; we apply Wald's decision rules the right way round (the thesis
  text states them backwards, see ``sprt``), and a negative shift only drives the statistic to
  the lower threshold (never alarms). Alarm when any channel accepts H1.
* :class:`FixedThreshold` -- alarm when max_i |r_i| / sigma_i > c (sigma_i stationary std of
  the raw residual channel i); an event at each upward crossing.
* :class:`Cusum` -- Page's two-sided CUSUM per channel on the whitened innovations eta:
  g+ = max(0, g+ + eta - k), g- = max(0, g- - eta - k); alarm when g >= h, that side then reset
  to 0. Reference value k = 0.5 (tuned for a 1 sigma shift, like the thesis's M).
* :class:`Px4Attitude` -- PX4 ``FailureDetector`` roll check: |phi| (measured) above 60 deg
  continuously for 0.3 s (``FD_FAIL_R``, ``FD_FAIL_R_TTRI``; systemlib hysteresis: the flag
  sets at the first sample at least 0.3 s after the condition became true, clears when it is
  false). Levels are roll limits (deg).
* :class:`MainSprt` -- a replica of the service's detector for ROC sweeps: the core's own
  ``sprt.update`` (two-sided Wald SPRT, M = ``sprt.shift_sigma``, the core's model-error bound)
  on the core's whitened innovations, with the upper threshold swept
  (alpha = (1 - beta) exp(-upper), beta fixed); at ``levels[0] = design.sprt.upper`` its events
  are the core's SPRT alarms.

The fixed threshold and the CUSUM are "tuned to the same false-alarm rate as the main detector"
by :func:`calibrated_threshold`: the main detector raises no alarm in the campaign's no-fault
hours, so their threshold is the largest statistic seen over a separate no-fault calibration
batch (the smallest threshold with zero alarms there); they are then evaluated on fresh data.
"""
from __future__ import annotations

import math

import numpy as np

from ..core import sprt as _sprt
from ..core.design import Design

__all__ = ["Sweep", "ThesisSprt", "FixedThreshold", "Cusum", "Px4Attitude", "MainSprt",
           "residual_sigma", "calibrated_threshold", "BASELINES", "LEVEL_UNITS"]

# the baselines the evaluations compare the service's detector with, and the unit of each
# detector's threshold (what its ROC sweeps)
BASELINES = ("thesis_sprt", "fixed_threshold", "cusum", "px4_attitude")
LEVEL_UNITS = {"ftc": "SPRT upper threshold, nats", "thesis_sprt": "SPRT upper threshold, nats",
               "fixed_threshold": "|r|/sigma", "cusum": "CUSUM h",
               "px4_attitude": "roll limit, deg"}


def residual_sigma(design: Design) -> np.ndarray:
    """(p,) stationary std of each raw decoupled residual channel under H0 (no fault)."""
    w = design.whitening
    return np.sqrt(w.rm + w.p_stationary)


def calibrated_threshold(stat_max: np.ndarray) -> float:
    """Threshold with zero alarms on a calibration batch: its largest statistic."""
    v = float(np.max(stat_max))
    if not math.isfinite(v):
        raise ValueError("calibration statistic is not finite")
    return v


class Sweep:
    """Per-row, per-level bookkeeping of alarm events (pure arrays, no per-sample storage)."""

    def __init__(self, batch: int, levels, onset_s=None):
        self.levels = np.atleast_1d(np.asarray(levels, float))
        L = self.levels.shape[0]
        self.onset = (np.full(batch, np.inf) if onset_s is None
                      else np.asarray(onset_s, float).reshape(batch))
        self.first_s = np.full((batch, L), np.nan)
        self.count = np.zeros((batch, L), int)
        self.count_pre = np.zeros((batch, L), int)
        self.stat_max = np.full(batch, -np.inf)

    def record(self, t: float, events: np.ndarray) -> np.ndarray:
        """Book events (B, L) at time t; return the operating level's events (B,)."""
        if events.any():
            post = (t > self.onset)[:, None]
            self.count += events
            self.count_pre += events & ~post
            new = events & post & np.isnan(self.first_s)
            self.first_s[new] = t
        return events[:, 0].copy()


class _Detector:
    name = "detector"

    def __init__(self, batch: int, levels, onset_s=None):
        self.batch = batch
        self.sweep = Sweep(batch, levels, onset_s)

    @property
    def levels(self) -> np.ndarray:
        return self.sweep.levels

    def _book(self, t, stat, events):
        np.maximum(self.sweep.stat_max, stat, out=self.sweep.stat_max)
        return self.sweep.record(t, events)


class ThesisSprt(_Detector):
    """One-sided (positive mean) SPRT on residual / stationary std, no whitening (thesis 7.2.1).

    ``levels`` are upper thresholds (nats); default the thesis's ln((1-beta)/alpha) only. The
    lower threshold stays ln(beta/(1-alpha)).
    """
    name = "thesis_sprt"

    def __init__(self, sigma, batch: int, alpha: float = 0.2, beta: float = 0.2,
                 shift: float = 1.0, levels=None, onset_s=None):
        lo, hi = _sprt.thresholds(alpha, beta)
        levels = [hi] if levels is None else levels
        super().__init__(batch, levels, onset_s)
        self.sigma = np.asarray(sigma, float)
        self.lower = lo
        self.shift = float(shift)
        self.S = np.zeros((batch, self.sigma.shape[0], self.levels.shape[0]))

    def step(self, t: float, residual: np.ndarray) -> np.ndarray:
        M = self.shift
        x = residual / self.sigma
        S = self.S + (M * (x - M / 2))[..., None]               # (B, p, L)
        stat = S[..., 0].max(axis=1)
        fire = S >= self.levels
        S[fire | (S <= self.lower)] = 0.0
        self.S = S
        return self._book(t, stat, fire.any(axis=1))

    def update(self, t, res, y, x):
        return self.step(t, res.residual)


class FixedThreshold(_Detector):
    """max_i |r_i| / sigma_i > c; an event at each upward crossing. ``levels`` are c values."""
    name = "fixed_threshold"

    def __init__(self, sigma, batch: int, levels, onset_s=None):
        super().__init__(batch, levels, onset_s)
        self.sigma = np.asarray(sigma, float)
        self.above = np.zeros((batch, self.levels.shape[0]), bool)

    def step(self, t: float, residual: np.ndarray) -> np.ndarray:
        stat = np.abs(residual / self.sigma).max(axis=1)
        above = stat[:, None] > self.levels
        ev = above & ~self.above
        self.above = above
        return self._book(t, stat, ev)

    def update(self, t, res, y, x):
        return self.step(t, res.residual)


class Cusum(_Detector):
    """Two-sided CUSUM per channel on whitened innovations; reset to 0 after an alarm."""
    name = "cusum"

    def __init__(self, channels: int, batch: int, levels, k: float = 0.5, onset_s=None):
        super().__init__(batch, levels, onset_s)
        self.k = float(k)
        self.g = np.zeros((batch, channels, 2, self.levels.shape[0]))

    def step(self, t: float, eta: np.ndarray) -> np.ndarray:
        inc = np.stack([eta - self.k, -eta - self.k], axis=-1)[..., None]    # (B, p, 2, 1)
        g = np.maximum(self.g + inc, 0.0)
        stat = g[..., 0].max(axis=(1, 2))
        fire = g >= self.levels
        g[fire] = 0.0
        self.g = g
        return self._book(t, stat, fire.any(axis=(1, 2)))

    def update(self, t, res, y, x):
        return self.step(t, res.innovation)


class Px4Attitude(_Detector):
    """|phi| > limit (deg) for hold_s; ``levels`` roll limits in degrees (default 60)."""
    name = "px4_attitude"

    def __init__(self, batch: int, levels=(60.0,), hold_s: float = 0.3, onset_s=None,
                 phi_index: int = 3):
        super().__init__(batch, levels, onset_s)
        self.hold_s = float(hold_s)
        self.limit = np.radians(self.levels)
        self.idx = phi_index
        self.since = np.full((batch, self.levels.shape[0]), np.nan)   # condition true since
        self.flag = np.zeros((batch, self.levels.shape[0]), bool)

    def step(self, t: float, phi: np.ndarray) -> np.ndarray:
        a = np.abs(phi)
        cond = a[:, None] > self.limit
        self.since = np.where(cond, np.where(np.isnan(self.since), t, self.since), np.nan)
        flag = cond & (t - self.since >= self.hold_s - 1e-9)
        ev = flag & ~self.flag
        self.flag = flag
        return self._book(t, np.degrees(a), ev)

    def update(self, t, res, y, x):
        return self.step(t, y[:, self.idx])


class MainSprt(_Detector):
    """The core's two-sided SPRT (``sprt.update``) on its innovations, upper threshold swept."""
    name = "ftc"

    def __init__(self, design: Design, batch: int, levels=None, onset_s=None):
        beta = design.sprt.beta
        levels = [design.sprt.upper] if levels is None else levels
        super().__init__(batch, levels, onset_s)
        self.params = [_sprt.SprtParams(alpha=(1 - beta) * math.exp(-u), beta=beta,
                                        shift=design.sprt.shift) for u in self.levels]
        self.state = [_sprt.init(batch, design.p, design.sprt.n_shifts) for _ in self.levels]

    def step(self, t: float, eta: np.ndarray, tested: np.ndarray | None = None,
             bound: np.ndarray | None = None) -> np.ndarray:
        """``tested``: rows where the core ran its test this sample (it skips seeds and gaps);
        ``bound``: the model-error bound the core's SPRT allowed for (``robust``)."""
        ev = np.empty((self.batch, len(self.params)), bool)
        stat = None
        for i, p in enumerate(self.params):
            self.state[i], alarm, _, llr = _sprt.update(p, self.state[i], eta, tested, bound)
            ev[:, i] = alarm.any(axis=1)
            if i == 0:
                stat = llr.max(axis=1)
        return self._book(t, stat, ev)

    def update(self, t, res, y, x):
        return self.step(t, res.innovation, res.tested, res.bound)
