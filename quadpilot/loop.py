"""The real-time flight loop: MAVLink in, Kalman filter and LQ servo, setpoints out.

Ticks are driven by the vehicle's ATTITUDE stream (so the loop runs in SITL
lockstep, one answer per tick), with a wall-clock fallback that notices a
lost stream.  Every tick, in this fixed order (the order of
``quadpilot.closedloop``):

1. measure  — sensor messages received since the last tick, decoded and
              checked (``link.measurements``), in arrival order;
2. update   — stacked into as few filter updates as possible, each with
              its own rows of H and R;
3. supervise — THE failsafe decision (``_supervise``, the only place);
4. command  — servo law on the estimate (tracking), level hold, or a
              keep-alive while the vehicle lands;
5. output   — the setpoint through the chosen interface;
6. predict  — one filter prediction with the input just sent; the
              update's covariance step and the next gain are computed
              here, after the setpoint is out (``estimate.kalman``);
7. log      — one CSV row; the tick's compute time (steps 1-6) recorded;
              what survives the tick is frozen out of the garbage collector.

Start-up follows the vehicle profile (``link.profiles``): stream rates, the
thrust factor from the vehicle's hover parameter, ArduPilot's EKF origin and
the wait for LOCAL_POSITION_NED, arming and the setpoint mode in the
profile's order, PX4's pre-stream of level hover setpoints before OFFBOARD.
Setpoints go out through ``link.adapter`` (thrust scaling, yaw command).

Failsafes: no vision for ``vision_timeout_s`` → hold level at hover thrust
for ``hold_s``, then land; estimate farther than ``box_half_m`` from the
start on any axis → land; attitude stream silent for ``attitude_timeout_s``
(wall) → stop commanding, so the flight controller's own setpoint-loss
failsafe acts.  Every transition is logged with its reason.
"""

from __future__ import annotations

import ctypes
import dataclasses
import gc
import glob
import logging
import math
import os
import time
from collections.abc import Callable

import numpy as np

from quadpilot.closedloop import PAPER_INITIAL_ERROR
from quadpilot.control.servo import ServoLaw
from quadpilot.estimate.kalman import MeasurementRejected, StateEstimator
from quadpilot.flightlog import MEASURED, TRACKING, FlightData, FlightLogWriter, columns_for
from quadpilot.gainfile import Gains
from quadpilot.link.adapter import SetpointAdapter
from quadpilot.link.connection import VehicleLink
from quadpilot.link.measurements import POSITION, VELOCITY, MeasurementDecoder, Rejected
from quadpilot.link.profiles import thrust_scale
from quadpilot.link.setpoints import encode
from quadpilot.model import state as S
from quadpilot.reference.base import Trajectory

log = logging.getLogger("quadpilot.loop")

# Loop states (the failsafe state machine).
STARTING, VISION_HOLD, LANDING, ATTITUDE_LOST, DONE = (
    "starting", "vision_hold", "landing", "attitude_lost", "done"
)  # fmt: skip
BLAS_THREADS = 1  # scripts/bench_loop.py: one thread is faster for 11-state matrices
YAW_GAIN_TIMEOUT_S = 1.0  # a vehicle without the parameter does not answer
_LEVEL_STATES = ("P", "Q", "R", "phi", "theta", "psi")


class LoopError(RuntimeError):
    """The loop cannot continue (no measurements to start from, a vehicle that went silent)."""


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """Failsafe limits and start-up choices; each default lives here."""

    vision_timeout_s: float = 0.5
    hold_s: float = 1.0
    attitude_timeout_s: float = 0.5  # wall seconds
    box_half_m: float = 20.0
    velocity_source: str = "ODOMETRY"
    vision_rate_hz: float | None = None  # None: the loop rate
    initial_std: dict = dataclasses.field(default_factory=lambda: dict(PAPER_INITIAL_ERROR))
    initial_offset: dict = dataclasses.field(default_factory=dict)  # added to the first estimate
    land_timeout_s: float = 120.0  # wall seconds for landing and disarming at the end
    start_timeout_s: float = 5.0  # wall seconds for the first measurements
    position_timeout_s: float = 30.0  # wall seconds for the vehicle's position estimate
    forward_vision: bool = False  # relay VISION_POSITION_ESTIMATE from vision_id to the FC
    # The controller's yaw angle gain where the vehicle has no parameter for it
    # (the SITL: the airframe's emulated attitude loop, ``fc_yaw_gain``).
    yaw_gain_1_s: float | None = None


