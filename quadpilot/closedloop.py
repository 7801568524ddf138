"""Closed-loop flight in one process: nonlinear plant, discrete estimator and servo.

The reproduction of Bauer et al. Fig. 3-4 and every "beyond the paper" study
runs here: the nonlinear model at its physics step (1 ms), the controller at
the gain file's loop rate with the input held between ticks, the filterpy
Kalman filter started off by the paper's initial error, integrators at zero,
vehicle at hover (or on the ground, ``start="ground"``: the flight then takes
off first and lands after the trajectory).  Each tick: measure the true
state, one ``Autopilot.step`` (update → supervise → command → predict, the
same step the MAVLink flight loop runs), then integrate the plant over the
tick with the step's input and put the vehicle on the ground plane Z = 0 if
it reached it.

Sensors as the SITL's (``sitl/telemetry.py``): ATTITUDE (φ θ ψ, P Q R) on
time, the vision position and the body velocity ``vision_latency_s`` late,
stamped with their capture time; the autopilot fuses every measurement at
its capture time with the latency as its fusion delay
(``latency_compensation``), or each on arrival.
"""

from __future__ import annotations

import collections
import dataclasses
import itertools
import math
from collections.abc import Mapping

import numpy as np

from quadpilot.autopilot import Autopilot, FlightState, SupervisorLimits, Transition
from quadpilot.autopilot.supervisor import DEFAULT_LIMITS
from quadpilot.estimate.kalman import PAPER_INITIAL_ERROR
from quadpilot.gainfile import Gains
from quadpilot.measurement import ATTITUDE, KIND_OF, Measurement
from quadpilot.metrics import DEFAULT_SETTLE_S, TrackingMetrics, vehicle_metrics
from quadpilot.model import state as S
from quadpilot.model.airframe import Airframe
from quadpilot.model.fc_loop import FcLoop
from quadpilot.model.flight_controller import FlightController
from quadpilot.model.frames import rotation_ned_frd
from quadpilot.model.plant import DEFAULT_PHYSICS_DT_S, Plant, ground_contact
from quadpilot.reference.base import Trajectory
from quadpilot.reference.plan import DEFAULT_TAKEOFF, Phase, Takeoff
from quadpilot.reference.shaping import ReferenceLimits

STARTS = ("hover", "ground")
ATTITUDE_NAMES = ("phi", "theta", "psi", "P", "Q", "R")  # what ATTITUDE always carries
LANDING_TIMEOUT_S = 30.0  # flight time allowed from the end of the trajectory to touchdown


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
    """Samples at the loop rate: flight time, true state, target, estimate, input."""

    t_s: np.ndarray  # (N,) flight time
    x: np.ndarray  # (N, 16) true state
    p_ref_ned_m: np.ndarray  # (N, 3) the plan's target position
    p_shaped_ned_m: np.ndarray  # (N, 3) the shaped reference the servo followed
    yaw_ref_rad: np.ndarray  # (N,) the plan's heading
    phase: np.ndarray  # (N,) str: the plan's phase of each sample
    x_est: np.ndarray  # (N, n) estimated reduced state, absolute
    u: np.ndarray  # (N, 4) input sent, interface units
    rotor_clipped: np.ndarray  # (N,) bool: a rotor speed command at its limit
    input_limits: np.ndarray  # (4,) ± about trim
    trim_u: np.ndarray
    transitions: tuple[Transition, ...]  # the supervisor's, the first one starts tracking
    tracked_to_end: bool  # False: the supervisor ended tracking before the duration
    landed: bool  # a flight from the ground touched down after its descent

    @property
    def position_error_m(self) -> np.ndarray:
        """|p − p_target| per sample, in m."""
        return np.linalg.norm(self.x[:, S.POS] - self.p_ref_ned_m, axis=1)

    @property
    def velocity_ned_m_s(self) -> np.ndarray:
        """(N, 3) the true velocity in earth axes."""
        x = self.x
        return np.array([rotation_ned_frd(x[k, S.PHI], x[k, S.THETA], x[k, S.PSI]) @ x[k, S.VEL]
                         for k in range(len(x))]).reshape(-1, 3)  # fmt: skip

    def phases_summary(self) -> str:
        """One line per phase of the plan: when, how fast vertically, how it ended."""
        lines = []
        vz = self.velocity_ned_m_s[:, 2]
        for phase in Phase:
            on = self.phase == phase
            if not on.any():
                continue
            t = self.t_s[on]
            line = (f"{phase:10s} {t[0]:7.2f} – {t[-1] + self.dt_s:7.2f} s, climb ≤ "
                    f"{max(0.0, -vz[on].min()):.2f} m/s, descent ≤ {max(0.0, vz[on].max()):.2f} "
                    "m/s")  # fmt: skip
            if phase == Phase.LANDING:
                line += ", touched down" if self.landed else ", no touchdown"
            lines.append(line)
        return "\n".join(lines)

    @property
    def dt_s(self) -> float:
        return float(self.t_s[1] - self.t_s[0]) if len(self.t_s) > 1 else 0.0

    @property
    def trajectory_start_s(self) -> float:
        """Flight time of the first sample on the trajectory (after a take-off)."""
        on = np.flatnonzero(self.phase == Phase.TRAJECTORY)
        return float(self.t_s[on[0]]) if on.size else math.nan

    def metrics(self, settle_s: float = DEFAULT_SETTLE_S) -> TrackingMetrics:
        """Tracking metrics over the trajectory phase, its time from the trajectory's start;
        the steady window starts ``settle_s`` in (``quadpilot.metrics``)."""
        on = self.phase == Phase.TRAJECTORY
        x = self.x[on]
        return vehicle_metrics(
            self.t_s[on] - self.trajectory_start_s,
            x[:, S.POS],
            self.p_ref_ned_m[on],
            phi_rad=x[:, S.PHI],
            theta_rad=x[:, S.THETA],
            psi_rad=x[:, S.PSI],
            psi_ref_rad=self.yaw_ref_rad[on],
            vel_frd_m_s=x[:, S.VEL],
            rate_frd_rad_s=x[:, S.RATE],
            input_dev=self.u[on] - self.trim_u,
            input_limits=self.input_limits,
            rotor_clipped=self.rotor_clipped[on],
            settle_s=settle_s,
        )


