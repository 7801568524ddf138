"""The runtime state estimator: a filterpy ``KalmanFilter`` on the gain file's model.

The filter estimates the reduced state as a deviation from trim.  One
``predict`` per control tick with the input held since the last tick; each
measurement updates with its own rows of H and R (vision at its rate, gyro at
its own), so multi-rate sensors need no resampling.  The reduced model's
feedthrough D (rotor spin-up seen by the gyro) is removed from the
measurement with the input the rotors are actually following.

The measurement update is filterpy's (K = PHᵀ(HPHᵀ + R)⁻¹, x += K(z - Hx),
Joseph-form P) and the prediction filterpy's (x = Φx + Γu, P = α²ΦPΦᵀ + Q),
split in time so the message-in → setpoint-out path holds only the state
steps: the gain depends on the prior covariance alone, so every covariance
step runs in ``catch_up``, after the setpoint is out, which also prepares the
update's affine form for the measurement set the last tick saw,
x⁺ = c + K z with c = x⁻ − K ŷ (ŷ the predicted output), so a tick's update
is one product.  ``tests/test_estimator.py`` checks the split against
``KalmanFilter.predict`` and ``KalmanFilter.update``.
"""

from __future__ import annotations

import math
from types import MappingProxyType

import numpy as np
from filterpy.kalman import KalmanFilter

from quadpilot.gainfile import Gains

# The paper's initial estimation error (Section 4): 1 cm, 0.1 m/s, 1 °/s, 1°; also the
# filter's default initial standard deviation.
PAPER_INITIAL_ERROR = MappingProxyType({
    "X": 0.01, "Y": 0.01, "Z": 0.01, "u": 0.1, "v": 0.1, "w": 0.1,
    "P": math.radians(1.0), "Q": math.radians(1.0), "R": math.radians(1.0),
    "phi": math.radians(1.0), "theta": math.radians(1.0),
})  # fmt: skip


class MeasurementRejected(ValueError):
    """A measurement that is non-finite or names an output the filter does not have."""


