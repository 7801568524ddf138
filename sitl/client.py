"""A minimal MAVLink client of the SITL, for tests and benchmarks.

A plain UDP socket plus pymavlink's encoder/decoder (cheaper per message than
mavutil's connection, which matters when measuring lockstep speed).  Every
wait is bounded by a timeout.
"""

from __future__ import annotations

import select
import socket
import time

from sitl.wire import codec, mavlink

CLIENT_SYSTEM_ID = 255


class ClientTimeout(TimeoutError):
    """The vehicle did not send what was waited for in time."""


class SitlClient:
    def __init__(self, address: tuple[str, int], target_system: int = 1):
        self.address = address
        self.target_system = target_system
        self._mav = codec(CLIENT_SYSTEM_ID, 0)
        self._sock: socket.socket | None = None
        self._pending: list = []  # received but not yet waited for

    def open(self) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 0))
        self.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))  # MAV_TYPE_GCS

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def send(self, msg) -> None:
        self.send_bytes(msg.pack(self._mav))
        self._mav.seq = (self._mav.seq + 1) % 256

    def send_bytes(self, data: bytes) -> None:
        self._sock.sendto(data, self.address)

    def receive(self, timeout_s: float, only: frozenset[int] | None = None) -> list:
        """Messages from every datagram waiting (waiting up to timeout_s for the first).

        With ``only``, MAVLink 2 datagrams whose header names another message id
        are skipped without decoding (the SITL sends one message per datagram).
        """
        out = []
        ready, _, _ = select.select([self._sock], [], [], timeout_s)
        while ready:
            data = self._sock.recv(65535)
            if only is None or _header_msg_id(data) in only:
                out.extend(self._mav.parse_buffer(data) or [])
            ready, _, _ = select.select([self._sock], [], [], 0)
        return out

    def wait(
        self, msg_type: str, timeout_s: float = 5.0, where=None, seen: list | None = None, only=None
    ):
        """The next message of a type (and predicate); others go to ``seen`` if given."""
        deadline = time.monotonic() + timeout_s
        pending = self._pending
        while True:
            while pending:
                msg = pending.pop(0)
                if msg.get_type() == msg_type and (where is None or where(msg)):
                    self._pending = pending
                    return msg
                if seen is not None:
                    seen.append(msg)
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self._pending = pending
                raise ClientTimeout(f"no {msg_type} within {timeout_s} s")
            pending = self.receive(remaining, only)

    def command(self, command: int, *params: float, timeout_s: float = 5.0, seen=None):
        """Send COMMAND_LONG and return its COMMAND_ACK (what came before it goes to ``seen``)."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self.send(mavlink.MAVLink_command_long_message(self.target_system, 1, command, 0, *p))
        return self.wait("COMMAND_ACK", timeout_s, seen=seen, where=lambda m: m.command == command)

    def arm(self):
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def set_mode(self, custom_mode: int):
        return self.command(
            mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode
        )

    def attitude_target(self, q_wxyz, thrust: float, yaw_rate_rad_s: float = 0.0):
        """SET_ATTITUDE_TARGET: attitude, yaw rate and thrust (roll/pitch rates ignored)."""
        return mavlink.MAVLink_set_attitude_target_message(
            0, self.target_system, 1, 3, list(q_wxyz), 0.0, 0.0, yaw_rate_rad_s, thrust
        )


def _header_msg_id(data: bytes) -> int | None:
    if len(data) < 10 or data[0] != mavlink.PROTOCOL_MARKER_V2:
        return None
    return data[7] | (data[8] << 8) | (data[9] << 16)
