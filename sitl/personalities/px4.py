"""PX4 v1.16 multicopter as a companion computer sees it.

Built from the measured table (shared/reference/real-stacks-on-the-wire.md,
"PX4 v1.16.2 vs the px4 personality") and, where a row is silent, PX4's
source, named at each rule:

* identity: MAV_AUTOPILOT_PX4, firmware 1.16.2 official (flight_sw_version
  0x11002ff); custom_mode main mode in bits 16–23, sub mode in bits 24–31;
  boots in AUTO.LOITER;
* links (PX4 SITL's px4-rc.mavlink): onboard UDP 14580 -> 14540 and GCS UDP
  18570 -> 14550; onboard stream rates from mavlink_main.cpp
  (MAVLINK_MODE_ONBOARD), plus LINK_NODE_STATUS (id 8) and
  CURRENT_EVENT_SEQUENCE (id 411, every 3 s: mavlink_events.h), both outside
  the ardupilotmega dialect, as measured;
* ATTITUDE in real time on the estimator's 4 ms grid (8 / 12 / 16 ms at
  100 Hz, median 12 ms; ``AttitudeTiming``); lockstep ticks exactly;
* arming (Commander::arm, HealthAndArmingChecks): the current mode's
  requirements must hold — MANUAL, ALTCTL and POSCTL need a manual-control
  source (RC or MANUAL_CONTROL messages within COM_RC_LOSS_T; the SITL has no
  RC), POSCTL a local position, AUTO.LOITER a global position (vision and an
  origin), OFFBOARD a setpoint within COM_OF_LOSS_T (offboardCheck.cpp);
  AUTO.LAND and AUTO.RTL prevent arming.  A refusal is TEMPORARILY_REJECTED
  with STATUSTEXT "Arming denied: Resolve system health failures first"
  (51 characters: two chunks); a forced arm (21196) from MAVLink still runs
  the checks (Commander.cpp: arm(reason, from_external || !forced));
* mode changes (UserModeIntention.cpp): always allowed disarmed; armed, the
  mode's requirements (the same, without the arming-only ones) must hold,
  else TEMPORARILY_REJECTED, silently unless the request came from
  component 190 (printRejectMode); a main mode PX4 does not know changes
  nothing and is ACCEPTED (Commander.cpp handle_command); DO_SET_MODE is
  answered twice (measured); after any disarm the vehicle returns to the mode
  last asked for that does not prevent arming (onDisarm), so after a flight
  in OFFBOARD the next arm is refused until a setpoint stream or another mode;
* auto-disarm (Commander.cpp): COM_DISARM_LAND after landing (any mode),
  COM_DISARM_PRFLT after arming without a take-off; "Disarmed by landing",
  "Disarmed by auto preflight disarming";
* SET_MESSAGE_INTERVAL (mavlink_receiver.cpp set_message_interval): FAILED for
  a message PX4 has no stream for — VISION_POSITION_ESTIMATE and
  VISION_SPEED_ESTIMATE: the FC does not produce vision — and for HEARTBEAT;
* REQUEST_MESSAGE (handle_request_message_command): DENIED when PX4 has no
  such stream or the stream has nothing new to send — ATTITUDE when no
  sample newer than the last one sent is waiting, a position without an
  estimate;
* parameters INT32 byte-wise in the float field (PARAM_ENCODE_BYTEWISE);
  EKF2_EV_CTRL 0, MPC_THR_HOVER 0.5 (the hover thrust estimator learns the
  real hover in flight); see px4_params.py;
* during a landing (AUTO.LAND, AUTO.RTL) PX4 sends COMMAND_LONG 1001 and 1000
  (gimbal manager configure / pitch-yaw) to the other components (measured);
* MAVLink FTP (mavlink_ftp.cpp, advertised as MAV_PROTOCOL_CAPABILITY_FTP): answered
  as PX4 answers it on a vehicle without files (sitl/ftp.py);
* vision comes from the vision system's component 197, forwarded with its
  HEARTBEAT; the FC streams its own ODOMETRY (child frame LOCAL_NED);
* setpoint loss in OFFBOARD for COM_OF_LOSS_T: COM_OBL_RC_ACT — 0 POSCTL,
  1 ALTCTL, 2 MANUAL, 5 AUTO.LOITER (the hold behaviour), 3 AUTO.RTL and
  4 AUTO.LAND (land where it is), 6 terminate and 7 disarm (motors off);
  POSCTL, ALTCTL and MANUAL only with a manual-control source, otherwise it
  descends, lands and disarms (measured with COM_OBL_RC_ACT 0 and no RC);
* position: needs EKF2_EV_CTRL bit 0 and vision data within 1 s; losing it in
  flight in OFFBOARD or a mode that needs it is a failsafe (measured): STATUSTEXT
  "Failsafe activated", descend in AUTO.LAND (PX4's Descend shows as it),
  HEARTBEAT CRITICAL, disarm after touchdown.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from sitl.commander import Commander
from sitl.ftp import px4_reply
from sitl.personalities.px4_params import PX4_PARAMS
from sitl.personality import SIM_PARAMS, AttitudeTiming, LossAction, Mode, Personality, Texts
from sitl.streams import stream_params
from sitl.transport import Endpoint
from sitl.wire import mavlink as M

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STAB = (
    1, 2, 3, 4, 5, 6, 7)  # fmt: skip
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6
SUB_FOLLOW, SUB_PRECLAND, SUB_EXTERNAL1, SUB_EXTERNAL8 = 8, 9, 11, 18
EV_CTRL_HPOS = 1  # EKF2_EV_CTRL bit 0
QGC_COMPONENT = 190  # MAV_COMP_ID_MISSIONPLANNER: mode refusals are printed for it only
ARMING_DENIED = "Arming denied: Resolve system health failures first"
FIRMWARE = (1, 16, 2)


def custom_mode(main: int, sub: int = 0) -> int:
    """PX4's custom_mode union: main mode in bits 16–23, sub mode in bits 24–31."""
    return (main << 16) | (sub << 24)


