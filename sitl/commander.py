"""How a stack answers the companion: arming, modes, stream requests, the origin, its status.

The server decodes a command and asks the personality's ``Commander`` what
the stack would do: the MAV_RESULT, the STATUSTEXTs (``events``, drained by
the server) and the change to the vehicle.  This base class is the generic
personality's own rules (the SITL's documented behaviour); PX4's and
ArduPilot's commanders (sitl/personalities/) override what their stacks do
differently.  The supervisor (sitl/vehicle.py) still decides what the motors
do; a commander only arms, disarms and changes modes through it.

``update`` runs once per physics chunk: a stack's periodic decisions
(pre-arm reports, auto-disarm, the mode it returns to after a disarm).
"""

from __future__ import annotations

import math

from quadpilot.link.wire import FORCE_DISARM_MAGIC
from sitl.vehicle import Refused
from sitl.wire import mavlink as M

SEVERITY = {"info": M.MAV_SEVERITY_INFO, "warning": M.MAV_SEVERITY_WARNING,
            "critical": M.MAV_SEVERITY_CRITICAL}  # fmt: skip
_SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_PREARM_CHECK
)
_VISION = M.MAV_SYS_STATUS_SENSOR_VISION_POSITION
_XY = M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
_ALWAYS_HEALTHY = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_AHRS
                   | M.MAV_SYS_STATUS_SENSOR_BATTERY)  # fmt: skip
_CONTROL = (M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)  # fmt: skip


class BadCommand(ValueError):
    """A command parameter that is not finite or not one of the allowed values."""


# REQUEST_DATA_STREAM group -> the streams it switches (ArduPilot's groups in
# ArduCopter/GCS_Mavlink.cpp, limited to the streams the SITL has; 0: all of them).
DATA_STREAM_GROUPS = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS", "EXTENDED_SYS_STATE"),
    M.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),
    M.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
    M.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
    M.MAV_DATA_STREAM_EXTRA3: ("SYSTEM_TIME", "BATTERY_STATUS"),
}


