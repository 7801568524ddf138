"""A scripted flight controller for the link tests, on a real UDP socket or a pty.

It is an oracle of the wire, written from the MAVLink specification and the
stacks' behaviour in ``shared/reference/real-stacks-on-the-wire.md``, not from
quadpilot's link: its parameter encodings are plain ``struct`` code (PX4's
byte-wise union, ArduPilot's C cast), independent of ``quadpilot.link.params``.
A thread answers what the link sends: heartbeats from (1, 1), COMMAND_LONG
through ``on_command`` (default: ACCEPTED, addressed to the sender),
REQUEST_MESSAGE for AUTOPILOT_VERSION, PARAM_REQUEST_READ and PARAM_SET from
``params``.  Every message the link sent is kept in ``received``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import select
import socket
import struct
import threading
import time

from quadpilot.link.connection import VehicleLink
from quadpilot.link.profiles import SITL
from quadpilot.link.wire import mavlink as M

FC = (1, 1)
ANY_STACK = dataclasses.replace(SITL, autopilot=None)  # the heartbeat decides
GCS = (255, 190)
HEARTBEAT_PERIOD_S = 0.1
STOP_S = 5.0
INTEGER_FORMATS = {M.MAV_PARAM_TYPE_UINT8: "<B", M.MAV_PARAM_TYPE_INT8: "<b",
                   M.MAV_PARAM_TYPE_UINT16: "<H", M.MAV_PARAM_TYPE_INT16: "<h",
                   M.MAV_PARAM_TYPE_UINT32: "<I", M.MAV_PARAM_TYPE_INT32: "<i"}  # fmt: skip


def wire_float(value, param_type: int, encoding: str) -> float:
    """What a stack puts in param_value: PX4 the integer's bytes, ArduPilot (float)value."""
    if param_type == M.MAV_PARAM_TYPE_REAL32 or encoding == "c_cast":
        return float(value)
    raw = struct.pack(INTEGER_FORMATS[param_type], int(value)).ljust(4, b"\0")
    return struct.unpack("<f", raw)[0]


def from_wire_float(field: float, param_type: int, encoding: str):
    if param_type == M.MAV_PARAM_TYPE_REAL32:
        return field
    if encoding == "c_cast":
        return int(round(field))
    fmt = INTEGER_FORMATS[param_type]
    return struct.unpack(fmt, struct.pack("<f", field)[: struct.calcsize(fmt)])[0]


def signed_codec(key: bytes | None, src=FC, link_id: int = 0) -> M.MAVLink:
    """A pymavlink encoder/decoder that signs with ``key`` (None: unsigned)."""
    mav = M.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    mav.robust_parsing = True
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)  # 10 µs since 2015
    return mav


class _Udp:
    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.peer = None

    @property
    def url(self) -> str:
        return f"udpout:127.0.0.1:{self.sock.getsockname()[1]}"

    def fileno(self):
        return self.sock.fileno()

    def read(self) -> bytes:
        data, self.peer = self.sock.recvfrom(65535)
        return data

    def write(self, data: bytes) -> None:
        if self.peer is not None:
            self.sock.sendto(data, self.peer)

    def close(self):
        self.sock.close()


class _Pty:
    """The master end of a pseudo-terminal; the link opens the slave as a serial port."""

    def __init__(self, baud: int):
        import tty

        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.url = f"{os.ttyname(self.slave)},{baud}"

    def fileno(self):
        return self.master

    def read(self) -> bytes:
        return os.read(self.master, 4096)

    def write(self, data: bytes) -> None:
        os.write(self.master, data)

    def close(self):
        os.close(self.master)
        os.close(self.slave)


