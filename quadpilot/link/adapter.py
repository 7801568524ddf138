"""Our input vector as the vehicle's setpoint: thrust scaling and the yaw command.

Runtime state of one flight (mutable): the thrust factor read from the
vehicle's hover parameter at start-up, and — for stacks that fly the
quaternion's yaw (``profile.yaw_from_quaternion``) — the yaw target, which
integrates the servo's yaw-rate command ``psi_target += r_cmd · dt`` and is
kept within ``YAW_LEAD_MAX_RAD`` of the measured heading (no wind-up while the
vehicle cannot turn).  With 0 yaw-rate command it holds the heading of tick 0.
The profile's module docstring states the thrust mapping.
"""

from __future__ import annotations

import numpy as np

from quadpilot.link.profiles import VehicleProfile
from quadpilot.link.setpoints import Setpoint
from quadpilot.model.frames import wrap_pi

YAW_LEAD_MAX_RAD = 0.5
THRUST = 3  # index of normalized thrust in the attitude interface's input


class SetpointAdapter:
    def __init__(self, profile: VehicleProfile, interface: str, thrust_scale: float = 1.0):
        self.profile = profile
        self.interface = interface
        self.thrust_scale = float(thrust_scale)
        self.yaw_target_rad: float | None = None

    def setpoint(self, u: np.ndarray, heading_rad: float, dt_s: float) -> Setpoint:
        """The setpoint for input ``u`` (absolute, our units) at the measured heading."""
        values = [float(v) for v in u]
        if self.interface == "direct":
            return Setpoint("direct", tuple(values))
        values[THRUST] = min(max(values[THRUST] * self.thrust_scale, 0.0), 1.0)
        if not self.profile.yaw_from_quaternion:
            return Setpoint(self.interface, tuple(values), heading_rad=heading_rad)
        if self.yaw_target_rad is None:
            self.yaw_target_rad = heading_rad
        lead = wrap_pi(self.yaw_target_rad + values[2] * dt_s - heading_rad)
        lead = min(max(lead, -YAW_LEAD_MAX_RAD), YAW_LEAD_MAX_RAD)
        self.yaw_target_rad = wrap_pi(heading_rad + lead)
        return Setpoint(self.interface, tuple(values), heading_rad=self.yaw_target_rad,
                        yaw_from_quaternion=True)  # fmt: skip
