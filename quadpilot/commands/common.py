"""Flags and output shared by several commands: one definition each.

Argument types give one-line errors (argparse turns ``ArgumentTypeError``
into ``quadpilot CMD: error: ...``, status 2); ``print_metrics`` is the one
way a command prints tracking metrics, as a table or as one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from quadpilot.reference.spec import TRAJECTORY_HELP

GAINS_NAME_HELP = (
    "or the name of a design shipped with the package, such as attitude-2int "
    "(`quadpilot gains --list` names them)"
)


MAX_TAKEOFF_ALT_M = 100.0  # the climb takes ~6 s a metre of simulated or flown time


def positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text!r}")
    return value


def _integer_at_least(text: str, minimum: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {text!r}")
    return value


def seed(text: str) -> int:
    """A random seed: numpy takes only integers >= 0."""
    return _integer_at_least(text, 0)


def positive_int(text: str) -> int:
    """A count of at least one (workers, cases per batch)."""
    return _integer_at_least(text, 1)


def at_most(limit: float, unit: str, base=None):
    """``base`` (default ``positive``) and no larger than ``limit``: for a flag whose huge
    values would make the command run for ever or allocate without end."""

    def parse(text: str) -> float:
        value = (base or positive)(text)
        if value > limit:
            raise argparse.ArgumentTypeError(f"must be at most {limit:g} {unit}, got {text!r}")
        return value

    return parse


def non_negative(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return value


def ids(text: str) -> tuple[int, int]:
    """SYSID,COMPID as two ints (system 1..255, component 0..255)."""
    try:
        sysid, compid = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected SYSID,COMPID, got {text!r}") from None
    if not (1 <= sysid <= 255 and 0 <= compid <= 255):
        raise argparse.ArgumentTypeError(f"ids {text!r}: system 1..255, component 0..255")
    return sysid, compid


def add_design_arguments(p: argparse.ArgumentParser) -> None:
    """Which design flies: interface, integrators, airframe, gain file."""
    p.add_argument("--integrators", type=int, choices=(0, 1, 2),
                   help="servo integrators (default: the gain file's; designed now: 2, "
                        "the double integrator)")  # fmt: skip
    p.add_argument("--interface", choices=("direct", "attitude"),
                   help="direct pilot commands (the paper's) or attitude setpoints "
                        "(default: the gain file's; designed now: direct, or the one the "
                        "vehicle takes)")  # fmt: skip
    p.add_argument("--airframe", help="airframe TOML file (default: the shipped Hummingbird)")
    p.add_argument("--gains", metavar="FILE|NAME",
                   help=f"gain file to fly, {GAINS_NAME_HELP} (default: designed now for "
                        "the airframe)")  # fmt: skip


def add_flight_arguments(p: argparse.ArgumentParser, duration_help: str) -> None:
    """Options shared by every command that flies a trajectory."""
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = TRAJECTORY_HELP
    p.add_argument("--trajectory", default="spiral", metavar="SPEC",
                   help="reference trajectory (default: spiral; kinds below)")  # fmt: skip
    add_design_arguments(p)
    p.add_argument("--duration", type=positive, default=30.0, metavar="S",
                   help=f"{duration_help} (default: 30)")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print one JSON object of metrics")
    add_settle_argument(p)


def add_filter_argument(p: argparse.ArgumentParser) -> None:
    """Which state estimator flies (``Autopilot``'s ``estimator``)."""
    p.add_argument("--filter", choices=("full", "steady"), default="full",
                   help="full: the time-varying Kalman filter, right for multi-rate, irregular "
                        "or late measurements (the default); steady: the design's stationary "
                        "gain (kf_K), one product a tick, right only when vision, velocity and "
                        "gyro all arrive once a tick, on time; it has no innovation "
                        "gate")  # fmt: skip


def add_noise_arguments(p: argparse.ArgumentParser, where: str) -> None:
    p.add_argument("--noise", choices=("none", "paper"), default="none",
                   help=f"paper: sensor errors and gusts as white noise, {where}")  # fmt: skip
    p.add_argument("--seed", type=seed, default=0, help="noise seed, >= 0 (default: 0)")


def add_settle_argument(p: argparse.ArgumentParser) -> None:
    from quadpilot.metrics import DEFAULT_SETTLE_S

    p.add_argument("--settle", type=non_negative, default=DEFAULT_SETTLE_S, metavar="S",
                   help="the steady window starts S seconds after the trajectory does "
                        f"(default: {DEFAULT_SETTLE_S:g}); its length is reported as "
                        "steady_samples")  # fmt: skip


def finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def degrees(text: str) -> float:
    """An angle in degrees (finite) as radians."""
    return math.radians(finite(text))


def tilt_degrees(text: str) -> float:
    value = degrees(text)
    if not 0 < value < math.pi / 2:
        raise argparse.ArgumentTypeError(f"must be in (0, 90) degrees, got {text!r}")
    return value


def add_reference_arguments(p: argparse.ArgumentParser) -> None:
    """How the reference is shaped and where the flight starts (take-off, heading)."""
    from quadpilot.reference.plan import DEFAULT_TAKEOFF
    from quadpilot.reference.shaping import DEFAULT_TILT_LIMIT_RAD

    tilt = math.degrees(DEFAULT_TILT_LIMIT_RAD)
    p.add_argument("--tilt-limit", type=tilt_degrees, default=DEFAULT_TILT_LIMIT_RAD,
                   metavar="DEG", help="the shaped reference asks for at most this tilt "
                   f"(default: {tilt:g}; the attitude interface's setpoint limit if "
                   "smaller)")  # fmt: skip
    p.add_argument("--max-speed", type=positive, metavar="M/S",
                   help="horizontal speed of the shaped reference (default: the design's "
                        "velocity weight, 0.5)")  # fmt: skip
    p.add_argument("--takeoff-alt", type=at_most(MAX_TAKEOFF_ALT_M, "m"),
                   default=DEFAULT_TAKEOFF.altitude_m, metavar="M",
                   help="from the ground: climb this high, then start the trajectory there "
                   f"(default: {DEFAULT_TAKEOFF.altitude_m:g}; at most "
                   f"{MAX_TAKEOFF_ALT_M:g})")  # fmt: skip


def signing_key_file(path: str):
    """The SigningKey in a key file (quadpilot/link/signing.py), read while parsing."""
    from quadpilot.link.signing import SigningKeyError, load_signing_key

    try:
        return load_signing_key(path)
    except SigningKeyError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_signing_argument(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--signing-key", type=signing_key_file, metavar="FILE",
                   help=f"MAVLink 2 signing: {what}; FILE holds the 32-byte key as 32 raw "
                        "bytes or 64 hex digits (default: no signing)")  # fmt: skip


def add_connection_arguments(p: argparse.ArgumentParser, vehicle_default="sitl") -> None:
    """Where the vehicle is and who it is (fly, preflight)."""
    from quadpilot.link.profiles import KNOWN_VEHICLES

    p.add_argument("--connect", required=True, metavar="URL",
                   help="pymavlink connection: udpin:HOST:PORT, udpout:HOST:PORT, "
                        "tcp:HOST:PORT or a serial device DEV,BAUD")  # fmt: skip
    shown = vehicle_default or "from its heartbeat"
    p.add_argument("--vehicle", choices=KNOWN_VEHICLES, default=vehicle_default,
                   help=f"flight stack on the other end (default: {shown})")  # fmt: skip
    p.add_argument("--vehicle-id", type=ids, default=(1, 1), metavar="SYS,COMP",
                   help="the vehicle's system and component id (default: 1,1)")  # fmt: skip
    p.add_argument("--vision-id", type=ids, metavar="SYS,COMP",
                   help="the vision system's ids (default: the first component of the "
                        "vehicle's system, other than the flight controller, that sends "
                        "vision)")  # fmt: skip
    add_signing_argument(
        p, "sign every packet to the vehicle and take only packets signed with the same key"
    )


def add_preflight_arguments(p: argparse.ArgumentParser, flag: str) -> None:
    from quadpilot.preflight import DEFAULT_WINDOW_S

    p.add_argument(flag, type=non_negative, default=DEFAULT_WINDOW_S, metavar="S",
                   help="seconds of the vehicle's clock to sample the streams; 0 skips "
                        f"them (default: {DEFAULT_WINDOW_S:g})")  # fmt: skip


OUR_LOGGERS = ("quadpilot", "sitl")


def configure_logging(level: str) -> None:
    """Our loggers at ``level`` (debug, info, warning); every other library's (numba,
    matplotlib, asyncio, ...) at WARNING, so ``--log-level debug`` debugs us, not them."""
    import logging

    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    logging.getLogger().setLevel(logging.WARNING)
    for name in OUR_LOGGERS:
        logging.getLogger(name).setLevel(level.upper())


def print_metrics(name: str, metrics, as_json: bool, transitions=(), counters=None,
                  input_units=None) -> None:  # fmt: skip
    """The metrics table (and the flight's state transitions, and the nonzero
    ``counters``: name -> count), or exactly one JSON object (with both, when given;
    ``metrics`` None: a flight with none to show); ``input_units`` label max_input."""
    from quadpilot.metrics import format_table

    if as_json:
        doc = {} if metrics is None else metrics.to_dict()
        if transitions:
            doc["transitions"] = [{"t_s": tr.t_s, "old": str(tr.old), "new": str(tr.new),
                                   "reason": tr.reason} for tr in transitions]  # fmt: skip
        if counters is not None:
            doc["counters"] = dict(counters)
        json.dump(doc, sys.stdout)
        sys.stdout.write("\n")
        return
    if metrics is not None:
        print(format_table({name: metrics}, input_units))
    for tr in transitions:
        print(f"  t = {tr.t_s:6.2f} s  {tr.old} -> {tr.new}: {tr.reason}")
    if counters:
        shown = ", ".join(f"{k} {v}" for k, v in counters.items() if v)
        print(f"  counted: {shown or 'nothing'}")


def print_checks(checks) -> None:
    """The preflight table, on stderr (stdout is for the verdict and metrics)."""
    from quadpilot.preflight import format_table

    print(format_table(checks), file=sys.stderr)
