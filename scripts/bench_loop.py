"""Flight-loop benchmark: tick compute, loopback latency against a bare pymavlink
echo, and the highest attitude rate sustained without a missed tick.

1. Tick compute (one stacked filter update for position, velocity and attitude + servo
   + predict + the deferred covariance work), median and p99 in µs, with one
   OpenBLAS thread and with one per core, in alternating blocks of one run
   (quadpilot.commands.fly.limit_blas_threads).
2. Latency: this process plays the vehicle on a UDP socket on 127.0.0.1,
   sending VISION_POSITION_ESTIMATE, ODOMETRY and ATTITUDE each period in
   real time; a companion subprocess on one link socket answers each
   ATTITUDE with a hover setpoint, in blocks of BLOCK_TICKS that alternate
   between bare pymavlink (recv_msg / send: the floor, "echo") and the
   FlightLoop, so both meet the same machine weather in one run.  Latency =
   wall time from ATTITUDE sent to the setpoint stamped with its time
   received, median and p99 with a missed tick counted as one full period
   (misses are printed for the loop and the echo); the first block pair
   (start-up) and the first SWITCH_TICKS of each block (the hand-over) are
   not counted.  The loop's own tick time in flight (ATTITUDE decoded to
   setpoint sent and covariance done) comes from its flight log.  The
   companion waits for messages asleep in select (the default) and, in a
   second run, spinning (``fly --busy-poll``): on a small or virtual machine
   waking a sleeping process costs hundreds of µs.
3. Rates: the loop alone at increasing rates; a tick is missed when its
   setpoint has not arrived before the next ATTITUDE is due.

The loop ticks at its gain file's rate (between ticks it answers an ATTITUDE
with the last setpoint), so every rate but GAINS' own flies the same design
made at that rate (``design_gains``, half a second, in the companion before
it connects).

Prints a table and writes out/bench_loop.json.  Usage:
    python scripts/bench_loop.py [--ticks N] [--rates 100,250,...]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import select
import socket
import subprocess
import sys
import time

import numpy as np
from benchjson import write_report

ECHO_HZ = (100.0, 250.0)
RATES_HZ = (100.0, 250.0, 500.0, 1000.0)
MAX_RATE_HZ = 1000.0  # ATTITUDE's ms clock cannot tell faster ticks apart
COMPUTE_TICKS = 5000
COMPUTE_BLOCK = 250  # ticks per thread-count block in the compute bench
SEED = 6
GAINS = "gains/direct-2int.json"
WARMUP_TICKS = 50  # compute bench: first ticks not counted
BLOCK_TICKS = 250  # echo and loop take turns in blocks of this many ticks
SWITCH_TICKS = 10  # first ticks of a block, the hand-over, not counted
SET_ATTITUDE_TARGET, SET_ACTUATOR_CONTROL_TARGET = 82, 139
START_Z_M = -3.0
HEADING_RAD = 0.5  # compute bench: the servo and filter turn by it like any heading
WAIT_NAME = {False: "sleep", True: "spin"}  # busy_poll -> how the companion waits


def _gains(rate_hz: float | None = None):
    """GAINS, or at another ``rate_hz`` the same design made at that rate."""
    from quadpilot.design.pipeline import design_gains, model_of
    from quadpilot.gainfile import load_gains
    from quadpilot.model.airframe import load_airframe

    airframe = load_airframe()
    g = load_gains(GAINS, airframe_hash=airframe.content_hash())
    if rate_hz is None or rate_hz == g.loop_rate_hz:
        return g
    return design_gains(airframe, interface=g.interface, n_integrators=g.n_integrators,
                        heading=g.heading, model=model_of(g), loop_rate_hz=rate_hz,
                        margins=False)  # fmt: skip


def bench_compute(ticks: int, block: int = COMPUTE_BLOCK) -> list[dict]:
    """Per-tick filter + servo time with one OpenBLAS thread and with one per core, in
    alternating blocks of ``block`` ticks within one run, so both meet the same load."""
    from quadpilot.commands.fly import limit_blas_threads
    from quadpilot.control.servo import ServoLaw
    from quadpilot.estimate.kalman import StateEstimator

    g = _gains()
    est, servo = StateEstimator(g), ServoLaw(g)
    est.reset(g.trim_x)
    rng = np.random.default_rng(SEED)
    ref = np.zeros(len(g.tracked_names))
    counts = (1, os.cpu_count())
    times: dict[int, list[float]] = {n: [] for n in counts}
    for k in range(2 * WARMUP_TICKS + ticks):
        threads = counts[(k // block) % 2]
        if k % block == 0:
            limit_blas_threads(threads)
        z = rng.normal(0.0, 1e-3, 9)
        t0 = time.perf_counter()
        # one stacked update, as the autopilot makes when vision, velocity and
        # attitude arrive in the same tick
        est.update(dict(zip(("X", "Y", "Z", "u", "v", "w", "P", "Q", "R"), z)))
        u = servo.command(est.x_dev, ref, HEADING_RAD)
        est.predict(u, HEADING_RAD)
        est.catch_up()
        if k >= 2 * WARMUP_TICKS:
            times[threads].append(time.perf_counter() - t0)
    out = []
    for n in counts:
        us = np.array(times[n]) * 1e6
        out.append({"threads": n, "median_us": float(np.median(us)),
                    "p99_us": float(np.percentile(us, 99)), "ticks": len(us)})  # fmt: skip
    return out


# -- the companion (subprocess) -------------------------------------------------------


def phase_of(k: int, block: int, echo: bool) -> str:
    """Which side answers tick k: with an echo, blocks of ``block`` ticks alternate
    echo, loop, echo, ... so both meet the same machine weather; else all loop."""
    return "echo" if echo and (k // block) % 2 == 0 else "loop"


def counted(k: int, block: int) -> bool:
    """Ticks the statistics use: not the first block pair (start-up) and not the
    first SWITCH_TICKS of a block (the hand-over between echo and loop)."""
    return k >= 2 * block and k % block >= SWITCH_TICKS


def companion(port: int, total_ticks: int, rate_hz: float, block: int, echo: bool,
              busy_poll: bool) -> None:  # fmt: skip
    """Answer ticks 0..total_ticks-1: echo blocks with bare pymavlink, loop blocks
    with the FlightLoop on the same socket; exits at tick ``total_ticks``."""
    from quadpilot.autopilot import Autopilot, SupervisorLimits
    from quadpilot.commands.fly import BLAS_THREADS, limit_blas_threads
    from quadpilot.link.adapter import SetpointAdapter
    from quadpilot.link.connection import VehicleLink
    from quadpilot.link.profiles import SITL
    from quadpilot.link.setpoints import Setpoint, encode
    from quadpilot.loop import FlightLoop

    limit_blas_threads(BLAS_THREADS)
    g = _gains(rate_hz)
    limits = SupervisorLimits(attitude_timeout_s=5.0, vision_timeout_s=5.0)
    autopilot = Autopilot(g, "hold", limits=limits)  # its compiled steps loaded before ticks come
    link = VehicleLink(f"udpout:127.0.0.1:{port}", SITL, busy_poll=busy_poll)
    link.open(heartbeat_timeout_s=10.0)
    conn = link._conn  # the bare pymavlink connection under the link
    hover = Setpoint("direct", tuple(g.trim_u))
    loop = FlightLoop(link, autopilot, adapter=SetpointAdapter(SITL, g.interface, g.input_row))
    period_ms, loop_k0 = 1000.0 / rate_hz, None
    tick_msgs = []  # this tick's vision and velocity, which come before its ATTITUDE
    while True:
        msg = conn.recv_msg()
        if msg is None:
            select.select([conn.fd], [], [], 0.0 if busy_poll else 1.0)
            continue
        if msg.get_type() != "ATTITUDE":
            tick_msgs.append(msg)
            continue
        tick_msgs, msgs = [], [*tick_msgs, msg]
        k = round(msg.time_boot_ms / period_ms)
        if k >= total_ticks:
            break
        if phase_of(k, block, echo) == "echo":
            conn.mav.send(encode(hover, (1, 1), msg.time_boot_ms * 1000))
            continue
        link.push_back(msgs)
        loop_k0 = k if loop_k0 is None else loop_k0
        # until the first tick of the next echo block (the loop holds it unanswered)
        end_k = (k // block + 1) * block if echo else total_ticks
        wall_s = (end_k - k) / rate_hz * 50 + 30
        loop.run((end_k - loop_k0) * period_ms / 1000.0, wall_timeout_s=wall_s)
        if end_k >= total_ticks:
            break
    ticks = loop.record().columns["tick_us"]
    print(json.dumps({"loop_ticks": len(ticks), "tick_us_median": float(np.median(ticks)),
                      "tick_us_p99": float(np.percentile(ticks, 99))}))  # fmt: skip
    loop.close()
    link.close()


# -- the vehicle (this process) -------------------------------------------------------


class FakeVehicle:
    def __init__(self):
        from quadpilot.link.wire import mavlink

        self.M = mavlink
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.vision = mavlink.MAVLink(None, srcSystem=1, srcComponent=197)  # its own component
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.peer = None

    def send(self, msg, mav=None):
        self.sock.sendto(msg.pack(mav or self.mav), self.peer)

    def connect(self, timeout_s=30.0):
        ready, _, _ = select.select([self.sock], [], [], timeout_s)
        if not ready:
            raise RuntimeError("companion did not connect")
        _, self.peer = self.sock.recvfrom(65535)
        self.send(self.heartbeat())

    def heartbeat(self):
        """Armed, in the SITL profile's OFFBOARD (custom mode 1)."""
        return self.M.MAVLink_heartbeat_message(2, 0, 128 | 1, 1, 4, 3)

    def ticks(self, rate_hz: float, n: int) -> np.ndarray:
        """Send n ticks in real time; the latency of each (s), NaN where it was missed."""
        M, period = self.M, 1.0 / rate_hz
        lat = []
        next_t = time.perf_counter() + 0.05
        for k in range(n):
            t_us = round(k * period * 1e6)
            while time.perf_counter() < next_t:
                pass
            if k % round(rate_hz) == 0:  # 1 Hz, as a vehicle does: the loop watches it
                self.send(self.heartbeat())
            vision = M.MAVLink_vision_position_estimate_message(t_us, 0, 0, START_Z_M, 0, 0, 0)
            self.send(vision, self.vision)
            zeros = [0.0] * 6
            self.send(M.MAVLink_odometry_message(
                t_us, 1, 12, 0, 0, START_Z_M, [1, 0, 0, 0], *zeros, [0] * 21, [0] * 21, 0, 0, 0
            ), self.vision)  # fmt: skip
            sent = time.perf_counter()
            self.send(M.MAVLink_attitude_message(t_us // 1000, 0, 0, 0, 0, 0, 0))
            next_t += period
            got = None
            while got is None:
                remaining = next_t - time.perf_counter()
                ready, _, _ = select.select([self.sock], [], [], max(remaining, 0))
                if not ready:
                    break
                if _answers(self.sock.recv(65535), t_us):
                    got = time.perf_counter()
            lat.append(math.nan if got is None else got - sent)
        return np.array(lat)


def _answers(data: bytes, t_us: int) -> bool:
    """Is ``data`` a MAVLink 2 setpoint stamped with this tick's time?  A late answer
    to an earlier tick (still in the socket buffer) must not count as a fast one."""
    if len(data) < 14 or data[0] != 0xFD:
        return False
    msgid = data[7] | data[8] << 8 | data[9] << 16
    payload = data[10:18].ljust(8, b"\0")
    if msgid == SET_ACTUATOR_CONTROL_TARGET:  # time_usec: compare in ATTITUDE's ms
        return round(int.from_bytes(payload, "little") / 1000) == t_us // 1000
    if msgid == SET_ATTITUDE_TARGET:  # time_boot_ms
        return int.from_bytes(payload[:4], "little") == t_us // 1000
    return False


def _stats_ms(lat: np.ndarray, period_s: float) -> dict:
    """Median and p99 over every tick, a missed one counted as a full period late (it
    was answered after the next tick was due, or never), and how many were missed."""
    missed = ~np.isfinite(lat)
    counted = np.where(missed, period_s, lat)
    return {"median_ms": float(np.median(counted) * 1e3),
            "p99_ms": float(np.percentile(counted, 99) * 1e3),
            "missed": int(missed.sum())}  # fmt: skip


def bench_link(rate_hz: float, ticks: int, echo: bool, busy_poll: bool = False) -> dict:
    """One companion run at rate_hz: ``ticks`` counted loop ticks (and as many echo
    ticks, interleaved in blocks), the companion waiting asleep in select or
    (``busy_poll``) spinning."""
    vehicle = FakeVehicle()
    block = BLOCK_TICKS
    # 2 start-up blocks, then whole blocks of counted ticks per phase (even with an echo)
    blocks = 2 + (1 + echo) * math.ceil(ticks / (block - SWITCH_TICKS))
    total = blocks * block
    proc = subprocess.Popen(
        [sys.executable, __file__, "--companion", str(vehicle.port), str(total), str(rate_hz),
         str(block), str(int(echo)), WAIT_NAME[busy_poll]],
        stdout=subprocess.PIPE, text=True, env={**os.environ, "OPENBLAS_NUM_THREADS": "1"},
    )  # fmt: skip
    try:
        vehicle.connect()
        lat = vehicle.ticks(rate_hz, total + 1)[:-1]  # +1: the tick that ends the loop
        out = {"rate_hz": rate_hz, "wait": WAIT_NAME[busy_poll], "block_ticks": block}
        for phase in ("echo", "loop") if echo else ("loop",):
            keep = [counted(k, block) and phase_of(k, block, echo) == phase for k in range(total)]
            out[phase] = _stats_ms(lat[np.array(keep)], 1.0 / rate_hz)
        stdout, _ = proc.communicate(timeout=60)
        out["loop"].update(json.loads(stdout.strip().splitlines()[-1]))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        vehicle.sock.close()
    return out


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--companion":
        port, total, rate, block, echo, wait = sys.argv[2:8]
        companion(
            int(port), int(total), float(rate), int(block), echo == "1", wait == WAIT_NAME[True]
        )
        return 0
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--ticks",
        type=int,
        default=2500,
        help="ticks per latency run; enough for a stable p99 (default: 2500)",
    )
    p.add_argument("--rates", default=",".join(f"{r:g}" for r in RATES_HZ),
                   help=f"attitude rates for the sustained-rate runs, Hz, comma-separated, "
                        f"each in (0, {MAX_RATE_HZ:g}] (default: %(default)s)")  # fmt: skip
    args = p.parse_args()
    if args.ticks < 1:
        p.error(f"--ticks must be a positive number of ticks, got {args.ticks}")
    try:
        rates_hz = [float(r) for r in args.rates.split(",")]
    except ValueError:
        p.error(f"--rates must be numbers separated by commas, got {args.rates!r}")
    if not all(0.0 < r <= MAX_RATE_HZ for r in rates_hz):
        p.error(f"--rates must each be in (0, {MAX_RATE_HZ:g}] Hz, got {args.rates!r}")
    result = {"compute": bench_compute(COMPUTE_TICKS)}
    from quadpilot.commands.fly import BLAS_THREADS, limit_blas_threads

    limit_blas_threads(BLAS_THREADS)
    result["faster_blas_threads"] = min(result["compute"], key=lambda c: c["p99_us"])["threads"]
    result["latency"] = [bench_link(r, args.ticks, True, busy) for busy in WAIT_NAME
                         for r in ECHO_HZ]  # fmt: skip
    for r in result["latency"]:
        e, lp = r["echo"], r["loop"]
        r["added_median_ms"] = lp["median_ms"] - e["median_ms"]
        r["p99_ratio"] = lp["p99_ms"] / e["p99_ms"]
    result["max_sustained_hz"] = {}
    result["rates"] = []
    for busy, wait in WAIT_NAME.items():
        rates = [bench_link(r, args.ticks, False, busy) for r in rates_hz]
        result["rates"] += [{"rate_hz": r["rate_hz"], "wait": wait, "missed": r["loop"]["missed"]}
                            for r in rates]  # fmt: skip
        ok = None  # the highest rate below the first one that missed a tick
        for r in sorted(rates, key=lambda r: r["rate_hz"]):
            if r["loop"]["missed"]:
                break
            ok = r["rate_hz"]
        result["max_sustained_hz"][wait] = ok
    result["loop_blas_threads"] = BLAS_THREADS

    print("tick compute (filter update (9 outputs) + servo + predict)")
    for c in result["compute"]:
        print(f"  BLAS threads {c['threads']}: median {c['median_us']:7.1f} µs  "
              f"p99 {c['p99_us']:7.1f} µs")  # fmt: skip
    print(f"  faster (p99) in this run: {result['faster_blas_threads']} thread(s); "
          f"the loop sets BLAS_THREADS = {BLAS_THREADS}")  # fmt: skip
    print("latency ATTITUDE -> setpoint over loopback (ms); wait: the companion asleep in "
          "select, or spinning (--busy-poll), echo and loop alike")  # fmt: skip
    print("  rate Hz  wait   echo median  echo p99   loop median  loop p99   added median  "
          "p99 ratio  missed loop/echo")  # fmt: skip
    for r in result["latency"]:
        e, lp = r["echo"], r["loop"]
        print(f"  {r['rate_hz']:7g}  {r['wait']:5s}  {e['median_ms']:11.3f}  {e['p99_ms']:8.3f}   "
              f"{lp['median_ms']:11.3f}  {lp['p99_ms']:8.3f}   {r['added_median_ms']:12.3f}  "
              f"{r['p99_ratio']:9.2f}  {lp['missed']}/{e['missed']}")  # fmt: skip
    print(
        "sustained rates (missed ticks after the warm-up): "
        + ", ".join(f"{r['rate_hz']:g} Hz {r['wait']}: {r['missed']}" for r in result["rates"])
    )
    for wait, hz in result["max_sustained_hz"].items():
        print(f"highest attitude rate without a missed tick ({wait}): {hz} Hz")
    write_report("out/bench_loop.json", result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
