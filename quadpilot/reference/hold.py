"""Hold: stay at one fixed point — the hover reference, and the trivial case for tests."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from quadpilot.reference.base import Trajectory, clamp_time_s, start_point
from quadpilot.reference.heading import HOLD_START, Heading


@dataclass(frozen=True)
class HoldTrajectory(Trajectory):
    """p(t) = point, v(t) = a(t) = 0."""

    kind = "hold"
    point_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    heading: Heading = field(default=HOLD_START)

    def __post_init__(self) -> None:
        object.__setattr__(self, "point_ned_m", start_point(self.kind, self.point_ned_m))

    def position_ned_m(self, t_s: float) -> np.ndarray:
        clamp_time_s(t_s)
        return np.array(self.point_ned_m)

    def velocity_ned_m_s(self, t_s: float) -> np.ndarray:
        clamp_time_s(t_s)
        return np.zeros(3)

    def acceleration_ned_m_s2(self, t_s: float) -> np.ndarray:
        clamp_time_s(t_s)
        return np.zeros(3)
