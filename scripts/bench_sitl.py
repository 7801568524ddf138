"""Benchmark the SITL: real-time factor alone and in lockstep, CPU share at real time.

1. alone: clock "fast", no client, as fast as the process goes;
2. lockstep: the SITL in a subprocess, a minimal client (sitl.client) that
   answers every ATTITUDE tick with a hover SET_ATTITUDE_TARGET (floor: 60 s
   simulated at least 10x faster than real time);
3. real time: the SITL in a thread for a few simulated seconds with the same
   client streaming setpoints; CPU = the SITL thread's CPU time / wall time.

Prints a table and writes out/bench_sitl.json.  Usage:
    python scripts/bench_sitl.py [--sim-s 60] [--realtime-s 5]
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import threading
import time

from benchjson import write_report

from sitl.client import SitlClient
from sitl.config import SitlConfig
from sitl.server import SitlServer
from sitl.wire import mavlink

LOCKSTEP_FLOOR = 10.0
GENERIC_OFFBOARD = 1
# The minimal client decodes only the tick message; the others are skipped by header.
TICK_ONLY = frozenset({mavlink.MAVLINK_MSG_ID_ATTITUDE})


def bench_alone(sim_s: float) -> dict:
    server = SitlServer(
        SitlConfig(connection="udpin:127.0.0.1:0", clock="fast", start="hover",
                   start_ned_m=(0.0, 0.0, -1.0), duration_s=sim_s)
    )  # fmt: skip
    server.start()
    t0 = time.perf_counter()
    server.run()
    wall = time.perf_counter() - t0
    server.close()
    return {"sim_s": sim_s, "wall_s": wall, "rtf": sim_s / wall}


def _fly_hover(client: SitlClient, hover: float, until_s: float, timeout_s: float) -> int:
    """Arm, enter offboard, answer every ATTITUDE with hover; return ATTITUDEs seen."""
    client.open()
    client.wait("HEARTBEAT", timeout_s)
    client.arm()
    client.set_mode(GENERIC_OFFBOARD)
    setpoint = client.attitude_target([1.0, 0.0, 0.0, 0.0], hover)
    client.send(setpoint)
    ticks = 0
    while True:
        att = client.wait("ATTITUDE", timeout_s, only=TICK_ONLY)
        ticks += 1
        if att.time_boot_ms >= until_s * 1e3:
            return ticks
        client.send(setpoint)


def bench_lockstep(sim_s: float) -> dict:
    cmd = [sys.executable, "-m", "sitl", "--connect", "udpin:127.0.0.1:0", "--lockstep",
           "--start", "hover", "--duration", str(sim_s + 1.0), "--log-level", "info"]  # fmt: skip
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    try:
        port = None
        deadline = time.monotonic() + 60
        while port is None and time.monotonic() < deadline:
            line = proc.stderr.readline()
            found = re.search(r"listening on 127\.0\.0\.1:(\d+)", line)
            port = int(found.group(1)) if found else None
        if port is None:
            raise RuntimeError("SITL did not report its port")
        threading.Thread(target=proc.stderr.read, daemon=True).start()
        client = SitlClient(("127.0.0.1", port))
        hover = _hover_thrust()
        t0 = time.perf_counter()
        ticks = _fly_hover(client, hover, sim_s, timeout_s=10.0)
        wall = time.perf_counter() - t0
        client.close()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    return {"sim_s": sim_s, "wall_s": wall, "rtf": sim_s / wall, "ticks": ticks}


def _hover_thrust() -> float:
    from quadpilot.model.airframe import load_airframe
    from quadpilot.model.plant import Plant
    from quadpilot.model.trim import hover_trim

    return float(hover_trim(Plant.from_airframe(load_airframe()), "attitude").u[3])


def bench_realtime(sim_s: float) -> dict:
    server = SitlServer(
        SitlConfig(connection="udpin:127.0.0.1:0", clock="realtime", start="hover",
                   start_ned_m=(0.0, 0.0, -1.0), duration_s=sim_s)
    )  # fmt: skip
    server.start()
    usage = {}

    def serve():
        c0, w0 = time.thread_time(), time.perf_counter()
        server.run()
        usage["cpu_s"], usage["wall_s"] = time.thread_time() - c0, time.perf_counter() - w0

    thread = threading.Thread(target=serve)
    thread.start()
    client = SitlClient(server.address)
    try:
        _fly_hover(client, _hover_thrust(), sim_s - 0.05, timeout_s=5.0)
    finally:
        thread.join(timeout=sim_s + 10)
        client.close()
        server.close()
    return {"sim_s": sim_s, **usage, "cpu_share": usage["cpu_s"] / usage["wall_s"]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--sim-s", type=float, default=60.0, help="simulated seconds (alone, lockstep)"
    )
    parser.add_argument(
        "--realtime-s", type=float, default=5.0, help="simulated seconds at real time"
    )
    args = parser.parse_args()
    alone = bench_alone(args.sim_s)
    lockstep = bench_lockstep(args.sim_s)
    realtime = bench_realtime(args.realtime_s)
    rows = [
        ("alone (fast clock, no client)", f"{alone['rtf']:.1f}x", f"{alone['wall_s']:.2f} s wall"),
        ("lockstep + minimal client", f"{lockstep['rtf']:.1f}x",
         f"{lockstep['wall_s']:.2f} s wall, floor {LOCKSTEP_FLOOR:g}x"),
        ("real time: SITL CPU / wall", f"{100 * realtime['cpu_share']:.1f} %",
         f"{realtime['cpu_s']:.2f} s CPU in {realtime['wall_s']:.2f} s"),
    ]  # fmt: skip
    print(f"{'measurement':32} {'result':>9}  detail")
    for name, result, detail in rows:
        print(f"{name:32} {result:>9}  {detail}")
    out = {
        "alone": alone,
        "lockstep": {
            **lockstep,
            "floor_rtf": LOCKSTEP_FLOOR,
            "meets_floor": lockstep["rtf"] >= LOCKSTEP_FLOOR,
        },
        "realtime": realtime,
        "streams_hz": {
            "ATTITUDE": 100,
            "vision x3": 50,
            "HIGHRES_IMU": 50,
            "LOCAL_POSITION_NED": 10,
        },
        "mavlink": mavlink.WIRE_PROTOCOL_VERSION,
    }
    write_report("out/bench_sitl.json", out)
    return 0 if out["lockstep"]["meets_floor"] else 1


if __name__ == "__main__":
    sys.exit(main())
