"""ArduPilot Copter as a companion computer sees it (facts: shared/reference/autopilot-facts.md).

Identity MAV_AUTOPILOT_ARDUPILOTMEGA, ArduCopter custom-mode numbers, its
parameter names and defaults, and four rules:

* thrust: SET_ATTITUDE_TARGET thrust is a climb rate unless GUID_OPTIONS bit 3
  (value 8) is set — 0.5 holds the climb rate at 0, (t - 0.5) * 2 * WPNAV_SPEED_UP
  above, (t - 0.5) * 2 * WPNAV_SPEED_DN below (cm/s), as ArduCopter's
  GCS_MAVLink handler converts it;
* accepted setpoint forms: a THROTTLE_IGNORE bit or only some of the three
  body-rate bits set falls back to guided's default (the SITL: level, climb
  rate 0); SET_ACTUATOR_CONTROL_TARGET is no guided setpoint either;
* setpoint loss: after GUID_TIMEOUT the vehicle stays in its guided mode,
  levels at the current yaw and holds climb rate 0 — no mode change;
* position: the SITL has no GPS, so the EKF has a position only with
  external navigation configured (VISO_TYPE != 0, EK3_SRC1_POSXY 6,
  EK3_SRC1_POSZ 1 or 6, EK3_SRC1_VELXY/VELZ 0 or 6, GPS not required) and an
  origin set by SET_GPS_GLOBAL_ORIGIN.  The SITL's own vision telemetry
  stands for the external-nav data the EKF fuses.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from sitl.personality import SIM_PARAMS, LossAction, Mode, ParamSpec, Personality
from sitl.setpoints import IGNORE_PITCH_RATE, IGNORE_ROLL_RATE, IGNORE_THRUST, IGNORE_YAW_RATE
from sitl.wire import mavlink as M

GUID_OPTION_THRUST = 8  # GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET thrust is thrust
SOURCE_NONE, SOURCE_BARO, SOURCE_GPS, SOURCE_EXTNAV = 0, 1, 3, 6
_CM = 0.01
_RATE_BITS = IGNORE_ROLL_RATE | IGNORE_PITCH_RATE | IGNORE_YAW_RATE

# ArduCopter reports STABILIZE and MANUAL_INPUT in every mode, GUIDED in the guided ones.
_BASE = M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
_GUIDED = _BASE | M.MAV_MODE_FLAG_GUIDED_ENABLED

MODES = (
    # No RC in the SITL: the pilot modes fly the hold behaviour.
    Mode("STABILIZE", 0, "hold", _BASE),
    Mode("ALT_HOLD", 2, "hold", _BASE),
    Mode("GUIDED", 4, "offboard", _GUIDED, needs_position=True),
    Mode("LOITER", 5, "hold", _GUIDED, needs_position=True),
    Mode("LAND", 9, "land", _BASE),
    Mode("RTL", 6, "land", _GUIDED, needs_position=True),  # lands where it is
    Mode("GUIDED_NOGPS", 20, "offboard", _BASE),
)

PARAMS = (
    ParamSpec(
        "GUID_OPTIONS", 0.0, 0.0, 255.0, "guided options bitmask; bit 3 (8): thrust as thrust"
    ),
    ParamSpec("GUID_TIMEOUT", 3.0, 0.1, 5.0, "guided: no target this long -> level, climb 0, s"),
    ParamSpec("MOT_THST_HOVER", math.nan, 0.125, 0.6875, "hover thrust, 0..1 (airframe)"),
    ParamSpec("WPNAV_SPEED_UP", 250.0, 10.0, 1000.0, "climb rate at thrust 1, cm/s"),
    ParamSpec("WPNAV_SPEED_DN", 150.0, 10.0, 500.0, "descent rate at thrust 0, cm/s"),
    ParamSpec("LAND_SPEED", 50.0, 30.0, 200.0, "final descent speed in LAND, cm/s"),
    ParamSpec("VISO_TYPE", 0.0, 0.0, 3.0, "visual odometry: 0 none, 1 MAVLink"),
    ParamSpec("VISO_DELAY_MS", 10.0, 0.0, 250.0, "visual odometry delay, ms"),
    ParamSpec("EK3_SRC1_POSXY", 3.0, 0.0, 6.0, "horizontal position: 0 none, 3 GPS, 6 ExtNav"),
    ParamSpec("EK3_SRC1_POSZ", 1.0, 0.0, 6.0, "vertical position: 1 baro, 3 GPS, 6 ExtNav"),
    ParamSpec("EK3_SRC1_VELXY", 3.0, 0.0, 7.0, "horizontal velocity: 0 none, 3 GPS, 6 ExtNav"),
    ParamSpec("EK3_SRC1_VELZ", 3.0, 0.0, 7.0, "vertical velocity: 0 none, 3 GPS, 6 ExtNav"),
    ParamSpec("EK3_SRC1_YAW", 1.0, 0.0, 8.0, "yaw: 1 compass, 6 ExtNav"),
    ParamSpec("GPS1_TYPE", 1.0, 0.0, 26.0, "first GPS: 0 none, 1 auto"),
    *SIM_PARAMS,
)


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


ARDUPILOT = Personality(
    name="ardupilot",
    autopilot=M.MAV_AUTOPILOT_ARDUPILOTMEGA,
    firmware_version=(4, 7, 0),
    modes=MODES,
    initial_mode="STABILIZE",
    params=PARAMS,
    hover_param="MOT_THST_HOVER",
    land_speed_param="LAND_SPEED",
    land_speed_to_m_s=_CM,
    setpoint_timeout_param="GUID_TIMEOUT",
    loss_action=lambda params: LossAction(None),
    climb_rate_m_s=climb_rate_m_s,
    setpoint_fault=setpoint_fault,
    position_fault=position_fault,
)
