"""Fly a reference trajectory on a MAVLink vehicle: the companion-computer job.

Connects (pymavlink connection string), waits for the vehicle's heartbeat,
runs the preflight checks (``quadpilot preflight``) and refuses to arm if one
fails unless --force, then follows the vehicle profile (ArduPilot: EKF origin,
GUIDED, arm; PX4: arm, 1.5 s pre-stream, OFFBOARD) and runs the Kalman filter
and LQ servo at the gain file's rate, ticked by the vehicle's ATTITUDE
stream.  Failsafes: vision lost → level hold, then land; estimate outside the
box → land; attitude stream lost → stop commanding; disarmed by someone else
→ done.  At the end (or on Ctrl-C) it lands and waits for the vehicle to
disarm.  With --log it writes flight.tlog (all MAVLink traffic) and
flight.csv (one row per tick); ``quadpilot report DIR/flight.csv`` turns the
CSV into plots and metrics.  Exits 0 only if the flight tracked to its end.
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
    positive,
)

HELP = "fly a trajectory on a MAVLink vehicle (SITL, ArduPilot, PX4) and print tracking metrics"
log = logging.getLogger("quadpilot.fly")
BLAS_THREADS = 1  # scripts/bench_loop.py: one thread is faster for the filter's small matrices


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_flight_arguments(p, duration_help="seconds of flight time to track")
    add_filter_argument(p)
    add_connection_arguments(p)
    add_vision_timeout_argument(p)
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


def report(result, args, name: str) -> int:
    """Print the metrics of a finished flight; 0 if it tracked to its end, else 1."""
    from quadpilot.commands.common import print_metrics

    print_metrics(name, result.record.metrics(settle_s=args.settle), args.json,
                  result.transitions)  # fmt: skip
    if result.tracked_to_end:
        return 0
    print(f"flight did not track to its end: {result.end_reason}", file=sys.stderr)
    return 1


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

    profile = profile_named(args.vehicle)
    if not profile.supports(args.interface):
        raise UserError(f"--interface {args.interface}: {profile.name} does not accept it")
    airframe, gains = load_design(
        args.airframe, args.gains, interface=args.interface, n_integrators=args.integrators
    )
    # The SITL has no yaw-gain parameter: its emulated loop's gain is the airframe's.
    yaw_gain_1_s = attitude_loop_params(airframe).angle_gain_1_s
    config = LoopConfig(startup=StartupConfig(yaw_gain_1_s=yaw_gain_1_s),
                        forward_vision=args.forward_vision)  # fmt: skip
    if args.log:
        output_dir(args.log, "--log")
    tune_process()
    result = fly(
        args.connect, gains, args.trajectory, vehicle=profile, duration_s=args.duration,
        log_dir=args.log, limits=SupervisorLimits(vision_timeout_s=args.vision_timeout),
        config=config, vehicle_id=args.vehicle_id, vision_id=args.vision_id,
        preflight_window_s=args.preflight_window, on_preflight=print_checks, force=args.force,
        busy_poll=args.busy_poll, estimator=args.filter,
    )  # fmt: skip
    return report(result, args, f"{args.interface} {args.integrators}-int over MAVLink")
