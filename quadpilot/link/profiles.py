"""What differs between flight stacks on the wire: modes, ids, arming and setpoint rules.

A ``VehicleProfile`` is data, not code: the link and the loop read it to
enter the mode that flies companion setpoints, to arm in the right order, to
pre-stream setpoints where the stack demands it, to land, to map our thrust
onto the vehicle's and to command yaw the way the stack reads it.

Thrust.  Our gain files command the *model's* normalized thrust: the trim
thrust ``trim_u[3]`` is the model's hover.  A real vehicle hovers at its own
normalized thrust, the parameter ``hover_param`` (ArduPilot MOT_THST_HOVER,
PX4 MPC_THR_HOVER).  Both are taken as proportional to rotor force (ArduPilot
linearizes with MOT_THST_EXPO, PX4 with THR_MDL_FAC), so the profile scales:
``thrust_vehicle = thrust_ours · hover_vehicle / hover_model``, clipped to
[0, 1] — our hover maps exactly onto theirs (``thrust_scale``).

Yaw.  ``yaw_from_quaternion`` (ArduPilot, type_mask 7): the vehicle ignores
body_yaw_rate and tracks the quaternion's yaw, so the servo's yaw-rate command
becomes a yaw target ahead of the heading (``link.adapter``).  Otherwise (PX4, the
built-in SITL) body_yaw_rate is sent as is (type_mask 3).

Vision.  The stacks fuse the vision position themselves; the SITL sends it as
the vision system would.  On a real vehicle the vision system talks to the
flight controller directly, or ``quadpilot fly --forward-vision`` relays each
VISION_POSITION_ESTIMATE it receives from ``--vision-id`` to the flight
controller (see the README, "Flying a real vehicle").
"""

from __future__ import annotations

import dataclasses

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_AUTOPILOT_GENERIC, MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4 = 0, 3, 12


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's custom_mode union: main mode in bits 16-23, sub mode in bits 24-31."""
    return (main << 16) | (sub << 24)


@dataclasses.dataclass(frozen=True)
class VehicleProfile:
    name: str
    autopilot: int | None  # MAV_AUTOPILOT_* the heartbeat must show (None: any)
    setpoint_mode: tuple[float, float, float]  # DO_SET_MODE param1..3 of the setpoint mode
    setpoint_custom_mode: int  # HEARTBEAT.custom_mode while in it
    mode_names: tuple[tuple[int, str], ...]  # custom_mode -> name, for people
    land_mode: tuple[float, float, float] | None  # DO_SET_MODE of landing; None: NAV_LAND
    arm_before_mode: bool  # arm, then enter the setpoint mode (else mode, then arm)
    prestream_s: float  # setpoints streamed before asking for the mode (0: none)
    needs_origin: bool  # SET_GPS_GLOBAL_ORIGIN, then wait for LOCAL_POSITION_NED
    disarms_on_touchdown: bool  # the vehicle disarms by itself after landing
    interfaces: tuple[str, ...]  # setpoint interfaces the vehicle accepts
    hover_param: str | None  # the vehicle's normalized hover thrust (None: the model's)
    timeout_param: str  # setpoint-loss timeout before the vehicle's failsafe
    timeout_default_s: float
    yaw_from_quaternion: bool  # yaw rate ignored: type_mask 7, yaw in the quaternion
    yaw_gain_param: str | None = None  # the controller's yaw angle P gain (1/s)
    unused_streams: tuple[str, ...] = ()  # messages to switch off (saves lockstep time)
    liftoff_delay_s: float = 0.0  # after arming on the ground, no thrust until then
    attitude_rate_hz: float = 0.0  # ATTITUDE asked at least this fast (0: the loop's rate)

    def supports(self, interface: str) -> bool:
        return interface in self.interfaces

    def mode_name(self, custom_mode: int) -> str:
        return dict(self.mode_names).get(custom_mode, f"custom mode {custom_mode}")


def thrust_scale(vehicle_hover: float | None, model_hover: float) -> float:
    """Factor from our normalized thrust to the vehicle's: our hover -> its hover."""
    return 1.0 if vehicle_hover is None else vehicle_hover / model_hover


