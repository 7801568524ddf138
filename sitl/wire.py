"""The MAVLink 2 dialect the SITL speaks, imported in one place.

``MAVLINK20=1`` is set before anything imports pymavlink's mavutil, so a
client in the same process (tests, the benchmark) speaks MAVLink 2 too.  The
dialect is ardupilotmega (a superset of common), read through the v2.0
generated module.
"""

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402


def codec(system_id: int, component_id: int) -> mavlink.MAVLink:
    """An encoder/decoder that never raises on bad bytes (bad data becomes a message)."""
    mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    mav.robust_parsing = True
    return mav


__all__ = ["codec", "mavlink"]
