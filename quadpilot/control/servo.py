"""The runtime LQ servo law: integrators, saturation, anti-windup.

u = u_trim - K_x (x̂ - I_rᵀ r) - K_I e_I - K_II e_II, with x̂ the estimated
deviation from trim.  The paper's eq. 2 feeds the tracked states back
unshifted (u = -K_x x̂ - …) and uses the shift only for its 0-integrator
"state transformed" design; applying the shift to every design leaves the
closed-loop poles unchanged but adds a proportional path from r, which on
our plant halves the spiral tracking error and is what gets the double
integrator under 1 cm after ≈ 3 s.  The integrators run the same
forward-Euler recursion the discrete design assumed:
e_I ← e_I + dt (r - I_r x̂), e_II ← e_II + dt e_I.  Inputs saturate at the
design limits; while saturated the integrators hold (conditional
integration), so they cannot wind up.  Starts at zero error states.
"""

from __future__ import annotations

import numpy as np

from quadpilot.design.gainfile import Gains


class ServoLaw:
    def __init__(self, gains: Gains):
        self.gains = gains
        self.Kx, self.KI, self.KII = gains["Kx"], gains["KI"], gains["KII"]
        self.limits = gains["input_limits"]
        self._low = -self.limits
        self._trim_u = gains["trim_u"]
        self._trim_tracked = np.array(
            [gains["trim_x"][gains.state_indices[gains.state_names.index(n)]]
             for n in gains.tracked_names]
        )  # fmt: skip
        rows = [gains.state_names.index(n) for n in gains.tracked_names]
        contiguous = rows == list(range(rows[0], rows[0] + len(rows)))
        self._tracked_rows = slice(rows[0], rows[0] + len(rows)) if contiguous else rows
        n, p, m = len(gains.state_names), len(gains.tracked_names), len(gains.input_names)
        # z = [x̂ - I_rᵀ r; e_I; e_II] in one vector with one gain [K_x K_I K_II] (zero
        # for an absent integrator), so the tick does one product; e_i, e_ii are views.
        self._z = np.zeros(n + 2 * p)
        self._x_t, self.e_i, self.e_ii = self._z[:n], self._z[n : n + p], self._z[n + p :]
        self._K = np.hstack([self.Kx, self.KI if self.KI.size else np.zeros((m, p)),
                             self.KII if self.KII.size else np.zeros((m, p))])  # fmt: skip
        self._dt_s = gains.dt_s
        self.saturated = False

    def reset(self) -> None:
        self._z[:] = 0.0

    def command(self, x_dev: np.ndarray, reference_abs: np.ndarray) -> np.ndarray:
        """Input (interface units, absolute) for this tick; advances the integrators."""
        x_t = self._x_t
        x_t[:] = x_dev
        x_t[self._tracked_rows] -= reference_abs - self._trim_tracked
        du = -(self._K @ self._z)
        clipped = np.minimum(np.maximum(du, self._low), self.limits)
        self.saturated = bool((clipped != du).any())
        if not self.saturated:
            self.e_ii += self._dt_s * self.e_i
            self.e_i -= self._dt_s * x_t[self._tracked_rows]  # r - I_r x̂
        return self._trim_u + clipped
