"""A flight's reference from the ground up: take-off, the trajectory, landing.

Phases, in flight time t (s since the estimate started):

- TAKEOFF (from the ground only): held at the ground point g for
  ``ground_wait_s`` (a vehicle whose motors give no thrust yet after arming),
  then straight up to the trajectory's start height z₀ = p_traj(0)_Z along a
  quintic smoothstep,
  Z(t) = g_Z + (z₀ − g_Z) σ(t/T), σ(x) = 10x³ − 15x⁴ + 6x⁵, so velocity and
  acceleration start and end at zero; σ's steepest slope is 15/8, so
  T = 15/8 · |z₀ − g_Z| / climb rate keeps the climb within the rate.
- TRAJECTORY: the trajectory at its own time t − T: its clock starts where
  the take-off ends, at the point it was anchored to.
- LANDING (from ``land(t)`` on): from where the vehicle can stop (the
  shaper's stopping point, given by the autopilot) straight down along the
  same smoothstep at the descent rate to ``TOUCHDOWN_PUSH_M`` below the
  ground, so the vehicle is pressed onto it and the touchdown is certain.

Heading: the start heading during the take-off, the trajectory's own
(``reference.heading``) after it, and the last one while landing; where the
trajectory's heading is undefined (``yaw=path`` at rest) the last one holds.
A flight that starts in the air has no take-off and no ground to land on:
``can_land`` is False and the vehicle's own land mode lands it.
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np

from quadpilot.reference.base import Trajectory

SMOOTHSTEP_MAX_SLOPE = 15.0 / 8.0  # max of σ'(x) = 30 x² (1 − x)², at x = 1/2
TOUCHDOWN_PUSH_M = 0.05  # the landing target's depth below the ground


class Phase(enum.StrEnum):
    TAKEOFF = "takeoff"
    TRAJECTORY = "trajectory"
    LANDING = "landing"


@dataclasses.dataclass(frozen=True)
class Takeoff:
    """How a flight from the ground climbs and descends; each default lives here."""

    altitude_m: float = 1.0  # the height a trajectory spec is anchored at above the ground
    climb_rate_m_s: float = 0.3  # reference.shaping.MAX_VERTICAL_SPEED_M_S: no faster
    descent_rate_m_s: float = 0.3
    ground_wait_s: float = 0.0  # on the ground before the climb (the vehicle's spool-up)

    def __post_init__(self):
        for name in ("altitude_m", "climb_rate_m_s", "descent_rate_m_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"take-off {name} = {value!r}: must be a positive number")
        if not (math.isfinite(self.ground_wait_s) and self.ground_wait_s >= 0):
            raise ValueError(f"take-off ground_wait_s = {self.ground_wait_s!r}: must be >= 0")


DEFAULT_TAKEOFF = Takeoff()


@dataclasses.dataclass(frozen=True, eq=False)
class Target:
    """Where the plan wants the vehicle at one instant (NED, SI)."""

    position_ned_m: np.ndarray
    velocity_ned_m_s: np.ndarray
    acceleration_ned_m_s2: np.ndarray
    yaw_rad: float
    yaw_rate_rad_s: float
    phase: Phase


def smoothstep(x: float) -> tuple[float, float, float]:
    """(σ, σ', σ'') of the quintic smoothstep at x, clamped to [0, 1]."""
    if x <= 0.0:
        return 0.0, 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0, 0.0
    return (
        x**3 * (10.0 - 15.0 * x + 6.0 * x**2),
        30.0 * x**2 * (1.0 - x) ** 2,
        (60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)),
    )


@dataclasses.dataclass(frozen=True)
class _Vertical:
    """A smoothstep move from z_from to z_to, starting at t0_s, at a bounded rate."""

    t0_s: float
    z_from_m: float
    z_to_m: float
    rate_m_s: float

    @property
    def duration_s(self) -> float:
        return SMOOTHSTEP_MAX_SLOPE * abs(self.z_to_m - self.z_from_m) / self.rate_m_s

    def at(self, t_s: float) -> tuple[float, float, float]:
        """(Z, Ż, Z̈) at flight time t_s."""
        T, dz = self.duration_s, self.z_to_m - self.z_from_m
        if T == 0.0:
            return self.z_to_m, 0.0, 0.0
        s, ds, dds = smoothstep((t_s - self.t0_s) / T)
        return self.z_from_m + dz * s, dz * ds / T, dz * dds / T**2


