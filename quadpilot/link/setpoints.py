"""Setpoints as MAVLink messages, one encoder per interface.

* direct — SET_ACTUATOR_CONTROL_TARGET, group 0: controls[0..3] = pitch,
  roll, yaw, collective pilot commands in units of 1000 RPM of motor-speed
  change (``controls = u_rad_s / (DIRECT_UNIT_RPM · 2π/60)``), the SITL's
  wire contract.
* attitude — SET_ATTITUDE_TARGET: q (w-first, FRD→NED) from the commanded
  roll and pitch and ``heading_rad``, body yaw rate and normalized thrust;
  roll and pitch rates ignored (type_mask 1 | 2), and with
  ``yaw_from_quaternion`` the yaw rate too (type_mask 7: ArduPilot flies the
  quaternion's yaw).

A non-finite value never goes on the wire: ``BadSetpoint``.
"""

from __future__ import annotations

import dataclasses
import math

from quadpilot.link.wire import mavlink
from quadpilot.model.airframe import RPM_TO_RAD_S
from quadpilot.model.frames import quaternion_from_euler

DIRECT_UNIT_RPM = 1000.0
IGNORE_ROLL_PITCH_RATE = 1 | 2
IGNORE_YAW_RATE = 4


class BadSetpoint(ValueError):
    """A setpoint that must not be sent (non-finite, or an unknown interface)."""


@dataclasses.dataclass(frozen=True)
class Setpoint:
    """Four inputs in the interface's units, absolute (trim included)."""

    interface: str  # "direct" | "attitude"
    values: tuple[float, float, float, float]
    heading_rad: float = 0.0  # attitude: yaw put into the quaternion
    yaw_from_quaternion: bool = False  # attitude: body yaw rate ignored (type_mask 7)

    def __post_init__(self):
        if self.interface not in ENCODERS:
            raise BadSetpoint(f"setpoint interface {self.interface!r}: expected direct or attitude")
        values = tuple(map(float, self.values))
        if not (len(values) == 4 and all(map(math.isfinite, values))
                and math.isfinite(self.heading_rad)):  # fmt: skip
            raise BadSetpoint(f"setpoint {values} heading {self.heading_rad}: need 4 finite values")
        object.__setattr__(self, "values", values)


def _direct(sp: Setpoint, target: tuple[int, int], time_usec: int):
    scale = DIRECT_UNIT_RPM * RPM_TO_RAD_S
    controls = [v / scale for v in sp.values] + [0.0] * 4
    return mavlink.MAVLink_set_actuator_control_target_message(time_usec, 0, *target, controls)


def _attitude(sp: Setpoint, target: tuple[int, int], time_usec: int):
    roll, pitch, yaw_rate, thrust = sp.values
    q = [float(c) for c in quaternion_from_euler(roll, pitch, sp.heading_rad)]
    mask = IGNORE_ROLL_PITCH_RATE | (IGNORE_YAW_RATE if sp.yaw_from_quaternion else 0)
    return mavlink.MAVLink_set_attitude_target_message(
        (time_usec // 1000) & 0xFFFFFFFF, *target, mask, q,
        0.0, 0.0, yaw_rate, thrust,
    )  # fmt: skip


ENCODERS = {"direct": _direct, "attitude": _attitude}


def encode(sp: Setpoint, target: tuple[int, int], time_usec: int = 0):
    """The MAVLink message for ``sp`` addressed to (system, component)."""
    return ENCODERS[sp.interface](sp, target, time_usec)
