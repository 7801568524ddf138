"""Check a MAVLink vehicle before flight: autopilot, thrust semantics, timeouts,
hover thrust, vision settings, position estimate and streams (quadpilot/preflight.py).

Prints one row per check — PASS, FAIL (with the parameter and value to set)
or SKIP — and exits 0 only if none failed.  It sends no setpoints and does
not arm; on ArduPilot it sends SET_GPS_GLOBAL_ORIGIN (only the first counts).
"""

from __future__ import annotations

import argparse

HELP = "check a vehicle's parameters and streams against a gain file before flying"
DEFAULT_WINDOW_S = 2.0


def add_preflight_arguments(p: argparse.ArgumentParser) -> None:
    """The sampling window (shared with fly)."""
    p.add_argument("--window", type=float, default=DEFAULT_WINDOW_S, metavar="S",
                   help="seconds of the vehicle's clock to sample the streams; 0 skips "
                        f"them (default: {DEFAULT_WINDOW_S:g})")  # fmt: skip


def add_arguments(p: argparse.ArgumentParser) -> None:
    from quadpilot.commands.fly import add_connection_arguments

    add_connection_arguments(p, vehicle_default=None)
    p.add_argument("--gains", metavar="FILE",
                   help="gain file to check against (default: attitude, 2 integrators, "
                        "designed now)")  # fmt: skip
    p.add_argument("--airframe", help="airframe TOML file (default: the shipped Hummingbird)")
    add_preflight_arguments(p)


def check(link, gains, *, vehicle, window_s, config=None) -> bool:
    """Run the checks on an open link, print the table; True if none failed."""
    import sys

    from quadpilot.loop import LoopConfig
    from quadpilot.preflight import all_passed, format_table, run_preflight

    checks = run_preflight(link, gains, vehicle=vehicle, config=config or LoopConfig(),
                           window_s=window_s)  # fmt: skip
    print(format_table(checks), file=sys.stderr)
    return all_passed(checks)


def _load_gains(path, airframe_path):
    """The gain file (checked against the airframe), or the attitude 2-integrator design."""
    from quadpilot.cli import UserError
    from quadpilot.design.pipeline import design_gains
    from quadpilot.gainfile import GainFileError, load_gains
    from quadpilot.model.airframe import AirframeError, load_airframe

    try:
        airframe = load_airframe(airframe_path)
        if path:
            return load_gains(path, airframe_hash=airframe.content_hash())
        return design_gains(airframe, interface="attitude", n_integrators=2)
    except (AirframeError, GainFileError) as exc:
        raise UserError(str(exc)) from None


def run(args) -> int:
    import dataclasses

    from quadpilot.cli import UserError
    from quadpilot.commands.fly import profile_for
    from quadpilot.link.connection import LinkError, VehicleLink

    if not args.window >= 0:
        raise UserError(f"--window {args.window}: must be >= 0")
    gains = _load_gains(args.gains, args.airframe)
    any_stack = dataclasses.replace(profile_for(args.vehicle or "sitl"), autopilot=None)
    link = VehicleLink(args.connect, any_stack, vehicle_id=args.vehicle_id,
                       vision_id=args.vision_id)  # fmt: skip
    try:
        link.open()
        ok = check(link, gains, vehicle=args.vehicle, window_s=args.window)
    except LinkError as exc:
        raise UserError(str(exc)) from None
    finally:
        link.close()
    print("preflight: " + ("all checks passed" if ok else "FAILED"))
    return 0 if ok else 1
