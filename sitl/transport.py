"""The vehicle's links: UDP and TCP endpoints on loopback, each client its own link.

A real flight controller talks to each ground station or companion over its
own link (PX4 runs one MAVLink instance per UDP port, ArduPilot one per serial
port or TCP connection), with its own sequence numbers.  So here every
address that sends a UDP datagram, every accepted TCP connection and every
fixed ``udpout`` peer is a *client*: telemetry goes to all clients, answers
(COMMAND_ACK, PARAM_VALUE of a read, TIMESYNC) to the one that asked, and each
client sees every component's messages numbered without gaps
(``MAVLink.seq`` per client and source component).

Connection strings (what pymavlink users type; loopback only):
``udpin:HOST:PORT`` or ``udp:HOST:PORT`` — listen on PORT (0 picks a free one),
every sender becomes a client; ``udpout:HOST:PORT`` — send to PORT from the
start (a ground station or an offboard API listening there) from a free local
port, and take clients there too; ``tcpin:HOST:PORT`` or ``tcp:HOST:PORT`` —
listen for TCP connections (the vehicle is the server, as ArduPilot's SITL is
on 5760).  A personality's default endpoints may also fix the local port of a
``udpout`` link (PX4's 14580 → 14540).

UDP datagrams are parsed one by one (MAVLink over UDP never splits a packet),
so a truncated or garbled datagram cannot corrupt the next; a TCP connection
is a byte stream parsed across reads.  A UDP client that has sent nothing for
CLIENT_SILENT_S wall seconds is dropped (a fixed ``udpout`` peer never is).
With a signing key every link signs and checks signatures (sitl/signing.py).
"""

from __future__ import annotations

import dataclasses
import ipaddress
import logging
import select
import socket
import time
from collections.abc import Iterator

from quadpilot.link.decode import decode_packet
from sitl.signing import signing_codec, use_key
from sitl.wire import codec, mavlink, pack

log = logging.getLogger("sitl")

_MAX_DATAGRAM = 65535
CLIENT_SILENT_S = 10.0
TCP_SEND_TIMEOUT_S = 0.5
_KINDS = {"udpin": "udpin", "udp": "udpin", "udpout": "udpout", "tcpin": "tcpin", "tcp": "tcpin"}
_UDP_RCVBUF = 1 << 21


class ConnectionStringError(ValueError):
    """A connection string the SITL cannot open."""


@dataclasses.dataclass(frozen=True)
class Endpoint:
    """One link the vehicle opens: listen (udpin, tcpin) or send to a peer (udpout)."""

    kind: str  # udpin | udpout | tcpin
    host: str
    port: int  # udpin/tcpin: the local port (0: any); udpout: the peer's port
    bind_port: int = 0  # udpout only: the local port (0: any)
    label: str = ""  # what the link is for, printed at start ("onboard", "GCS")

    def describe(self, bound: tuple[str, int]) -> str:
        host, port = bound
        what = f" ({self.label})" if self.label else ""
        if self.kind == "udpout":
            return f"udp {host}:{port} -> {self.host}:{self.port}{what}"
        return f"{'tcp' if self.kind == 'tcpin' else 'udp'} {host}:{port}{what}"


def parse_connection(text: str) -> Endpoint:
    """An Endpoint from 'udpin:127.0.0.1:14560', 'udp:...', 'udpout:...', 'tcpin:...', 'tcp:...'."""
    parts = text.split(":")
    if len(parts) != 3 or parts[0] not in _KINDS:
        raise ConnectionStringError(
            f"connection {text!r}: expected udpin:, udp:, udpout:, tcpin: or tcp: HOST:PORT"
        )
    scheme, host, port_text = parts
    kind = _KINDS[scheme]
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
    return Endpoint(kind, host, port)


@dataclasses.dataclass(eq=False)
class Client:
    """One peer of the vehicle (mutable runtime state)."""

    name: str  # "udp 127.0.0.1:40000" / "tcp 127.0.0.1:40000", for logs
    sock: socket.socket
    addr: tuple[str, int] | None  # UDP peer address; None for TCP (the socket is the peer)
    fixed: bool = False  # a udpout peer: never pruned
    last_heard_s: float = 0.0  # wall time of the last datagram or bytes
    seq: dict = dataclasses.field(default_factory=dict)  # component id -> next sequence number
    parser: object = None  # TCP: the stream parser (keeps partial packets)


