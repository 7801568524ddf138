"""Telemetry: the vehicle's state as MAVLink messages, with measurement noise.

The SITL plays the flight controller (ATTITUDE, ATTITUDE_QUATERNION,
HIGHRES_IMU, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, HOME_POSITION, the FC's
own ODOMETRY, status messages) and the external vision system
(VISION_POSITION_ESTIMATE, VISION_SPEED_ESTIMATE, ODOMETRY and its
HEARTBEAT).  Timestamps (time_boot_ms, µs) count from the last boot in
simulated time.  Frames: positions and VISION_SPEED_ESTIMATE /
LOCAL_POSITION_NED velocities in local NED; the vision ODOMETRY has the
personality's frame_id and child_frame_id MAV_FRAME_BODY_FRD (velocity in body
FRD); the FC's ODOMETRY (PX4's estimate) child_frame_id MAV_FRAME_LOCAL_NED
with NED velocity; rates in body FRD; HIGHRES_IMU acceleration is specific
force (FRD, ≈ [0, 0, -9.81] at rest).  Covariances carry the configured noise
variances.  A builder returns None when the stack has nothing to send (no
position estimate, no origin, no home).
"""

from __future__ import annotations

import functools
import math
import struct

import numpy as np

from quadpilot.model import state as S
from quadpilot.model.fc_kernel import SP_THRUST
from quadpilot.model.frames import quaternion_from_euler
from sitl import battery as B
from sitl.streams import MSG_ID_CURRENT_EVENT_SEQUENCE, MSG_ID_LINK_NODE_STATUS
from sitl.wire import RawMessage, mavlink

M = mavlink
_UPPER6_DIAG = (0, 6, 11, 15, 18, 20)  # diagonal of a 6×6 upper-triangle covariance
_UINT16_MAX = 65535
_INT16_MAX = 32767
UNIX_EPOCH_AT_BOOT_US = 1_767_225_600_000_000  # 2026-01-01 UTC: SYSTEM_TIME's clock at t = 0
LINK_NODE_STATUS_CRC = 117  # CRC extra of LINK_NODE_STATUS (development.xml)
CURRENT_EVENT_SEQUENCE_CRC = 106  # CRC extra of CURRENT_EVENT_SEQUENCE (common.xml)
_EVENT_SEQUENCE_RESET = 1  # MAV_EVENT_CURRENT_SEQUENCE_FLAGS_RESET


@functools.lru_cache(maxsize=16)
def _cov6(pos_var: float, ang_var: float) -> list[float]:
    """An upper-triangle 6×6 covariance (shared between messages: never mutated)."""
    cov = [0.0] * 21
    for k, i in enumerate(_UPPER6_DIAG):
        cov[i] = pos_var if k < 3 else ang_var
    return cov


