"""The MAVLink 2 dialect quadpilot speaks, imported in one place, and the few
protocol constants both ends of a link need (the SITL imports them from here).

``MAVLINK20=1`` is set before pymavlink's mavutil is imported, so every
connection and encoder in the process speaks MAVLink 2.  The dialect is
ardupilotmega (a superset of common).
"""

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

# MAV_CMD_COMPONENT_ARM_DISARM param2 that skips the checks (disarm in flight).
FORCE_DISARM_MAGIC = 21196


def param_id(raw) -> str:
    """A PARAM_* message's param_id as text: pymavlink gives bytes or str, NUL-padded."""
    text = raw.decode("ascii", "replace") if isinstance(raw, bytes | bytearray) else str(raw)
    return text.rstrip("\x00")


__all__ = ["FORCE_DISARM_MAGIC", "mavlink", "mavutil", "param_id"]
