"""The trajectory contract every reference kind follows, and its shared checks.

A trajectory is a small frozen object the control loop asks, once per tick,
where the vehicle should be: ``position_ned_m(t_s)``, ``velocity_ned_m_s(t_s)``
and ``acceleration_ned_m_s2(t_s)``, each a new (3,) array in earth NED axes,
for a scalar time in seconds since the trajectory started (t < 0 is read as
t = 0, so a loop that starts early holds the start point). Like rotorpy's
``trajectory_template``, one contract lets the simulation, the flight loop
and the log report take any kind interchangeably.

Parameters a user may set on the command line are dataclass fields made with
``param(...)``: the field's default is the one default, its metadata holds the
command-line name, unit, help and range check, and ``check_params`` (called
from ``__post_init__``) validates them with one-line ``TrajectoryError``s.
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable
from typing import ClassVar

import numpy as np

from quadpilot.errors import UserError


class TrajectoryError(UserError, ValueError):
    """A bad trajectory spec, parameter or file; the message is one line a user can act on."""


class Trajectory(ABC):
    """Reference position, velocity and acceleration in NED for scalar time t_s >= 0."""

    kind: ClassVar[str]  # the spec's kind name, e.g. "spiral"

    @abstractmethod
    def position_ned_m(self, t_s: float) -> np.ndarray:
        """Reference position (3,) in m, NED."""

    @abstractmethod
    def velocity_ned_m_s(self, t_s: float) -> np.ndarray:
        """Reference velocity (3,) in m/s, NED: the time derivative of the position."""

    @abstractmethod
    def acceleration_ned_m_s2(self, t_s: float) -> np.ndarray:
        """Reference acceleration (3,) in m/s², NED: the time derivative of the velocity."""


def clamp_time_s(t_s: float) -> float:
    """Trajectory time as a float, with t < 0 read as 0; non-finite time is a caller bug."""
    t = float(t_s)
    if not math.isfinite(t):
        raise TrajectoryError(f"trajectory time must be finite, got {t_s!r}")
    return max(t, 0.0)


def sample_positions_ned_m(trajectory: Trajectory, t_s: Iterable[float]) -> np.ndarray:
    """Reference positions (N, 3) at each of the N times, e.g. for metrics and plots."""
    return np.array([trajectory.position_ned_m(t) for t in t_s], dtype=float).reshape(-1, 3)


def depth_below_start_m(trajectory: Trajectory, duration_s: float, samples: int = 301) -> float:
    """How far (m, ≥ 0) the trajectory goes below its start point within ``duration_s``:
    what a flight from the ground must climb beyond it to keep clear of the ground."""
    z0 = float(trajectory.position_ned_m(0.0)[2])
    lowest = max(float(trajectory.position_ned_m(t)[2]) for t in np.linspace(0.0, duration_s,
                                                                             samples))  # fmt: skip
    return max(lowest - z0, 0.0)


def start_point(kind: str, start_ned_m: Iterable[float]) -> tuple[float, float, float]:
    """A start point as a tuple of three finite floats (a TrajectoryError otherwise)."""
    try:
        point = tuple(float(c) for c in start_ned_m)
    except (TypeError, ValueError):
        raise TrajectoryError(f"{kind}: start point {start_ned_m!r} is not 3 numbers") from None
    if len(point) != 3 or not all(math.isfinite(c) for c in point):
        raise TrajectoryError(f"{kind}: start point {start_ned_m!r} is not 3 finite numbers")
    return point  # type: ignore[return-value]


# --- command-line parameters as dataclass fields -------------------------------------------

Check = Callable[[object], str | None]  # returns why the value is out of range, or None


def positive(value: object) -> str | None:
    return None if value > 0 else "must be > 0"  # type: ignore[operator]


def non_negative(value: object) -> str | None:
    return None if value >= 0 else "must be >= 0"  # type: ignore[operator]


def one_of(*choices: str) -> Check:
    def check(value: object) -> str | None:
        return None if value in choices else f"must be one of {', '.join(choices)}"

    return check


def param(default: float | str, *, name: str, unit: str, help: str, check: Check | None = None):
    """A dataclass field that is also the command-line parameter ``name``."""
    metadata = {"param": name, "unit": unit, "help": help, "check": check}
    return dataclasses.field(default=default, metadata=metadata)


def param_fields(cls: type) -> list[dataclasses.Field]:
    """The fields of a trajectory class that are command-line parameters, in order."""
    return [f for f in dataclasses.fields(cls) if "param" in f.metadata]


def finite_number(label: str, text: str) -> float:
    """``text`` as a finite float; ``label`` (what it is, where) starts the one-line error."""
    try:
        value = float(text)
    except ValueError:
        raise TrajectoryError(f"{label}={text!r} is not a number") from None
    if not math.isfinite(value):
        raise TrajectoryError(f"{label}={text!r} is not finite")
    return value


def check_params(obj: object) -> None:
    """Normalise numeric parameters to float and range-check every parameter of ``obj``."""
    for f in param_fields(type(obj)):
        name, value = f.metadata["param"], getattr(obj, f.name)
        if isinstance(f.default, float):
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise TrajectoryError(f"{obj.kind}: {name}={value!r} is not a number")
            value = float(value)
            if not math.isfinite(value):
                raise TrajectoryError(f"{obj.kind}: {name}={value!r} is not finite")
            object.__setattr__(obj, f.name, value)
        check = f.metadata["check"]
        why = check(value) if check else None
        if why:
            raise TrajectoryError(f"{obj.kind}: {name}={value!r} {why}")
