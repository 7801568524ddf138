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
        self._rows = _as_slice(gains.tracked_rows)  # I_r
        self._trim_tracked = gains.trim_state[self._rows]
        self._xy = _as_slice([gains.state_row["X"], gains.state_row["Y"]])  # in the state
        self._xy_tracked = _as_slice([gains.tracked_names.index(n) for n in ("X", "Y")])
        self._psi = gains.state_row["psi"] if "psi" in gains.tracked_names else None
        self._Kx = gains.servo.Kx
        KI = gains.servo.KI if gains.servo.KI.size else np.zeros((m, p))
        KII = gains.servo.KII if gains.servo.KII.size else np.zeros((m, p))
        self._K_e = np.hstack([KI, KII])  # on [e_I; e_II]
        z_col = gains.tracked_names.index("Z")
        self._K_lift = np.stack([KI[:, z_col], KII[:, z_col]])  # the Z integrators' gains
        self._z_tracked = z_col
        self.drives = np.vstack([_driven_inputs(KI, self.limits),
                                 _driven_inputs(KII, self.limits)])  # fmt: skip
        columns = np.arange(p)
        self._K_drive = np.vstack([KI[self.drives[0], columns], KII[self.drives[1], columns]])
        self._dt_s = float(gains.dt_s)
        self._e = np.zeros((2, p))  # [e_I; e_II] in earth axes (NED), ψ
        self.saturated = False  # any input clipped on the last tick
        self.clipped = np.zeros(m, bool)  # which

    @property
    def e_i(self) -> np.ndarray:
        return self._e[0]

    @property
    def e_ii(self) -> np.ndarray:
        return self._e[1]

    def lift_integral_du(self) -> np.ndarray:
        """What the Z integrators add to the input now (heading-free): the hover-thrust
        error they have learned, for a level hold that keeps it."""
        e_z = self._e[:, self._z_tracked]
        return -(self._K_lift[0] * e_z[0] + self._K_lift[1] * e_z[1])

    def reset(self) -> None:
        self._e[:] = 0.0

    def command(self, x_dev: np.ndarray, reference_abs: np.ndarray, heading_rad: float):
        """Input (interface units, absolute) for this tick at heading ψ (rad); advances
        the integrators it may."""
        T = heading_rotation(heading_rad)
        z = np.array(x_dev, float)
        z[self._rows] -= reference_abs - self._trim_tracked
        if self._psi is not None:
            z[self._psi] = math.remainder(z[self._psi], 2.0 * math.pi)
        z[self._xy] = T.T @ z[self._xy]
        e = self._e.copy()  # to the heading frame: each row's X, Y pair turned by −ψ
        e[:, self._xy_tracked] = e[:, self._xy_tracked] @ T
        du = -(self._Kx @ z + self._K_e @ e.ravel())
        u = self._trim_u + np.clip(du, -self.limits, self.limits)
        side = (du > self.limits).astype(float) - (du < -self.limits)  # +1 / -1: clipped high / low
        self.clipped = side != 0.0
        self.saturated = bool(self.clipped.any())
        if np.isnan(du).any():
            self.saturated = True
            return u
        # e_II += dt e_I (the old e_I), e_I += dt (r − I_r x̂); a step that would push the
        # input its integrator drives further into a limit holds
        step = np.empty_like(e)
        step[0], step[1] = z[self._rows], e[0]
        step[0] *= -1.0
        step *= self._dt_s
        step[-self._K_drive * step * side[self.drives] > 0.0] = 0.0
        e += step
        e[:, self._xy_tracked] = e[:, self._xy_tracked] @ T.T
        self._e = e
        return u


def _as_slice(indices) -> slice | np.ndarray:
    """Contiguous indices as a slice (a view, cheaper than a gather), else an array."""
    indices = list(indices)
    if indices == list(range(indices[0], indices[0] + len(indices))):
        return slice(indices[0], indices[0] + len(indices))
    return np.array(indices)


def _driven_inputs(K: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """For each integrator (column of K), the input it drives most relative to the
    input's limit."""
    return np.argmax(np.abs(K) / limits[:, None], axis=0)