_MANUAL = M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
_AUTO = M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
_AUTO |= M.MAV_MODE_FLAG_STABILIZE_ENABLED

MODES = (
    Mode("MANUAL", custom_mode(MAIN_MANUAL), "hold", _MANUAL),
    Mode("ALTCTL", custom_mode(MAIN_ALTCTL), "hold", _MANUAL),
    Mode("POSCTL", custom_mode(MAIN_POSCTL), "hold", _MANUAL, needs_position=True),
    Mode("AUTO.LOITER", custom_mode(MAIN_AUTO, SUB_LOITER), "hold", _AUTO, needs_position=True),
    Mode("AUTO.LAND", custom_mode(MAIN_AUTO, SUB_LAND), "land", _AUTO),  # also the Descend failsafe
    Mode("AUTO.RTL", custom_mode(MAIN_AUTO, SUB_RTL), "land", _AUTO, needs_position=True),
    # base flags of OFFBOARD follow the setpoint type (Px4Commander.heartbeat)
    Mode("OFFBOARD", custom_mode(MAIN_OFFBOARD), "offboard", M.MAV_MODE_FLAG_STABILIZE_ENABLED),
)
# Modes PX4 has that the SITL does not fly: refused rather than faked.
NOT_EMULATED = {
    custom_mode(MAIN_ACRO): "ACRO", custom_mode(MAIN_STAB): "STABILIZED",
    custom_mode(MAIN_AUTO, SUB_MISSION): "AUTO.MISSION",
    custom_mode(MAIN_AUTO, SUB_TAKEOFF): "AUTO.TAKEOFF",
    custom_mode(MAIN_AUTO, SUB_FOLLOW): "AUTO.FOLLOW_TARGET",
    custom_mode(MAIN_AUTO, SUB_PRECLAND): "AUTO.PRECLAND",
}  # fmt: skip
PREVENTS_ARMING = ("AUTO.LAND", "AUTO.RTL")

# COM_OBL_RC_ACT value -> loss action.
_LOSS = {
    0: LossAction("POSCTL"),
    1: LossAction("ALTCTL"),
    2: LossAction("MANUAL"),
    3: LossAction("AUTO.RTL"),
    4: LossAction("AUTO.LAND"),
    5: LossAction("AUTO.LOITER"),
    6: LossAction("MANUAL", disarm=True),  # terminate: motors off
    7: LossAction("MANUAL", disarm=True),
}

