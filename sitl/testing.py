"""Running a SITL inside a test or benchmark: a server thread with a bounded
lifetime, a connected client, and a lockstep flight that answers every tick.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Iterator

from sitl.client import SitlClient
from sitl.config import SitlConfig
from sitl.server import SitlServer
from sitl.wire import mavlink

JOIN_TIMEOUT_S = 10.0


@contextlib.contextmanager
def running_sitl(config: SitlConfig) -> Iterator[tuple[SitlServer, SitlClient]]:
    """A started server on its own thread and an open client; both closed on exit."""
    server = SitlServer(config)
    server.start()
    errors: list[BaseException] = []

    def serve():
        try:
            server.run()
        except BaseException as exc:  # surfaced to the test below
            errors.append(exc)

    thread = threading.Thread(target=serve, name="sitl", daemon=True)
    thread.start()
    client = SitlClient(server.address, config.system_id)
    client.open()
    try:
        yield server, client
    finally:
        server.stop()
        thread.join(JOIN_TIMEOUT_S)
        client.close()
        server.close()
    if thread.is_alive():
        raise RuntimeError("SITL thread did not stop")
    if errors:
        raise errors[0]


def fly_lockstep(
    client: SitlClient,
    setpoint_at: Callable[[float], object],
    until_s: float,
    timeout_s: float = 5.0,
    extra: Callable[[], None] | None = None,
) -> list:
    """Answer every ATTITUDE with ``setpoint_at(t_s)`` until ``until_s`` of simulated time.

    Sends the first setpoint at once (it starts a lockstep clock).  ``extra`` is
    called before each answer (to interleave other traffic).  Returns every
    message received, in order.
    """
    seen: list = []
    t_s = 0.0
    while True:
        if extra is not None:
            extra()
        client.send(setpoint_at(t_s))
        att = client.wait("ATTITUDE", timeout_s, seen=seen)
        seen.append(att)
        t_s = att.time_boot_ms * 1e-3
        if t_s >= until_s:
            return seen


def from_fc(msg) -> bool:
    """Sent by the flight controller (component 1), not the vision system."""
    return msg.get_srcComponent() == 1


def fetch_params(client: SitlClient, timeout_s: float = 5.0) -> dict:
    """Every PARAM_VALUE of a PARAM_REQUEST_LIST, by name."""
    client.send(mavlink.MAVLink_param_request_list_message(client.target_system, 1))
    first = client.wait("PARAM_VALUE", timeout_s)
    values = {first.param_id: first}
    while len(values) < first.param_count:
        msg = client.wait("PARAM_VALUE", timeout_s)
        values[msg.param_id] = msg
    return values


def set_rates(client: SitlClient, rates_hz: dict[int, float]) -> list:
    """SET_MESSAGE_INTERVAL for each message id; the COMMAND_ACKs."""
    acks = []
    for msg_id, hz in rates_hz.items():
        interval_us = 1e6 / hz if hz > 0 else -1
        acks.append(client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us))
    return acks


def statustexts(msgs) -> list[str]:
    """STATUSTEXTs as sentences: chunks with a common id joined in chunk_seq order."""
    out, parts = [], {}
    for m in msgs:
        if m.get_type() != "STATUSTEXT":
            continue
        if m.id == 0:
            out.append(m.text)
            continue
        parts.setdefault(m.id, []).append(m)
        if len(m.text) < 50:  # the last chunk
            chunks = sorted(parts.pop(m.id), key=lambda c: c.chunk_seq)
            out.append("".join(c.text for c in chunks))
    return out