class Commander:
    """The generic personality's rules; subclasses are the real stacks'."""

    refused = M.MAV_RESULT_DENIED  # MAV_RESULT of a refused arm, disarm or mode change
    data_stream_groups = DATA_STREAM_GROUPS  # REQUEST_DATA_STREAM (empty: ignored, as PX4)
    mode_ack_count = 1  # COMMAND_ACKs sent for one DO_SET_MODE
    set_mode_ack_command = M.MAVLINK_MSG_ID_SET_MODE  # COMMAND_ACK.command answering SET_MODE
    # SYS_STATUS health bits set though nothing is present: ArduPilot's "no fence breach"
    # (GCS_Common.cpp update_sensor_status_flags: health unless sys_status_failed); a
    # GCS reads a clear GEOFENCE health bit as a breach.
    healthy_when_absent = M.MAV_SYS_STATUS_GEOFENCE

    def __init__(self, personality, vehicle, params, nav):
        self.boot_s = 0.0  # simulated time of the boot this commander runs in
        self.failsafe = False  # a failsafe of the stack's own (HEARTBEAT CRITICAL)
        self.outgoing: list = []  # messages of the stack's own, drained by the server
        self.personality = personality
        self.vehicle = vehicle
        self.params = params
        self.nav = nav
        self.events: list[tuple[str, str]] = []  # (severity, text), drained by the server

    def say(self, severity: str, text: str) -> None:
        self.events.append((severity, text))

    # -- arming and modes ------------------------------------------------------------

    def arm(self, t_s: float, force: bool) -> int:
        try:
            self.vehicle.arm(t_s)
        except Refused as exc:
            self.say("warning", str(exc))
            return self.refused
        self.nav.on_armed(t_s)
        return M.MAV_RESULT_ACCEPTED

    def disarm(self, t_s: float, force: bool) -> int:
        try:
            self.vehicle.disarm(t_s, force=force)
        except Refused as exc:
            if str(exc):
                self.say("warning", str(exc))
            return self.refused
        return M.MAV_RESULT_ACCEPTED

    def set_mode(self, mode, t_s: float, source_component: int = 0) -> int:
        """Enter ``mode`` (asked for by ``source_component``)."""
        try:
            self.vehicle.set_mode(mode, t_s)
        except Refused as exc:
            self.say("warning", str(exc))
            return self.refused
        return M.MAV_RESULT_ACCEPTED

    def unknown_mode(self, custom: int) -> int:
        """MAV_RESULT for a custom mode the personality has no Mode for."""
        self.say("warning", f"set mode: no custom mode {custom}")
        return self.refused

    def land(self, t_s: float) -> int:
        """MAV_CMD_NAV_LAND: land where it is."""
        return self.set_mode(self.personality.mode_for("land"), t_s)

    def takeoff(self, t_s: float, climb_to_m: float) -> int:
        """MAV_CMD_NAV_TAKEOFF to ``climb_to_m`` above the ground: the SITL flies none."""
        return M.MAV_RESULT_UNSUPPORTED

    def force_value(self, param2: float) -> bool:
        return param2 == FORCE_DISARM_MAGIC

    def on_setpoint(self, t_s: float, interface: str) -> None:
        """Every valid setpoint, armed or not (PX4 counts them as its offboard signal)."""

    def on_manual_control(self, t_s: float) -> None:
        """A MANUAL_CONTROL message (PX4: a manual-control source)."""

    # -- streams -----------------------------------------------------------------

    def interval_refusal(self, stream, msg_id: int) -> int | None:
        """MAV_RESULT refusing SET_MESSAGE_INTERVAL for a message (None: accepted).

        ``stream`` is the flight controller's stream of that id, or None.
        """
        if stream is None:
            self.say("warning", f"message interval: message {msg_id} is not a stream")
            return M.MAV_RESULT_DENIED
        return None

    def request_refusal(self, stream, msg_id: int, fresh: bool) -> int | None:
        """MAV_RESULT refusing REQUEST_MESSAGE (None: accepted, the message follows the ACK).

        ``fresh``: the stream has a sample newer than the last one sent.
        """
        if stream is None:
            self.say("warning", f"request message: cannot send message {msg_id}")
            return M.MAV_RESULT_DENIED
        return None

    def origin_answer(self, origin_was_set: bool) -> bool:
        """After a valid SET_GPS_GLOBAL_ORIGIN: answer with GPS_GLOBAL_ORIGIN?  (The first
        one sets the origin.)"""
        if not origin_was_set:
            self.say("info", "origin set")
        return True

    # -- status ------------------------------------------------------------------

    def heartbeat(self, t_s: float) -> tuple[int, int]:
        """(base_mode, system_status) of the next HEARTBEAT."""
        v = self.vehicle
        base = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | v.mode.base_flags
                | (M.MAV_MODE_FLAG_SAFETY_ARMED if v.armed else 0))  # fmt: skip
        if v.in_failsafe:
            return base, M.MAV_STATE_CRITICAL
        return base, M.MAV_STATE_ACTIVE if v.armed else M.MAV_STATE_STANDBY

    def prearm_fault(self, t_s: float) -> str | None:
        """Why arming in the current mode would be refused now (None: it would arm)."""
        mode = self.vehicle.mode
        if mode.needs_position:
            return self.nav.position_fault(t_s)
        return None

    def sensor_bits(self, t_s: float) -> tuple[int, int, int]:
        """SYS_STATUS (present, enabled, healthy): each bit means what MAVLink says.

        Vision is present where a position needs it; healthy while the flight
        controller has a position; XY position control is enabled only in a
        mode that holds position; the controllers and motor outputs are
        enabled armed; PREARM_CHECK is healthy when arming would pass.
        """
        v = self.vehicle
        present = _SENSORS | (_VISION if self.personality.vision_timeout_s is not None else 0)
        enabled = _ALWAYS_HEALTHY | (present & _VISION) | (_CONTROL if v.armed else 0)
        enabled |= M.MAV_SYS_STATUS_PREARM_CHECK
        if v.armed and v.mode.needs_position:
            present, enabled = present | _XY, enabled | _XY
        health = _ALWAYS_HEALTHY | self.healthy_when_absent | (enabled & (_CONTROL | _XY))
        if self.nav.position_fault(t_s) is None:
            health |= present & _VISION
        if self.prearm_fault(t_s) is None:
            health |= M.MAV_SYS_STATUS_PREARM_CHECK
        return present, enabled, health

    # -- periodic ------------------------------------------------------------------

    def update(self, t_s: float) -> None:
        """A stack's own decisions between commands (none for the generic personality)."""

    def reboot_refusal(self, param1: float) -> int | None:
        """MAV_RESULT refusing MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (None: reboot the autopilot)."""
        if param1 != 1.0:
            return M.MAV_RESULT_UNSUPPORTED
        if self.vehicle.armed:
            self.say("warning", "reboot refused: armed")
            return M.MAV_RESULT_DENIED
        return None


def need_finite(values) -> None:
    for v in values:
        if not math.isfinite(v):
            raise BadCommand(f"parameter {v!r} is not finite")
