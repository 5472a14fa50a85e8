"""The one MAVLink dialect of the project: pymavlink ``ardupilotmega`` (a superset of
``common``; it carries AOA_SSA), wire protocol 2.0.

``MAVLINK20`` must be in the environment before pymavlink is first imported anywhere in the
process (``mavutil`` reads it), so it is set here, before the import.
"""
from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

__all__ = ["mavlink"]
