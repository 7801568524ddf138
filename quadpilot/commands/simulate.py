"""Fly a reference trajectory in one process: the nonlinear model at 1 ms
physics, the discrete Kalman filter and LQ servo at the loop rate, the
filter started with the paper's initial error.  Prints the tracking metrics
(or, with --json, exactly one JSON object with them on stdout).
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from quadpilot.reference.spec import TRAJECTORY_HELP

HELP = "fly a trajectory on the nonlinear model in one process and print tracking metrics"


def positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text!r}")
    return value


def non_negative(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return value


def add_flight_arguments(p: argparse.ArgumentParser) -> None:
    """Options shared by every command that flies a trajectory."""
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = TRAJECTORY_HELP
    p.add_argument("--trajectory", default="spiral", metavar="SPEC",
                   help="reference trajectory (default: spiral; kinds below)")  # fmt: skip
    p.add_argument("--integrators", type=int, choices=(0, 1, 2), default=2,
                   help="servo integrators (default: 2, the double integrator)")  # fmt: skip
    p.add_argument("--interface", choices=("direct", "attitude"), default="direct",
                   help="direct pilot commands (the paper's) or attitude setpoints")  # fmt: skip
    p.add_argument("--noise", choices=("none", "paper"), default="none",
                   help="paper: sensor errors and gusts as seeded white noise")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="noise seed (default: 0)")
    p.add_argument("--duration", type=positive, default=30.0, metavar="S",
                   help="simulated seconds (default: 30)")  # fmt: skip
    p.add_argument("--airframe", help="airframe TOML file (default: the shipped Hummingbird)")
    p.add_argument("--gains", metavar="FILE",
                   help="gain file to fly (default: designed now for the airframe)")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print one JSON object of metrics")
    add_settle_argument(p)


def add_settle_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--settle", type=non_negative, default=None, metavar="S",
                   help="start the steady window S seconds in, instead of after the "
                        "transient (use with --noise, where the error may never stay "
                        "below 1 cm)")  # fmt: skip


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_flight_arguments(p)
    p.add_argument("--mass-scale", type=positive, default=1.0, metavar="S",
                   help="fly a vehicle with S times the design mass (default: 1)")  # fmt: skip
    p.add_argument("--inertia-scale", type=positive, default=1.0, metavar="S",
                   help="fly a vehicle with S times the design inertia (default: 1)")  # fmt: skip


def load_design(args):
    """(airframe, gains) for the flight options; user errors become UserError."""
    from quadpilot.cli import UserError
    from quadpilot.design.pipeline import design_gains
    from quadpilot.gainfile import GainFileError, load_gains
    from quadpilot.model.airframe import AirframeError, load_airframe

    try:
        airframe = load_airframe(args.airframe)
        if args.gains:
            gains = load_gains(args.gains, airframe_hash=airframe.content_hash())
            if gains.interface != args.interface or gains.n_integrators != args.integrators:
                raise UserError(
                    f"gain file {args.gains} is {gains.interface} with "
                    f"{gains.n_integrators} integrators, but --interface {args.interface} "
                    f"--integrators {args.integrators} was asked for"
                )
        else:
            gains = design_gains(airframe, interface=args.interface, n_integrators=args.integrators)
    except (AirframeError, GainFileError) as exc:
        raise UserError(str(exc)) from None
    return airframe, gains


def parse_reference(spec: str, start_ned_m):
    from quadpilot.cli import UserError
    from quadpilot.reference.spec import TrajectoryError, parse_trajectory

    try:
        return parse_trajectory(spec, start_ned_m=start_ned_m)
    except TrajectoryError as exc:
        raise UserError(str(exc)) from None


def run(args) -> int:
    from quadpilot.closedloop import NoiseSettings, simulate_closed_loop
    from quadpilot.metrics import format_table
    from quadpilot.model import state as S

    airframe, gains = load_design(args)
    trajectory = parse_reference(args.trajectory, gains.trim_x[S.POS])
    vehicle = airframe.scaled(mass=args.mass_scale, inertia=args.inertia_scale)
    noise = NoiseSettings.paper(gains, args.seed) if args.noise == "paper" else None
    record = simulate_closed_loop(
        gains, trajectory, duration_s=args.duration, airframe=vehicle, noise=noise
    )
    metrics = record.metrics(settle_s=args.settle)
    if args.json:
        json.dump(metrics.to_dict(), sys.stdout)
        sys.stdout.write("\n")
    else:
        name = f"{args.interface} {args.integrators}-int"
        print(format_table({name: metrics}))
    return 0