class Telemetry:
    """Builds each stream's message from the vehicle, the sensors and the estimator state."""

    def __init__(self, personality, vehicle, sensors, nav, battery, commander, bad, hover_eta):
        self.personality = personality
        self.hover_eta_rad_s = float(hover_eta)  # mean rotor speed at hover
        self.vehicle = vehicle
        self.sensors = sensors
        self.nav = nav
        self.battery = battery
        self.commander = commander
        self.bad = bad
        self.boot_s = 0.0  # simulated time of the last boot

    def _ms(self, t_s: float) -> int:
        return round((t_s - self.boot_s) * 1e3)

    def _us(self, t_s: float) -> int:
        return round((t_s - self.boot_s) * 1e6)

    def build(self, name: str, t_s: float):
        return getattr(self, "_" + name.lower())(t_s)

    def throttle(self) -> float:
        """The motors' normalized thrust now (0 disarmed)."""
        interface, u = self.vehicle.last_input
        if not self.vehicle.armed:
            return 0.0
        if interface != "direct":  # the flight controller's setpoint
            return float(u[SP_THRUST])
        ratio = float(np.mean(self.vehicle.x[S.ETA])) / self.hover_eta_rad_s
        return float(np.clip(self.vehicle.hover_thrust * ratio**2, 0.0, 1.0))

    # -- flight controller ---------------------------------------------------------

    def _heartbeat(self, t_s: float):
        base_mode, status = self.commander.heartbeat(t_s)
        return M.MAVLink_heartbeat_message(
            M.MAV_TYPE_QUADROTOR, self.personality.autopilot, base_mode,
            self.vehicle.mode.custom_mode, status, 3,
        )  # fmt: skip

    def _sys_status(self, t_s: float):
        present, enabled, health = self.commander.sensor_bits(t_s)
        b = self.battery
        return M.MAVLink_sys_status_message(
            present, enabled, health, 0, round(b.voltage_v * 1e3), round(b.current_a * 100),
            round(b.remaining * 100), **self.bad.sys_status_fields(),
        )  # fmt: skip

    def _extended_sys_state(self, t_s: float):
        v = self.vehicle
        if v.on_ground:
            landed = M.MAV_LANDED_STATE_ON_GROUND
        elif v.armed and v.mode.behaviour == "land":
            landed = M.MAV_LANDED_STATE_LANDING
        else:
            landed = M.MAV_LANDED_STATE_IN_AIR
        return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, landed)

    def _battery_status(self, t_s: float):
        b = self.battery
        cell_mv = round(b.voltage_v / B.CELLS * 1e3)
        cells = [cell_mv] * B.CELLS + [_UINT16_MAX] * (10 - B.CELLS)
        return M.MAVLink_battery_status_message(
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, _INT16_MAX, cells,
            round(b.current_a * 100), round(b.consumed_mah), -1, round(b.remaining * 100),
            0, M.MAV_BATTERY_CHARGE_STATE_OK,
        )  # fmt: skip

    def _system_time(self, t_s: float):
        return M.MAVLink_system_time_message(
            UNIX_EPOCH_AT_BOOT_US + round(t_s * 1e6), self._ms(t_s)
        )

    def _timesync(self, t_s: float):
        """The stack's own TIMESYNC request (tc1 = 0, ts1 = its time in ns)."""
        return M.MAVLink_timesync_message(0, round((t_s - self.boot_s) * 1e9))

    def _link_node_status(self, t_s: float):
        payload = struct.pack("<QIIIIIHHHBB", self._ms(t_s), 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        return RawMessage(MSG_ID_LINK_NODE_STATUS, "LINK_NODE_STATUS", payload,
                          LINK_NODE_STATUS_CRC)  # fmt: skip

    def _current_event_sequence(self, t_s: float):
        payload = struct.pack("<HB", 0, _EVENT_SEQUENCE_RESET)
        return RawMessage(MSG_ID_CURRENT_EVENT_SEQUENCE, "CURRENT_EVENT_SEQUENCE", payload,
                          CURRENT_EVENT_SEQUENCE_CRC)  # fmt: skip

    def _attitude(self, t_s: float, stamp_s: float | None = None):
        v, n = self.vehicle, self.sensors
        ang = n.angle_rad(v.x[S.EULER])
        rate = n.rate_rad_s(v.x[S.RATE])
        return M.MAVLink_attitude_message(self._ms(t_s if stamp_s is None else stamp_s),
                                          *ang, *rate)  # fmt: skip

    def _attitude_quaternion(self, t_s: float, stamp_s: float | None = None):
        v, n = self.vehicle, self.sensors
        q = quaternion_from_euler(*n.angle_rad(v.x[S.EULER]))
        rate = n.rate_rad_s(v.x[S.RATE])
        return M.MAVLink_attitude_quaternion_message(
            self._ms(t_s if stamp_s is None else stamp_s), *q, *rate)  # fmt: skip

    def _highres_imu(self, t_s: float):
        v = self.vehicle
        acc = v.specific_force_frd()
        gyro = self.sensors.rate_rad_s(v.x[S.RATE])
        return M.MAVLink_highres_imu_message(
            self._us(t_s), *acc, *gyro, 0.0, 0.0, 0.0, 1013.25, 0.0, -v.x[S.Z], 20.0, 0x3F, 0
        )

    def _local_position_ned(self, t_s: float):
        if self.nav.position_fault(t_s) is not None:
            return None
        v, n = self.vehicle, self.sensors
        pos = n.position_m(v.x[S.POS])
        vel = n.velocity_m_s(v.velocity_ned())
        return M.MAVLink_local_position_ned_message(self._ms(t_s), *pos, *vel)

    def _global_position_int(self, t_s: float):
        if not self.nav.has_global_position(t_s):
            return None
        v = self.vehicle
        lat, lon, alt = self.nav.to_global(v.x[S.POS])
        vel_cm_s = [round(c * 100) for c in v.velocity_ned()]
        return M.MAVLink_global_position_int_message(
            self._ms(t_s), lat, lon, alt, round(self.nav.home_height_m() * 1e3), *vel_cm_s,
            self.nav.heading_cdeg(),
        )  # fmt: skip

    def _gps_global_origin(self, t_s: float):
        if self.nav.origin is None:
            return None
        return M.MAVLink_gps_global_origin_message(*self.nav.origin, self._us(t_s))

    def _home_position(self, t_s: float):
        home = self.nav.home
        if home is None or self.nav.origin is None:
            return None
        lat, lon, alt = self.nav.to_global(home)
        return M.MAVLink_home_position_message(
            lat, lon, alt, *home, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, self._us(t_s)
        )

    def _vfr_hud(self, t_s: float):
        v = self.vehicle
        vel = v.velocity_ned()
        speed = float(math.hypot(vel[0], vel[1]))
        alt_m = -float(v.x[S.Z]) + (0.0 if self.nav.origin is None else self.nav.origin[2] * 1e-3)
        throttle_pct = round(self.throttle() * 100)
        heading_deg = self.nav.heading_cdeg() // 100
        return M.MAVLink_vfr_hud_message(speed, speed, heading_deg, throttle_pct, alt_m, -vel[2])

    def _altitude(self, t_s: float):
        up_m = -float(self.vehicle.x[S.Z])
        amsl = up_m + (0.0 if self.nav.origin is None else self.nav.origin[2] * 1e-3)
        return M.MAVLink_altitude_message(self._us(t_s), amsl, amsl, up_m,
                                          self.nav.home_height_m(), math.nan, math.nan)  # fmt: skip

    def _fc_odometry(self, t_s: float):
        """The flight controller's own estimate (PX4's ODOMETRY stream): NED, child LOCAL_NED."""
        if self.nav.position_fault(t_s) is not None:
            return None
        v, n = self.vehicle, self.sensors
        pos = n.position_m(v.x[S.POS])
        q = quaternion_from_euler(*n.angle_rad(v.x[S.EULER]))
        vel = n.velocity_m_s(v.velocity_ned())
        rate = n.rate_rad_s(v.x[S.RATE])
        nan = [math.nan] * 21
        return M.MAVLink_odometry_message(
            self._us(t_s), M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_NED, *pos, list(q), *vel,
            *rate, nan, nan, 0, M.MAV_ESTIMATOR_TYPE_AUTOPILOT, 0,
        )  # fmt: skip

    # -- vision system -------------------------------------------------------------

    def _vision_heartbeat(self, t_s: float):
        return M.MAVLink_heartbeat_message(
            M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3
        )

    def _vision_position_estimate(self, t_s: float):
        v, n = self.vehicle, self.sensors
        pos = n.position_m(v.x[S.POS])
        ang = n.angle_rad(v.x[S.EULER])
        p = n.params
        cov = _cov6(p["NOISE_POS_M"] ** 2, np.radians(p["NOISE_ANG_DEG"]) ** 2)
        return M.MAVLink_vision_position_estimate_message(self._us(t_s), *pos, *ang, cov, 0)

    def _vision_speed_estimate(self, t_s: float):
        vel = self.sensors.velocity_m_s(self.vehicle.velocity_ned())
        var = self.sensors.params["NOISE_VEL_M_S"] ** 2
        cov = [var, 0, 0, 0, var, 0, 0, 0, var]
        return M.MAVLink_vision_speed_estimate_message(self._us(t_s), *vel, cov, 0)

    def _odometry(self, t_s: float):
        v, n = self.vehicle, self.sensors
        pos = n.position_m(v.x[S.POS])
        q = quaternion_from_euler(*n.angle_rad(v.x[S.EULER]))
        vel = n.velocity_m_s(v.x[S.VEL])
        rate = n.rate_rad_s(v.x[S.RATE])
        p = n.params
        pose_cov = _cov6(p["NOISE_POS_M"] ** 2, np.radians(p["NOISE_ANG_DEG"]) ** 2)
        vel_cov = _cov6(p["NOISE_VEL_M_S"] ** 2, np.radians(p["NOISE_RATE_DPS"]) ** 2)
        return M.MAVLink_odometry_message(
            self._us(t_s), self.personality.vision_odometry_frame, M.MAV_FRAME_BODY_FRD, *pos,
            list(q), *vel, *rate, pose_cov, vel_cov, 0, M.MAV_ESTIMATOR_TYPE_VISION, 100,
        )  # fmt: skip
