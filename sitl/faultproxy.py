"""A seeded UDP fault proxy between a companion and a vehicle, for the fault tier.

The companion talks to ``proxy.address`` as if it were the vehicle; the proxy
forwards each datagram to the vehicle and each answer back to the last
companion address, applying per direction a ``Faults`` value: drop with a
probability, hold back by a fixed delay plus uniform jitter (so datagrams may
reorder, as on a real link), duplicate with a probability, and cut entirely
during wall-clock windows counted from the first forwarded datagram.
Optionally only datagrams carrying some message ids are faulted (e.g. only
vision), the rest pass untouched, and a ``rewrite`` callable may change (or
drop, returning None) each datagram of a direction before its faults — a
frozen or jumping sensor.  One ``numpy`` generator per direction,
seeded, so a case replays the same decisions for the same traffic.

The proxy counts what it did (``stats``) and runs on its own thread; use it
as a context manager.  It never parses more than a MAVLink 2 header's
message id.
"""

from __future__ import annotations

import dataclasses
import heapq
import select
import socket
import threading
import time
from collections.abc import Callable, Iterable, Mapping

import numpy as np

_MAX_DATAGRAM = 65535
_BUFFER_BYTES = 4 << 20
_POLL_S = 0.005
TO_VEHICLE, TO_COMPANION = "to_vehicle", "to_companion"


@dataclasses.dataclass(frozen=True)
class Faults:
    """What happens to one direction's datagrams."""

    drop: float = 0.0  # probability a datagram is lost
    delay_s: float = 0.0  # every datagram held back this long ...
    jitter_s: float = 0.0  # ... plus uniform 0..jitter_s (reorders)
    duplicate: float = 0.0  # probability a datagram is sent twice
    cuts: tuple[tuple[float, float], ...] = ()  # (start_s, length_s) windows: all dropped
    only_ids: frozenset[int] | None = None  # fault only these message ids (None: all)

    def __post_init__(self):
        for name in ("drop", "duplicate"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be a probability, got {getattr(self, name)}")
        if self.delay_s < 0 or self.jitter_s < 0:
            raise ValueError("delay_s and jitter_s must be >= 0")


@dataclasses.dataclass
class DirectionStats:
    forwarded: int = 0
    dropped: int = 0
    cut: int = 0
    duplicated: int = 0


def loopback_socket() -> socket.socket:
    """A loopback UDP socket whose buffer never loses what the faults did not drop."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _BUFFER_BYTES)
    sock.bind(("127.0.0.1", 0))
    return sock


def message_id(data: bytes) -> int | None:
    """The message id of a MAVLink 2 (or 1) datagram's first packet, None if neither."""
    if len(data) >= 10 and data[0] == 0xFD:
        return data[7] | data[8] << 8 | data[9] << 16
    if len(data) >= 6 and data[0] == 0xFE:
        return data[5]
    return None


class FaultProxy:
    """UDP relay companion <-> vehicle at ``vehicle_address`` with seeded faults."""

    def __init__(
        self,
        vehicle_address: tuple[str, int],
        *,
        to_vehicle: Faults = Faults(),
        to_companion: Faults = Faults(),
        seed: int = 0,
        rewrite: Mapping[str, Callable[[bytes], bytes | None]] | None = None,
    ):
        """``rewrite``: direction (TO_VEHICLE, TO_COMPANION) -> datagram -> datagram."""
        self.vehicle_address = vehicle_address
        self.rewrite = dict(rewrite or {})
        self.faults = {TO_VEHICLE: to_vehicle, TO_COMPANION: to_companion}
        seeds = np.random.SeedSequence(seed).spawn(2)
        self._rng = {TO_VEHICLE: np.random.default_rng(seeds[0]),
                     TO_COMPANION: np.random.default_rng(seeds[1])}  # fmt: skip
        self.stats = {TO_VEHICLE: DirectionStats(), TO_COMPANION: DirectionStats()}
        self._companion_side = loopback_socket()
        self._vehicle_side = loopback_socket()
        self._companion: tuple[str, int] | None = None
        self._queue: list[tuple[float, int, str, bytes]] = []  # (due, order, direction, data)
        self._order = 0
        self._t0: float | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fault-proxy", daemon=True)

    @property
    def address(self) -> tuple[str, int]:
        """Where the companion connects (``udpout:HOST:PORT``)."""
        return self._companion_side.getsockname()

    @property
    def url(self) -> str:
        host, port = self.address
        return f"udpout:{host}:{port}"

    def __enter__(self) -> FaultProxy:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self._companion_side.close()
        self._vehicle_side.close()

    def elapsed_s(self) -> float:
        """Wall seconds since the first forwarded datagram (0 before it)."""
        return 0.0 if self._t0 is None else time.monotonic() - self._t0

    def inject(self, direction: str, data: bytes) -> None:
        """Send ``data`` from the proxy as if forwarded (a packet spoofed on the link);
        not counted, never faulted."""
        if direction == TO_VEHICLE:
            self._vehicle_side.sendto(data, self.vehicle_address)
        elif self._companion is not None:
            self._companion_side.sendto(data, self._companion)

    def _run(self) -> None:
        sockets = [self._companion_side, self._vehicle_side]
        while not self._stop.is_set():
            wait = _POLL_S if not self._queue else max(0.0, self._queue[0][0] - time.monotonic())
            ready, _, _ = select.select(sockets, [], [], min(wait, _POLL_S))
            for sock in ready:
                data, addr = sock.recvfrom(_MAX_DATAGRAM)
                if sock is self._companion_side:
                    self._companion = addr
                    self._admit(TO_VEHICLE, data)
                elif self._companion is not None:
                    self._admit(TO_COMPANION, data)
            now = time.monotonic()
            while self._queue and self._queue[0][0] <= now:
                _, _, direction, data = heapq.heappop(self._queue)
                self._send(direction, data)

    def _admit(self, direction: str, data: bytes) -> None:
        """Decide this datagram's fate: pass, drop, cut, delay, duplicate."""
        if self._t0 is None:
            self._t0 = time.monotonic()
        if direction in self.rewrite:
            data = self.rewrite[direction](data)
            if data is None:
                return
        f, rng, stats = self.faults[direction], self._rng[direction], self.stats[direction]
        if f.only_ids is not None and message_id(data) not in f.only_ids:
            self._send(direction, data)
            return
        # Every datagram draws the same three numbers, so one fault's decisions do
        # not depend on whether another fault is configured.
        lost, doubled, late = rng.random(), rng.random(), rng.random()
        t = self.elapsed_s()
        if any(start <= t < start + length for start, length in f.cuts):
            stats.cut += 1
            return
        if lost < f.drop:
            stats.dropped += 1
            return
        copies = 2 if doubled < f.duplicate else 1
        stats.duplicated += copies - 1
        for _ in range(copies):
            hold_s = f.delay_s + late * f.jitter_s
            if hold_s <= 0.0:
                self._send(direction, data)
            else:
                self._order += 1
                heapq.heappush(self._queue, (time.monotonic() + hold_s, self._order, direction,
                                             data))  # fmt: skip

    def _send(self, direction: str, data: bytes) -> None:
        self.stats[direction].forwarded += 1
        if direction == TO_VEHICLE:
            self._vehicle_side.sendto(data, self.vehicle_address)
        else:
            self._companion_side.sendto(data, self._companion)


def ids_of(names: Iterable[str]) -> frozenset[int]:
    """Message ids by name, for ``Faults.only_ids``."""
    from sitl.wire import mavlink

    return frozenset(getattr(mavlink, f"MAVLINK_MSG_ID_{n}") for n in names)
