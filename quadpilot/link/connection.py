"""The MAVLink link to one vehicle: connect, identify, command, parameters, stream, log.

pymavlink connection strings (``udpin:``, ``udpout:``, ``tcp:``, a serial
device ``/dev/ttyUSB0,921600``).  ``open`` waits for the vehicle's heartbeat
from the configured (system, component) id; afterwards ``poll`` returns only
messages from the vehicle and vision messages from the vision source
(``link.vision_source``).  Everything else is counted in ``stats`` and, if it
says something, named in a rate-limited warning (``link.throttle``).

Protocols, each as MAVLink specifies it:

* commands (``link.commands``): resent with ``confirmation`` incremented,
  ACKs matched by command and by us as their target, IN_PROGRESS waited
  out, stale and duplicate ACKs never taken for a later command; a refusal
  of something ``optional`` is a warning naming what will be missing.
  Unrelated COMMAND_LONGs the vehicle sends us are answered UNSUPPORTED.
* parameters (``link.params``): values decoded and encoded by
  ``param_type`` in the vehicle's encoding (byte-wise or C cast), learnt
  from AUTOPILOT_VERSION or, failing that, its autopilot type; ``set_param``
  waits for the echoed PARAM_VALUE.
* signing (``link.signing``): with a key, every packet out is signed and
  every unsigned or wrongly signed packet in is refused and counted.

Our own HEARTBEAT (an onboard controller) goes out at 1 Hz of wall time from
``keepalive``; the vehicle's is timed (``heartbeat_age_s``), so a silent
vehicle is noticed.  The socket's receive buffer is enlarged
(``RECEIVE_BUFFER_BYTES``) so a pause of seconds does not drop ACKs queued
behind the streams.  Every message in and out is written to the ``.tlog``
(pymavlink's format: big-endian µs timestamp + the packet, readable by
``mavlogdump.py``), stamped by ``tlog_clock`` (wall clock unless the caller
supplies the vehicle's).  Nothing here opens a socket before ``open``.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import logging
import math
import select
import socket
import struct
import time
from collections.abc import Callable

from quadpilot.errors import UserError
from quadpilot.link import params
from quadpilot.link.commands import (
    DOUBLE_ACKED_BY_AUTOPILOT,
    AckHistory,
    CommandTransaction,
    RetryPolicy,
    ack_is_for,
    command_name,
    result_name,
)
from quadpilot.link.decode import decode_packet
from quadpilot.link.params import ParamEncoding, ParamEncodingError, ParamValue
from quadpilot.link.profiles import VehicleProfile
from quadpilot.link.signing import INVALID_SIGNATURE, SigningKey, check_signature, refusal_kind
from quadpilot.link.throttle import WarningThrottle
from quadpilot.link.vision_source import (
    FLIGHT_CONTROLLER,
    TAKEN,
    VISION_MESSAGES,
    VisionSource,
    VisionSourceError,
)
from quadpilot.link.wire import FORCE_DISARM_MAGIC, mavlink, mavutil, param_id
from quadpilot.model import frames

log = logging.getLogger("quadpilot.link")

M = mavlink
HEARTBEAT_PERIOD_S = 1.0
# A vehicle whose heartbeat is this old is lost: four or five missed 1 Hz
# heartbeats (mavlink-devguide services/heartbeat.md).
HEARTBEAT_LOSS_S = 5.0
DEFAULT_HEARTBEAT_TIMEOUT_S = 10.0
DEFAULT_COMMAND_TIMEOUT_S = 3.0
DEFAULT_PARAM_TIMEOUT_S = 2.0
PARAM_RETRY_S = 0.5
CAPABILITIES_TIMEOUT_S = 1.5
# Asking 2 MiB (Linux grants twice that, for its bookkeeping) holds ≈ 5000
# small datagrams: ≈ 12 s of PX4's ≈ 400 messages/s; the default 208 KiB
# holds 256, 0.6 s (scripts/bench_link_buffer.py).  The kernel caps it at
# net.core.rmem_max.
RECEIVE_BUFFER_BYTES = 2 << 20
DRAIN_MAX_READS = 10_000
# EKF origin for vision-only flight: any fixed point works (ArduPilot SITL's home).
ORIGIN_LAT_E7, ORIGIN_LON_E7, ORIGIN_ALT_MM = -353632610, 1491652300, 584000
OWN_ID = (1, M.MAV_COMP_ID_ONBOARD_COMPUTER)
_TLOG_STAMP = struct.Struct(">Q")  # a .tlog record: big-endian µs, then the packet


def message_id(name: str) -> int:
    """MAVLink message id of a message name ("ATTITUDE" -> 30)."""
    return getattr(M, f"MAVLINK_MSG_ID_{name}")


class LinkError(UserError):
    """The link cannot do what was asked; the message names the URL or command."""


class NoHeartbeat(LinkError):
    pass


class CommandFailed(LinkError):
    pass


class CommandRefused(CommandFailed):
    """The vehicle answered with a result other than ACCEPTED (``ack`` holds it)."""

    def __init__(self, text: str, ack):
        super().__init__(text)
        self.ack = ack


class CommandTimeout(CommandFailed):
    """No final COMMAND_ACK after every resend."""


class ParamRefused(LinkError):
    """PARAM_SET answered with a PARAM_VALUE that kept another value."""


@dataclasses.dataclass
class LinkStats:
    """Counters of what came in and went out (mutable runtime state)."""

    received: int = 0  # accepted, from the vehicle or the vision source
    foreign: int = 0  # valid MAVLink from another (system, component)
    garbage: int = 0  # undecodable bytes or bad CRC
    sent: int = 0
    unknown: int = 0  # well-framed messages outside our dialect (PX4 sends ids 8, 411)
    unsigned: int = 0  # signing on: unsigned packets refused
    bad_signature: int = 0  # signing on: wrong key, or a replayed timestamp
    vision_from_fc: int = 0  # vision-type messages from the FC: its estimate, not vision
    vision_other_source: int = 0  # of ``foreign``: vision from a sender not the vision source
    acks_not_ours: int = 0  # COMMAND_ACKs addressed to another system or component
    stale_acks: int = 0  # COMMAND_ACKs no command of ours waited for (duplicates, late)
    resends: int = 0  # COMMAND_LONGs sent again for want of an ACK
    commands_in: int = 0  # COMMAND_LONG/INT the vehicle sent us (answered UNSUPPORTED)
    optional_refused: int = 0  # optional requests the vehicle refused or left unanswered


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
        signing_key: SigningKey | None = None,
        tlog_clock: Callable[[], float] = time.time,
        retry: RetryPolicy = RetryPolicy(),  # noqa: B008 — frozen
        receive_buffer_bytes: int = RECEIVE_BUFFER_BYTES,
    ):
        """``vision_id`` None: vision from any component of the vehicle's system but the
        FC's (the first to send); ``tlog_clock`` gives seconds since the epoch."""
        self.url = url
        self.busy_poll = busy_poll
        self.profile = profile
        self.vehicle_id = tuple(vehicle_id)
        self._vision_config = vision_id
        self._vision: VisionSource | None = None  # made by open(), which checks it
        self._fc_estimates_seen: set[str] = set()
        self.own_id = tuple(own_id)
        self.tlog_path = tlog_path
        self.tlog_clock = tlog_clock
        self.retry = retry
        self.receive_buffer_bytes = receive_buffer_bytes
        self._signing_key = signing_key
        self.stats = LinkStats()
        self.status: VehicleStatus | None = None
        self.vision_ignored_from: tuple[int, int] | None = None  # the last ignored source
        self.heartbeat_wall_s: float | None = None  # time.monotonic() of its last heartbeat
        self.statustexts: list[str] = []
        self.capabilities: int | None = None  # AUTOPILOT_VERSION.capabilities, once seen
        self._conn = None
        self._tlog = None
        self._pending: collections.deque = collections.deque()
        self._next_heartbeat_s = 0.0
        self._autopilot: int | None = None
        self._acks = AckHistory()
        self._open_command: CommandTransaction | None = None  # ``command`` waiting
        self._background: dict[int, CommandTransaction] = {}  # ``begin_command``s, by command
        self._polled_commands: set[int] = set()  # ``send_command``s: their ACKs go to poll
        self._param_encoding: ParamEncoding | None = None
        self._param_types: dict[str, int] = {}
        self._warn = WarningThrottle(log)
        frames.warm_up()  # the setpoint and velocity conversions, before any packet

    def __repr__(self) -> str:
        signed = "signed" if self._signing_key else "unsigned"
        return f"VehicleLink({self.url!r}, {self.profile.name}, {signed})"

    # -- lifecycle --------------------------------------------------------------

    def open(self, heartbeat_timeout_s: float = DEFAULT_HEARTBEAT_TIMEOUT_S) -> None:
        """Connect and wait for the vehicle's heartbeat (``NoHeartbeat`` naming the URL)."""
        try:
            self._vision = VisionSource(self.vehicle_id, self._vision_config)
        except VisionSourceError as exc:
            raise LinkError(str(exc)) from None
        try:
            self._conn = mavutil.mavlink_connection(
                self.url, source_system=self.own_id[0], source_component=self.own_id[1],
                dialect="ardupilotmega", autoreconnect=False,
            )  # fmt: skip
        except Exception as exc:  # pymavlink raises anything from ValueError to OSError
            raise LinkError(f"cannot open {self.url}: {exc}") from None
        self._conn.mav.robust_parsing = True
        self._enlarge_receive_buffer()
        if self._signing_key is not None:
            # No allow_unsigned_callback: pymavlink refuses every unsigned packet.
            self._conn.setup_signing(self._signing_key.secret, sign_outgoing=True)
            mav = self._conn.mav  # checked in the C library's order (link.signing)
            mav.check_signature = functools.partial(check_signature, mav.signing)
            log.info("MAVLink 2 signing on (key from %s)", self._signing_key.origin)
        if self.tlog_path:
            self._tlog = open(self.tlog_path, "wb")  # noqa: SIM115 — closed in close()
        self.keepalive(force=True)
        deadline = time.monotonic() + heartbeat_timeout_s
        while self.status is None:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                refused = self.stats.unsigned + self.stats.bad_signature
                hint = " (signing refused its packets: does it have our key?)" if refused else ""
                raise NoHeartbeat(
                    f"no heartbeat from system {self.vehicle_id[0]} component "
                    f"{self.vehicle_id[1]} on {self.url} within {heartbeat_timeout_s:g} s{hint}"
                )
            self._pending.extend(self._read(min(remaining, HEARTBEAT_PERIOD_S)))
            self.keepalive()
        if self.profile.autopilot is not None and self._autopilot != self.profile.autopilot:
            raise LinkError(
                f"{self.url}: vehicle autopilot {self._autopilot} is not a "
                f"{self.profile.name} vehicle (expected MAV_AUTOPILOT {self.profile.autopilot})"
            )
        self._acks.double_acked |= DOUBLE_ACKED_BY_AUTOPILOT.get(self._autopilot, frozenset())

    def _enlarge_receive_buffer(self) -> None:
        port = getattr(self._conn, "port", None)
        if not isinstance(port, socket.socket):
            return  # serial: the tty driver's buffer
        port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, self.receive_buffer_bytes)
        granted = port.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) // 2  # Linux doubles it
        if granted < self.receive_buffer_bytes:
            log.warning(
                "receive buffer %d bytes, asked %d (raise net.core.rmem_max): a pause in "
                "reading may drop COMMAND_ACKs", granted, self.receive_buffer_bytes,
            )  # fmt: skip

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
    def vision_id(self) -> tuple[int, int] | None:
        """The vision source: configured, or the first sender taken (None before it)."""
        return self._vision_config if self._vision is None else self._vision.locked

    @property
    def heartbeat_age_s(self) -> float:
        """Wall seconds since the vehicle's last heartbeat was read (inf before the first).

        Heartbeats are seen only while the link is read (``poll``, a command):
        a caller that keeps polling and sees this pass ``HEARTBEAT_LOSS_S`` has
        lost the vehicle.
        """
        if self.heartbeat_wall_s is None:
            return math.inf
        return time.monotonic() - self.heartbeat_wall_s

    @property
    def local_address(self) -> tuple[str, int] | None:
        """Our socket's address (UDP/TCP), e.g. to inject test traffic."""
        port = getattr(self._conn, "port", None)
        if not hasattr(port, "getsockname"):
            return None
        host, number = port.getsockname()[:2]
        return ("127.0.0.1" if host == "0.0.0.0" else host), number

    @staticmethod
    def received_s(msg) -> float:
        """When the link read ``msg`` (time.monotonic), e.g. to skip what queued before."""
        return msg._quadpilot_received_s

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
        to ``timeout_s`` for it).  Resends ``begin_command``s that are due."""
        if self._pending:
            out = list(self._pending)
            self._pending.clear()
        else:
            out = self._read(timeout_s)
        if self._background:
            self._service_background(time.monotonic())
        return out

    def push_back(self, msgs) -> None:
        """Return messages to the front of the queue, for the next ``poll``."""
        self._pending.extendleft(reversed(list(msgs)))

    def _drain(self) -> None:
        """Read what already waits in the socket into the queue, without waiting."""
        for _ in range(DRAIN_MAX_READS):
            msgs = self._read(0.0)
            if not msgs:
                return
            self._pending.extend(msgs)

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
            now = time.monotonic()
            out = [m for m in msgs if self._accept(m, now)]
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
        msg = decode_packet(mav, data)  # one plain packet, the usual datagram
        if msg is not None:
            return [msg]
        msgs = mav.parse_buffer(data) or []
        if mav.buf_len():
            self.stats.garbage += 1
            self._warn.warn("truncated", "dropped a truncated MAVLink datagram (%d bytes)",
                            mav.buf_len())  # fmt: skip
            mav.buf, mav.buf_index, mav.expected_length = bytearray(), 0, M.HEADER_LEN_V1 + 2
        return msgs

    # -- what is accepted ---------------------------------------------------------

    def _accept(self, msg, now_s: float) -> bool:
        """Count, act on and decide one incoming message (True: the caller's)."""
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self._reject_bad_data(msg)
            return False
        if kind.startswith("UNKNOWN"):
            self.stats.unknown += 1
            return False
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind in VISION_MESSAGES:
            if not self._vision_taken(kind, source):
                return False
        elif source != self.vehicle_id:
            self.stats.foreign += 1
            return False
        elif not self._from_vehicle(kind, msg, now_s):
            return False
        self.stats.received += 1
        msg._quadpilot_received_s = now_s
        self._log_packet(msg.get_msgbuf())
        return True

    def _reject_bad_data(self, msg) -> None:
        reason = getattr(msg, "reason", "")
        if reason != INVALID_SIGNATURE:
            self.stats.garbage += 1
            self._warn.warn("garbage", "dropped undecodable MAVLink data: %s", reason)
            return
        data = bytes(msg.data)
        sender = f"{data[5]},{data[6]}" if len(data) > 6 and data[0] == M.PROTOCOL_MARKER_V2 \
            else "?"  # fmt: skip
        if refusal_kind(data) == "bad_signature":
            self.stats.bad_signature += 1
            self._warn.warn("bad_signature", "refused a packet from %s with a wrong signature "
                            "(another key, or a replayed timestamp)", sender)  # fmt: skip
        else:
            self.stats.unsigned += 1
            self._warn.warn("unsigned", "refused an unsigned packet from %s: signing is on",
                            sender)  # fmt: skip

    def _vision_taken(self, kind: str, source: tuple[int, int]) -> bool:
        verdict = self._vision.classify(source)
        if verdict == TAKEN:
            return True
        ids = f"{source[0]},{source[1]}"
        if verdict == FLIGHT_CONTROLLER:  # normal (PX4 streams its ODOMETRY): said once
            self.stats.vision_from_fc += 1
            if kind not in self._fc_estimates_seen:
                self._fc_estimates_seen.add(kind)
                log.info("%s from the flight controller (%s) is its own estimate, not vision: "
                         "ignored (counted in vision_from_fc)", kind, ids)  # fmt: skip
        else:
            self.stats.foreign += 1
            self.stats.vision_other_source += 1
            self.vision_ignored_from = source
            taken = self._vision.locked
            now_from = f"from {taken[0]},{taken[1]}" if taken else \
                f"only from system {self.vehicle_id[0]}"  # fmt: skip
            self._warn.warn(
                f"vision:{ids}", "%s from %s ignored: vision is taken %s; pass --vision-id %s "
                "to take it from there", kind, ids, now_from, ids,
            )  # fmt: skip
        return False

    def _from_vehicle(self, kind: str, msg, now_s: float) -> bool:
        """Act on the vehicle's own messages; False for those consumed here."""
        if kind == "HEARTBEAT":
            self.heartbeat_wall_s = now_s
            self._autopilot = msg.autopilot
            self.status = VehicleStatus(
                armed=bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED),
                custom_mode=msg.custom_mode,
                system_status=msg.system_status,
            )
        elif kind == "STATUSTEXT":
            self.statustexts.append(msg.text)
            log.info("vehicle: %s", msg.text)
        elif kind == "AUTOPILOT_VERSION":
            self.capabilities = msg.capabilities
        elif kind == "COMMAND_ACK":
            return self._ack_taken(msg, now_s)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._command_to_us(msg)
            return False
        return True

    def _ack_taken(self, ack, now_s: float) -> bool:
        """An ACK goes to the open command it answers; others are counted and dropped."""
        if not ack_is_for(ack, self.own_id):
            self.stats.acks_not_ours += 1
            return False
        tx = self._open_command
        if tx is not None and ack.command == tx.command:
            return True
        background = self._background.get(ack.command)
        if background is not None:
            if not background.on_ack(ack, now_s):
                self.stats.stale_acks += 1
            elif background.done:
                self._finish_background(background, now_s)
            return False
        if ack.command in self._polled_commands:
            if ack.result != M.MAV_RESULT_IN_PROGRESS:
                self._polled_commands.discard(ack.command)
            return True
        self.stats.stale_acks += 1
        line = self._acks.on_stale(ack, now_s)
        if line:
            log.warning("%s", line)
        return False

    def _command_to_us(self, msg) -> None:
        """A command from the vehicle (PX4's gimbal manager 1000/1001 while landing).

        Addressed to us exactly, it gets MAV_RESULT_UNSUPPORTED so the sender
        stops resending; broadcast, it is ignored (the command protocol).
        """
        self.stats.commands_in += 1
        name = command_name(msg.command)
        if (msg.target_system, msg.target_component) == self.own_id:
            self.send(M.MAVLink_command_ack_message(
                msg.command, M.MAV_RESULT_UNSUPPORTED, 0, 0,
                msg.get_srcSystem(), msg.get_srcComponent()))  # fmt: skip
            self._warn.warn(f"cmd_in:{msg.command}", "vehicle sent us %s: answered UNSUPPORTED",
                            name)  # fmt: skip

    def _log_packet(self, buf) -> None:
        if self._tlog is not None:
            usec = int(self.tlog_clock() * 1e6) & ~3
            self._tlog.write(_TLOG_STAMP.pack(usec))
            self._tlog.write(buf)

    # -- commands ---------------------------------------------------------------

    def send_command(self, command: int, *params: float, confirmation: int = 0) -> None:
        """COMMAND_LONG to the vehicle, without waiting: its ACKs addressed to us come in
        ``poll`` until a final one (the caller resends).  ``begin_command`` does the
        protocol's resends for the caller."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self._polled_commands.add(command)
        self.send(M.MAVLink_command_long_message(*self.vehicle_id, command, confirmation, *p))

    def command(self, command: int, *params: float, timeout_s: float = DEFAULT_COMMAND_TIMEOUT_S,
                optional: bool = False, missing: str | None = None):  # fmt: skip
        """COMMAND_LONG to the vehicle, resent until its final COMMAND_ACK; the ACK.

        A refusal raises ``CommandRefused``, no answer ``CommandTimeout`` —
        unless ``optional``: then a warning says what will be missing
        (``missing``, default the command's effect) and the refusing ACK, or
        None, is returned.
        """
        tx = self._exchange(command, params, timeout_s)
        ack = tx.answer
        if ack is not None and ack.result == M.MAV_RESULT_ACCEPTED:
            return ack
        name = command_name(command)
        if ack is None:
            what = (f"{name}: still IN_PROGRESS, no final COMMAND_ACK" if tx.in_progress else
                    f"{name}: no COMMAND_ACK") + f" from {self.url} in {timeout_s:g} s"  # fmt: skip
        else:
            what = f"{name} refused by the vehicle: {result_name(ack.result)}"
        if not optional:
            if ack is None:
                raise CommandTimeout(what)
            raise CommandRefused(what, ack)
        self.stats.optional_refused += 1
        log.warning("%s; continuing without %s", what, missing or f"what {name} would do")
        return ack

    def _exchange(self, command: int, params, timeout_s: float) -> CommandTransaction:
        """One transaction of the command protocol, run to its answer or its end."""
        self._drain()  # ACKs already waiting predate this command: stale, not its answer
        now = time.monotonic()
        tx = CommandTransaction(command, params, self.vehicle_id, now, now + timeout_s,
                                self.retry, command in self._acks.double_acked)  # fmt: skip
        self._open_command = tx
        try:
            self.send(tx.message(now))
            while not tx.done:
                # Past a wait, one more read of what already waits: a decision (resend,
                # settle, give up) is taken only when nothing that came in time is unread.
                msgs = self._read(tx.wait_s(time.monotonic()))
                for msg in msgs:
                    if msg.get_type() != "COMMAND_ACK":  # _accept passes only this command's
                        self._pending.append(msg)
                    elif not tx.on_ack(msg, time.monotonic()):
                        self.stats.stale_acks += 1
                self.keepalive()
                now = time.monotonic()
                if msgs or tx.done or tx.wait_s(now) > 0:
                    continue
                if tx.on_timeout(now) != "resend":
                    break
                self.stats.resends += 1
                log.info("%s: no COMMAND_ACK yet, sending again (confirmation %d)",
                         tx.name, tx.sends)  # fmt: skip
                self.send(tx.message(now))
        finally:
            self._open_command = None
        if tx.answer is not None:
            self._acks.record(tx, time.monotonic())
        return tx

    def begin_command(
        self, command: int, *params: float, timeout_s: float = DEFAULT_COMMAND_TIMEOUT_S
    ) -> CommandTransaction:
        """Start a command without waiting, for a caller that must keep ticking (landing).

        ``poll`` resends it as the protocol says and takes its ACKs (they do
        not reach the caller): the returned transaction is ``done`` with its
        ``answer`` (check ``answer.result``), or ``expired``.  A second
        ``begin_command`` of the same command replaces the first.
        """
        now = time.monotonic()
        tx = CommandTransaction(command, params, self.vehicle_id, now, now + timeout_s,
                                self.retry, command in self._acks.double_acked)  # fmt: skip
        self._background[command] = tx
        self.send(tx.message(now))
        return tx

    def _service_background(self, now_s: float) -> None:
        for tx in list(self._background.values()):
            if tx.done:
                self._finish_background(tx, now_s)
            elif tx.wait_s(now_s) <= 0:
                if tx.on_timeout(now_s) == "resend":
                    self.stats.resends += 1
                    log.info("%s: no COMMAND_ACK yet, sending again (confirmation %d)",
                             tx.name, tx.sends)  # fmt: skip
                    self.send(tx.message(now_s))
                else:
                    self._finish_background(tx, now_s)

    def _finish_background(self, tx: CommandTransaction, now_s: float) -> None:
        if self._background.get(tx.command) is tx:
            del self._background[tx.command]
        if tx.answer is not None:
            self._acks.record(tx, now_s)
            if tx.answer.result != M.MAV_RESULT_ACCEPTED:
                log.warning("%s refused by the vehicle: %s", tx.name, result_name(tx.answer.result))
        else:
            log.warning("%s: no COMMAND_ACK from %s after %d sends", tx.name, self.url, tx.sends)

    def last_ack(self, command: int):
        """The latest COMMAND_ACK of ``command`` addressed to us, including a late second one."""
        return self._acks.latest.get(command)

    def set_message_rate(self, name: str, rate_hz: float, optional: bool = False) -> bool:
        """SET_MESSAGE_INTERVAL for a message by name; rate 0 turns the stream off.

        True if accepted; with ``optional`` a refusal is a warning naming the
        stream that will be missing.
        """
        interval_us = 1e6 / rate_hz if rate_hz > 0 else -1
        missing = f"{name} at {rate_hz:g} Hz" if rate_hz > 0 else f"turning {name} off"
        ack = self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, message_id(name), interval_us,
                           optional=optional, missing=missing)  # fmt: skip
        return ack is not None and ack.result == M.MAV_RESULT_ACCEPTED

    def request_message(self, name: str, optional: bool = False) -> bool:
        """REQUEST_MESSAGE: one sample now (e.g. the state before a lockstep clock starts).

        True if accepted; with ``optional`` a refusal is a warning.
        """
        ack = self.command(M.MAV_CMD_REQUEST_MESSAGE, message_id(name), optional=optional,
                           missing=f"one {name} sample now")  # fmt: skip
        return ack is not None and ack.result == M.MAV_RESULT_ACCEPTED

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
                    self._exchange(M.MAV_CMD_REQUEST_MESSAGE, (message_id(name),),
                                   min(remaining, PARAM_RETRY_S))  # fmt: skip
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

    def set_origin(self, timeout_s: float = DEFAULT_COMMAND_TIMEOUT_S) -> None:
        """SET_GPS_GLOBAL_ORIGIN (the EKF's origin without GPS), then GPS_GLOBAL_ORIGIN.

        The origin is read back with REQUEST_MESSAGE: ArduPilot answers the
        set only the first time after boot (and never if GPS set it).
        """
        self.send(M.MAVLink_set_gps_global_origin_message(
            self.vehicle_id[0], ORIGIN_LAT_E7, ORIGIN_LON_E7, ORIGIN_ALT_MM,
            int(time.time() * 1e6)))  # fmt: skip
        self.wait_for("GPS_GLOBAL_ORIGIN", timeout_s, request=True)

    def target(self) -> tuple[int, int]:
        return self.vehicle_id

    # -- parameters ---------------------------------------------------------------

    @property
    def param_encoding(self) -> ParamEncoding:
        """How the vehicle packs integer parameters: from AUTOPILOT_VERSION (requested
        once), else by its autopilot type (``link.params``)."""
        if self._param_encoding is None:
            if self.capabilities is None:
                try:
                    self.wait_for("AUTOPILOT_VERSION", CAPABILITIES_TIMEOUT_S, request=True)
                except LinkError:
                    pass
            declared = None if self.capabilities is None else \
                params.encoding_from_capabilities(self.capabilities)  # fmt: skip
            if declared is not None:
                self._param_encoding = ParamEncoding(declared, "AUTOPILOT_VERSION capabilities")
            else:
                fallback = params.encoding_for_autopilot(self._autopilot)
                why = "no AUTOPILOT_VERSION" if self.capabilities is None else \
                    "AUTOPILOT_VERSION declares no encoding"  # fmt: skip
                self._param_encoding = dataclasses.replace(
                    fallback, source=f"{fallback.source} ({why})"
                )
            log.info("parameters: %s encoding, from %s", self._param_encoding.kind,
                     self._param_encoding.source)  # fmt: skip
        return self._param_encoding

    def read_param(self, name: str, timeout_s: float = DEFAULT_PARAM_TIMEOUT_S):
        """A parameter's value, int or float by its type (PARAM_REQUEST_READ, retried);
        None if the vehicle has none."""
        value = self.read_param_value(name, timeout_s)
        return None if value is None else value.value

    def read_param_value(self, name: str, timeout_s: float = DEFAULT_PARAM_TIMEOUT_S):
        """The ``ParamValue`` (value and MAV_PARAM_TYPE), or None if not answered."""
        encoding = self.param_encoding
        request = M.MAVLink_param_request_read_message(*self.vehicle_id, name.encode(), -1)
        msg = self._param_exchange(name, request, timeout_s)
        return None if msg is None else self._decode_param(msg, encoding)

    def set_param(self, name: str, value: float, timeout_s: float = DEFAULT_PARAM_TIMEOUT_S,
                  param_type: int | None = None) -> ParamValue:  # fmt: skip
        """PARAM_SET in the vehicle's encoding; the echoed value (``ParamRefused`` if it
        differs, ``LinkError`` if none came).  The type is read first unless given."""
        encoding = self.param_encoding
        if param_type is None:
            param_type = self._param_types.get(name)
        if param_type is None:
            current = self.read_param_value(name, timeout_s)
            if current is None:
                raise LinkError(f"PARAM_SET {name}: the vehicle has no such parameter")
            param_type = current.param_type
        try:
            field = params.encode(value, param_type, encoding.kind)
        except ParamEncodingError as exc:
            raise LinkError(f"PARAM_SET {name} = {value!r}: {exc}") from None
        msg = M.MAVLink_param_set_message(*self.vehicle_id, name.encode(), field, param_type)
        wanted = params.decode(struct.pack("<f", field), param_type, encoding.kind)
        echo = None
        for _ in range(2):  # a PARAM_VALUE already on its way may carry the old value
            reply = self._param_exchange(name, msg, timeout_s)
            if reply is None:
                break
            echo = self._decode_param(reply, encoding)
            if echo.value == wanted:
                return echo
        if echo is None:
            raise LinkError(f"PARAM_SET {name}: no PARAM_VALUE from {self.url} "
                            f"within {timeout_s:g} s")  # fmt: skip
        raise ParamRefused(f"PARAM_SET {name} = {value!r}: the vehicle kept {echo.value!r}")

    def _param_exchange(self, name: str, request, timeout_s: float):
        """Send ``request`` every PARAM_RETRY_S until a PARAM_VALUE named ``name`` comes."""
        self._drain()  # a PARAM_VALUE already waiting predates this request
        self._pending = collections.deque(
            m for m in self._pending
            if not (m.get_type() == "PARAM_VALUE" and param_id(m.param_id) == name))  # fmt: skip
        deadline = time.monotonic() + timeout_s
        kept = []
        try:
            while time.monotonic() < deadline:
                self.send(request)
                retry = min(time.monotonic() + PARAM_RETRY_S, deadline)
                while time.monotonic() < retry:
                    for msg in self._read(retry - time.monotonic()):
                        if msg.get_type() == "PARAM_VALUE" and param_id(msg.param_id) == name:
                            return msg
                        kept.append(msg)
                self.keepalive()
            return None
        finally:
            self._pending.extend(kept)

    def _decode_param(self, msg, encoding: ParamEncoding) -> ParamValue:
        name = param_id(msg.param_id)
        try:
            value = params.decode(params.raw_value_field(msg), msg.param_type, encoding.kind)
        except ParamEncodingError as exc:
            raise LinkError(f"PARAM_VALUE {name}: {exc}") from None
        self._param_types[name] = msg.param_type
        return ParamValue(name, value, msg.param_type)
