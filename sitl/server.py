"""The SITL endpoint: simulated clock, telemetry schedule and MAVLink dispatch.

Time is an integer count of physics steps.  The loop jumps from event to
event (a stream falling due, a delayed vision message, the end), integrating
the vehicle in between with its input held; every event is therefore exact
to one physics step.  A *tick* is an ATTITUDE emission (period 1/SR_ATT_HZ):
gusts are redrawn at each tick, and in lockstep the clock stops there.

Clocks:
* realtime — the event at simulated time t is handled at wall time t0 + t;
  packets are read whenever they arrive.
* lockstep — packets are read only at ticks.  After tick k's telemetry
  (ATTITUDE last) is sent the SITL waits for an *answer*: a valid
  SET_ATTITUDE_TARGET or SET_ACTUATOR_CONTROL_TARGET addressed to it,
  received after that ATTITUDE went out.  Then it drains what else is
  already waiting and advances to tick k+1.  Before the first answer ever the
  wait is unbounded (the clock starts with the first setpoint, so arming and
  mode changes happen at t = 0); afterwards it is bounded by LOCKSTEP_WAIT_S
  wall seconds, then the SITL advances anyway and counts a lockstep timeout
  (so a silent client still meets its failsafe).  A client that answers
  every tick exactly once gets the same numbers on every run for a seed.
* fast — no waiting at all, packets read at ticks (benchmarks).
While the SITL waits, it repeats HEARTBEAT once per wall second, and a new
client is greeted with a HEARTBEAT at once, so clients can find a paused vehicle.
"""

from __future__ import annotations

import heapq
import logging
import math
import threading
import time

import numpy as np

from quadpilot.model import state as S
from quadpilot.model.airframe import load_airframe
from quadpilot.model.plant import Plant
from quadpilot.model.trim import hover_trim
from sitl.badinput import BadInputCounter
from sitl.config import SitlConfig
from sitl.params import ParamError, ParamStore
from sitl.personalities import PERSONALITIES
from sitl.personality import STREAM_PARAMS
from sitl.sensors import Sensors
from sitl.setpoints import BadSetpoint, from_actuator_control_target, from_attitude_target
from sitl.telemetry import SENSOR_STREAMS
from sitl.transport import UdpTransport
from sitl.truth import truth_message
from sitl.vehicle import Refused, Vehicle
from sitl.wire import mavlink

log = logging.getLogger("sitl")

M = mavlink
FORCE_DISARM_MAGIC = 21196
WAIT_HEARTBEAT_S = 1.0
STOP_POLL_S = 0.1
_STATUS_SEVERITY = {
    "info": M.MAV_SEVERITY_INFO,
    "warning": M.MAV_SEVERITY_WARNING,
    "critical": M.MAV_SEVERITY_CRITICAL,
}
_STREAM_IDS = {
    **{name: s.msg_id for name, s in SENSOR_STREAMS.items()},
    "HEARTBEAT": M.MAVLINK_MSG_ID_HEARTBEAT,
    "SYS_STATUS": M.MAVLINK_MSG_ID_SYS_STATUS,
}
_STREAM_BY_ID = {msg_id: name for name, msg_id in _STREAM_IDS.items()}
_SENSORS_BITS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_VISION_POSITION
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)
_CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
)


def initial_state(plant: Plant, config: SitlConfig) -> np.ndarray:
    """Model state at start: at rest on the ground, or the exact hover trim."""
    x = hover_trim(plant, "attitude").x.copy() if config.start == "hover" else S.zeros()
    x[S.POS] = config.start_ned_m
    x[S.PSI] = config.start_yaw_rad
    return x


class BadCommand(ValueError):
    """A command parameter that is not finite or not one of the allowed values."""


