"""The SITL's own vehicle: the modes and rules the sitl package docstring documents.

No real stack behind it: MAV_AUTOPILOT_GENERIC, custom modes 1 OFFBOARD,
2 HOLD, 3 LAND (starting in HOLD), every parameter REAL32, a position
estimate always, vision sent from the vision system's own component
(1,197, as a motion-capture bridge would), streams as configured by the SR_*
parameters.  quadpilot's own SITL profile flies it.
"""

from __future__ import annotations

import math

from sitl.commander import Commander
from sitl.params import ParamSpec
from sitl.personality import SIM_PARAMS, LossAction, Mode, Personality
from sitl.streams import stream_params
from sitl.transport import Endpoint
from sitl.wire import mavlink as M

STREAM_RATES = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "BATTERY_STATUS": 0.0,
    "HOME_POSITION": 0.0, "GLOBAL_POSITION_INT": 0.0, "LOCAL_POSITION_NED": 10.0,
    "HIGHRES_IMU": 50.0, "VISION_POSITION_ESTIMATE": 50.0, "VISION_SPEED_ESTIMATE": 50.0,
    "ODOMETRY": 50.0, "ATTITUDE_QUATERNION": 0.0, "ATTITUDE": 100.0,
}  # fmt: skip

PARAMS = (
    *stream_params(STREAM_RATES),
    *SIM_PARAMS[:-1],
    ParamSpec("SP_TIMEOUT_S", 0.5, 0.05, 60.0, "setpoint loss before the level-hold failsafe, s"),
    ParamSpec("FS_LAND_DELAY_S", 3.0, 0.0, 600.0, "failsafe level hold before landing, s"),
    ParamSpec("LAND_SPEED_M_S", 0.5, 0.1, 5.0, "descent speed in LAND, m/s"),
    ParamSpec("HOVER_THRUST", math.nan, 0.05, 0.95, "normalized hover thrust (default: airframe)"),
    SIM_PARAMS[-1],  # LOCKSTEP_WAIT_S last
)

GENERIC = Personality(
    name="generic",
    autopilot=M.MAV_AUTOPILOT_GENERIC,
    firmware_version=(0, 1, 0),
    modes=(
        Mode("OFFBOARD", 1, "offboard"),
        Mode("HOLD", 2, "hold"),
        Mode("LAND", 3, "land"),
    ),
    initial_mode="HOLD",
    params=PARAMS,
    hover_param="HOVER_THRUST",
    land_speed_param="LAND_SPEED_M_S",
    land_speed_to_m_s=1.0,
    setpoint_timeout_param="SP_TIMEOUT_S",
    loss_action=lambda params: LossAction("HOLD", land_after_param="FS_LAND_DELAY_S"),
    commander=Commander,
    endpoints=(Endpoint("udpin", "127.0.0.1", 14560),),
    vision_component=M.MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY,
    stream_rates=STREAM_RATES,
    capabilities=(
        M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    ),  # fmt: skip
)
