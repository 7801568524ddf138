"""Fly a reference trajectory on a MAVLink vehicle: the companion-computer job.

Connects (pymavlink connection string), waits for the vehicle's heartbeat,
runs the preflight checks (``quadpilot preflight``) and refuses to arm if one
fails unless --force, then follows the vehicle profile (ArduPilot: EKF origin,
GUIDED, arm; PX4: arm, 1.5 s pre-stream, OFFBOARD) and runs the
Kalman filter and LQ servo at the gain file's rate, ticked by the vehicle's
ATTITUDE stream.  Failsafes: vision lost → level hold, then land; estimate
outside the box → land; attitude stream lost → stop commanding.  At the end
(or on Ctrl-C) it lands and waits for the vehicle to disarm.  With --log it
writes flight.tlog (all MAVLink traffic) and flight.csv (one row per tick);
``quadpilot report DIR/flight.csv`` turns the CSV into plots and metrics.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys

from quadpilot.commands.simulate import add_flight_arguments, positive

HELP = "fly a trajectory on a MAVLink vehicle (SITL, ArduPilot, PX4) and print tracking metrics"
log = logging.getLogger("quadpilot.fly")


def _ids(text: str) -> tuple[int, int]:
    try:
        sysid, compid = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected SYSID,COMPID, got {text!r}") from None
    if not (1 <= sysid <= 255 and 0 <= compid <= 255):
        raise argparse.ArgumentTypeError(f"ids {text!r}: system 1..255, component 0..255")
    return sysid, compid


def add_link_arguments(p: argparse.ArgumentParser) -> None:
    """Options for the vehicle link and the loop's failsafes (shared with demo)."""
    p.add_argument("--vision-timeout", type=positive, default=0.5, metavar="S",
                   help="vision silence before the level-hold failsafe (default: 0.5)")  # fmt: skip
    p.add_argument("--log", metavar="DIR", help="write DIR/flight.tlog and DIR/flight.csv")


def add_connection_arguments(p: argparse.ArgumentParser, vehicle_default="sitl") -> None:
    """Where the vehicle is and who it is (shared with preflight)."""
    from quadpilot.link.profiles import KNOWN_VEHICLES

    p.add_argument("--connect", required=True, metavar="URL",
                   help="pymavlink connection: udpin:HOST:PORT, udpout:HOST:PORT, "
                        "tcp:HOST:PORT or a serial device DEV,BAUD")  # fmt: skip
    shown = vehicle_default or "from its heartbeat"
    p.add_argument("--vehicle", choices=KNOWN_VEHICLES, default=vehicle_default,
                   help=f"flight stack on the other end (default: {shown})")  # fmt: skip
    p.add_argument("--vehicle-id", type=_ids, default=(1, 1), metavar="SYS,COMP",
                   help="the vehicle's system and component id (default: 1,1)")  # fmt: skip
    p.add_argument("--vision-id", type=_ids, metavar="SYS,COMP",
                   help="the vision source's ids (default: the vehicle's)")  # fmt: skip


def add_arguments(p: argparse.ArgumentParser) -> None:
    from quadpilot.commands.preflight import DEFAULT_WINDOW_S

    add_flight_arguments(p)
    add_connection_arguments(p)
    add_link_arguments(p)
    p.add_argument("--force", action="store_true",
                   help="arm even if a preflight check fails (you were told why)")  # fmt: skip
    p.add_argument("--preflight-window", type=float, default=DEFAULT_WINDOW_S, metavar="S",
                   help="preflight stream sampling, seconds of vehicle time; 0 skips the "
                        f"stream checks (default: {DEFAULT_WINDOW_S:g})")  # fmt: skip
    p.add_argument("--forward-vision", action="store_true",
                   help="relay VISION_POSITION_ESTIMATE from --vision-id to the FC")  # fmt: skip
    p.add_argument("--busy-poll", action="store_true",
                   help="spin on the link instead of sleeping between messages: lowest "
                        "latency, for a companion with a spare core (uses it fully)")  # fmt: skip


def profile_for(vehicle: str):
    from quadpilot.cli import UserError
    from quadpilot.link.profiles import PROFILES

    if vehicle not in PROFILES:
        raise UserError(f"--vehicle {vehicle}: unknown (one of: {', '.join(PROFILES)})")
    return PROFILES[vehicle]


class PreflightFailed(Exception):
    """A preflight check failed and the flight was not forced: nothing was armed."""


