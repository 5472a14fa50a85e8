"""Who a MAVLink message is for (INTERFACES.md, MAVLink): the rule both ends apply.

Ground stations are other systems (MAVProxy and QGroundControl use system id 255), so an
endpoint cannot keep to messages from its own system id. As autopilots do, it accepts a
message from **any** system when the message is addressed to it: ``target_system`` is 0
(broadcast) or its system id, and ``target_component`` (if the message has one) is 0 or its
component id. Messages without target fields (telemetry, HEARTBEAT, HIL_ACTUATOR_CONTROLS) are
addressed to nobody in particular; each endpoint says which sources it takes them from. With
signing on, the codec has already refused every unsigned message (``unsigned``) before this
rule is asked.
"""
from __future__ import annotations

__all__ = ["addressed_to", "has_target"]


def has_target(m) -> bool:
    """True if the message type carries a ``target_system`` field."""
    return hasattr(m, "target_system")


def addressed_to(m, system_id: int, component_id: int) -> bool | None:
    """Is ``m`` addressed to (system_id, component_id)?

    None when the message has no target fields; else True when ``target_system`` is 0 or
    ``system_id`` and ``target_component`` (absent counts as 0) is 0 or ``component_id``.
    """
    ts = getattr(m, "target_system", None)
    if ts is None:
        return None
    tc = getattr(m, "target_component", 0)
    return ts in (0, system_id) and tc in (0, component_id)
