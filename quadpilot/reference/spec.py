"""Command-line trajectory specs: ``KIND[:NAME=VALUE,...]`` -> a Trajectory.

Used by ``--trajectory`` of the simulate, fly and demo commands, which put
``TRAJECTORY_HELP`` in their ``--help``. Every mistake (unknown kind or
parameter, malformed, duplicate, non-numeric, non-finite or out-of-range
value, bad file) is a one-line ``TrajectoryError`` naming what was wrong.
"""

from __future__ import annotations

from collections.abc import Iterable

from quadpilot.reference.base import (
    Trajectory,
    TrajectoryError,
    finite_number,
    param_fields,
    start_point,
)
from quadpilot.reference.csv_file import HEADER, load_file_trajectory
from quadpilot.reference.excite import BAND_HZ, FADE_S, ExciteTrajectory
from quadpilot.reference.heading import parse_heading
from quadpilot.reference.hold import HoldTrajectory
from quadpilot.reference.ramp import RampTrajectory
from quadpilot.reference.spiral import SpiralTrajectory

KINDS = ("hold", "ramp", "spiral", "excite", "file")
HOLD_AXES = ("x", "y", "z")
HEADING_PARAMS = ("yaw", "yaw_rate")  # every kind but file takes them
_PARAMETRIC = {cls.kind: cls for cls in (RampTrajectory, SpiralTrajectory, ExciteTrajectory)}
LIST_PARAMS = ("axes",)  # a value that may hold commas: axes=roll,pitch


def parse_trajectory(spec: str, start_ned_m: Iterable[float] = (0.0, 0.0, 0.0)) -> Trajectory:
    """The trajectory a spec names, starting from ``start_ned_m`` (the hover point, m NED)."""
    kind, _, rest = spec.strip().partition(":")
    kind = kind.strip()
    if kind not in KINDS:
        raise TrajectoryError(
            f"unknown trajectory kind {kind!r} in {spec!r} (expected one of {', '.join(KINDS)})"
        )
    start = start_point(kind, start_ned_m)
    if kind == "file":
        return _parse_file(rest)
    params = _split_params(kind, rest)
    heading = parse_heading(kind, params.pop("yaw", None), params.pop("yaw_rate", None))
    if kind == "hold":
        _reject_unknown(kind, params, HOLD_AXES + HEADING_PARAMS)
        point = [
            finite_number(f"{kind}: {axis}", params[axis]) if axis in params else start[i]
            for i, axis in enumerate(HOLD_AXES)
        ]
        return HoldTrajectory(point_ned_m=tuple(point), heading=heading)
    cls = _PARAMETRIC[kind]
    fields = {f.metadata["param"]: f for f in param_fields(cls)}
    _reject_unknown(kind, params, tuple(fields) + HEADING_PARAMS)
    values = {
        fields[name].name: finite_number(f"{kind}: {name}", text)
        if isinstance(fields[name].default, float)
        else text
        for name, text in params.items()
    }
    if cls is ExciteTrajectory:  # a hold: its start point is the point held
        return cls(point_ned_m=start, heading=heading, **values)
    return cls(start_ned_m=start, heading=heading, **values)


def _parse_file(rest: str) -> Trajectory:
    """``file:PATH`` or ``file:path=PATH``; the whole rest is the path, commas included."""
    path = rest.strip()
    if path.startswith("path="):
        path = path[len("path=") :].strip()
    if not path:
        raise TrajectoryError("file: missing path (use file:PATH.csv)")
    return load_file_trajectory(path)


def _split_params(kind: str, rest: str) -> dict[str, str]:
    params: dict[str, str] = {}
    last = None
    for item in rest.split(",") if rest.strip() else []:
        if last in LIST_PARAMS and "=" not in item and item.strip():
            params[last] += "," + item.strip()  # axes=roll,pitch: the list goes on
            continue
        name, sep, text = (part.strip() for part in item.partition("="))
        if not sep or not name or not text:
            raise TrajectoryError(f"{kind}: expected NAME=VALUE, got {item.strip()!r}")
        if name in params:
            raise TrajectoryError(f"{kind}: parameter {name!r} given twice")
        params[name] = text
        last = name
    return params


def _reject_unknown(kind: str, params: dict[str, str], known: tuple[str, ...]) -> None:
    for name in params:
        if name not in known:
            raise TrajectoryError(
                f"{kind}: unknown parameter {name!r} (expected {', '.join(known) or 'none'})"
            )


def _usage(kind: str, cls: type) -> str:
    names = ",".join(f"{f.metadata['param']}=V" for f in param_fields(cls))
    return f"  {kind}[:{names}]"


def _parameter_help(cls: type) -> str:
    lines = []
    width = max(8, *(len(f.metadata["param"]) for f in param_fields(cls)))
    for f in param_fields(cls):
        unit = f" {f.metadata['unit']}" if f.metadata["unit"] else ""
        lines.append(
            f"      {f.metadata['param']:<{width}} {f.metadata['help']} (default {f.default}{unit})"
        )
    return "\n".join(lines)


TRAJECTORY_HELP = "\n".join(
    [
        "trajectory spec KIND[:NAME=VALUE,...]; positions in m NED (Z down), time in s",
        "from the start of the run, which is at the hover (start) point:",
        "  hold[:x=V,y=V,z=V]",
        "      stay at a fixed point (each coordinate defaults to the start point's)",
        _usage("ramp", RampTrajectory),
        "      constant-velocity line from the start point",
        _parameter_help(RampTrajectory),
        _usage("spiral", SpiralTrajectory),
        "      the paper's descending spiral (Fig. 3): a circle through the start point,",
        "      centre `radius` south of it, speed ramped in smoothly from hover",
        _parameter_help(SpiralTrajectory),
        _usage("excite", ExciteTrajectory),
        "      hover at the start point, position loop closed, plus a seeded multisine",
        f"      ({BAND_HZ[0]:g}-{BAND_HZ[1]:g} Hz) on the attitude setpoints: the flight "
        "`quadpilot identify` fits.",
        "      Attitude interface only; each peak at most half the design's input limit,",
        f"      the sum clipped to the limits; faded in and out over {FADE_S:g} s (a --duration",
        "      shorter than its duration ends it without the fade-out)",
        _parameter_help(ExciteTrajectory),
        "  file:PATH.csv  (or file:path=PATH.csv)",
        f"      CSV with header '{','.join(HEADER)}' (s, m NED), t >= 0 strictly increasing,",
        "      at least 2 rows; linearly interpolated, last point held after the end",
        "every kind but file also takes a heading (ψ from north, + towards east; a design",
        "that does not track yaw only holds its start heading):",
        "      yaw      a fixed heading in deg, or yaw=path to face along the path",
        "      yaw_rate turn at this rate in deg/s, from the start heading (or from yaw)",
        "examples: spiral   spiral:radius=1,period=20,descent=0.05   ramp:vx=0.1,vy=0,vz=0",
        "          hold:z=-1,yaw=90   hold:yaw_rate=30   spiral:yaw=path",
        "          excite   excite:axes=roll,pitch,amplitude=2,duration=60",
    ]
)
