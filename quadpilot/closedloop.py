"""Closed-loop flight in one process: nonlinear plant, discrete estimator and servo.

The reproduction of Bauer et al. Fig. 3-4 and every "beyond the paper" study
runs here: the nonlinear model at its physics step (1 ms), the controller at
the gain file's loop rate with the input held between ticks, the filterpy
Kalman filter started off by the paper's initial error, integrators at zero,
vehicle at hover.  Each tick: measure the true state, one ``Autopilot.step``
(update → supervise → command → predict, the same step the MAVLink flight
loop runs), then integrate the plant over the tick with the step's input.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np

from quadpilot.autopilot import Autopilot, FlightState, SupervisorLimits, Transition
from quadpilot.autopilot.supervisor import DEFAULT_LIMITS
from quadpilot.estimate.kalman import PAPER_INITIAL_ERROR
from quadpilot.gainfile import Gains
from quadpilot.measurement import KIND_OF, Measurement
from quadpilot.metrics import TrackingMetrics, vehicle_metrics
from quadpilot.model import state as S
from quadpilot.model.airframe import Airframe
from quadpilot.model.plant import DEFAULT_PHYSICS_DT_S, Plant
from quadpilot.reference.base import Trajectory


@dataclasses.dataclass(frozen=True)
class NoiseSettings:
    """Sensor noise (per-sample std) and gusts (spectral-density std), as the paper's."""

    measurement_std: dict[str, float]
    process_std: dict[str, float]
    seed: int = 0

    @classmethod
    def paper(cls, gains: Gains, seed: int = 0, gust_scale: float = 1.0) -> NoiseSettings:
        """The paper's noise model (the gain file's), its gusts scaled by ``gust_scale``."""
        noise = gains.provenance.noise
        gusts = {k: v * gust_scale for k, v in noise["process_std"].items()}
        return cls(dict(noise["measurement_std"]), gusts, seed)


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
    transitions: tuple[Transition, ...]  # the supervisor's, the first one starts tracking
    tracked_to_end: bool  # False: the supervisor ended tracking before the duration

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


def measure(
    x16: np.ndarray, t_s: float, names: tuple[str, ...], rng, std: Mapping[str, float] | None
) -> list[Measurement]:
    """The named outputs of the true state as tagged measurements, one per kind, with
    Gaussian noise when ``std`` is given (drawn in the order of ``names``)."""
    by_kind: dict[str, dict[str, float]] = {}
    for name in names:
        value = float(x16[S.STATE_NAMES.index(name)])
        if std is not None:
            value += rng.normal(0.0, std[name])
        by_kind.setdefault(KIND_OF[name], {})[name] = value
    return [Measurement(kind, t_s, values) for kind, values in by_kind.items()]


def simulate_closed_loop(
    gains: Gains,
    trajectory: Trajectory | str,
    *,
    duration_s: float,
    airframe: Airframe,
    physics_dt_s: float = DEFAULT_PHYSICS_DT_S,
    noise: NoiseSettings | None = None,
    initial_error: Mapping[str, float] = PAPER_INITIAL_ERROR,
    limits: SupervisorLimits = DEFAULT_LIMITS,
) -> FlightRecord:
    """Fly ``trajectory`` with the design in ``gains`` on the nonlinear ``airframe``.

    The flight starts at trim with the estimate off by ``initial_error`` and
    ends after ``duration_s`` or when the autopilot's supervisor ends tracking
    (the record then says why: ``transitions``, ``tracked_to_end``).
    """
    plant = Plant.from_airframe(airframe)
    dt = gains.dt_s
    n_ticks = int(round(duration_s / dt))
    rng = np.random.default_rng(noise.seed if noise else 0)
    x = gains.trim_x.copy()
    x0_est = x.copy()
    for name, err in initial_error.items():
        if name in gains.state_row:
            x0_est[S.STATE_NAMES.index(name)] += err
    autopilot = Autopilot(gains, trajectory, limits=limits, initial_std=initial_error,
                          initial_estimate=x0_est)  # fmt: skip
    gust_std = None
    if noise is not None:
        gust_std = np.array(
            [noise.process_std[S.STATE_NAMES[k]] for k in S.DISTURBANCE_STATES]
        ) / math.sqrt(dt)
    ts, xs, refs, ests, us = [], [], [], [], []
    for k in range(n_ticks):
        t = k * dt
        std = noise.measurement_std if noise else None
        decision = autopilot.step(t, measure(x, t, gains.output_names, rng, std))
        if decision.state != FlightState.TRACKING:
            break
        ts.append(t)
        xs.append(x.copy())
        refs.append(decision.reference[:3])
        ests.append(decision.estimate)
        us.append(decision.u)
        d = None if gust_std is None else rng.normal(0.0, gust_std)
        x = plant.advance(gains.interface, x, decision.u, dt, physics_dt_s, disturbance=d)
    return FlightRecord(
        t_s=np.array(ts), x=np.array(xs).reshape(-1, S.N_STATES),
        p_ref_ned_m=np.array(refs).reshape(-1, 3),
        x_est=np.array(ests).reshape(-1, len(gains.state_names)),
        u=np.array(us).reshape(-1, len(gains.input_names)),
        input_limits=gains.servo.input_limits, trim_u=gains.trim_u,
        transitions=tuple(autopilot.transitions),
        tracked_to_end=autopilot.state == FlightState.TRACKING,
    )  # fmt: skip
