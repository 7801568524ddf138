"""The real-time flight loop: the autopilot step driven over MAVLink.

Ticks are driven by the vehicle's ATTITUDE stream (so the loop runs in SITL
lockstep, one answer per ATTITUDE), one per period of the gain file on the
vehicle's clock: a stream faster than the loop or on a coarser grid (PX4's
4 ms) opens a tick with the first sample of each period, and the samples
between ticks are measurements answered with the last setpoint again.  A
wall-clock watch notices a lost stream.  The loop does the I/O around
``Autopilot.step``, in this order per tick:

1. measure — sensor messages received since the last tick, decoded and
             checked (``link.measurements``), in arrival order;
2. step    — ``Autopilot.step``: update, supervise, command, predict;
3. output  — the step's input as the vehicle's setpoint (``link.adapter``);
4. finish  — the step's deferred covariance work, after the setpoint is out;
5. act     — the step's request carried out without blocking the tick: a
             land command that the link resends until its ACK arrives
             (``VehicleLink.begin_command``), or setpoints stopped;
6. log     — one CSV row, streamed to the file (nothing kept per tick), with
             the SITL's ground truth when the vehicle sends it
             (``link.truth``; the autopilot never sees it).

A flight from the ground takes off first (the autopilot's flight plan);
``run_trajectory`` counts its duration from the take-off's end, and
``finish`` lands it by our own bounded descent before the vehicle's land
mode takes over at touchdown.

Start-up is the vehicle profile's (``link.startup``).  Between ticks the
loop keeps our heartbeat going and, when no ATTITUDE has come for the
supervisor's ``attitude_timeout_s`` of wall time, steps the autopilot with
no measurements and the stream's age, so the same supervisor decides.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import tempfile
import time
from collections.abc import Callable, Mapping

from quadpilot.autopilot import (
    Autopilot,
    Decision,
    FlightState,
    Request,
    Transition,
    VehicleReport,
)
from quadpilot.errors import UserError
from quadpilot.flightlog import (
    MEASURED,
    FlightData,
    FlightLogWriter,
    columns_for,
    read_flight_log,
)
from quadpilot.link.adapter import SetpointAdapter
from quadpilot.link.connection import LinkStats, VehicleLink
from quadpilot.link.measurements import MeasurementDecoder, Rejected
from quadpilot.link.setpoints import encode
from quadpilot.link.startup import StartupConfig, start_vehicle
from quadpilot.link.throttle import WarningThrottle
from quadpilot.link.truth import TRUTH_ORDER, truth_values
from quadpilot.measurement import POSITION, VELOCITY

log = logging.getLogger("quadpilot.loop")

TICK_EARLY = 0.3  # of a period: an ATTITUDE this early for the next tick still opens it


class LoopError(UserError):
    """The loop cannot continue (no measurements to start from, a vehicle that went silent)."""


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """What the loop itself needs besides the autopilot's limits; each default lives here."""

    startup: StartupConfig = StartupConfig()
    start_timeout_s: float = 5.0  # wall seconds for the first vision position and velocity
    land_timeout_s: float = 120.0  # wall seconds for landing and disarming at the end
    forward_vision: bool = False  # relay VISION_POSITION_ESTIMATE from vision_id to the FC


@dataclasses.dataclass(frozen=True)
class FlightResult:
    """What a finished flight leaves: its log, how it ended and what the link counted."""

    record: FlightData
    state: FlightState  # the final one
    transitions: tuple[Transition, ...]
    tracked_to_end: bool  # still tracking when the flight time ran out
    landed: bool  # a flight from the ground touched down after our descent
    setpoints_sent: int
    link_stats: LinkStats
    rejected: Mapping[str, int]  # sensor messages refused by the decoder, per reason
    filter_rejected: int

    @property
    def counters(self) -> dict[str, int]:
        """Every count of the flight, flat: the link's, the decoder's rejections per
        reason (``rejected_*``) and the filter's (``filter_rejected``)."""
        counts = dataclasses.asdict(self.link_stats)
        counts.update({f"rejected_{k}": v for k, v in sorted(self.rejected.items())})
        counts["filter_rejected"] = self.filter_rejected
        return counts

    @property
    def end_reason(self) -> str | None:
        """Why tracking ended early (None if it tracked to the end)."""
        if self.tracked_to_end:
            return None
        ended = next((tr for tr in self.transitions if tr.old == FlightState.TRACKING), None)
        if ended is None:
            return f"never tracked ({self.state})"
        return f"t = {ended.t_s:.2f} s: {ended.reason}"