def needed_streams(dt_s: float, config: LoopConfig) -> dict[str, float]:
    """Message name -> rate (Hz) the loop needs: ATTITUDE ticks it, vision feeds the filter."""
    loop_hz = 1.0 / dt_s
    vision_hz = config.vision_rate_hz or loop_hz
    return {"ATTITUDE": loop_hz, "VISION_POSITION_ESTIMATE": vision_hz,
            config.velocity_source: vision_hz}  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Transition:
    t_s: float
    old: str
    new: str
    reason: str


def limit_blas_threads(n: int) -> bool:
    """Set numpy's OpenBLAS thread count at run time (True if the library was found)."""
    libdir = os.path.join(os.path.dirname(np.__file__), os.pardir, "numpy.libs")
    for path in glob.glob(os.path.join(libdir, "*openblas*")):
        lib = ctypes.CDLL(path)
        for name in ("scipy_openblas_set_num_threads64_", "openblas_set_num_threads"):
            if hasattr(lib, name):
                getattr(lib, name)(int(n))
                return True
    return False


def fc_yaw_gain(airframe) -> float:
    """The yaw angle gain (1/s) of the flight controller the design assumed for ``airframe``."""
    from quadpilot.model.inputs import attitude_loop_params

    return attitude_loop_params(airframe).angle_gain_1_s


