"""SERVO_OUTPUT_RAW as the vehicle's report of the command it applied (INTERFACES.md, MAVLink).

With each telemetry sample k (stamped t_k) the vehicle sends SERVO_OUTPUT_RAW with
``time_usec`` = the sample's µs modulo 2^32 (the field is uint32: it wraps after 4294.97 s) and
the command it applied over the period just flown, [t_(k-1), t_k): ``servo1_raw`` aileron,
``servo4_raw`` rudder, in µs,

    us = 1500 + floor(500 * u / limit + 1/2),      u / limit clipped to [-1, 1],

so 1000 µs is -limit, 1500 neutral, 2000 +limit. One µs is ``limit / 500`` rad (7.0e-4 rad
for the default 0.35 rad limit); decoding gives the applied command to within half of that.
Both ends use these two functions, so a command that the vehicle applied unchanged encodes
to exactly the µs value the sender computes for it.
"""
from __future__ import annotations

import math

__all__ = ["SERVO_CHANNELS", "SERVO_HALF_RANGE_US", "SERVO_NEUTRAL_US", "servo_norm",
           "servo_us", "stamp32", "wrap_diff32"]

SERVO_NEUTRAL_US = 1500
SERVO_HALF_RANGE_US = 500
SERVO_CHANNELS = ("servo1_raw", "servo4_raw")     # aileron, rudder
_M32 = 1 << 32


def servo_us(norm: float) -> int:
    """µs of a normalised command (u / limit; clipped to [-1, 1]; NaN is refused)."""
    if not math.isfinite(norm):
        raise ValueError(f"servo command {norm!r} is not finite")
    v = min(max(float(norm), -1.0), 1.0)
    return SERVO_NEUTRAL_US + math.floor(SERVO_HALF_RANGE_US * v + 0.5)


def servo_norm(us: int) -> float:
    """Normalised command (u / limit) of a µs value; resolution 1/500 per µs."""
    return (int(us) - SERVO_NEUTRAL_US) / SERVO_HALF_RANGE_US


def stamp32(time_usec: int) -> int:
    """The uint32 ``time_usec`` of SERVO_OUTPUT_RAW for a sample stamped ``time_usec``."""
    return int(time_usec) % _M32


def wrap_diff32(a: int, b: int) -> int:
    """a - b for uint32 stamps, in [-2^31, 2^31): the signed distance across a wrap."""
    return (int(a) - int(b) + (1 << 31)) % _M32 - (1 << 31)