def measure(
    x16: np.ndarray, t_s: float, names: tuple[str, ...], rng, std: Mapping[str, float] | None
) -> list[Measurement]:
    """The named outputs of the true state as tagged measurements, one per kind, with
    Gaussian noise when ``std`` is given (drawn in the order of ``names``), and the rest
    of ATTITUDE (the heading among it) exact, as the SITL's default angle noise is 0."""
    by_kind: dict[str, dict[str, float]] = {}
    for name in names:
        value = float(x16[S.STATE_NAMES.index(name)])
        if std is not None:
            value += rng.normal(0.0, std[name])
        by_kind.setdefault(KIND_OF[name], {})[name] = value
    attitude = by_kind.setdefault(ATTITUDE, {})
    for name in ATTITUDE_NAMES:
        attitude.setdefault(name, float(x16[S.STATE_NAMES.index(name)]))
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
    start: str = "hover",
    start_yaw_rad: float = 0.0,
    takeoff: Takeoff = DEFAULT_TAKEOFF,
    reference_limits: ReferenceLimits | None = None,
    vision_latency_s: float = 0.0,
    latency_compensation: bool = True,
    fc_loop: FcLoop | None = None,
    estimator: str = "full",
) -> FlightRecord:
    """Fly ``trajectory`` for ``duration_s`` of trajectory time with the design in
    ``gains`` on the nonlinear ``airframe`` (attitude interface: through
    ``fc_loop``, default the airframe's emulated loop), estimating with ``estimator``
    (``Autopilot``'s: "full" or "steady").

    The vehicle starts at trim (``start="hover"``) or resting on the ground
    (``"ground"``: Z = 0, the flight takes off by ``takeoff`` first and lands
    after), facing ``start_yaw_rad``, with the estimate off by
    ``initial_error``.  A trajectory given as a spec is anchored at the start
    (hover) or at the take-off's end.  The flight ends after the trajectory
    (and the landing), or when the autopilot's supervisor ends tracking (the
    record then says why: ``transitions``, ``tracked_to_end``).
    """
    if start not in STARTS:
        raise ValueError(f"start {start!r}: expected one of {', '.join(STARTS)}")
    if not (math.isfinite(vision_latency_s) and vision_latency_s >= 0):
        raise ValueError(f"vision latency {vision_latency_s!r} s: must be >= 0")
    plant = Plant.from_airframe(airframe, fc_loop)
    fc = FlightController(plant)
    dt = gains.dt_s
    rng = np.random.default_rng(noise.seed if noise else 0)
    x = gains.trim_x.copy()
    x[S.PSI] = start_yaw_rad
    x0_est = x.copy()
    for name, err in initial_error.items():
        if name in gains.state_row:
            x0_est[S.STATE_NAMES.index(name)] += err
    autopilot = Autopilot(
        gains, trajectory, limits=limits, initial_std=initial_error, initial_estimate=x0_est,
        reference_limits=reference_limits, takeoff=takeoff if start == "ground" else None,
        fusion_delay_s=vision_latency_s if latency_compensation else 0.0, estimator=estimator,
    )  # fmt: skip
    gust_std = None
    if noise is not None:
        gust_std = np.array(
            [noise.process_std[S.STATE_NAMES[k]] for k in S.DISTURBANCE_STATES]
        ) / math.sqrt(dt)
    delay_ticks = round(vision_latency_s / dt)
    in_flight: collections.deque[list[Measurement]] = collections.deque()
    rows: dict[str, list] = collections.defaultdict(list)
    trajectory_end_s = math.inf  # flight time
    tracked_to_end = False
    for k in itertools.count():
        t = k * dt
        std = noise.measurement_std if noise else None
        measurements = measure(x, t, gains.output_names, rng, std)
        in_flight.append([m for m in measurements if m.kind != ATTITUDE])
        arrived = [m for m in measurements if m.kind == ATTITUDE]
        if len(in_flight) > delay_ticks:
            arrived += in_flight.popleft()
        decision = autopilot.step(t, arrived)
        if decision.state == FlightState.STARTING:  # vision still on its way
            x = fc.advance(x, gains.interface, gains.trim_u, dt, physics_dt_s)
            continue
        if decision.state != FlightState.TRACKING:
            break
        if decision.phase == Phase.TRAJECTORY and trajectory_end_s == math.inf:
            trajectory_end_s = decision.t_s + duration_s - 0.5 * dt
        if decision.t_s >= trajectory_end_s:
            tracked_to_end = True
            if start == "hover" or decision.t_s >= trajectory_end_s + LANDING_TIMEOUT_S:
                break
            autopilot.land("trajectory finished")
        for name, value in (
            ("t", decision.t_s), ("x", x.copy()), ("ref", decision.reference[:3]),
            ("shaped", decision.shaped[:3]), ("yaw_ref", decision.yaw_reference_rad),
            ("phase", str(decision.phase)), ("est", decision.estimate), ("u", decision.u),
            ("rotor_clipped", _rotor_clipped(plant, gains.interface, x, decision.u)),
        ):  # fmt: skip
            rows[name].append(value)
        d = None if gust_std is None else rng.normal(0.0, gust_std)
        x = fc.advance(x, gains.interface, decision.u, dt, physics_dt_s, disturbance=d)
        if start == "ground":
            ground_contact(x)
    return FlightRecord(
        t_s=np.array(rows["t"]), x=np.array(rows["x"]).reshape(-1, S.N_STATES),
        p_ref_ned_m=np.array(rows["ref"]).reshape(-1, 3),
        p_shaped_ned_m=np.array(rows["shaped"]).reshape(-1, 3),
        yaw_ref_rad=np.array(rows["yaw_ref"]), phase=np.array(rows["phase"], dtype=str),
        x_est=np.array(rows["est"]).reshape(-1, len(gains.state_names)),
        u=np.array(rows["u"]).reshape(-1, len(gains.input_names)),
        rotor_clipped=np.array(rows["rotor_clipped"], bool),
        input_limits=gains.servo.input_limits, trim_u=gains.trim_u,
        transitions=tuple(autopilot.transitions),
        tracked_to_end=tracked_to_end, landed=autopilot.touched_down,
    )  # fmt: skip


def _rotor_clipped(plant: Plant, interface: str, x: np.ndarray, u: np.ndarray) -> bool:
    """A rotor speed command at the airframe's limit for input u at state x."""
    eta = plant.motor_commands(interface, x, u)
    lo, hi = plant.direct.rotor_speed_min_rad_s, plant.direct.rotor_speed_max_rad_s
    tol = 1e-9 * hi
    return bool(np.any(eta <= lo + tol) or np.any(eta >= hi - tol))
