"""Run the built-in SITL: a MAVLink 2 vehicle backed by the nonlinear model.

The vehicle opens its links (loopback UDP or TCP; by default where the
personality's stack listens), serves every client (a ground station and the
autopilot at once), and streams flight-controller and vision telemetry in
simulated time.  See the `sitl` package docstring for the messages, modes,
parameters, units and the lockstep rule.  Rates, noise and timeouts are also
vehicle parameters that clients may read and set over MAVLink.

Readiness: once listening it logs one line per link and, with
``--ready-file PATH``, writes PATH (JSON: ``{"personality": ..., "address":
[host, port], "links": [{"kind", "host", "port", "label"[, "peer"]}, ...]}``,
``address`` being the first link's bound address, ``signed``: signing on) for
a parent process.  On exit it logs one summary line: packets in, bad packets,
and refusals by reason (unsigned, bad signature, not in control).

Security: with ``--signing-key FILE`` every packet is signed and unsigned or
wrongly signed ones are refused (sitl/signing.py); with or without it, only
the controlling system (the first to arm, change mode or send a setpoint)
and ``--allow-sysid`` systems may change the vehicle (sitl/authority.py).
"""

from __future__ import annotations

import argparse
import math

from quadpilot.cli import UserError
from quadpilot.commands.common import add_signing_argument, configure_logging, finite, seed

HELP = "run the simulated MAVLink vehicle (real time or lockstep)"

