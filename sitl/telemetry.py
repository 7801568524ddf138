"""Sensor telemetry: the vehicle's true state as MAVLink messages, with noise.

The SITL plays both the flight controller (ATTITUDE, HIGHRES_IMU,
LOCAL_POSITION_NED) and the external vision system (VISION_POSITION_ESTIMATE,
VISION_SPEED_ESTIMATE, ODOMETRY).  Timestamps are simulated time since start
(time_boot_ms / µs).  Frames: positions and VISION_SPEED_ESTIMATE /
LOCAL_POSITION_NED velocities in local NED; ODOMETRY frame_id
MAV_FRAME_LOCAL_NED with child_frame_id MAV_FRAME_BODY_FRD (velocity in body
FRD); rates in body FRD; HIGHRES_IMU acceleration is specific force (FRD,
≈ [0, 0, -9.81] at rest).  Covariances carry the configured noise variances.
Vision messages are the ones that can be delayed and dropped.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from quadpilot.model import state as S
from quadpilot.model.frames import quaternion_from_euler
from sitl.sensors import Sensors
from sitl.vehicle import Vehicle
from sitl.wire import mavlink

_UPPER6_DIAG = (0, 6, 11, 15, 18, 20)  # diagonal of a 6×6 upper-triangle covariance


def _cov6(pos_var: float, ang_var: float) -> list[float]:
    cov = [0.0] * 21
    for k, i in enumerate(_UPPER6_DIAG):
        cov[i] = pos_var if k < 3 else ang_var
    return cov


def _attitude(t_s: float, v: Vehicle, n: Sensors):
    ang = v.x[S.EULER] + n.angle_rad()
    rate = v.x[S.RATE] + n.rate_rad_s()
    return mavlink.MAVLink_attitude_message(round(t_s * 1e3), *ang, *rate)


def _vision_position(t_s: float, v: Vehicle, n: Sensors):
    pos = v.x[S.POS] + n.pos_m()
    ang = v.x[S.EULER] + n.angle_rad()
    p = n.params
    cov = _cov6(p["NOISE_POS_M"] ** 2, np.radians(p["NOISE_ANG_DEG"]) ** 2)
    return mavlink.MAVLink_vision_position_estimate_message(round(t_s * 1e6), *pos, *ang, cov, 0)


def _vision_speed(t_s: float, v: Vehicle, n: Sensors):
    vel = v.velocity_ned() + n.vel_m_s()
    var = n.params["NOISE_VEL_M_S"] ** 2
    cov = [var, 0, 0, 0, var, 0, 0, 0, var]
    return mavlink.MAVLink_vision_speed_estimate_message(round(t_s * 1e6), *vel, cov, 0)


def _odometry(t_s: float, v: Vehicle, n: Sensors):
    pos = v.x[S.POS] + n.pos_m()
    q = quaternion_from_euler(*(v.x[S.EULER] + n.angle_rad()))
    vel = v.x[S.VEL] + n.vel_m_s()
    rate = v.x[S.RATE] + n.rate_rad_s()
    p = n.params
    pose_cov = _cov6(p["NOISE_POS_M"] ** 2, np.radians(p["NOISE_ANG_DEG"]) ** 2)
    vel_cov = _cov6(p["NOISE_VEL_M_S"] ** 2, np.radians(p["NOISE_RATE_DPS"]) ** 2)
    return mavlink.MAVLink_odometry_message(
        round(t_s * 1e6),
        mavlink.MAV_FRAME_LOCAL_NED,
        mavlink.MAV_FRAME_BODY_FRD,
        *pos,
        list(q),
        *vel,
        *rate,
        pose_cov,
        vel_cov,
        0,
        mavlink.MAV_ESTIMATOR_TYPE_VISION,
        100,
    )


def _local_position(t_s: float, v: Vehicle, n: Sensors):
    pos = v.x[S.POS] + n.pos_m()
    vel = v.velocity_ned() + n.vel_m_s()
    return mavlink.MAVLink_local_position_ned_message(round(t_s * 1e3), *pos, *vel)


def _highres_imu(t_s: float, v: Vehicle, n: Sensors):
    acc = v.specific_force_frd()
    gyro = v.x[S.RATE] + n.rate_rad_s()
    return mavlink.MAVLink_highres_imu_message(
        round(t_s * 1e6), *acc, *gyro, 0.0, 0.0, 0.0, 1013.25, 0.0, -v.x[S.Z], 20.0, 0x3F, 0
    )


@dataclasses.dataclass(frozen=True)
class Stream:
    msg_id: int
    build: Callable
    vision: bool  # delayed and dropped like an external positioning system


SENSOR_STREAMS: dict[str, Stream] = {
    "VISION_POSITION_ESTIMATE": Stream(
        mavlink.MAVLINK_MSG_ID_VISION_POSITION_ESTIMATE, _vision_position, True
    ),
    "VISION_SPEED_ESTIMATE": Stream(
        mavlink.MAVLINK_MSG_ID_VISION_SPEED_ESTIMATE, _vision_speed, True
    ),
    "ODOMETRY": Stream(mavlink.MAVLINK_MSG_ID_ODOMETRY, _odometry, True),
    "LOCAL_POSITION_NED": Stream(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, _local_position, False),
    "HIGHRES_IMU": Stream(mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, _highres_imu, False),
    # Last: in lockstep, ATTITUDE closes each tick.
    "ATTITUDE": Stream(mavlink.MAVLINK_MSG_ID_ATTITUDE, _attitude, False),
}