# Onboard-link defaults (mavlink_main.cpp, MAVLINK_MODE_ONBOARD); vision: the vision system's.
STREAM_RATES = {
    "HEARTBEAT": 1.0, "VISION_HEARTBEAT": 1.0, "SYS_STATUS": 5.0, "EXTENDED_SYS_STATE": 5.0,
    "BATTERY_STATUS": 0.5, "SYSTEM_TIME": 1.0, "TIMESYNC": 10.0, "LINK_NODE_STATUS": 1.0,
    "CURRENT_EVENT_SEQUENCE": 1.0 / 3.0, "HOME_POSITION": 0.5, "GLOBAL_POSITION_INT": 50.0,
    "LOCAL_POSITION_NED": 30.0, "FC_ODOMETRY": 30.0, "VFR_HUD": 10.0, "ALTITUDE": 10.0,
    "HIGHRES_IMU": 50.0, "GPS_GLOBAL_ORIGIN": 0.0, "VISION_POSITION_ESTIMATE": 50.0,
    "VISION_SPEED_ESTIMATE": 50.0, "ODOMETRY": 50.0, "ATTITUDE_QUATERNION": 50.0,
    "ATTITUDE": 100.0,
}  # fmt: skip


def do_set_mode_custom_mode(p: tuple[float, ...]) -> float:
    """PX4's DO_SET_MODE: param2 is the main mode, param3 the sub mode (each cast to uint8)."""
    main, sub = p[1], p[2]
    if not (math.isfinite(main) and math.isfinite(sub)):
        return math.nan  # refused as a bad command parameter
    if main != int(main) or sub != int(sub) or not (0 <= main < 256 and 0 <= sub < 256):
        return -1.0  # no such mode
    return float(custom_mode(int(main), int(sub)))


def loss_action(params: Mapping[str, float]) -> LossAction:
    return _LOSS[int(params["COM_OBL_RC_ACT"])]


def position_fault(params: Mapping[str, float], origin_set: bool) -> str | None:
    if not int(params["EKF2_EV_CTRL"]) & EV_CTRL_HPOS:
        return "no hpos: EKF2_EV_CTRL bit 0 clear"
    return None


