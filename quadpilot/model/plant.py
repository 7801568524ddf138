"""The plant as the rest of the code sees it: airframe + dynamics + input maps + FC loop.

``Plant.xdot`` is the continuous model through either interface (for trim and
linearization); ``Plant.advance`` integrates it with fixed RK4 steps inside one
compiled call (for simulation and the SITL).  The commanded input is held
between calls, as a zero-order hold at the controller's rate.

On the attitude interface the flight controller's loop (``fc_loop``) runs at
every physics step, as a flight controller's does: its rotor commands are
computed at the start of the step and held over it, its own states (targets,
filters, integrators) take one forward-Euler step — the stacks' own discrete
update — so for a stack's loop the physics step must not exceed its period.  Its
states follow the 16 physical ones in the attitude interface's state vector
(``state_size``); ``xdot`` and ``motor_commands`` also take the 16 physical
states alone, with the loop at its equilibrium for the input
(``fc_equilibrium``: what trim and linearization start from).  The latency
``fc_loop.delay_s`` is not applied here: ``FlightController`` does that for a
simulation, the linear analyses add it as an input delay.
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
from quadpilot.model.fc_kernel import (
    FcParams,
    companion_setpoint,
    fc_dynamics,
    fc_params,
    fc_rest_state,
)
from quadpilot.model.fc_loop import FcLoop, emulated
from quadpilot.model.frames import rotation_ned_frd
from quadpilot.model.inputs import DirectMap, force_torque_map, pilot_mix
from quadpilot.model.state import ETA, N_STATES, PSI

Interface = Literal["direct", "attitude", "rates"]
INTERFACES = ("direct", "attitude")
DEFAULT_PHYSICS_DT_S = 1e-3


@njit(cache=True)
def _advance_motor(x, eta_cmd, disturbance, p, dt_s, n_steps):
    for _ in range(n_steps):
        x = rk4_step(x, eta_cmd, disturbance, p, dt_s)
    return x


@njit(cache=True)
def _advance_fc(xs, setpoint, disturbance, p, fc, dt_s, n_steps):
    """xs = [16 physical states, FC states]: the FC sampled at every physics step."""
    x = xs[:N_STATES].copy()
    s = xs[N_STATES:].copy()
    for _ in range(n_steps):
        sdot, eta_cmd = fc_dynamics(x, s, setpoint, fc)
        x = rk4_step(x, eta_cmd, disturbance, p, dt_s)
        s = s + dt_s * sdot
    out = np.empty(xs.size)
    out[:N_STATES] = x
    out[N_STATES:] = s
    return out


@njit(cache=True)
def _fc_xdot(xs, setpoint, disturbance, p, fc):
    sdot, eta_cmd = fc_dynamics(xs[:N_STATES], xs[N_STATES:], setpoint, fc)
    out = np.empty(xs.size)
    out[:N_STATES] = state_derivative(xs[:N_STATES], eta_cmd, disturbance, p)
    out[N_STATES:] = sdot
    return out


@dataclasses.dataclass(frozen=True)
class Plant:
    """One airframe and its flight controller, ready to be differentiated, trimmed and
    integrated."""

    airframe: Airframe
    physics: PhysicsParams
    direct: DirectMap
    fc_loop: FcLoop
    fc: FcParams

    @classmethod
    def from_airframe(cls, airframe: Airframe, fc_loop: FcLoop | None = None) -> Plant:
        """The plant; the attitude interface flies ``fc_loop`` (default: the airframe's
        emulated loop)."""
        hover_eta_sq = np.linalg.solve(
            force_torque_map(airframe), np.array([airframe.weight_n, 0.0, 0.0, 0.0])
        )
        direct = DirectMap(
            eta_base_rad_s=np.sqrt(hover_eta_sq),
            mix=pilot_mix(airframe),
            rotor_speed_min_rad_s=airframe.rotor_speed_min_rad_s,
            rotor_speed_max_rad_s=airframe.rotor_speed_max_rad_s,
        )
        fc_loop = fc_loop or emulated(airframe)
        return cls(
            airframe, physics_params(airframe), direct, fc_loop, fc_params(fc_loop, airframe)
        )

    @property
    def n_fc_states(self) -> int:
        return self.fc.n_states

    def state_size(self, interface: Interface) -> int:
        """Length of the state vector ``advance`` takes through this interface."""
        _check_interface(interface)
        return N_STATES if interface == "direct" else N_STATES + self.fc.n_states

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) the kernels now: one throwaway step each.

        A numba function compiles at its first call — seconds on a fresh
        install.  A lockstep SITL doing that on its first tick stalls its
        clock past the flight loop's attitude timeout.
        """
        x, u = np.zeros(N_STATES), np.zeros(4)
        x[ETA] = self.direct.eta_base_rad_s
        for interface in INTERFACES:
            xs = self.with_fc_state(x, interface, u)
            self.advance(interface, xs, u, DEFAULT_PHYSICS_DT_S)
            self.xdot(interface, xs, u)
        self.fc_reset(x, self.setpoint("attitude", x, u))

    def setpoint(self, interface: Interface, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The flight controller's setpoint for design input u at state x (quadpilot's
        yaw convention for this stack, ``FcLoop.companion_yaw``)."""
        return companion_setpoint(
            np.asarray(u, float), float(x[PSI]), interface == "rates", self.fc
        )

    def fc_equilibrium(self, x16: np.ndarray, setpoint: np.ndarray) -> np.ndarray:
        """FC states at rest on the setpoint: targets reached, integrators empty."""
        return fc_rest_state(np.asarray(x16, float), np.asarray(setpoint, float), True, self.fc)

    def fc_reset(self, x16: np.ndarray, setpoint: np.ndarray) -> np.ndarray:
        """FC states relaxed onto the vehicle (targets on its attitude, integrators
        empty), as a stack resets them on arming or a mode change."""
        return fc_rest_state(np.asarray(x16, float), np.asarray(setpoint, float), False, self.fc)

    def with_fc_state(self, x: np.ndarray, interface: Interface, u: np.ndarray) -> np.ndarray:
        """The state ``advance`` takes: x itself, or with the FC at equilibrium appended."""
        x = np.asarray(x, float)
        size = self.state_size(interface)
        if x.size == size:
            return x
        if x.size != N_STATES:
            raise ValueError(f"state of length {x.size}: expected {N_STATES} or {size}")
        s = self.fc_equilibrium(x, self.setpoint(interface, x, u))
        return np.concatenate([x, s])

    def motor_commands(self, interface: Interface, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Rotor speed commands (rad/s) for input u through the given interface."""
        _check_interface(interface)
        if interface == "direct":
            return self.direct.motor_commands(u)
        xs = self.with_fc_state(x, interface, u)
        sp = self.setpoint(interface, xs, u)
        return fc_dynamics(xs[:N_STATES], xs[N_STATES:], sp, self.fc)[1]

    def xdot(
        self,
        interface: Interface,
        x: np.ndarray,
        u: np.ndarray,
        disturbance: np.ndarray | None = None,
    ) -> np.ndarray:
        """The continuous model with input u through the interface.

        On the attitude interface x may be the 16 physical states (the result
        is then theirs, the FC at equilibrium) or the full state.
        """
        _check_interface(interface)
        d = np.zeros(N_DISTURBANCES) if disturbance is None else np.asarray(disturbance, float)
        x = np.asarray(x, float)
        if interface == "direct":
            return state_derivative(x, self.direct.motor_commands(u), d, self.physics)
        xs = self.with_fc_state(x, interface, u)
        return self.xdot_setpoint(xs, self.setpoint(interface, xs, u), d)[: x.size]

    def xdot_setpoint(
        self, x: np.ndarray, setpoint: np.ndarray, disturbance: np.ndarray | None = None
    ) -> np.ndarray:
        """The full attitude-interface state's derivative under an FC setpoint."""
        d = np.zeros(N_DISTURBANCES) if disturbance is None else np.asarray(disturbance, float)
        return _fc_xdot(np.asarray(x, float), np.asarray(setpoint, float), d, self.physics,
                        self.fc)  # fmt: skip

    def advance(
        self,
        interface: Interface,
        x: np.ndarray,
        u: np.ndarray,
        duration_s: float,
        dt_s: float = DEFAULT_PHYSICS_DT_S,
        disturbance: np.ndarray | None = None,
    ) -> np.ndarray:
        """Integrate the full state (``state_size``) for ``duration_s`` with u held."""
        _check_interface(interface)
        n_steps = whole_steps(duration_s, dt_s)
        d = np.zeros(N_DISTURBANCES) if disturbance is None else np.asarray(disturbance, float)
        x = np.asarray(x, float)
        u = np.asarray(u, float)
        if interface == "direct":
            return _advance_motor(x, self.direct.motor_commands(u), d, self.physics, dt_s, n_steps)
        return self.advance_setpoint(x, self.setpoint(interface, x, u), duration_s, dt_s, d)

    def advance_setpoint(
        self,
        x: np.ndarray,
        setpoint: np.ndarray,
        duration_s: float,
        dt_s: float = DEFAULT_PHYSICS_DT_S,
        disturbance: np.ndarray | None = None,
    ) -> np.ndarray:
        """Integrate the full attitude-interface state with an FC setpoint held
        (``quadpilot.model.fc_kernel.SP_*``, as it comes off the wire)."""
        n_steps = whole_steps(duration_s, dt_s)
        if self.fc_loop.structure != "emulated" and dt_s * self.fc_loop.loop_rate_hz > 1.0 + 1e-9:
            raise ValueError(
                f"physics step {dt_s * 1e3:g} ms is longer than the {self.fc_loop.name} loop's "
                f"period ({1e3 / self.fc_loop.loop_rate_hz:g} ms)"
            )
        x = np.asarray(x, float)
        if x.size != N_STATES + self.fc.n_states:
            need = N_STATES + self.fc.n_states
            raise ValueError(
                f"state of length {x.size}: the attitude interface with {self.fc_loop.name} "
                f"needs {need}"
            )
        d = np.zeros(N_DISTURBANCES) if disturbance is None else np.asarray(disturbance, float)
        sp = np.asarray(setpoint, float)
        return _advance_fc(x, sp, d, self.physics, self.fc, dt_s, n_steps)


def _check_interface(interface: str) -> None:
    if interface not in ("direct", "attitude", "rates"):
        raise ValueError(f"unknown interface {interface!r}: expected 'direct' or 'attitude'")


def whole_steps(duration_s: float, dt_s: float) -> int:
    """``duration_s`` as a whole number of physics steps, or ValueError."""
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"physics step must be a positive number of seconds, got {dt_s!r}")
    n_steps = round(duration_s / dt_s)
    if n_steps < 1 or abs(n_steps * dt_s - duration_s) > 1e-9 * max(1.0, duration_s):
        raise ValueError(f"duration {duration_s} s is not a whole number of {dt_s} s steps")
    return n_steps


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
