"""The MAVLink 2 dialect quadpilot speaks, imported in one place.

``MAVLINK20=1`` is set before pymavlink's mavutil is imported, so every
connection and encoder in the process speaks MAVLink 2.  The dialect is
ardupilotmega (a superset of common).
"""

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

__all__ = ["mavlink", "mavutil"]
