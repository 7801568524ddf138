"""What differs between flight stacks on the wire: modes, ids and arming rules.

A ``VehicleProfile`` is data, not code: the link uses it to enter the mode
that flies companion setpoints, to land and to know whether setpoints must
already be streaming before that mode switch (PX4 OFFBOARD refuses the switch
otherwise).  New stacks (ArduPilot GUIDED_NOGPS, PX4 OFFBOARD) are new
entries in ``PROFILES`` (issue 7), not new code paths.
"""

from __future__ import annotations

import dataclasses

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1


@dataclasses.dataclass(frozen=True)
class VehicleProfile:
    name: str
    autopilot: int | None  # MAV_AUTOPILOT_* the heartbeat must show (None: any)
    setpoint_mode: tuple[float, float, float]  # DO_SET_MODE param1..3 of the setpoint mode
    setpoint_custom_mode: int  # HEARTBEAT.custom_mode while in it
    setpoints_before_mode: bool  # stream setpoints before asking for the mode
    disarms_on_touchdown: bool  # the vehicle disarms by itself after landing
    interfaces: tuple[str, ...]  # setpoint interfaces the vehicle accepts
    unused_streams: tuple[str, ...] = ()  # messages to switch off (saves lockstep time)

    def supports(self, interface: str) -> bool:
        return interface in self.interfaces


SITL = VehicleProfile(
    name="sitl",
    autopilot=0,  # MAV_AUTOPILOT_GENERIC: the built-in SITL's generic personality
    setpoint_mode=(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 1, 0),  # custom mode 1 = OFFBOARD
    setpoint_custom_mode=1,
    setpoints_before_mode=False,
    disarms_on_touchdown=True,
    interfaces=("direct", "attitude"),
    unused_streams=("LOCAL_POSITION_NED", "HIGHRES_IMU", "VISION_SPEED_ESTIMATE"),
)

PROFILES: dict[str, VehicleProfile] = {"sitl": SITL}
KNOWN_VEHICLES = ("sitl", "ardupilot", "px4")  # ardupilot and px4: issue 7
