"""UDP transport for a vehicle with several clients (ground station + autopilot).

pymavlink's own ``udpin`` connection replies only to the last sender; a vehicle
must talk to everyone.  So the SITL keeps its own socket: every address that
sends us a datagram becomes a client and receives all telemetry from then on.
Each datagram is parsed on its own (MAVLink over UDP never splits a packet),
so a truncated or garbled datagram cannot corrupt the next one.

Connection strings (loopback only, as the house rules require):
``udpin:127.0.0.1:PORT`` — listen on PORT (0 picks a free one, see
``address``); ``udpout:127.0.0.1:PORT`` — listen on a free port and also send
to PORT from the start (a ground station listening on 14550).
"""

from __future__ import annotations

import ipaddress
import select
import socket

from sitl.wire import codec, mavlink

DEFAULT_CONNECTION = "udpin:127.0.0.1:14560"
_MAX_DATAGRAM = 65535


class ConnectionStringError(ValueError):
    """A connection string the SITL cannot open."""


def parse_connection(text: str) -> tuple[str, str, int]:
    """('udpin' | 'udpout', host, port) from 'udpin:127.0.0.1:14560'."""
    parts = text.split(":")
    if len(parts) != 3 or parts[0] not in ("udpin", "udpout"):
        raise ConnectionStringError(
            f"connection {text!r}: expected udpin:HOST:PORT or udpout:HOST:PORT"
        )
    kind, host, port_text = parts
    try:
        port = int(port_text)
    except ValueError:
        raise ConnectionStringError(
            f"connection {text!r}: port {port_text!r} is not a number"
        ) from None
    if not 0 <= port <= 65535 or (kind == "udpout" and port == 0):
        raise ConnectionStringError(f"connection {text!r}: port {port} out of range")
    if host == "localhost":
        host = "127.0.0.1"
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    if not loopback:
        raise ConnectionStringError(f"connection {text!r}: host must be a loopback address")
    return kind, host, port


class UdpTransport:
    """A UDP socket that decodes datagrams and sends every message to every client."""

    def __init__(self, connection: str, system_id: int, component_id: int):
        self.kind, self.host, self.port = parse_connection(connection)
        self._encoder = codec(system_id, component_id)
        self._decoder = codec(0, 0)
        self._sock: socket.socket | None = None
        self.clients: list[tuple[str, int]] = []
        self.send_errors = 0

    def open(self) -> None:
        """Bind the socket (and, for udpout, register the fixed peer)."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        sock.bind((self.host, self.port if self.kind == "udpin" else 0))
        sock.setblocking(False)
        self._sock = sock
        if self.kind == "udpout":
            self.clients.append((self.host, self.port))

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    @property
    def address(self) -> tuple[str, int]:
        """The bound (host, port), e.g. to find the port picked for port 0."""
        if self._sock is None:
            raise RuntimeError("transport not open")
        return self._sock.getsockname()

    def wait_readable(self, timeout_s: float) -> bool:
        readable, _, _ = select.select([self._sock], [], [], max(0.0, timeout_s))
        return bool(readable)

    def receive(self) -> list[tuple[tuple[str, int], list, bool]]:
        """Every datagram waiting now: (sender, decoded messages, new client?).

        Decoded messages include ``MAVLink_bad_data`` for garbage; a datagram
        that ends in a partial packet adds one bad_data for the leftover bytes.
        """
        out = []
        while True:
            try:
                data, addr = self._sock.recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:
                self.send_errors += 1  # ICMP errors surface here on some systems
                continue
            new = addr not in self.clients
            if new:
                self.clients.append(addr)
            out.append((addr, self._decode(data), new))

    def _decode(self, data: bytes) -> list:
        dec = self._decoder
        msgs = list(dec.parse_buffer(data) or [])
        if dec.buf_len() > 0:
            msgs.append(mavlink.MAVLink_bad_data(bytes(dec.buf[dec.buf_index :]), "truncated"))
        dec.buf = bytearray()
        dec.buf_index = 0
        dec.expected_length = mavlink.HEADER_LEN_V1 + 2
        return msgs

    def send(self, msg, to: tuple[str, int] | None = None) -> None:
        """Send to one client, or to all when ``to`` is None."""
        buf = msg.pack(self._encoder)
        self._encoder.seq = (self._encoder.seq + 1) % 256
        for addr in self.clients if to is None else [to]:
            try:
                self._sock.sendto(buf, addr)
            except OSError:
                self.send_errors += 1