class Px4Commander(Commander):
    refused = M.MAV_RESULT_TEMPORARILY_REJECTED
    data_stream_groups = {}  # PX4 does not implement REQUEST_DATA_STREAM
    mode_ack_count = 2
    set_mode_ack_command = M.MAV_CMD_DO_SET_MODE
    # SYS_STATUS.hpp reports its health components only, no geofence: MAVProxy, whose
    # fence module reads a clear health bit as a breach, says "fence breach" to PX4 too.
    healthy_when_absent = 0

    def __init__(self, personality, vehicle, params, nav):
        super().__init__(personality, vehicle, params, nav)
        self.last_setpoint_s: float | None = None
        self.last_manual_s: float | None = None
        self.setpoint_interface = "attitude"
        self.after_disarm = vehicle.mode  # the mode it returns to after a disarm
        self._was_armed = vehicle.armed
        self._taken_off = False
        self._landed_since_s: float | None = None
        self._landing_announced = False
        self._positioned = False

    # -- what the modes need (ModeUtil/mode_requirements.cpp, offboardCheck.cpp) -----

    def _offboard_signal(self, t_s: float) -> bool:
        return self.last_setpoint_s is not None and (
            t_s - self.last_setpoint_s < self.params["COM_OF_LOSS_T"]
        )

    def _manual_control(self, t_s: float) -> bool:
        return self.last_manual_s is not None and (
            t_s - self.last_manual_s < self.params["COM_RC_LOSS_T"]
        )

    def mode_fault(self, mode, t_s: float) -> str | None:
        """Why the mode cannot run now (None: it can)."""
        name = mode.name
        if name in ("MANUAL", "ALTCTL", "POSCTL") and not self._manual_control(t_s):
            return "no manual control"
        if name == "POSCTL" and self.nav.position_fault(t_s) is not None:
            return "no local position"
        if name in ("AUTO.LOITER", "AUTO.RTL") and not self.nav.has_global_position(t_s):
            return "no global position"
        if name == "AUTO.LAND" and self.nav.position_fault(t_s) is not None:
            return "no local position"
        if name == "OFFBOARD" and not self._offboard_signal(t_s):
            return "no offboard signal"
        return None

    def prearm_fault(self, t_s: float) -> str | None:
        mode = self.vehicle.mode
        if mode.name in PREVENTS_ARMING:
            return f"{mode.name} prevents arming"
        return self.mode_fault(mode, t_s)

    # -- commands ---------------------------------------------------------------

    def force_value(self, param2: float) -> bool:
        return math.isfinite(param2) and round(param2) == 21196

    def arm(self, t_s: float, force: bool) -> int:
        if self.vehicle.armed:
            return M.MAV_RESULT_ACCEPTED
        if self.prearm_fault(t_s) is not None:  # checks run for MAVLink, forced or not
            self.say("critical", ARMING_DENIED)
            return self.refused
        result = super().arm(t_s, force)
        if result == M.MAV_RESULT_ACCEPTED:
            self._taken_off = not self.vehicle.on_ground
        return result

    def set_mode(self, mode, t_s: float, source_component: int = 0) -> int:
        if self.vehicle.armed:
            fault = self.mode_fault(mode, t_s)
            if fault is not None:
                if source_component == QGC_COMPONENT:
                    self.say("critical", f"Switching to {mode.name} is currently not available")
                return self.refused
        result = super().set_mode(mode, t_s)
        if result == M.MAV_RESULT_ACCEPTED and mode.name not in PREVENTS_ARMING:
            self.after_disarm = mode
        return result

    def unknown_mode(self, custom: int) -> int:
        """A custom mode the SITL has no Mode for: not emulated, unsupported, or unknown."""
        name = NOT_EMULATED.get(custom)
        if name is not None:
            self.say("warning", f"SITL: {name} not emulated")
            return self.refused
        sub = custom >> 24
        if (custom >> 16) & 0xFF == MAIN_AUTO and sub and not SUB_EXTERNAL1 <= sub <= SUB_EXTERNAL8:
            self.say("critical", "Unsupported auto mode")
            return self.refused
        return M.MAV_RESULT_ACCEPTED  # a main mode PX4 does not know: nothing changes

    def takeoff(self, t_s: float, climb_to_m: float) -> int:
        """Commander.cpp: NAV_TAKEOFF switches to AUTO.TAKEOFF, which is not emulated."""
        return self.unknown_mode(custom_mode(MAIN_AUTO, SUB_TAKEOFF))

    def land(self, t_s: float) -> int:
        result = self.set_mode(self.personality.mode_by_name("AUTO.LAND"), t_s)
        if result == M.MAV_RESULT_ACCEPTED:
            self.say("info", "Landing at current position")
        return result

    def on_setpoint(self, t_s: float, interface: str) -> None:
        self.last_setpoint_s = t_s
        self.setpoint_interface = interface

    def on_manual_control(self, t_s: float) -> None:
        self.last_manual_s = t_s

    def interval_refusal(self, stream, msg_id: int) -> int | None:
        if stream is None or msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return M.MAV_RESULT_FAILED
        return None

    def request_refusal(self, stream, msg_id: int, fresh: bool) -> int | None:
        return None if stream is not None and fresh else M.MAV_RESULT_DENIED

    def origin_answer(self, origin_was_set: bool) -> bool:
        return False  # the onboard link streams no GPS_GLOBAL_ORIGIN

    # -- status ------------------------------------------------------------------

    def heartbeat(self, t_s: float) -> tuple[int, int]:
        """HEARTBEAT.hpp: flags from the control mode; UNINIT before the first status."""
        v = self.vehicle
        flags = v.mode.base_flags
        if v.mode.behaviour == "offboard" and self.setpoint_interface not in ("attitude",):
            flags = 0  # rate or actuator setpoints: no attitude control
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | flags
        if v.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
            failsafe = v.in_failsafe or self.failsafe
            return base, M.MAV_STATE_CRITICAL if failsafe else M.MAV_STATE_ACTIVE
        if t_s <= self.boot_s:
            return base, M.MAV_STATE_UNINIT
        return base, M.MAV_STATE_STANDBY

    # -- periodic ------------------------------------------------------------------

    def update(self, t_s: float) -> None:
        v = self.vehicle
        if v.armed and not v.on_ground:
            self._taken_off = True
        if self._was_armed and not v.armed:
            self._taken_off = False
            self._landed_since_s = None
            if v.mode != self.after_disarm:
                v.set_mode(self.after_disarm, t_s)  # disarmed: always allowed
        if not v.armed:
            self.failsafe = False
        self._was_armed = v.armed
        self._position_failsafe(t_s)
        self._manual_fallback(t_s)
        if v.armed:
            self._auto_disarm(t_s)
        landing = v.armed and v.mode.behaviour == "land"
        if landing and not self._landing_announced:
            self._gimbal_neutral()
        self._landing_announced = landing

    def _manual_fallback(self, t_s: float) -> None:
        """A failsafe into a manual mode without manual control descends instead."""
        v = self.vehicle
        manual = v.mode.name in ("MANUAL", "ALTCTL", "POSCTL")
        if v.armed and v.in_failsafe and manual and not self._manual_control(t_s):
            self.failsafe = True
            v.set_mode(self.personality.mode_by_name("AUTO.LAND"), t_s)

    def _position_failsafe(self, t_s: float) -> None:
        v = self.vehicle
        positioned = self.nav.position_fault(t_s) is None
        lost, self._positioned = self._positioned and not positioned, positioned
        needs = v.mode.needs_position or v.mode.behaviour == "offboard"
        if lost and needs and v.armed and not v.on_ground and not self.failsafe:
            self.failsafe = True
            self.say("critical", "Failsafe activated")
            v.set_mode(self.personality.mode_by_name("AUTO.LAND"), t_s)

    def _auto_disarm(self, t_s: float) -> None:
        v = self.vehicle
        if not v.on_ground:
            self._landed_since_s = None
            return
        if self._landed_since_s is None:
            self._landed_since_s = t_s
        landed_s = t_s - self._landed_since_s
        if self._taken_off:
            delay = self.params["COM_DISARM_LAND"]
            if v.mode.behaviour != "land" and delay >= 0 and landed_s >= delay:
                self._disarm_by("landing", t_s)
        else:
            delay = self.params["COM_DISARM_PRFLT"]
            if delay >= 0 and t_s - v.armed_s >= delay:
                self._disarm_by("auto preflight disarming", t_s)

    def _disarm_by(self, reason: str, t_s: float) -> None:
        events = len(self.vehicle.events)
        self.vehicle.disarm(t_s, force=True)
        del self.vehicle.events[events:]  # PX4 names the reason instead
        self.say("info", f"Disarmed by {reason}")

    def _gimbal_neutral(self) -> None:
        """Navigator's gimbal commands at the start of a landing, to every component."""
        nan = math.nan
        self.outgoing += [
            M.MAVLink_command_long_message(
                0, 0, M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, 0, -2, -2, -1, -1, 0, nan, 0),
            M.MAVLink_command_long_message(
                0, 0, M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 0, 0, 0, nan, nan, 0, nan, 0),
        ]  # fmt: skip


