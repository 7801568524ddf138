"""PX4 v1.16 parameters the px4 personality has: names, defaults, types (INT32 or FLOAT).

Defaults from PX4's parameter definitions (src/modules/commander/commander_params.c,
src/modules/ekf2/params_*.yaml, src/modules/mc_pos_control/multicopter_*_params.c,
src/modules/mc_att_control/mc_att_control_params.c,
src/modules/mc_rate_control/mc_rate_control_params.c, src/modules/mavlink/mavlink_params.c),
except where the measured table (shared/reference/real-stacks-on-the-wire.md)
says what the SIH SITL reported: EKF2_EV_CTRL 0 and MPC_THR_HOVER 0.5.
PX4 itself does not enforce min/max on a PARAM_SET; the SITL refuses values
outside them (answered with the unchanged value) so that no value can break
the simulation.
"""

from __future__ import annotations

from sitl.params import INT32, REAL32, ParamSpec

_BIG = 1e9

# name, default, min, max, type, doc[, reboot]
_TABLE = (
    ("COM_OF_LOSS_T", 1.0, 0.0, 60.0, REAL32, "offboard setpoint loss timeout, s"),
    ("COM_OBL_RC_ACT", 0, 0, 7, INT32, "offboard loss: 0 pos 1 alt 2 man 3 rtl 4 land 5 hold ..."),
    ("COM_DISARM_LAND", 2.0, -1.0, 20.0, REAL32, "auto-disarm this long after landing, s (-1 off)"),
    ("COM_DISARM_PRFLT", 10.0, -1.0, 20.0, REAL32, "auto-disarm if no take-off within, s"),
    ("COM_SPOOLUP_TIME", 1.0, 0.0, 5.0, REAL32, "enforced delay between arming and thrust, s"),
    ("COM_ARM_WO_GPS", 1, 0, 2, INT32, "arming without GPS: 0 deny, 1 allow, 2 warn"),
    ("COM_RC_IN_MODE", 3, 0, 4, INT32, "manual control input: 3 RC or joystick, fallback"),
    ("COM_RC_LOSS_T", 0.5, 0.0, 35.0, REAL32, "manual control loss timeout, s"),
    ("COM_RCL_EXCEPT", 0, 0, 31, INT32, "modes exempt from manual control loss"),
    ("COM_FAIL_ACT_T", 5.0, 0.0, 25.0, REAL32, "failsafe action delay, s"),
    ("COM_HOME_EN", 1, 0, 1, INT32, "set home at arming"),
    ("COM_DL_LOSS_T", 10, 5, 300, INT32, "datalink loss timeout, s"),
    ("COM_LOW_BAT_ACT", 0, 0, 3, INT32, "low battery action"),
    ("NAV_DLL_ACT", 0, 0, 6, INT32, "datalink loss action"),
    ("NAV_RCL_ACT", 2, 0, 6, INT32, "manual control loss action"),
    ("MAV_SYS_ID", 1, 1, 250, INT32, "MAVLink system id", True),
    ("MAV_COMP_ID", 1, 1, 250, INT32, "MAVLink component id", True),
    ("MAV_TYPE", 2, 0, 30, INT32, "MAV_TYPE (2 quadrotor)"),
    ("MAV_FWDEXTSP", 1, 0, 1, INT32, "forward external setpoint messages"),
    ("SYS_AUTOSTART", 10040, 0, 9999999, INT32, "airframe (10040 SIH quadrotor x)", True),
    ("CBRK_SUPPLY_CHK", 894281, 0, 894281, INT32, "circuit breaker: power supply check"),
    ("CBRK_USB_CHK", 197848, 0, 197848, INT32, "circuit breaker: USB link check"),
    ("CBRK_IO_SAFETY", 22027, 0, 22027, INT32, "circuit breaker: IO safety"),
    ("EKF2_EN", 1, 0, 1, INT32, "EKF2 enabled", True),
    ("EKF2_EV_CTRL", 0, 0, 15, INT32, "vision aiding bits: 0 hpos 1 vpos 2 vel 3 yaw"),
    ("EKF2_EV_DELAY", 0.0, 0.0, 300.0, REAL32, "vision measurement delay, ms"),
    ("EKF2_EV_NOISE_MD", 0, 0, 1, INT32, "vision noise: 0 from message, 1 from parameters"),
    ("EKF2_EV_QMIN", 0, 0, 100, INT32, "minimum vision quality"),
    ("EKF2_EVP_NOISE", 0.1, 0.01, _BIG, REAL32, "vision position noise, m"),
    ("EKF2_EVV_NOISE", 0.1, 0.01, _BIG, REAL32, "vision velocity noise, m/s"),
    ("EKF2_EVA_NOISE", 0.1, 0.05, _BIG, REAL32, "vision angle noise, rad"),
    ("EKF2_EVP_GATE", 5.0, 1.0, _BIG, REAL32, "vision position innovation gate, SD"),
    ("EKF2_EVV_GATE", 3.0, 1.0, _BIG, REAL32, "vision velocity innovation gate, SD"),
    ("EKF2_EV_POS_X", 0.0, -_BIG, _BIG, REAL32, "vision sensor position X, m (body FRD)"),
    ("EKF2_EV_POS_Y", 0.0, -_BIG, _BIG, REAL32, "vision sensor position Y, m (body FRD)"),
    ("EKF2_EV_POS_Z", 0.0, -_BIG, _BIG, REAL32, "vision sensor position Z, m (body FRD)"),
    ("EKF2_HGT_REF", 1, 0, 3, INT32, "height reference: 0 baro 1 GPS 2 range 3 vision"),
    ("EKF2_BARO_CTRL", 1, 0, 1, INT32, "barometer fusion"),
    ("EKF2_GPS_CTRL", 7, 0, 15, INT32, "GNSS aiding bits (the SITL has no GNSS)"),
    ("EKF2_MAG_TYPE", 0, 0, 6, INT32, "magnetometer fusion type"),
    (
        "MPC_THR_HOVER",
        0.5,
        0.1,
        0.8,
        REAL32,
        "hover thrust, 0..1 (the estimator learns the real one)",
    ),
    ("MPC_USE_HTE", 1, 0, 1, INT32, "hover thrust estimator"),
    ("MPC_THR_MIN", 0.12, 0.05, 0.5, REAL32, "minimum collective thrust in auto modes"),
    ("MPC_THR_MAX", 1.0, 0.0, 1.0, REAL32, "maximum collective thrust"),
    ("MPC_MANTHR_MIN", 0.08, 0.0, 1.0, REAL32, "minimum manual thrust"),
    ("MPC_LAND_SPEED", 0.7, 0.1, 3.0, REAL32, "descent speed in AUTO.LAND, m/s"),
    ("MPC_LAND_ALT1", 10.0, 0.0, 122.0, REAL32, "altitude to start slowing the descent, m"),
    ("MPC_LAND_ALT2", 5.0, 0.0, 122.0, REAL32, "altitude for the final descent speed, m"),
    ("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, REAL32, "maximum climb rate, m/s"),
    ("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, REAL32, "maximum descent rate, m/s"),
    ("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0, REAL32, "maximum horizontal speed, m/s"),
    ("MPC_TILTMAX_AIR", 45.0, 20.0, 89.0, REAL32, "maximum tilt in air, deg"),
    ("MPC_TKO_SPEED", 1.5, 1.0, 5.0, REAL32, "take-off climb rate, m/s"),
    ("MPC_TKO_RAMP_T", 3.0, 0.0, 5.0, REAL32, "take-off ramp time, s"),
    ("MIS_TAKEOFF_ALT", 2.5, 0.0, 80.0, REAL32, "take-off altitude, m"),
    ("MC_ROLL_P", 6.5, 0.0, 12.0, REAL32, "roll angle P gain, 1/s"),
    ("MC_PITCH_P", 6.5, 0.0, 12.0, REAL32, "pitch angle P gain, 1/s"),
    ("MC_YAW_P", 2.8, 0.0, 5.0, REAL32, "yaw angle P gain, 1/s"),
    ("MC_YAW_WEIGHT", 0.4, 0.0, 1.0, REAL32, "yaw weight in the attitude error"),
    ("MC_ROLLRATE_MAX", 220.0, 0.0, 1800.0, REAL32, "maximum roll rate, deg/s"),
    ("MC_PITCHRATE_MAX", 220.0, 0.0, 1800.0, REAL32, "maximum pitch rate, deg/s"),
    ("MC_YAWRATE_MAX", 200.0, 0.0, 1800.0, REAL32, "maximum yaw rate, deg/s"),
    ("MC_ROLLRATE_P", 0.15, 0.01, 0.5, REAL32, "roll rate P gain"),
    ("MC_ROLLRATE_I", 0.2, 0.0, _BIG, REAL32, "roll rate I gain"),
    ("MC_RR_INT_LIM", 0.3, 0.0, _BIG, REAL32, "roll rate integrator limit"),
    ("MC_ROLLRATE_D", 0.003, 0.0, 0.01, REAL32, "roll rate D gain"),
    ("MC_ROLLRATE_FF", 0.0, 0.0, _BIG, REAL32, "roll rate feed-forward"),
    ("MC_ROLLRATE_K", 1.0, 0.01, 5.0, REAL32, "roll rate controller gain"),
    ("MC_PITCHRATE_P", 0.15, 0.01, 0.6, REAL32, "pitch rate P gain"),
    ("MC_PITCHRATE_I", 0.2, 0.0, _BIG, REAL32, "pitch rate I gain"),
    ("MC_PR_INT_LIM", 0.3, 0.0, _BIG, REAL32, "pitch rate integrator limit"),
    ("MC_PITCHRATE_D", 0.003, 0.0, 0.01, REAL32, "pitch rate D gain"),
    ("MC_PITCHRATE_FF", 0.0, 0.0, _BIG, REAL32, "pitch rate feed-forward"),
    ("MC_PITCHRATE_K", 1.0, 0.01, 5.0, REAL32, "pitch rate controller gain"),
    ("MC_YAWRATE_P", 0.2, 0.0, 0.6, REAL32, "yaw rate P gain"),
    ("MC_YAWRATE_I", 0.1, 0.0, _BIG, REAL32, "yaw rate I gain"),
    ("MC_YR_INT_LIM", 0.3, 0.0, _BIG, REAL32, "yaw rate integrator limit"),
    ("MC_YAWRATE_D", 0.0, 0.0, _BIG, REAL32, "yaw rate D gain"),
    ("MC_YAWRATE_FF", 0.0, 0.0, _BIG, REAL32, "yaw rate feed-forward"),
    ("MC_YAWRATE_K", 1.0, 0.01, 5.0, REAL32, "yaw rate controller gain"),
    ("MC_BAT_SCALE_EN", 0, 0, 1, INT32, "battery power level scaler"),
    ("MC_YAW_TQ_CUTOFF", 2.0, 0.0, 10.0, REAL32, "yaw torque setpoint low-pass, Hz"),
    ("MC_AIRMODE", 0, 0, 2, INT32, "air mode"),
)

PX4_PARAMS: tuple[ParamSpec, ...] = tuple(
    ParamSpec(
        row[0],
        float(row[1]),
        float(row[2]),
        float(row[3]),
        row[5],
        type=row[4],
        reboot=len(row) > 6 and row[6],
    )  # fmt: skip
    for row in _TABLE
)
