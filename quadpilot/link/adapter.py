"""Our input vector as the vehicle's setpoint: thrust scaling and the yaw command.

Runtime state of one flight (mutable): the thrust factor read from the
vehicle's hover parameter at start-up, and — for stacks that fly the
quaternion's yaw (``profile.yaw_from_quaternion``) — the flight controller's
yaw angle gain k (ArduPilot ATC_ANG_YAW_P).  Such a stack turns at
r = k · (psi_target − psi), so the servo's yaw-rate command r_cmd becomes the
target psi_target = psi + r_cmd / k: the controller then flies r_cmd, as the
design assumed.  (Integrating r_cmd into a free target instead adds a lag the
design does not know; it made the yaw channel oscillate in the SITL.)  The
lead is clipped to ``YAW_LEAD_MAX_RAD``.  The profile's module docstring
states the thrust mapping.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from quadpilot.link.profiles import VehicleProfile
from quadpilot.link.setpoints import Setpoint
from quadpilot.model.fc_loop import YAW_LEAD_MAX_RAD  # the FC-loop model flies it too
from quadpilot.model.frames import wrap_pi


class SetpointAdapter:
    """Our input -> the vehicle's setpoint for one flight; thrust factor and yaw gain are
    set at start-up (``link.startup``).  ``input_row`` names the rows of our input."""

    def __init__(self, profile: VehicleProfile, interface: str, input_row: Mapping[str, int],
                 thrust_scale: float = 1.0, yaw_gain_1_s: float | None = None):  # fmt: skip
        self.profile = profile
        self.interface = interface
        self.thrust_scale = float(thrust_scale)
        self.yaw_gain_1_s = yaw_gain_1_s
        if interface != "direct":
            self._yaw_rate, self._thrust = input_row["yaw_rate"], input_row["thrust"]

    def setpoint(self, u: np.ndarray, heading_rad: float) -> Setpoint:
        """The setpoint for input ``u`` (absolute, our units) at the measured heading."""
        values = np.asarray(u, float).tolist()
        if self.interface == "direct":
            return Setpoint("direct", tuple(values))
        values[self._thrust] = min(max(values[self._thrust] * self.thrust_scale, 0.0), 1.0)
        if not self.profile.yaw_from_quaternion:
            return Setpoint(self.interface, tuple(values), heading_rad=heading_rad)
        if not self.yaw_gain_1_s or self.yaw_gain_1_s <= 0:
            raise ValueError(f"{self.profile.name}: yaw from the quaternion needs the "
                             f"controller's yaw gain, got {self.yaw_gain_1_s}")  # fmt: skip
        lead = values[self._yaw_rate] / self.yaw_gain_1_s
        lead = min(max(lead, -YAW_LEAD_MAX_RAD), YAW_LEAD_MAX_RAD)
        return Setpoint(self.interface, tuple(values), heading_rad=wrap_pi(heading_rad + lead),
                        yaw_from_quaternion=True)  # fmt: skip