class Transport:
    """The vehicle's sockets: decodes what arrives, sends to every client or to one."""

    def __init__(self, endpoints, system_id: int, signing_key=None):
        """``signing_key`` (a quadpilot.link.signing.SigningKey): sign every packet out and
        refuse unsigned or wrongly signed ones in (sitl/signing.py)."""
        self.endpoints = list(endpoints)
        self.system_id = system_id
        self._signing_key = signing_key
        self._encoders: dict[int, mavlink.MAVLink] = {}
        self._decoder = self._codec(0, 0)
        self._udp: list[tuple[Endpoint, socket.socket]] = []
        self._listeners: list[tuple[Endpoint, socket.socket]] = []
        self._bound: list[tuple[Endpoint, tuple[str, int]]] = []
        self.clients: list[Client] = []
        self.send_errors = 0
        self._next_prune_s = 0.0

    # -- lifecycle ------------------------------------------------------------------

    def open(self) -> None:
        """Bind every endpoint (and register the fixed udpout peers)."""
        try:
            for ep in self.endpoints:
                if ep.kind == "tcpin":
                    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                    sock.bind((ep.host, ep.port))
                    sock.listen(8)
                    sock.setblocking(False)
                    self._listeners.append((ep, sock))
                else:
                    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _UDP_RCVBUF)
                    sock.bind((ep.host, ep.port if ep.kind == "udpin" else ep.bind_port))
                    sock.setblocking(False)
                    self._udp.append((ep, sock))
                    if ep.kind == "udpout":
                        peer = (ep.host, ep.port)
                        self.clients.append(
                            Client(f"udp {peer[0]}:{peer[1]}", sock, peer, fixed=True)
                        )
                self._bound.append((ep, sock.getsockname()[:2]))
        except OSError:
            self.close()
            raise

    def close(self) -> None:
        for client in self.clients:
            if client.addr is None:
                client.sock.close()
        for _, sock in self._udp + self._listeners:
            sock.close()
        self.clients.clear()
        self._udp.clear()
        self._listeners.clear()

    @property
    def address(self) -> tuple[str, int]:
        """The first endpoint's bound (host, port), e.g. to find the port picked for 0."""
        if not self._bound:
            raise RuntimeError("transport not open")
        return self._bound[0][1]

    def describe(self) -> list[str]:
        """One line per link: kind, bound address, peer and purpose."""
        return [ep.describe(bound) for ep, bound in self._bound]

    def links(self) -> list[dict]:
        """The links, machine-readably (the ready file)."""
        return [
            {"kind": ep.kind, "host": bound[0], "port": bound[1], "label": ep.label,
             **({"peer": [ep.host, ep.port]} if ep.kind == "udpout" else {})}
            for ep, bound in self._bound
        ]  # fmt: skip

    # -- incoming -------------------------------------------------------------------

    def _readable_socks(self) -> list[socket.socket]:
        tcp = [c.sock for c in self.clients if c.addr is None]
        return [s for _, s in self._udp] + [s for _, s in self._listeners] + tcp

    def wait_readable(self, timeout_s: float) -> bool:
        readable, _, _ = select.select(self._readable_socks(), [], [], max(0.0, timeout_s))
        return bool(readable)

    def receive(self) -> Iterator[tuple[Client, list, bool]]:
        """Everything waiting now: (client, decoded messages, new client?), datagram by
        datagram, each decoded only when asked for — after the caller acted on the one
        before, so a new signing key applies from the next packet on.

        Decoded messages include ``MAVLink_bad_data`` for garbage; a UDP datagram
        that ends in a partial packet adds one bad_data for the leftover bytes.
        """
        now = time.monotonic()
        for _, sock in self._udp:
            yield from self._receive_udp(sock, now)
        for ep, listener in self._listeners:
            yield from self._accept(ep, listener, now)
        for client in [c for c in self.clients if c.addr is None]:
            yield from self._receive_tcp(client, now)
        if now >= self._next_prune_s:
            self._prune(now)
            self._next_prune_s = now + 1.0

    def _receive_udp(self, sock, now: float):
        while True:
            try:
                data, addr = sock.recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.send_errors += 1  # ICMP errors surface here on some systems
                continue
            client = next((c for c in self.clients if c.sock is sock and c.addr == addr), None)
            new = client is None
            if new:
                client = Client(f"udp {addr[0]}:{addr[1]}", sock, addr)
                self.clients.append(client)
            client.last_heard_s = now
            yield client, self._decode_datagram(data), new

    def _accept(self, ep: Endpoint, listener, now: float):
        while True:
            try:
                conn, addr = listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            client = Client(f"tcp {addr[0]}:{addr[1]}", conn, None, last_heard_s=now)
            client.parser = self._codec(0, 0)
            self.clients.append(client)
            yield client, [], True

    def _receive_tcp(self, client: Client, now: float):
        chunks = []
        while True:
            try:
                data = client.sock.recv(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                data = b""
            if not data:
                log.info("client %s closed the connection", client.name)
                self._drop(client)
                return
            chunks.append(data)
        if chunks:
            client.last_heard_s = now
            yield client, list(client.parser.parse_buffer(b"".join(chunks)) or []), False

    def _decode_datagram(self, data: bytes) -> list:
        dec = self._decoder
        msg = decode_packet(dec, data)  # one plain packet, the usual datagram
        if msg is not None:
            return [msg]
        msgs = list(dec.parse_buffer(data) or [])
        if dec.buf_len() > 0:
            msgs.append(mavlink.MAVLink_bad_data(bytes(dec.buf[dec.buf_index :]), "truncated"))
        dec.buf = bytearray()
        dec.buf_index = 0
        dec.expected_length = mavlink.HEADER_LEN_V1 + 2
        return msgs

    def _prune(self, now: float) -> None:
        for client in list(self.clients):
            if client.fixed or client.addr is None:
                continue
            if now - client.last_heard_s > CLIENT_SILENT_S:
                log.info("client %s silent for %g s: dropped", client.name, CLIENT_SILENT_S)
                self._drop(client)

    def _drop(self, client: Client) -> None:
        if client in self.clients:
            self.clients.remove(client)
        if client.addr is None:
            client.sock.close()

    # -- outgoing -------------------------------------------------------------------

    def set_signing_key(self, key, timestamp: int = 0) -> None:
        """Sign and check with ``key`` from now on, on every link (None: signing off)."""
        self._signing_key = key
        parsers = [c.parser for c in self.clients if c.parser is not None]
        for mav in [self._decoder, *self._encoders.values(), *parsers]:
            use_key(mav, key, timestamp)

    @property
    def signed(self) -> bool:
        return self._signing_key is not None

    def _codec(self, system_id: int, component_id: int) -> mavlink.MAVLink:
        if self._signing_key is None:
            return codec(system_id, component_id)
        return signing_codec(system_id, component_id, self._signing_key)

    def _encoder(self, component_id: int) -> mavlink.MAVLink:
        enc = self._encoders.get(component_id)
        if enc is None:
            enc = self._encoders[component_id] = self._codec(self.system_id, component_id)
        return enc

    def send(self, msg, component_id: int, to: Client | None = None) -> None:
        """Send from a component to one client, or to all when ``to`` is None."""
        enc = self._encoder(component_id)
        for client in list(self.clients) if to is None else [to]:
            enc.seq = client.seq.get(component_id, 0)
            buf = pack(msg, enc)
            client.seq[component_id] = (enc.seq + 1) % 256
            self._send_bytes(client, buf)

    def _send_bytes(self, client: Client, buf: bytes) -> None:
        try:
            if client.addr is not None:
                client.sock.sendto(buf, client.addr)
                return
            client.sock.settimeout(TCP_SEND_TIMEOUT_S)
            try:
                client.sock.sendall(buf)
            finally:
                client.sock.setblocking(False)
        except OSError:
            self.send_errors += 1
            if client.addr is None:
                log.info("client %s: send failed, dropped", client.name)
                self._drop(client)
