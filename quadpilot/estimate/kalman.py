"""The runtime state estimator: a filterpy ``KalmanFilter`` on the gain file's model,
turned to the vehicle's heading, with late measurements fused at their capture time.

The filter estimates the reduced state as a deviation from trim, positions in
NED.  The design model is linearized at ψ = 0; at heading ψ the same model
holds in the heading frame, so each prediction uses it turned to the current
heading: x⁻ = F x⁺ + B (u − u_trim) with F = T Φ Tᵀ, B = T Γ, Q = T Q_d Tᵀ,
T(ψ) the heading rotation of the X, Y pair (``frames.heading_rotation``) —
the state as T (Φ Tᵀ x⁺ + Γ (u − u_trim)), two turns of a pair (``kf.F``,
``kf.B`` and ``kf.Q`` stay the design's, at ψ = 0).
Measurements need no turning: vision measures X Y Z in NED, the velocity and
the gyro are in body axes.

Each measurement updates with its own rows of H and R (vision at its rate,
gyro at its own), so multi-rate sensors need no resampling; the reduced
model's feedthrough D (rotor spin-up seen by the gyro) is removed with the
input held into the tick.  The update is filterpy's (K = P Hᵀ (H P Hᵀ + R)⁻¹,
x += K (z − ŷ), Joseph-form P) and so is the prediction (P = F P Fᵀ + Q),
split in time: the gain needs only the prior covariance, so the covariance
steps wait for ``catch_up``, which the flight loop runs after the setpoint is
out, and which then prepares the next update's gain (for the outputs the
first update of the last tick measured); anything that needs P runs it
first, so results never depend on whether it was called.  The matrix steps
are compiled (numba): in numpy each is a dozen operations on 15×15 or
smaller arrays, each paying its dispatch (``scripts/bench_loop.py``).

The vision system's outputs (``GATED``: position and velocity) pass an
innovation gate first, as PX4's EKF2 and ArduPilot's EKF3 gate external
vision: their innovation y with covariance S (the rows of H P Hᵀ + R) must
have yᵀ S⁻¹ y within the chi-square quantile of its dimension at
``gate_probability``; beyond it — a vision jump, a frozen camera the vehicle
has moved away from — they are not fused and are counted (``gated``), the
rest of the update (the attitude) is.  The attitude is not gated: the gyro's
noise is so small that a gate would lock the estimate out of its own rates.

Late measurements (``fusion_delay_s`` L > 0), as PX4's EKF2 fuses them
(``EKF2_EV_DELAY``: a fusion time horizon behind now, and an output
predictor): the filter runs at the horizon t − L.  A measurement joins the
tick it was captured in and is fused when the horizon reaches that tick,
every sensor in capture order — the on-time attitude too, so a fresh gyro
does not meet a stale position; the estimate the servo uses is the horizon's
brought to now through the inputs applied since (``x_dev``).  A measurement
later than L is fused at the horizon, as late as it is, and counted
(``late``).  With L = 0 every measurement is fused on arrival.
``tests/test_estimator.py`` checks both against filterpy's own ``predict``
and ``update``.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from types import MappingProxyType

import numpy as np
from filterpy.kalman import KalmanFilter
from numba import njit
from scipy.stats import chi2

from quadpilot.gainfile import Gains
from quadpilot.model.frames import heading_rotation

# The paper's initial estimation error (Section 4): 1 cm, 0.1 m/s, 1 °/s, 1°; also the
# filter's default initial standard deviation.
PAPER_INITIAL_ERROR = MappingProxyType({
    "X": 0.01, "Y": 0.01, "Z": 0.01, "u": 0.1, "v": 0.1, "w": 0.1,
    "P": math.radians(1.0), "Q": math.radians(1.0), "R": math.radians(1.0),
    "phi": math.radians(1.0), "theta": math.radians(1.0),
})  # fmt: skip


# A genuine measurement fails the gate this rarely (about once in 10⁹ updates, a
# thousand hours at 300 updates a second); a 2 m vision jump is 40,000 on 1 cm noise.
DEFAULT_GATE_PROBABILITY = 1e-9
GATED = frozenset({"X", "Y", "Z", "u", "v", "w"})  # what the vision system measures


class MeasurementRejected(ValueError):
    """A measurement that is non-finite, names an output the filter does not have, or
    fails the innovation gate."""


@njit(cache=True)
def _state_step(x, turn, xy_row, Phi, Gamma, du):
    """T (Φ Tᵀ x + Γ du): the model step in the heading frame, the X, Y pair (rows
    xy_row, xy_row + 1) turned by ``turn`` (the 2×2 heading rotation)."""
    i = xy_row
    x_h = x.copy()
    x_h[i] = turn[0, 0] * x[i] + turn[1, 0] * x[i + 1]
    x_h[i + 1] = turn[0, 1] * x[i] + turn[1, 1] * x[i + 1]
    out = Phi @ x_h + Gamma @ du
    north = turn[0, 0] * out[i] + turn[0, 1] * out[i + 1]
    out[i + 1] = turn[1, 0] * out[i] + turn[1, 1] * out[i + 1]
    out[i] = north
    return out


@njit(cache=True)
def _update_step(x, z, H, trim_y, D, u_held, psi, K, W, gated):
    """(x + K y, y, |W y_g|²): the state updated with the innovation y = z − ŷ, ŷ =
    H x + trim + D u_held the predicted output (the heading's, at index ``psi`` ≥ 0,
    taken on the circle), and the χ² of its ``gated`` rows (``_gain_step``'s W)."""
    y = z - (H @ x + trim_y + D @ u_held)
    if psi >= 0 and abs(y[psi]) > math.pi:
        y[psi] -= 2.0 * math.pi * np.rint(y[psi] / (2.0 * math.pi))
    w = W @ y[gated]  # the gated innovations whitened
    return x + K @ y, y, w @ w


@njit(cache=True)
def _joseph_step(P, K, H, R):
    """P = (I − KH) P (I − KH)ᵀ + K R Kᵀ."""
    I_KH = np.eye(P.shape[0]) - K @ H
    return I_KH @ P @ I_KH.T + K @ R @ K.T


@njit(cache=True)
def _prediction_step(P, turn, xy_row, Phi, Qd):
    """P = F P Fᵀ + Q with F = T Φ Tᵀ, Q = T Q_d Tᵀ: T the identity with the heading
    rotation ``turn`` on the X, Y pair (rows and columns xy_row, xy_row + 1)."""
    T = np.eye(P.shape[0])
    T[xy_row : xy_row + 2, xy_row : xy_row + 2] = turn
    F = T @ Phi @ T.T
    return F @ P @ F.T + T @ Qd @ T.T


@njit(cache=True)
def _gain_step(P, H, R, gated):
    """(K, W): the Kalman gain K = P Hᵀ S⁻¹, S = H P Hᵀ + R, with S⁻¹ as numpy's and
    filterpy's ``inv`` computes it (LAPACK gesv on the identity), and the inverse W of
    the Cholesky factor of the ``gated`` rows' block of S, so that their innovation's
    yᵀ S⁻¹ y is |W y|².  NaN for both if S is not finite."""
    PHT = P @ H.T
    S = H @ PHT + R
    if not np.isfinite(S).all():
        return np.full(PHT.shape, np.nan), np.full((gated.size, gated.size), np.nan)
    K = PHT @ np.linalg.solve(S, np.eye(S.shape[0]))
    S_gated = S[gated][:, gated]
    W = np.linalg.solve(np.linalg.cholesky(S_gated), np.eye(gated.size))
    return K, np.ascontiguousarray(W)  # one layout, one compiled _update_step


@dataclasses.dataclass
class _Tick:
    """A control tick the fusion horizon has not reached yet."""

    t_s: float
    u_held: np.ndarray  # the input held into the tick (deviation from trim)
    measured: list[dict[str, float]]  # the measurement sets captured in it, in arrival order
    prediction: tuple | None = None  # (heading rotation, du) of the prediction out of it


class StateEstimator:
    """Mutable filter state around the immutable gains."""

    def __init__(
        self,
        gains: Gains,
        initial_std: dict[str, float] | None = None,
        fusion_delay_s: float = 0.0,
        gate_probability: float | None = DEFAULT_GATE_PROBABILITY,
    ):
        """``gate_probability``: of a genuine measurement failing the innovation gate
        (None: no gate, filterpy's update as it is)."""
        self.gains = gains
        if gate_probability is not None and not 0.0 < gate_probability < 1.0:
            raise ValueError(f"gate probability {gate_probability!r}: must be in (0, 1)")
        self.gate_probability = gate_probability
        n, m = len(gains.state_names), len(gains.input_names)
        self._trim_x = gains.trim_state
        self._trim_u = gains.trim_u
        self._position_rows = [gains.state_row[n] for n in ("X", "Y", "Z")]
        x_row = gains.state_row["X"]
        if gains.state_row["Y"] != x_row + 1:
            raise ValueError("the design's states must list Y right after X")
        self._xy = slice(x_row, x_row + 2)  # the pair the heading turns
        self._trim_position = self._trim_x[self._position_rows]
        self._out_row = gains.output_row
        self._out_state = {
            name: gains.state_indices[int(np.argmax(gains.model.C[i]))]
            for name, i in self._out_row.items()
        }
        self.kf = KalmanFilter(dim_x=n, dim_z=len(gains.output_names), dim_u=m)
        self.kf.x = np.zeros(n)  # a flat state, as reset leaves it (filterpy's is a column)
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
        self._rows_of: dict[tuple[str, ...], tuple] = {}
        self._update_due = None  # (K, H, R) of an update whose covariance step is due
        self._predict_due = None  # the heading rotation of a prediction whose P step is due
        self._gains_for: dict[tuple[str, ...], tuple] = {}  # _gain's, for the current P
        self._next_names: tuple[str, ...] | None = None  # the first update's after a prediction
        self._first_since_prediction = True
        if not (math.isfinite(fusion_delay_s) and fusion_delay_s >= 0):
            raise ValueError(f"fusion delay {fusion_delay_s!r} s: must be >= 0")
        self.fusion_delay_s = float(fusion_delay_s)
        self._ticks: collections.deque[_Tick] = collections.deque()  # not yet fused
        self._x_now = self.kf.x  # the horizon's estimate brought to now
        self.rejected = 0  # non-finite or unknown outputs
        self.gated = 0  # beyond the innovation gate: not fused
        self.gating = True  # False: the gate is off (the caller knows the model is wrong)
        self.late = 0  # measurements later than the fusion delay
        # Compile (or load from numba's cache) now, not on the first tick of a flight.
        self._predicted(self.kf.x, heading_rotation(0.0), self._u_held)
        one, none = np.ones((1, 1)), np.zeros(0, int)
        _gain_step(self.kf.P, np.zeros((1, n)), one, none)
        _update_step(self.kf.x, np.zeros(1), np.zeros((1, n)), np.zeros(1), np.zeros((1, m)),
                     self._u_held, -1, np.zeros((n, 1)), np.zeros((0, 0)), none)  # fmt: skip
        _joseph_step(self.kf.P, np.zeros((n, 1)), np.zeros((1, n)), one)
        _prediction_step(self.kf.P, heading_rotation(0.0), self._xy.start, gains.model.Phi,
                         gains.kalman.Qd)  # fmt: skip

    def reset(self, x16: np.ndarray, initial_std: dict[str, float] | None = None) -> None:
        """Start the estimate at a full 16-state vector (e.g. hover with an offset), and
        with ``initial_std`` its covariance anew; pending covariance work is dropped."""
        self.kf.x = np.asarray(x16, float)[list(self.gains.state_indices)] - self._trim_x
        if initial_std is not None:
            self.kf.P = np.diag([initial_std.get(s, 0.0) ** 2 for s in self.gains.state_names])
            self._update_due = self._predict_due = None
            self._gains_for.clear()
        self._x_now = self.kf.x
        self._ticks.clear()

    @property
    def x_dev(self) -> np.ndarray:
        """Estimated reduced state now, deviation from trim."""
        return self.kf.x if self.fusion_delay_s == 0 else self._x_now

    @property
    def position_ned_m(self) -> np.ndarray:
        """Estimated position X Y Z (m, NED) now, absolute."""
        return self.x_dev[self._position_rows] + self._trim_position

    # -- a tick: open, update, fuse what is due, predict ----------------------------

    def open_tick(self, t_s: float) -> None:
        """Start the control tick at time ``t_s`` (s, the clock measurements are stamped
        in); with a fusion delay, it waits for its measurements."""
        if self.fusion_delay_s > 0:
            self._ticks.append(_Tick(t_s, self._u_held.copy(), []))

    def update(self, values: dict[str, float], time_s: float | None = None) -> None:
        """Measured outputs by name (absolute values, SI units) captured at ``time_s``
        (None: now): fused now without a fusion delay, else when the horizon reaches
        their tick (``fuse_due``)."""
        if not values.keys() <= self._out_row.keys():
            self.rejected += 1
            unknown = sorted(values.keys() - self._out_row.keys())
            raise MeasurementRejected(f"no such measured output(s): {unknown}")
        if not all(map(math.isfinite, values.values())):
            self.rejected += 1
            raise MeasurementRejected(f"non-finite measurement: {values}")
        if self.fusion_delay_s == 0:
            refused = self._fuse(values, self._u_held)
            if refused is not None:
                raise MeasurementRejected(refused)
            return
        self._tick_of(self._ticks[-1].t_s if time_s is None else time_s).measured.append(
            dict(values))  # fmt: skip

    def fuse_due(self) -> None:
        """Fuse the ticks the horizon (the latest tick's time − the fusion delay) has
        reached, then bring the estimate to now through the inputs applied since."""
        if self.fusion_delay_s == 0 or not self._ticks:
            return
        horizon_s = self._ticks[-1].t_s - self.fusion_delay_s + 0.5 * self.gains.dt_s
        while self._ticks[0].prediction is not None and self._ticks[0].t_s <= horizon_s:
            tick = self._ticks.popleft()
            for values in tick.measured:
                self._fuse(values, tick.u_held)
            self._propagate(*tick.prediction)
        x = self.kf.x
        for tick in self._ticks:
            if tick.prediction is not None:
                x = self._predicted(x, *tick.prediction)
        self._x_now = x

    def predict(self, u_abs: np.ndarray, heading_rad: float) -> None:
        """x⁻ = F x⁺ + B (u − u_trim), the model turned to ``heading_rad``: advance the
        estimate one tick with the input (interface units) applied over it.  The
        covariance step waits for ``catch_up``; with a fusion delay only the estimate
        now moves, the horizon follows in ``fuse_due``."""
        du = np.asarray(u_abs, float) - self._trim_u
        R = heading_rotation(heading_rad)
        if self.fusion_delay_s == 0:
            self._propagate(R, du)
            return
        self._ticks[-1].prediction = (R, du)
        self._x_now = self._predicted(self._x_now, R, du)
        self._u_held = du

    def catch_up(self) -> None:
        """The covariance steps the last update and prediction left, in that order:
        P = (I − KH) P (I − KH)ᵀ + K R Kᵀ, then P = F P Fᵀ + Q; then the next update's
        gain, for the outputs the first update after the last prediction measured."""
        self._covariance_steps()
        if self._next_names is not None:
            self._gain(self._next_names)

    # -- the parts ----------------------------------------------------------------

    def _covariance_steps(self) -> None:
        """The covariance steps that are due (``catch_up``'s)."""
        if self._update_due is None and self._predict_due is None:
            return
        if self._update_due is not None:
            self.kf.P = _joseph_step(self.kf.P, *self._update_due)
            self._update_due = None
        if self._predict_due is not None:
            self.kf.P = _prediction_step(self.kf.P, self._predict_due, self._xy.start,
                                         self.gains.model.Phi, self.gains.kalman.Qd)  # fmt: skip
            self._predict_due = None
        self._gains_for.clear()

    def _fuse(self, values: dict[str, float], u_held: np.ndarray) -> str | None:
        """One measurement update of the state, its covariance step left due; or, beyond
        the innovation gate, nothing but the count and why (returned)."""
        self._covariance_steps()  # the gain needs this tick's prior (or the last update's) P
        names = tuple(values)
        H, D, trim_y, R, gated_rows, gate, psi = self._rows(names)
        K, W, to_gate = self._gain(names)
        z = np.fromiter(values.values(), float, len(names))
        x, y, chi_square = _update_step(self.kf.x, z, H, trim_y, D, u_held, psi, K, W, to_gate)
        if self.gating and not chi_square <= gate:
            self.gated += 1
            rest = {k: v for k, v in values.items() if k not in GATED}
            if rest:
                self._fuse(rest, u_held)
            shown = ", ".join(names[i] for i in gated_rows)
            return (f"innovation gate: {shown} χ² {chi_square:.3g} > {gate:.3g} (off by "
                    f"{np.array2string(y[gated_rows], precision=3)}): not fused")  # fmt: skip
        self.kf.x = x
        self._update_due = (K, H, R)
        if self._first_since_prediction:
            self._next_names, self._first_since_prediction = names, False
        return None

    def _gain(self, names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K, W, the rows W whitens: none without a gate) for these outputs at the current
        P (``_gain_step``), computed once per P."""
        cached = self._gains_for.get(names)
        if cached is None:
            H, _, _, R, gated_rows, gate, _ = self._rows(names)
            to_gate = gated_rows if gate < math.inf else gated_rows[:0]
            try:
                K, W = _gain_step(self.kf.P, H, R, to_gate)
            except np.linalg.LinAlgError:  # finite but broken: S not positive definite
                K, W = np.full((len(self.kf.x), len(names)), math.nan), np.zeros((0, 0))
                to_gate = gated_rows[:0]
            cached = (K, W, to_gate)
            self._gains_for[names] = cached
        return cached

    def _propagate(self, R: np.ndarray, du: np.ndarray) -> None:
        """The prediction of the state; its covariance step (with F = T Φ Tᵀ,
        Q = T Q_d Tᵀ for this heading rotation R) is left due, after the update's."""
        if self._predict_due is not None:  # the last prediction's comes first
            self._covariance_steps()
        self.kf.x = self._predicted(self.kf.x, R, du)
        self._first_since_prediction = True
        if self.fusion_delay_s == 0:
            self._u_held = du
        self._predict_due = R

    def _predicted(self, x: np.ndarray, R: np.ndarray, du: np.ndarray) -> np.ndarray:
        """T (Φ Tᵀ x + Γ du): the model step in the heading frame, X and Y turned by R."""
        return _state_step(x, R, self._xy.start, self.gains.model.Phi, self.gains.model.Gamma,
                           du)  # fmt: skip

    def _tick_of(self, time_s: float) -> _Tick:
        """The waiting tick a capture time belongs to: the latest one at or before it (half
        a tick's grace); the oldest if there is none — counted late if the horizon had
        passed it (not if it was captured before the estimate started)."""
        times = [tick.t_s for tick in self._ticks]
        grace_s = 0.5 * self.gains.dt_s
        at = int(np.searchsorted(times, time_s + grace_s, side="right")) - 1
        if at < 0:
            at = 0
            if time_s < times[-1] - self.fusion_delay_s - grace_s:
                self.late += 1
        return self._ticks[at]

    def _rows(self, names: tuple[str, ...]):
        """(H, D, trim outputs, R, the rows the gate checks, its χ² bound, the heading's
        row or −1) for a set of measured outputs, built once per set."""
        cached = self._rows_of.get(names)
        if cached is None:
            rows = [self._out_row[k] for k in names]
            gated = [i for i, k in enumerate(names) if k in GATED]
            cached = (
                self.gains.model.C[rows],
                self.gains.model.D[rows],
                np.array([self.gains.trim_x[self._out_state[k]] for k in names]),
                self.gains.kalman.Rd[np.ix_(rows, rows)],
                np.array(gated, int),
                math.inf
                if self.gate_probability is None or not gated
                else float(chi2.isf(self.gate_probability, len(gated))),
                names.index("psi") if "psi" in names else -1,
            )
            self._rows_of[names] = cached
        return cached
