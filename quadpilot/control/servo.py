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
from numba import njit

from quadpilot.gainfile import Gains


@njit(cache=True)
def _servo_step(z, e, c, s, rows, x_row, y_row, x_col, y_col, K_x, K_I, K_II, drives, limits,
                trim_u, dt_s, clipped):  # fmt: skip
    """One tick of the law: the input u (absolute) and whether any was clipped or NaN, from
    z = x̂ − I_rᵀ r (ψ wrapped, earth axes; turned here, in place) and the integrators
    e = [e_I; e_II] (earth axes, advanced in place unless an input is NaN); fills
    ``clipped``."""
    # to the heading frame: each X, Y pair turned by −ψ
    zx, zy = z[x_row], z[y_row]
    z[x_row], z[y_row] = c * zx + s * zy, c * zy - s * zx
    e_h = e.copy()
    for k in range(2):
        ex, ey = e[k, x_col], e[k, y_col]
        e_h[k, x_col], e_h[k, y_col] = c * ex + s * ey, c * ey - s * ex
    m, n, p = trim_u.size, z.size, rows.size
    u, side = np.empty(m), np.zeros(m)  # side: +1 / −1 clipped high / low
    finite = True
    for i in range(m):
        du = 0.0
        for k in range(n):
            du -= K_x[i, k] * z[k]
        for j in range(p):
            du -= K_I[i, j] * e_h[0, j] + K_II[i, j] * e_h[1, j]
        if du > limits[i]:
            du, side[i] = limits[i], 1.0
        elif du < -limits[i]:
            du, side[i] = -limits[i], -1.0
        finite = finite and du == du
        clipped[i] = side[i] != 0.0
        u[i] = trim_u[i] + du
    if not finite:  # nothing to integrate on (and BadSetpoint keeps it off the wire)
        return u, True
    # e_II += dt e_I (the old e_I), e_I += dt (r − I_r x̂); a step that would push the
    # input its integrator drives further into a limit holds
    for j in range(p):
        step_ii, step_i = dt_s * e_h[0, j], -dt_s * z[rows[j]]
        if not -K_II[drives[1, j], j] * step_ii * side[drives[1, j]] > 0.0:
            e_h[1, j] += step_ii
        if not -K_I[drives[0, j], j] * step_i * side[drives[0, j]] > 0.0:
            e_h[0, j] += step_i
    # back to earth axes
    e[:] = e_h
    for k in range(2):
        ex, ey = e_h[k, x_col], e_h[k, y_col]
        e[k, x_col], e[k, y_col] = c * ex - s * ey, s * ex + c * ey
    return u, side.any()


class ServoLaw:
    """The integrators of one flight around the gain file's immutable servo gains."""

    def __init__(self, gains: Gains):
        p, m = len(gains.tracked_names), len(gains.input_names)
        self.limits = gains.servo.input_limits
        self._trim_u = gains.trim_u
        self._rows = np.array(gains.tracked_rows)  # I_r
        self._tracked = _as_slice(gains.tracked_rows)  # the same, a view where contiguous
        self._trim_tracked = gains.trim_state[self._rows]
        self._x_row, self._y_row = gains.state_row["X"], gains.state_row["Y"]
        self._x_col, self._y_col = (gains.tracked_names.index(n) for n in ("X", "Y"))
        self._psi = gains.state_row["psi"] if "psi" in gains.tracked_names else None
        self._Kx = gains.servo.Kx
        self._KI = gains.servo.KI if gains.servo.KI.size else np.zeros((m, p))
        self._KII = gains.servo.KII if gains.servo.KII.size else np.zeros((m, p))
        z_col = gains.tracked_names.index("Z")
        self._K_lift = np.stack([self._KI[:, z_col], self._KII[:, z_col]])  # the Z integrators'
        self._z_tracked = z_col
        self.drives = np.vstack([_driven_inputs(self._KI, self.limits),
                                 _driven_inputs(self._KII, self.limits)])  # fmt: skip
        self._dt_s = float(gains.dt_s)
        self._e = np.zeros((2, p))  # [e_I; e_II] in earth axes (NED), ψ
        self.saturated = False  # any input clipped (or NaN) on the last tick
        self.clipped = np.zeros(m, bool)  # which were clipped
        # Compile (or load from numba's cache) now, not on the first tick of a flight.
        self._step(np.zeros(len(gains.state_names)), 1.0, 0.0, np.zeros((2, p)))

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
        z = np.array(x_dev, float)
        z[self._tracked] -= reference_abs - self._trim_tracked
        if self._psi is not None:
            z[self._psi] = math.remainder(z[self._psi], 2.0 * math.pi)
        u, self.saturated = self._step(z, math.cos(heading_rad), math.sin(heading_rad), self._e)
        return u

    def _step(self, z: np.ndarray, c: float, s: float, e: np.ndarray) -> tuple[np.ndarray, bool]:
        self.clipped = np.zeros(len(self.limits), bool)
        return _servo_step(z, e, c, s, self._rows, self._x_row, self._y_row, self._x_col,
                           self._y_col, self._Kx, self._KI, self._KII, self.drives, self.limits,
                           self._trim_u, self._dt_s, self.clipped)  # fmt: skip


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
