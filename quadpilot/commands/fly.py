"""Fly a reference trajectory on a MAVLink vehicle: the companion-computer job.

Connects (pymavlink connection string), waits for the vehicle's heartbeat,
runs the preflight checks (``quadpilot preflight``) and refuses to arm if one
fails unless --force, then follows the vehicle profile (ArduPilot: EKF origin,
GUIDED, arm; PX4: pre-stream, OFFBOARD, arm) and runs the Kalman filter and LQ
servo at the gain file's rate, ticked by the vehicle's ATTITUDE stream.  From
the ground (the default) it takes off to --takeoff-alt, flies the trajectory
for --duration s from there, and lands by its own descent; a vehicle already
hovering (--start hover) is landed by its land mode.  Failsafes: vision lost
→ level hold, then land; estimate outside the box, tilt, rate or sustained
saturation → land; attitude stream lost → stop commanding; disarmed or moved
out of the setpoint mode by someone else, or silent → done.  At the end (or on
Ctrl-C) it lands and waits for the vehicle to disarm.  With --log it writes
flight.tlog (all MAVLink traffic) and flight.csv (one row per tick);
``quadpilot report DIR/flight.csv`` turns the CSV into plots and metrics.
Exits 0 only if the flight tracked to its end (and, from the ground, touched
down).
"""

from __future__ import annotations

import argparse
import gc
import logging
import sys

from quadpilot.commands.common import (
    add_connection_arguments,
    add_filter_argument,
    add_flight_arguments,
    add_preflight_arguments,
    add_reference_arguments,
    non_negative,
    positive,
)

HELP = "fly a trajectory on a MAVLink vehicle (SITL, ArduPilot, PX4) and print tracking metrics"
log = logging.getLogger("quadpilot.fly")
BLAS_THREADS = 1  # scripts/bench_loop.py: one thread is faster for the filter's small matrices


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_flight_arguments(p, duration_help="seconds of the trajectory to fly (after the "
                         "take-off)")  # fmt: skip
    add_filter_argument(p)
    add_connection_arguments(p)
    p.add_argument("--start", choices=("ground", "hover"), default="ground",
                   help="the vehicle rests on the ground: take off first, land by our "
                        "descent (default); or it already hovers where the trajectory "
                        "starts (a SITL started at hover)")  # fmt: skip
    add_reference_arguments(p)
    p.add_argument("--liftoff-delay", type=non_negative, metavar="S",
                   help="from the ground: seconds to wait after arming before climbing, "
                        "while the vehicle's motors spool up (default: the vehicle's; "
                        "ardupilot 3, measured; px4 and sitl 0)")  # fmt: skip
    add_vision_timeout_argument(p)
    p.add_argument("--vision-latency-ms", type=non_negative, default=0.0, metavar="MS",
                   help="how late vision arrives after its capture time: each sample is "
                        "fused at its timestamp that far behind now (default: 0, on "
                        "arrival)")  # fmt: skip
    p.add_argument("--log", metavar="DIR", help="write DIR/flight.tlog and DIR/flight.csv")
    p.add_argument("--force", action="store_true",
                   help="arm even if a preflight check fails (you were told why)")  # fmt: skip
    add_preflight_arguments(p, "--preflight-window")
    p.add_argument("--forward-vision", action="store_true",
                   help="relay VISION_POSITION_ESTIMATE from --vision-id to the FC")  # fmt: skip
    p.add_argument("--busy-poll", action="store_true",
                   help="spin on the link instead of sleeping between messages: lowest "
                        "latency, for a companion with a spare core (uses it fully)")  # fmt: skip


def add_vision_timeout_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--vision-timeout", type=positive, default=0.5, metavar="S",
                   help="vision silence before the level-hold failsafe (default: 0.5)")  # fmt: skip


def limit_blas_threads(n: int) -> bool:
    """Set numpy's OpenBLAS thread count at run time (True if the library was found)."""
    import ctypes
    import glob
    import os

    import numpy as np

    libdir = os.path.join(os.path.dirname(np.__file__), os.pardir, "numpy.libs")
    for path in glob.glob(os.path.join(libdir, "*openblas*")):
        lib = ctypes.CDLL(path)
        for name in ("scipy_openblas_set_num_threads64_", "openblas_set_num_threads"):
            if hasattr(lib, name):
                getattr(lib, name)(int(n))
                return True
    return False


