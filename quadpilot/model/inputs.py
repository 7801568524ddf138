"""The two ways to command the model: the paper's *direct* pilot commands and an
emulated flight controller's *attitude* loop.

Direct (Bauer et al. Section 3, "input transformation"): four pilot commands
u = [pitch, roll, yaw, collective], each a change of motor speed in rad/s
(the paper's RPM, converted at the edge), added to the hover speeds:
``eta_cmd = eta_base + M u``.  Pitch speeds up the front rotors and slows the
back ones, roll the left against the right, yaw the counter-clockwise pair
against the clockwise pair, collective all four.

Attitude (what ArduPilot and PX4 take from a companion computer): setpoint
s = [roll_rad, pitch_rad, yaw_rate_rad_s, thrust_norm] — or body rates
[p, q, r, thrust_norm] in rate mode — flown by a proportional angle loop and a
proportional rate loop, then mixed to rotor speeds.  The angle gain
k = ω_a (ω_r - ω_a) / ω_r puts the dominant closed-loop pole of the
angle→rate→torque cascade at the airframe's angle bandwidth ω_a (the other
at ω_r - ω_a) for the rigid body alone; the rotors' inflow damping and the
motor lag, which the emulated controller does not model, make the real step
response somewhat slower (63 % at ≈ 1.4/ω_a on the Hummingbird).  No
integrator, so the loop adds no state.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np
from numba import njit

from quadpilot.model.airframe import Airframe

PILOT_COMMAND_NAMES = ("pitch", "roll", "yaw", "collective")
ATTITUDE_SETPOINT_NAMES = ("roll", "pitch", "yaw_rate", "thrust")
ATTITUDE_SETPOINT_UNITS = ("rad", "rad", "rad/s", "1")


def pilot_mix(airframe: Airframe) -> np.ndarray:
    """M (4×4): motor-speed change of each rotor (rows) per pilot command (columns)."""
    pos = airframe.rotor_positions_m
    tol = 1e-9 * airframe.arm_length_m
    pitch = np.where(np.abs(pos[:, 0]) > tol, np.sign(pos[:, 0]), 0.0)
    roll = np.where(np.abs(pos[:, 1]) > tol, -np.sign(pos[:, 1]), 0.0)
    yaw = -airframe.rotor_spin
    return np.column_stack([pitch, roll, yaw, np.ones(4)])


@dataclasses.dataclass(frozen=True)
class DirectMap:
    """The paper's input transformation around base rotor speeds (rad/s)."""

    eta_base_rad_s: np.ndarray
    mix: np.ndarray
    rotor_speed_min_rad_s: float
    rotor_speed_max_rad_s: float

    def motor_commands(self, pilot_rad_s: np.ndarray) -> np.ndarray:
        """Rotor speed commands, saturated at the rotor limits."""
        eta = self.eta_base_rad_s + self.mix @ np.asarray(pilot_rad_s, float)
        return np.clip(eta, self.rotor_speed_min_rad_s, self.rotor_speed_max_rad_s)

    def pilot_commands(self, eta_rad_s: np.ndarray) -> np.ndarray:
        """Inverse map: the pilot commands that give these motor speeds."""
        return np.linalg.solve(self.mix, np.asarray(eta_rad_s, float) - self.eta_base_rad_s)


def force_torque_map(airframe: Airframe) -> np.ndarray:
    """A (4×4) with [thrust_n, tau_x, tau_y, tau_z] = A @ eta² at zero airspeed."""
    pos, spin = airframe.rotor_positions_m, airframe.rotor_spin
    kt, kq = airframe.thrust_coeff_n_per_rad2_s2, airframe.torque_coeff_nm_per_rad2_s2
    return np.vstack([kt * np.ones(4), -kt * pos[:, 1], kt * pos[:, 0], -kq * spin])


class AttitudeLoopParams(NamedTuple):
    """The emulated flight controller's gains, packed for the compiled kernel."""

    angle_gain_1_s: float
    rate_gain_1_s: np.ndarray  # 3: roll, pitch, yaw rate-loop bandwidths
    inertia_kg_m2: np.ndarray  # 3×3
    mixer_inv: np.ndarray  # 4×4, eta² from [thrust, tau]
    max_thrust_n: float
    max_tilt_rad: float
    rotor_speed_min_rad_s: float
    rotor_speed_max_rad_s: float


def attitude_loop_params(airframe: Airframe) -> AttitudeLoopParams:
    wa, wr = airframe.angle_bandwidth_rad_s, airframe.rate_bandwidth_rad_s
    return AttitudeLoopParams(
        angle_gain_1_s=wa * (wr - wa) / wr,
        rate_gain_1_s=np.array([wr, wr, airframe.yaw_rate_bandwidth_rad_s]),
        inertia_kg_m2=airframe.inertia,
        mixer_inv=np.linalg.inv(force_torque_map(airframe)),
        max_thrust_n=airframe.max_thrust_n,
        max_tilt_rad=airframe.max_tilt_rad,
        rotor_speed_min_rad_s=airframe.rotor_speed_min_rad_s,
        rotor_speed_max_rad_s=airframe.rotor_speed_max_rad_s,
    )


@njit(cache=True)
def attitude_motor_commands(
    x: np.ndarray, setpoint: np.ndarray, rate_mode: bool, fc: AttitudeLoopParams
) -> np.ndarray:
    """Rotor speed commands (rad/s) of the emulated attitude loop for state x."""
    rate_sp = np.empty(3)
    if rate_mode:
        rate_sp[:] = setpoint[:3]
    else:
        tilt = fc.max_tilt_rad
        roll_sp = min(max(setpoint[0], -tilt), tilt)
        pitch_sp = min(max(setpoint[1], -tilt), tilt)
        rate_sp[0] = fc.angle_gain_1_s * (roll_sp - x[13])
        rate_sp[1] = fc.angle_gain_1_s * (pitch_sp - x[14])
        rate_sp[2] = setpoint[2]
    acc = np.empty(3)
    for k in range(3):
        acc[k] = fc.rate_gain_1_s[k] * (rate_sp[k] - x[10 + k])
    wrench = np.empty(4)
    wrench[0] = min(max(setpoint[3], 0.0), 1.0) * fc.max_thrust_n
    wrench[1:] = fc.inertia_kg_m2 @ acc
    eta_sq = fc.mixer_inv @ wrench
    lo, hi = fc.rotor_speed_min_rad_s**2, fc.rotor_speed_max_rad_s**2
    out = np.empty(4)
    for i in range(4):
        out[i] = math.sqrt(min(max(eta_sq[i], lo), hi))
    return out
