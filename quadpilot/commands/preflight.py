"""Check a MAVLink vehicle before flight: autopilot, thrust semantics, timeouts,
hover thrust, vision settings, position estimate and streams (quadpilot/preflight.py).

Prints one row per check — PASS, FAIL (with the parameter and value to set)
or SKIP — and exits 0 only if none failed.  It sends no setpoints and does
not arm; on ArduPilot it sends SET_GPS_GLOBAL_ORIGIN (only the first counts).
"""

from __future__ import annotations

import argparse

from quadpilot.commands.common import (
    GAINS_NAME_HELP,
    add_connection_arguments,
    add_preflight_arguments,
)

HELP = "check a vehicle's parameters and streams against a gain file before flying"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_connection_arguments(p, vehicle_default=None)
    p.add_argument("--gains", metavar="FILE|NAME",
                   help=f"gain file to check against, {GAINS_NAME_HELP} (default: "
                        "attitude, 2 integrators, designed now)")  # fmt: skip
    p.add_argument("--airframe", help="airframe TOML file (default: the shipped Hummingbird)")
    add_preflight_arguments(p, "--window")


def run(args) -> int:
    import dataclasses

    from quadpilot.commands.common import print_checks
    from quadpilot.designs import gains_file, load_design
    from quadpilot.flight import profile_named
    from quadpilot.gainfile import load_gains
    from quadpilot.link.connection import VehicleLink
    from quadpilot.model.airframe import load_airframe
    from quadpilot.preflight import all_passed, run_preflight

    if args.gains:
        airframe_hash = load_airframe(args.airframe).content_hash()
        gains = load_gains(gains_file(args.gains), airframe_hash=airframe_hash)
    else:
        _, gains = load_design(args.airframe, interface="attitude", n_integrators=2)
    any_stack = dataclasses.replace(profile_named(args.vehicle or "sitl"), autopilot=None)
    with VehicleLink(args.connect, any_stack, vehicle_id=args.vehicle_id,
                     vision_id=args.vision_id, signing_key=args.signing_key) as link:  # fmt: skip
        link.open()
        checks = run_preflight(link, gains, vehicle=args.vehicle, window_s=args.window)
    print_checks(checks)
    ok = all_passed(checks)
    print("preflight: " + ("all checks passed" if ok else "FAILED"))
    return 0 if ok else 1