class StateEstimator:
    """Mutable filter state around the immutable gains."""

    def __init__(self, gains: Gains, initial_std: dict[str, float] | None = None):
        self.gains = gains
        n, m = len(gains.state_names), len(gains.input_names)
        self._trim_x = gains.trim_state
        self._trim_u = gains.trim_u
        self._position_rows = [gains.state_row[n] for n in ("X", "Y", "Z")]
        self._trim_position = self._trim_x[self._position_rows]
        self._out_row = gains.output_row
        self._out_state = {
            name: gains.state_indices[int(np.argmax(gains.model.C[i]))]
            for name, i in self._out_row.items()
        }
        self.kf = KalmanFilter(dim_x=n, dim_z=len(gains.output_names), dim_u=m)
        self.kf.F = gains.model.Phi.copy()
        self.kf.B = gains.model.Gamma.copy()
        self.kf.Q = gains.kalman.Qd.copy()
        self.kf.H = gains.model.C.copy()
        self.kf.R = gains.kalman.Rd.copy()
        if initial_std is None:
            self.kf.P = gains.kalman.P_posterior.copy()
        else:
            self.kf.P = np.diag([initial_std.get(s, 0.0) ** 2 for s in gains.state_names])
        self._u_held = np.zeros(m)
        self._row_cache: dict[tuple[str, ...], tuple] = {}
        self._eye = np.eye(n)
        self._prepared: dict[tuple[str, ...], tuple] = {}  # _prepare's, for the current x⁻, P
        self._pending = None  # (K, H, R) of an update whose covariance step is due
        self._covariance_due = False  # a predict whose covariance step is due
        self._expected: tuple[str, ...] | None = None  # the last update's outputs
        self.rejected = 0

    def reset(self, x16: np.ndarray, initial_std: dict[str, float] | None = None) -> None:
        """Start the estimate at a full 16-state vector (e.g. hover with an offset), and
        with ``initial_std`` its covariance anew; pending covariance work is dropped."""
        self.kf.x = np.asarray(x16, float)[list(self.gains.state_indices)] - self._trim_x
        if initial_std is not None:
            self.kf.P = np.diag([initial_std.get(s, 0.0) ** 2 for s in self.gains.state_names])
            self._pending, self._covariance_due = None, False
        self._prepared.clear()

    @property
    def x_dev(self) -> np.ndarray:
        """Estimated reduced state, deviation from trim."""
        return self.kf.x

    @property
    def position_ned_m(self) -> np.ndarray:
        """Estimated position X Y Z (m, NED), absolute."""
        return self.kf.x[self._position_rows] + self._trim_position

    def predict(self, u_abs: np.ndarray) -> None:
        """x⁻ = Φ x⁺ + Γ (u − u_trim): advance the estimate one tick with the input
        (interface units) applied over it.  The covariance step waits for ``catch_up``."""
        du = np.asarray(u_abs, float) - self._trim_u
        self.kf.x = self.kf.F @ self.kf.x + self.kf.B @ du
        self._u_held = du
        self._covariance_due = True
        self._prepared.clear()

    def catch_up(self) -> None:
        """The covariance work the last update and predict left, off the tick's path:
        the update's P step, then filterpy's P⁻ = α² Φ P Φᵀ + Q, then the gain and
        affine form of the update the last tick's measurements make likely next.
        An update that finds it not done runs it first, so results never depend
        on whether it was called."""
        self._finish_update()
        if self._covariance_due:
            F = self.kf.F
            self.kf.P = self.kf._alpha_sq * (F @ self.kf.P @ F.T) + self.kf.Q
            self._covariance_due = False
            if self._expected is not None:
                self._prepare(self._expected)

    def update(self, values: dict[str, float]) -> None:
        """Fuse measured outputs by name (absolute values, SI units)."""
        if not values.keys() <= self._out_row.keys():
            self.rejected += 1
            unknown = sorted(values.keys() - self._out_row.keys())
            raise MeasurementRejected(f"no such measured output(s): {unknown}")
        if not all(map(math.isfinite, values.values())):
            self.rejected += 1
            raise MeasurementRejected(f"non-finite measurement: {values}")
        key = tuple(values)
        z = np.fromiter(values.values(), float, len(key))
        self.catch_up()  # a second update in one tick starts from the first's P
        K, c, y_pred, H, R = self._prepare(key)
        if "psi" in values:  # heading innovation taken on the circle
            i = key.index("psi")
            z[i] = y_pred[i] + math.remainder(z[i] - y_pred[i], 2 * math.pi)
        self.kf.x = c + K @ z
        self._pending = (K, H, R)
        self._expected = key

    def _prepare(self, names: tuple[str, ...]) -> tuple:
        """(K, c, ŷ, H, R) for these outputs at the current x⁻ and P, once per tick.

        ŷ = H x⁻ + trim + D u_held is the predicted absolute output, K the
        Kalman gain, and c = x⁻ − K ŷ, so that x⁺ = x⁻ + K (z − ŷ) = c + K z.
        """
        prepared = self._prepared.get(names)
        if prepared is None:
            H, D, trim_y, R = self._rows(names)
            PHT = self.kf.P @ H.T
            K = PHT @ np.linalg.inv(H @ PHT + R)
            y_pred = H @ self.kf.x + trim_y + D @ self._u_held
            prepared = (K, self.kf.x - K @ y_pred, y_pred, H, R)
            self._prepared[names] = prepared
        return prepared

    def _finish_update(self) -> None:
        """The covariance step of the last update: P = (I-KH)P(I-KH)ᵀ + KRKᵀ."""
        if self._pending is None:
            return
        K, H, R = self._pending
        I_KH = self._eye - K @ H
        self.kf.P = I_KH @ self.kf.P @ I_KH.T + K @ R @ K.T
        self._pending = None
        self._prepared.clear()

    def _rows(self, names: tuple[str, ...]):
        """(H, D, trim outputs, R) for a set of measured outputs, built once per set."""
        cached = self._row_cache.get(names)
        if cached is None:
            rows = [self._out_row[k] for k in names]
            cached = (
                self.gains.model.C[rows],
                self.gains.model.D[rows],
                np.array([self.gains.trim_x[self._out_state[k]] for k in names]),
                self.gains.kalman.Rd[np.ix_(rows, rows)],
            )
            self._row_cache[names] = cached
        return cached
