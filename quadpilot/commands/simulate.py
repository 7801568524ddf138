"""Fly a reference trajectory in one process: the nonlinear model at 1 ms
physics, the discrete Kalman filter and LQ servo at the loop rate, the
filter started with the paper's initial error.  Prints the tracking metrics
(or, with --json, exactly one JSON object with them on stdout); exits 1,
naming the failsafe, if the autopilot's supervisor ended the flight early.
"""

from __future__ import annotations

import argparse
import sys

from quadpilot.commands.common import (
    add_flight_arguments,
    add_noise_arguments,
    non_negative,
    positive,
)

HELP = "fly a trajectory on the nonlinear model in one process and print tracking metrics"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_flight_arguments(p, duration_help="simulated seconds")
    add_noise_arguments(p, "in the simulated sensors and the plant")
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
    from quadpilot.model import state as S
    from quadpilot.reference.spec import parse_trajectory

    airframe, gains = load_design(
        args.airframe, args.gains, interface=args.interface, n_integrators=args.integrators
    )
    trajectory = parse_trajectory(args.trajectory, start_ned_m=gains.trim_x[S.POS])
    vehicle = airframe.scaled(mass=args.mass_scale, inertia=args.inertia_scale)
    noise = None
    if args.noise == "paper":
        noise = NoiseSettings.paper(gains, args.seed, args.gust_scale)
    record = simulate_closed_loop(
        gains, trajectory, duration_s=args.duration, airframe=vehicle, noise=noise
    )
    name = f"{args.interface} {args.integrators}-int"
    print_metrics(name, record.metrics(settle_s=args.settle), args.json)
    if not record.tracked_to_end:
        ended = record.transitions[-1]
        print(f"flight did not track to its end: t = {ended.t_s:.2f} s: {ended.reason}",
              file=sys.stderr)  # fmt: skip
        return 1
    return 0
