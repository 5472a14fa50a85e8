"""What the telemetry gives the supervisor, sans-IO: the :class:`Sample` the link pairs from
ATTITUDE + AOA_SSA (+ SERVO_OUTPUT_RAW), and :class:`RateLimitedLog`, the log of drops and
errors by reason (the caller's clock). No event loop, socket or clock here: the link
(``link.py``, asyncio) builds samples, the supervisor (``supervisor.py``) consumes them.
"""
from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["Sample", "RateLimitedLog", "Y_NAMES"]

Y_NAMES = ("beta", "p", "r", "phi", "psi")


class RateLimitedLog:
    """Counts events by reason; logs the first of each reason, then at most one line per
    ``interval_s`` (s of ``clock``, the caller's: e.g. ``time.monotonic``, or the loop time it
    hands the supervisor) with the number suppressed meanwhile. ``what`` opens each line
    ("dropped" for input refused; "timing" for the loop's stalls and gaps)."""

    def __init__(self, logger: logging.Logger, interval_s: float = 5.0, *,
                 clock: Callable[[], float], what: str = "dropped"):
        self.logger = logger
        self.what = what
        self.interval_s = interval_s
        self.clock = clock
        self.counts: Counter[str] = Counter()
        self.total = 0                      # all events, every reason
        self.last_reason: str | None = None
        self._last: dict[str, float] = {}
        self._suppressed: Counter[str] = Counter()

    def __call__(self, reason: str, detail: str = "", level: int = logging.WARNING) -> None:
        self.counts[reason] += 1
        self.total += 1
        self.last_reason = reason
        now = self.clock()
        last = self._last.get(reason)
        if last is not None and now - last < self.interval_s:
            self._suppressed[reason] += 1
            return
        self._last[reason] = now
        extra = self._suppressed.pop(reason, 0)
        more = f" (+{extra} more since last report)" if extra else ""
        self.logger.log(level, "%s [%s] %s; total %d%s", self.what, reason, detail,
                        self.counts[reason], more)


@dataclass
class Sample:
    """One telemetry sample k, stamped t_k = ``time_usec``.

    ``y = [beta, p, r, phi, psi_unwrapped]`` (rad, rad/s); NaN where a half is missing.

    ``applied`` -- what the vehicle reports it applied (SERVO_OUTPUT_RAW stamped with this
    sample's ``time_usec`` mod 2^32, INTERFACES.md): the command ``[aileron, rudder]`` in rad
    in effect over the period that *ends* at this sample, [t_(k-1), t_k). Normally that is the
    command we sent in answer to sample k-1; after a lost or late command it is the one the
    vehicle held; when a command took effect inside the period (real time: it arrived after
    the period began) the simulator reports the mean over the period's physics sub-steps; a
    ground station's RC override shows here too. It is the command, not the surface deflection
    (a surface fault is not in it). For sample 0: the vehicle's initial command. Shape (2,).

    ``applied`` is None when no SERVO_OUTPUT_RAW for this stamp arrived before the sample was
    emitted (lost, late, a vehicle that does not send it, or a link given no ``limits_rad``);
    the sample never waits for it.

    ``applied_exact`` -- True when the reported µs pair equals the µs pair (ftc_mavlink.servo)
    of a command we sent for an earlier sample (the newest such): ``applied`` is then that
    command exactly, as the vehicle applied it (``clip(float32(norm), -1, 1) * limit``). False:
    ``applied`` is decoded from the µs values, ``(us - 1500) / 500 * limit``, resolution
    ``limit / 500`` rad per µs (7.0e-4 rad for the default 0.35 rad limit), error at most half
    of that; this is the case for a blend inside a period and for commands we did not send.
    Why match: a constant half-µs error (3.5e-4 rad) is an aileron bias to the detector; on the
    default 100 Hz design it shifts the normalised innovations by 0.07 / 0.04 / 0.11 / 0.11 σ
    per channel against the smallest SPRT shift of 0.5 σ (a full µs, 0.23 σ, raised a false
    detection within 30 s), so the µs value alone is too coarse for steady flight.
    """
    time_usec: int
    y: np.ndarray
    have_att: bool
    have_aoa: bool
    arrived: float = 0.0          # loop clock when its first half reached this host (s; the
    #                               kernel's receive time where it gives one: link._arrival)
    applied: np.ndarray | None = None
    applied_exact: bool = False
    # ATTITUDE's pitch theta (rad) and pitch rate q (rad/s): the heading kinematics
    # (``ftc_service.core.heading``); NaN when ATTITUDE is missing (0 on the thesis vehicle)
    theta_rad: float = 0.0
    q_rad_s: float = 0.0
    # ``arrived`` is the kernel's receive time (a blocked loop read it late: the tick's latency
    # from it shows the block); False: the time the loop read it
    arrived_kernel: bool = False

    @property
    def t(self) -> float:
        return self.time_usec * 1e-6

    @property
    def complete(self) -> bool:
        return self.have_att and self.have_aoa

    @property
    def missing(self) -> np.ndarray:
        """Boolean mask of entries not measured in this sample."""
        return np.isnan(self.y)
