"""The main demo: the built-in SITL in lockstep, the descending spiral flown with
the double integrator over MAVLink on 127.0.0.1, the metrics table, plots.

Starts ``python -m sitl`` in a subprocess of its own session (lockstep clock,
hover start high enough that the trajectory never reaches the ground, the
vision system at the loop rate, a free port it reports in sitl-ready.json),
flies the trajectory with ``quadpilot fly``'s loop, lands, and stops the SITL;
Ctrl-C lands first.  Writes into --out, and lists: flight.csv, flight.tlog,
sitl.log, sitl-ready.json, tracking_error.png, track_3d.png, metrics.json.
Same trajectory, integrator, interface, noise and --json options, and the
same metric keys, as ``quadpilot simulate``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import time

from quadpilot.commands.common import (
    add_filter_argument,
    add_flight_arguments,
    add_noise_arguments,
)

HELP = "fly the descending spiral over MAVLink against the built-in SITL (lockstep) and plot it"
CLEARANCE_M = 2.0  # lowest point of the trajectory above the ground
SITL_START_TIMEOUT_S = 600.0  # generous: a cold numba cache on a loaded machine
SITL_SLOW_S = 10.0  # then say what takes the time
SITL_STOP_TIMEOUT_S = 5.0
PROGRESS_EVERY_S = 5.0


def add_arguments(p) -> None:
    add_flight_arguments(p, duration_help="seconds of flight time to track")
    add_filter_argument(p)
    add_noise_arguments(p, "in the SITL's sensors and its wind")
    p.add_argument("--out", default=os.path.join("out", "demo"), metavar="DIR",
                   help="output directory (default: out/demo)")  # fmt: skip


def start_height_m(trajectory_spec: str, duration_s: float) -> float:
    """Height (m, up) at which the trajectory's lowest point is CLEARANCE_M above ground."""
    from quadpilot.reference.base import depth_below_start_m
    from quadpilot.reference.spec import parse_trajectory

    traj = parse_trajectory(trajectory_spec, start_ned_m=(0.0, 0.0, 0.0))
    return depth_below_start_m(traj, duration_s) + CLEARANCE_M


def start_sitl(args, height_m: float, gains, out_dir: str) -> tuple[subprocess.Popen, int]:
    """The SITL subprocess and its UDP port, from the file it writes once it is ready.

    The SITL runs in a session of its own, so a Ctrl-C at the terminal reaches
    only the demo, which lands the flight before it stops the SITL.  Its vision
    system streams at the loop rate, as the in-process simulation measures.
    """
    from quadpilot.errors import UserError

    ready_path = os.path.join(out_dir, "sitl-ready.json")
    log_path = os.path.join(out_dir, "sitl.log")
    if os.path.exists(ready_path):
        os.unlink(ready_path)
    loop_hz = f"{gains.loop_rate_hz:g}"
    cmd = [sys.executable, "-m", "sitl", "--connect", "udpin:127.0.0.1:0", "--clock", "lockstep",
           "--start", "hover", "--start-ned", f"0,0,{-height_m:g}", "--seed", str(args.seed),
           "--noise", args.noise, "--wind", args.noise, "--rate", f"ATTITUDE={loop_hz}",
           "--rate", f"VISION_POSITION_ESTIMATE={loop_hz}", "--rate", f"ODOMETRY={loop_hz}",
           "--ready-file", ready_path, "--log-level", "info"]  # fmt: skip
    if args.airframe:
        cmd += ["--airframe", args.airframe]
    with open(log_path, "w") as log_file:
        proc = subprocess.Popen(cmd, stdout=log_file, stderr=subprocess.STDOUT,
                                start_new_session=True)  # fmt: skip
    started = time.monotonic()
    told = False
    while time.monotonic() - started < SITL_START_TIMEOUT_S:
        if os.path.exists(ready_path):
            with open(ready_path) as f:
                return proc, int(json.load(f)["address"][1])
        if proc.poll() is not None:
            raise UserError(f"the SITL exited with status {proc.returncode} (see {log_path})")
        if not told and time.monotonic() - started > SITL_SLOW_S:
            print(f"demo: the SITL is not ready after {SITL_SLOW_S:g} s; it is at: "
                  f"{_last_line(log_path)} (waiting up to {SITL_START_TIMEOUT_S:g} s)",
                  file=sys.stderr)  # fmt: skip
            told = True
        time.sleep(0.05)
    stop_sitl(proc)
    raise UserError(f"the SITL was not ready within {SITL_START_TIMEOUT_S:g} s (see {log_path})")