SITL = VehicleProfile(
    name="sitl",
    autopilot=MAV_AUTOPILOT_GENERIC,  # the built-in SITL's generic personality
    setpoint_mode=(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 1, 0),  # custom mode 1 = OFFBOARD
    setpoint_custom_mode=1,
    mode_names=((1, "OFFBOARD"), (2, "HOLD"), (3, "LAND")),
    land_mode=None,
    arm_before_mode=True,
    prestream_s=0.0,
    needs_origin=False,
    disarms_on_touchdown=True,
    interfaces=("direct", "attitude"),
    hover_param=None,
    timeout_param="SP_TIMEOUT_S",
    timeout_default_s=0.5,
    yaw_from_quaternion=False,
    unused_streams=("HIGHRES_IMU", "VISION_SPEED_ESTIMATE"),
)

_COPTER_GUIDED, _COPTER_LAND = 4, 9
ARDUPILOT = VehicleProfile(
    name="ardupilot",
    autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA,
    # GUIDED (4): takes SET_ATTITUDE_TARGET and keeps the EKF position for LAND/RTL.
    setpoint_mode=(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, _COPTER_GUIDED, 0),
    setpoint_custom_mode=_COPTER_GUIDED,
    mode_names=(
        (0, "STABILIZE"),
        (2, "ALT_HOLD"),
        (4, "GUIDED"),
        (5, "LOITER"),
        (6, "RTL"),
        (9, "LAND"),
        (20, "GUIDED_NOGPS"),
    ),  # fmt: skip
    land_mode=(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, _COPTER_LAND, 0),
    arm_before_mode=False,  # GUIDED first: arming there checks the position estimate
    prestream_s=0.0,
    needs_origin=True,
    disarms_on_touchdown=True,
    interfaces=("attitude",),
    hover_param="MOT_THST_HOVER",
    timeout_param="GUID_TIMEOUT",
    timeout_default_s=3.0,
    yaw_from_quaternion=True,
    yaw_gain_param="ATC_ANG_YAW_P",
    unused_streams=("HIGHRES_IMU", "VISION_SPEED_ESTIMATE"),
    # Measured: MOT_SPOOL_TIME 0.5 s, then the land detector holds it ≈ 2.5 s more.
    liftoff_delay_s=3.0,
)

_PX4_OFFBOARD, _PX4_AUTO, _PX4_LAND = 6, 4, 6
PX4 = VehicleProfile(
    name="px4",
    autopilot=MAV_AUTOPILOT_PX4,
    setpoint_mode=(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, _PX4_OFFBOARD, 0),
    setpoint_custom_mode=px4_custom_mode(_PX4_OFFBOARD),
    mode_names=tuple(
        (px4_custom_mode(*mode), name)
        for mode, name in (
            ((1,), "MANUAL"),
            ((2,), "ALTCTL"),
            ((3,), "POSCTL"),
            ((4, 3), "AUTO.LOITER"),
            ((4, 5), "AUTO.RTL"),
            ((4, 6), "AUTO.LAND"),
            ((6,), "OFFBOARD"),
        )
    ),  # fmt: skip
    land_mode=(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, _PX4_AUTO, _PX4_LAND),
    arm_before_mode=False,  # pre-stream, OFFBOARD, arm there (Hold refuses without a position)
    prestream_s=1.5,  # PX4 enters OFFBOARD only on a live setpoint stream (> 1 s here)
    needs_origin=False,
    disarms_on_touchdown=True,
    interfaces=("attitude",),
    hover_param="MPC_THR_HOVER",
    timeout_param="COM_OF_LOSS_T",
    timeout_default_s=1.0,
    yaw_from_quaternion=False,
    unused_streams=("HIGHRES_IMU", "VISION_SPEED_ESTIMATE"),
    # Its ATTITUDE leaves on the estimator's 4 ms grid: 8–16 ms apart when 100 Hz is
    # asked (measured), every sample at 250 Hz; the loop ticks once per its own period.
    attitude_rate_hz=250.0,
)

PROFILES: dict[str, VehicleProfile] = {p.name: p for p in (SITL, ARDUPILOT, PX4)}
KNOWN_VEHICLES = tuple(PROFILES)


def profile_for_autopilot(autopilot: int) -> VehicleProfile | None:
    """The profile of a HEARTBEAT's autopilot field (None: a stack we do not know)."""
    return next((p for p in PROFILES.values() if p.autopilot == autopilot), None)
