"""Companion setpoints from the wire, checked, as the model's interface inputs.

Direct interface (the paper's four pilot commands), SET_ACTUATOR_CONTROL_TARGET
with group_mlx 0: controls[0..3] = pitch, roll, yaw, collective in units of
1000 RPM of motor-speed change around hover, i.e.
``u_rad_s = controls * DIRECT_UNIT_RPM * RPM_TO_RAD_S``; controls[4..7] must be 0.

Attitude interface, SET_ATTITUDE_TARGET (type_mask bits: 1 roll rate, 2 pitch
rate, 4 yaw rate ignored, 64 thrust ignored, 128 attitude ignored):

* attitude (bit 128 clear): roll, pitch and yaw from the quaternion q
  (w-first, FRD→NED), body_yaw_rate when bit 4 is clear; the flight
  controller's loop (``quadpilot.model.fc_loop``) decides what it does with
  them (the emulated loop flies body_yaw_rate, or tracks the quaternion's yaw
  with its angle gain when bit 4 is set; ArduPilot and PX4 track the
  quaternion's yaw, PX4 with body_yaw_rate as feed-forward);
* rates (bit 128 set, bits 1 2 4 clear): [p, q, r, thrust] body rates.

Thrust is normalized 0..1 of the airframe's maximum; bit 64 keeps the last
thrust.  Anything else — non-finite numbers, |q| more than QUAT_NORM_TOL from
1, thrust outside [0, 1], rates above MAX_RATE_RAD_S, controls above
DIRECT_MAX — is a ``BadSetpoint``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from quadpilot.link.setpoints import DIRECT_UNIT_RPM  # the wire's unit, one definition
from quadpilot.model.airframe import RPM_TO_RAD_S
from quadpilot.model.fc_kernel import (
    MODE_ATTITUDE,
    MODE_ATTITUDE_YAW_RATE,
    MODE_RATES,
    SETPOINT_SIZE,
    SP_MODE,
    SP_P,
    SP_PITCH,
    SP_Q,
    SP_R,
    SP_ROLL,
    SP_THRUST,
    SP_YAW,
)
from quadpilot.model.frames import euler_from_quaternion

DIRECT_MAX = 5.0  # |controls| limit: ±5000 RPM around hover
QUAT_NORM_TOL = 1e-3
MAX_RATE_RAD_S = 20.0

IGNORE_ROLL_RATE, IGNORE_PITCH_RATE, IGNORE_YAW_RATE = 1, 2, 4
IGNORE_THRUST, IGNORE_ATTITUDE = 64, 128
_KNOWN_BITS = IGNORE_ROLL_RATE | IGNORE_PITCH_RATE | IGNORE_YAW_RATE | 32 | 64 | 128


class BadSetpoint(ValueError):
    """A setpoint message that must not reach the vehicle."""


@dataclasses.dataclass(frozen=True)
class Setpoint:
    """A checked setpoint: the model interface and its four inputs.

    Attitude: values = (roll, pitch, body_yaw_rate, thrust); ``q_yaw_rad`` is
    the quaternion's yaw, and ``yaw_rad`` the same when the yaw rate is
    ignored (bit 4: values[2] is then 0).  ``keep_thrust`` means "use the
    previous thrust".
    """

    interface: str  # "direct" | "attitude" | "rates"
    values: tuple[float, float, float, float]
    yaw_rad: float | None = None
    keep_thrust: bool = False
    q_yaw_rad: float = 0.0

    def fc_setpoint(self, thrust: float) -> np.ndarray:
        """The flight controller's setpoint (``quadpilot.model.fc_kernel.SP_*``) with
        this thrust."""
        sp = np.zeros(SETPOINT_SIZE)
        sp[SP_THRUST] = thrust
        if self.interface == "rates":
            sp[SP_P], sp[SP_Q], sp[SP_R] = self.values[:3]
            sp[SP_MODE] = MODE_RATES
            return sp
        sp[SP_ROLL], sp[SP_PITCH], sp[SP_YAW] = self.values[0], self.values[1], self.q_yaw_rad
        if self.yaw_rad is None:
            sp[SP_R] = self.values[2]
            sp[SP_MODE] = MODE_ATTITUDE_YAW_RATE
        else:
            sp[SP_MODE] = MODE_ATTITUDE
        return sp


def _finite(name: str, values) -> None:
    for v in values:
        if not math.isfinite(v):
            raise BadSetpoint(f"{name} = {v!r}: not finite")


def from_actuator_control_target(msg) -> Setpoint:
    if msg.group_mlx != 0:
        raise BadSetpoint(f"SET_ACTUATOR_CONTROL_TARGET group_mlx = {msg.group_mlx}: expected 0")
    controls = list(msg.controls)
    _finite("SET_ACTUATOR_CONTROL_TARGET controls", controls)
    for i, c in enumerate(controls):
        limit = DIRECT_MAX if i < 4 else 0.0
        if abs(c) > limit:
            raise BadSetpoint(f"SET_ACTUATOR_CONTROL_TARGET controls[{i}] = {c:g}: |c| > {limit:g}")
    scale = DIRECT_UNIT_RPM * RPM_TO_RAD_S
    return Setpoint("direct", tuple(c * scale for c in controls[:4]))


def from_attitude_target(msg) -> Setpoint:
    mask = msg.type_mask
    if mask & ~_KNOWN_BITS:
        raise BadSetpoint(f"SET_ATTITUDE_TARGET type_mask = {mask}: unknown bits")
    rates = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
    keep_thrust = bool(mask & IGNORE_THRUST)
    thrust = 0.0 if keep_thrust else msg.thrust
    _finite("SET_ATTITUDE_TARGET thrust", [thrust])
    if not 0.0 <= thrust <= 1.0:
        raise BadSetpoint(f"SET_ATTITUDE_TARGET thrust = {thrust:g}: outside [0, 1]")
    if mask & IGNORE_ATTITUDE:
        if mask & (IGNORE_ROLL_RATE | IGNORE_PITCH_RATE | IGNORE_YAW_RATE):
            raise BadSetpoint(f"SET_ATTITUDE_TARGET type_mask = {mask}: ignores attitude and rates")
        _check_rates(rates)
        return Setpoint("rates", (*rates, thrust), keep_thrust=keep_thrust)
    q = list(msg.q)
    _finite("SET_ATTITUDE_TARGET q", q)
    norm = math.sqrt(sum(c * c for c in q))
    if abs(norm - 1.0) > QUAT_NORM_TOL:
        raise BadSetpoint(f"SET_ATTITUDE_TARGET |q| = {norm:.6g}: not within {QUAT_NORM_TOL} of 1")
    roll, pitch, yaw = euler_from_quaternion(np.array(q, float))
    if mask & IGNORE_YAW_RATE:
        return Setpoint(
            "attitude", (roll, pitch, 0.0, thrust), yaw_rad=yaw, keep_thrust=keep_thrust,
            q_yaw_rad=yaw,
        )  # fmt: skip
    _check_rates(rates[2:])
    return Setpoint(
        "attitude", (roll, pitch, rates[2], thrust), keep_thrust=keep_thrust, q_yaw_rad=yaw
    )


def _check_rates(rates) -> None:
    _finite("SET_ATTITUDE_TARGET body rate", rates)
    for r in rates:
        if abs(r) > MAX_RATE_RAD_S:
            raise BadSetpoint(f"SET_ATTITUDE_TARGET body rate {r:g} rad/s: above {MAX_RATE_RAD_S}")
