"""Control surfaces of a batch of vehicles: faults, mechanical and rate limits. Pure, batch-shaped.

The one definition of what a surface does with its command, used by the simulator (a batch of
one) and by the offline evaluator (a batch of Monte Carlo runs). Shapes: ``B`` rows (vehicles),
two surfaces [aileron, rudder] per row, ``S`` sub-steps per call. Angles rad, times s.

Each (row, surface) holds at most one fault: a kind (``config.FAULT_KINDS`` index, -1 none),
an onset and three parameters ``p1`` (magnitude | rate | amplitude | - | - | factor), ``p2``
(period) and ``p3`` (width). The fault is **active** at a sub-step starting at t when
t >= onset - EPS. With u the command held over the sub-step and tau = t - onset:

* target: ``abrupt`` u + magnitude; ``incipient`` u + rate * max(tau, 0); ``intermittent``
  u + amplitude inside the pulses [j * period, j * period + width) of tau (``pulse_on``), else u;
  ``loss`` factor * u; no (or no active) fault: u;
* deflection = the target clipped to +/- the mechanical limit, then (if the surface has a rate
  limit r) held within r * h of the deflection of the previous sub-step. The deflection is
  always within the limits, so this equals rate-limiting first and clipping after;
* ``stuck``: the deflection is frozen at the value it held over the sub-step *before* the first
  active sub-step (captured then, so a stuck onset on a sample boundary freezes what the previous
  period flew); no limit applies to it (it is already in range). A stuck replacing a stuck keeps
  the value;
* ``float``: deflection 0 (the surface trails: no moment), no rate limit.

Sub-steps are evaluated in time order and the state (the deflection held over the latest
sub-step, the frozen values) carries over between calls, so calling with S sub-steps at once or
S times with one is the same arithmetic. Initially every surface is at 0 with no fault.
"""
from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

import numpy as np

import config


def _clip_ufunc() -> Callable[..., Any]:
    """The clip ufunc itself: numpy.clip's Python wrapper costs more than the arithmetic."""
    for name in ("numpy._core.umath", "numpy.core.umath"):      # numpy >= 2, numpy < 2
        try:
            return importlib.import_module(name).clip
        except (ImportError, AttributeError):
            continue
    return np.clip


_clip = _clip_ufunc()

__all__ = ["Surfaces", "fault_params", "pulse_on", "substep_times", "EPS", "KIND_CODE", "ABRUPT",
           "INCIPIENT", "INTERMITTENT", "STUCK", "FLOAT", "LOSS", "NONE", "TIME_VARYING"]

EPS = 1e-9  # time tolerance (s) for onsets and pulse edges on the sub-step grid

KIND_CODE = {k: i for i, k in enumerate(config.FAULT_KINDS)}
NONE = -1
ABRUPT, INCIPIENT, INTERMITTENT, STUCK, FLOAT, LOSS = (
    KIND_CODE[k] for k in ("abrupt", "incipient", "intermittent", "stuck", "float", "loss"))
TIME_VARYING = (INCIPIENT, INTERMITTENT)   # the deflection moves under a constant command


def fault_params(kind: str, params: dict) -> tuple[float, float, float]:
    """(p1, p2, p3) of a fault of ``kind`` from its named parameters (defaults filled from
    ``config.FAULT_DEFAULTS``): p1 = magnitude | rate | amplitude | factor, p2 = period,
    p3 = width."""
    full = dict(config.FAULT_DEFAULTS[kind])
    full.update(params)
    p1 = full.get("magnitude", full.get("rate", full.get("amplitude", full.get("factor", 0.0))))
    return float(p1), float(full.get("period", 1.0)), float(full.get("width", 0.0))


def pulse_on(tau, period, width):
    """True inside the pulses of a train that starts at tau = 0 (arrays or floats)."""
    tau = np.asarray(tau, float)
    return (tau >= -EPS) & (np.fmod(tau + EPS, period) < width)


def substep_times(k: int, rate_hz: float, substeps: int) -> np.ndarray:
    """Start times of the sub-steps of telemetry period k: (k N + i) / (rate N), i < N."""
    N = int(substeps)
    return (k * N + np.arange(N, dtype=float)) / (float(rate_hz) * N)


