"""Two-sided Wald sequential probability ratio test, per channel, batch-shaped (pure).

Thesis chapter 7, with Wald's decision rules (the thesis's section 7.2.1 states them backwards).
For a normalised innovation eta_k ~ N(0, 1) under H0 and N(+/-M, 1) under H1, the log-likelihood
ratio of each side accumulates (eq. 7.20 with sigma = 1)

    S+_k = S+_{k-1} + M (eta_k - M / 2),      S-_k = S-_{k-1} - M (eta_k + M / 2)

and each side decides against Wald's thresholds (eqs. 7.21-7.22)

    S >= ln((1 - beta) / alpha)  -> accept H1: alarm, then restart at 0
    S <= ln(beta / (1 - alpha))  -> accept H0: restart at 0
    otherwise                    -> continue sampling.

Running a restarted SPRT on every channel and both signs makes a monitor. Several shifts M may
run side by side on every channel (a large one answers a large fault in one sample, a small one
accumulates evidence of a small fault; each keeps Wald's thresholds, so the false-alarm budget
is per test). :func:`update` is one pure step of it:
``update(params, state, eta, active) -> (state, alarm, accept_h0, llr)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["SprtParams", "thresholds", "init", "trial", "update"]


_SIDES = np.array([1.0, -1.0])     # positive-mean side, negative-mean side


def thresholds(alpha: float, beta: float) -> tuple[float, float]:
    """Wald's (lower, upper) log thresholds ``(ln(beta/(1-alpha)), ln((1-beta)/alpha))``."""
    if not (0 < alpha < 1 and 0 < beta < 1 and alpha + beta < 1):
        raise ValueError(f"need 0 < alpha, beta and alpha + beta < 1; got {alpha}, {beta}")
    return math.log(beta / (1 - alpha)), math.log((1 - beta) / alpha)


@dataclass(frozen=True)
class SprtParams:
    """``shift``: the mean shifts M tested for, in innovation standard deviations; a scalar, a
    list of S shifts, or an array (channels, S). Stored as (channels or 1, S)."""
    alpha: float
    beta: float
    shift: np.ndarray
    lower: float = field(init=False)
    upper: float = field(init=False)

    def __post_init__(self):
        lo, hi = thresholds(self.alpha, self.beta)
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)
        M = np.asarray(self.shift, float)
        M = M.reshape(1, -1) if M.ndim < 2 else M
        if not (M.size and np.all(M > 0)):
            raise ValueError("SPRT shifts must be > 0")
        object.__setattr__(self, "shift", M)

    @property
    def n_shifts(self) -> int:
        return self.shift.shape[-1]


def init(batch: int, channels: int, n_shifts: int = 1) -> np.ndarray:
    """SPRT state: (batch, channels, shifts, 2) log-likelihood ratios [positive, negative side]."""
    return np.zeros((batch, channels, n_shifts, 2))


def trial(params: SprtParams, state: np.ndarray, eta: np.ndarray,
          bound: np.ndarray | None = None) -> np.ndarray:
    """The log-likelihood ratios of every shift and side after this sample, before any
    restart (batch, channels, shifts, 2): ``state`` plus the increments of :func:`update`
    (M (+-eta - b - M/2); b = ``bound``, None for Wald's test). Which of them reach
    ``params.upper`` is which shift and side fires (``evaluation.robustness.AlarmLog``)."""
    M = params.shift[..., None]                    # (channels or 1, shifts, 1)
    if bound is None:
        return state + M * (eta[..., None, None] * _SIDES - M / 2)
    return state + M * (eta[..., None, None] * _SIDES - bound[..., None, None] - M / 2)


def update(params: SprtParams, state: np.ndarray, eta: np.ndarray,
           active: np.ndarray | None = None, bound: np.ndarray | None = None
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One SPRT step on normalised innovations ``eta`` (batch, channels), every shift and side.

    ``bound`` (batch, channels) >= 0, optional: the model-error bound on |eta| (``robust``);
    each side then tests against the least favourable mean it allows, increments
    M (+eta - b - M/2) and M (-eta - b - M/2). None (or 0) is Wald's test above.

    Returns ``(state, alarm, accept_h0, llr)``: ``alarm`` (batch, channels) where either side
    (of any shift) reached the upper threshold, ``accept_h0`` (batch, channels) where both sides
    are at rest (just restarted after accepting H0, or at 0), ``llr`` (batch, channels) the
    larger side's log-likelihood ratio reached this sample, before any restart (what to plot or
    publish).
    Rows with ``active`` False keep their state.
    """
    lo, hi = params.lower, params.upper
    new = trial(params, state, eta, bound)
    llr = new.max(axis=(-2, -1))
    fire = new >= hi
    rest = new <= lo
    new = np.where(fire | rest, 0.0, new)
    alarm = np.asarray(fire.any(axis=(-2, -1)))
    accept = (rest | (new == 0.0)).all(axis=(-2, -1)) & ~alarm
    if active is not None and not np.all(active):
        act = np.asarray(active, bool)[:, None]
        new = np.where(act[..., None, None], new, state)
        alarm &= act
        accept &= act
        llr = np.where(act, llr, state.max(axis=(-2, -1)))
    return new, alarm, accept, llr
