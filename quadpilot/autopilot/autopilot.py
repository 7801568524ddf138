"""One control step for every loop: estimator, reference, servo law and supervisor, no I/O.

``Autopilot.step(t_s, measurements, vehicle)`` is the tick, as Crazyflie's
stabilizer step cuts it, in this fixed order:

1. update    — the tick's measurements, stacked into as few filter updates
               as possible, each with its own rows of H and R, each fused at
               its capture time when there is a ``fusion_delay_s`` (the
               filter then runs that far behind and the estimate is brought
               to now: ``estimate.kalman``);
2. supervise — THE failsafe decision (``supervisor.supervise``), applied here;
               then the plan's own end: touchdown after our descent;
3. command   — the flight plan's target (take-off, trajectory, landing:
               ``reference.plan``), shaped into a move the design can follow
               (``reference.shaping``), and the servo law on the estimate in
               the heading frame (tracking), plus an excitation flight's
               offsets on its trajectory (``reference.excite``); a level hold;
               a keep-alive while the vehicle lands; or nothing;
4. predict   — the estimate advanced one tick with the input just decided,
               the model turned to the heading.

It returns a ``Decision``: what to send, what to ask of the vehicle (land,
stop) and why.  The in-process simulation (``quadpilot.closedloop``), the
SITL and a real vehicle (``quadpilot.loop``) all drive this same step; the
loop around it does the I/O and carries out the requests.  The filter's
covariance work waits for ``finish_tick``, which the flight loop calls after
the setpoint is out (a step that finds it undone runs it first).

The heading the servo and the filter turn by is the estimated ψ for a design
that estimates it, else the latest measured ψ (ATTITUDE always carries it).

The estimate starts at the first step that has both a vision position and a
velocity: at those measurements plus ``initial_offset``, or at an explicit
``initial_estimate`` (the simulation's truth plus the paper's error).  The
trajectory, given as a spec string, is anchored at that first position — or,
for a flight from the ground (``takeoff``), ``takeoff.altitude_m`` above it,
where the take-off ends.  Measurement times are in the step's clock.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import math
from collections.abc import Iterable, Mapping

import numpy as np

from quadpilot.autopilot.level_hold import LevelHold
from quadpilot.autopilot.supervisor import (
    DEFAULT_LIMITS,
    FLYING,
    FlightState,
    Health,
    SupervisorLimits,
    Transition,
    supervise,
)
from quadpilot.control.servo import ServoLaw
from quadpilot.estimate.kalman import (
    DEFAULT_GATE_PROBABILITY,
    PAPER_INITIAL_ERROR,
    MeasurementRejected,
    StateEstimator,
)
from quadpilot.estimate.steady import SteadyStateEstimator
from quadpilot.gainfile import Gains
from quadpilot.measurement import POSITION, VELOCITY, Measurement
from quadpilot.model import state as S
from quadpilot.reference.base import Trajectory
from quadpilot.reference.excite import ExciteTrajectory
from quadpilot.reference.plan import DEFAULT_TAKEOFF, FlightPlan, Phase, Takeoff
from quadpilot.reference.shaping import ReferenceLimits, ReferenceShaper, limits_for
from quadpilot.reference.spec import parse_trajectory

log = logging.getLogger("quadpilot.autopilot")

TOUCHDOWN_HEIGHT_M = 0.05  # the estimate this close to the ground after our descent: down
# Below this height over the ground of a flight from the ground the innovation gate is off:
# ground contact is outside the model, so large innovations there say nothing of vision.
UNGATED_HEIGHT_M = 0.3


class Request(enum.StrEnum):
    """What the loop must ask of the vehicle, once, when the step returns it."""

    LAND = "land"  # the vehicle's land mode
    STOP = "stop"  # stop sending setpoints: the vehicle's own failsafe acts


_REQUESTS = {FlightState.LANDING: Request.LAND, FlightState.ATTITUDE_LOST: Request.STOP}


@dataclasses.dataclass(frozen=True)
class VehicleReport:
    """What the vehicle says about itself (its heartbeat, the ATTITUDE stream's age)."""

    armed: bool = True
    attitude_age_s: float = 0.0  # wall seconds since the last ATTITUDE (0 on a tick)
    in_setpoint_mode: bool = True  # its heartbeat shows the mode that flies our setpoints
    heartbeat_age_s: float = 0.0  # wall seconds since its last heartbeat
    # its own velocity estimate's down component (LOCAL_POSITION_NED.vz, m/s; None: not
    # heard), for the level hold, and its age (wall seconds)
    down_velocity_m_s: float | None = None
    down_velocity_age_s: float = 0.0


@dataclasses.dataclass(frozen=True, eq=False)
class Decision:
    """One step's outcome; arrays are this step's own copies."""

    t_s: float  # flight time (s since the estimate started)
    state: FlightState
    u: np.ndarray | None  # the input to send (interface units, absolute); None: send nothing
    request: Request | None  # set on the step that entered LANDING or ATTITUDE_LOST
    transition: Transition | None  # the state change this step made, with its reason
    reference: np.ndarray  # the plan's target in tracked order (absolute), e.g. X Y Z [psi]
    shaped: np.ndarray  # what the servo followed: the shaped reference, same order
    yaw_reference_rad: float  # the plan's heading (held, for a design that does not track it)
    phase: Phase | None  # of the flight plan (None before the estimate starts)
    estimate: np.ndarray  # the reduced state after the update (absolute)
    e_i: np.ndarray  # the servo's integrators after this step (earth axes)
    e_ii: np.ndarray
    saturated: bool  # an input was clipped at its limit
    clipped: np.ndarray  # (m,) which inputs were clipped


ESTIMATORS = {"full": StateEstimator, "steady": SteadyStateEstimator}


class Autopilot:
    """Runtime state of one flight: estimator, servo, plan, shaper, supervisor state."""

    def __init__(
        self,
        gains: Gains,
        trajectory: Trajectory | str,
        *,
        limits: SupervisorLimits = DEFAULT_LIMITS,
        initial_std: Mapping[str, float] = PAPER_INITIAL_ERROR,
        initial_offset: Mapping[str, float] | None = None,
        initial_estimate: np.ndarray | None = None,
        reference_limits: ReferenceLimits | None = None,
        takeoff: Takeoff | None = None,
        fusion_delay_s: float = 0.0,
        gate_probability: float | None = DEFAULT_GATE_PROBABILITY,
        estimator: str = "full",
    ):
        """``reference_limits`` None: ``limits_for(gains)``; ``takeoff`` None: the vehicle
        starts in the air; ``fusion_delay_s`` > 0 fuses every measurement at its capture
        time, that far behind now (the vision latency; 0: on arrival); ``estimator``
        one of ``ESTIMATORS``: "full" the time-varying filter, "steady" the design's
        stationary gain (every output once a tick, on time: ``estimate.steady``; it has
        no innovation gate, ``gate_probability`` is the full filter's)."""
        if estimator not in ESTIMATORS:
            raise ValueError(f"estimator {estimator!r}: expected one of {', '.join(ESTIMATORS)}")
        self.gains, self.limits = gains, limits
        self._trajectory_spec = trajectory
        probe = trajectory if isinstance(trajectory, Trajectory) else parse_trajectory(trajectory)
        self._excitation = probe if isinstance(probe, ExciteTrajectory) else None
        if self._excitation is not None:
            self._excitation.check_design(gains)  # the direct interface, or too large: refused
        self.takeoff = takeoff
        self._initial_std = dict(initial_std)
        gate = {"gate_probability": gate_probability} if estimator == "full" else {}
        self.estimator = ESTIMATORS[estimator](gains, initial_std=self._initial_std,
                                               fusion_delay_s=fusion_delay_s, **gate)  # fmt: skip
        self.servo = ServoLaw(gains)
        self.reference_limits = reference_limits or limits_for(gains)
        self.shaper: ReferenceShaper | None = None
        self.plan: FlightPlan | None = None
        self._initial_offset = dict(initial_offset or {})
        self._initial_estimate = initial_estimate
        self.state = FlightState.STARTING
        self.transitions: list[Transition] = []
        self.touched_down = False  # our descent reached the ground
        self.t0_s: float | None = None  # the step time at which the estimate started
        self.start_ned_m: np.ndarray | None = None  # the first vision position
        self._t_s = 0.0
        self._since_s = 0.0
        self._last_vision_s = 0.0
        self._saturated_since_s: float | None = None  # a lift/tilt input clipped every tick since
        self._off_track_since_s: float | None = None  # beyond max_track_error_m every tick since
        # The inputs whose saturation is a loss of control: all but yaw, which the
        # position does not need (per-channel anti-windup keeps the rest tracking).
        self._lift_tilt = np.array([name not in ("yaw", "yaw_rate") for name in gains.input_names])
        self._latest: dict[str, float] = {}  # the latest value of each measured name
        self._kinds_seen: set[str] = set()
        self._outputs = frozenset(gains.output_names)
        self._tracked_psi = "psi" in gains.tracked_names
        self._psi_row = gains.state_row.get("psi")
        self._hold = LevelHold(gains)
        self._learned_lift_du = np.zeros(len(gains.input_names))  # at the last vision fused
        self._reference_t_s: float | None = None  # the tick the cached reference is for
        self._reference = self._shaped = np.zeros(len(gains.tracked_names))
        self._yaw_target_rad = 0.0
        self._phase: Phase | None = None

    @property
    def filter_rejected(self) -> int:
        """Measurements the filter refused: non-finite, unknown, or beyond its gate."""
        return self.estimator.rejected + self.estimator.gated

    @property
    def t_s(self) -> float:
        """Flight time of the latest step (s since the estimate started)."""
        return self._t_s

    def flight_time_s(self, step_time_s: float) -> float:
        """A step time (e.g. the vehicle's clock) as flight time; 0 before the start."""
        return 0.0 if self.t0_s is None else step_time_s - self.t0_s

    # -- the step -------------------------------------------------------------

    def step(
        self,
        t_s: float,
        measurements: Iterable[Measurement],
        vehicle: VehicleReport = VehicleReport(),
    ) -> Decision:
        """One control tick at step time ``t_s`` (s, any clock that the measurements share)."""
        measurements = list(measurements)
        before = len(self.transitions)
        for m in measurements:
            self._latest.update(m.values)
            self._kinds_seen.add(m.kind)
        if self.state == FlightState.STARTING:
            self._start(t_s)
        new_tick = self._reference_t_s is None or self.flight_time_s(t_s) > self._reference_t_s
        self._t_s = self.flight_time_s(t_s)
        # 1. update
        if self.state in FLYING:
            self.estimator.gating = not self._near_ground()
            if new_tick:
                self.estimator.open_tick(self._t_s)
            self._update(measurements)
            self.estimator.fuse_due()
        # 2. supervise
        if self.state == FlightState.TRACKING and not self._track_error_m() <= (
            self.limits.max_track_error_m
        ):  # NaN too
            if self._off_track_since_s is None:
                self._off_track_since_s = self._t_s
        else:
            self._off_track_since_s = None
        latest = self._latest
        health = Health(
            t_s=self._t_s, in_state_s=self._t_s - self._since_s,
            vision_age_s=self._t_s - self._last_vision_s, offset_m=self._offset_m(),
            attitude_age_s=vehicle.attitude_age_s, armed=vehicle.armed,
            tilt_rad=math.acos(max(-1.0, min(1.0, math.cos(latest.get("phi", 0.0))
                                             * math.cos(latest.get("theta", 0.0))))),
            rate_rad_s=max(abs(latest.get(n, 0.0)) for n in ("P", "Q", "R")),
            saturated_s=0.0 if self._saturated_since_s is None
            else self._t_s - self._saturated_since_s,
            off_track_s=0.0 if self._off_track_since_s is None
            else self._t_s - self._off_track_since_s,
            in_setpoint_mode=vehicle.in_setpoint_mode, heartbeat_age_s=vehicle.heartbeat_age_s,
        )  # fmt: skip
        verdict = supervise(self.state, health, self.limits)
        if verdict is not None:
            if self.state == FlightState.ATTITUDE_LOST and verdict[0] == FlightState.TRACKING:
                self._restart_estimate()
            self._enter(*verdict)
        elif self._touched_down():
            self.touched_down = True
            self._enter(FlightState.LANDING, "touched down after the descent: the vehicle's "
                        "land mode disarms it")  # fmt: skip
        # 3. command
        if self.plan is not None and new_tick:
            self._advance_reference()
        heading_rad = self._heading_rad()
        u = self._command(heading_rad, vehicle)
        if self.state == FlightState.TRACKING and (self.servo.clipped & self._lift_tilt).any():
            if self._saturated_since_s is None:
                self._saturated_since_s = self._t_s
        else:
            self._saturated_since_s = None
        estimate = self.estimator.x_dev + self.gains.trim_state
        # 4. predict (the estimate is flown only while we fly the vehicle)
        if u is not None and self.state in FLYING:
            self.estimator.predict(u, heading_rad)
        transition = self.transitions[-1] if len(self.transitions) > before else None
        tracking = self.state == FlightState.TRACKING
        return Decision(
            t_s=self._t_s, state=self.state, u=u,
            request=_REQUESTS.get(self.state) if transition else None,
            transition=transition, reference=self._reference.copy(),
            shaped=self._shaped.copy(), yaw_reference_rad=self._yaw_target_rad,
            phase=self._phase, estimate=estimate,
            e_i=self.servo.e_i.copy(), e_ii=self.servo.e_ii.copy(),
            saturated=self.servo.saturated if tracking else False,
            clipped=self.servo.clipped.copy() if tracking else np.zeros(len(self.servo.limits),
                                                                         bool),
        )  # fmt: skip

    def finish_tick(self) -> None:
        """The step's deferred work (the filter's covariance steps), once the setpoint is out."""
        self.estimator.catch_up()

    def land(self, reason: str) -> Transition | None:
        """End the flight by landing.  From the ground, our own descent at the bounded rate
        (``Takeoff.descent_rate_m_s``) starts and None is returned: the step enters
        LANDING and requests the vehicle's land mode at touchdown.  Otherwise (started in
        the air, or not tracking) as ``end``: the vehicle's land mode at once."""
        if self.state == FlightState.TRACKING and self.plan is not None and self.plan.can_land:
            self.plan.land(self._t_s, self.shaper.stopping_point_ned_m())
            log.info("t=%.2f s: %s: descending at %.2f m/s", self._t_s, reason,
                     self.plan.takeoff.descent_rate_m_s)  # fmt: skip
            return None
        return self.end(reason)

    def end(self, reason: str) -> Transition | None:
        """End the flight: land if the vehicle may be flying (the caller asks it to)."""
        if self.state not in FLYING | {FlightState.STARTING}:
            return None
        self._enter(FlightState.LANDING, reason + ": landing")
        return self.transitions[-1]

    # -- the parts ------------------------------------------------------------

    def _start(self, t_s: float) -> None:
        """Start the estimate once a vision position and a velocity have arrived."""
        if not {POSITION, VELOCITY} <= self._kinds_seen:
            return
        self.t0_s = t_s
        self.start_ned_m = np.array([self._latest[n] for n in ("X", "Y", "Z")])
        if self._initial_estimate is not None:
            x16 = np.array(self._initial_estimate, float)
        else:
            x16 = self.gains.trim_x.copy()
            for name, value in self._latest.items():
                x16[S.STATE_NAMES.index(name)] = value
            for name, offset in self._initial_offset.items():
                x16[S.STATE_NAMES.index(name)] += offset
        self.estimator.reset(x16)
        start_yaw_rad = float(x16[S.PSI]) if self._psi_row is not None else self._latest.get(
            "psi", 0.0)  # fmt: skip
        trajectory = self._trajectory_spec
        if not isinstance(trajectory, Trajectory):
            anchor = self.start_ned_m.copy()
            if self.takeoff is not None:
                anchor[2] -= self.takeoff.altitude_m
            trajectory = parse_trajectory(trajectory, start_ned_m=anchor)
        ground = self.start_ned_m if self.takeoff is not None else None
        self.plan = FlightPlan(trajectory, start_yaw_rad, ground, self.takeoff or DEFAULT_TAKEOFF)
        self.shaper = ReferenceShaper(self.reference_limits, self.gains.dt_s, self.start_ned_m,
                                      start_yaw_rad)  # fmt: skip
        self._enter(FlightState.TRACKING, "estimate started at the first measurements", at_s=0.0)

    def _restart_estimate(self) -> None:
        """After a lost link: the estimate from the latest measurements, as at the start,
        and the vision age counted from now; the integrators keep what they learned."""
        x16 = self.gains.trim_x.copy()
        for name, value in self._latest.items():
            x16[S.STATE_NAMES.index(name)] = value
        self.estimator.reset(x16, initial_std=self._initial_std)
        self.estimator.open_tick(self._t_s)  # this tick, which the reset dropped
        self._last_vision_s = self._t_s

    def _update(self, measurements: list[Measurement]) -> None:
        for values, kinds, time_s in self._batches(measurements):
            try:
                self.estimator.update(values, self.flight_time_s(time_s))
            except MeasurementRejected as exc:
                # the first in a line, the rest counted (a gated stream would flood the log)
                (log.warning if self.filter_rejected == 1 else log.debug)(
                    "filter rejected: %s", exc)  # fmt: skip
                continue
            if POSITION in kinds:
                self._last_vision_s = self._t_s

    def _batches(self, measurements: list[Measurement]) -> list[tuple[dict, set, float]]:
        """The measurements as few updates as possible: one per run of distinct outputs
        captured in the same tick.

        With independent sensor noise (diagonal R) one stacked update equals
        the sequential ones, and costs a third of them; a repeated output
        (two vision messages in one tick) or another capture tick starts a new
        update so none is lost and each is fused at its own time.
        """
        half_tick_s = 0.5 * self.gains.dt_s
        batches: list[tuple[dict, set, float]] = []  # (values, kinds, capture time)
        for m in measurements:
            values = m.values
            if not values.keys() <= self._outputs:
                values = {k: v for k, v in values.items() if k in self._outputs}
            if not values:
                continue
            if (not batches or not batches[-1][0].keys().isdisjoint(values)
                    or abs(m.time_s - batches[-1][2]) > half_tick_s):  # fmt: skip
                batches.append(({}, set(), m.time_s))
            batches[-1][0].update(values)
            batches[-1][1].add(m.kind)
        return batches

    def _offset_m(self) -> float:
        """The estimate's largest offset from the start on any axis (NaN propagates)."""
        if self.start_ned_m is None:
            return math.nan
        offsets = [abs(v) for v in (self.estimator.position_ned_m - self.start_ned_m).tolist()]
        return math.nan if any(v != v for v in offsets) else max(offsets)

    def _track_error_m(self) -> float:
        """The estimate's distance from the position the servo follows (0 before a plan)."""
        if self._reference_t_s is None:
            return 0.0
        return math.dist(self.estimator.position_ned_m.tolist(), self._shaped[:3].tolist())

    def _height_m(self) -> float | None:
        """The estimate's height over the ground of a flight from the ground (else None)."""
        plan = self.plan
        if plan is None or plan.ground_ned_m is None:
            return None
        return float(plan.ground_ned_m[2] - self.estimator.position_ned_m[2])

    def _near_ground(self) -> bool:
        """The estimate within UNGATED_HEIGHT_M of the ground of a flight from the ground."""
        height_m = self._height_m()
        return height_m is not None and height_m < UNGATED_HEIGHT_M

    def _touched_down(self) -> bool:
        """Our descent has reached the ground (the estimate within TOUCHDOWN_HEIGHT_M)."""
        plan = self.plan
        if self.state != FlightState.TRACKING or plan is None or plan.landing_end_s is None:
            return False
        return self._t_s >= plan.landing_end_s and self._height_m() <= TOUCHDOWN_HEIGHT_M

    def _advance_reference(self) -> None:
        """This tick's target from the plan and its shaped version, in tracked order."""
        target = self.plan.target(self._t_s)
        shaped_ned_m, shaped_yaw_rad = self.shaper.shape(
            target.position_ned_m, target.velocity_ned_m_s, target.acceleration_ned_m_s2,
            target.yaw_rad, target.yaw_rate_rad_s,
        )  # fmt: skip
        self._reference_t_s, self._phase = self._t_s, target.phase
        self._yaw_target_rad = target.yaw_rad
        if self._tracked_psi:
            self._reference = np.array([*target.position_ned_m.tolist(), target.yaw_rad])
            self._shaped = np.array([*shaped_ned_m.tolist(), shaped_yaw_rad])
        else:
            self._reference, self._shaped = target.position_ned_m, shaped_ned_m

    def _heading_rad(self) -> float:
        if self._psi_row is not None and self.state != FlightState.STARTING:
            return float(self.estimator.x_dev[self._psi_row] + self.gains.trim_of("psi"))
        return self._latest.get("psi", 0.0)

    def _command(self, heading_rad: float, vehicle: VehicleReport) -> np.ndarray | None:
        if self.state == FlightState.STARTING:  # answer the tick while vision comes in:
            return self.gains.trim_u.copy()  # level at hover (a lockstep clock moves on)
        if self.state == FlightState.TRACKING:
            u = self._excited(self.servo.command(self.estimator.x_dev, self._shaped,
                                                 heading_rad))  # fmt: skip
            if self._last_vision_s == self._t_s:  # the hold keeps what they learned seeing
                self._learned_lift_du = self.servo.lift_integral_du()
            return u
        if self.state == FlightState.VISION_HOLD:  # level (``level_hold``)
            return self._hold.command(
                self._learned_lift_du,
                self.estimator.x_dev,
                vehicle.down_velocity_m_s,
                vehicle.down_velocity_age_s,
            )
        if self.state == FlightState.LANDING:  # answer the tick; the vehicle ignores it outside
            return self.gains.trim_u.copy()  # its setpoint mode (and a lockstep clock moves on)
        return None

    def _excited(self, u: np.ndarray) -> np.ndarray:
        """An excitation flight's offsets (``reference.excite``) on the servo's command,
        in the trajectory phase only; the sum clipped to the design's input limits (the
        servo's own clipping, which the supervisor watches, is left as it was)."""
        if self._excitation is None or self._phase != Phase.TRAJECTORY:
            return u
        du = self._excitation.input_offsets(self._t_s - self.plan.trajectory_start_s, self.gains)
        trim, limits = self.gains.trim_u, self.servo.limits
        return np.clip(u + du, trim - limits, trim + limits)

    def _enter(self, state: FlightState, reason: str, at_s: float | None = None) -> None:
        t_s = self._t_s if at_s is None else at_s
        self.transitions.append(Transition(t_s, self.state, state, reason))
        log.info("t=%.2f s: %s -> %s (%s)", t_s, self.state, state, reason)
        self.state = state
        self._since_s = t_s
