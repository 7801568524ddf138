"""The two ways to command the model: the paper's *direct* pilot commands and the
attitude setpoints a flight controller takes.

Direct (Bauer et al. Section 3, "input transformation"): four pilot commands
u = [pitch, roll, yaw, collective], each a change of motor speed in rad/s
(the paper's RPM, converted at the edge), added to the hover speeds:
``eta_cmd = eta_base + M u``.  Pitch speeds up the front rotors and slows the
back ones, roll the left against the right, yaw the counter-clockwise pair
against the clockwise pair, collective all four.

Attitude (what ArduPilot and PX4 take from a companion computer): setpoint
s = [roll_rad, pitch_rad, yaw_rate_rad_s, thrust_norm] — or body rates
[p, q, r, thrust_norm] in rate mode — flown by the flight controller's own
attitude loop (``quadpilot.model.fc_loop``, compiled in
``quadpilot.model.fc_kernel``), which mixes to rotor speeds with the inverse
of ``force_torque_map``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from quadpilot.model.airframe import Airframe
from quadpilot.model.fc_loop import FcLoop, emulated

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


def attitude_loop_params(airframe: Airframe) -> FcLoop:
    """The airframe's emulated flight-controller loop (``quadpilot.model.fc_loop.emulated``)."""
    return emulated(airframe)
