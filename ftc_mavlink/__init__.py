"""MAVLink conventions shared by the simulator (``sim_bridge``) and the service (``ftc_service``).

Neither of those packages imports the other; both import this one (and ``config``):

* :data:`mavlink` -- the pymavlink ``ardupilotmega`` dialect, imported with ``MAVLINK20`` set;
* :class:`Codec` -- the sans-IO codec: encode with our own sequence numbers, decode one UDP
  datagram at a time robustly, every rejected part named by a drop reason (:data:`DROP_REASONS`);
  :mod:`ftc_mavlink.fast` its fast path for the few messages of a tick (same verdicts, same bytes);
* :func:`parse_url` / :class:`Endpoint` -- the ``udpin:`` / ``udpout:`` URL forms;
* :func:`addressed_to` -- who a message is for (any system may address us; 0 = broadcast);
* :mod:`ftc_mavlink.servo` -- SERVO_OUTPUT_RAW as the applied command: µs <-> normalised;
* MAVLink 2 signing (:mod:`ftc_mavlink.signing`): :class:`SigningSettings`,
  :class:`SignedMAVLink` (pymavlink's ``check_signature`` with verification *before* the stream
  timestamp moves) and :class:`TimestampStore` (signing timestamps kept across restarts).
"""
from __future__ import annotations

from .addressing import addressed_to, has_target
from .codec import DROP_REASONS, Codec, drop_reason_of_bad_data
from .dialect import mavlink
from .servo import (
    SERVO_CHANNELS,
    SERVO_HALF_RANGE_US,
    SERVO_NEUTRAL_US,
    servo_norm,
    servo_us,
    stamp32,
    wrap_diff32,
)
from .signing import (
    SIGNING_REASONS,
    SignedMAVLink,
    SigningSettings,
    TimestampStore,
    mavlink_time_now,
)
from .url import Endpoint, parse_url

__all__ = ["mavlink", "Endpoint", "parse_url", "Codec", "DROP_REASONS",
           "drop_reason_of_bad_data", "SignedMAVLink", "SigningSettings", "TimestampStore",
           "SIGNING_REASONS", "mavlink_time_now", "addressed_to", "has_target",
           "SERVO_CHANNELS", "SERVO_HALF_RANGE_US", "SERVO_NEUTRAL_US", "servo_norm", "servo_us",
           "stamp32", "wrap_diff32"]
