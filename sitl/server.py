"""The SITL endpoint: simulated clock, telemetry schedule and MAVLink dispatch.

Time is an integer count of physics steps.  The loop jumps from event to
event (a stream falling due, a delayed vision message, the end), integrating
the vehicle in between with its input held; every event is therefore exact
to one physics step.  A *tick* is an ATTITUDE emission: gusts are redrawn at
each tick, and in lockstep the clock stops there.

Clocks:
* realtime — the event at simulated time t is handled at wall time t0 + t;
  packets are read whenever they arrive, and before each physics chunk.
* lockstep — packets are read only at ticks.  After tick k's telemetry
  (ATTITUDE last) is sent the SITL waits for an *answer*: a valid
  SET_ATTITUDE_TARGET or SET_ACTUATOR_CONTROL_TARGET addressed to it,
  received after that ATTITUDE went out.  Then it drains what else is
  already waiting and advances to tick k+1.  Before the first answer ever the
  wait is unbounded (the clock starts with the first setpoint, so arming and
  mode changes happen at t = 0); afterwards it is bounded by LOCKSTEP_WAIT_S
  wall seconds, then the SITL advances anyway and counts a lockstep timeout
  (so a silent client still meets its failsafe).  While ATTITUDE is not
  streamed (ArduPilot streams only what is asked) there is no tick: the clock
  is held until a client asks for ATTITUDE.  A client that answers every tick
  exactly once gets the same numbers on every run for a seed.
* fast — no waiting at all, packets read at ticks (benchmarks).
While the SITL waits, it repeats HEARTBEAT once per wall second, and in lockstep
it sends one at a tick when a wall second has passed without one (a run slower
than real time still beats at 1 Hz of wall time, as a vehicle does); a new
client is greeted with a HEARTBEAT at once, so clients can find a paused vehicle.

The personality's Commander (sitl/commander.py) decides every answer; this
module decodes, routes and sends.  A reboot (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
param1 1, disarmed) rebuilds the vehicle's state where it stands: boot time,
mode, origin, home, stream rates, reboot-only parameters; the flight
controller is silent for REBOOT_SILENT_S (the vision system keeps sending).

Before a message reaches its handler, signing (sitl/signing.py, in the
transport's codecs) and the command-source policy (sitl/authority.py) have
passed it; their refusals are counted by reason in ``bad.refusals``.
"""

from __future__ import annotations

import logging
import math
import threading
import time

import numpy as np

from quadpilot.link.commands import command_name
from quadpilot.link.signing import INVALID_SIGNATURE, SigningKey, refusal_kind
from quadpilot.link.wire import param_id
from quadpilot.model import frames
from quadpilot.model import state as S
from quadpilot.model.airframe import load_airframe
from quadpilot.model.fc_loop import resolve_fc_loop
from quadpilot.model.plant import Plant
from quadpilot.model.trim import hover_trim
from sitl.authority import CommandAuthority, classify
from sitl.badinput import BadInputCounter
from sitl.battery import Battery
from sitl.commander import SEVERITY, BadCommand, need_finite
from sitl.config import SitlConfig
from sitl.hover import HoverLearner
from sitl.navigation import Navigation
from sitl.params import ParamError, ParamStore, decode_value, encode_value
from sitl.personalities import PERSONALITIES
from sitl.schedule import Scheduler
from sitl.sensors import Sensors
from sitl.setpoints import BadSetpoint, from_actuator_control_target, from_attitude_target
from sitl.streams import BY_NAME as STREAMS_BY_NAME
from sitl.telemetry import Telemetry
from sitl.transport import Transport
from sitl.truth import truth_message
from sitl.vehicle import Vehicle
from sitl.wire import mavlink

log = logging.getLogger("sitl")

