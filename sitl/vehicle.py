"""The simulated vehicle: state, arming, modes, failsafes and the ground.

One step order, at every physics chunk: the supervisor (``control_input``,
the single place that decides what the motors do) picks the model input from
armed state, mode, setpoint age and failsafe timers; then the model is
integrated with that input held, then the ground contact is applied.

Failsafe: in the offboard mode, no valid setpoint for SP_TIMEOUT_S (counted
from the last setpoint, arming or mode entry, whichever is latest) switches
to the hold mode (level, altitude held); FS_LAND_DELAY_S later it lands; on
touchdown in the land mode it disarms.  Disarmed, the motors are commanded
to stop and setpoints are ignored.

Ground: the ground is the plane Z = 0.  A vehicle at or below it and not
climbing is put on it: Z = 0, at rest, upright, heading kept.
"""

from __future__ import annotations

import math

import numpy as np

from quadpilot.model import state as S
from quadpilot.model.airframe import GRAVITY_M_S2
from quadpilot.model.frames import rotation_ned_frd, wrap_pi
from quadpilot.model.plant import Plant
from sitl.params import ParamStore
from sitl.personality import Mode, Personality
from sitl.setpoints import Setpoint

# Hold/land vertical loop: a critically damped 2 rad/s altitude loop and a
# 3 1/s climb-rate loop, as accelerations scaled by hover thrust / g.
HOLD_ALT_GAIN_1_S2 = 4.0
HOLD_VEL_GAIN_1_S = 4.0
LAND_VEL_GAIN_1_S = 3.0


class Refused(Exception):
    """A command the vehicle understood but will not carry out now."""


