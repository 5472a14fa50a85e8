"""Replaying innovations into the step GLR of a one-row core (``engine.Core._glr``), for the
GLR option tests (test_glr_highpass, test_glr_bias)."""
from __future__ import annotations

import numpy as np

from ftc_service.core import Core


def feed(d, eta: np.ndarray) -> tuple[int, int, Core]:
    """Replay eta (T, p) into the GLR of a one-row Core of design ``d`` (numpy reference):
    (first alarm sample or -1, the surface it names or -1, the core)."""
    core = Core(d, 1, backend="numpy")
    run, seed = np.ones(1, bool), np.zeros(1, bool)
    for t in range(eta.shape[0]):
        core._glr(eta[None, t], run, seed)
        if core._glr_alarm[0]:
            return t, int(core._glr_surface[0]), core
    return -1, -1, core


def held_step(psi: np.ndarray, a: float, onset: int, samples: int) -> np.ndarray:
    """The normalised innovations (samples, p) of a surface step of ``a`` rad from sample
    ``onset`` on: ``a`` times its signature psi (N, p) (``Design.glr_psi``), held at its last
    value after N samples."""
    eta = np.zeros((samples, psi.shape[1]))
    n = psi.shape[0]
    eta[onset:onset + n] = a * psi
    eta[onset + n:] = a * psi[-1]
    return eta
