"""ArduCopter 4.7 as a companion computer sees it.

Built from the measured table (shared/reference/real-stacks-on-the-wire.md,
"ArduCopter 4.7.0-dev vs the ardupilot personality"), the facts file
(autopilot-facts.md) and, where a row is silent, ArduPilot's source, named at
each rule:

* identity: MAV_AUTOPILOT_ARDUPILOTMEGA, firmware 4.7.0-dev, ArduCopter
  custom modes (STABILIZE 0, ALT_HOLD 2, GUIDED 4, LOITER 5, RTL 6, LAND 9,
  GUIDED_NOGPS 20), booting in STABILIZE; its SITL listens on TCP 5760;
* streams: only what is asked (every rate 0 but HEARTBEAT; SET_MESSAGE_INTERVAL
  or REQUEST_DATA_STREAM switches them on); HOME_POSITION sent when home is set;
* HEARTBEAT (GCS_MAVLINK_Copter::base_mode, vehicle_system_status): base_mode
  CUSTOM | STABILIZE | MANUAL_INPUT, GUIDED when the horizontal position
  controller runs (LAND, RTL, LOITER, GUIDED before its first attitude
  target), SAFETY_ARMED — 81 disarmed in STABILIZE, 89 disarmed in LAND after
  a flight, 209 armed flying attitude targets, 217 armed in LAND;
  system_status BOOT at boot, CRITICAL in a failsafe, STANDBY on the ground
  (armed or not), ACTIVE flying;
* SET_MESSAGE_INTERVAL (GCS_Common.cpp set_mavlink_message_id_interval):
  DENIED with STATUSTEXT "No ap_message for mavlink id (N)" for a message
  without an ap_message — VISION_POSITION_ESTIMATE 102, VISION_SPEED_ESTIMATE
  103, ODOMETRY 331 (measured) — REQUEST_MESSAGE for them FAILED
  (handle_command_request_message);
* SET_GPS_GLOBAL_ORIGIN: only the request that sets the origin is answered
  (GPS_GLOBAL_ORIGIN, "EKF3 IMU0 origin set"), once per boot; REQUEST_MESSAGE
  49 returns the current origin;
* arming (AP_Arming, AP_Arming_Copter): in a mode that requires a position
  (GUIDED, LOITER, RTL) it needs one ("Need Position Estimate"); with
  VISO_TYPE set it needs vision data within 300 ms ("VisOdom: not healthy");
  a refusal is FAILED with "Arm: <reason>"; while disarmed the failing checks
  are reported every 30 s as "PreArm: <reason>" (AP_Arming::update);
  arming while armed is ACCEPTED; "Arming motors" / "Disarming motors";
  disarming in flight from MAVLink is FAILED without a word unless forced;
* mode changes (Copter::set_mode): disarmed unchecked; armed, a mode that
  requires a position needs one ("Mode change to GUIDED failed: requires
  position"), FAILED; an unknown number "No such mode N";
* timing: the motors give no thrust for MOT_SPOOL_TIME (0.5 s) plus the
  2.5 s the land detector holds a take-off (measured ≈ 3 s); in LAND it
  disarms 2 s after touchdown (measured); on the ground in another mode it
  disarms after DISARM_DELAY (Copter::auto_disarm_check);
* MOT_THST_HOVER starts at 0.39 and is learned in flight (MOT_HOVER_LEARN 2;
  sitl/hover.py); VISO_TYPE and GPS1_TYPE take effect only after a reboot;
* EKF messages: "EKF3 IMU0/1 is using external nav data" when the position
  appears; when the vision data stops the EKF dead-reckons ≈ 8 s (measured),
  then "EKF3 IMU0/1 stopped aiding", "EKF variance" and, in a mode that
  requires a position, the EKF failsafe: LAND (FS_EKF_ACTION 1), HEARTBEAT
  CRITICAL;
* parameters C-cast to float with their AP_Param types (PARAM_ENCODE_C_CAST;
  ardupilot_params.py); ATC_* present with their defaults;
* vision from the vision system's own component 197, forwarded with its
  HEARTBEAT (ArduPilot's MAVLink routing); its ODOMETRY in MAV_FRAME_LOCAL_FRD,
  the frame GCS_MAVLINK::handle_odometry accepts;
* thrust: SET_ATTITUDE_TARGET thrust is a climb rate unless GUID_OPTIONS bit
  3 (value 8) — 0.5 holds, (t - 0.5) * 2 * WPNAV_SPEED_UP above,
  (t - 0.5) * 2 * WPNAV_SPEED_DN below (cm/s); a THROTTLE_IGNORE bit or only
  some body-rate bits fall back to guided's default (level, climb 0), and
  SET_ACTUATOR_CONTROL_TARGET is no guided setpoint; after GUID_TIMEOUT it
  levels at the current yaw and holds climb rate 0, staying in the mode;
* MAV_CMD_NAV_TAKEOFF (GCS_MAVLINK_Copter::handle_command_nav_takeoff,
  Mode::do_user_takeoff): FAILED unless armed, landed and in GUIDED, param7
  metres up; it climbs at WPNAV_SPEED_UP and holds there (no GUID_TIMEOUT
  while no attitude target comes);
* position: the SITL has no GPS, so only with external navigation configured
  (VISO_TYPE != 0, EK3_SRC1_POSXY 6, EK3_SRC1_POSZ 1 or 6, EK3_SRC1_VELXY/VELZ
  0 or 6) and an origin set by SET_GPS_GLOBAL_ORIGIN, with fresh vision data.
"""

