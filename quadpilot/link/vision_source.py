"""Which sender's vision messages are vision: the vision system, never the flight controller.

A motion-capture or VIO system is its own MAVLink component (e.g.
MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY 197); the flight controller forwards
its messages with their original ids (ArduPilot's routing, PX4's
forwarding), and sends ODOMETRY / LOCAL_POSITION_NED of its own that are its
*estimate*, fused from that vision — taking them as vision would close a
loop through the FC's filter.  So a vision message is taken only from

* the configured ``vision_id``, or, if none is configured,
* the first component of the vehicle's system, other than the flight
  controller's, that sends one (later other senders are refused, so two
  sources never interleave their clocks in one stream).

Everything else is refused with a reason the link counts and names.
"""

from __future__ import annotations

VISION_MESSAGES = frozenset({
    "VISION_POSITION_ESTIMATE", "VISION_SPEED_ESTIMATE", "ODOMETRY",
    "GLOBAL_VISION_POSITION_ESTIMATE", "VICON_POSITION_ESTIMATE", "ATT_POS_MOCAP",
})  # fmt: skip
TAKEN, FLIGHT_CONTROLLER, OTHER_SOURCE = "taken", "flight_controller", "other_source"


class VisionSourceError(ValueError):
    """A configured vision id that cannot be the vision system."""


class VisionSource:
    """Runtime state: the vision sender, configured or locked onto at its first message."""

    def __init__(self, vehicle_id: tuple[int, int], configured: tuple[int, int] | None = None):
        if configured is not None and tuple(configured) == tuple(vehicle_id):
            raise VisionSourceError(
                f"vision id {configured[0]},{configured[1]} is the flight controller's: its "
                "ODOMETRY is its own estimate; vision comes from the vision system's own "
                f"component (e.g. {vehicle_id[0]},197)"
            )
        self.vehicle_id = tuple(vehicle_id)
        self.configured = None if configured is None else tuple(configured)
        self.locked: tuple[int, int] | None = self.configured

    def classify(self, source: tuple[int, int]) -> str:
        """TAKEN, FLIGHT_CONTROLLER or OTHER_SOURCE for a vision message from ``source``."""
        if source == self.vehicle_id:
            return FLIGHT_CONTROLLER
        if self.locked is None and source[0] == self.vehicle_id[0]:
            self.locked = source
        return TAKEN if source == self.locked else OTHER_SOURCE
