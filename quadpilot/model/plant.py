"""The plant as the rest of the code sees it: airframe + dynamics + input maps.

``Plant.xdot`` is the continuous model through either interface (for trim and
linearization); ``Plant.advance`` integrates it with fixed RK4 steps inside one
compiled call (for simulation and the SITL).  The commanded input is held
between calls, as a zero-order hold at the controller's rate; the emulated
attitude loop runs at every physics step, as a flight controller's does.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import numpy as np
from numba import njit

from quadpilot.model import state as S
from quadpilot.model.airframe import Airframe
from quadpilot.model.dynamics import (
    N_DISTURBANCES,
    PhysicsParams,
    physics_params,
    rk4_step,
    state_derivative,
)
from quadpilot.model.frames import rotation_ned_frd
from quadpilot.model.inputs import (
    AttitudeLoopParams,
    DirectMap,
    attitude_loop_params,
    attitude_motor_commands,
    force_torque_map,
    pilot_mix,
)
from quadpilot.model.state import ETA, N_STATES

Interface = Literal["direct", "attitude", "rates"]
INTERFACES = ("direct", "attitude")
DEFAULT_PHYSICS_DT_S = 1e-3


@njit(cache=True)
def _advance_motor(x, eta_cmd, disturbance, p, dt_s, n_steps):
    for _ in range(n_steps):
        x = rk4_step(x, eta_cmd, disturbance, p, dt_s)
    return x


@njit(cache=True)
def _advance_attitude(x, setpoint, rate_mode, disturbance, p, fc, dt_s, n_steps):
    for _ in range(n_steps):
        eta_cmd = attitude_motor_commands(x, setpoint, rate_mode, fc)
        x = rk4_step(x, eta_cmd, disturbance, p, dt_s)
    return x


@dataclasses.dataclass(frozen=True)
class Plant:
    """One airframe, ready to be differentiated, trimmed and integrated."""

    airframe: Airframe
    physics: PhysicsParams
    direct: DirectMap
    attitude_loop: AttitudeLoopParams

    @classmethod
    def from_airframe(cls, airframe: Airframe) -> Plant:
        hover_eta_sq = np.linalg.solve(
            force_torque_map(airframe), np.array([airframe.weight_n, 0.0, 0.0, 0.0])
        )
        direct = DirectMap(
            eta_base_rad_s=np.sqrt(hover_eta_sq),
            mix=pilot_mix(airframe),
            rotor_speed_min_rad_s=airframe.rotor_speed_min_rad_s,
            rotor_speed_max_rad_s=airframe.rotor_speed_max_rad_s,
        )
        return cls(airframe, physics_params(airframe), direct, attitude_loop_params(airframe))

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) the kernels now: one throwaway step each.

        A numba function compiles at its first call — seconds on a fresh
        install.  A lockstep SITL doing that on its first tick stalls its
        clock past the flight loop's attitude timeout.
        """
        x, u = np.zeros(N_STATES), np.zeros(4)
        x[ETA] = self.direct.eta_base_rad_s
        for interface in INTERFACES:
            self.advance(interface, x, u, DEFAULT_PHYSICS_DT_S)
            self.xdot(interface, x, u)

    def motor_commands(self, interface: Interface, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Rotor speed commands (rad/s) for input u through the given interface."""
        if interface == "direct":
            return self.direct.motor_commands(u)
        if interface in ("attitude", "rates"):
            return attitude_motor_commands(
                np.asarray(x, float), np.asarray(u, float), interface == "rates", self.attitude_loop
            )
        raise ValueError(f"unknown interface {interface!r}: expected 'direct' or 'attitude'")

    def xdot(
        self,
        interface: Interface,
        x: np.ndarray,
        u: np.ndarray,
        disturbance: np.ndarray | None = None,
    ) -> np.ndarray:
        """The continuous model with input u through the interface."""
        d = np.zeros(N_DISTURBANCES) if disturbance is None else np.asarray(disturbance, float)
        eta_cmd = self.motor_commands(interface, x, u)
        return state_derivative(np.asarray(x, float), eta_cmd, d, self.physics)

    def advance(
        self,
        interface: Interface,
        x: np.ndarray,
        u: np.ndarray,
        duration_s: float,
        dt_s: float = DEFAULT_PHYSICS_DT_S,
        disturbance: np.ndarray | None = None,
    ) -> np.ndarray:
        """Integrate for ``duration_s`` (a whole number of ``dt_s`` steps) with u held."""
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f"physics step must be a positive number of seconds, got {dt_s!r}")
        n_steps = round(duration_s / dt_s)
        if n_steps < 1 or abs(n_steps * dt_s - duration_s) > 1e-9 * max(1.0, duration_s):
            raise ValueError(f"duration {duration_s} s is not a whole number of {dt_s} s steps")
        d = np.zeros(N_DISTURBANCES) if disturbance is None else np.asarray(disturbance, float)
        x = np.asarray(x, float)
        u = np.asarray(u, float)
        if interface == "direct":
            return _advance_motor(x, self.direct.motor_commands(u), d, self.physics, dt_s, n_steps)
        if interface in ("attitude", "rates"):
            return _advance_attitude(
                x, u, interface == "rates", d, self.physics, self.attitude_loop, dt_s, n_steps
            )
        raise ValueError(f"unknown interface {interface!r}: expected 'direct' or 'attitude'")


def ground_contact(x: np.ndarray) -> bool:
    """The ground plane Z = 0: a vehicle at or below it and not climbing is put on it,
    at rest, upright, heading kept (``x`` changed in place); True if it rests there.
    The SITL's vehicle (``sitl/vehicle.py``) applies the same rule."""
    descending = (rotation_ned_frd(x[S.PHI], x[S.THETA], x[S.PSI]) @ x[S.VEL])[2] >= 0.0
    if not (x[S.Z] >= 0.0 and descending):
        return False
    x[S.Z] = 0.0
    x[S.VEL] = 0.0
    x[S.RATE] = 0.0
    x[S.PHI] = x[S.THETA] = 0.0
    return True