from __future__ import annotations

from collections.abc import Mapping

from sitl.commander import Commander
from sitl.personalities.ardupilot_params import ARDUPILOT_PARAMS
from sitl.personality import SIM_PARAMS, LossAction, Mode, Personality, Texts
from sitl.setpoints import IGNORE_PITCH_RATE, IGNORE_ROLL_RATE, IGNORE_THRUST, IGNORE_YAW_RATE
from sitl.streams import stream_params
from sitl.transport import Endpoint
from sitl.wire import mavlink as M

GUID_OPTION_THRUST = 8  # GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET thrust is thrust
SOURCE_NONE, SOURCE_BARO, SOURCE_GPS, SOURCE_EXTNAV = 0, 1, 3, 6
LAND_DETECTOR_HOLD_S = 2.5  # measured: lift-off ≈ 3 s after arming, MOT_SPOOL_TIME included
LAND_DISARM_S = 2.0  # measured: disarmed ≈ 2 s after touchdown in LAND
PREARM_DISPLAY_PERIOD_S = 30.0  # AP_Arming.cpp
PREARM_REPORT_AFTER_CHANGE_S = 4.0
EKF_CORES = (0, 1)  # SITL's two IMUs, one EKF3 core each (EK3_IMU_MASK 3)
_CM = 0.01
_RATE_BITS = IGNORE_ROLL_RATE | IGNORE_PITCH_RATE | IGNORE_YAW_RATE

_BASE = M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED

MODES = (
    # No RC in the SITL: the pilot modes fly the hold behaviour.
    Mode("STABILIZE", 0, "hold", _BASE),
    Mode("ALT_HOLD", 2, "hold", _BASE),
    Mode("GUIDED", 4, "offboard", _BASE, needs_position=True),
    Mode("LOITER", 5, "hold", _BASE, needs_position=True),
    Mode("LAND", 9, "land", _BASE),
    Mode("RTL", 6, "land", _BASE, needs_position=True),  # lands where it is
    Mode("GUIDED_NOGPS", 20, "offboard", _BASE),
)
NOT_EMULATED = {
    1: "ACRO", 3: "AUTO", 7: "CIRCLE", 11: "DRIFT", 13: "SPORT", 14: "FLIP", 15: "AUTOTUNE",
    16: "POSHOLD", 17: "BRAKE", 18: "THROW", 19: "AVOID_ADSB", 21: "SMART_RTL",
    22: "FLOWHOLD", 23: "FOLLOW", 24: "ZIGZAG", 25: "SYSTEMID", 26: "AUTOROTATE",
    27: "AUTO_RTL", 28: "TURTLE",
}  # fmt: skip
_XY_CONTROL_MODES = ("LAND", "RTL", "LOITER")

