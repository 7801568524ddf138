"""The runtime state estimator: a filterpy ``KalmanFilter`` on the gain file's model.

The filter estimates the reduced state as a deviation from trim.  One
``predict`` per control tick with the input held since the last tick; each
measurement updates with its own rows of H and R (vision at its rate, gyro at
its own), so multi-rate sensors need no resampling.  The reduced model's
feedthrough D (rotor spin-up seen by the gyro) is removed from the
measurement with the input the rotors are actually following.
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import KalmanFilter

from quadpilot.design.gainfile import Gains


class MeasurementRejected(ValueError):
    """A measurement that is non-finite or names an output the filter does not have."""


class StateEstimator:
    """Mutable filter state around the immutable gains."""

    def __init__(self, gains: Gains, initial_std: dict[str, float] | None = None):
        self.gains = gains
        n, m = len(gains.state_names), len(gains.input_names)
        self._trim_x = gains["trim_x"][list(gains.state_indices)]
        self._trim_u = gains["trim_u"]
        self._out_row = {name: i for i, name in enumerate(gains.output_names)}
        self._out_state = {
            name: gains.state_indices[int(np.argmax(gains["C"][i]))]
            for name, i in self._out_row.items()
        }
        self.kf = KalmanFilter(dim_x=n, dim_z=len(gains.output_names), dim_u=m)
        self.kf.F = gains["Phi"].copy()
        self.kf.B = gains["Gamma"].copy()
        self.kf.Q = gains["kf_Qd"].copy()
        self.kf.H = gains["C"].copy()
        self.kf.R = gains["kf_Rd"].copy()
        if initial_std is None:
            self.kf.P = gains["kf_P_posterior"].copy()
        else:
            self.kf.P = np.diag([initial_std.get(s, 0.0) ** 2 for s in gains.state_names])
        self._u_held = np.zeros(m)
        self._row_cache: dict[tuple[str, ...], tuple] = {}
        self.rejected = 0

    def reset(self, x16: np.ndarray) -> None:
        """Start the estimate at a full 16-state vector (e.g. hover with an offset)."""
        self.kf.x = (np.asarray(x16, float)[list(self.gains.state_indices)] - self._trim_x).copy()

    @property
    def x_dev(self) -> np.ndarray:
        """Estimated reduced state, deviation from trim."""
        return self.kf.x

    def estimate(self, name: str) -> float:
        """Absolute estimate of a reduced state by name (trim added back)."""
        i = self.gains.state_names.index(name)
        return float(self.kf.x[i] + self._trim_x[i])

    def predict(self, u_abs: np.ndarray) -> None:
        """Advance one tick with the input (interface units) applied over it."""
        du = np.asarray(u_abs, float) - self._trim_u
        self.kf.predict(u=du)
        self._u_held = du

    def update(self, values: dict[str, float]) -> None:
        """Fuse measured outputs by name (absolute values, SI units)."""
        names = [k for k in values if k in self._out_row]
        if len(names) != len(values):
            unknown = sorted(set(values) - set(names))
            self.rejected += 1
            raise MeasurementRejected(f"no such measured output(s): {unknown}")
        z = np.array([values[k] for k in names], float)
        if not np.all(np.isfinite(z)):
            self.rejected += 1
            raise MeasurementRejected(f"non-finite measurement: {values}")
        H, D, trim_y, R = self._rows(tuple(names))
        y = z - trim_y - D @ self._u_held
        if "psi" in names:  # heading innovation taken on the circle
            i = names.index("psi")
            predicted = H[i] @ self.kf.x
            y[i] = predicted + math.remainder(y[i] - predicted, 2 * math.pi)
        self.kf.update(y, R=R, H=H)

    def _rows(self, names: tuple[str, ...]):
        """(H, D, trim outputs, R) for a set of measured outputs, built once per set."""
        cached = self._row_cache.get(names)
        if cached is None:
            rows = [self._out_row[k] for k in names]
            cached = (
                self.gains["C"][rows],
                self.gains["D"][rows],
                np.array([self.gains["trim_x"][self._out_state[k]] for k in names]),
                self.gains["kf_Rd"][np.ix_(rows, rows)],
            )
            self._row_cache[names] = cached
        return cached
