"""Trim points: exact hover and straight horizontal flight.

A trim is the state and the input through a chosen interface at which the
body accelerations (u̇ v̇ ẇ Ṗ Q̇ Ṙ) vanish with P = Q = R = 0.  One solver
serves both: unknowns are roll, pitch and the four inputs; rotor speeds sit at
their commanded values.  Straight flight at speed V is found the same way with
the body velocity fixed to R(φ, θ, ψ)ᵀ [V cos ψ, V sin ψ, 0] — Bauer et al.
only approximated it; Newton's method gets it to machine precision.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.optimize import least_squares

from quadpilot.model import state as S
from quadpilot.model.frames import rotation_ned_frd
from quadpilot.model.plant import Interface, Plant

TRIM_TOLERANCE = 1e-10  # max |acceleration| (m/s², rad/s²) accepted as trimmed


class TrimError(ValueError):
    """No trim exists (or was found) for the requested flight condition."""


@dataclasses.dataclass(frozen=True)
class Trim:
    interface: str
    speed_m_s: float
    x: np.ndarray  # 16 states
    u: np.ndarray  # the interface's 4 inputs
    residual: float  # max |body acceleration| at the trim

    @property
    def eta_rad_s(self) -> np.ndarray:
        return self.x[S.ETA]


def _initial_inputs(plant: Plant, interface: Interface) -> np.ndarray:
    if interface == "direct":
        return np.zeros(4)
    return np.array([0.0, 0.0, 0.0, plant.airframe.weight_n / plant.airframe.max_thrust_n])


def trim(
    plant: Plant,
    interface: Interface = "direct",
    *,
    speed_m_s: float = 0.0,
    heading_rad: float = 0.0,
    position_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> Trim:
    """Trim for straight level flight at ``speed_m_s`` along ``heading_rad`` (0: hover)."""
    if not (math.isfinite(speed_m_s) and speed_m_s >= 0):
        raise TrimError(f"trim speed must be finite and >= 0, got {speed_m_s!r} m/s")
    vel_ned = np.array([speed_m_s * math.cos(heading_rad), speed_m_s * math.sin(heading_rad), 0.0])
    accel = [S.U, S.V, S.W, S.P, S.Q, S.R]

    def build(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        phi, theta, u = z[0], z[1], z[2:]
        x = S.zeros()
        x[S.POS] = position_ned_m
        x[S.PHI], x[S.THETA], x[S.PSI] = phi, theta, heading_rad
        x[S.VEL] = rotation_ned_frd(phi, theta, heading_rad).T @ vel_ned
        x[S.ETA] = plant.motor_commands(interface, x, u)
        return x, u

    def residual(z: np.ndarray) -> np.ndarray:
        x, u = build(z)
        return plant.xdot(interface, x, u)[accel]

    z0 = np.concatenate([[0.0, 0.0], _initial_inputs(plant, interface)])
    sol = least_squares(residual, z0, xtol=1e-15, ftol=1e-15, gtol=1e-15, method="lm")
    x, u = build(sol.x)
    res = float(np.max(np.abs(residual(sol.x))))
    af = plant.airframe
    eta = x[S.ETA]
    at_limit = (eta >= af.rotor_speed_max_rad_s * (1 - 1e-9)) | (eta <= af.rotor_speed_min_rad_s)
    if res > TRIM_TOLERANCE and np.any(at_limit):
        raise TrimError(
            f"no trim at {speed_m_s:g} m/s: rotor speeds {np.round(eta, 1)} rad/s hit their "
            f"limits (speed too high or thrust insufficient)"
        )
    if res > TRIM_TOLERANCE:
        raise TrimError(
            f"no trim at {speed_m_s:g} m/s ({interface} interface): "
            f"residual acceleration {res:.3g} remains (thrust insufficient or speed too high)"
        )
    tilt = math.acos(min(1.0, math.cos(x[S.PHI]) * math.cos(x[S.THETA])))
    if tilt > af.max_tilt_rad:
        raise TrimError(
            f"no trim at {speed_m_s:g} m/s: tilt {math.degrees(tilt):.1f} deg exceeds "
            f"max_tilt_deg {math.degrees(af.max_tilt_rad):.1f}"
        )
    return Trim(interface=interface, speed_m_s=speed_m_s, x=x, u=u, residual=res)


def hover_trim(plant: Plant, interface: Interface = "direct") -> Trim:
    """Exact hover at the origin, heading north."""
    return trim(plant, interface, speed_m_s=0.0)