def _last_line(path: str) -> str:
    """The last line a log has so far (what a starting process is doing)."""
    with open(path, errors="replace") as f:
        lines = [line.strip() for line in f if line.strip()]
    return lines[-1] if lines else "(nothing logged yet: importing)"


def stop_sitl(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(SITL_STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(SITL_STOP_TIMEOUT_S)


def _progress(duration_s: float):
    state = {"next_s": 0.0}

    def on_tick(loop) -> None:
        row = loop.latest_row()
        if row and loop.t_s + 1e-9 >= state["next_s"]:
            err = sum((row[f"meas_{a}"] - row[f"ref_{a}"]) ** 2 for a in "XYZ") ** 0.5
            shown = f"error {err * 100:6.2f} cm" if loop.state == "tracking" else loop.state
            print(
                f"  t = {loop.t_s:5.1f} / {duration_s:g} s   {shown}", file=sys.stderr, flush=True
            )
            state["next_s"] += PROGRESS_EVERY_S

    return on_tick


def run(args) -> int:
    from quadpilot.commands.fly import report, tune_process
    from quadpilot.designs import load_design
    from quadpilot.estimate.kalman import PAPER_INITIAL_ERROR
    from quadpilot.flight import fly
    from quadpilot.outputs import output_dir
    from quadpilot.plots import write_plots

    wall0 = time.monotonic()
    _, gains = load_design(
        args.airframe, args.gains, interface=args.interface, n_integrators=args.integrators
    )
    height_m = start_height_m(args.trajectory, args.duration)
    output_dir(args.out, "--out")
    what = f"{gains.interface} interface, {gains.n_integrators} integrators, {args.duration:g} s"
    print(f"demo: SITL in lockstep, {args.trajectory} from {height_m:g} m, {what}", file=sys.stderr)
    proc, port = start_sitl(args, height_m, gains, args.out)
    tune_process()
    try:
        result = fly(
            f"udpout:127.0.0.1:{port}", gains, args.trajectory, vehicle="sitl",
            duration_s=args.duration, log_dir=args.out, initial_offset=PAPER_INITIAL_ERROR,
            on_tick=None if args.json else _progress(args.duration), estimator=args.filter,
        )  # fmt: skip
    finally:
        stop_sitl(proc)
    status = report(result, args, f"{gains.interface} {gains.n_integrators}-int over MAVLink")
    paths = write_plots(result.record, args.out)
    summary = {
        "metrics": result.record.metrics(settle_s=args.settle).to_dict(),
        "interface": gains.interface, "integrators": gains.n_integrators,
        "trajectory": args.trajectory, "duration_s": args.duration, "noise": args.noise,
        "seed": args.seed, "start_height_m": height_m, "final_state": str(result.state),
        "transitions": [dataclasses.asdict(tr) for tr in result.transitions],
        "setpoints_sent": result.setpoints_sent, "wall_s": time.monotonic() - wall0,
    }  # fmt: skip
    paths.append(os.path.join(args.out, "metrics.json"))
    with open(paths[-1], "w") as f:
        json.dump(summary, f, indent=2)
    logs = ("flight.csv", "flight.tlog", "sitl.log", "sitl-ready.json")
    paths = [os.path.join(args.out, name) for name in logs] + paths
    if not args.json:
        for path in paths:
            print(f"wrote {path}")
    return status
