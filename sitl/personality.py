"""Who the SITL claims to be on the wire: autopilot identity, modes and parameters.

Everything an autopilot personality changes lives in one ``Personality`` value,
so ArduPilot- or PX4-like personalities are new table entries, not new code
paths.  A mode names a *behaviour* the vehicle knows how to fly ("offboard":
fly the companion's setpoints, "hold": level and hold altitude, "land":
level and descend until touchdown, then disarm); the personality chooses its
name and custom_mode number.
"""

from __future__ import annotations

import dataclasses
import math

BEHAVIOURS = ("offboard", "hold", "land")


@dataclasses.dataclass(frozen=True)
class Mode:
    name: str
    custom_mode: int
    behaviour: str  # one of BEHAVIOURS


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

    def mode_by_name(self, name: str) -> Mode | None:
        return next((m for m in self.modes if m.name == name), None)

    def mode_by_number(self, custom_mode: int) -> Mode | None:
        return next((m for m in self.modes if m.custom_mode == custom_mode), None)

    def mode_for(self, behaviour: str) -> Mode:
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

GENERIC_PARAMS = (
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
    ParamSpec("SP_TIMEOUT_S", 0.5, 0.05, 60.0, "setpoint loss before the level-hold failsafe, s"),
    ParamSpec("FS_LAND_DELAY_S", 3.0, 0.0, 600.0, "failsafe level hold before landing, s"),
    ParamSpec("LAND_SPEED_M_S", 0.5, 0.1, 5.0, "descent speed in LAND, m/s"),
    ParamSpec("HOVER_THRUST", math.nan, 0.05, 0.95, "normalized hover thrust (default: airframe)"),
    ParamSpec("LOCKSTEP_WAIT_S", 1.0, 0.001, 60.0, "lockstep: wall-time wait for an answer, s"),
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
)

PERSONALITIES: dict[str, Personality] = {"generic": GENERIC}
