"""Closed-loop flight in one process: nonlinear plant, discrete estimator and servo.

The reproduction of Bauer et al. Fig. 3-4 and every "beyond the paper" study
runs here: the nonlinear model at its physics step (1 ms), the controller at
the gain file's loop rate with the input held between ticks, the filterpy
Kalman filter started off by the paper's initial error, integrators at zero,
vehicle at hover.  Each tick, in a fixed order: measure → update → command →
integrate the plant over the tick → predict.  The SITL flight loop follows
the same order over MAVLink.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from quadpilot.control.servo import ServoLaw
from quadpilot.estimate.kalman import StateEstimator
from quadpilot.gainfile import Gains
from quadpilot.metrics import TrackingMetrics, vehicle_metrics
from quadpilot.model import state as S
from quadpilot.model.airframe import Airframe
from quadpilot.model.plant import DEFAULT_PHYSICS_DT_S, Plant
from quadpilot.reference.base import Trajectory

# The paper's initial estimation error (Section 4): 1 cm, 0.1 m/s, 1 °/s, 1°.
PAPER_INITIAL_ERROR = {
    "X": 0.01, "Y": 0.01, "Z": 0.01, "u": 0.1, "v": 0.1, "w": 0.1,
    "P": math.radians(1.0), "Q": math.radians(1.0), "R": math.radians(1.0),
    "phi": math.radians(1.0), "theta": math.radians(1.0),
}  # fmt: skip


@dataclasses.dataclass(frozen=True)
class NoiseSettings:
    """Sensor noise (per-sample std) and gusts (spectral-density std), as the paper's."""

    measurement_std: dict[str, float]
    process_std: dict[str, float]
    seed: int = 0

    @classmethod
    def paper(cls, gains: Gains, seed: int = 0) -> NoiseSettings:
        return cls(
            dict(gains.provenance.noise["measurement_std"]),
            dict(gains.provenance.noise["process_std"]),
            seed,
        )


@dataclasses.dataclass(frozen=True)
class FlightRecord:
    """Samples at the loop rate: time, true state, reference, estimate, input."""

    t_s: np.ndarray  # (N,)
    x: np.ndarray  # (N, 16) true state
    p_ref_ned_m: np.ndarray  # (N, 3)
    x_est: np.ndarray  # (N, n) estimated reduced state, absolute
    u: np.ndarray  # (N, 4) input sent, interface units
    input_limits: np.ndarray  # (4,) ± about trim
    trim_u: np.ndarray

    @property
    def position_error_m(self) -> np.ndarray:
        return np.linalg.norm(self.x[:, S.POS] - self.p_ref_ned_m, axis=1)

    def metrics(self, settle_s: float | None = None) -> TrackingMetrics:
        """Tracking metrics; the steady window starts after the transient or at ``settle_s``."""
        return vehicle_metrics(
            self.t_s,
            self.x[:, S.POS],
            self.p_ref_ned_m,
            phi_rad=self.x[:, S.PHI],
            theta_rad=self.x[:, S.THETA],
            vel_frd_m_s=self.x[:, S.VEL],
            rate_frd_rad_s=self.x[:, S.RATE],
            input_dev=self.u - self.trim_u,
            input_limits=self.input_limits,
            settle_s=settle_s,
        )


def measure(x16: np.ndarray, names: tuple[str, ...], rng, std: dict[str, float] | None):
    """The named outputs of the true state, with Gaussian noise when ``std`` is given."""
    out = {}
    for name in names:
        value = float(x16[S.STATE_NAMES.index(name)])
        if std is not None:
            value += rng.normal(0.0, std[name])
        out[name] = value
    return out


def simulate_closed_loop(
    gains: Gains,
    trajectory: Trajectory,
    *,
    duration_s: float,
    airframe: Airframe,
    physics_dt_s: float = DEFAULT_PHYSICS_DT_S,
    noise: NoiseSettings | None = None,
    initial_error: dict[str, float] = PAPER_INITIAL_ERROR,
) -> FlightRecord:
    """Fly ``trajectory`` with the design in ``gains`` on the nonlinear ``airframe``."""
    plant = Plant.from_airframe(airframe)
    dt = gains.dt_s
    n_ticks = int(round(duration_s / dt))
    rng = np.random.default_rng(noise.seed if noise else 0)
    x = gains.trim_x.copy()
    est = StateEstimator(gains, initial_std=initial_error)
    x0_est = x.copy()
    for name, err in initial_error.items():
        if name in gains.state_names:
            x0_est[S.STATE_NAMES.index(name)] += err
    est.reset(x0_est)
    servo = ServoLaw(gains)
    tracked_rows = [S.STATE_NAMES.index(n) for n in gains.tracked_names]
    gust_std = None
    if noise is not None:
        gust_std = np.array(
            [noise.process_std[S.STATE_NAMES[k]] for k in S.DISTURBANCE_STATES]
        ) / math.sqrt(dt)
    ts, xs, refs, ests, us = [], [], [], [], []
    for k in range(n_ticks):
        t = k * dt
        est.update(measure(x, gains.output_names, rng, noise.measurement_std if noise else None))
        ref = np.zeros(len(tracked_rows))
        ref[:3] = trajectory.position_ned_m(t)
        if len(tracked_rows) > 3:
            ref[3:] = gains.trim_x[tracked_rows[3:]]
        u = servo.command(est.x_dev, ref)
        ts.append(t)
        xs.append(x.copy())
        refs.append(ref[:3])
        ests.append(est.x_dev + gains.trim_x[list(gains.state_indices)])
        us.append(u)
        d = None if gust_std is None else rng.normal(0.0, gust_std)
        x = plant.advance(gains.interface, x, u, dt, physics_dt_s, disturbance=d)
        est.predict(u)
    return FlightRecord(
        t_s=np.array(ts), x=np.array(xs), p_ref_ned_m=np.array(refs), x_est=np.array(ests),
        u=np.array(us), input_limits=gains.servo.input_limits, trim_u=gains.trim_u,
    )  # fmt: skip
