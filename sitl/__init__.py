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
  (generic: MAV_AUTOPILOT_GENERIC), base_mode CUSTOM_MODE_ENABLED | SAFETY_ARMED
  when armed, custom_mode = the mode number, system_status STANDBY / ACTIVE /
  CRITICAL (in a failsafe).
  SYS_STATUS 1 Hz — errors_comm = refused packets, errors_count1..4 = malformed,
  bad CRC, unknown message, out of range / not finite; drop_rate_comm (0.01 %).
  ATTITUDE 100 Hz (roll pitch yaw rad, P Q R rad/s body FRD) — the tick.
  VISION_POSITION_ESTIMATE 50 Hz (NED x y z m, roll pitch yaw rad),
  VISION_SPEED_ESTIMATE 50 Hz (NED velocity m/s), ODOMETRY 50 Hz
  (frame_id MAV_FRAME_LOCAL_NED, child_frame_id MAV_FRAME_BODY_FRD: position
  NED, q w-first, velocity body FRD, rates), LOCAL_POSITION_NED 10 Hz (NED
  position and velocity), HIGHRES_IMU 50 Hz (specific force FRD m/s², gyro).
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
HOLD).  OFFBOARD flies the setpoints.  HOLD: level, zero yaw rate, altitude
of entry held (no horizontal hold).  LAND: level, descends at LAND_SPEED_M_S,
disarms on touchdown.  Failsafe: in OFFBOARD, no valid setpoint for
SP_TIMEOUT_S (0.5 s) → HOLD, then after FS_LAND_DELAY_S (3 s) → LAND.
Disarmed, the motors stop and setpoints are ignored.  The ground is Z = 0.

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
