"""Fly a reference trajectory in one process: the nonlinear model at 1 ms
physics, the discrete Kalman filter and LQ servo at the loop rate, the
filter started with the paper's initial error.  From hover (the paper's
start) or from the ground (--start ground: take off to --takeoff-alt, fly
the trajectory, descend and touch down).  Prints the tracking metrics over
the trajectory (or, with --json, exactly one JSON object with them on
stdout); exits 1, naming the reason, if the supervisor ended the flight
early or a flight from the ground did not touch down.
"""

from __future__ import annotations

import argparse
import math
import sys

from quadpilot.commands.common import (
    add_filter_argument,
    add_flight_arguments,
    add_noise_arguments,
    add_reference_arguments,
    at_most,
    degrees,
    non_negative,
    positive,
)

HELP = "fly a trajectory on the nonlinear model in one process and print tracking metrics"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_flight_arguments(p, duration_help="simulated seconds on the trajectory")
    add_reference_arguments(p)
    add_filter_argument(p)
    add_noise_arguments(p, "in the simulated sensors and the plant")
    p.add_argument("--start", choices=("hover", "ground"), default="hover",
                   help="hover at the start point (the paper's), or rest on the ground "
                        "Z = 0 and take off first (default: hover)")  # fmt: skip
    p.add_argument("--start-yaw", type=degrees, default=0.0, metavar="DEG",
                   help="the vehicle's heading at the start, from north (default: 0)")  # fmt: skip
    p.add_argument("--vision-latency-ms", type=at_most(1000.0, "ms", non_negative),
                   default=0.0, metavar="MS",
                   help="vision position and velocity arrive this late, stamped with their "
                        "capture time (default: 0; at most 1000, as the SITL's "
                        "VIS_LATENCY_MS)")  # fmt: skip
    p.add_argument("--no-latency-compensation", action="store_true",
                   help="fuse vision on arrival instead of at its capture time")  # fmt: skip
    p.add_argument("--fc-loop", metavar="NAME|FILE",
                   help="attitude interface: the flight controller's loop that flies the "
                        "setpoints: emulated (the airframe's), ardupilot, px4, or an FC-loop "
                        "file (default: emulated)")  # fmt: skip
    p.add_argument("--mass-scale", type=positive, default=1.0, metavar="S",
                   help="fly a vehicle with S times the design mass (default: 1)")  # fmt: skip
    p.add_argument("--inertia-scale", type=positive, default=1.0, metavar="S",
                   help="fly a vehicle with S times the design inertia (default: 1)")  # fmt: skip
    p.add_argument("--gust-scale", type=non_negative, default=1.0, metavar="S",
                   help="with --noise paper: S times the paper's gusts (default: 1)")  # fmt: skip


def run(args) -> int:
    from quadpilot.closedloop import NoiseSettings, simulate_closed_loop
    from quadpilot.commands.common import print_metrics
    from quadpilot.designs import load_design
    from quadpilot.errors import UserError
    from quadpilot.metrics import MetricsError
    from quadpilot.model.fc_loop import resolve_fc_loop
    from quadpilot.reference.plan import Takeoff
    from quadpilot.reference.shaping import limits_for
    from quadpilot.reference.spec import parse_trajectory

    airframe, gains = load_design(
        args.airframe, args.gains, interface=args.interface, n_integrators=args.integrators
    )
    parse_trajectory(args.trajectory)  # a bad spec fails here, before the flight
    compensated = args.vision_latency_ms > 0 and not args.no_latency_compensation
    if args.filter == "steady" and compensated:
        raise UserError(
            "--filter steady fuses on arrival: late vision compensated at its "
            "capture time needs --filter full (or --no-latency-compensation)"
        )
    vehicle = airframe.scaled(mass=args.mass_scale, inertia=args.inertia_scale)
    if args.fc_loop is not None and gains.interface != "attitude":
        raise UserError("--fc-loop: the direct interface commands the rotors, no FC loop flies it")
    fc_loop = None if args.fc_loop is None else resolve_fc_loop(args.fc_loop, vehicle)
    noise = None
    if args.noise == "paper":
        noise = NoiseSettings.paper(gains, args.seed, args.gust_scale)
    record = simulate_closed_loop(
        gains, args.trajectory, duration_s=args.duration, airframe=vehicle, noise=noise,
        start=args.start, start_yaw_rad=args.start_yaw,
        takeoff=Takeoff(altitude_m=args.takeoff_alt),
        reference_limits=limits_for(gains, tilt_limit_rad=args.tilt_limit,
                                    horizontal_speed_m_s=args.max_speed),
        vision_latency_s=args.vision_latency_ms * 1e-3,
        latency_compensation=not args.no_latency_compensation, estimator=args.filter,
        fc_loop=fc_loop,
    )  # fmt: skip
    name = f"{gains.interface} {gains.n_integrators}-int"
    try:
        print_metrics(name, record.metrics(settle_s=args.settle), args.json,
                      input_units=gains.input_units)  # fmt: skip
    except MetricsError:  # an early end (lost in the take-off) may leave nothing to rate
        if record.tracked_to_end:
            raise
    if args.start == "ground" and not args.json:
        print(record.phases_summary())
    if not record.tracked_to_end:
        ended = record.transitions[-1]
        print(f"flight did not track to its end: t = {ended.t_s:.2f} s: {ended.reason}",
              file=sys.stderr)  # fmt: skip
        return 1
    if args.start == "ground" and not record.landed:
        print(f"no touchdown within {math.ceil(record.t_s[-1])} s of flight", file=sys.stderr)
        return 1
    return 0