# MAVLink messages with an ap_message (GCS_Common.cpp mavlink_id_to_ap_message_id).
AP_MESSAGES = frozenset(getattr(M, f"MAVLINK_MSG_ID_{name}") for name in (
    "HEARTBEAT", "ATTITUDE", "ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT", "HOME_POSITION",
    "GPS_GLOBAL_ORIGIN", "SYS_STATUS", "POWER_STATUS", "MEMINFO", "NAV_CONTROLLER_OUTPUT",
    "MISSION_CURRENT", "VFR_HUD", "SERVO_OUTPUT_RAW", "RC_CHANNELS", "RC_CHANNELS_RAW",
    "RAW_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3", "HIGHRES_IMU", "SCALED_PRESSURE",
    "SCALED_PRESSURE2", "SCALED_PRESSURE3", "GPS_RAW_INT", "GPS_RTK", "GPS2_RAW", "GPS2_RTK",
    "SYSTEM_TIME", "RC_CHANNELS_SCALED", "PARAM_VALUE", "FENCE_STATUS", "AHRS", "SIMSTATE",
    "SIM_STATE", "AHRS2", "HWSTATUS", "WIND", "RANGEFINDER", "DISTANCE_SENSOR",
    "TERRAIN_REQUEST", "BATTERY2", "CAMERA_FEEDBACK", "GIMBAL_DEVICE_ATTITUDE_STATUS",
    "AUTOPILOT_STATE_FOR_GIMBAL_DEVICE", "OPTICAL_FLOW", "MAG_CAL_PROGRESS", "MAG_CAL_REPORT",
    "EKF_STATUS_REPORT", "LOCAL_POSITION_NED", "PID_TUNING", "VIBRATION", "RPM",
    "MISSION_ITEM_REACHED", "ATTITUDE_TARGET", "POSITION_TARGET_GLOBAL_INT",
    "POSITION_TARGET_LOCAL_NED", "ADSB_VEHICLE", "BATTERY_STATUS", "AOA_SSA", "DEEPSTALL",
    "EXTENDED_SYS_STATE", "AUTOPILOT_VERSION", "ESC_TELEMETRY_1_TO_4", "HIGH_LATENCY2",
    "WINCH_STATUS",
))  # fmt: skip

STREAM_RATES = {
    "HEARTBEAT": 1.0, "VISION_HEARTBEAT": 1.0, "SYS_STATUS": 0.0, "EXTENDED_SYS_STATE": 0.0,
    "BATTERY_STATUS": 0.0, "SYSTEM_TIME": 0.0, "TIMESYNC": 0.1, "GPS_GLOBAL_ORIGIN": 0.0,
    "HOME_POSITION": 0.0, "GLOBAL_POSITION_INT": 0.0, "LOCAL_POSITION_NED": 0.0,
    "VFR_HUD": 0.0, "HIGHRES_IMU": 0.0, "VISION_POSITION_ESTIMATE": 50.0,
    "VISION_SPEED_ESTIMATE": 50.0, "ODOMETRY": 50.0, "ATTITUDE_QUATERNION": 0.0,
    "ATTITUDE": 0.0,
}  # fmt: skip


def climb_rate_m_s(params: Mapping[str, float], thrust: float) -> float | None:
    if int(params["GUID_OPTIONS"]) & GUID_OPTION_THRUST:
        return None
    speed_cm_s = params["WPNAV_SPEED_UP"] if thrust >= 0.5 else params["WPNAV_SPEED_DN"]
    return (thrust - 0.5) * 2.0 * speed_cm_s * _CM


def setpoint_fault(msg) -> str | None:
    if msg.get_type() != "SET_ATTITUDE_TARGET":
        return f"{msg.get_type()}: not guided"
    mask = msg.type_mask
    if mask & IGNORE_THRUST:
        return f"type_mask {mask}: thrust ignored"
    if mask & _RATE_BITS not in (0, _RATE_BITS):
        return f"type_mask {mask}: only some body rates"
    return None


def position_fault(params: Mapping[str, float], origin_set: bool) -> str | None:
    posxy = int(params["EK3_SRC1_POSXY"])
    if posxy == SOURCE_GPS:
        return "no GPS (SITL): set EK3_SRC1_POSXY 6"
    if posxy != SOURCE_EXTNAV:
        return f"EK3_SRC1_POSXY {posxy}: no position source"
    if int(params["VISO_TYPE"]) == 0:
        return "no vision fusion: VISO_TYPE 0, set 1"
    if int(params["EK3_SRC1_POSZ"]) not in (SOURCE_BARO, SOURCE_EXTNAV):
        return f"EK3_SRC1_POSZ {int(params['EK3_SRC1_POSZ'])}: set 1 or 6"
    for name in ("EK3_SRC1_VELXY", "EK3_SRC1_VELZ"):
        if int(params[name]) not in (SOURCE_NONE, SOURCE_EXTNAV):
            return f"{name} {int(params[name])} (no GPS): set 0 or 6"
    if not origin_set:
        return "no EKF origin: SET_GPS_GLOBAL_ORIGIN"
    return None