# CLI flag -> vehicle parameter (the parameter table holds the defaults);
# None: the personality's own setpoint-timeout parameter.
_PARAM_FLAGS = {
    "setpoint_timeout_s": None,
    "land_delay_s": "FS_LAND_DELAY_S",
    "lockstep_wait_s": "LOCKSTEP_WAIT_S",
    "vision_latency_ms": "VIS_LATENCY_MS",
    "vision_drop_pct": "VIS_DROP_PCT",
}
PERSONALITY_NAMES = ("generic", "ardupilot", "px4")  # sitl.personalities.PERSONALITIES
_DEFAULT_LINKS = (
    "generic: udpin:127.0.0.1:14560; ardupilot: tcpin:127.0.0.1:5760; px4: "
    "udp 127.0.0.1:14580 -> 14540 (onboard) and 18570 -> 14550 (GCS)"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    a = parser.add_argument
    a(
        "--connect",
        action="append",
        default=[],
        metavar="URL",
        help="a link, repeatable; pymavlink-style: udpin:HOST:PORT or udp:HOST:PORT listen "
        "(clients send first; PORT 0 picks a free one), udpout:HOST:PORT also sends to PORT "
        "from the start, tcpin:HOST:PORT or tcp:HOST:PORT listen for TCP connections; "
        f"loopback only (default: where the stack's SITL listens — {_DEFAULT_LINKS})",
    )
    a(
        "--ready-file",
        default=None,
        metavar="PATH",
        help="once listening, write PATH: JSON with the personality, the first link's "
        "address and every link (for a parent process; default: none)",
    )
    a(
        "--clock",
        choices=("realtime", "lockstep", "fast"),
        default="realtime",
        help="realtime: simulated time follows the wall clock; lockstep: advance one ATTITUDE "
        "tick only after the client answered the last one with a setpoint (bounded by "
        "--lockstep-wait-s); fast: free-running, never waits (default: %(default)s)",
    )
    a(
        "--lockstep",
        dest="clock",
        action="store_const",
        const="lockstep",
        help="shorthand for --clock lockstep",
    )
    a(
        "--physics-dt-ms",
        type=float,
        default=1.0,
        help="fixed physics (RK4) step, ms (default: %(default)s)",
    )
    a(
        "--start",
        choices=("ground", "hover"),
        default="ground",
        help="start at rest on the ground, or in exact hover trim (disarmed: it falls unless "
        "armed at once; lockstep holds the clock until the first setpoint) (default: %(default)s)",
    )
    a(
        "--start-ned",
        default=None,
        metavar="X,Y,Z",
        help="start position, NED metres (Z down, so -1 is 1 m up); default 0,0,0 on the "
        "ground and 0,0,-1 at hover",
    )
    a(
        "--start-yaw-deg",
        type=finite,
        default=0.0,
        help="start heading, degrees from north (default: %(default)s)",
    )
    a(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="stop after this many simulated seconds (default: run until interrupted)",
    )
    a(
        "--seed",
        type=seed,
        default=0,
        help="seed for noise, gusts and vision drops, >= 0 (default: %(default)s)",
    )
    a(
        "--noise",
        choices=("none", "paper"),
        default="none",
        help="measurement noise preset; paper: X Y Z 1 cm, u v w 0.1 m/s, P Q R 0.05 deg/s "
        "std (default: %(default)s)",
    )
    a(
        "--wind",
        choices=("none", "paper"),
        default="none",
        help="gust preset (white-noise body accelerations); paper: u v 0.1 m/s, w 0.02 m/s, "
        "P Q 5 deg/s, R 2 deg/s per sqrt(s) (default: %(default)s)",
    )
    a(
        "--rate",
        action="append",
        default=[],
        metavar="MESSAGE=HZ",
        help="stream rate, repeatable; MESSAGE one of the personality's streams (sitl/streams.py:"
        " ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED, VISION_POSITION_ESTIMATE, ...; "
        "0 turns a stream off; ATTITUDE sets the lockstep tick)",
    )
    a(
        "--vision-latency-ms",
        type=float,
        default=None,
        help="delay of vision messages, ms of simulated time (default: parameter, 0)",
    )
    a(
        "--vision-drop-pct",
        type=float,
        default=None,
        help="percentage of vision messages dropped (default: parameter, 0)",
    )
    a(
        "--setpoint-timeout-s",
        type=float,
        default=None,
        help="setpoint loss before the loss action: the personality's parameter SP_TIMEOUT_S "
        "(generic, 0.5 s), GUID_TIMEOUT (ardupilot, 3 s) or COM_OF_LOSS_T (px4, 1 s)",
    )
    a(
        "--land-delay-s",
        type=float,
        default=None,
        help="generic personality: failsafe level hold before landing (default: parameter, 3 s)",
    )
    a(
        "--lockstep-wait-s",
        type=float,
        default=None,
        help="lockstep: wall seconds to wait for an answer before advancing anyway "
        "(default: parameter, 1 s)",
    )
    a(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="set any vehicle parameter at start, repeatable (see PARAM_REQUEST_LIST)",
    )
    a(
        "--personality",
        choices=PERSONALITY_NAMES,
        default="generic",
        help="autopilot on the wire: HEARTBEAT identity, custom modes, parameters and "
        "companion rules of ArduPilot Copter or PX4 (see the sitl package docstring) "
        "(default: %(default)s)",
    )
    a(
        "--fc-loop",
        default=None,
        metavar="NAME|FILE",
        help="the flight controller's attitude loop that flies SET_ATTITUDE_TARGET: emulated "
        "(the airframe's), ardupilot or px4 (built like their stacks' controllers, with their "
        "default gains), or an FC-loop TOML file such as `quadpilot identify` writes "
        "(default: the personality's: emulated for generic)",
    )
    a("--airframe", default=None, metavar="TOML", help="airframe file (default: shipped one)")
    a(
        "--sysid",
        type=int,
        default=1,
        help="MAVLink system id of the vehicle (default: %(default)s)",
    )
    add_signing_argument(
        parser,
        "sign every packet and refuse unsigned or wrongly signed "
        "ones (only RADIO_STATUS and RADIO may come unsigned, as ArduPilot)",
    )
    a(
        "--allow-sysid",
        type=int,
        action="append",
        default=[],
        metavar="N",
        help="repeatable: system N may always arm, change modes and parameters and send "
        "setpoints; otherwise only the first system to arm, change mode or send a setpoint "
        "may, and others are refused and counted (default: none)",
    )
    a(
        "--log-level",
        choices=("debug", "info", "warning"),
        default="info",
        help="verbosity of the SITL's own log lines (sitl.*, quadpilot.*); other "
        "libraries' stay at warning (default: %(default)s)",
    )


def _pairs(items: list[str], flag: str) -> list[tuple[str, float]]:
    out = []
    for item in items:
        name, sep, value = item.partition("=")
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not sep or not name or not math.isfinite(number):
            raise UserError(f"{flag} {item!r}: expected NAME=NUMBER")
        out.append((name.strip(), number))
    return out


def build_config(args: argparse.Namespace):
    """SitlConfig from parsed arguments; raises UserError naming the bad option."""
    from sitl.config import ConfigError, SitlConfig
    from sitl.personalities import PERSONALITIES
    from sitl.streams import BY_NAME

    personality = PERSONALITIES[args.personality]
    names = {spec.name for spec in personality.params}

    params: dict[str, float] = {}
    for name, hz in _pairs(args.rate, "--rate"):
        if name not in personality.stream_rates:
            streams = ", ".join(personality.stream_rates)
            raise UserError(f"--rate {name}: unknown stream (expected one of {streams})")
        params[BY_NAME[name].rate_param] = hz
    for flag, param in _PARAM_FLAGS.items():
        if getattr(args, flag) is None:
            continue
        param = param or personality.setpoint_timeout_param
        if param not in names:
            option = "--" + flag.replace("_", "-")
            raise UserError(f"{option}: the {personality.name} personality has no {param}")
        params[param] = getattr(args, flag)
    params.update(_pairs(args.param, "--param"))
    if args.start_ned is None:
        start_ned = (0.0, 0.0, -1.0 if args.start == "hover" else 0.0)
    else:
        try:
            start_ned = tuple(float(v) for v in args.start_ned.split(","))
        except ValueError:
            raise UserError(f"--start-ned {args.start_ned!r}: expected X,Y,Z in metres") from None
    try:
        return SitlConfig(
            connections=tuple(args.connect), clock=args.clock,
            physics_dt_s=args.physics_dt_ms * 1e-3,
            start=args.start, start_ned_m=start_ned, start_yaw_rad=math.radians(args.start_yaw_deg),
            seed=args.seed, personality=args.personality, airframe_path=args.airframe,
            noise=args.noise, wind=args.wind, params=params, duration_s=args.duration,
            system_id=args.sysid, fc_loop=args.fc_loop, signing_key=args.signing_key,
            allow_sysids=tuple(args.allow_sysid),
        )  # fmt: skip
    except ConfigError as exc:
        raise UserError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    from quadpilot.model.airframe import AirframeError
    from sitl.params import ParamError
    from sitl.server import SitlServer

    configure_logging(args.log_level)
    config = build_config(args)
    try:
        server = SitlServer(config)
    except (ParamError, AirframeError) as exc:
        raise UserError(str(exc)) from None
    try:
        server.start()
    except OSError as exc:
        links = " ".join(args.connect) or f"the {args.personality} default links"
        raise UserError(f"--connect {links}: cannot open: {exc.strerror}") from None
    try:
        if args.ready_file:
            _write_ready_file(args.ready_file, server)
        server.run()
    finally:
        server.close()
    return 0


def _write_ready_file(path: str, server) -> None:
    """The readiness record, written whole (to a temporary name, then renamed)."""
    import json
    import os

    record = {"personality": server.personality.name, "address": list(server.address),
              "links": server.links(), "signed": server.config.signing_key is not None}  # fmt: skip
    tmp = f"{path}.tmp"
    try:
        with open(tmp, "w") as f:
            json.dump(record, f)
        os.replace(tmp, path)
    except OSError as exc:
        raise UserError(f"--ready-file {path}: cannot write: {exc.strerror}") from None
