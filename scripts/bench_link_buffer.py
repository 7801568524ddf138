"""How long a pause in reading the link survives without the kernel dropping datagrams.

The vehicle keeps streaming while the companion does something else (the
1.4 s between preflight and start-up that lost COMMAND_ACKs at aa49d5a).
For the socket's default receive buffer and for the one ``VehicleLink``
asks for (``RECEIVE_BUFFER_BYTES``), this sends more ATTITUDE datagrams
than fit to an unread UDP socket on 127.0.0.1, counts how many the socket
held, and divides by a stream rate: the longest pause that loses nothing.
The kernel charges each datagram its buffer overhead (≈ 830 bytes for a
50-byte message on Linux), so capacity is in datagrams, not payload bytes.

Usage: python scripts/bench_link_buffer.py [--rate-hz 400]   (writes out/bench_link_buffer.json)
"""

from __future__ import annotations

import argparse
import os
import socket

from benchjson import write_report

from quadpilot.link.connection import RECEIVE_BUFFER_BYTES
from quadpilot.link.wire import mavlink as M

SENT = 20_000
PX4_MESSAGES_PER_S = 400.0  # ATTITUDE 100 + quaternion 50 + vision 2·100 + the rest


def held_datagrams(buffer_bytes: int | None) -> tuple[int, int]:
    """(datagrams an unread socket held of SENT ATTITUDEs, the buffer the kernel granted)."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    if buffer_bytes is not None:
        rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, buffer_bytes)
    rx.bind(("127.0.0.1", 0))
    rx.setblocking(False)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav = M.MAVLink(None, 1, 1)
    for i in range(SENT):
        tx.sendto(bytes(M.MAVLink_attitude_message(i, 0, 0, 0, 0, 0, 0).pack(mav)),
                  rx.getsockname())  # fmt: skip
    held = 0
    while True:
        try:
            rx.recv(65535)
        except BlockingIOError:
            break
        held += 1
    granted = rx.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    rx.close()
    tx.close()
    return held, granted


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rate-hz", type=float, default=PX4_MESSAGES_PER_S,
                   help="messages/s the vehicle streams (default: PX4's ≈ 400)")  # fmt: skip
    args = p.parse_args()
    rows = {}
    for label, size in (("default", None), ("VehicleLink", RECEIVE_BUFFER_BYTES)):
        held, granted = held_datagrams(size)
        rows[label] = {"asked_bytes": size, "granted_bytes": granted, "held_datagrams": held,
                       "pause_s": held / args.rate_hz}  # fmt: skip
        print(f"{label:12s} granted {granted:9d} B  held {held:6d} datagrams  "
              f"= {held / args.rate_hz:5.2f} s at {args.rate_hz:g} msg/s")  # fmt: skip
    with open("/proc/sys/net/core/rmem_max") as f:
        rmem_max = int(f.read())
    load = os.getloadavg()
    print(f"net.core.rmem_max {rmem_max}; load average {load[0]:.2f}")
    write_report("out/bench_link_buffer.json", {"rate_hz": args.rate_hz, "rmem_max": rmem_max,
                                                "load_1min": load[0], "buffers": rows})  # fmt: skip


if __name__ == "__main__":
    main()