class ArduPilotCommander(Commander):
    refused = M.MAV_RESULT_FAILED

    def __init__(self, personality, vehicle, params, nav):
        super().__init__(personality, vehicle, params, nav)
        self._mode = vehicle.mode
        self._attitude_target = False  # a SET_ATTITUDE_TARGET since the mode was entered
        self._positioned = False
        self._last_prearm_s = 0.0
        self._prearm_failing = True
        self._on_ground_since_s: float | None = None

    # -- arming and modes ------------------------------------------------------------

    def prearm_faults(self, t_s: float) -> list[str]:
        faults = []
        if int(self.params["VISO_TYPE"]) and self.nav.vision_fault(t_s) is not None:
            faults.append("VisOdom: not healthy")
        if self.vehicle.mode.needs_position and self.nav.position_fault(t_s) is not None:
            faults.append("Need Position Estimate")
        return faults

    def prearm_fault(self, t_s: float) -> str | None:
        faults = self.prearm_faults(t_s)
        return faults[0] if faults else None

    def arm(self, t_s: float, force: bool) -> int:
        if self.vehicle.armed:
            return M.MAV_RESULT_ACCEPTED
        faults = [] if force else self.prearm_faults(t_s)
        for fault in faults:
            self.say("critical", f"Arm: {fault}")
        if faults:
            return self.refused
        result = super().arm(t_s, force)
        if result == M.MAV_RESULT_ACCEPTED and self.nav.home is not None:
            self.outgoing.append("HOME_POSITION")
        return result

    def set_mode(self, mode, t_s: float, source_component: int = 0) -> int:
        armed = self.vehicle.armed
        if armed and mode.needs_position and self.nav.position_fault(t_s) is not None:
            self.say("warning", f"Mode change to {mode.name} failed: requires position")
            return self.refused
        return super().set_mode(mode, t_s, source_component)

    def takeoff(self, t_s: float, climb_to_m: float) -> int:
        """Mode::do_user_takeoff: armed, landed, a mode with a user take-off, upwards; it
        climbs at WPNAV_SPEED_UP.  GUIDED only: LOITER's take-off is not emulated."""
        v = self.vehicle
        if v.mode.name == "LOITER":
            self.say("warning", "SITL: take-off in LOITER not emulated")
            return self.refused
        if not (v.armed and v.on_ground and v.mode.name == "GUIDED" and climb_to_m > 0.0):
            return self.refused
        v.take_off(climb_to_m, self.params["WPNAV_SPEED_UP"] * _CM, t_s)
        return M.MAV_RESULT_ACCEPTED

    def unknown_mode(self, custom: int) -> int:
        name = NOT_EMULATED.get(custom)
        self.say("warning", f"SITL: {name} not emulated" if name else f"No such mode {custom}")
        return self.refused

    def on_setpoint(self, t_s: float, interface: str) -> None:
        if self.vehicle.armed and self.vehicle.mode.behaviour == "offboard":
            self._attitude_target = True

    # -- streams -----------------------------------------------------------------

    def interval_refusal(self, stream, msg_id: int) -> int | None:
        if msg_id not in AP_MESSAGES:
            self.say("info", f"No ap_message for mavlink id ({msg_id})")
            return M.MAV_RESULT_DENIED
        if stream is None:
            self.say("info", f"SITL: no stream for message {msg_id}")
            return M.MAV_RESULT_DENIED
        return None

    def request_refusal(self, stream, msg_id: int, fresh: bool) -> int | None:
        return None if msg_id in AP_MESSAGES else M.MAV_RESULT_FAILED

    def origin_answer(self, origin_was_set: bool) -> bool:
        if origin_was_set:
            return False  # AP_NavEKF3: the origin is set once per boot
        for core in EKF_CORES:
            self.say("info", f"EKF3 IMU{core} origin set")
        return True

    # -- status ------------------------------------------------------------------

    def heartbeat(self, t_s: float) -> tuple[int, int]:
        v = self.vehicle
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | v.mode.base_flags
        xy = v.mode.name in _XY_CONTROL_MODES or (
            v.mode.name == "GUIDED" and not self._attitude_target
        )
        base |= M.MAV_MODE_FLAG_GUIDED_ENABLED if xy else 0
        base |= M.MAV_MODE_FLAG_SAFETY_ARMED if v.armed else 0
        if t_s <= self.boot_s:
            return base, M.MAV_STATE_BOOT
        if v.in_failsafe or self.failsafe:
            return base, M.MAV_STATE_CRITICAL
        return base, M.MAV_STATE_STANDBY if v.on_ground else M.MAV_STATE_ACTIVE

    # -- periodic ------------------------------------------------------------------

    def update(self, t_s: float) -> None:
        v = self.vehicle
        if v.mode != self._mode:
            self._mode, self._attitude_target = v.mode, False
        self._report_ekf(t_s)
        if not v.armed:
            self.failsafe = False
            self._report_prearm(t_s)
            self._on_ground_since_s = None
            return
        self._auto_disarm(t_s)

    def _report_ekf(self, t_s: float) -> None:
        positioned = self.nav.position_fault(t_s) is None
        if positioned and not self._positioned:
            for core in EKF_CORES:
                self.say("info", f"EKF3 IMU{core} is using external nav data")
            if self.nav.home is None and self.nav.origin is not None:
                self.nav.home = tuple(float(x) for x in self.vehicle.x[:3])
                self.outgoing.append("HOME_POSITION")
        elif self._positioned and not positioned:
            for core in EKF_CORES:
                self.say("warning", f"EKF3 IMU{core} stopped aiding")
            self.say("critical", "EKF variance")
            v = self.vehicle
            if v.armed and v.mode.needs_position and not self.failsafe:
                self.failsafe = True
                v.set_mode(self.personality.mode_by_name("LAND"), t_s)
        self._positioned = positioned

    def _report_prearm(self, t_s: float) -> None:
        faults = self.prearm_faults(t_s)
        since_s = t_s - self._last_prearm_s
        due = since_s > PREARM_DISPLAY_PERIOD_S or (
            faults and not self._prearm_failing and since_s > PREARM_REPORT_AFTER_CHANGE_S
        )
        self._prearm_failing = bool(faults)
        if faults and due:
            self._last_prearm_s = t_s
            for fault in faults:
                self.say("critical", f"PreArm: {fault}")

    def _auto_disarm(self, t_s: float) -> None:
        v = self.vehicle
        if not v.on_ground or v.mode.behaviour == "land":
            self._on_ground_since_s = None
            return
        if self._on_ground_since_s is None:
            self._on_ground_since_s = t_s
        delay = self.params["DISARM_DELAY"]
        if delay > 0 and t_s - max(self._on_ground_since_s, v.armed_s) >= delay:
            v.disarm(t_s, force=True)


