"""The simulated vehicle: state, arming, modes, failsafes and the ground.

One step order, at every physics chunk: the supervisor (``control_input``,
the single place that decides what the motors do) picks the model input from
armed state, mode, setpoint age, failsafe timers and the personality's rules;
then the model is integrated with that input held, then the ground contact
is applied.

Setpoint loss: in an offboard mode, no valid setpoint for the personality's
timeout (counted from the last setpoint, arming or mode entry, whichever is
latest) triggers its loss action: generic — the hold mode (level, altitude
held), FS_LAND_DELAY_S later land; ArduPilot — stay, level at the current
yaw, climb rate 0; PX4 — COM_OBL_RC_ACT.  On the ground in a land mode it
disarms after the personality's delay.  Armed on the ground, the motors give
no thrust for the personality's spool-up time.  Disarmed, the motors are
commanded to stop and setpoints are not flown.  Its own loops feed forward
``hover_thrust`` (set by sitl/hover.py); the STATUSTEXTs of its events are the
personality's ``texts``.

Thrust: normalized thrust, or (ArduPilot, GUID_OPTIONS bit 3 clear) a climb
rate flown by a vertical-speed P loop on top of the attitude loop.

Attitude loop: every non-direct input goes to the flight controller's loop
(``quadpilot.model.flight_controller``; the loop is the plant's ``fc_loop``,
by default the personality's, ``Personality.fc_loop``) as a setpoint off the
wire, with the loop's latency; the supervisor's own level holds go the same
way, at the current heading.

Ground: the ground is the plane Z = 0.  A vehicle at or below it and not
climbing is put on it: Z = 0, at rest, upright, heading kept.
"""

from __future__ import annotations

import math

import numpy as np

from quadpilot.model import state as S
from quadpilot.model.airframe import GRAVITY_M_S2
from quadpilot.model.fc_kernel import (
    MODE_ATTITUDE_YAW_RATE,
    SETPOINT_SIZE,
    SP_MODE,
    SP_THRUST,
    SP_YAW,
)
from quadpilot.model.flight_controller import FlightController
from quadpilot.model.frames import rotation_ned_frd
from quadpilot.model.plant import Plant
from sitl.params import ParamStore
from sitl.personality import LossAction, Mode, Personality
from sitl.setpoints import Setpoint

