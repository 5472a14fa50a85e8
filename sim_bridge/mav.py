"""The simulator's MAVLink codec: the shared sans-IO codec of :mod:`ftc_mavlink`.

Kept as a module so ``from sim_bridge.mav import Codec, mavlink`` keeps working; the dialect
import (with ``MAVLINK20`` set), the robust per-datagram decoding, the drop-reason names and
MAVLink 2 signing all live in ``ftc_mavlink``, shared with the service.
"""
from __future__ import annotations

from ftc_mavlink import Codec, drop_reason_of_bad_data, mavlink

__all__ = ["mavlink", "Codec", "drop_reason_of_bad_data"]
