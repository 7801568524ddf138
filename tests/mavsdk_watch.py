"""MAVSDK-Python as a ground station that only watches, run as a child process by
tests/test_mavsdk.py (a call stuck inside the native library ends with the process).

``python tests/mavsdk_watch.py URL OUT.json``: connect to the vehicle at URL as a
ground station, subscribe to the telemetry mavsdk_flight.subscribe names, print
``watching`` once the autopilot is found and its attitude arrives, and record until
standard input closes; then write every sample (by topic, on this process's
monotonic clock) to OUT.json, with ``error`` set if a step failed.
"""

import sys

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.telemetry import Telemetry
from mavsdk_flight import CONNECT_S, Recorder, report_and_exit, subscribe, wait_for


def main() -> int:
    url, out = sys.argv[1], sys.argv[2]
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    rec, error = Recorder(), None
    try:
        rec.add("step", f"connection {mavsdk.add_any_connection(url).name}")
        system = mavsdk.first_autopilot(CONNECT_S)
        if system is None:
            raise TimeoutError(f"no autopilot at {url} within {CONNECT_S:.0f} s")
        subscribe(Telemetry(system), rec)
        wait_for("attitude", lambda: rec.last("attitude_quaternion") is not None)
        rec.add("step", "watching")
        print("watching", flush=True)
        sys.stdin.read()  # the test closes it when the flight is over
    except Exception as exc:  # reported to the test, which fails on it
        error = f"{type(exc).__name__}: {exc}"
    report_and_exit(rec, out, error)


if __name__ == "__main__":
    main()
