"""What watches the campaign's flights: the detectors compared (the service's and the
baselines, each with its operating threshold and ROC threshold grid) and the ISE window."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...core.design import Design
from .. import baselines as bl

__all__ = ["DETECTORS", "BASELINES", "LEVEL_UNITS", "SWEEP", "Calibration", "IseWindow",
           "detectors", "sweep_arrays", "operating_thresholds"]

DETECTORS = {
    "ftc": "the service: whitened residuals, two-sided Wald SPRT (alpha=1e-9, beta=1e-3, M=8)",
    "thesis_sprt": "thesis 7.2.1 settings: one-sided SPRT, alpha=beta=0.2, M=1 sigma, "
                   "residual / stationary std (no whitening)",
    "fixed_threshold": "max |residual| / stationary std > c, c calibrated to 0 alarms on a "
                       "separate no-fault batch",
    "cusum": "two-sided CUSUM (k=0.5) on the whitened innovations, h calibrated to 0 alarms "
             "on a separate no-fault batch",
    "px4_attitude": "PX4 FailureDetector roll check |phi| > 60 deg for 0.3 s (nominal LQG)",
}
BASELINES, LEVEL_UNITS = bl.BASELINES, bl.LEVEL_UNITS
# ROC threshold grids (the operating point is prepended)
SWEEP = {
    "ftc": [4.0, 7.0, 10.0, 14.0, 30.0, 45.0],          # one sprt.update per level: keep short
    "thesis_sprt": [3.0, 5.0, 8.0, 12.0, 20.0, 30.0, 50.0, 80.0],
    "fixed_threshold": [3.0, 3.5, 4.0, 4.5, 5.0, 6.0, 7.0, 8.0],
    "cusum": [3.0, 5.0, 7.0, 9.0, 12.0, 16.0, 22.0, 30.0],
    "px4_attitude": [15.0, 30.0, 45.0],
}
THESIS_SPRT_THRESHOLD = math.log(4.0)     # ln((1 - beta) / alpha), alpha = beta = 0.2, nats
PX4_ROLL_LIMIT_DEG = 60.0


@dataclass(frozen=True)
class Calibration:
    """The thresholds calibrated on one rate's calibration no-fault batch (zero alarms on it)
    and what that batch was."""
    fixed: float                 # fixed threshold, |r| / sigma
    cusum: float                 # CUSUM h
    ftc_detections: int          # the service's detections on the batch (0 expected)
    hours: float                 # simulated hours of the batch
    wall: float                  # s, the sum of its chunks' times


class IseWindow:
    """Integral of phi^2 and beta^2 (true state) over [onset, onset + window) per row."""

    def __init__(self, design: Design, onset_s: np.ndarray, window_s: float):
        self.onset = np.asarray(onset_s, float)
        self.end = self.onset + window_s - 1e-9
        self.T = design.T_s
        self.c_beta = np.asarray(design.model.C[0], float)
        self.phi = np.zeros(self.onset.shape[0])
        self.beta = np.zeros(self.onset.shape[0])

    def update(self, t, res, y, x):
        w = (t >= self.onset - 1e-9) & (t < self.end)
        if w.any():
            self.phi += np.where(w, x[:, 3] ** 2, 0.0) * self.T
            self.beta += np.where(w, (x @ self.c_beta) ** 2, 0.0) * self.T
        return np.zeros(self.onset.shape[0], bool)


def _levels(name: str, operating: float) -> list[float]:
    return [operating] + SWEEP[name]


def detectors(d: Design, B: int, onset, calib: Calibration | None, which) -> dict[str, Any]:
    """The monitors of the detectors named in ``which`` for a batch of ``B`` rows with fault
    onsets ``onset`` (s; None: no fault), each at its operating threshold then along its ROC
    grid; the fixed threshold and CUSUM need the rate's ``calib``."""
    sig = bl.residual_sigma(d)
    out: dict[str, Any] = {}
    if "ftc" in which:
        out["ftc"] = bl.MainSprt(d, B, _levels("ftc", d.sprt.upper), onset)
    if "thesis_sprt" in which:
        out["thesis_sprt"] = bl.ThesisSprt(sig, B, levels=_levels("thesis_sprt",
                                                                   THESIS_SPRT_THRESHOLD),
                                           onset_s=onset)
    if "fixed_threshold" in which:
        assert calib is not None, "the fixed threshold needs the calibration"
        out["fixed_threshold"] = bl.FixedThreshold(
            sig, B, _levels("fixed_threshold", calib.fixed), onset)
    if "cusum" in which:
        assert calib is not None, "the CUSUM needs the calibration"
        out["cusum"] = bl.Cusum(d.p, B, _levels("cusum", calib.cusum), onset_s=onset)
    if "px4_attitude" in which:
        out["px4_attitude"] = bl.Px4Attitude(B, _levels("px4_attitude", PX4_ROLL_LIMIT_DEG),
                                             onset_s=onset)
    return out


def operating_thresholds(ftc_upper: float, calib: Calibration) -> dict[str, float]:
    """Every detector's operating threshold (unit ``LEVEL_UNITS``)."""
    return {"ftc": ftc_upper, "thesis_sprt": THESIS_SPRT_THRESHOLD,
            "fixed_threshold": calib.fixed, "cusum": calib.cusum,
            "px4_attitude": PX4_ROLL_LIMIT_DEG}


def sweep_arrays(det) -> dict:
    """A detector monitor's threshold sweep as plain arrays (a chunk's result)."""
    sw = det.sweep
    return dict(levels=sw.levels.copy(), first_s=sw.first_s, count=sw.count,
                count_pre=sw.count_pre, stat_max=sw.stat_max)
