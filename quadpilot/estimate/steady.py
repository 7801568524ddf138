"""The steady-state estimator: the design's stationary Kalman gain, no covariance at run time.

x⁺ = x⁻ + K (z − ŷ) with the gain file's ``kf_K`` (the gain the time-varying
filter converges to), x⁻ = F x⁺ + B (u − u_trim) as in ``estimate.kalman``:
filterpy's ``update_steadystate`` and ``predict_steadystate``, on the same
deviation-from-trim state, the same model turned to the heading and the same
handling of the reduced model's feedthrough.  Turned by the heading ψ, the
design holds in the heading frame with the X, Y measurements turned too (their
noise is the same on both axes, so R is unchanged), so the gain at ψ is
T K T_zᵀ, T and T_z the heading rotation on the state's and on the outputs'
X, Y pair.

It is the right filter when every output arrives once a tick, on time: the
stationary gain is the optimum for exactly that.  A tick's measurements are
collected and fused together once the tick's updates are in (``fuse_due``);
a tick with only some outputs is fused with the gain's columns for those
(counted in ``partial``: not the optimal update, which only the full filter
knows), and late measurements cannot be placed at their capture time, so a
fusion delay is refused.  Multi-rate, irregular or late measurements want the
full filter (``StateEstimator``), the default.
"""

from __future__ import annotations

import math

import numpy as np

from quadpilot.estimate.kalman import StateEstimator
from quadpilot.gainfile import Gains
from quadpilot.model import state as S
from quadpilot.model.frames import heading_rotation


class SteadyStateEstimator(StateEstimator):
    """``StateEstimator``'s interface with the stationary gain: the prediction and the
    state's bookkeeping are the full filter's, the update is one product a tick."""

    def __init__(
        self,
        gains: Gains,
        initial_std: dict[str, float] | None = None,
        fusion_delay_s: float = 0.0,
    ):
        if fusion_delay_s != 0:
            raise ValueError(
                f"fusion delay {fusion_delay_s!r} s: the steady-state filter fuses on arrival "
                "(late measurements need the full filter)"
            )
        super().__init__(gains, initial_std)
        rows = gains.output_row
        self._z_xy = [rows["X"], rows["Y"]]
        R = gains.kalman.Rd[np.ix_(self._z_xy, self._z_xy)]
        if not np.allclose(R, R[0, 0] * np.eye(2)):
            raise ValueError("the steady-state gain turns with the heading only for equal, "
                             "uncorrelated X and Y measurement noise")  # fmt: skip
        self._K = gains.kalman.K
        self._names = tuple(gains.output_names)
        self._pending: dict[str, float] = {}  # this tick's measurements, latest per output
        self._turn = np.eye(2)  # the heading rotation of the latest prediction
        self.partial = 0  # ticks fused without every output

    def reset(self, x16: np.ndarray, initial_std: dict[str, float] | None = None) -> None:
        """As ``StateEstimator.reset``; the gain turns by the start heading until the
        first prediction."""
        super().reset(x16, initial_std)
        self._pending.clear()
        self._turn = heading_rotation(float(np.asarray(x16, float)[S.PSI]))

    def fuse_due(self) -> None:
        """x += T K T_zᵀ (z − ŷ) with the tick's measurements (the columns of K for the
        outputs that came)."""
        if not self._pending:
            return
        values, self._pending = self._pending, {}
        names = tuple(values) if len(values) < len(self._names) else self._names
        if names is not self._names:
            self.partial += 1
        H, D, trim_y = self._rows(names)[:3]
        z = np.fromiter((values[n] for n in names), float, len(names))
        y_pred = H @ self.kf.x + trim_y + D @ self._u_held
        if "psi" in values:  # heading innovation taken on the circle
            i = names.index("psi")
            z[i] = y_pred[i] + math.remainder(z[i] - y_pred[i], 2 * math.pi)
        innovation = z - y_pred
        at = [names.index(n) for n in ("X", "Y") if n in values]
        if len(at) == 2:
            innovation[at] = self._turn.T @ innovation[at]
        cols = [self._names.index(n) for n in names]
        dx = self._K[:, cols] @ innovation
        dx[self._xy] = self._turn @ dx[self._xy]
        self.kf.x = self.kf.x + dx

    def _fuse(self, values: dict[str, float], u_held: np.ndarray) -> None:
        """Collect a checked measurement set for ``fuse_due``."""
        self._pending.update(values)

    def _propagate(self, R: np.ndarray, du: np.ndarray) -> None:
        """The prediction of the state (no covariance to step)."""
        self.kf.x = self._predicted(self.kf.x, R, du)
        self._u_held = du
        self._turn = R
