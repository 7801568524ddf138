"""The vision-loss level hold: what the autopilot flies while vision is silent.

Without vision the position is unknown, so the hold does not try to stay
put: it flies level (roll and pitch 0 and no yaw rate on the attitude
interface; the design's own attitude feedback on the direct one) at the
hover thrust the servo's Z integrators had learned when vision was last
fused (a trim thrust alone climbs or sinks by the hover error: with 8 % it
climbed 1.8 m on real ArduPilot; after it, until the vision timeout, they
integrate an estimate that only the model moves), and brakes any vertical
motion the vehicle's own estimate shows:

    du_lift += v_down / (τ a_lift)

a first-order vertical-velocity loop of time constant τ
(``VELOCITY_TIME_CONSTANT_S``) on the flight controller's down velocity
(LOCAL_POSITION_NED.vz: its EKF keeps IMU and barometer when vision goes —
ArduPilot dead-reckons ≈ 8 s before its EKF failsafe), with a_lift the
vertical acceleration per unit of the lift input at hover (attitude
interface: g / thrust_trim, thrust ∝ setpoint; direct: 2 g / η_trim, thrust
∝ rotor speed²).  A leftover hover error ε g then leaves ε g τ of vertical
speed instead of a growing one.  The design's own gain on w (≈ 30 1/s on
the attitude design) is not used: that loop needs w at the loop rate, the
vehicle's estimate comes at ``VEHICLE_VELOCITY_HZ``, a sample late.
Without a fresh estimate (older than ``VEHICLE_VELOCITY_MAX_AGE_S``, or
none) the hold is the learned thrust alone.
"""

from __future__ import annotations

import math

import numpy as np

from quadpilot.gainfile import Gains
from quadpilot.model import state as S
from quadpilot.model.airframe import GRAVITY_M_S2

VELOCITY_TIME_CONSTANT_S = 0.2
VEHICLE_VELOCITY_HZ = 20.0  # LOCAL_POSITION_NED asked this fast (τ spans four samples)
VEHICLE_VELOCITY_MAX_AGE_S = 0.3  # wall seconds: older, the estimate is not fed back
LEVEL_STATES = ("P", "Q", "R", "phi", "theta")  # the direct hold's feedback (heading free)
LIFT_INPUTS = ("thrust", "collective")  # the attitude interface's, the direct one's


def lift_accel_m_s2(gains: Gains) -> float:
    """Vertical acceleration (m/s²) per unit of the lift input at hover."""
    if gains.interface == "attitude":
        return GRAVITY_M_S2 / float(gains.trim_u[gains.input_row["thrust"]])
    return 2.0 * GRAVITY_M_S2 / float(np.mean(gains.trim_x[S.ETA]))


class LevelHold:
    """The hold's law around the gain file's immutable design."""

    def __init__(self, gains: Gains):
        self.gains = gains
        # the input that lifts: thrust (attitude) or collective (direct)
        self.lift_row = next(gains.input_row[n] for n in LIFT_INPUTS if n in gains.input_row)
        self._per_m_s = 1.0 / (VELOCITY_TIME_CONSTANT_S * lift_accel_m_s2(gains))
        self._level_rows = [gains.state_row[n] for n in LEVEL_STATES if n in gains.state_row]

    def command(
        self,
        learned_du: np.ndarray,
        x_dev: np.ndarray,
        down_velocity_m_s: float | None,
        velocity_age_s: float = 0.0,
    ) -> np.ndarray:
        """The hold's input (interface units, absolute): trim, the learned hover thrust
        ``learned_du`` (``ServoLaw.lift_integral_du``), the vehicle's down velocity (m/s,
        NED; None: not heard) braked when fresh, and (direct) the design's attitude
        feedback on the estimate ``x_dev``; clipped."""
        du = learned_du.copy()
        if (down_velocity_m_s is not None and math.isfinite(down_velocity_m_s)
                and velocity_age_s <= VEHICLE_VELOCITY_MAX_AGE_S):  # fmt: skip
            du[self.lift_row] += down_velocity_m_s * self._per_m_s
        if self.gains.interface == "direct":
            rows = self._level_rows
            du = du - self.gains.servo.Kx[:, rows] @ x_dev[rows]
        limits = self.gains.servo.input_limits
        return self.gains.trim_u + np.clip(du, -limits, limits)