class FlightPlan:
    """Runtime state of one flight's reference: the trajectory between take-off and landing."""

    def __init__(
        self,
        trajectory: Trajectory,
        start_yaw_rad: float,
        ground_ned_m: np.ndarray | None = None,
        takeoff: Takeoff = DEFAULT_TAKEOFF,
    ):
        self.trajectory = trajectory
        self.start_yaw_rad = float(start_yaw_rad)
        self.ground_ned_m = None if ground_ned_m is None else np.array(ground_ned_m, float)
        self.takeoff = takeoff
        self._climb = None
        if self.ground_ned_m is not None:
            z0 = float(trajectory.position_ned_m(0.0)[2])
            self._climb = _Vertical(takeoff.ground_wait_s, self.ground_ned_m[2], z0,
                                    takeoff.climb_rate_m_s)  # fmt: skip
        self._landing: tuple[_Vertical, np.ndarray] | None = None  # (descent, where)
        self._yaw_rad = self.start_yaw_rad

    @property
    def trajectory_start_s(self) -> float:
        """Flight time at which the trajectory's clock starts (the take-off's end)."""
        return 0.0 if self._climb is None else self._climb.t0_s + self._climb.duration_s

    @property
    def can_land(self) -> bool:
        return self.ground_ned_m is not None

    @property
    def landing_end_s(self) -> float | None:
        """Flight time at which the descent reaches its target (None before ``land``)."""
        if self._landing is None:
            return None
        descent = self._landing[0]
        return descent.t0_s + descent.duration_s

    def land(self, t_s: float, above_ned_m=None) -> None:
        """Start the descent at flight time ``t_s``, above ``above_ned_m`` (default: the
        target there; a moving vehicle's stopping point spares it a turn back)."""
        if not self.can_land:
            raise ValueError("a flight that started in the air has no ground to land on")
        if self._landing is not None:
            return
        where = np.array(self.target(t_s).position_ned_m if above_ned_m is None
                         else above_ned_m, float)  # fmt: skip
        ground_z = self.ground_ned_m[2] + TOUCHDOWN_PUSH_M
        descent = _Vertical(t_s, float(where[2]), ground_z, self.takeoff.descent_rate_m_s)
        self._landing = (descent, where)

    def target(self, t_s: float) -> Target:
        """The reference at flight time ``t_s``."""
        if self._landing is not None and t_s >= self._landing[0].t0_s:
            descent, where = self._landing
            return _straight_up_or_down(where, descent, t_s, self._yaw_rad, Phase.LANDING)
        if self._climb is not None and t_s < self.trajectory_start_s:
            return _straight_up_or_down(self.ground_ned_m, self._climb, t_s, self.start_yaw_rad,
                                        Phase.TAKEOFF)  # fmt: skip
        t = t_s - self.trajectory_start_s
        traj = self.trajectory
        heading = traj.heading.at(t, self.start_yaw_rad, traj)
        yaw_rate = 0.0
        if heading is not None:
            self._yaw_rad, yaw_rate = heading
        return Target(traj.position_ned_m(t), traj.velocity_ned_m_s(t),
                      traj.acceleration_ned_m_s2(t), self._yaw_rad, yaw_rate,
                      Phase.TRAJECTORY)  # fmt: skip


def _straight_up_or_down(
    over_ned_m: np.ndarray, move: _Vertical, t_s: float, yaw_rad: float, phase: Phase
) -> Target:
    """The target of a vertical move above (or below) a point."""
    z, vz, az = move.at(t_s)
    position = np.array([over_ned_m[0], over_ned_m[1], z])
    return Target(position, np.array([0.0, 0.0, vz]), np.array([0.0, 0.0, az]), yaw_rad, 0.0,
                  phase)  # fmt: skip
