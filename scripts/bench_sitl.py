"""Benchmark the SITL: the real closed loop in lockstep, the SITL alone, CPU at real time.

1. closed loop: ``python -m sitl --clock lockstep`` and ``quadpilot fly`` as
   processes, the demo's flight (spiral from hover, ATTITUDE, vision and
   ODOMETRY at the 100 Hz loop rate, no preflight, logging as the demo
   does); simulated seconds per wall second from the flight's .tlog: the
   ATTITUDE clock against the log's wall stamps from 1 s to --sim-s of
   simulated time (start-up and landing left out).  Median (min, max) of
   --repeats flights; each ``--source DIR`` (a checkout, e.g. an older
   commit's worktree) is timed with this interpreter, flights interleaved so
   every source meets the same load (goal: 40x).  Per tick of the window,
   medians over the flights: each process's time on a core and runnable but
   waiting for one (the scheduler's accounting, sampled during the flight)
   and, from the .tlog's wall stamps, where the wall time goes: the flying
   side from ATTITUDE in to setpoint out, the SITL from setpoint out to the
   next tick's first message in (wake-ups included), and that tick's
   telemetry until its ATTITUDE is in (the setpoint is stamped once sent: a
   SITL woken on the flying side's core may run first, and count there);
2. lockstep with a constant client: a minimal client (sitl.client) answers
   every ATTITUDE with a hover SET_ATTITUDE_TARGET — the SITL's own ceiling
   in lockstep (an upper bound of 1);
3. alone: clock "fast", no client, as fast as the process goes;
4. real time: the SITL in a thread for a few simulated seconds with the same
   client streaming setpoints; CPU = the SITL thread's CPU time / wall time.

Prints a table and writes out/bench_sitl.json with the machine's load.  Usage:
    python scripts/bench_sitl.py [--sim-s 60] [--repeats 3]
                                 [--source DIR ...] [--realtime-s 5]
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from benchjson import write_report

from sitl.client import SitlClient
from sitl.config import SitlConfig
from sitl.server import SitlServer
from sitl.wire import mavlink

ROOT = Path(__file__).resolve().parent.parent
CLOSED_LOOP_GOAL = 40.0
LOOP_HZ = 100  # the committed gain files' rate
WINDOW_FROM_S = 1.0  # the closed loop's timing starts at this simulated time
START_NED = "0,0,-6"  # the spiral's lowest point stays above the ground for 60 s
SITL_START_BOUND_S = 600.0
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


def _start_sitl(cmd: list[str], env: dict, cwd: Path) -> tuple[subprocess.Popen, int]:
    """A SITL subprocess and the port from its "listening on" log line."""
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, env=env, cwd=cwd)
    deadline = time.monotonic() + SITL_START_BOUND_S
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line and proc.poll() is not None:
            break
        found = re.search(r"listening on 127\.0\.0\.1:(\d+)", line)
        if found:
            threading.Thread(target=proc.stderr.read, daemon=True).start()
            return proc, int(found.group(1))
    proc.kill()
    raise RuntimeError(f"the SITL from {cwd} did not report its port")


def _from_hover(source: Path, env: dict) -> list[str]:
    """``--start hover`` where the source's fly has it (it starts from the ground by
    default); older sources start in hover without it."""
    shown = subprocess.run([sys.executable, "-m", "quadpilot", "fly", "--help"], env=env,
                           cwd=source, capture_output=True, text=True).stdout  # fmt: skip
    return ["--start", "hover"] if "--start {ground,hover}" in shown else []


class _CpuSampler:
    """(wall s since the epoch, s on a core, s runnable waiting for one) of processes'
    main threads, from the scheduler's own accounting (/proc/PID/schedstat, ns),
    read every SAMPLE_S."""

    SAMPLE_S = 0.02

    def __init__(self, pids: dict[str, int]):
        self.pids, self.samples = pids, {name: [] for name in pids}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.SAMPLE_S):
            for name, pid in self.pids.items():
                try:
                    with open(f"/proc/{pid}/schedstat") as f:
                        on_cpu_ns, waiting_ns = f.read().split()[:2]
                except OSError:
                    continue  # exited
                self.samples[name].append((time.time(), int(on_cpu_ns) * 1e-9,
                                           int(waiting_ns) * 1e-9))  # fmt: skip

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()

    def seconds(self, name: str, w0: float, w1: float) -> tuple[float, float]:
        """(on a core, waiting for one) in s between wall times w0 and w1 (interpolated)."""
        wall, cpu, wait = zip(*self.samples[name], strict=True)
        return tuple(float(np.interp(w1, wall, v) - np.interp(w0, wall, v)) for v in (cpu, wait))


SETPOINTS = ("SET_ACTUATOR_CONTROL_TARGET", "SET_ATTITUDE_TARGET")


def _tick_breakdown(events: list[tuple[float, str]]) -> dict:
    """Median wall µs per tick from the .tlog's (wall s, type) records of the window:
    ATTITUDE in -> setpoint out, setpoint out -> next tick's first message in, and
    that message -> the next ATTITUDE in (our HEARTBEAT left out)."""
    ticks = [i for i, (_, kind) in enumerate(events) if kind == "ATTITUDE"]
    fly, sitl, telemetry = [], [], []
    for i0, i1 in zip(ticks, ticks[1:]):
        tick = events[i0 + 1 : i1 + 1]
        sent = next((w for w, kind in tick if kind in SETPOINTS), None)
        if sent is None:
            continue
        first = next(w for w, kind in tick if w >= sent and kind not in (*SETPOINTS, "HEARTBEAT"))
        fly.append(sent - events[i0][0])
        sitl.append(first - sent)
        telemetry.append(events[i1][0] - first)
    return {name: 1e6 * statistics.median(v) for name, v in (
        ("attitude_to_setpoint_us", fly), ("setpoint_to_next_telemetry_us", sitl),
        ("telemetry_to_attitude_us", telemetry))}  # fmt: skip


def _fly_rtf(source: Path, sim_s: float, log_dir: str) -> dict:
    """One `quadpilot fly` of ``sim_s`` against a fresh lockstep SITL: simulated s per
    wall s from its .tlog, the ATTITUDE clock (simulated) against the log's wall
    stamps, over 1 s to ``sim_s`` of the vehicle's clock (start-up and landing left
    out), and the per-tick breakdown of that window."""
    env = {**os.environ, "PYTHONPATH": str(source)}
    rate = [f"{name}={LOOP_HZ}" for name in ("ATTITUDE", "VISION_POSITION_ESTIMATE", "ODOMETRY")]
    sitl_cmd = [sys.executable, "-m", "sitl", "--connect", "udpin:127.0.0.1:0", "--lockstep",
                "--start", "hover", "--start-ned", START_NED, "--log-level", "info",
                *[arg for r in rate for arg in ("--rate", r)]]  # fmt: skip
    from_hover = _from_hover(source, env)
    sitl, port = _start_sitl(sitl_cmd, env, source)
    try:
        fly = subprocess.Popen(
            [sys.executable, "-m", "quadpilot", "fly", "--connect", f"udpout:127.0.0.1:{port}",
             "--gains", str(source / "gains" / "direct-2int.json"), "--trajectory", "spiral",
             *from_hover,
             "--duration", f"{sim_s:g}", "--preflight-window", "0", "--json", "--log", log_dir],
            env=env, cwd=source, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        cpu = _CpuSampler({"fly": fly.pid, "sitl": sitl.pid})
        _, stderr = fly.communicate()
        cpu.stop()
        if fly.returncode != 0:
            raise RuntimeError(f"fly from {source} exited {fly.returncode}: {stderr}")
    finally:
        sitl.terminate()
        sitl.wait(timeout=10)
    from pymavlink import mavutil  # after sitl.wire chose MAVLink 2

    log = mavutil.mavlink_connection(os.path.join(log_dir, "flight.tlog"))
    ticks = []  # (wall s, simulated s)
    events = []  # (wall s, type) of the window
    while (msg := log.recv_match()) is not None:
        kind = msg.get_type()
        if kind == "ATTITUDE":
            in_window = WINDOW_FROM_S <= msg.time_boot_ms * 1e-3 <= sim_s
            if in_window:
                ticks.append((msg._timestamp, msg.time_boot_ms * 1e-3))
        if ticks and in_window:
            events.append((msg._timestamp, kind))
    log.close()
    (w0, s0), (w1, s1) = ticks[0], ticks[-1]
    n = len(ticks) - 1
    return {"rtf": (s1 - s0) / (w1 - w0), "wall_us_per_tick": 1e6 * (w1 - w0) / n,
            **{f"{name}_{what}_us_per_tick": 1e6 * seconds / n
               for name in ("fly", "sitl")
               for what, seconds in zip(("cpu", "runqueue"), cpu.seconds(name, w0, w1))},
            **_tick_breakdown(events)}  # fmt: skip


def bench_closed_loop(sources: list[Path], sim_s: float, repeats: int) -> dict:
    """Per source: simulated s per wall s of the closed loop and the per-tick breakdown
    (medians over the flights), flights interleaved."""
    flights: dict[Path, list[dict]] = {source: [] for source in sources}
    with tempfile.TemporaryDirectory() as tmp:
        for source in sources:  # compile (or load) each source's kernels before timing
            _fly_rtf(source, 2 * WINDOW_FROM_S, tmp)
        for _ in range(repeats):
            for source in sources:
                flights[source].append(_fly_rtf(source, sim_s, tmp))
    out = {}
    for source, runs in flights.items():
        rtf = [run["rtf"] for run in runs]
        per_tick = {key: statistics.median(run[key] for run in runs)
                    for key in runs[0] if key != "rtf"}  # fmt: skip
        out[str(source)] = {"rtf_median": statistics.median(rtf), "rtf_min": min(rtf),
                            "rtf_max": max(rtf), "rtf": rtf, "per_tick": per_tick}  # fmt: skip
    return out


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
        "--sim-s",
        type=float,
        default=60.0,
        help="simulated seconds (closed loop, alone, lockstep)",
    )
    parser.add_argument("--repeats", type=int, default=3, help="closed-loop flights per source")
    parser.add_argument(
        "--source",
        type=Path,
        action="append",
        default=[],
        help="checkout to time the closed loop of, repeatable (default: this)",
    )
    parser.add_argument(
        "--realtime-s", type=float, default=5.0, help="simulated seconds at real time"
    )
    args = parser.parse_args()  # fmt: skip
    sources = [s.resolve() for s in args.source] or [ROOT]
    closed = bench_closed_loop(sources, args.sim_s, args.repeats)
    lockstep = bench_lockstep(args.sim_s)
    alone = bench_alone(args.sim_s)
    realtime = bench_realtime(args.realtime_s)
    rows = [(f"closed loop, fly + SITL ({Path(src).name})", f"{c['rtf_median']:.1f}x",
             f"min {c['rtf_min']:.1f}, max {c['rtf_max']:.1f}, goal {CLOSED_LOOP_GOAL:g}x")
            for src, c in closed.items()]  # fmt: skip
    rows += [(f"  per tick ({Path(src).name})", f"{c['per_tick']['wall_us_per_tick']:.0f} us",
              "CPU fly {fly_cpu_us_per_tick:.0f}, SITL {sitl_cpu_us_per_tick:.0f} us "
              "(waiting for a core {fly_runqueue_us_per_tick:.0f}, "
              "{sitl_runqueue_us_per_tick:.0f}); wall: "
              "ATTITUDE->setpoint {attitude_to_setpoint_us:.0f}, setpoint->telemetry "
              "{setpoint_to_next_telemetry_us:.0f}, telemetry->ATTITUDE "
              "{telemetry_to_attitude_us:.0f} us".format(**c["per_tick"]))
             for src, c in closed.items()]  # fmt: skip
    rows += [
        ("lockstep + constant client", f"{lockstep['rtf']:.1f}x",
         f"{lockstep['wall_s']:.2f} s wall (the SITL's ceiling)"),
        ("alone (fast clock, no client)", f"{alone['rtf']:.1f}x", f"{alone['wall_s']:.2f} s wall"),
        ("real time: SITL CPU / wall", f"{100 * realtime['cpu_share']:.1f} %",
         f"{realtime['cpu_s']:.2f} s CPU in {realtime['wall_s']:.2f} s"),
    ]  # fmt: skip
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores")
    print(f"{'measurement':40} {'result':>9}  detail")
    for name, result, detail in rows:
        print(f"{name:40} {result:>9}  {detail}")
    out = {
        "closed_loop": {"sources": closed, "window_s": [WINDOW_FROM_S, args.sim_s],
                        "repeats": args.repeats, "loop_hz": LOOP_HZ,
                        "goal_rtf": CLOSED_LOOP_GOAL},
        "lockstep_constant_client": lockstep, "alone": alone, "realtime": realtime,
        "mavlink": mavlink.WIRE_PROTOCOL_VERSION,
    }  # fmt: skip
    write_report("out/bench_sitl.json", out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
