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