M = mavlink
WAIT_HEARTBEAT_S = 1.0
STOP_POLL_S = 0.1
REBOOT_SILENT_S = 1.0
STATUSTEXT_CHUNK = 50  # characters per STATUSTEXT; longer texts go in chunks with an id
# COMMAND_LONG parameters that mean "unused / default" when NaN (MAVLink: NaN = not set).
_DEFAULTS = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: (math.nan, 0.0),
    M.MAV_CMD_DO_SET_MODE: (math.nan, math.nan, 0.0),
    M.MAV_CMD_SET_MESSAGE_INTERVAL: (math.nan, math.nan),
    M.MAV_CMD_REQUEST_MESSAGE: (math.nan,),
    M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: (math.nan,),
}


def initial_state(plant: Plant, config: SitlConfig) -> np.ndarray:
    """Model state at start: at rest on the ground, or the exact hover trim."""
    x = hover_trim(plant, "attitude").x.copy() if config.start == "hover" else S.zeros()
    x[S.POS] = config.start_ned_m
    x[S.PSI] = config.start_yaw_rad
    return x


class SitlServer:
    """A simulated MAVLink vehicle.  ``start()`` opens the sockets, ``run()`` flies."""

    def __init__(self, config: SitlConfig):
        self.config = config
        p = self.personality = PERSONALITIES[config.personality]
        airframe = load_airframe(config.airframe_path)
        fc_loop = resolve_fc_loop(config.fc_loop or p.fc_loop, airframe)
        self.plant = Plant.from_airframe(airframe, fc_loop)
        trim = hover_trim(self.plant, "attitude")
        defaults = {s.name: s.default for s in p.params}
        fill = {p.hover_param: trim.u[3]} if math.isnan(defaults[p.hover_param]) else {}
        if "MAV_SYS_ID" in defaults:  # PX4 reports its system id as a parameter
            fill["MAV_SYS_ID"] = config.system_id
        self.params = ParamStore(p.params, {**fill, **config.param_overrides()})
        self._hover_eta = float(np.mean(trim.x[S.ETA]))
        self.sensors = Sensors(self.params, config.seed)
        self.bad = BadInputCounter()
        self.transport = Transport(config.endpoints(), config.system_id, config.signing_key)
        self.authority = CommandAuthority(config.allow_sysids)
        self.dt_s = config.physics_dt_s
        self.step = 0
        self.lockstep_timeouts = 0
        self._heartbeat_wall_s = -math.inf  # when the last HEARTBEAT to everyone went out
        self.refused_param_sets = 0
        streams = [s for s in STREAMS_BY_NAME.values() if s.name in p.stream_rates]
        self.scheduler = Scheduler(streams, self.params, self.dt_s, p.attitude_timing, config.seed)
        self.hover = HoverLearner(p.hover_learning, p.hover_param, p.hover_learn_param)
        self.battery = Battery()
        self._boot(initial_state(self.plant, config), t_s=0.0)
        self._gust: np.ndarray | None = None
        self._answered = False
        self._clock_started = config.clock != "lockstep"
        self._silent_until_s = -1.0
        self._statustext_id = 0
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
            "MANUAL_CONTROL": self._on_manual_control,
            "REQUEST_DATA_STREAM": self._on_request_data_stream,
            "SETUP_SIGNING": self._on_setup_signing,
        }
        if p.ftp_reply is not None:
            self._handlers["FILE_TRANSFER_PROTOCOL"] = self._on_ftp

    def _boot(self, x0, t_s: float) -> None:
        """A fresh flight controller around the model state ``x0`` (start-up and reboot)."""
        p = self.personality
        self.params.reboot()
        self.vehicle = Vehicle(self.plant, p, self.params, x0)
        self.nav = Navigation(p, self.params, self.vehicle)
        self.commander = p.commander(p, self.vehicle, self.params, self.nav)
        self.commander.boot_s = t_s
        self.telemetry = Telemetry(p, self.vehicle, self.sensors, self.nav, self.battery,
                                   self.commander, self.bad, self._hover_eta)  # fmt: skip
        self.telemetry.boot_s = t_s
        self.hover.reset(self.vehicle, self.params)
        for stream in self.scheduler.streams:
            self.params.learn(stream.rate_param, p.stream_rates[stream.name])
        for name, value in self.config.params.items():
            if name.startswith("SR_"):
                self.params.learn(name, value)  # the command line's rates survive a reboot
        self.scheduler.restart(t_s)

    # -- lifecycle ------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        return self.step * self.dt_s

    @property
    def address(self) -> tuple[str, int]:
        """The first link's bound address."""
        return self.transport.address

    def start(self) -> None:
        """Compile the physics and the frame conversions, then listen: no client waits on
        a first-tick compile."""
        log.info("SITL compiling the physics (numba: tens of seconds once, then cached)")
        self.vehicle.plant.warm_up()
        frames.warm_up()
        self.transport.open()
        for line in self.transport.describe():
            log.info("SITL %s link: %s", self.personality.name, line)
        if self.config.signing_key is not None:
            log.info("MAVLink 2 signing on (key from %s)", self.config.signing_key.origin)
        if self.config.allow_sysids:
            log.info("commands also taken from system %s",
                     ", ".join(str(i) for i in self.config.allow_sysids))  # fmt: skip
        host, port = self.address  # the readiness line (``demo`` reads it; --ready-file too)
        log.info("SITL %s listening on %s:%d", self.personality.name, host, port)

    def links(self) -> list[dict]:
        return self.transport.links()

    def stop(self) -> None:
        """Ask ``run`` to return (thread-safe)."""
        self._stop.set()

    def close(self) -> None:
        self.transport.close()
        log.info("%s", self.summary())

    def summary(self) -> str:
        """One line: packets received, dropped as bad, and refused by reason."""
        refused = ", ".join(f"{k.replace('_', ' ')} {n}" for k, n in self.bad.refusals.items())
        signing = "on" if self.transport.signed else "off"
        return (f"SITL {self.personality.name}: {self.bad.received} packets in, "
                f"{self.bad.total} bad; signing {signing}; refused: {refused}")  # fmt: skip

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
            if self._clock_held():
                self._hold_clock()
                continue
            if self.config.clock == "realtime":
                self._receive()  # what arrived before this chunk acts on it
            target = min(self.scheduler.next_step(self.step), end_step)
            chunk_s = (target - self.step) * self.dt_s
            self.vehicle.advance(self.t_s, chunk_s, self.dt_s, self._gust)
            self.step = target
            self._after_chunk(chunk_s)
            if self.config.clock == "realtime":
                self._pump_until(wall0 + self.t_s)

    def _after_chunk(self, chunk_s: float) -> None:
        thrust = self.telemetry.throttle()
        self.hover.update(self.vehicle, self.params, thrust, chunk_s)
        self.battery.update(chunk_s, self.vehicle.armed, thrust)
        self.commander.update(self.t_s)
        self._report_events()

    # -- clock ---------------------------------------------------------------------

    def _at_tick(self) -> None:
        self._gust = self.sensors.gust_accel(1.0 / self.params["SR_ATT_HZ"])
        if self.config.clock == "lockstep" and not self._fc_silent:
            if time.monotonic() - self._heartbeat_wall_s >= WAIT_HEARTBEAT_S:
                self._send_heartbeat()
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
                self._send_heartbeat()
                next_heartbeat = now + WAIT_HEARTBEAT_S
            limit = next_heartbeat - now
            if self._clock_started:
                limit = min(limit, start + self.params["LOCKSTEP_WAIT_S"] - now)
            if self.transport.wait_readable(min(limit, STOP_POLL_S)):
                self._receive()
                if self._fc_silent:
                    return  # rebooted: no ATTITUDE to answer until it is back
                if self._answered:
                    self._clock_started = True
                    self._receive()
                    return

    def _clock_held(self) -> bool:
        """Lockstep without ticks: no ATTITUDE stream.  A rebooting flight controller sends
        none either; its silence runs out in simulated time, unheld."""
        lockstep = self.config.clock == "lockstep"
        return lockstep and self.params["SR_ATT_HZ"] <= 0 and not self._fc_silent

    def _hold_clock(self) -> None:
        """Lockstep without an ATTITUDE stream: wait for packets, heartbeat once per wall second."""
        deadline = time.monotonic() + WAIT_HEARTBEAT_S
        while not self._stop.is_set() and self.params["SR_ATT_HZ"] <= 0:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self._send_heartbeat()
                return
            if self.transport.wait_readable(min(remaining, STOP_POLL_S)):
                self._receive()

    def _pump_until(self, wall_s: float) -> None:
        while not self._stop.is_set():
            remaining = wall_s - time.monotonic()
            if remaining <= 0:
                return
            if self.transport.wait_readable(min(remaining, STOP_POLL_S)):
                self._receive()

    # -- outgoing ------------------------------------------------------------------

    @property
    def _fc_silent(self) -> bool:
        return self.t_s < self._silent_until_s

    def _component(self, stream) -> int:
        vision = self.personality.vision_component
        if stream.source == "vision" and vision is not None:
            return vision
        return self.config.component_id

    def _send(self, msg, to=None, component: int | None = None) -> None:
        comp = self.config.component_id if component is None else component
        if comp == self.config.component_id and self._fc_silent:
            return
        self.transport.send(msg, comp, to)

    def _emit_due(self) -> bool:
        """Send everything due at this step; True if this step is a tick (ATTITUDE sent)."""
        for stream, msg in self.scheduler.pop_delayed(self.step):
            self._send_vision(stream, msg)
        summary = self.bad.summary_due(self.t_s)
        if summary:
            self._statustext("warning", summary)
        tick = False
        realtime = self.config.clock == "realtime"
        for stream, stamp_s in self.scheduler.take_due(self.step, self.t_s, realtime):
            tick = tick or stream.name == "ATTITUDE"
            if stream.name == "ATTITUDE":  # the tick's ground truth, just before it
                self._send(truth_message(self.t_s, self.vehicle))
            if stream.attitude:
                msg = getattr(self.telemetry, "_" + stream.name.lower())(self.t_s, stamp_s)
            else:
                msg = self.telemetry.build(stream.name, self.t_s)
            if msg is None:
                continue
            if stream.sample:
                if self.sensors.vision_dropped():
                    continue
                delay_steps = round(self.params["VIS_LATENCY_MS"] * 1e-3 / self.dt_s)
                if delay_steps > 0:
                    self.scheduler.delay((stream, msg), self.step + delay_steps)
                    continue
                self._send_vision(stream, msg)
                continue
            self._send(msg, component=self._component(stream))
            if stream.name == "HEARTBEAT":
                self._heartbeat_wall_s = time.monotonic()
        return tick

    def _send_vision(self, stream, msg) -> None:
        self.nav.vision_received(self.t_s)
        self._send(msg, component=self._component(stream))

    def _report_events(self) -> None:
        for events in (self.vehicle.events, self.commander.events):
            for severity, text in events:
                log.info("%s", text)
                self._statustext(severity, text)
            events.clear()
        for item in self.commander.outgoing:
            msg = self.telemetry.build(item, self.t_s) if isinstance(item, str) else item
            if msg is not None:
                self._send(msg)
        self.commander.outgoing.clear()

    def _statustext(self, severity: str, text: str) -> None:
        """STATUSTEXT; longer than 50 characters: chunks sharing an id, as MAVLink 2 allows."""
        data = text.encode("ascii", "replace")
        if len(data) <= STATUSTEXT_CHUNK:
            self._send(M.MAVLink_statustext_message(SEVERITY[severity], data))
            return
        self._statustext_id = self._statustext_id % 65535 + 1
        chunks = [data[i : i + STATUSTEXT_CHUNK] for i in range(0, len(data), STATUSTEXT_CHUNK)]
        if len(chunks[-1]) == STATUSTEXT_CHUNK:
            chunks.append(b"")  # a final chunk shorter than 50 ends the text
        for seq, chunk in enumerate(chunks):
            self._send(M.MAVLink_statustext_message(SEVERITY[severity], chunk,
                                                    self._statustext_id, seq))  # fmt: skip

    def _send_heartbeat(self, to=None) -> None:
        self._send(self.telemetry.build("HEARTBEAT", self.t_s), to)
        if to is None:
            self._heartbeat_wall_s = time.monotonic()

    def _autopilot_version(self):
        p = self.personality
        major, minor, patch = p.firmware_version
        version = (major << 24) | (minor << 16) | (patch << 8) | p.version_type
        return M.MAVLink_autopilot_version_message(
            p.capabilities, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
            0x5153_0000 + self.config.system_id, [0] * 18,
        )  # fmt: skip

    def _param_value(self, name: str):
        spec = self.params.spec(name)
        value, param_type = encode_value(spec, self.params.stored(name),
                                         self.personality.param_encoding)  # fmt: skip
        return M.MAVLink_param_value_message(
            name.encode(), value, param_type, len(self.params), self.params.index(name)
        )

    # -- incoming ------------------------------------------------------------------

    def _receive(self) -> None:
        for client, msgs, new in self.transport.receive():
            if new:
                log.info("client %s connected", client.name)
                self._send_heartbeat(to=client)
            for msg in msgs:
                self.bad.received += 1
                self._dispatch(client, msg)

    def _dispatch(self, client, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            reason = str(getattr(msg, "reason", "bad data"))
            if reason == INVALID_SIGNATURE:
                self._refuse_signature(client, bytes(msg.data))
                return
            self.bad.record("crc" if "CRC" in reason else "malformed", reason)
            return
        if kind.startswith("UNKNOWN"):
            self.bad.record("unknown", f"unknown message {kind.removeprefix('UNKNOWN_')}")
            return
        self.authority.heard(msg.get_srcSystem())
        handler = self._handlers.get(kind)
        if handler is None:
            return  # a valid message a vehicle does not act on (HEARTBEAT, ...)
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.config.system_id):
            return  # for another vehicle on the link
        if not self._permitted(client, kind, msg):
            return
        if self._fc_silent and kind != "SET_ATTITUDE_TARGET":
            return  # rebooting: nobody listens (setpoints still answer a lockstep tick)
        handler(client, msg)
        self._report_events()

    def _refuse_signature(self, client, packet: bytes) -> None:
        v2 = len(packet) > 9 and packet[0] == M.PROTOCOL_MARKER_V2
        what = (f"message {packet[7] | packet[8] << 8 | packet[9] << 16} from system "
                f"{packet[5]} component {packet[6]}") if v2 else "a MAVLink 1 packet"  # fmt: skip
        kind = refusal_kind(packet)
        detail = "no signature" if kind == "unsigned" else "wrong signature or replayed"
        self.bad.record(kind, f"{what} on {client.name}: {detail}")

    def _permitted(self, client, kind: str, msg) -> bool:
        """The command-source policy (sitl/authority.py); a refused command is DENIED."""
        name = param_id(msg.param_id) if kind == "PARAM_SET" else None
        sender = msg.get_srcSystem()
        if self.authority.permits(sender, classify(kind, msg, name)):
            return True
        command = kind in ("COMMAND_LONG", "COMMAND_INT")
        what = (f"{kind} {command_name(msg.command)}" if command
                else f"PARAM_SET {name}" if name is not None else kind)  # fmt: skip
        self.bad.record("not_in_control", f"{what} from system {sender}: system "
                        f"{self.authority.controller} is in control")  # fmt: skip
        if command:
            self._ack(msg.command, M.MAV_RESULT_DENIED, msg, client)
        elif kind == "SET_MODE":
            self._ack(self.commander.set_mode_ack_command, M.MAV_RESULT_DENIED, msg, client)
        return False

    def _on_setpoint(self, client, msg) -> None:
        try:
            if msg.get_type() == "SET_ATTITUDE_TARGET":
                sp = from_attitude_target(msg)
            else:
                sp = from_actuator_control_target(msg)
        except BadSetpoint as exc:
            self.bad.record("range", str(exc))
            return
        self._answered = True
        if self._fc_silent:
            return
        self.commander.on_setpoint(self.t_s, sp.interface)
        self.vehicle.take_setpoint(sp, self.personality.setpoint_fault(msg), self.t_s)

    def _on_manual_control(self, client, msg) -> None:
        self.commander.on_manual_control(self.t_s)

    def _on_set_origin(self, client, msg) -> None:
        if not (abs(msg.latitude) <= 900_000_000 and abs(msg.longitude) <= 1_800_000_000):
            self.bad.record(
                "range", f"SET_GPS_GLOBAL_ORIGIN lat {msg.latitude} lon {msg.longitude}"
            )
            return
        was_set = self.vehicle.origin is not None
        if not was_set:  # like the EKF: the first origin stays
            self.vehicle.origin = (msg.latitude, msg.longitude, msg.altitude)
        answer = self.commander.origin_answer(was_set)
        self._report_events()
        if answer:
            self._send(self.telemetry.build("GPS_GLOBAL_ORIGIN", self.t_s))

    def _on_setup_signing(self, client, msg) -> None:
        sender = msg.get_srcSystem()
        secret = bytes(msg.secret_key)
        if not any(secret) and msg.initial_timestamp == 0:
            self.transport.set_signing_key(None)
            log.info("MAVLink 2 signing off (SETUP_SIGNING from system %d)", sender)
            return
        key = SigningKey(secret, f"SETUP_SIGNING from system {sender}")
        self.transport.set_signing_key(key, msg.initial_timestamp)
        log.info("MAVLink 2 signing on (key from %s)", key.origin)

    def _on_ftp(self, client, msg) -> None:
        reply = self.personality.ftp_reply(msg, self.config.system_id, self.config.component_id)
        if reply is not None:
            self._send(reply, to=client)

    def _on_timesync(self, client, msg) -> None:
        if msg.tc1 == 0:
            ns = round((self.t_s - self.telemetry.boot_s) * 1e9)
            self._send(M.MAVLink_timesync_message(ns, msg.ts1), to=client)

    def _on_request_data_stream(self, client, msg) -> None:
        groups = self.commander.data_stream_groups
        if not groups:
            return
        names = [n for g in groups.values() for n in g] if msg.req_stream_id == 0 else (
            groups.get(msg.req_stream_id, ()))  # fmt: skip
        rate = float(msg.req_message_rate) if msg.start_stop else 0.0
        for name in names:
            stream = STREAMS_BY_NAME[name]
            if stream in self.scheduler.streams:
                try:
                    self._set_param(stream.rate_param, rate)
                except ParamError as exc:
                    log.info("REQUEST_DATA_STREAM %s: %s", name, exc)

    def _on_param_request_list(self, client, msg) -> None:
        for name in self.params.names():
            self._send(self._param_value(name), to=client)

    def _on_param_request_read(self, client, msg) -> None:
        try:
            if msg.param_index >= 0:
                name = self.params.name_at(msg.param_index)
            else:
                name = self.params.spec(param_id(msg.param_id)).name
        except ParamError as exc:
            log.info("PARAM_REQUEST_READ: %s", exc)
            return
        self._send(self._param_value(name), to=client)

    def _on_param_set(self, client, msg) -> None:
        """A refused set (unknown name, value out of range) is answered with the unchanged
        value and one STATUSTEXT: a refused request, not a bad packet (counted in
        ``refused_param_sets``); a non-finite value is bad input."""
        name = param_id(msg.param_id)
        try:
            spec = self.params.spec(name)
        except ParamError as exc:
            self.refused_param_sets += 1
            log.info("PARAM_SET: %s", exc)
            return
        if not math.isfinite(msg.param_value):
            self.bad.record("range", f"PARAM_SET {name} = {msg.param_value!r}: not finite")
            return
        encoding = self.personality.param_encoding
        try:
            value = decode_value(spec, msg.param_value, msg.param_type, encoding)
        except ParamError as exc:  # PX4: a type mismatch is ignored without an answer
            self.refused_param_sets += 1
            log.info("PARAM_SET %s", exc)
            return
        try:
            self._set_param(name, value)
        except ParamError as exc:
            self.refused_param_sets += 1
            self._statustext("warning", f"PARAM_SET {exc}")
        self._send(self._param_value(name))
        pending = self.params.pending_reboot()
        if name in pending:
            log.info("%s = %g takes effect after a reboot", name, self.params.stored(name))

    def _set_param(self, name: str, value: float) -> None:
        if (name == "SR_ATT_HZ" and self.config.clock == "lockstep" and not value > 0
                and self.params[name] > 0):  # fmt: skip
            raise ParamError(f"{name} = {value!r}: ATTITUDE is the lockstep tick")
        was_off = self.params[name] <= 0
        self.params.set(name, value)
        stream = next((s for s in self.scheduler.streams if s.rate_param == name), None)
        if stream is None:
            return
        first_tick = name == "SR_ATT_HZ" and was_off and not self._clock_started
        if first_tick and self.config.clock == "lockstep":
            self.scheduler.due_now(stream, self.t_s)  # the first tick, before any time passes
        else:
            self.scheduler.reschedule(stream, self.t_s)

    def _on_set_mode(self, client, msg) -> None:
        result = self._guarded(
            M.MAVLINK_MSG_ID_SET_MODE,
            lambda: self._set_mode(msg.base_mode, msg.custom_mode, msg.get_srcComponent()),
        )
        self._report_events()
        self._ack(self.commander.set_mode_ack_command, result, msg, client)

    def _on_command_long(self, client, msg) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._answer_command(client, msg, p)

    def _on_command_int(self, client, msg) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
        self._answer_command(client, msg, p)

    def _answer_command(self, client, msg, p: tuple) -> None:
        defaults = _DEFAULTS.get(msg.command, ())
        p = tuple(defaults[i] if i < len(defaults) and math.isnan(v) and not math.isnan(
            defaults[i]) else v for i, v in enumerate(p))  # fmt: skip
        followup = []
        result = self._command(msg.command, p, msg.get_srcComponent(), followup)
        self._report_events()  # the reason of a refusal before its ACK
        count = self.commander.mode_ack_count if msg.command == M.MAV_CMD_DO_SET_MODE else 1
        for _ in range(count):
            self._ack(msg.command, result, msg, client)
        for item in followup:
            self._send(item, to=client)
        if msg.command == M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN and result == M.MAV_RESULT_ACCEPTED:
            self._reboot()

    def _ack(self, command: int, result: int, msg, client) -> None:
        header = msg.get_header()
        ack = M.MAVLink_command_ack_message(
            command, result, 0, 0, header.srcSystem, header.srcComponent
        )
        self._send(ack, to=client)

    # -- commands ------------------------------------------------------------------

    def _command(self, command: int, p: tuple, source_component: int, followup: list) -> int:
        """Carry out a COMMAND_LONG/INT; return its MAV_RESULT (messages to send after the
        ACK go to ``followup``)."""
        handler = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            M.MAV_CMD_DO_SET_MODE: lambda p: self._set_mode(
                p[0], self.personality.do_set_mode_custom_mode(p), source_component
            ),
            M.MAV_CMD_NAV_LAND: lambda p: self.commander.land(self.t_s),
            M.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_message_interval,
            M.MAV_CMD_REQUEST_MESSAGE: lambda p: self._cmd_request_message(p, followup),
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda p: self._cmd_capabilities(followup),
            M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: self._cmd_reboot,
        }.get(command)
        if handler is None:
            return M.MAV_RESULT_UNSUPPORTED
        return self._guarded(command, lambda: handler(p))

    def _guarded(self, command: int, action) -> int:
        """Run a command; a bad parameter is counted and DENIED, never an exception."""
        try:
            return action()
        except BadCommand as exc:
            self.bad.record("range", f"command {command}: {exc}")
            return M.MAV_RESULT_DENIED

    def _cmd_arm(self, p) -> int:
        need_finite(p[:2])
        force = self.commander.force_value(p[1])
        if p[0] == 1.0:
            return self.commander.arm(self.t_s, force)
        if p[0] == 0.0:
            return self.commander.disarm(self.t_s, force)
        raise BadCommand(f"arm param1 = {p[0]:g}: expected 0 or 1")

    def _cmd_takeoff(self, p) -> int:
        need_finite(p[6:7])
        return self.commander.takeoff(self.t_s, p[6])

    def _set_mode(self, base_mode, custom_mode, source_component: int) -> int:
        need_finite((base_mode, custom_mode))
        if not int(base_mode) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self._statustext("warning", f"set mode: base_mode {int(base_mode)} lacks CUSTOM_MODE")
            return self.commander.refused
        mode = self.personality.mode_by_number(int(custom_mode))
        if mode is None or mode.custom_mode != custom_mode:
            return self.commander.unknown_mode(int(custom_mode))
        return self.commander.set_mode(mode, self.t_s, source_component)

    def _fc_stream(self, msg_id: int):
        """The flight controller's stream of a message id (vision streams count only when
        vision is sent as the flight controller)."""
        vision_apart = self.personality.vision_component is not None
        return next(
            (s for s in self.scheduler.streams
             if s.msg_id == msg_id and not (vision_apart and s.source == "vision")),
            None,
        )  # fmt: skip

    def _cmd_message_interval(self, p) -> int:
        need_finite(p[:2])
        stream = self._fc_stream(int(p[0]))
        refusal = self.commander.interval_refusal(stream, int(p[0]))
        if refusal is not None:
            return refusal
        interval_us = p[1]
        if interval_us == 0:
            rate = self.personality.stream_rates[stream.name]
        elif interval_us < 0:
            rate = 0.0
        else:
            rate = 1e6 / interval_us
        try:
            self._set_param(stream.rate_param, rate)
        except ParamError as exc:
            self._statustext("warning", f"message interval: {exc}")
            return M.MAV_RESULT_DENIED
        return M.MAV_RESULT_ACCEPTED

    def _cmd_request_message(self, p, followup: list) -> int:
        need_finite(p[:1])
        msg_id = int(p[0])
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            followup.append(self._autopilot_version())
            return M.MAV_RESULT_ACCEPTED
        stream = self._fc_stream(msg_id)
        fresh = stream is not None and self.scheduler.fresh(stream, self.t_s)
        msg = None if stream is None else self.telemetry.build(stream.name, self.t_s)
        refusal = self.commander.request_refusal(stream, msg_id, fresh and msg is not None)
        if refusal is not None:
            return refusal
        if msg is not None:
            followup.append(msg)
        return M.MAV_RESULT_ACCEPTED

    def _cmd_capabilities(self, followup: list) -> int:
        followup.append(self._autopilot_version())
        return M.MAV_RESULT_ACCEPTED

    def _cmd_reboot(self, p) -> int:
        refusal = self.commander.reboot_refusal(p[0])
        return M.MAV_RESULT_ACCEPTED if refusal is None else refusal

    def _reboot(self) -> None:
        """In lockstep the silent second runs without waits: nothing to answer."""
        log.info("rebooting the flight controller")
        self._boot(self.vehicle.x, self.t_s)
        self._silent_until_s = self.t_s + REBOOT_SILENT_S