class FlightLoop:
    """One flight over a link: start-up, ticks, requests, landing.  I/O state lives here."""

    def __init__(
        self,
        link: VehicleLink,
        autopilot: Autopilot,
        config: LoopConfig = LoopConfig(),
        csv_path: str | None = None,
        on_tick: Callable[[FlightLoop], None] | None = None,
        adapter: SetpointAdapter | None = None,
        trajectory_name: str = "",
    ):
        self.link, self.autopilot, self.config = link, autopilot, config
        gains = autopilot.gains
        self.dt_s = gains.dt_s
        self.decoder = MeasurementDecoder(config.startup.velocity_source)
        self._warn = WarningThrottle(log)  # a bad stream is one line a second, not one a packet
        self.adapter = adapter  # or from start(): the vehicle's thrust factor and yaw gain
        self.tracked_to_end = False  # set by finish: still tracking when flight time ran out
        self.setpoints_sent = 0
        self.ticks = 0
        self.on_tick = on_tick
        self._buffer: list = []  # measurements since the last tick
        self._measured: dict[str, float] = {}  # the latest raw value of each measured name
        self._last_tick_wall = time.monotonic()
        self._last_attitude = None
        self._held_tick = None  # an ATTITUDE past ``until_s``, answered by the next run()
        self._first_tick_s: float | None = None  # vehicle time of tick 0 (the tick grid)
        self._next_tick_s = -math.inf  # vehicle time the next tick is due
        self._last_setpoint = None  # the last setpoint sent, repeated between ticks
        self._started = False  # start-up put the vehicle in its setpoint mode
        self._truth: dict[str, float] = {}  # the SITL's latest ground truth, if it sends one
        # the vehicle's own latest down velocity (LOCAL_POSITION_NED.vz, m/s) and when (wall s)
        self._down_velocity: tuple[float, float] | None = None
        self._names = [*columns_for(gains.state_names, gains.input_names, gains.tracked_names),
                       "ref_psi", "phase", *(f"truth_{n}" for n in TRUTH_ORDER)]  # fmt: skip
        self._latest: list = []
        self.meta = {
            "interface": gains.interface, "input_names": list(gains.input_names),
            "input_units": list(gains.input_units),
            "trim_u": gains.trim_u.tolist(), "input_limits": gains.servo.input_limits.tolist(),
            "dt_s": gains.dt_s, "n_integrators": gains.n_integrators,
            "design": gains.provenance.design_name, "trajectory": trajectory_name,
        }  # fmt: skip
        self._temporary = csv_path is None
        if self._temporary:
            fd, csv_path = tempfile.mkstemp(prefix="quadpilot-flight-", suffix=".csv")
            os.close(fd)
        self.csv_path = csv_path
        self._csv = FlightLogWriter(csv_path, self.meta, self._names)

    @property
    def state(self) -> FlightState:
        return self.autopilot.state

    @property
    def transitions(self):
        return self.autopilot.transitions

    @property
    def t_s(self) -> float:
        """Flight time of the latest tick."""
        return self.autopilot.t_s

    # -- start-up -----------------------------------------------------------------

    def start(self) -> None:
        """The vehicle profile's start-up procedure (``link.startup``); opens the log."""
        self._csv.open()
        self.adapter = start_vehicle(self.link, self.autopilot.gains, self.config.startup)
        self._started = True
        self._last_tick_wall = time.monotonic()

    # -- running ------------------------------------------------------------------

    def run(self, until_s: float, wall_timeout_s: float = 600.0) -> FlightState:
        """Tick until flight time ``until_s`` (exclusive), the flight is done, or the wall bound.

        Returns the flight state.  An ATTITUDE at or past ``until_s`` is kept
        and answered by the next ``run``/``finish``, so a lockstep vehicle waits.
        """
        started_wall = time.monotonic()
        deadline = started_wall + wall_timeout_s
        if self._held_tick is not None:
            if self.autopilot.flight_time_s(self._held_tick.time_s) >= until_s:
                return self.state
            held, self._held_tick = self._held_tick, None
            self._tick(held)
        limits = self.autopilot.limits
        while self.state != FlightState.DONE and time.monotonic() < deadline:
            msgs = self.link.poll(min(limits.attitude_timeout_s, self.dt_s * 5))
            for i, msg in enumerate(msgs):
                self._forward(msg)
                self._truth = truth_values(msg) or self._truth
                if msg.get_type() == "LOCAL_POSITION_NED":
                    self._down_velocity = (msg.vz, time.monotonic())
                att = self._measure(msg)
                if att is None:
                    continue
                if not self._is_tick(att.time_s):
                    self._answer_between()
                    continue
                if self.autopilot.t0_s is not None and (
                    self.autopilot.flight_time_s(att.time_s) >= until_s
                ):
                    self._held_tick = att
                    self.link.push_back(msgs[i + 1 :])
                    return self.state
                self._tick(att)
            self.link.keepalive()
            age_s = time.monotonic() - self._last_tick_wall
            if age_s > limits.attitude_timeout_s and self._last_attitude is not None:
                self._watch(age_s)
            if (self.state == FlightState.STARTING
                    and time.monotonic() - started_wall > self.config.start_timeout_s):  # fmt: skip
                have = sorted({m.kind for m in self._buffer} & {POSITION, VELOCITY})
                raise LoopError(f"no vision position and velocity within "
                                f"{self.config.start_timeout_s:g} s (have {have}): "
                                "is the vision source streaming?")  # fmt: skip
        return self.state

    def run_trajectory(self, duration_s: float) -> FlightState:
        """Tick through the take-off (if any) and ``duration_s`` of the trajectory's time."""
        self.run(0.0)  # start-up's ticks, up to the estimate's start
        plan = self.autopilot.plan
        if plan is None or self.state == FlightState.DONE:
            return self.state
        return self.run(plan.trajectory_start_s + duration_s)

    def finish(self) -> FlightState:
        """Land (if still flying) and wait for the vehicle to disarm (bounded); close the log.

        From the ground our own descent lands it (the vehicle's land mode is
        asked for at touchdown); from the air, the vehicle's land mode at once.
        """
        self.tracked_to_end = self.state == FlightState.TRACKING
        try:
            if self.autopilot.land("flight finished") is not None:
                self._request(Request.LAND)
            if self.state in (FlightState.TRACKING, FlightState.LANDING):
                self.run(math.inf, self.config.land_timeout_s)
                if self.state != FlightState.DONE:
                    log.warning(
                        "vehicle still armed after %.0f s of landing", self.config.land_timeout_s
                    )
        finally:
            self._csv.close()
        return self.state

    def record(self) -> FlightData:
        """The flight so far, read back from its log."""
        self._csv.flush()
        return read_flight_log(self.csv_path)

    def close(self) -> None:
        """Close the log; a log the caller did not ask for is deleted."""
        self._csv.close()
        if self._temporary and os.path.exists(self.csv_path):
            os.unlink(self.csv_path)

    def result(self) -> FlightResult:
        """The flight so far as a ``FlightResult`` (its log read back)."""
        return FlightResult(
            record=self.record(), state=self.state, transitions=tuple(self.transitions),
            tracked_to_end=self.tracked_to_end, landed=self.autopilot.touched_down,
            setpoints_sent=self.setpoints_sent,
            link_stats=dataclasses.replace(self.link.stats),
            rejected=dict(self.decoder.rejected), filter_rejected=self.autopilot.filter_rejected,
        )  # fmt: skip

    def latest_row(self) -> dict:
        """The last logged tick as column name -> value (empty before tick 0)."""
        return dict(zip(self._names, self._latest))

    def _vehicle(self, attitude_age_s: float) -> VehicleReport:
        """What the link last heard of the vehicle; its mode counts once start-up set it."""
        link, status = self.link, self.link.status
        heard_s, now_s = link.heartbeat_wall_s, time.monotonic()
        down = self._down_velocity
        return VehicleReport(
            armed=status is None or status.armed,
            attitude_age_s=attitude_age_s,
            in_setpoint_mode=(not self._started or status is None
                              or status.custom_mode == link.profile.setpoint_custom_mode),
            heartbeat_age_s=0.0 if heard_s is None else now_s - heard_s,
            down_velocity_m_s=None if down is None else down[0],
            down_velocity_age_s=0.0 if down is None else now_s - down[1],
        )  # fmt: skip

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
            self._warn.warn(exc.reason, "rejected: %s", exc)
            return None
        self._buffer.append(m)
        self._measured.update(m.values)
        return m if msg.get_type() == "ATTITUDE" else None

    # -- the tick -----------------------------------------------------------------

    def _is_tick(self, time_s: float) -> bool:
        """Is an ATTITUDE stamped ``time_s`` (vehicle s) the next tick?  Ticks keep the
        grid of tick 0's time, one period apart, whatever the stream's own spacing."""
        if time_s < self._next_tick_s - TICK_EARLY * self.dt_s:
            return False
        if self._first_tick_s is None:
            self._first_tick_s = time_s
        periods = math.floor((time_s - self._first_tick_s) / self.dt_s + TICK_EARLY) + 1
        self._next_tick_s = self._first_tick_s + periods * self.dt_s
        return True

    def _answer_between(self) -> None:
        """An ATTITUDE between ticks: the last setpoint again (a lockstep vehicle waits
        for an answer to each; a real one only refreshes its setpoint timeout)."""
        if self._last_setpoint is not None:
            self.link.send(self._last_setpoint)

    def _tick(self, att) -> None:
        started = time.perf_counter()
        self._last_tick_wall = time.monotonic()
        self._last_attitude = att
        # 2. step
        decision = self.autopilot.step(att.time_s, self._buffer, self._vehicle(0.0))
        self._buffer = []
        # 3. output
        self._last_setpoint = None  # nothing to repeat once the step sends nothing
        if decision.u is not None:
            sp = self.adapter.setpoint(decision.u, att.values["psi"])
            self._last_setpoint = encode(sp, self.link.target(), int(att.time_s * 1e6))
            self.link.send(self._last_setpoint)
            self.setpoints_sent += 1
        # 4. finish
        self.autopilot.finish_tick()
        tick_us = (time.perf_counter() - started) * 1e6
        # 5. act, 6. log
        self._request(decision.request)
        if self.state != FlightState.STARTING:
            self._log_row(decision, tick_us)
        self.ticks += 1
        if self.on_tick is not None:
            self.on_tick(self)

    def _watch(self, attitude_age_s: float) -> None:
        """No ATTITUDE for a while: the supervisor decides on the stream's age alone."""
        decision = self.autopilot.step(
            self._last_attitude.time_s, [], self._vehicle(attitude_age_s)
        )
        self._request(decision.request)

    # -- 5. act --------------------------------------------------------------------

    def _request(self, request: Request | None) -> None:
        """LAND: the land command, resent by the link until acknowledged; STOP: nothing to
        send (the setpoints stop and the vehicle's own failsafe acts)."""
        if request == Request.LAND:
            command, params = self.link.land_command()
            self.link.begin_command(command, *params)

    # -- 6. log -------------------------------------------------------------------

    def _log_row(self, d: Decision, tick_us: float) -> None:
        latest = self._measured
        row = [
            d.t_s, *d.reference[:3].tolist(), *d.estimate.tolist(),
            *(latest.get(n) for n in MEASURED),
            *([None] * len(self.meta["input_names"]) if d.u is None else d.u.tolist()),
            *d.e_i.tolist(), *d.e_ii.tolist(), str(d.state), tick_us,
            d.yaw_reference_rad, None if d.phase is None else str(d.phase),
            *(self._truth.get(n) for n in TRUTH_ORDER),
        ]  # fmt: skip
        self._latest = row
        self._csv.write(row)
