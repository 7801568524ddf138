"""The built-in SITL: a MAVLink 2 vehicle (flight controller + vision system)
backed by quadpilot's nonlinear model.  Run it with ``quadpilot sitl`` or
``python -m sitl``; this docstring is its wire contract.

Link.  UDP on loopback, default ``udpin:127.0.0.1:14560``: every address that
sends a datagram becomes a client and gets all telemetry (a ground station and
the autopilot at once); a new client is greeted with a HEARTBEAT.  MAVLink 2,
ardupilotmega dialect, vehicle system id 1 (``--sysid``), component 1.
Messages with a target_system other than ours (or 0) are ignored.

Out, in simulated time (rates are parameters, SET_MESSAGE_INTERVAL changes them):
  HEARTBEAT 1 Hz — MAV_TYPE_QUADROTOR, autopilot of the personality
  (generic: MAV_AUTOPILOT_GENERIC), base_mode CUSTOM_MODE_ENABLED | the
  mode's flags | SAFETY_ARMED when armed, custom_mode = the mode number,
  system_status STANDBY / ACTIVE / CRITICAL (in a failsafe).
  SYS_STATUS 1 Hz — errors_comm = refused packets, errors_count1..4 = malformed,
  bad CRC, unknown message, out of range / not finite; drop_rate_comm (0.01 %).
  ATTITUDE 100 Hz (roll pitch yaw rad, P Q R rad/s body FRD) — the tick.
  VISION_POSITION_ESTIMATE 50 Hz (NED x y z m, roll pitch yaw rad),
  VISION_SPEED_ESTIMATE 50 Hz (NED velocity m/s), ODOMETRY 50 Hz
  (frame_id MAV_FRAME_LOCAL_NED, child_frame_id MAV_FRAME_BODY_FRD: position
  NED, q w-first, velocity body FRD, rates), LOCAL_POSITION_NED 10 Hz (NED
  position and velocity; only while the personality's flight controller has
  a position estimate), HIGHRES_IMU 50 Hz (specific force FRD m/s², gyro).
  DEBUG_FLOAT_ARRAY "TRUTH" at the ATTITUDE rate, just before it: the model's
  true X Y Z u v w φ θ ψ P Q R, for metrics only (sitl/truth.py).
  Timestamps (time_boot_ms, usec, time_usec) are simulated time since start.
  Vision messages may be delayed (VIS_LATENCY_MS) and dropped (VIS_DROP_PCT);
  all sensor values may carry Gaussian noise (NOISE_*; ``--noise paper``).
  STATUSTEXT on arming, mode changes, failsafes, refused commands and (at most
  once per simulated second) a summary of refused packets.

In:
  COMMAND_LONG / COMMAND_INT, each answered by COMMAND_ACK: ARM_DISARM (400;
  disarm in flight only with param2 = 21196), DO_SET_MODE (176; param1 must
  have CUSTOM_MODE_ENABLED, param2 = custom mode), NAV_LAND (21),
  SET_MESSAGE_INTERVAL (511; param2 µs, -1 off, 0 default), REQUEST_MESSAGE
  (512; AUTOPILOT_VERSION, HEARTBEAT, SYS_STATUS or any sensor stream, sent
  after the ACK), REQUEST_AUTOPILOT_CAPABILITIES (520).  Anything else:
  MAV_RESULT_UNSUPPORTED; understood but refused: MAV_RESULT_DENIED.
  SET_MODE (answered by COMMAND_ACK with command = 11, as ArduPilot does).
  PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET: the personality's
  parameters (sitl/personality.py), all REAL32; a refused PARAM_SET is
  answered with the unchanged value and a STATUSTEXT.
  TIMESYNC with tc1 = 0: answered with tc1 = simulated time in ns, ts1 echoed.
  SET_GPS_GLOBAL_ORIGIN: the first one sets the EKF origin (STATUSTEXT
  "origin set"); each is answered by GPS_GLOBAL_ORIGIN.
  Setpoints (sitl/setpoints.py has the exact rules):
    SET_ACTUATOR_CONTROL_TARGET, group 0 — the *direct* interface:
    controls[0..3] = pitch, roll, yaw, collective in units of 1000 RPM of
    motor-speed change around hover (rad/s = c · 1000 · 2π/60), |c| ≤ 5.
    SET_ATTITUDE_TARGET — the *attitude* interface: quaternion (|q| within
    1e-3 of 1) and thrust 0..1; yaw rate from body_yaw_rate, or, when the
    yaw-rate-ignore bit (4) is set, the quaternion's yaw tracked by a P loop
    with the airframe's angle gain; ATTITUDE_IGNORE (128) with all three body
    rates given selects the *rates* interface.  Flown through the airframe's
    emulated attitude loop.  Setpoints are flown only armed in OFFBOARD.

Modes (generic personality: custom_mode 1 OFFBOARD, 2 HOLD, 3 LAND; starts in
HOLD; the other personalities map theirs onto these behaviours, below).
OFFBOARD flies the setpoints.  HOLD: level, zero yaw rate, altitude
of entry held (no horizontal hold).  LAND: level, descends at LAND_SPEED_M_S,
disarms on touchdown.  Failsafe: in OFFBOARD, no valid setpoint for
SP_TIMEOUT_S (0.5 s) → HOLD, then after FS_LAND_DELAY_S (3 s) → LAND.
Disarmed, the motors stop and setpoints are ignored.  The ground is Z = 0.

Personalities (``--personality``; sitl/personality.py, sitl/personalities/).
Every personality also has the simulator parameters SR_*, NOISE_*, VIS_*,
WIND_* and LOCKSTEP_WAIT_S.  Refusals are COMMAND_ACK DENIED plus a
STATUSTEXT of at most 50 characters naming the fix; the position estimate's
state is a STATUSTEXT whenever it changes ("position estimate ok" or why not).

  generic — the modes above; parameters SP_TIMEOUT_S, FS_LAND_DELAY_S,
  LAND_SPEED_M_S, HOVER_THRUST; thrust normalized; always has a position.

  ardupilot — MAV_AUTOPILOT_ARDUPILOTMEGA, firmware 4.7.0, ArduCopter custom
  modes STABILIZE 0, ALT_HOLD 2, LOITER 5 (hold behaviour: no RC), GUIDED 4 and
  GUIDED_NOGPS 20 (fly setpoints), LAND 9, RTL 6 (lands where it is); starts
  in STABILIZE.  DO_SET_MODE param2 / SET_MODE custom_mode = the number.
  Parameters (defaults): GUID_OPTIONS 0, GUID_TIMEOUT 3 s (0.1–5),
  MOT_THST_HOVER (airframe hover), WPNAV_SPEED_UP 250 / WPNAV_SPEED_DN 150 cm/s,
  LAND_SPEED 50 cm/s, VISO_TYPE 0, VISO_DELAY_MS 10, EK3_SRC1_POSXY 3,
  EK3_SRC1_POSZ 1, EK3_SRC1_VELXY 3, EK3_SRC1_VELZ 3, EK3_SRC1_YAW 1,
  GPS1_TYPE 1.  Setpoints: SET_ATTITUDE_TARGET with type_mask 7 (yaw from the
  unit quaternion) or 0 (body_yaw_rate as yaw rate); THROTTLE_IGNORE or only
  some rate bits, or SET_ACTUATOR_CONTROL_TARGET, fall back to level at the
  current yaw, climb rate 0 (STATUSTEXT "not flown: ...").  Thrust is a climb
  rate unless GUID_OPTIONS bit 3 (8): 0.5 → 0, (t − 0.5)·2·WPNAV_SPEED_UP above,
  (t − 0.5)·2·WPNAV_SPEED_DN below, flown on an altitude reference moving at
  that rate (no steady climb-rate error); with bit 3, normalized thrust.
  GUID_TIMEOUT without a setpoint: level at the current yaw, climb rate 0,
  still in the guided mode (STATUSTEXT "GUID_TIMEOUT ..."); the next setpoint
  resumes.  Position: no GPS in the SITL; a position estimate needs
  EK3_SRC1_POSXY 6, VISO_TYPE ≥ 1, EK3_SRC1_POSZ 1 or 6, EK3_SRC1_VELXY/VELZ 0
  or 6, and an origin (SET_GPS_GLOBAL_ORIGIN).  Arming in, or switching armed
  to, GUIDED, LOITER or RTL needs it (disarmed mode changes are not checked;
  GUIDED_NOGPS never needs it).  The SITL's vision telemetry stands for the
  external-nav data (no forwarding needed).

  px4 — MAV_AUTOPILOT_PX4, firmware 1.15.0, custom_mode = main << 16 |
  sub << 24: MANUAL 1, ALTCTL 2, POSCTL 3, AUTO.LOITER 4/3 (hold behaviour),
  AUTO.RTL 4/5 and AUTO.LAND 4/6 (land), OFFBOARD 6; starts in MANUAL.
  DO_SET_MODE: param2 main mode, param3 sub mode; SET_MODE: the whole
  custom_mode.  Parameters: COM_OF_LOSS_T 1 s, COM_OBL_RC_ACT 0, MPC_THR_HOVER
  (airframe hover), MPC_LAND_SPEED 0.7 m/s, EKF2_EV_CTRL 15, EKF2_EV_DELAY 0.
  OFFBOARD entry, and arming in OFFBOARD, are DENIED unless valid setpoints
  (any SET_ATTITUDE_TARGET / SET_ACTUATOR_CONTROL_TARGET, armed or not, any
  mode) arrived with gaps ≤ 0.5 s for more than 1 s up to the request.  In
  OFFBOARD, COM_OF_LOSS_T without a setpoint → COM_OBL_RC_ACT: 0 POSCTL,
  1 ALTCTL, 2 MANUAL, 5 AUTO.LOITER (hold), 3 AUTO.RTL, 4 AUTO.LAND (land,
  disarm on touchdown), 6 terminate / 7 disarm (motors off, MANUAL).  Thrust
  normalized.  Position (LOCAL_POSITION_NED) needs EKF2_EV_CTRL bit 0.

Clocks (``--clock``): realtime; lockstep — the SITL stops after every tick
(an ATTITUDE, sent last among the tick's messages) until it receives an
*answer*, a valid SET_ATTITUDE_TARGET or SET_ACTUATOR_CONTROL_TARGET; the
clock starts with the first answer (arm and set the mode first, then send a
setpoint, then answer each ATTITUDE once), afterwards each wait is bounded by
LOCKSTEP_WAIT_S wall seconds; fast — never waits.  Details: sitl/server.py.

Bad input — undecodable bytes, wrong CRC, unknown message ids, out-of-range or
non-finite fields — is dropped, counted (SYS_STATUS), logged in one line and
summarized by STATUSTEXT; it never changes the vehicle.
"""
