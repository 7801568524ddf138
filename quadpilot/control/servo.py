"""The runtime LQ servo law, in the vehicle's heading frame, with per-channel anti-windup.

The design model is linearized at ψ = 0, where north/east and the body's
forward/right axes coincide.  At any other heading the same model holds for
positions in the *heading frame* (north/east turned by ψ about down); every
other state (body velocity, rates, roll, pitch) is heading-free already.  So
the law turns the horizontal position error and the integrators into the
heading frame before the gains, and flies every heading as the design flies
north:

    z    = Tᵀ(ψ) (x̂ − I_rᵀ r)                (ψ error wrapped to ±π)
    u    = u_trim − K_x z − K_I T_rᵀ(ψ) e_I − K_II T_rᵀ(ψ) e_II,  clipped to ±limits
    e_I  ← e_I + dt (r − I_r x̂),   e_II ← e_II + dt e_I

with x̂ the estimated deviation from trim, T(ψ) the heading rotation of the
X, Y pair (``frames.heading_rotation``) and T_r the same on the tracked
X, Y.  The integrators are kept in earth axes (as PX4's position controller
keeps its velocity integral in NED), so what they learned about a
disturbance fixed in the world stays put while the vehicle turns.

Tracked states are shifted by the reference in every design (the paper shifts
only its 0-integrator design): same poles, plus a proportional path from r.
The recursion is the forward Euler the discrete design assumed.

Anti-windup, per channel: at hover each integrator drives one input (K_I and
K_II are block-diagonal in the heading frame: X → pitch, Y → roll, Z →
thrust, ψ → yaw); ``drives`` is read from the gains as the input with the
largest |K| / limit.  An integrator whose input is clipped holds, in the
heading frame, only if its increment would push that input further into
the limit (conditional integration); the others keep integrating, so a yaw
input pinned at its limit leaves position tracking alone.  A NaN input holds
every integrator (and ``BadSetpoint`` keeps it off the wire).
"""

from __future__ import annotations

import math

import numpy as np

from quadpilot.gainfile import Gains
from quadpilot.model.frames import heading_rotation


class ServoLaw:
    """The integrators of one flight around the gain file's immutable servo gains."""

    def __init__(self, gains: Gains):
        p, m = len(gains.tracked_names), len(gains.input_names)
        self.limits = gains.servo.input_limits
        self._trim_u = gains.trim_u
        self._rows = np.array(gains.tracked_rows)
        self._trim_tracked = gains.trim_state[self._rows]
        self._xy = [gains.state_row["X"], gains.state_row["Y"]]  # in the state
        self._xy_tracked = [gains.tracked_names.index("X"), gains.tracked_names.index("Y")]
        self._psi = gains.tracked_names.index("psi") if "psi" in gains.tracked_names else None
        self._Kx = gains.servo.Kx
        self._KI = gains.servo.KI if gains.servo.KI.size else np.zeros((m, p))
        self._KII = gains.servo.KII if gains.servo.KII.size else np.zeros((m, p))
        self.drives_i = _driven_inputs(self._KI, self.limits)
        self.drives_ii = _driven_inputs(self._KII, self.limits)
        self._dt_s = float(gains.dt_s)
        self.e_i, self.e_ii = np.zeros(p), np.zeros(p)  # earth axes (NED), ψ
        self.saturated = False  # any input clipped on the last tick
        self.clipped = np.zeros(m, bool)  # which

    def reset(self) -> None:
        self.e_i[:] = 0.0
        self.e_ii[:] = 0.0

    def command(self, x_dev: np.ndarray, reference_abs: np.ndarray, heading_rad: float):
        """Input (interface units, absolute) for this tick at heading ψ (rad); advances
        the integrators it may."""
        T = heading_rotation(heading_rad)
        z = np.array(x_dev, float)
        z[self._rows] -= np.asarray(reference_abs, float) - self._trim_tracked
        if self._psi is not None:
            i = self._rows[self._psi]
            z[i] = math.remainder(z[i], 2.0 * math.pi)
        z[self._xy] = T.T @ z[self._xy]
        e_i, e_ii = self._to_heading(self.e_i, T), self._to_heading(self.e_ii, T)
        du = -(self._Kx @ z + self._KI @ e_i + self._KII @ e_ii)
        u = self._trim_u + np.clip(du, -self.limits, self.limits)
        # +1 / -1: the input is clipped at its upper / lower limit
        side = np.where(du > self.limits, 1.0, np.where(du < -self.limits, -1.0, 0.0))
        self.clipped = side != 0.0
        self.saturated = bool(self.clipped.any())
        if np.isnan(du).any():
            self.saturated = True
            return u
        step_ii = self._dt_s * e_i  # e_II += dt e_I, from the old e_I
        step_i = -self._dt_s * z[self._rows]  # e_I += dt (r − I_r x̂)
        e_ii += self._gate(step_ii, self._KII, self.drives_ii, side)
        e_i += self._gate(step_i, self._KI, self.drives_i, side)
        self.e_i, self.e_ii = self._to_earth(e_i, T), self._to_earth(e_ii, T)
        return u

    def _gate(self, step: np.ndarray, K: np.ndarray, drives: np.ndarray, side: np.ndarray):
        """The integrator step with the entries zeroed that would push their clipped input
        further into its limit (input change −K[d, j] step_j, same sign as the clip)."""
        columns = np.arange(len(step))
        push = -K[drives, columns] * step * side[drives]
        return np.where(push > 0.0, 0.0, step)

    def _to_heading(self, e: np.ndarray, T: np.ndarray) -> np.ndarray:
        out = e.copy()
        out[self._xy_tracked] = T.T @ e[self._xy_tracked]
        return out

    def _to_earth(self, e: np.ndarray, T: np.ndarray) -> np.ndarray:
        out = e.copy()
        out[self._xy_tracked] = T @ e[self._xy_tracked]
        return out


def _driven_inputs(K: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """For each integrator (column of K), the input it drives most relative to the
    input's limit."""
    return np.argmax(np.abs(K) / limits[:, None], axis=0)
