"""The kernel's receive time of a UDP socket's last datagram (Linux ``SIOCGSTAMPNS``).

One way to read it for the service (``ftc_service.link.MavlinkLink._arrival``) and the
benchmarks' floor responders (``benchmarks._responder``), so that "a tick missed" means the same
on both: the answer left more than one period after its sample's datagram reached the host.

:func:`rx_age_ns` returns how long ago (ns, on ``CLOCK_REALTIME``, which the kernel stamps
with) the last datagram read from the socket ``fd`` reached the host; the first call turns the
socket's receive timestamps on (the datagram read before it has none: ``None``).
"""
from __future__ import annotations

import fcntl
import struct
import time

__all__ = ["SIOCGSTAMPNS", "MAX_RX_AGE_NS", "rx_age_ns"]

# <linux/sockios.h>: the receive time of the socket's last datagram, a struct timespec
SIOCGSTAMPNS = 0x8907
_TIMESPEC = struct.Struct("@ll")
_TIMESPEC_ZERO = bytes(_TIMESPEC.size)
MAX_RX_AGE_NS = 60_000_000_000      # a kernel stamp older than this (a clock step) is not used
_MIN_AGE_NS = -1_000_000            # (1 ms: the two clocks read apart; a stamp "ahead" by more:
#                                      a clock step)


def rx_age_ns(fd: int) -> int | None:
    """Age (ns, >= 0) of the last datagram read from socket ``fd``, by the kernel's receive
    time; None where the kernel gives none (not Linux, no datagram stamped yet, a clock step
    of the wall clock in between)."""
    try:
        sec, nsec = _TIMESPEC.unpack(fcntl.ioctl(fd, SIOCGSTAMPNS, _TIMESPEC_ZERO))
    except (OSError, ValueError):   # ENOENT: no stamp yet; not supported; not a descriptor
        return None
    age = time.time_ns() - (sec * 1_000_000_000 + nsec)
    if not _MIN_AGE_NS <= age <= MAX_RX_AGE_NS:
        return None
    return max(age, 0)
