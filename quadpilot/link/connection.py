"""The MAVLink link to one vehicle: connect, identify, command, stream, log.

pymavlink connection strings (``udpin:``, ``udpout:``, ``tcp:``, a serial
device ``/dev/ttyUSB0,921600``).  ``open`` waits for the vehicle's heartbeat
from the configured (system, component) id; afterwards only messages from
the vehicle and the vision source are returned by ``poll`` — anything else is
counted (``stats``): undecodable bytes as ``garbage``, other ids as
``foreign``.  Our own HEARTBEAT (an onboard controller) goes out at 1 Hz of
wall time from ``keepalive``.  Commands wait for their COMMAND_ACK with a
bounded timeout; what arrives meanwhile is kept for the next ``poll``.
Every message in and out is written to the ``.tlog`` (pymavlink's format:
big-endian µs timestamp + the packet), readable by ``mavlogdump.py``.
Nothing here opens a socket before ``open``.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import select
import struct
import time

from quadpilot.errors import UserError
from quadpilot.link.profiles import VehicleProfile
from quadpilot.link.wire import mavlink, mavutil

log = logging.getLogger("quadpilot.link")

M = mavlink
HEARTBEAT_PERIOD_S = 1.0
DEFAULT_HEARTBEAT_TIMEOUT_S = 10.0
DEFAULT_COMMAND_TIMEOUT_S = 3.0
DEFAULT_PARAM_TIMEOUT_S = 2.0
PARAM_RETRY_S = 0.5
# EKF origin for vision-only flight: any fixed point works (ArduPilot SITL's home).
ORIGIN_LAT_E7, ORIGIN_LON_E7, ORIGIN_ALT_MM = -353632610, 1491652300, 584000
OWN_ID = (1, M.MAV_COMP_ID_ONBOARD_COMPUTER)
FORCE_DISARM_MAGIC = 21196


def message_id(name: str) -> int:
    """MAVLink message id of a message name ("ATTITUDE" -> 30)."""
    return getattr(M, f"MAVLINK_MSG_ID_{name}")


class LinkError(UserError):
    """The link cannot do what was asked; the message names the URL or command."""


class NoHeartbeat(LinkError):
    pass


class CommandFailed(LinkError):
    pass


@dataclasses.dataclass
class LinkStats:
    """Counters of what came in and went out (mutable runtime state)."""

    received: int = 0  # accepted, from the vehicle or the vision source
    foreign: int = 0  # valid MAVLink from another (system, component)
    garbage: int = 0  # undecodable bytes or bad CRC
    sent: int = 0


@dataclasses.dataclass(frozen=True)
class VehicleStatus:
    """What the vehicle's latest heartbeat says."""

    armed: bool
    custom_mode: int
    system_status: int