# Vertical loops, as accelerations scaled by hover thrust / g: hold and
# climb-rate tracking (ArduPilot's climb-rate thrust and guided timeout) are a
# critically damped 2 rad/s loop on an altitude reference that moves at the
# commanded climb rate (so drag leaves no climb-rate error), kept within
# CLIMB_REF_MAX_M of the vehicle; land is a 3 1/s climb-rate loop.
HOLD_ALT_GAIN_1_S2 = 4.0
HOLD_VEL_GAIN_1_S = 4.0
CLIMB_REF_MAX_M = 1.0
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
        self._thrust = params[personality.hover_param]
        self.hover_thrust = params[personality.hover_param]  # its own loops use it: sitl/hover.py
        self.armed_s = 0.0
        self._touchdown_s: float | None = None  # on the ground in a land mode since
        self._alive_since_s = 0.0  # last setpoint, arming or offboard entry
        self._failsafe_since_s: float | None = None
        self._loss: LossAction | None = None  # the failsafe in progress
        self._stale = False  # offboard, timed out, loss action "stay level" (ArduPilot)
        self._fallback: str | None = None  # why the last setpoint is not flown
        self._stream_since_s: float | None = None  # first setpoint of the unbroken stream
        self._last_setpoint_s: float | None = None
        self.origin: tuple[int, int, int] | None = None  # EKF origin (lat, lon degE7, alt mm)
        self._hold_z_m = float(self.x[S.Z])  # altitude reference, NED m
        self._hold_t_s = 0.0  # when it was last moved
        self._takeoff: tuple[float, float] | None = None  # (target Z NED m, climb m/s)
        self._stop_u = plant.direct.pilot_commands(np.zeros(S.N_ROTORS))
        self.fc = FlightController(plant)
        # ("direct", pilot commands) or ("fc", the flight controller's setpoint).
        self.last_input: tuple[str, np.ndarray] = ("direct", self._stop_u)
        self.last_disturbance: np.ndarray | None = None
        self.events: list[tuple[str, str]] = []  # (severity, text), drained by the server

    # -- commands ---------------------------------------------------------------

    def arm(self, t_s: float) -> None:
        if not self.armed:
            self._check_mode_allowed(self.mode, t_s, "PreArm")
            self.armed = True
            self.armed_s = t_s
            self._alive_since_s = t_s
            self._enter(self.mode, t_s)
            self._say("info", self.personality.texts.armed)

    def disarm(self, t_s: float, force: bool) -> None:
        if not self.armed:
            return
        if not (self.on_ground or force):
            raise Refused(self.personality.texts.disarm_refused)
        self.armed = False
        self.setpoint = None
        self._takeoff = None
        self._say("info" if self.on_ground else "warning", self.personality.texts.disarmed)

    def set_mode(self, mode: Mode, t_s: float) -> None:
        if mode != self.mode:
            if self.armed:
                self._check_mode_allowed(mode, t_s, "Mode change")
            elif mode.behaviour == "offboard":
                self._check_prestream(t_s)
            self._enter(mode, t_s)
            self._say("info", self.personality.texts.mode)

    def take_off(self, climb_to_m: float, climb_m_s: float, t_s: float) -> None:
        """Climb ``climb_to_m`` at ``climb_m_s`` in the offboard mode and hold there, until
        a setpoint, a mode change or the disarm (the commander checks it may)."""
        self._hold_z_m, self._hold_t_s = float(self.x[S.Z]), t_s
        self._takeoff = (float(self.x[S.Z]) - climb_to_m, climb_m_s)

    def _say(self, severity: str, template: str | None) -> None:
        if template is not None:
            self.events.append((severity, template.format(mode=self.mode.name)))

    def _check_mode_allowed(self, mode: Mode, t_s: float, what: str) -> None:
        """Refuse (STATUSTEXT "<what>: <reason>", at most 50 characters) if ``mode`` cannot fly."""
        if mode.needs_position:
            fault = self.position_fault()
            if fault is not None:
                raise Refused(f"{what}: {fault}")
        if mode.behaviour == "offboard":
            self._check_prestream(t_s)

    def _check_prestream(self, t_s: float) -> None:
        rule = self.personality.offboard_prestream
        if rule is None:
            return
        gap_s = 1.0 / rule.min_rate_hz
        last, since = self._last_setpoint_s, self._stream_since_s
        if last is None or t_s - last > gap_s or last - since <= rule.min_s:
            raise Refused(
                f"OFFBOARD: need >{rule.min_rate_hz:g} Hz setpoints for >{rule.min_s:g} s"
            )

    def position_fault(self) -> str | None:
        """Why the flight controller has no position estimate (None: it has one)."""
        return self.personality.position_fault(self.params, self.origin is not None)

    def take_setpoint(self, sp: Setpoint, fallback: str | None, t_s: float) -> None:
        """A valid setpoint: proof of life, flown in the offboard mode; ignored disarmed.

        ``fallback`` (the personality's reason not to fly this form) makes the
        offboard mode level at the current yaw with climb rate 0 instead.
        """
        gap_s = (
            math.inf
            if self.personality.offboard_prestream is None
            else (1.0 / self.personality.offboard_prestream.min_rate_hz)
        )
        if self._last_setpoint_s is None or t_s - self._last_setpoint_s > gap_s:
            self._stream_since_s = t_s
        self._last_setpoint_s = t_s
        if not self.armed:
            return
        if fallback is not None and fallback != self._fallback:
            self.events.append(("warning", f"not flown: {fallback}"))
        self._fallback = fallback
        self.setpoint = sp
        self._alive_since_s = t_s
        self._stale = False
        if sp.interface != "direct" and not sp.keep_thrust:
            self._thrust = sp.values[3]

    def _enter(self, mode: Mode, t_s: float) -> None:
        self.mode = mode
        self._takeoff = None
        self._failsafe_since_s = None
        self._loss = None
        self._stale = False
        self._hold_z_m = float(self.x[S.Z])
        self._hold_t_s = t_s
        if mode.behaviour == "offboard":
            self._alive_since_s = t_s

    @property
    def in_failsafe(self) -> bool:
        return self._failsafe_since_s is not None

    # -- supervisor: the one place that decides what the motors do --------------

    def control_input(self, t_s: float) -> tuple[str, np.ndarray]:
        if not self.armed:
            return "direct", self._stop_u
        if self.on_ground and t_s - self.armed_s < self.personality.spool_up_s(self.params):
            return "direct", self._stop_u  # spooling up: no thrust yet
        behaviour = self.mode.behaviour
        if behaviour == "offboard":
            if self._takeoff is not None and self.setpoint is None:  # no setpoint timeout
                return "fc", self._level(self._climb_to(*self._takeoff, t_s))
            timeout_s = self.params[self.personality.setpoint_timeout_param]
            if not self._stale and t_s - self._alive_since_s > timeout_s:
                self._lose_setpoints(timeout_s, t_s)
                return self.control_input(t_s)
            if self._stale or self._fallback is not None:
                return "fc", self._level(self._track_climb(0.0, t_s))
            if self.setpoint is not None:
                return self._fly(self.setpoint, t_s)
            return "fc", self._level(climb_accel_m_s2=0.0)
        if behaviour == "hold":
            loss = self._loss
            delay_param = None if loss is None else loss.land_after_param
            if delay_param is not None and t_s - self._failsafe_since_s >= self.params[delay_param]:
                delay_s = self.params[delay_param]
                self._enter(self.personality.mode_for("land"), t_s)
                self._failsafe_since_s = t_s
                self._loss = loss
                self.events.append(("critical", f"failsafe hold {delay_s:g} s: {self.mode.name}"))
                return self.control_input(t_s)
            return "fc", self._level(self._track_climb(0.0, t_s))
        # land
        if self.on_ground:
            if self._touchdown_s is None:
                self._touchdown_s = t_s
            if t_s - self._touchdown_s >= self.personality.land_disarm_delay_s(self.params):
                self.armed = False
                self.setpoint = None
                self._touchdown_s = None
                self._say("info", self.personality.texts.landed_disarmed)
            return "direct", self._stop_u
        self._touchdown_s = None
        p = self.personality
        land_speed_m_s = self.params[p.land_speed_param] * p.land_speed_to_m_s
        vel_err = self.velocity_ned()[2] - land_speed_m_s
        return "fc", self._level(LAND_VEL_GAIN_1_S * vel_err)

    def _lose_setpoints(self, timeout_s: float, t_s: float) -> None:
        """The personality's loss action, once, when the offboard setpoints stop."""
        loss = self.personality.loss_action(self.params)
        name = self.personality.setpoint_timeout_param
        if loss.mode is None:
            self._stale = True
            self.events.append(("warning", f"{name} {timeout_s:g} s: level, climb 0"))
            return
        self._enter(self.personality.mode_by_name(loss.mode), t_s)
        if loss.disarm:
            self.armed = False
            self.setpoint = None
            self.events.append(("critical", f"setpoint timeout {timeout_s:g} s: motors off"))
            return
        self._failsafe_since_s = t_s
        self._loss = loss
        self.events.append(
            ("critical", f"setpoint timeout {timeout_s:g} s: failsafe {self.mode.name}")
        )

    def _fly(self, sp: Setpoint, t_s: float) -> tuple[str, np.ndarray]:
        if sp.interface == "direct":
            return "direct", np.array(sp.values, float)
        climb_m_s = self.personality.climb_rate_m_s(self.params, self._thrust)
        if climb_m_s is None:
            thrust = self._thrust
        else:
            thrust = self._thrust_for(self._track_climb(climb_m_s, t_s))
        return "fc", sp.fc_setpoint(thrust)

    def _track_climb(self, climb_m_s: float, t_s: float) -> float:
        """Upward acceleration to follow a climb rate (m/s, up +); 0 holds the reference."""
        z = float(self.x[S.Z])
        if climb_m_s != 0.0:
            ref = self._hold_z_m - climb_m_s * (t_s - self._hold_t_s)
            self._hold_z_m = min(max(ref, z - CLIMB_REF_MAX_M), z + CLIMB_REF_MAX_M)
        self._hold_t_s = t_s
        z_err = z - self._hold_z_m
        return HOLD_ALT_GAIN_1_S2 * z_err + HOLD_VEL_GAIN_1_S * (self.velocity_ned()[2] + climb_m_s)

    def _climb_to(self, target_z_m: float, climb_m_s: float, t_s: float) -> float:
        """Upward acceleration to climb at ``climb_m_s`` to ``target_z_m`` (NED), then hold."""
        accel = self._track_climb(climb_m_s if self._hold_z_m > target_z_m else 0.0, t_s)
        self._hold_z_m = max(self._hold_z_m, target_z_m)
        return accel

    def _thrust_for(self, climb_accel_m_s2: float) -> float:
        """Normalized thrust for an upward acceleration at the current tilt."""
        hover = self.hover_thrust
        tilt = max(math.cos(self.x[S.PHI]) * math.cos(self.x[S.THETA]), 0.5)
        thrust = hover * (1.0 + climb_accel_m_s2 / GRAVITY_M_S2) / tilt
        return min(max(thrust, 0.0), 1.0)

    def _level(self, climb_accel_m_s2: float) -> np.ndarray:
        """FC setpoint: level at the current heading, zero yaw rate, thrust for an upward
        acceleration (NED z error)."""
        sp = np.zeros(SETPOINT_SIZE)
        sp[SP_YAW] = self.x[S.PSI]
        sp[SP_THRUST] = self._thrust_for(climb_accel_m_s2)
        sp[SP_MODE] = MODE_ATTITUDE_YAW_RATE
        return sp

    # -- physics ------------------------------------------------------------------

    def velocity_ned(self) -> np.ndarray:
        x = self.x
        return rotation_ned_frd(x[S.PHI], x[S.THETA], x[S.PSI]) @ x[S.VEL]

    def advance(self, t_s: float, duration_s: float, dt_s: float, disturbance) -> None:
        interface, u = self.control_input(t_s)
        self.last_input = (interface, u)
        self.last_disturbance = disturbance
        if interface == "direct":
            self.x = self.fc.advance(self.x, "direct", u, duration_s, dt_s, disturbance)
        else:
            self.x = self.fc.advance_setpoint(self.x, u, duration_s, dt_s, disturbance)
        self._ground_contact()

    def specific_force_frd(self) -> np.ndarray:
        """What an accelerometer reads (m/s², FRD): non-gravitational force per mass."""
        x = self.x
        gravity_frd = rotation_ned_frd(x[S.PHI], x[S.THETA], x[S.PSI]).T @ [0, 0, GRAVITY_M_S2]
        if self.on_ground:
            return -gravity_frd
        interface, u = self.last_input
        if interface == "direct":
            xdot = self.plant.xdot("direct", x, u, self.last_disturbance)
        else:
            xdot = self.fc.xdot(x, self.last_disturbance)
        return xdot[S.VEL] + np.cross(x[S.RATE], x[S.VEL]) - gravity_frd

    def _ground_contact(self) -> None:
        x = self.x
        self.on_ground = bool(x[S.Z] >= 0.0 and self.velocity_ned()[2] >= 0.0)
        if self.on_ground:
            self.fc.reset()  # neither stack integrates on the ground
            x[S.Z] = 0.0
            x[S.VEL] = 0.0
            x[S.RATE] = 0.0
            x[S.PHI] = x[S.THETA] = 0.0