class Surfaces:
    """Deflections of the two surfaces of ``batch`` vehicles.

    ``limits`` and ``rate_limits`` (rad, rad/s; 0 = no rate limit) are per surface, ``h`` the
    physics sub-step (s). State: ``delta`` (B, 2), the deflection held over the latest sub-step.
    ``slewing`` (B,) is True for rows where a rate limit kept a surface short of its target in
    the latest sub-step computed (that row keeps moving under a constant command).
    """

    def __init__(self, limits, rate_limits, h: float, batch: int = 1) -> None:
        self.lim = np.asarray(limits, float).reshape(2)
        self.nlim = -self.lim
        self.rate = np.asarray(rate_limits, float).reshape(2)
        self.h = float(h)
        self.max_step = self.rate * self.h
        self.rate_on = bool(np.any(self.rate > 0.0))
        # a surface without a rate limit may move by any amount in one sub-step
        self._step = np.where(self.rate > 0.0, self.max_step, np.inf)
        B = int(batch)
        self.B = B
        self.delta = np.zeros((B, 2))
        self.slewing = np.zeros(B, bool)
        self.kind = np.full((B, 2), NONE)
        self.onset = np.full((B, 2), np.inf)
        self.p1 = np.zeros((B, 2))
        self.p2 = np.ones((B, 2))
        self.p3 = np.zeros((B, 2))
        self.frozen = np.full((B, 2), np.nan)
        self._refresh()

    # ----------------------------------------------------------------------- fault table
    def set_fault(self, j: int, kind: int, onset, p1=0.0, p2=1.0, p3=0.0, rows=None) -> None:
        """Put a fault of ``kind`` (code, NONE clears) on surface j of ``rows`` (all if None),
        replacing any; parameters broadcast over the rows. A stuck freezes, at its first active
        sub-step, the deflection held over the sub-step before."""
        r = slice(None) if rows is None else rows
        self.kind[r, j] = kind
        self.onset[r, j] = np.where(np.asarray(kind) == NONE, np.inf, onset)
        self.p1[r, j] = p1
        self.p2[r, j] = p2
        self.p3[r, j] = p3
        self.frozen[r, j] = np.nan
        self._refresh()

    def clear_fault(self, j: int, rows=None) -> None:
        self.set_fault(j, NONE, np.inf, rows=rows)

    def set_rows(self, actuator, kind, onset, p1, p2, p3) -> None:
        """One fault (or none: actuator or kind -1) per row, each a (B,) array."""
        actuator = np.asarray(actuator)
        kind = np.where(actuator >= 0, np.asarray(kind), NONE)
        for j in (0, 1):
            on = (actuator == j) & (kind != NONE)
            self.kind[:, j] = np.where(on, kind, NONE)
            self.onset[:, j] = np.where(on, onset, np.inf)
            self.p1[:, j] = np.where(on, p1, 0.0)
            self.p2[:, j] = np.where(on, p2, 1.0)
            self.p3[:, j] = np.where(on, p3, 0.0)
        self.frozen[:] = np.nan
        self._refresh()

    def _refresh(self) -> None:
        """Coefficients of target = gain u + bias + slope max(tau, 0) + amp pulse(tau)."""
        k = self.kind
        self._onset_e = self.onset - EPS
        self._tau0 = np.where(k == NONE, 0.0, self.onset)    # finite: tau never inf - inf
        self._gain = np.where(k == LOSS, self.p1, 1.0)
        self._bias = np.where(k == ABRUPT, self.p1, 0.0)
        self._slope = np.where(k == INCIPIENT, self.p1, 0.0)
        self._amp = np.where(k == INTERMITTENT, self.p1, 0.0)
        self._fixed = (k == STUCK) | (k == FLOAT)
        self._any = bool(np.any(k != NONE))
        self._has_gain = bool(np.any(k == LOSS))
        self._has_bias = bool(np.any(k == ABRUPT))
        self._has_ramp = bool(np.any(k == INCIPIENT))
        self._has_pulse = bool(np.any(k == INTERMITTENT))
        self._has_fixed = bool(np.any(self._fixed))
        self._tv = (k == INCIPIENT) | (k == INTERMITTENT)
        self._stuck = k == STUCK
        self._has_stuck = bool(np.any(self._stuck))
        on = self._onset_e[k != NONE]
        self._all_on = float(on.max()) if on.size else -np.inf   # every fault active from here
        self._frozen_changed()

    def _frozen_changed(self) -> None:
        self._capture = bool(np.any(self._stuck & np.isnan(self.frozen)))   # a stuck to freeze
        self._hold = np.where(self._stuck, self.frozen, 0.0)     # stuck: frozen; float: 0

    # ----------------------------------------------------------------------- queries
    def varying(self, t0: float, t1: float, rows=None) -> np.ndarray:
        """(b,) rows whose deflection can change between the sub-steps starting in [t0, t1]
        under a constant command because of their faults (a fault starts after t0, or a ramp
        or pulse train is active). Rate limiting is reported by ``slewing``."""
        if not self._any:
            return np.zeros(self.B if rows is None else len(rows), bool)
        r = slice(None) if rows is None else rows
        oe = self._onset_e[r]
        on_by_t1 = oe <= t1
        starts = on_by_t1 & (oe > t0)
        return np.any(starts | (on_by_t1 & self._tv[r]), axis=-1)

    # ----------------------------------------------------------------------- deflections
    def period(self, t, u):
        """One telemetry period of sub-steps starting at ``t`` (N,) with the command u (B, 2)
        held: ``(first, rows, seq)``. Every row holds ``first`` (B, 2) over the whole period
        except ``rows`` (index array: a fault starts or moves, or a rate limit slews), whose
        sub-step deflections are ``seq`` (N, len(rows), 2). Commits the state."""
        t = np.asarray(t, float)
        first = self.deflect(t[:1], u)[0]
        vary = self.varying(t[0], t[-1])
        if self.rate_on:
            vary |= self.slewing
        rows = np.nonzero(vary)[0]
        if rows.size == 0 or t.shape[0] == 1:
            return first, rows[:0], np.empty((t.shape[0], 0, 2))
        rest = self.deflect(t[1:], u[rows], rows=rows)
        return first, rows, np.concatenate([first[rows][None], rest], axis=0)

    def deflect(self, t, u, rows=None, commit: bool = True) -> np.ndarray:
        """Deflections (S, b, 2) of the sub-steps starting at times ``t`` (S,), in order.

        ``u``: commands (b, 2) held over all S sub-steps, or (S, b, 2) one per sub-step.
        ``rows``: index array of the rows computed (all if None; b = its length).
        ``commit``: update the state (held deflection, frozen values, ``slewing``) of those rows.
        """
        u = np.asarray(u, float)
        if u.ndim == 2:
            u = u[None]
        S = len(t)
        r = slice(None) if rows is None else rows
        act = None                    # None: every fault of the batch active, stuck values known
        if self._any:
            if t[0] < self._all_on or self._capture:
                act = self._onset_e[r] <= np.asarray(t, float).reshape(S, 1, 1)   # (S, b, 2)
            tgt = _clip(self._target(t, u, act, r), self.nlim, self.lim)
        else:
            tgt = _clip(u, self.nlim, self.lim)
        if tgt.shape[0] != S:
            tgt = np.repeat(tgt, S, axis=0)
        slew = None
        if self.rate_on:
            prev = self.delta[r]
            step = self._step
            p = prev
            for s in range(S):
                p = _clip(tgt[s], p - step, p + step)
                if s < S - 1:
                    tgt[s] = p
            slew = p != tgt[-1]                                # (b, 2) short of the target
            tgt[-1] = p
        if self._has_fixed:
            if act is None:
                fixed = self._fixed[r]
                tgt = np.where(fixed, self._hold[r], tgt)
            else:
                fixed = act & self._fixed[r]
                hold = self._held(tgt, act, r, commit) if self._has_stuck else 0.0
                tgt = np.where(fixed, hold, tgt)
            if slew is not None:
                slew &= ~fixed[-1]                             # a held surface does not slew
        if commit:
            self.delta[r] = tgt[-1]
            if slew is not None:
                self.slewing[r] = slew.any(axis=-1)
        return tgt

    def _target(self, t, u, act, r):
        """Fault target (S, b, 2) before the limits: u where no fault is active (``act``, or
        None when all are). Surfaces without a fault have gain 1 and no other term."""
        if not (self._has_gain or self._has_bias or self._has_ramp or self._has_pulse):
            return u                                           # only stuck / float faults
        tgt = u * self._gain[r] if self._has_gain else u
        if self._has_bias:
            tgt = tgt + self._bias[r]
        if self._has_ramp or self._has_pulse:
            tau = np.asarray(t, float).reshape(-1, 1, 1) - self._tau0[r]
            if self._has_ramp:
                tgt = tgt + self._slope[r] * np.maximum(tau, 0.0)
            if self._has_pulse:
                tgt = tgt + self._amp[r] * pulse_on(tau, self.p2[r], self.p3[r])
        return tgt if act is None else np.where(act, tgt, u)

    def _held(self, seq, act, r, commit):
        """Held deflections (b, 2) of stuck surfaces (0 elsewhere). A stuck surface first active
        in this call is frozen at the deflection of the sub-step before (``seq`` at s - 1, or
        the held ``delta`` at s = 0); ``seq`` is the sequence without the holds."""
        frozen = self.frozen[r]
        if self._capture:
            need = self._stuck[r] & np.isnan(frozen) & act[-1]
            if need.any():
                first = np.argmax(act, axis=0)                 # first active sub-step
                before = np.concatenate([self.delta[r][None], seq[:-1]], axis=0)
                cap = np.take_along_axis(before, first[None], axis=0)[0]
                frozen = np.where(need, cap, frozen)
                if commit:
                    self.frozen[r] = frozen
                    self._frozen_changed()
        return np.where(self._stuck[r], frozen, 0.0)
