"""Who the SITL claims to be on the wire: autopilot identity, modes, parameters, rules.

Everything an autopilot personality changes lives in one ``Personality`` value:
data (identity, modes, parameters) and a few small, explicit rule hooks that
the supervisor (sitl/vehicle.py) consults — it stays the one place deciding
what the motors do.  A mode names a *behaviour* the vehicle knows how to fly
("offboard": fly the companion's setpoints, "hold": level and hold altitude,
"land": level and descend until touchdown, then disarm); the personality
chooses its name, custom_mode number and HEARTBEAT base_mode flags.  The
generic personality is here; ArduPilot and PX4 are in sitl/personalities/.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping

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


def _no_climb_rate(params: Mapping[str, float], thrust: float) -> float | None:
    return None


def _any_setpoint(msg) -> str | None:
    return None


def _param2_is_custom_mode(params: tuple[float, ...]) -> float:
    return params[1]


def _always_positioned(params: Mapping[str, float], origin_set: bool) -> str | None:
    return None


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """One parameter: its default, its accepted range and what it means."""

    name: str  # at most 16 characters (MAVLink param_id)
    default: float
    min: float
    max: float
    doc: str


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
    # Climb rate (m/s, up positive) a setpoint's thrust stands for, None: thrust is thrust.
    climb_rate_m_s: Callable[[Mapping[str, float], float], float | None] = _no_climb_rate
    # Why a decoded setpoint message falls back to level hold instead of being flown.
    setpoint_fault: Callable[[object], str | None] = _any_setpoint
    # Why the flight controller has no position estimate (None: it has one).
    position_fault: Callable[[Mapping[str, float], bool], str | None] = _always_positioned
    offboard_prestream: PreStream | None = None
    # The custom_mode a MAV_CMD_DO_SET_MODE's seven parameters ask for.
    do_set_mode_custom_mode: Callable[[tuple[float, ...]], float] = _param2_is_custom_mode

    def mode_by_name(self, name: str) -> Mode | None:
        return next((m for m in self.modes if m.name == name), None)

    def mode_by_number(self, custom_mode: int) -> Mode | None:
        return next((m for m in self.modes if m.custom_mode == custom_mode), None)

    def mode_for(self, behaviour: str) -> Mode:
        """The first mode with that behaviour (list the preferred one first)."""
        return next(m for m in self.modes if m.behaviour == behaviour)


# Stream-rate parameters: name -> the MAVLink message it schedules.
STREAM_PARAMS = {
    "ATTITUDE": "SR_ATT_HZ",
    "VISION_POSITION_ESTIMATE": "SR_VPOS_HZ",
    "VISION_SPEED_ESTIMATE": "SR_VSPD_HZ",
    "ODOMETRY": "SR_ODOM_HZ",
    "LOCAL_POSITION_NED": "SR_LPOS_HZ",
    "HIGHRES_IMU": "SR_IMU_HZ",
    "SYS_STATUS": "SR_SYS_HZ",
    "HEARTBEAT": "SR_HB_HZ",
}

_RATE_MAX_HZ = 1000.0

# Simulator knobs, in every personality: stream rates, noise, gusts, lockstep.
SIM_PARAMS = (
    ParamSpec("SR_ATT_HZ", 100.0, 1.0, _RATE_MAX_HZ, "ATTITUDE rate; also the lockstep tick"),
    ParamSpec("SR_VPOS_HZ", 50.0, 0.0, _RATE_MAX_HZ, "VISION_POSITION_ESTIMATE rate (0 off)"),
    ParamSpec("SR_VSPD_HZ", 50.0, 0.0, _RATE_MAX_HZ, "VISION_SPEED_ESTIMATE rate (0 off)"),
    ParamSpec("SR_ODOM_HZ", 50.0, 0.0, _RATE_MAX_HZ, "ODOMETRY rate (0 off)"),
    ParamSpec("SR_LPOS_HZ", 10.0, 0.0, _RATE_MAX_HZ, "LOCAL_POSITION_NED rate (0 off)"),
    ParamSpec("SR_IMU_HZ", 50.0, 0.0, _RATE_MAX_HZ, "HIGHRES_IMU rate (0 off)"),
    ParamSpec("SR_SYS_HZ", 1.0, 0.0, 50.0, "SYS_STATUS rate (0 off)"),
    ParamSpec("SR_HB_HZ", 1.0, 0.1, 10.0, "HEARTBEAT rate"),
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

GENERIC_PARAMS = (
    *SIM_PARAMS[:-1],
    ParamSpec("SP_TIMEOUT_S", 0.5, 0.05, 60.0, "setpoint loss before the level-hold failsafe, s"),
    ParamSpec("FS_LAND_DELAY_S", 3.0, 0.0, 600.0, "failsafe level hold before landing, s"),
    ParamSpec("LAND_SPEED_M_S", 0.5, 0.1, 5.0, "descent speed in LAND, m/s"),
    ParamSpec("HOVER_THRUST", math.nan, 0.05, 0.95, "normalized hover thrust (default: airframe)"),
    SIM_PARAMS[-1],  # LOCKSTEP_WAIT_S last, as before the other personalities existed
)

GENERIC = Personality(
    name="generic",
    autopilot=0,  # MAV_AUTOPILOT_GENERIC
    firmware_version=(0, 1, 0),
    modes=(
        Mode("OFFBOARD", 1, "offboard"),
        Mode("HOLD", 2, "hold"),
        Mode("LAND", 3, "land"),
    ),
    initial_mode="HOLD",
    params=GENERIC_PARAMS,
    hover_param="HOVER_THRUST",
    land_speed_param="LAND_SPEED_M_S",
    land_speed_to_m_s=1.0,
    setpoint_timeout_param="SP_TIMEOUT_S",
    loss_action=lambda params: LossAction("HOLD", land_after_param="FS_LAND_DELAY_S"),
)