class Vehicle:
    """Runtime state of the simulated vehicle (the model state is ``x``)."""

    def __init__(self, plant: Plant, personality: Personality, params: ParamStore, x0):
        self.plant = plant
        self.personality = personality
        self.params = params
        self.x = np.array(x0, float)
        self.armed = False
        self.mode: Mode = personality.mode_by_name(personality.initial_mode)
        self.on_ground = self.x[S.Z] >= 0.0
        self.setpoint: Setpoint | None = None
        self._thrust = params["HOVER_THRUST"]
        self._alive_since_s = 0.0  # last setpoint, arming or offboard entry
        self._failsafe_since_s: float | None = None
        self._hold_z_m = float(self.x[S.Z])
        self._stop_u = plant.direct.pilot_commands(np.zeros(S.N_ROTORS))
        self.last_input: tuple[str, np.ndarray] = ("direct", self._stop_u)
        self.last_disturbance: np.ndarray | None = None
        self.events: list[tuple[str, str]] = []  # (severity, text), drained by the server

    # -- commands ---------------------------------------------------------------

    def arm(self, t_s: float) -> None:
        if not self.armed:
            self.armed = True
            self._alive_since_s = t_s
            self._enter(self.mode, t_s)
            self.events.append(("info", f"armed in {self.mode.name}"))

    def disarm(self, t_s: float, force: bool) -> None:
        if not self.armed:
            return
        if not (self.on_ground or force):
            raise Refused("disarm refused in flight (force with param2 = 21196)")
        self.armed = False
        self.setpoint = None
        self.events.append(("info" if self.on_ground else "warning", "disarmed"))

    def set_mode(self, mode: Mode, t_s: float) -> None:
        if mode != self.mode:
            self._enter(mode, t_s)
            self.events.append(("info", f"mode {mode.name}"))

    def take_setpoint(self, sp: Setpoint, t_s: float) -> None:
        """A valid setpoint: proof of life, flown in the offboard mode; ignored disarmed."""
        if not self.armed:
            return
        self.setpoint = sp
        self._alive_since_s = t_s
        if sp.interface != "direct" and not sp.keep_thrust:
            self._thrust = sp.values[3]

    def _enter(self, mode: Mode, t_s: float) -> None:
        self.mode = mode
        self._failsafe_since_s = None
        self._hold_z_m = float(self.x[S.Z])
        if mode.behaviour == "offboard":
            self._alive_since_s = t_s

    @property
    def in_failsafe(self) -> bool:
        return self._failsafe_since_s is not None

    # -- supervisor: the one place that decides what the motors do --------------

    def control_input(self, t_s: float) -> tuple[str, np.ndarray]:
        if not self.armed:
            return "direct", self._stop_u
        behaviour = self.mode.behaviour
        if behaviour == "offboard":
            timeout_s = self.params["SP_TIMEOUT_S"]
            if t_s - self._alive_since_s > timeout_s:
                self._enter(self.personality.mode_for("hold"), t_s)
                self._failsafe_since_s = t_s
                self.events.append(
                    ("critical", f"setpoint timeout {timeout_s:g} s: failsafe {self.mode.name}")
                )
                return self.control_input(t_s)
            if self.setpoint is not None:
                return self._fly(self.setpoint)
            return "attitude", self._level(climb_accel_m_s2=0.0)
        if behaviour == "hold":
            delay_s = self.params["FS_LAND_DELAY_S"]
            if self._failsafe_since_s is not None and t_s - self._failsafe_since_s >= delay_s:
                self._enter(self.personality.mode_for("land"), t_s)
                self._failsafe_since_s = t_s
                self.events.append(("critical", f"failsafe hold {delay_s:g} s: {self.mode.name}"))
                return self.control_input(t_s)
            z_err = self.x[S.Z] - self._hold_z_m
            accel = HOLD_ALT_GAIN_1_S2 * z_err + HOLD_VEL_GAIN_1_S * self.velocity_ned()[2]
            return "attitude", self._level(accel)
        # land
        if self.on_ground:
            self.armed = False
            self.setpoint = None
            self.events.append(("info", "landed: disarmed"))
            return "direct", self._stop_u
        vel_err = self.velocity_ned()[2] - self.params["LAND_SPEED_M_S"]
        return "attitude", self._level(LAND_VEL_GAIN_1_S * vel_err)

    def _fly(self, sp: Setpoint) -> tuple[str, np.ndarray]:
        u = np.array(sp.values, float)
        if sp.interface != "direct":
            u[3] = self._thrust
        if sp.yaw_rad is not None:
            u[2] = self.plant.attitude_loop.angle_gain_1_s * wrap_pi(sp.yaw_rad - self.x[S.PSI])
        return sp.interface, u

    def _level(self, climb_accel_m_s2: float) -> np.ndarray:
        """Level attitude, zero yaw rate, thrust for an upward acceleration (NED z error)."""
        hover = self.params["HOVER_THRUST"]
        tilt = max(math.cos(self.x[S.PHI]) * math.cos(self.x[S.THETA]), 0.5)
        thrust = hover * (1.0 + climb_accel_m_s2 / GRAVITY_M_S2) / tilt
        return np.array([0.0, 0.0, 0.0, min(max(thrust, 0.0), 1.0)])

    # -- physics ------------------------------------------------------------------

    def velocity_ned(self) -> np.ndarray:
        x = self.x
        return rotation_ned_frd(x[S.PHI], x[S.THETA], x[S.PSI]) @ x[S.VEL]

    def advance(self, t_s: float, duration_s: float, dt_s: float, disturbance) -> None:
        interface, u = self.control_input(t_s)
        self.last_input = (interface, u)
        self.last_disturbance = disturbance
        self.x = self.plant.advance(interface, self.x, u, duration_s, dt_s, disturbance)
        self._ground_contact()

    def specific_force_frd(self) -> np.ndarray:
        """What an accelerometer reads (m/s², FRD): non-gravitational force per mass."""
        x = self.x
        gravity_frd = rotation_ned_frd(x[S.PHI], x[S.THETA], x[S.PSI]).T @ [0, 0, GRAVITY_M_S2]
        if self.on_ground:
            return -gravity_frd
        interface, u = self.last_input
        xdot = self.plant.xdot(interface, x, u, self.last_disturbance)
        return xdot[S.VEL] + np.cross(x[S.RATE], x[S.VEL]) - gravity_frd

    def _ground_contact(self) -> None:
        x = self.x
        self.on_ground = bool(x[S.Z] >= 0.0 and self.velocity_ned()[2] >= 0.0)
        if self.on_ground:
            x[S.Z] = 0.0
            x[S.VEL] = 0.0
            x[S.RATE] = 0.0
            x[S.PHI] = x[S.THETA] = 0.0