class SitlServer:
    """A simulated MAVLink vehicle.  ``start()`` opens the socket, ``run()`` flies."""

    def __init__(self, config: SitlConfig):
        self.config = config
        self.personality = PERSONALITIES[config.personality]
        self.plant = Plant.from_airframe(load_airframe(config.airframe_path))
        hover = hover_trim(self.plant, "attitude").u[3]
        self.params = ParamStore(
            self.personality.params,
            {self.personality.hover_param: hover, **config.param_overrides()},
        )
        self.vehicle = Vehicle(
            self.plant, self.personality, self.params, initial_state(self.plant, config)
        )
        self.sensors = Sensors(self.params, config.seed)
        self.bad = BadInputCounter()
        self.transport = UdpTransport(config.connection, config.system_id, config.component_id)
        self.dt_s = config.physics_dt_s
        self.step = 0
        self.lockstep_timeouts = 0
        self._due_s = dict.fromkeys(_STREAM_IDS, 0.0)  # next emission, simulated s
        self._due_step = dict.fromkeys(_STREAM_IDS, 0)  # the same, in physics steps
        self._delayed: list[tuple[int, int, object]] = []  # (due step, order, message)
        self._delayed_count = 0
        self._gust: np.ndarray | None = None
        self._answered = False
        self._requested = None  # the message a REQUEST_MESSAGE asked for, sent after its ACK
        self._clock_started = config.clock != "lockstep"
        self._position_fault = self.vehicle.position_fault()  # last one reported
        self._stop = threading.Event()
        self._handlers = {
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "TIMESYNC": self._on_timesync,
            "SET_ATTITUDE_TARGET": self._on_setpoint,
            "SET_ACTUATOR_CONTROL_TARGET": self._on_setpoint,
            "SET_GPS_GLOBAL_ORIGIN": self._on_set_origin,
        }

    # -- lifecycle ------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        return self.step * self.dt_s

    @property
    def address(self) -> tuple[str, int]:
        return self.transport.address

    def start(self) -> None:
        """Compile the physics, then listen: no client waits on a first-tick compile."""
        self.vehicle.plant.warm_up()
        self.transport.open()
        log.info("SITL %s listening on %s:%d", self.personality.name, *self.address)

    def stop(self) -> None:
        """Ask ``run`` to return (thread-safe)."""
        self._stop.set()

    def close(self) -> None:
        self.transport.close()

    def run(self) -> None:
        """Fly until ``duration_s`` of simulated time or ``stop()``."""
        duration = self.config.duration_s
        end_step = math.inf if duration is None else round(duration / self.dt_s)
        wall0 = time.monotonic()
        while not self._stop.is_set():
            if self._emit_due():
                self._at_tick()
            if self.step >= end_step:
                return
            target = min(self._next_event_step(), end_step)
            self.vehicle.advance(self.t_s, (target - self.step) * self.dt_s, self.dt_s, self._gust)
            self.step = target
            self._report_events()
            if self.config.clock == "realtime":
                self._pump_until(wall0 + self.t_s)

    # -- clock ---------------------------------------------------------------------

    def _next_event_step(self) -> int:
        due = min(self._due_step.values())
        if self._delayed:
            due = min(due, self._delayed[0][0])
        return max(due, self.step + 1)

    def _set_due(self, name: str, due_s: float) -> None:
        self._due_s[name] = due_s
        self._due_step[name] = (
            math.inf if math.isinf(due_s) else math.ceil(due_s / self.dt_s - 1e-6)
        )

    def _at_tick(self) -> None:
        self._gust = self.sensors.gust_accel(1.0 / self.params["SR_ATT_HZ"])
        if self.config.clock == "lockstep":
            self._wait_for_answer()
        elif self.config.clock == "fast":
            self._receive()

    def _wait_for_answer(self) -> None:
        self._answered = False
        start = time.monotonic()
        next_heartbeat = start + WAIT_HEARTBEAT_S
        while not self._stop.is_set():
            now = time.monotonic()
            if self._clock_started and now - start >= self.params["LOCKSTEP_WAIT_S"]:
                self.lockstep_timeouts += 1
                return
            if now >= next_heartbeat:
                self.transport.send(self._heartbeat())
                next_heartbeat = now + WAIT_HEARTBEAT_S
            limit = next_heartbeat - now
            if self._clock_started:
                limit = min(limit, start + self.params["LOCKSTEP_WAIT_S"] - now)
            if self.transport.wait_readable(min(limit, STOP_POLL_S)):
                self._receive()
                if self._answered:
                    self._clock_started = True
                    self._receive()
                    return

    def _pump_until(self, wall_s: float) -> None:
        while not self._stop.is_set():
            remaining = wall_s - time.monotonic()
            if remaining <= 0:
                return
            if self.transport.wait_readable(min(remaining, STOP_POLL_S)):
                self._receive()

    # -- outgoing ------------------------------------------------------------------

    def _emit_due(self) -> bool:
        """Send everything due at this step; True if this step is a tick (ATTITUDE sent)."""
        while self._delayed and self._delayed[0][0] <= self.step:
            self.transport.send(heapq.heappop(self._delayed)[2])
        if self._take_due("HEARTBEAT"):
            self.transport.send(self._heartbeat())
        if self._take_due("SYS_STATUS"):
            self.transport.send(self._sys_status())
        summary = self.bad.summary_due(self.t_s)
        if summary:
            self._statustext("warning", summary)
        tick = False
        if self._due_step["ATTITUDE"] <= self.step:  # ground truth of the tick, before it
            self.transport.send(truth_message(self.t_s, self.vehicle))
        for name, stream in SENSOR_STREAMS.items():
            if not self._take_due(name):
                continue
            if name == "LOCAL_POSITION_NED" and self._position_fault is not None:
                continue  # the flight controller has no position estimate
            msg = stream.build(self.t_s, self.vehicle, self.sensors)
            tick = tick or name == "ATTITUDE"
            if stream.vision:
                if self.sensors.vision_dropped():
                    continue
                delay_steps = round(self.params["VIS_LATENCY_MS"] * 1e-3 / self.dt_s)
                if delay_steps > 0:
                    self._delayed_count += 1
                    heapq.heappush(
                        self._delayed, (self.step + delay_steps, self._delayed_count, msg)
                    )
                    continue
            self.transport.send(msg)
        return tick

    def _take_due(self, name: str) -> bool:
        if self._due_step[name] > self.step:
            return False
        rate = self.params[STREAM_PARAMS[name]]
        self._set_due(name, max(self._due_s[name] + 1.0 / rate, self.t_s) if rate > 0 else math.inf)
        return True

    def _reschedule(self, name: str) -> None:
        rate = self.params[STREAM_PARAMS[name]]
        self._set_due(name, self.t_s + 1.0 / rate if rate > 0 else math.inf)

    def _report_events(self) -> None:
        for severity, text in self.vehicle.events:
            log.info("%s", text)
            self._statustext(severity, text)
        self.vehicle.events.clear()

    def _statustext(self, severity: str, text: str) -> None:
        data = text.encode("ascii", "replace")[:50]
        self.transport.send(M.MAVLink_statustext_message(_STATUS_SEVERITY[severity], data))

    def _heartbeat(self):
        v = self.vehicle
        base = (
            M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | v.mode.base_flags
            | (M.MAV_MODE_FLAG_SAFETY_ARMED if v.armed else 0)
        )
        if v.in_failsafe:
            status = M.MAV_STATE_CRITICAL
        else:
            status = M.MAV_STATE_ACTIVE if v.armed else M.MAV_STATE_STANDBY
        return M.MAVLink_heartbeat_message(
            M.MAV_TYPE_QUADROTOR, self.personality.autopilot, base, v.mode.custom_mode, status, 3
        )

    def _sys_status(self):
        return M.MAVLink_sys_status_message(
            _SENSORS_BITS, _SENSORS_BITS, _SENSORS_BITS, 0, 65535, -1, -1,
            **self.bad.sys_status_fields(),
        )  # fmt: skip

    def _autopilot_version(self):
        major, minor, patch = self.personality.firmware_version
        version = (major << 24) | (minor << 16) | (patch << 8) | M.FIRMWARE_VERSION_TYPE_DEV
        return M.MAVLink_autopilot_version_message(
            _CAPABILITIES, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
            0x5153_0000 + self.config.system_id, [0] * 18,
        )  # fmt: skip

    def _param_value(self, name: str):
        return M.MAVLink_param_value_message(
            name.encode(), self.params[name], M.MAV_PARAM_TYPE_REAL32,
            len(self.params), self.params.index(name),
        )  # fmt: skip

    # -- incoming ------------------------------------------------------------------

    def _receive(self) -> None:
        for addr, msgs, new in self.transport.receive():
            if new:
                log.info("client %s:%d connected", *addr)
                self.transport.send(self._heartbeat(), to=addr)
            for msg in msgs:
                self.bad.received += 1
                self._dispatch(addr, msg)

    def _dispatch(self, addr, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            reason = str(getattr(msg, "reason", "bad data"))
            self.bad.record("crc" if "CRC" in reason else "malformed", reason)
            return
        if kind.startswith("UNKNOWN"):
            self.bad.record("unknown", f"unknown message {kind.removeprefix('UNKNOWN_')}")
            return
        handler = self._handlers.get(kind)
        if handler is None:
            return  # a valid message a vehicle does not act on (HEARTBEAT, ...)
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.config.system_id):
            return  # for another vehicle on the link
        handler(addr, msg)

    def _on_setpoint(self, addr, msg) -> None:
        try:
            if msg.get_type() == "SET_ATTITUDE_TARGET":
                sp = from_attitude_target(msg)
            else:
                sp = from_actuator_control_target(msg)
        except BadSetpoint as exc:
            self.bad.record("range", str(exc))
            return
        self.vehicle.take_setpoint(sp, self.personality.setpoint_fault(msg), self.t_s)
        self._report_events()
        self._answered = True

    def _on_set_origin(self, addr, msg) -> None:
        if not (abs(msg.latitude) <= 900_000_000 and abs(msg.longitude) <= 1_800_000_000):
            self.bad.record(
                "range", f"SET_GPS_GLOBAL_ORIGIN lat {msg.latitude} lon {msg.longitude}"
            )
            return
        if self.vehicle.origin is None:  # like the EKF: the first origin stays
            self.vehicle.origin = (msg.latitude, msg.longitude, msg.altitude)
            self._statustext("info", "origin set")
        self._report_position()
        lat, lon, alt = self.vehicle.origin
        self.transport.send(
            M.MAVLink_gps_global_origin_message(lat, lon, alt, round(self.t_s * 1e6))
        )

    def _report_position(self) -> None:
        """A STATUSTEXT whenever the position estimate appears, goes or changes its reason."""
        fault = self.vehicle.position_fault()
        if fault != self._position_fault:
            self._position_fault = fault
            self._statustext("warning" if fault else "info", fault or "position estimate ok")

    def _on_timesync(self, addr, msg) -> None:
        if msg.tc1 == 0:
            ns = round(self.t_s * 1e9)
            self.transport.send(M.MAVLink_timesync_message(ns, msg.ts1), to=addr)

    def _on_param_request_list(self, addr, msg) -> None:
        for name in self.params.names():
            self.transport.send(self._param_value(name), to=addr)

    def _on_param_request_read(self, addr, msg) -> None:
        try:
            if msg.param_index >= 0:
                name = self.params.name_at(msg.param_index)
            else:
                name = self.params.spec(_param_id(msg.param_id)).name
        except ParamError as exc:
            self.bad.record("range", f"PARAM_REQUEST_READ: {exc}")
            return
        self.transport.send(self._param_value(name), to=addr)

    def _on_param_set(self, addr, msg) -> None:
        name = _param_id(msg.param_id)
        try:
            self.params.spec(name)
        except ParamError as exc:
            self.bad.record("range", f"PARAM_SET: {exc}")
            return
        try:
            self._set_param(name, msg.param_value)
        except ParamError as exc:
            self.bad.record("range", f"PARAM_SET {exc}")
            self._statustext("warning", f"PARAM_SET {exc}")
        self.transport.send(self._param_value(name))

    def _set_param(self, name: str, value: float) -> None:
        if name == "SR_ATT_HZ" and self.config.clock == "lockstep" and not value > 0:
            raise ParamError(f"{name} = {value!r}: ATTITUDE is the lockstep tick")
        self.params.set(name, value)
        stream = next((s for s, p in STREAM_PARAMS.items() if p == name), None)
        if stream is not None:
            self._reschedule(stream)
        self._report_position()

    def _on_set_mode(self, addr, msg) -> None:
        result = self._guarded(
            M.MAVLINK_MSG_ID_SET_MODE, lambda: self._set_mode(msg.base_mode, msg.custom_mode)
        )
        self._ack(M.MAVLINK_MSG_ID_SET_MODE, result, msg)

    def _on_command_long(self, addr, msg) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._ack(msg.command, self._command(msg.command, p), msg)

    def _on_command_int(self, addr, msg) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
        self._ack(msg.command, self._command(msg.command, p), msg)

    def _ack(self, command: int, result: int, msg) -> None:
        header = msg.get_header()
        ack = M.MAVLink_command_ack_message(
            command, result, 0, 0, header.srcSystem, header.srcComponent
        )
        self.transport.send(ack)
        if command == M.MAV_CMD_REQUEST_MESSAGE and result == M.MAV_RESULT_ACCEPTED:
            self.transport.send(self._requested)

    # -- commands ------------------------------------------------------------------

    def _command(self, command: int, p: tuple) -> int:
        """Carry out a COMMAND_LONG/INT; return its MAV_RESULT."""
        handler = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            M.MAV_CMD_DO_SET_MODE: lambda p: self._set_mode(
                p[0], self.personality.do_set_mode_custom_mode(p)
            ),
            M.MAV_CMD_NAV_LAND: self._cmd_land,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_message_interval,
            M.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_capabilities,
        }.get(command)
        if handler is None:
            return M.MAV_RESULT_UNSUPPORTED
        return self._guarded(command, lambda: handler(p))

    def _guarded(self, command: int, action) -> int:
        """Run a command; a refusal is a STATUSTEXT and DENIED, never an exception."""
        try:
            return action()
        except Refused as exc:
            self._statustext("warning", str(exc))
            return M.MAV_RESULT_DENIED
        except BadCommand as exc:
            self.bad.record("range", f"command {command}: {exc}")
            return M.MAV_RESULT_DENIED

    def _cmd_arm(self, p) -> int:
        _need_finite(p[:2])
        if p[0] == 1.0:
            self.vehicle.arm(self.t_s)
        elif p[0] == 0.0:
            self.vehicle.disarm(self.t_s, force=p[1] == FORCE_DISARM_MAGIC)
        else:
            raise BadCommand(f"arm param1 = {p[0]:g}: expected 0 or 1")
        return M.MAV_RESULT_ACCEPTED

    def _set_mode(self, base_mode, custom_mode) -> int:
        _need_finite((base_mode, custom_mode))
        if not int(base_mode) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            raise Refused(f"set mode: base_mode {int(base_mode)} lacks CUSTOM_MODE_ENABLED")
        mode = self.personality.mode_by_number(int(custom_mode))
        if mode is None or mode.custom_mode != custom_mode:
            raise Refused(f"set mode: no custom mode {custom_mode:g}")
        self.vehicle.set_mode(mode, self.t_s)
        self._report_events()
        return M.MAV_RESULT_ACCEPTED

    def _cmd_land(self, p) -> int:
        self.vehicle.set_mode(self.personality.mode_for("land"), self.t_s)
        return M.MAV_RESULT_ACCEPTED

    def _cmd_message_interval(self, p) -> int:
        _need_finite(p[:2])
        name = _STREAM_BY_ID.get(int(p[0]))
        if name is None:
            raise Refused(f"message interval: message {p[0]:g} is not a stream")
        param = STREAM_PARAMS[name]
        interval_us = p[1]
        if interval_us == 0:
            rate = self.params.spec(param).default
        elif interval_us < 0:
            rate = 0.0
        else:
            rate = 1e6 / interval_us
        try:
            self._set_param(param, rate)
        except ParamError as exc:
            raise Refused(f"message interval: {exc}") from None
        return M.MAV_RESULT_ACCEPTED

    def _cmd_request_message(self, p) -> int:
        _need_finite(p[:1])
        msg_id = int(p[0])
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._requested = self._autopilot_version()
        elif msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            self._requested = self._heartbeat()
        elif msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            self._requested = self._sys_status()
        elif msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED and self._position_fault:
            raise Refused(f"request message: no position ({self._position_fault})")
        elif _STREAM_BY_ID.get(msg_id) in SENSOR_STREAMS:
            stream = SENSOR_STREAMS[_STREAM_BY_ID[msg_id]]
            self._requested = stream.build(self.t_s, self.vehicle, self.sensors)
        else:
            raise Refused(f"request message: cannot send message {msg_id}")
        return M.MAV_RESULT_ACCEPTED

    def _cmd_capabilities(self, p) -> int:
        self.transport.send(self._autopilot_version())
        return M.MAV_RESULT_ACCEPTED


def _need_finite(values) -> None:
    for v in values:
        if not math.isfinite(v):
            raise BadCommand(f"parameter {v!r} is not finite")


def _param_id(raw) -> str:
    text = raw.decode("ascii", "replace") if isinstance(raw, bytes | bytearray) else str(raw)
    return text.rstrip("\x00")
