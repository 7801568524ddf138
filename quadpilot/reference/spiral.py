"""The paper's descending spiral (Fig. 3), started continuously from the hover point.

The horizontal track is a circle of radius r through the start point, with
its centre r metres south of it; the vertical track descends at a constant
rate. Both advance with a ramped-in "path time" s(t), so the vehicle is asked
to leave hover smoothly instead of jumping to full speed:

    x = t / T                          (T = ramp time; t < 0 is read as 0)
    s = T (5x⁴/2 − 3x⁵ + x⁶),  s' = 10x³ − 15x⁴ + 6x⁵,  s'' = 30x² (1 − x)² / T   (t < T)
    s = t − T/2,               s' = 1,                   s'' = 0                (t ≥ T)
    (T = 0: s = t, the speed steps at t = 0.)

    α = d ω s(t),  ω = 2π / period,  d = +1 for cw, −1 for ccw (seen from above;
                   +α turns north towards east, the NED heading sense)
    centre c = start − (r, 0, 0)
    p(t) = c + (r cos α, r sin α, descent · s)
         = start + (r (cos α − 1), r sin α, descent · s)    (computed so, exact at t = 0)
    v(t) = (−r sin α, r cos α, 0) α' + (0, 0, descent · s'),        α' = d ω s'
    a(t) = (−r sin α, r cos α, 0) α'' − (r cos α, r sin α, 0) α'² + (0, 0, descent · s'')

s' is the quintic smoothstep, so s and its first three derivatives are
continuous at 0 and at T: p(0) = start, v(0) = a(0) = 0, and velocity,
acceleration and jerk never jump (the largest |s''| is 1.875 / T, at T/2).
After the ramp-in the horizontal speed is 2πr / period (0.31 m/s by default,
inside the paper's 0.5 m/s "slowly varying" limit) and the descent rate is
``descent`` (+ = down, NED).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from quadpilot.reference.base import (
    Trajectory,
    check_params,
    clamp_time_s,
    non_negative,
    one_of,
    param,
    positive,
    start_point,
)
from quadpilot.reference.heading import HOLD_START, Heading


@dataclass(frozen=True)
class SpiralTrajectory(Trajectory):
    """Descending spiral through the start point; see the module docstring for the formula."""

    kind = "spiral"
    start_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius_m: float = param(1.0, name="radius", unit="m", help="circle radius", check=positive)
    period_s: float = param(20.0, name="period", unit="s", help="time per turn", check=positive)
    descent_m_s: float = param(
        0.05, name="descent", unit="m/s", help="descent rate (+ = down, NED)"
    )
    turns: str = param(
        "cw", name="turns", unit="", help="cw or ccw, seen from above", check=one_of("cw", "ccw")
    )
    ramp_s: float = param(
        2.0, name="ramp", unit="s", help="smooth speed ramp-in time", check=non_negative
    )
    heading: Heading = field(default=HOLD_START)

    def __post_init__(self) -> None:
        object.__setattr__(self, "start_ned_m", start_point(self.kind, self.start_ned_m))
        check_params(self)

    @property
    def centre_ned_m(self) -> np.ndarray:
        """Centre of the horizontal circle at the start altitude."""
        return np.array(self.start_ned_m) - np.array([self.radius_m, 0.0, 0.0])

    @property
    def speed_m_s(self) -> float:
        """Horizontal speed after the ramp-in: 2πr / period."""
        return 2.0 * math.pi * self.radius_m / self.period_s

    def path_time_s(self, t_s: float) -> tuple[float, float, float]:
        """(s, s', s'') of the ramped-in path time at trajectory time t_s."""
        t, ramp = clamp_time_s(t_s), self.ramp_s
        if t >= ramp:
            return t - ramp / 2.0, 1.0, 0.0
        x = t / ramp
        s = ramp * x**4 * (2.5 - 3.0 * x + x**2)
        s_dot = x**3 * (10.0 - 15.0 * x + 6.0 * x**2)
        s_ddot = 30.0 * x**2 * (1.0 - x) ** 2 / ramp
        return s, s_dot, s_ddot

    def _angle(self, t_s: float) -> tuple[float, float, float, tuple[float, float, float]]:
        """(α, α', α'') and the path time (s, s', s'') at t_s."""
        s = self.path_time_s(t_s)
        omega = (1.0 if self.turns == "cw" else -1.0) * 2.0 * math.pi / self.period_s
        return omega * s[0], omega * s[1], omega * s[2], s

    def position_ned_m(self, t_s: float) -> np.ndarray:
        alpha, _, _, (s, _, _) = self._angle(t_s)
        r = self.radius_m
        offset = np.array([r * (math.cos(alpha) - 1.0), r * math.sin(alpha), self.descent_m_s * s])
        return np.array(self.start_ned_m) + offset

    def velocity_ned_m_s(self, t_s: float) -> np.ndarray:
        alpha, alpha_dot, _, (_, s_dot, _) = self._angle(t_s)
        r = self.radius_m
        return np.array(
            [
                -r * math.sin(alpha) * alpha_dot,
                r * math.cos(alpha) * alpha_dot,
                self.descent_m_s * s_dot,
            ]
        )

    def acceleration_ned_m_s2(self, t_s: float) -> np.ndarray:
        alpha, alpha_dot, alpha_ddot, (_, _, s_ddot) = self._angle(t_s)
        r, cos_a, sin_a = self.radius_m, math.cos(alpha), math.sin(alpha)
        return np.array(
            [
                -r * sin_a * alpha_ddot - r * cos_a * alpha_dot**2,
                r * cos_a * alpha_ddot - r * sin_a * alpha_dot**2,
                self.descent_m_s * s_ddot,
            ]
        )
