"""Multiple Models Switching and Tuning supervisor over the LQG bank (thesis section 8.3), pure.

Every model's Kalman filter runs on the same data at every sample, so each has an
identification error (its innovation) e_i. The switching index is thesis form 4 (section 8.3.2)

    J_i(t) = a e_i^2(t) + b lambda int_0^t exp(-lambda (t - tau)) e_i^2(tau) dtau

with e_i^2 := e_i' S_i^-1 e_i + ln det S_i (minus twice the Gaussian log-likelihood, so models
with more freedom pay for their larger innovation covariance), computed recursively as
``mem <- exp(-lambda T) mem + (1 - exp(-lambda T)) e^2`` (the b-term is an exponentially
weighted mean). Which models may compete is the FDI's decision (``core``): nominal while no
fault is declared, the isolated actuator's models once one is, its stuck model only once the
fault is classified stuck or float. The active model changes to the argmin of J over the
*allowed* models when the challenger beats the incumbent by ``hysteresis`` and the incumbent
has been active for ``dwell_s`` (a change of the allowed set, e.g. a fault declaration, switches
at once).
Bumpless transfer: at a switch the command offset (old - new) is carried and decays with time
constant ``bumpless_tau_s``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["MmstParams", "index_update", "select"]


@dataclass(frozen=True)
class MmstParams:
    a: float
    b: float
    decay: float            # exp(-lambda T)
    dwell_samples: int
    hysteresis: float
    blend_decay: float      # exp(-T / tau_bumpless), 0 = no blending


def index_update(params: MmstParams, mem: np.ndarray, e2: np.ndarray,
                 active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Update the memory term with e2 (batch, models) where ``active`` (batch,); return (mem, J)."""
    new = params.decay * mem + (1.0 - params.decay) * e2
    mem = np.where(active[:, None], new, mem)
    return mem, params.a * e2 + params.b * mem


def select(params: MmstParams, J: np.ndarray, allowed: np.ndarray, current: np.ndarray,
           since_switch: np.ndarray) -> np.ndarray:
    """Next active model (batch,) given J (batch, models), ``allowed`` (batch, models) bool,
    the current model and samples since the last switch."""
    Ja = np.where(allowed, J, np.inf)
    best = np.argmin(Ja, axis=1)
    rows = np.arange(J.shape[0])
    cur_ok = allowed[rows, current]
    better = Ja[rows, best] + params.hysteresis < Ja[rows, current]
    dwell_ok = since_switch >= params.dwell_samples
    return np.where(~cur_ok, best, np.where(better & dwell_ok, best, current))
