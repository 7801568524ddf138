"""Who the SITL claims to be on the wire: identity, modes, parameters, rules.

Everything an autopilot personality changes lives in one ``Personality``
value: data (identity, modes, parameters, default links and stream rates)
and a few small rule hooks.  Two places consult it: the supervisor
(sitl/vehicle.py), the one place deciding what the motors do, and the
personality's ``Commander`` (sitl/commander.py), which answers commands as the
stack's commander / arming code does.  A mode names a *behaviour* the
vehicle knows how to fly ("offboard": fly the companion's setpoints, "hold":
level and hold altitude, "land": level and descend until touchdown, then
disarm); the personality chooses its name and custom_mode number.  The
personalities themselves are in sitl/personalities/.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping

from sitl.params import ParamSpec
from sitl.wire import mavlink as M

BEHAVIOURS = ("offboard", "hold", "land")


@dataclasses.dataclass(frozen=True)
class Mode:
    name: str
    custom_mode: int
    behaviour: str  # one of BEHAVIOURS
    base_flags: int = 0  # MAV_MODE_FLAG_* besides CUSTOM_MODE_ENABLED and SAFETY_ARMED
    needs_position: bool = False  # arming in it / entering it armed needs a position estimate


@dataclasses.dataclass(frozen=True)
class LossAction:
    """What the supervisor does when the offboard setpoints stop for the timeout.

    ``mode`` None: stay in the mode, level at the current yaw, climb rate 0
    (ArduPilot's guided timeout).  Otherwise switch to ``mode`` as a failsafe,
    or with ``disarm`` stop the motors (PX4 terminate/disarm);
    ``land_after_param`` names a delay after which the failsafe lands.
    """

    mode: str | None
    disarm: bool = False
    land_after_param: str | None = None


@dataclasses.dataclass(frozen=True)
class PreStream:
    """Offboard entry needs setpoints with gaps of at most 1/min_rate_hz for over min_s."""

    min_rate_hz: float
    min_s: float


@dataclasses.dataclass(frozen=True)
class Texts:
    """The STATUSTEXT the stack sends for the supervisor's own events (None: nothing).

    ``mode`` and ``armed_in`` may use {mode}.
    """

    armed: str | None = "armed in {mode}"
    disarmed: str | None = "disarmed"
    landed_disarmed: str | None = "landed: disarmed"
    mode: str | None = "mode {mode}"
    disarm_refused: str = "disarm refused in flight"


@dataclasses.dataclass(frozen=True)
class AttitudeTiming:
    """Real-time ATTITUDE timing of a stack whose estimator publishes on a grid.

    A model of PX4's MavlinkStream::update (src/modules/mavlink/mavlink_stream.cpp)
    over an attitude topic published every ``grid_s``: the stream is checked
    every ``loop_s`` (+ up to ``loop_jitter_s``), sends when more than
    ``interval - tolerance_s`` has passed since its last send, and then sends
    the newest sample, each published up to ``publish_delay_s`` after its grid
    time and stamped with it.  The constants reproduce the measured 8 / 12 /
    16 ms intervals (median 12 ms) at 100 Hz.
    """

    grid_s: float
    loop_s: float
    loop_jitter_s: float
    tolerance_s: float
    publish_delay_s: float


def _no_climb_rate(params: Mapping[str, float], thrust: float) -> float | None:
    return None


def _any_setpoint(msg) -> str | None:
    return None


def _param2_is_custom_mode(params: tuple[float, ...]) -> float:
    return params[1]


def _always_positioned(params: Mapping[str, float], origin_set: bool) -> str | None:
    return None


def _no_delay(params: Mapping[str, float]) -> float:
    return 0.0


@dataclasses.dataclass(frozen=True)
class Personality:
    name: str
    autopilot: int  # MAV_AUTOPILOT_*
    firmware_version: tuple[int, int, int]
    modes: tuple[Mode, ...]
    initial_mode: str
    params: tuple[ParamSpec, ...]
    hover_param: str  # normalized hover thrust (default: the airframe's)
    land_speed_param: str
    land_speed_to_m_s: float  # the land-speed parameter's unit in m/s
    setpoint_timeout_param: str  # seconds without a setpoint before ``loss_action``
    loss_action: Callable[[Mapping[str, float]], LossAction]
    commander: type  # sitl.commander.Commander or a subclass: answers commands as the stack
    endpoints: tuple  # sitl.transport.Endpoint: where the stack's SITL listens by default
    # Stream name (sitl/streams.py) -> default rate, Hz; a stream not listed: the stack has none.
    stream_rates: Mapping[str, float] = dataclasses.field(default_factory=dict)
    version_type: int = M.FIRMWARE_VERSION_TYPE_DEV  # AUTOPILOT_VERSION flight_sw_version
    capabilities: int = 0  # AUTOPILOT_VERSION MAV_PROTOCOL_CAPABILITY_*
    param_encoding: str = "float"  # how integers travel: float (value as is), bytewise, c_cast
    # Component id of the vision system (None: vision is sent as the flight controller).
    vision_component: int | None = None
    vision_odometry_frame: int = M.MAV_FRAME_LOCAL_NED  # the vision system's ODOMETRY frame_id
    # Seconds without vision data before the vision source counts as unhealthy (None: never),
    # and before the estimator's dead reckoning gives up the position.
    vision_timeout_s: float | None = None
    dead_reckoning_s: float = 0.0
    attitude_timing: AttitudeTiming | None = None  # real-time ATTITUDE grid (None: exact)
    hover_learning: str = "param"  # sitl/hover.py: param | learn | estimate
    hover_learn_param: str | None = None  # learn: the parameter switching it (MOT_HOVER_LEARN)
    texts: Texts = Texts()
    # Climb rate (m/s, up positive) a setpoint's thrust stands for, None: thrust is thrust.
    climb_rate_m_s: Callable[[Mapping[str, float], float], float | None] = _no_climb_rate
    # Why a decoded setpoint message falls back to level hold instead of being flown.
    setpoint_fault: Callable[[object], str | None] = _any_setpoint
    # Why the flight controller has no position estimate (None: it has one).
    position_fault: Callable[[Mapping[str, float], bool], str | None] = _always_positioned
    offboard_prestream: PreStream | None = None
    # The custom_mode a MAV_CMD_DO_SET_MODE's seven parameters ask for.
    do_set_mode_custom_mode: Callable[[tuple[float, ...]], float] = _param2_is_custom_mode
    # Seconds on the ground after touchdown in a land mode before it disarms.
    land_disarm_delay_s: Callable[[Mapping[str, float]], float] = _no_delay
    # Seconds after arming on the ground before the motors give thrust (spool-up).
    spool_up_s: Callable[[Mapping[str, float]], float] = _no_delay
    # The attitude loop it flies SET_ATTITUDE_TARGET with (quadpilot.model.fc_loop built-in).
    fc_loop: str = "emulated"
    # Its reply to a FILE_TRANSFER_PROTOCOL (msg, system id, component id; None: no reply).
    ftp_reply: Callable[[object, int, int], object | None] | None = None

    def mode_by_name(self, name: str) -> Mode | None:
        return next((m for m in self.modes if m.name == name), None)

    def mode_by_number(self, custom_mode: int) -> Mode | None:
        return next((m for m in self.modes if m.custom_mode == custom_mode), None)

    def mode_for(self, behaviour: str) -> Mode:
        """The first mode with that behaviour (list the preferred one first)."""
        return next(m for m in self.modes if m.behaviour == behaviour)


# Simulator knobs, in every personality: noise, vision latency and drops, gusts, lockstep.
# (Stream rates are parameters too: sitl/streams.py adds one SR_* per stream.)
SIM_PARAMS = (
    ParamSpec("NOISE_POS_M", 0.0, 0.0, 10.0, "position noise std (vision, local position), m"),
    ParamSpec("NOISE_VEL_M_S", 0.0, 0.0, 10.0, "velocity noise std, m/s"),
    ParamSpec("NOISE_RATE_DPS", 0.0, 0.0, 100.0, "body-rate noise std (gyro), deg/s"),
    ParamSpec("NOISE_ANG_DEG", 0.0, 0.0, 30.0, "attitude-angle noise std, deg"),
    ParamSpec("VIS_LATENCY_MS", 0.0, 0.0, 1000.0, "vision message latency, ms of sim time"),
    ParamSpec("VIS_DROP_PCT", 0.0, 0.0, 100.0, "vision messages dropped, percent"),
    ParamSpec("WIND_UV_M_S", 0.0, 0.0, 10.0, "gust intensity on u and v, m/s per sqrt(s)"),
    ParamSpec("WIND_W_M_S", 0.0, 0.0, 10.0, "gust intensity on w, m/s per sqrt(s)"),
    ParamSpec("WIND_PQ_DPS", 0.0, 0.0, 500.0, "gust intensity on P and Q, deg/s per sqrt(s)"),
    ParamSpec("WIND_R_DPS", 0.0, 0.0, 500.0, "gust intensity on R, deg/s per sqrt(s)"),
    ParamSpec("LOCKSTEP_WAIT_S", 1.0, 0.001, 60.0, "lockstep: wall-time wait for an answer, s"),
)