class VehicleLink:
    """One vehicle's MAVLink connection: what it heard (status, statustexts, counters)
    and the commands, parameters and streams it asks for; no socket before ``open``."""

    def __init__(
        self,
        url: str,
        profile: VehicleProfile,
        *,
        vehicle_id: tuple[int, int] = (1, 1),
        vision_id: tuple[int, int] | None = None,
        own_id: tuple[int, int] = OWN_ID,
        tlog_path: str | None = None,
        busy_poll: bool = False,
    ):
        self.url = url
        self.busy_poll = busy_poll
        self.profile = profile
        self.vehicle_id = vehicle_id
        self.vision_id = vision_id or vehicle_id
        self.own_id = own_id
        self.tlog_path = tlog_path
        self.stats = LinkStats()
        self.status: VehicleStatus | None = None
        self.heartbeat_wall_s: float | None = None  # time.monotonic() of its last heartbeat
        self.statustexts: list[str] = []
        self._conn = None
        self._tlog = None
        self._pending: collections.deque = collections.deque()
        self._next_heartbeat_s = 0.0
        self._autopilot: int | None = None

    # -- lifecycle --------------------------------------------------------------

    def open(self, heartbeat_timeout_s: float = DEFAULT_HEARTBEAT_TIMEOUT_S) -> None:
        """Connect and wait for the vehicle's heartbeat (``NoHeartbeat`` naming the URL)."""
        try:
            self._conn = mavutil.mavlink_connection(
                self.url, source_system=self.own_id[0], source_component=self.own_id[1],
                dialect="ardupilotmega", autoreconnect=False,
            )  # fmt: skip
        except Exception as exc:  # pymavlink raises anything from ValueError to OSError
            raise LinkError(f"cannot open {self.url}: {exc}") from None
        self._conn.mav.robust_parsing = True
        if self.tlog_path:
            self._tlog = open(self.tlog_path, "wb")  # noqa: SIM115 — closed in close()
        self.keepalive(force=True)
        deadline = time.monotonic() + heartbeat_timeout_s
        while self.status is None:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise NoHeartbeat(
                    f"no heartbeat from system {self.vehicle_id[0]} component "
                    f"{self.vehicle_id[1]} on {self.url} within {heartbeat_timeout_s:g} s"
                )
            self._pending.extend(self._read(min(remaining, HEARTBEAT_PERIOD_S)))
            self.keepalive()
        if self.profile.autopilot is not None and self._autopilot != self.profile.autopilot:
            raise LinkError(
                f"{self.url}: vehicle autopilot {self._autopilot} is not a "
                f"{self.profile.name} vehicle (expected MAV_AUTOPILOT {self.profile.autopilot})"
            )

    def close(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None

    def __enter__(self) -> VehicleLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def autopilot(self) -> int | None:
        """MAV_AUTOPILOT_* of the vehicle's latest heartbeat."""
        return self._autopilot

    @property
    def local_address(self) -> tuple[str, int] | None:
        """Our socket's address (UDP/TCP), e.g. to inject test traffic."""
        port = getattr(self._conn, "port", None)
        if not hasattr(port, "getsockname"):
            return None
        host, number = port.getsockname()[:2]
        return ("127.0.0.1" if host == "0.0.0.0" else host), number

    # -- traffic ----------------------------------------------------------------

    def send(self, msg) -> None:
        self._conn.mav.send(msg)
        self.stats.sent += 1
        self._log_packet(msg.get_msgbuf())

    def keepalive(self, force: bool = False) -> None:
        """Our HEARTBEAT (onboard controller) when 1 s of wall time has passed."""
        now = time.monotonic()
        if force or now >= self._next_heartbeat_s:
            self._next_heartbeat_s = now + HEARTBEAT_PERIOD_S
            self.send(
                M.MAVLink_heartbeat_message(
                    M.MAV_TYPE_ONBOARD_CONTROLLER,
                    M.MAV_AUTOPILOT_INVALID,
                    0,
                    0,
                    M.MAV_STATE_ACTIVE,
                    3,
                )  # fmt: skip
            )

    def poll(self, timeout_s: float) -> list:
        """Accepted messages: those pushed back, else the next datagram's (waiting up
        to ``timeout_s`` for it)."""
        if self._pending:
            out = list(self._pending)
            self._pending.clear()
            return out
        return self._read(timeout_s)

    def push_back(self, msgs) -> None:
        """Return messages to the front of the queue, for the next ``poll``."""
        self._pending.extendleft(reversed(list(msgs)))

    def _read(self, timeout_s: float) -> list:
        """Accepted messages of the first datagram (or stream message) that has any.

        It returns as soon as it has some rather than drain the socket: the
        ATTITUDE that starts a tick is handled without first asking the
        socket once more (an empty non-blocking read costs a few µs on the
        message-in → setpoint-out path); what else waits is the next read's.
        """
        waited = False
        while True:
            msgs = self._receive_some()
            if msgs is None:
                if waited or timeout_s <= 0:
                    return []
                waited = True
                self._wait(timeout_s)
                continue
            out = [m for m in msgs if self._accept(m)]
            if out:
                return out

    def _wait(self, timeout_s: float) -> None:
        """Until data waits or ``timeout_s`` passes: asleep in select, or spinning.

        Waking a sleeping process costs a few hundred µs on a small or
        virtual machine and leaves its caches cold; ``busy_poll`` never
        sleeps, for the lowest message-in → setpoint-out latency at the cost
        of one CPU core (``scripts/bench_loop.py`` measures both).
        """
        conn = self._conn
        if conn.fd is None:
            conn.select(timeout_s)
        elif not self.busy_poll:
            select.select([conn.fd], [], [], timeout_s)
        else:
            deadline = time.perf_counter() + timeout_s
            while not select.select([conn.fd], [], [], 0.0)[0]:
                if time.perf_counter() >= deadline:
                    return

    def _receive_some(self) -> list | None:
        """Messages of one datagram (UDP) or one message (streams); None if nothing waits.

        Over UDP each datagram is parsed on its own: a truncated one is counted
        as garbage and dropped, so it cannot swallow the next datagram.
        """
        conn = self._conn
        if not isinstance(conn, mavutil.mavudp):
            msg = conn.recv_msg()
            return None if msg is None else [msg]
        data = conn.recv()
        if not data:
            return None
        mav = conn.mav
        msgs = mav.parse_buffer(data) or []
        if mav.buf_len():
            self.stats.garbage += 1
            log.warning("dropped a truncated MAVLink datagram (%d bytes)", mav.buf_len())
            mav.buf, mav.buf_index, mav.expected_length = bytearray(), 0, M.HEADER_LEN_V1 + 2
        return msgs

    def _accept(self, msg) -> bool:
        kind = msg.get_type()
        if kind == "BAD_DATA" or kind.startswith("UNKNOWN"):
            self.stats.garbage += 1
            log.warning("dropped undecodable MAVLink data: %s", getattr(msg, "reason", kind))
            return False
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if source != self.vehicle_id and source != self.vision_id:
            self.stats.foreign += 1
            return False
        self.stats.received += 1
        self._log_packet(msg.get_msgbuf())
        if kind == "HEARTBEAT" and source == self.vehicle_id:
            self.heartbeat_wall_s = time.monotonic()
            self._autopilot = msg.autopilot
            self.status = VehicleStatus(
                armed=bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED),
                custom_mode=msg.custom_mode,
                system_status=msg.system_status,
            )
        elif kind == "STATUSTEXT":
            self.statustexts.append(msg.text)
            log.info("vehicle: %s", msg.text)
        return True

    def _log_packet(self, buf) -> None:
        if self._tlog is not None:
            usec = int(time.time() * 1e6) & ~3
            self._tlog.write(struct.pack(">Q", usec) + bytes(buf))

    # -- commands ---------------------------------------------------------------

    def send_command(self, command: int, *params: float, confirmation: int = 0) -> None:
        """COMMAND_LONG to the vehicle, without waiting: its COMMAND_ACK comes in ``poll``."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self.send(M.MAVLink_command_long_message(*self.vehicle_id, command, confirmation, *p))

    def command(self, command: int, *params: float, timeout_s=DEFAULT_COMMAND_TIMEOUT_S):
        """COMMAND_LONG to the vehicle; its COMMAND_ACK, or ``CommandFailed``."""
        self.send_command(command, *params)
        deadline = time.monotonic() + timeout_s
        name = M.enums["MAV_CMD"][command].name if command in M.enums["MAV_CMD"] else command
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise CommandFailed(f"{name}: no COMMAND_ACK from {self.url} in {timeout_s:g} s")
            msgs = self._read(remaining)
            for i, msg in enumerate(msgs):
                if msg.get_type() == "COMMAND_ACK" and msg.command == command:
                    self._pending.extend(msgs[i + 1 :])
                    if msg.result != M.MAV_RESULT_ACCEPTED:
                        result = M.enums["MAV_RESULT"][msg.result].name
                        raise CommandFailed(f"{name} refused by the vehicle: {result}")
                    return msg
                self._pending.append(msg)

    def set_message_rate(self, name: str, rate_hz: float) -> None:
        """SET_MESSAGE_INTERVAL for a message by name; rate 0 turns the stream off."""
        interval_us = 1e6 / rate_hz if rate_hz > 0 else -1
        self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, message_id(name), interval_us)

    def request_message(self, name: str) -> None:
        """REQUEST_MESSAGE: one sample now (e.g. the state before a lockstep clock starts)."""
        self.command(M.MAV_CMD_REQUEST_MESSAGE, message_id(name))

    def arm(self) -> None:
        """Arm; the accepted ACK counts as armed until a later heartbeat says otherwise
        (one sent before the ACK may still be the latest)."""
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        self._set_armed(True)

    def disarm(self, force: bool = False) -> None:
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE_DISARM_MAGIC if force else 0)
        self._set_armed(False)

    def _set_armed(self, armed: bool) -> None:
        if self.status is not None:
            self.status = dataclasses.replace(self.status, armed=armed)

    def enter_setpoint_mode(self) -> None:
        """The profile's mode that flies companion setpoints (SITL OFFBOARD, GUIDED, ...);
        the accepted ACK counts as in it until a later heartbeat says otherwise."""
        self.command(M.MAV_CMD_DO_SET_MODE, *self.profile.setpoint_mode)
        if self.status is not None:
            self.status = dataclasses.replace(
                self.status, custom_mode=self.profile.setpoint_custom_mode
            )

    def land_command(self) -> tuple[int, tuple[float, ...]]:
        """(command, params) of landing: the profile's land mode, or NAV_LAND if it has none."""
        if self.profile.land_mode is None:
            return M.MAV_CMD_NAV_LAND, ()
        return M.MAV_CMD_DO_SET_MODE, tuple(self.profile.land_mode)

    def wait_for(self, name: str, timeout_s: float, request: bool = False):
        """The next message ``name`` (others kept for ``poll``), or ``LinkError``.

        With ``request`` a REQUEST_MESSAGE is sent every PARAM_RETRY_S (a
        refusal just means "not yet", e.g. no position estimate yet).
        """
        deadline = time.monotonic() + timeout_s
        kept = []
        try:
            while True:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise LinkError(f"no {name} from {self.url} within {timeout_s:g} s")
                if request:
                    try:
                        self.command(M.MAV_CMD_REQUEST_MESSAGE, message_id(name),
                                     timeout_s=min(remaining, PARAM_RETRY_S))  # fmt: skip
                    except CommandFailed:
                        pass
                msgs = list(self._pending)
                self._pending.clear()
                msgs += self._read(max(0.0, min(deadline - time.monotonic(), PARAM_RETRY_S)))
                for i, msg in enumerate(msgs):
                    if msg.get_type() == name:
                        kept.extend(msgs[i + 1 :])
                        return msg
                    kept.append(msg)
                self.keepalive()
        finally:
            self._pending.extend(kept)

    def read_param(self, name: str, timeout_s: float = DEFAULT_PARAM_TIMEOUT_S) -> float | None:
        """A parameter's value (PARAM_REQUEST_READ, retried), None if the vehicle has none."""
        deadline = time.monotonic() + timeout_s
        kept = []
        try:
            while time.monotonic() < deadline:
                self.send(M.MAVLink_param_request_read_message(
                    *self.vehicle_id, name.encode(), -1))  # fmt: skip
                retry = min(time.monotonic() + PARAM_RETRY_S, deadline)
                while time.monotonic() < retry:
                    for msg in self._read(retry - time.monotonic()):
                        if msg.get_type() == "PARAM_VALUE" and _param_id(msg) == name:
                            return float(msg.param_value)
                        kept.append(msg)
            return None
        finally:
            self._pending.extend(kept)

    def set_origin(self, timeout_s: float = DEFAULT_COMMAND_TIMEOUT_S) -> None:
        """SET_GPS_GLOBAL_ORIGIN (the EKF's origin without GPS); waits for GPS_GLOBAL_ORIGIN."""
        self.send(M.MAVLink_set_gps_global_origin_message(
            self.vehicle_id[0], ORIGIN_LAT_E7, ORIGIN_LON_E7, ORIGIN_ALT_MM,
            int(time.time() * 1e6)))  # fmt: skip
        self.wait_for("GPS_GLOBAL_ORIGIN", timeout_s)

    def target(self) -> tuple[int, int]:
        return self.vehicle_id


def _param_id(msg) -> str:
    raw = msg.param_id
    text = raw.decode("ascii", "replace") if isinstance(raw, bytes | bytearray) else str(raw)
    return text.rstrip("\x00")