def fly(url, profile, gains, trajectory_spec, *, duration_s, log_dir=None, config=None,
        vehicle_id=(1, 1), vision_id=None, on_tick=None, preflight_window_s=None,
        force=False, busy_poll=False):  # fmt: skip
    """Connect, preflight, fly ``trajectory_spec`` for ``duration_s``, land; the FlightLoop.

    ``preflight_window_s`` None skips the preflight (the demo's own SITL);
    a failed check raises ``PreflightFailed`` before arming unless ``force``.
    Link failures become ``UserError`` naming the URL; Ctrl-C lands first.
    """
    from quadpilot.cli import UserError
    from quadpilot.commands.simulate import parse_reference
    from quadpilot.link.connection import LinkError, VehicleLink
    from quadpilot.loop import FlightLoop, LoopConfig, LoopError

    parse_reference(trajectory_spec, (0.0, 0.0, 0.0))  # a bad spec fails before connecting
    tlog = csv_path = None
    if log_dir:
        os.makedirs(log_dir, exist_ok=True)
        tlog, csv_path = os.path.join(log_dir, "flight.tlog"), os.path.join(log_dir, "flight.csv")
    link = VehicleLink(url, profile, vehicle_id=vehicle_id, vision_id=vision_id, tlog_path=tlog,
                       busy_poll=busy_poll)  # fmt: skip
    loop = None
    try:
        link.open()
        if preflight_window_s is not None:
            from quadpilot.commands.preflight import check

            passed = check(link, gains, vehicle=profile.name, window_s=preflight_window_s,
                           config=config)  # fmt: skip
            if not passed and not force:
                raise PreflightFailed("preflight failed (table above): not arming; "
                                      "fix the vehicle or pass --force")  # fmt: skip
            if not passed:
                log.warning("preflight failed: flying anyway (--force)")
        loop = FlightLoop(
            link, gains, lambda start: parse_reference(trajectory_spec, start),
            config or LoopConfig(), csv_path=csv_path, on_tick=on_tick,
        )  # fmt: skip
        loop.start()
        try:
            loop.run(duration_s)
        finally:  # also on Ctrl-C: land and disarm
            loop.finish()
    except (LinkError, LoopError, PreflightFailed) as exc:
        raise UserError(str(exc)) from None
    finally:
        link.close()
    return loop


def report_flight(loop, args, name: str) -> dict:
    """Print the metrics table (or one JSON object) of a finished flight; the metrics dict."""
    from quadpilot.metrics import format_table

    metrics = loop.record().metrics(settle_s=args.settle)
    if args.json:
        json.dump(metrics.to_dict(), sys.stdout)
        sys.stdout.write("\n")
    else:
        print(format_table({name: metrics}))
        for tr in loop.transitions:
            print(f"  t = {tr.t_s:6.2f} s  {tr.old} -> {tr.new}: {tr.reason}")
    return metrics.to_dict()


def flight_exit_code(loop) -> int:
    """0 if the flight tracked to its end; else 1, naming what ended it on stderr."""
    from quadpilot.loop import TRACKING

    if loop.tracked_to_end:
        return 0
    ended = next((tr for tr in loop.transitions if tr.old == TRACKING), None)
    why = f"t = {ended.t_s:.2f} s: {ended.reason}" if ended else f"never tracked ({loop.state})"
    print(f"flight did not track to its end: {why}", file=sys.stderr)
    return 1


def run(args) -> int:
    from quadpilot.cli import UserError
    from quadpilot.commands.simulate import load_design
    from quadpilot.loop import LoopConfig, fc_yaw_gain

    if args.noise != "none":
        raise UserError("--noise: a real vehicle brings its own noise (set it in the SITL)")
    profile = profile_for(args.vehicle)
    if not profile.supports(args.interface):
        raise UserError(f"--interface {args.interface}: {profile.name} does not accept it")
    if not args.preflight_window >= 0:
        raise UserError(f"--preflight-window {args.preflight_window}: must be >= 0")
    airframe, gains = load_design(args)
    config = LoopConfig(vision_timeout_s=args.vision_timeout, forward_vision=args.forward_vision,
                        yaw_gain_1_s=fc_yaw_gain(airframe))  # fmt: skip
    loop = fly(
        args.connect, profile, gains, args.trajectory, duration_s=args.duration,
        log_dir=args.log, config=config, vehicle_id=args.vehicle_id, vision_id=args.vision_id,
        preflight_window_s=args.preflight_window, force=args.force, busy_poll=args.busy_poll,
    )  # fmt: skip
    report_flight(loop, args, f"{args.interface} {args.integrators}-int over MAVLink")
    return flight_exit_code(loop)