class FlightLoop:
    """One flight: start-up, ticks, failsafes, landing.  Runtime state lives here."""

    def __init__(
        self,
        link: VehicleLink,
        gains: Gains,
        make_trajectory: Callable[[np.ndarray], Trajectory],
        config: LoopConfig = LoopConfig(),
        csv_path: str | None = None,
        on_tick: Callable[[FlightLoop], None] | None = None,
    ):
        self.link, self.gains, self.config = link, gains, config
        self._make_trajectory = make_trajectory
        self.interface = gains.interface
        self.dt_s = gains.dt_s
        self.decoder = MeasurementDecoder(config.velocity_source)
        self.estimator = StateEstimator(gains, initial_std=config.initial_std)
        self.servo = ServoLaw(gains)
        self.adapter = SetpointAdapter(link.profile, gains.interface)
        self.trajectory: Trajectory | None = None
        self.state = STARTING
        self.transitions: list[Transition] = []
        self.tracked_to_end = False  # set by finish: still tracking when flight time ran out
        self.setpoints_sent = 0
        self.filter_rejected = 0
        self.on_tick = on_tick
        self._tracked_rows = [S.STATE_NAMES.index(n) for n in gains.tracked_names]
        self._reduced = list(gains.state_indices)
        self._outputs = frozenset(gains.output_names)
        self._level_rows = [gains.state_names.index(n) for n in _LEVEL_STATES
                            if n in gains.state_names]  # fmt: skip
        self._buffer: list = []  # measurements since the last tick
        self._latest: dict[str, float] = {}  # latest raw value of each measured name
        self._t0_s: float | None = None  # vehicle time of the first tick
        self._t_s = 0.0  # flight time of the latest tick
        self._last_vision_s: float | None = None
        self._state_since_s = 0.0
        self._start_ned_m = np.zeros(3)
        self._ref_extra = np.zeros(len(self._tracked_rows) - 3)
        self._last_tick_wall = time.monotonic()
        self._held_tick = None  # an ATTITUDE past ``until_s``, answered by the next run()
        self._names = columns_for(gains.state_names, gains.input_names, gains.tracked_names)
        self.rows: list[list] = []
        meta = {
            "interface": gains.interface, "input_names": list(gains.input_names),
            "trim_u": [float(v) for v in gains.trim_u],
            "input_limits": [float(v) for v in gains.servo.input_limits],
            "dt_s": gains.dt_s, "n_integrators": gains.n_integrators,
        }  # fmt: skip
        self._csv = FlightLogWriter(csv_path, meta, self._names) if csv_path else None
        self.meta = meta

    # -- start-up -----------------------------------------------------------------

    def start(self) -> None:
        """Streams, thrust factor, origin, arm and setpoint mode (profile order), one sample each.

        The requested samples make tick 0 even where the vehicle's clock waits
        for our first setpoint (SITL lockstep).
        """
        limit_blas_threads(BLAS_THREADS)
        link, cfg, profile = self.link, self.config, self.link.profile
        if self._csv:
            self._csv.open()
        needed = needed_streams(self.dt_s, cfg)
        for name in profile.unused_streams:
            if name not in needed:
                link.set_message_rate(name, 0.0)
        for name, rate in needed.items():
            link.set_message_rate(name, rate)
        self.adapter.thrust_scale = self._thrust_scale()
        if profile.yaw_from_quaternion and self.interface != "direct":
            gain = link.read_param(profile.yaw_gain_param, YAW_GAIN_TIMEOUT_S)
            self.adapter.yaw_gain_1_s = gain or cfg.yaw_gain_1_s
            if not self.adapter.yaw_gain_1_s:
                raise LoopError(f"{profile.name}: no {profile.yaw_gain_param} from the vehicle "
                                "and no yaw gain configured")  # fmt: skip
        if profile.needs_origin:
            link.set_origin()
            link.wait_for("LOCAL_POSITION_NED", cfg.position_timeout_s, request=True)
        if profile.arm_before_mode:
            link.arm()
            if profile.prestream_s > 0:
                self._prestream(profile.prestream_s)
            link.enter_setpoint_mode()
        else:
            link.enter_setpoint_mode()
            link.arm()
        for name in reversed(needed):  # ATTITUDE last: it is tick 0
            link.request_message(name)
        self._last_tick_wall = time.monotonic()

    def _thrust_scale(self) -> float:
        """Our hover thrust -> the vehicle's, from its hover parameter (see link.profiles)."""
        param = self.link.profile.hover_param
        if param is None or self.interface == "direct":
            return 1.0
        hover = self.link.read_param(param)
        if hover is None or not 0.0 < hover < 1.0:
            raise LoopError(f"vehicle hover thrust {param} = {hover}: need a value in (0, 1)")
        return thrust_scale(hover, float(self.gains.trim_u[3]))

    def _prestream(self, duration_s: float) -> None:
        """Answer each ATTITUDE with a level hover setpoint for ``duration_s`` of vehicle time.

        The ATTITUDE that ends it stays unanswered, so a lockstep vehicle
        waits while the mode switch is asked for.
        """
        link, hover_u = self.link, self.gains.trim_u
        deadline = time.monotonic() + duration_s + self.config.start_timeout_s
        first_s = None
        link.request_message("ATTITUDE")  # a first tick to answer (a lockstep clock waits)
        while time.monotonic() < deadline:
            for msg in link.poll(self.dt_s * 5):
                if msg.get_type() != "ATTITUDE":
                    continue
                t_s = msg.time_boot_ms * 1e-3
                first_s = t_s if first_s is None else first_s
                if t_s - first_s >= duration_s:
                    return
                sp = self.adapter.setpoint(hover_u, msg.yaw)
                link.send(encode(sp, link.target(), int(t_s * 1e6)))
            link.keepalive()
        raise LoopError(f"pre-stream: {duration_s:g} s of ATTITUDE did not arrive "
                        f"within {duration_s + self.config.start_timeout_s:g} wall s")  # fmt: skip

    # -- running ------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        """Flight time of the latest tick (s since tick 0)."""
        return self._t_s

    def run(self, until_s: float, wall_timeout_s: float = 600.0) -> str:
        """Tick until flight time ``until_s`` (exclusive), the flight is done, or the wall bound.

        Returns the loop state.  An ATTITUDE at or past ``until_s`` is kept and
        answered by the next ``run``/``finish``, so a lockstep vehicle waits.
        """
        deadline = time.monotonic() + wall_timeout_s
        if self._held_tick is not None:
            if self._vehicle_time(self._held_tick) >= until_s:
                return self.state
            held, self._held_tick = self._held_tick, None
            self._tick(held)
        while self.state != DONE and time.monotonic() < deadline:
            msgs = self.link.poll(min(self.config.attitude_timeout_s, self.dt_s * 5))
            for i, msg in enumerate(msgs):
                self._forward(msg)
                att = self._measure(msg)
                if att is None:
                    continue
                if self._vehicle_time(att) >= until_s:
                    self._held_tick = att
                    self.link.push_back(msgs[i + 1 :])
                    return self.state
                self._tick(att)
            self.link.keepalive()
            if time.monotonic() - self._last_tick_wall > self.config.attitude_timeout_s:
                self._supervise(attitude_fresh=False)
            if self.state == ATTITUDE_LOST and not self._vehicle_armed():
                self._enter(DONE, "vehicle disarmed by its own failsafe")
        return self.state

    def finish(self) -> str:
        """Land and wait for the vehicle to disarm (bounded); close the CSV."""
        self.tracked_to_end = self.state == TRACKING
        try:
            if self.state in (TRACKING, VISION_HOLD, STARTING):
                self._land("flight finished")
            if self.state == LANDING:
                self.run(math.inf, self.config.land_timeout_s)
                if self.state != DONE:
                    log.warning(
                        "vehicle still armed after %.0f s of landing", self.config.land_timeout_s
                    )
        finally:
            if self._csv:
                self._csv.close()
        return self.state

    def latest_row(self) -> dict:
        """The last logged tick as column name -> value (empty before tick 0)."""
        return dict(zip(self._names, self.rows[-1])) if self.rows else {}

    def record(self) -> FlightData:
        return FlightData.from_rows(self.meta, self._names, self.rows)

    def _vehicle_time(self, att) -> float:
        return att.time_s - (self._t0_s if self._t0_s is not None else att.time_s)

    def _vehicle_armed(self) -> bool:
        return self.link.status is None or self.link.status.armed

    # -- 1. measure ---------------------------------------------------------------

    def _forward(self, msg) -> None:
        """Relay the vision system's position to the flight controller (``forward_vision``)."""
        link = self.link
        if (self.config.forward_vision and msg.get_type() == "VISION_POSITION_ESTIMATE"
                and link.vision_id != link.vehicle_id
                and (msg.get_srcSystem(), msg.get_srcComponent()) == link.vision_id):  # fmt: skip
            link.send(msg)

    def _measure(self, msg):
        """Decode a sensor message into the buffer; return it if it is a tick (ATTITUDE)."""
        if not self.decoder.handles(msg.get_type()):
            return None
        try:
            m = self.decoder.decode(msg)
        except Rejected as exc:
            log.warning("rejected: %s", exc)
            return None
        self._buffer.append(m)
        self._latest.update(m.values)
        return m if msg.get_type() == "ATTITUDE" else None

    # -- the tick -----------------------------------------------------------------

    def _tick(self, att) -> None:
        started = time.perf_counter()
        self._last_tick_wall = time.monotonic()
        if self._t0_s is None:
            self._begin(att)
        self._t_s = att.time_s - self._t0_s
        # 2. update: the tick's measurements with their own rows of H and R.
        for batch, kinds in self._batches():
            try:
                self.estimator.update(batch)
            except MeasurementRejected as exc:
                self.filter_rejected += 1
                log.warning("filter rejected: %s", exc)
                continue
            if POSITION in kinds:
                self._last_vision_s = self._t_s
        self._buffer.clear()
        # 3. supervise.
        self._supervise(attitude_fresh=True)
        # 4. command.
        ref = self._reference(self._t_s)
        u = self._command(ref)
        # 5. output.
        if u is not None:
            sp = self.adapter.setpoint(u, self._latest.get("psi", 0.0))
            self.link.send(encode(sp, self.link.target(), int(att.time_s * 1e6)))
            self.setpoints_sent += 1
            # 6. predict.
            self.estimator.predict(u)
        tick_us = (time.perf_counter() - started) * 1e6
        # 7. log.
        self._log_row(ref, u, tick_us)
        if self.on_tick is not None:
            self.on_tick(self)
        # What survives a tick (its log row) is kept for the flight: frozen out of
        # the collector, whose full passes would otherwise walk the whole history
        # (25 ms for the 150k rows of 10 min at 250 Hz: six missed ticks).
        gc.freeze()

    def _batches(self) -> list[tuple[dict[str, float], set[str]]]:
        """The buffer as few updates as possible: one per run of distinct outputs.

        With independent sensor noise (diagonal R) one stacked update equals
        the sequential ones, and costs a third of them; a repeated output
        (two vision messages in one tick) starts a new update so none is lost.
        """
        outputs = self._outputs
        batches: list[tuple[dict[str, float], set[str]]] = []
        for m in self._buffer:
            values = {k: v for k, v in m.values.items() if k in outputs}
            if not values:
                continue
            if not batches or batches[-1][0].keys() & values.keys():
                batches.append(({}, set()))
            batches[-1][0].update(values)
            batches[-1][1].add(m.kind)
        return batches

    def _begin(self, att) -> None:
        """Tick 0: the estimate starts at the first measurements (+ the configured offset)."""
        have = {m.kind for m in self._buffer}
        if not {POSITION, VELOCITY} <= have:
            raise LoopError(
                f"tick 0 without a vision position and velocity (have {sorted(have)}): "
                "is the vision source streaming?"
            )
        self._t0_s = att.time_s
        x16 = self.gains.trim_x.copy()
        for name, value in self._latest.items():
            x16[S.STATE_NAMES.index(name)] = value
        for name, offset in self.config.initial_offset.items():
            x16[S.STATE_NAMES.index(name)] += offset
        self.estimator.reset(x16)
        self._start_ned_m = np.array([self._latest[n] for n in ("X", "Y", "Z")])
        self.trajectory = self._make_trajectory(self._start_ned_m)
        extra = [self._latest.get(n, 0.0) for n in self.gains.tracked_names[3:]]
        self._ref_extra = np.array(extra, float)  # e.g. hold the heading of tick 0
        self._last_vision_s = 0.0
        self._enter(TRACKING, "tick 0: estimate started at the first measurements")

    def _reference(self, t_s: float) -> np.ndarray:
        position = self.trajectory.position_ned_m(t_s)
        return np.concatenate([position, self._ref_extra]) if self._ref_extra.size else position

    # -- 3. supervise: THE failsafe decision, the only place states change --------

    def _supervise(self, attitude_fresh: bool) -> None:
        t, cfg = self._t_s, self.config
        if self.state in (DONE, ATTITUDE_LOST, STARTING):
            return
        if not attitude_fresh:
            self._enter(ATTITUDE_LOST, f"no ATTITUDE for {cfg.attitude_timeout_s:g} s: "
                        "setpoints stopped, the vehicle's failsafe acts")  # fmt: skip
            return
        if self.state == LANDING:
            if not self._vehicle_armed():
                self._enter(DONE, "landed: vehicle disarmed")
            return
        vision_age_s = t - self._last_vision_s
        if self.state == TRACKING:
            position = self.estimator.position_ned_m.tolist()  # floats: cheaper than ufuncs
            if not all(abs(p - s) <= cfg.box_half_m  # False for a NaN estimate too
                       for p, s in zip(position, self._start_ned_m.tolist())):  # fmt: skip
                offset_m = float(np.abs(self.estimator.position_ned_m - self._start_ned_m).max())
                self._land(f"estimate {offset_m:.2f} m from the start, "
                           f"outside the ±{cfg.box_half_m:g} m box")  # fmt: skip
            elif vision_age_s > cfg.vision_timeout_s:
                reason = f"no vision for {vision_age_s:.2f} s (> {cfg.vision_timeout_s:g} s)"
                self._enter(VISION_HOLD, reason + ": level hold at hover thrust")
        elif self.state == VISION_HOLD and t - self._state_since_s >= cfg.hold_s:
            self._land(f"level hold {cfg.hold_s:g} s without vision")

    def _land(self, reason: str) -> None:
        self.link.land()
        self._enter(LANDING, reason + ": landing")

    def _enter(self, state: str, reason: str) -> None:
        self.transitions.append(Transition(self._t_s, self.state, state, reason))
        log.info("t=%.2f s: %s -> %s (%s)", self._t_s, self.state, state, reason)
        self.state = state
        self._state_since_s = self._t_s

    # -- 4. command ---------------------------------------------------------------

    def _command(self, ref: np.ndarray) -> np.ndarray | None:
        if self.state == TRACKING:
            return self.servo.command(self.estimator.x_dev, ref)
        if self.state == VISION_HOLD:
            return self._level_hold()
        if self.state == LANDING:  # answer the tick; the vehicle ignores it outside its
            return self.gains.trim_u.copy()  # setpoint mode (and lockstep moves on)
        return None

    def _level_hold(self) -> np.ndarray:
        """Level at hover thrust: trim input, plus (direct) the design's attitude feedback."""
        u = self.gains.trim_u.copy()
        if self.interface == "direct":
            rows = self._level_rows
            du = -self.servo.Kx[:, rows] @ self.estimator.x_dev[rows]
            u += np.clip(du, -self.servo.limits, self.servo.limits)
        return u

    # -- 7. log -------------------------------------------------------------------

    def _log_row(self, ref, u, tick_us: float) -> None:
        est = self.estimator.x_dev + self.gains.trim_x[self._reduced]
        sp = [None] * 4 if u is None else [float(v) for v in u]
        row = [
            self._t_s, *(float(v) for v in ref[:3]), *(float(v) for v in est),
            *(self._latest.get(n) for n in MEASURED), *sp,
            *(float(v) for v in self.servo.e_i), *(float(v) for v in self.servo.e_ii),
            self.state, tick_us,
        ]  # fmt: skip
        self.rows.append(row)
        if self._csv:
            self._csv.write(row)