def tune_process() -> None:
    """One BLAS thread, and what start-up allocated frozen out of the garbage collector
    (a full collection in flight then walks only what the flight itself allocates)."""
    limit_blas_threads(BLAS_THREADS)
    gc.collect()
    gc.freeze()


def report(result, args, name: str, from_ground: bool = False) -> int:
    """Print the metrics of a finished flight; 0 if it tracked to its end (and, from the
    ground, touched down), else 1."""
    from quadpilot.commands.common import print_metrics
    from quadpilot.flightlog import FlightLogError

    try:
        metrics = result.record.metrics(settle_s=args.settle)
    except FlightLogError as exc:  # it never flew the trajectory: say how it ended
        print_metrics(name, None, args.json, result.transitions, result.counters)
        print(f"flight did not track its trajectory ({exc}): {result.end_reason}",
              file=sys.stderr)  # fmt: skip
        return 1
    print_metrics(name, metrics, args.json, result.transitions, result.counters,
                  result.record.meta.get("input_units"))  # fmt: skip
    if not result.tracked_to_end:
        print(f"flight did not track to its end: {result.end_reason}", file=sys.stderr)
        return 1
    if from_ground and not result.landed:
        print(f"flight tracked but did not touch down: ended {result.state}", file=sys.stderr)
        return 1
    return 0


def run(args) -> int:
    from quadpilot.autopilot import SupervisorLimits
    from quadpilot.commands.common import print_checks
    from quadpilot.designs import load_design
    from quadpilot.errors import UserError
    from quadpilot.flight import fly, profile_named
    from quadpilot.link.startup import StartupConfig
    from quadpilot.loop import LoopConfig
    from quadpilot.model.inputs import attitude_loop_params
    from quadpilot.outputs import output_dir
    from quadpilot.reference.plan import Takeoff
    from quadpilot.reference.shaping import limits_for

    profile = profile_named(args.vehicle)
    if args.interface is not None and not profile.supports(args.interface):
        raise UserError(f"--interface {args.interface}: {profile.name} does not accept it")
    designed_for = profile.interfaces[0] if args.gains is None else None
    airframe, gains = load_design(
        args.airframe, args.gains, interface=args.interface or designed_for,
        n_integrators=args.integrators,
    )  # fmt: skip
    if not profile.supports(gains.interface):
        raise UserError(f"--gains {args.gains}: a {gains.interface} design; {profile.name} "
                        f"takes {' or '.join(profile.interfaces)} setpoints")  # fmt: skip
    # The SITL has no yaw-gain parameter: its emulated loop's gain is the airframe's.
    yaw_gain_1_s = attitude_loop_params(airframe).angle_gain_1_s
    config = LoopConfig(startup=StartupConfig(yaw_gain_1_s=yaw_gain_1_s),
                        forward_vision=args.forward_vision)  # fmt: skip
    takeoff = None
    if args.start == "ground":
        wait_s = profile.liftoff_delay_s if args.liftoff_delay is None else args.liftoff_delay
        takeoff = Takeoff(altitude_m=args.takeoff_alt, ground_wait_s=wait_s)
    if args.log:
        output_dir(args.log, "--log")
    tune_process()
    result = fly(
        args.connect, gains, args.trajectory, vehicle=profile, duration_s=args.duration,
        log_dir=args.log, limits=SupervisorLimits(vision_timeout_s=args.vision_timeout),
        takeoff=takeoff,
        reference_limits=limits_for(gains, tilt_limit_rad=args.tilt_limit,
                                    horizontal_speed_m_s=args.max_speed),
        fusion_delay_s=args.vision_latency_ms * 1e-3,
        config=config, vehicle_id=args.vehicle_id, vision_id=args.vision_id,
        preflight_window_s=args.preflight_window, on_preflight=print_checks, force=args.force,
        busy_poll=args.busy_poll, signing_key=args.signing_key, estimator=args.filter,
    )  # fmt: skip
    return report(result, args, f"{gains.interface} {gains.n_integrators}-int over MAVLink",
                  from_ground=args.start == "ground")  # fmt: skip
