"""Ramp: a constant-velocity straight line, the paper's "slowly varying ramp" reference.

p(t) = start + v * max(0, t - delay); v(t) = v for t >= delay, else 0; a(t) = 0.
The velocity steps at t = delay (the acceleration impulse there is not
represented): a ramp is what the paper's double integrator is designed to
track with zero steady error.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from quadpilot.reference.base import (
    Trajectory,
    check_params,
    clamp_time_s,
    non_negative,
    param,
    start_point,
)
from quadpilot.reference.heading import HOLD_START, Heading


@dataclass(frozen=True)
class RampTrajectory(Trajectory):
    """Constant velocity (vx, vy, vz) in m/s NED from the start point, after ``delay_s``."""

    kind = "ramp"
    start_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vx_m_s: float = param(0.1, name="vx", unit="m/s", help="north velocity")
    vy_m_s: float = param(0.0, name="vy", unit="m/s", help="east velocity")
    vz_m_s: float = param(0.0, name="vz", unit="m/s", help="down velocity (+ = descend)")
    delay_s: float = param(
        0.0, name="delay", unit="s", help="hold the start point this long first", check=non_negative
    )
    heading: Heading = field(default=HOLD_START)

    def __post_init__(self) -> None:
        object.__setattr__(self, "start_ned_m", start_point(self.kind, self.start_ned_m))
        check_params(self)

    @property
    def _velocity(self) -> np.ndarray:
        return np.array([self.vx_m_s, self.vy_m_s, self.vz_m_s])

    def position_ned_m(self, t_s: float) -> np.ndarray:
        moving_s = max(clamp_time_s(t_s) - self.delay_s, 0.0)
        return np.array(self.start_ned_m) + self._velocity * moving_s

    def velocity_ned_m_s(self, t_s: float) -> np.ndarray:
        moving = clamp_time_s(t_s) >= self.delay_s
        return self._velocity if moving else np.zeros(3)

    def acceleration_ned_m_s2(self, t_s: float) -> np.ndarray:
        clamp_time_s(t_s)
        return np.zeros(3)
