"""PX4 multicopter as a companion computer sees it (facts: shared/reference/autopilot-facts.md).

Identity MAV_AUTOPILOT_PX4, PX4's custom_mode encoding (main mode in bits
16–23, sub mode in bits 24–31), its parameter names and defaults, and rules:

* OFFBOARD entry (and arming in OFFBOARD) needs setpoints streaming with gaps
  of at most 0.5 s (> 2 Hz) for more than 1 s up to the request; every valid
  setpoint counts, armed or not, in any mode;
* setpoint loss in OFFBOARD for COM_OF_LOSS_T: the COM_OBL_RC_ACT action —
  0 POSCTL, 1 ALTCTL, 2 MANUAL, 5 AUTO.LOITER (all the hold behaviour: no RC,
  no horizontal hold), 3 AUTO.RTL and 4 AUTO.LAND (land where it is),
  6 terminate and 7 disarm (motors off);
* MAV_CMD_DO_SET_MODE takes param2 = main mode, param3 = sub mode (SET_MODE
  the whole custom_mode);
* thrust is normalized thrust (thrust_body z = -thrust);
* position: LOCAL_POSITION_NED only with EKF2_EV_CTRL bit 0 (horizontal
  position from external vision; the SITL's vision telemetry stands for it).
Defaults as in PX4's parameter definitions: COM_OF_LOSS_T 1 s,
COM_OBL_RC_ACT 0, EKF2_EV_CTRL 15, EKF2_EV_DELAY 0 ms, MPC_LAND_SPEED 0.7 m/s.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from sitl.personality import SIM_PARAMS, LossAction, Mode, ParamSpec, Personality, PreStream
from sitl.wire import mavlink as M

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_OFFBOARD = 1, 2, 3, 4, 6
SUB_LOITER, SUB_RTL, SUB_LAND = 3, 5, 6
EV_CTRL_HPOS = 1  # EKF2_EV_CTRL bit 0


def custom_mode(main: int, sub: int = 0) -> int:
    """PX4's custom_mode union: main mode in bits 16–23, sub mode in bits 24–31."""
    return (main << 16) | (sub << 24)


_STAB = M.MAV_MODE_FLAG_STABILIZE_ENABLED
_MANUAL = M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
_AUTO = M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED | _STAB

MODES = (
    Mode("MANUAL", custom_mode(MAIN_MANUAL), "hold", _MANUAL),
    Mode("ALTCTL", custom_mode(MAIN_ALTCTL), "hold", _MANUAL | _STAB),
    Mode(
        "POSCTL", custom_mode(MAIN_POSCTL), "hold", _MANUAL | _STAB | M.MAV_MODE_FLAG_GUIDED_ENABLED
    ),
    Mode("AUTO.LOITER", custom_mode(MAIN_AUTO, SUB_LOITER), "hold", _AUTO),
    Mode("AUTO.LAND", custom_mode(MAIN_AUTO, SUB_LAND), "land", _AUTO),
    Mode("AUTO.RTL", custom_mode(MAIN_AUTO, SUB_RTL), "land", _AUTO),
    Mode("OFFBOARD", custom_mode(MAIN_OFFBOARD), "offboard", _AUTO),
)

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

PARAMS = (
    ParamSpec("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "offboard setpoint loss timeout, s"),
    ParamSpec("COM_OBL_RC_ACT", 0.0, 0.0, 7.0, "offboard loss: 0 pos 1 alt 2 man 3 rtl 4 land ..."),
    ParamSpec("MPC_THR_HOVER", math.nan, 0.1, 0.8, "hover thrust, 0..1 (airframe)"),
    ParamSpec("MPC_LAND_SPEED", 0.7, 0.1, 3.0, "descent speed in AUTO.LAND, m/s"),
    ParamSpec("EKF2_EV_CTRL", 15.0, 0.0, 15.0, "vision aiding bits: 0 hpos 1 vpos 2 vel 3 yaw"),
    ParamSpec("EKF2_EV_DELAY", 0.0, 0.0, 300.0, "vision measurement delay, ms"),
    *SIM_PARAMS,
)


def do_set_mode_custom_mode(p: tuple[float, ...]) -> float:
    """PX4's DO_SET_MODE: param2 is the main mode, param3 the sub mode."""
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


PX4 = Personality(
    name="px4",
    autopilot=M.MAV_AUTOPILOT_PX4,
    firmware_version=(1, 15, 0),
    modes=MODES,
    initial_mode="MANUAL",
    params=PARAMS,
    hover_param="MPC_THR_HOVER",
    land_speed_param="MPC_LAND_SPEED",
    land_speed_to_m_s=1.0,
    setpoint_timeout_param="COM_OF_LOSS_T",
    loss_action=loss_action,
    position_fault=position_fault,
    offboard_prestream=PreStream(min_rate_hz=2.0, min_s=1.0),
    do_set_mode_custom_mode=do_set_mode_custom_mode,
)
