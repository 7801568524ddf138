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

The tick's arithmetic is one compiled call (``_servo_step``): in numpy it is
fifteen small-array operations on the message-in → setpoint-out path, each
paying its dispatch (``scripts/bench_loop.py``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from quadpilot.gainfile import Gains


@njit(cache=True)
def _servo_step(x_dev, reference_dev, rows, K, z, low, high, trim_u, dt_s):
    """u (absolute) for one tick; advances e_I, e_II in ``z`` = [x̂ - I_rᵀr; e_I; e_II]
    unless the input saturates.  Returns (u, saturated)."""
    n, p = x_dev.size, rows.size
    z[:n] = x_dev
    for j in range(p):
        z[rows[j]] -= reference_dev[j]
    u = np.empty(K.shape[0])
    saturated = False
    for i in range(K.shape[0]):
        du = 0.0
        for k in range(z.size):
            du -= K[i, k] * z[k]
        if du > high[i]:
            du, saturated = high[i], True
        elif du < low[i]:
            du, saturated = low[i], True
        elif du != du:  # NaN: nothing to integrate on (and BadSetpoint keeps it off the wire)
            saturated = True
        u[i] = trim_u[i] + du
    if not saturated:
        for j in range(p):
            z[n + p + j] += dt_s * z[n + j]  # e_II += dt e_I
            z[n + j] -= dt_s * z[rows[j]]  # e_I += dt (r - I_r x̂)
    return u, saturated


class ServoLaw:
    """The integrators of one flight around the gain file's immutable servo gains."""

    def __init__(self, gains: Gains):
        self.limits = gains.servo.input_limits
        self._low = -self.limits
        self._trim_u = gains.trim_u
        self._rows = np.array(gains.tracked_rows)
        self._trim_tracked = gains.trim_state[self._rows]
        n, p, m = len(gains.state_names), len(gains.tracked_names), len(gains.input_names)
        # z = [x̂ - I_rᵀ r; e_I; e_II] with one gain [K_x K_I K_II] (zero for an absent
        # integrator); e_i and e_ii are views into it.
        self._z = np.zeros(n + 2 * p)
        self.e_i, self.e_ii = self._z[n : n + p], self._z[n + p :]
        KI, KII = gains.servo.KI, gains.servo.KII
        self._K = np.hstack([gains.servo.Kx, KI if KI.size else np.zeros((m, p)),
                             KII if KII.size else np.zeros((m, p))])  # fmt: skip
        self._dt_s = float(gains.dt_s)
        self.saturated = False
        # Compile (or load from numba's cache) now, not on the first tick of a flight.
        _servo_step(np.zeros(n), np.zeros(p), self._rows, self._K, np.zeros(n + 2 * p),
                    self._low, self.limits, self._trim_u, self._dt_s)  # fmt: skip

    def reset(self) -> None:
        self._z[:] = 0.0

    def command(self, x_dev: np.ndarray, reference_abs: np.ndarray) -> np.ndarray:
        """Input (interface units, absolute) for this tick; advances the integrators."""
        u, self.saturated = _servo_step(
            np.ascontiguousarray(x_dev, dtype=float),  # one compiled signature
            np.asarray(reference_abs, float) - self._trim_tracked, self._rows, self._K, self._z,
            self._low, self.limits, self._trim_u, self._dt_s,
        )  # fmt: skip
        return u
