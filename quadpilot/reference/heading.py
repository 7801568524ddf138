"""Heading references: the yaw a trajectory asks for (the spec's ``yaw=`` and ``yaw_rate=``).

Angles are NED headings: ψ = 0 faces north, + turns towards east.

- hold (the default): the heading the vehicle had when the trajectory started;
- fixed (``yaw=DEG``): a constant heading;
- rate (``yaw_rate=DEG/S``): a constant turn rate from the start heading, or from
  ``yaw`` when both are given: ψ(t) = ψ₀ + ψ̇ t;
- path (``yaw=path``): face along the horizontal velocity v, ψ = atan2(v_E, v_N),
  turning at ψ̇ = (v_N a_E − v_E a_N) / |v|².  Where the path stands still
  (|v| < ``PATH_MIN_SPEED_M_S``) it has no direction: ``at`` returns None and the
  caller keeps the heading it had.

A design that does not track ψ ignores the heading (its yaw is only held).
Whoever compares headings takes the difference on the circle, so the jump
from +180° to −180° of a path heading is no jump.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from quadpilot.reference.base import TrajectoryError, finite_number

if TYPE_CHECKING:
    from quadpilot.reference.base import Trajectory

MODES = ("hold", "fixed", "rate", "path")
PATH_MIN_SPEED_M_S = 0.01


@dataclass(frozen=True)
class Heading:
    """ψ(t) for one trajectory; build it from spec text with ``parse_heading``."""

    mode: str = "hold"
    yaw_rad: float | None = None  # fixed: the heading; rate: the start (None: the vehicle's)
    rate_rad_s: float = 0.0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise TrajectoryError(f"heading mode {self.mode!r}: expected one of {', '.join(MODES)}")
        if self.mode == "fixed" and self.yaw_rad is None:
            raise TrajectoryError("a fixed heading needs yaw=DEG")

    def at(
        self, t_s: float, start_yaw_rad: float, trajectory: Trajectory
    ) -> tuple[float, float] | None:
        """(ψ rad, ψ̇ rad/s) at trajectory time ``t_s`` (≥ 0), or None where the path has
        no direction; ``start_yaw_rad`` is the heading when the trajectory started."""
        if self.mode == "hold":
            return start_yaw_rad, 0.0
        if self.mode == "fixed":
            return self.yaw_rad, 0.0
        if self.mode == "rate":
            yaw0 = start_yaw_rad if self.yaw_rad is None else self.yaw_rad
            return yaw0 + self.rate_rad_s * t_s, self.rate_rad_s
        v = trajectory.velocity_ned_m_s(t_s)
        speed_sq = float(v[0] ** 2 + v[1] ** 2)
        if speed_sq < PATH_MIN_SPEED_M_S**2:
            return None
        a = trajectory.acceleration_ned_m_s2(t_s)
        return math.atan2(v[1], v[0]), float(v[0] * a[1] - v[1] * a[0]) / speed_sq


HOLD_START = Heading()


def parse_heading(kind: str, yaw: str | None, yaw_rate: str | None) -> Heading:
    """The heading the spec's ``yaw`` (DEG or ``path``) and ``yaw_rate`` (DEG/S) ask for."""
    if yaw is not None and yaw.strip() == "path":
        if yaw_rate is not None:
            raise TrajectoryError(f"{kind}: yaw=path faces along the path; drop yaw_rate")
        return Heading("path")
    yaw_rad = None if yaw is None else math.radians(finite_number(f"{kind}: yaw", yaw))
    if yaw_rate is not None:
        rate = math.radians(finite_number(f"{kind}: yaw_rate", yaw_rate))
        return Heading("rate", yaw_rad, rate)
    return HOLD_START if yaw_rad is None else Heading("fixed", yaw_rad)