class FakeVehicle:
    def __init__(self, *, autopilot=M.MAV_AUTOPILOT_GENERIC, capabilities: int | None = None,
                 params: dict | None = None, encoding: str = "bytewise", on_command=None,
                 read_only=(), key: bytes | None = None, transport: str = "udp",
                 baud: int = 115200):  # fmt: skip
        self.autopilot = autopilot
        self.capabilities = capabilities  # None: REQUEST_MESSAGE(AUTOPILOT_VERSION) DENIED
        self.params = dict(params or {})  # name -> (value, MAV_PARAM_TYPE)
        self.encoding = encoding
        self.read_only = set(read_only)
        self.on_command = on_command
        self.key = key
        self.io = _Udp() if transport == "udp" else _Pty(baud)
        self.url = self.io.url
        self.mav = signed_codec(key)
        self.rx = signed_codec(key)  # separate parser: the thread reads, tests may send
        self.rx.signing.sign_outgoing = False
        self.received: list = []
        self.raw_received: list[bytes] = []
        self.heartbeats = True
        self.drop_param_sets = 0  # PARAM_SETs to ignore (lost on the wire)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="fake-vehicle", daemon=True)

    def __enter__(self) -> FakeVehicle:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(STOP_S)
        self.io.close()

    # -- sending ------------------------------------------------------------------

    def send(self, msg, src=FC, codec: M.MAVLink | None = None) -> None:
        with self._lock:
            mav = codec or self.mav
            mav.srcSystem, mav.srcComponent = src
            self.io.write(bytes(msg.pack(mav)))

    def ack(self, cmd, result=M.MAV_RESULT_ACCEPTED, target=None, progress=0) -> None:
        target = target or (cmd.get_srcSystem(), cmd.get_srcComponent())
        self.send(M.MAVLink_command_ack_message(cmd.command, result, progress, 0, *target))

    def param_value(self, name: str) -> None:
        value, ptype = self.params[name]
        names = sorted(self.params)
        self.send(M.MAVLink_param_value_message(
            name.encode(), wire_float(value, ptype, self.encoding), ptype, len(names),
            names.index(name)))  # fmt: skip

    def commands(self, command: int | None = None) -> list:
        return [m for m in list(self.received) if m.get_type() == "COMMAND_LONG"
                and (command is None or m.command == command)]  # fmt: skip

    def wait_until(self, predicate, timeout_s: float = STOP_S) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.01)
        return False

    # -- serving ------------------------------------------------------------------

    def _serve(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if self.heartbeats and now >= next_hb:
                next_hb = now + HEARTBEAT_PERIOD_S
                hb = M.MAVLink_heartbeat_message(
                    M.MAV_TYPE_QUADROTOR, self.autopilot, 0, 0, M.MAV_STATE_STANDBY, 3
                )
                self.send(hb)
            if not select.select([self.io], [], [], 0.02)[0]:
                continue
            try:
                data = self.io.read()
            except OSError:
                return
            for msg in self.rx.parse_buffer(data) or []:
                if msg.get_type() == "BAD_DATA":
                    continue
                self.raw_received.append(bytes(msg.get_msgbuf()))
                self.received.append(msg)
                self._handle(msg)

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "COMMAND_LONG":
            if self.on_command is not None and self.on_command(self, msg):
                return
            if msg.command == M.MAV_CMD_REQUEST_MESSAGE and int(msg.param1) == \
                    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:  # fmt: skip
                if self.capabilities is None:
                    self.ack(msg, M.MAV_RESULT_DENIED)
                    return
                self.ack(msg)
                self.send(M.MAVLink_autopilot_version_message(
                    self.capabilities, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0,
                    [0] * 18))  # fmt: skip
                return
            self.ack(msg)
        elif kind == "PARAM_REQUEST_READ":
            name = msg.param_id.rstrip("\x00")
            if name in self.params:
                self.param_value(name)
        elif kind == "PARAM_SET":
            name = msg.param_id.rstrip("\x00")
            if self.drop_param_sets > 0:
                self.drop_param_sets -= 1
                return
            if name not in self.params:
                return
            _, ptype = self.params[name]
            if name not in self.read_only:
                value = from_wire_float(msg.param_value, msg.param_type, self.encoding)
                self.params[name] = (value, ptype)
            self.param_value(name)


def poll_until(link, done, timeout_s: float = STOP_S) -> list:
    """What the link's ``poll`` returned until ``done()`` (or the timeout)."""
    got = []
    deadline = time.monotonic() + timeout_s
    while not done() and time.monotonic() < deadline:
        got += link.poll(0.05)
    return got


def gcs_ack_then_denied(fake, cmd) -> bool:
    """on_command: an ACCEPTED addressed to a ground station, then DENIED to the sender."""
    fake.ack(cmd, M.MAV_RESULT_ACCEPTED, target=GCS)
    fake.ack(cmd, M.MAV_RESULT_DENIED)
    return True


class LoseFirst:
    """on_command: the first COMMAND_LONG is lost (no ACK); the confirmations seen."""

    def __init__(self):
        self.confirmations: list[int] = []

    def __call__(self, fake, cmd) -> bool:
        self.confirmations.append(cmd.confirmation)
        return len(self.confirmations) == 1


@contextlib.contextmanager
def linked(profile=ANY_STACK, link_kwargs=None, **fake_kwargs):
    """A started fake vehicle and an open ``VehicleLink`` to it; both closed on exit."""
    with FakeVehicle(**fake_kwargs) as fake:
        link = VehicleLink(fake.url, profile, **(link_kwargs or {}))
        try:
            link.open(heartbeat_timeout_s=STOP_S)
            yield fake, link
        finally:
            link.close()