PX4 = Personality(
    name="px4",
    autopilot=M.MAV_AUTOPILOT_PX4,
    firmware_version=FIRMWARE,
    version_type=M.FIRMWARE_VERSION_TYPE_OFFICIAL,
    modes=MODES,
    initial_mode="AUTO.LOITER",
    params=(*PX4_PARAMS, *stream_params(STREAM_RATES), *SIM_PARAMS),
    hover_param="MPC_THR_HOVER",
    land_speed_param="MPC_LAND_SPEED",
    land_speed_to_m_s=1.0,
    setpoint_timeout_param="COM_OF_LOSS_T",
    loss_action=loss_action,
    commander=Px4Commander,
    endpoints=(
        Endpoint("udpout", "127.0.0.1", 14540, bind_port=14580, label="onboard"),
        Endpoint("udpout", "127.0.0.1", 14550, bind_port=18570, label="GCS"),
    ),
    stream_rates=STREAM_RATES,
    capabilities=(
        M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | M.MAV_PROTOCOL_CAPABILITY_FTP
    ),  # fmt: skip
    param_encoding="bytewise",
    vision_component=M.MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY,
    vision_timeout_s=1.0,  # a stand-in for EKF2's external-vision timeout
    attitude_timing=AttitudeTiming(
        grid_s=0.004, loop_s=0.0015, loop_jitter_s=0.001, tolerance_s=0.00045, publish_delay_s=0.002
    ),  # fmt: skip
    texts=Texts(
        armed="Armed by external command",
        disarmed="Disarmed by external command",
        landed_disarmed="Disarmed by landing",
        mode=None,
        disarm_refused="Disarming denied: not landed",
    ),  # fmt: skip
    hover_learning="estimate",
    position_fault=position_fault,
    do_set_mode_custom_mode=do_set_mode_custom_mode,
    land_disarm_delay_s=lambda params: max(params["COM_DISARM_LAND"], 0.0),
    spool_up_s=lambda params: params["COM_SPOOLUP_TIME"],
    fc_loop="px4",
    ftp_reply=px4_reply,
)