ARDUPILOT = Personality(
    name="ardupilot",
    autopilot=M.MAV_AUTOPILOT_ARDUPILOTMEGA,
    firmware_version=(4, 7, 0),
    version_type=M.FIRMWARE_VERSION_TYPE_DEV,
    modes=MODES,
    initial_mode="STABILIZE",
    params=(*ARDUPILOT_PARAMS, *stream_params(STREAM_RATES), *SIM_PARAMS),
    hover_param="MOT_THST_HOVER",
    land_speed_param="LAND_SPEED",
    land_speed_to_m_s=_CM,
    setpoint_timeout_param="GUID_TIMEOUT",
    loss_action=lambda params: LossAction(None),
    commander=ArduPilotCommander,
    endpoints=(Endpoint("tcpin", "127.0.0.1", 5760, label="SERIAL0"),),
    stream_rates=STREAM_RATES,
    capabilities=(
        M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
        | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
        | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
        | M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
        | M.MAV_PROTOCOL_CAPABILITY_COMPASS_CALIBRATION
        | M.MAV_PROTOCOL_CAPABILITY_FTP
    ),  # fmt: skip
    param_encoding="c_cast",
    vision_component=M.MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY,
    vision_odometry_frame=M.MAV_FRAME_LOCAL_FRD,
    vision_timeout_s=0.3,
    dead_reckoning_s=8.0,
    texts=Texts(
        armed="Arming motors",
        disarmed="Disarming motors",
        landed_disarmed="Disarming motors",
        mode=None,
        disarm_refused="",
    ),  # fmt: skip
    hover_learning="learn",
    hover_learn_param="MOT_HOVER_LEARN",
    climb_rate_m_s=climb_rate_m_s,
    setpoint_fault=setpoint_fault,
    position_fault=position_fault,
    land_disarm_delay_s=lambda params: LAND_DISARM_S,
    spool_up_s=lambda params: params["MOT_SPOOL_TIME"] + LAND_DETECTOR_HOLD_S,
    fc_loop="ardupilot",
)
