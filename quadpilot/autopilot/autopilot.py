"""One control step for every loop: estimator, servo law and supervisor, no I/O.

``Autopilot.step(t_s, measurements, vehicle)`` is the tick, as Crazyflie's
stabilizer step cuts it, in this fixed order:

1. update    — the tick's measurements, stacked into as few filter updates
               as possible, each with its own rows of H and R;
2. supervise — THE failsafe decision (``supervisor.supervise``), applied here;
3. command   — the servo law on the estimate (tracking), a level hold, a
               keep-alive while the vehicle lands, or nothing;
4. predict   — the estimate advanced one tick with the input just decided.

It returns a ``Decision``: what to send, what to ask of the vehicle (land,
stop) and why.  The in-process simulation (``quadpilot.closedloop``), the
SITL and a real vehicle (``quadpilot.loop``) all drive this same step; the
loop around it does the I/O and carries out the requests.  The filter's
covariance work waits for ``finish_tick``, which the flight loop calls after
the setpoint is out (a step that finds it undone runs it first).

The estimate starts at the first step that has both a vision position and a
velocity: at those measurements plus ``initial_offset``, or at an explicit
``initial_estimate`` (the simulation's truth plus the paper's error).  The
trajectory, given as a spec string, is anchored at that first position; the
tracked states beyond position (heading) hold their initial estimate.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import math
from collections.abc import Iterable, Mapping

import numpy as np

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
from quadpilot.estimate.kalman import PAPER_INITIAL_ERROR, MeasurementRejected, StateEstimator
from quadpilot.gainfile import Gains
from quadpilot.measurement import POSITION, VELOCITY, Measurement
from quadpilot.model import state as S
from quadpilot.reference.base import Trajectory
from quadpilot.reference.spec import parse_trajectory

log = logging.getLogger("quadpilot.autopilot")

_LEVEL_STATES = ("P", "Q", "R", "phi", "theta", "psi")  # the level hold's feedback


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


@dataclasses.dataclass(frozen=True, eq=False)
class Decision:
    """One step's outcome; arrays are this step's own copies."""

    t_s: float  # flight time (s since the estimate started)
    state: FlightState
    u: np.ndarray | None  # the input to send (interface units, absolute); None: send nothing
    request: Request | None  # set on the step that entered LANDING or ATTITUDE_LOST
    transition: Transition | None  # the state change this step made, with its reason
    reference: np.ndarray  # tracked reference (absolute), e.g. X Y Z [psi]
    estimate: np.ndarray  # the reduced state after the update (absolute)
    e_i: np.ndarray  # the servo's integrators after this step
    e_ii: np.ndarray
    saturated: bool  # an input was clipped at its limit


class Autopilot:
    """Runtime state of one flight: estimator, servo, supervisor state, reference."""

    def __init__(
        self,
        gains: Gains,
        trajectory: Trajectory | str,
        *,
        limits: SupervisorLimits = DEFAULT_LIMITS,
        initial_std: Mapping[str, float] = PAPER_INITIAL_ERROR,
        initial_offset: Mapping[str, float] | None = None,
        initial_estimate: np.ndarray | None = None,
    ):
        self.gains, self.limits = gains, limits
        self._trajectory_spec = trajectory
        self.trajectory = trajectory if isinstance(trajectory, Trajectory) else None
        self._initial_std = dict(initial_std)
        self.estimator = StateEstimator(gains, initial_std=self._initial_std)
        self.servo = ServoLaw(gains)
        self._initial_offset = dict(initial_offset or {})
        self._initial_estimate = initial_estimate
        self.state = FlightState.STARTING
        self.transitions: list[Transition] = []
        self.filter_rejected = 0
        self.t0_s: float | None = None  # the step time at which the estimate started
        self.start_ned_m: np.ndarray | None = None  # the first vision position
        self._t_s = 0.0
        self._since_s = 0.0
        self._last_vision_s = 0.0
        self._saturated_since_s: float | None = None  # the servo saturated on every tick since
        self._latest: dict[str, float] = {}  # the latest value of each measured name
        self._kinds_seen: set[str] = set()
        self._outputs = frozenset(gains.output_names)
        self._reference = np.zeros(len(gains.tracked_names))
        self._level_rows = [gains.state_row[n] for n in _LEVEL_STATES if n in gains.state_row]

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
        self._t_s = self.flight_time_s(t_s)
        # 1. update
        if self.state in FLYING:
            self._update(measurements)
        # 2. supervise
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
            in_setpoint_mode=vehicle.in_setpoint_mode, heartbeat_age_s=vehicle.heartbeat_age_s,
        )  # fmt: skip
        verdict = supervise(self.state, health, self.limits)
        if verdict is not None:
            if self.state == FlightState.ATTITUDE_LOST and verdict[0] == FlightState.TRACKING:
                self._restart_estimate()
            self._enter(*verdict)
        # 3. command
        reference = self._reference_at(self._t_s)
        u = self._command(reference)
        if self.state == FlightState.TRACKING and self.servo.saturated:
            if self._saturated_since_s is None:
                self._saturated_since_s = self._t_s
        else:
            self._saturated_since_s = None
        estimate = self.estimator.x_dev + self.gains.trim_state
        # 4. predict
        if u is not None and self.state != FlightState.STARTING:
            self.estimator.predict(u)
        transition = self.transitions[-1] if len(self.transitions) > before else None
        return Decision(
            t_s=self._t_s, state=self.state, u=u,
            request=_REQUESTS.get(self.state) if transition else None,
            transition=transition, reference=reference, estimate=estimate,
            e_i=self.servo.e_i.copy(), e_ii=self.servo.e_ii.copy(),
            saturated=self.servo.saturated if self.state == FlightState.TRACKING else False,
        )  # fmt: skip

    def finish_tick(self) -> None:
        """The step's deferred work (the filter's covariance steps), once the setpoint is out."""
        self.estimator.catch_up()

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
        if self.trajectory is None:
            self.trajectory = parse_trajectory(self._trajectory_spec, start_ned_m=self.start_ned_m)
        self._reference[3:] = [x16[S.STATE_NAMES.index(n)] for n in self.gains.tracked_names[3:]]
        self._enter(FlightState.TRACKING, "estimate started at the first measurements", at_s=0.0)

    def _restart_estimate(self) -> None:
        """After a lost link: the estimate from the latest measurements, as at the start,
        and the vision age counted from now; the integrators keep what they learned."""
        x16 = self.gains.trim_x.copy()
        for name, value in self._latest.items():
            x16[S.STATE_NAMES.index(name)] = value
        self.estimator.reset(x16, initial_std=self._initial_std)
        self._last_vision_s = self._t_s

    def _update(self, measurements: list[Measurement]) -> None:
        for values, kinds in self._batches(measurements):
            try:
                self.estimator.update(values)
            except MeasurementRejected as exc:
                self.filter_rejected += 1
                log.warning("filter rejected: %s", exc)
                continue
            if POSITION in kinds:
                self._last_vision_s = self._t_s

    def _batches(self, measurements: list[Measurement]) -> list[tuple[dict[str, float], set]]:
        """The measurements as few updates as possible: one per run of distinct outputs.

        With independent sensor noise (diagonal R) one stacked update equals
        the sequential ones, and costs a third of them; a repeated output
        (two vision messages in one tick) starts a new update so none is lost.
        """
        batches: list[tuple[dict[str, float], set]] = []
        for m in measurements:
            values = {k: v for k, v in m.values.items() if k in self._outputs}
            if not values:
                continue
            if not batches or batches[-1][0].keys() & values.keys():
                batches.append(({}, set()))
            batches[-1][0].update(values)
            batches[-1][1].add(m.kind)
        return batches

    def _offset_m(self) -> float:
        """The estimate's largest offset from the start on any axis (NaN propagates)."""
        if self.start_ned_m is None:
            return math.nan
        offsets = [abs(v) for v in (self.estimator.position_ned_m - self.start_ned_m).tolist()]
        return math.nan if any(v != v for v in offsets) else max(offsets)

    def _reference_at(self, t_s: float) -> np.ndarray:
        ref = self._reference.copy()
        if self.trajectory is not None:
            ref[:3] = self.trajectory.position_ned_m(t_s)
        return ref

    def _command(self, reference: np.ndarray) -> np.ndarray | None:
        if self.state == FlightState.STARTING:  # answer the tick while vision comes in:
            return self.gains.trim_u.copy()  # level at hover (a lockstep clock moves on)
        if self.state == FlightState.TRACKING:
            return self.servo.command(self.estimator.x_dev, reference)
        if self.state == FlightState.VISION_HOLD:
            return self._level_hold()
        if self.state == FlightState.LANDING:  # answer the tick; the vehicle ignores it outside
            return self.gains.trim_u.copy()  # its setpoint mode (and a lockstep clock moves on)
        return None

    def _level_hold(self) -> np.ndarray:
        """Level at hover thrust: trim input, plus (direct) the design's attitude feedback."""
        u = self.gains.trim_u.copy()
        if self.gains.interface == "direct":
            rows = self._level_rows
            du = -self.gains.servo.Kx[:, rows] @ self.estimator.x_dev[rows]
            limits = self.gains.servo.input_limits
            u += np.clip(du, -limits, limits)
        return u

    def _enter(self, state: FlightState, reason: str, at_s: float | None = None) -> None:
        t_s = self._t_s if at_s is None else at_s
        self.transitions.append(Transition(t_s, self.state, state, reason))
        log.info("t=%.2f s: %s -> %s (%s)", t_s, self.state, state, reason)
        self.state = state
        self._since_s = t_s
