"""The built-in SITL: a MAVLink 2 vehicle (flight controller + vision system)
backed by quadpilot's nonlinear model.  Run it with ``quadpilot sitl`` or
``python -m sitl``; this docstring is its wire contract.

Links (sitl/transport.py).  Loopback only; ``--connect`` takes ``udpin:`` /
``udp:`` (listen), ``udpout:`` (send to a listener from the start), ``tcpin:``
/ ``tcp:`` (TCP server), repeatable.  Without it each personality opens its
stack's SITL links: generic ``udpin:127.0.0.1:14560``; ardupilot TCP 5760;
px4 UDP 14580 -> 14540 (onboard API) and 18570 -> 14550 (ground station).
Every UDP sender, TCP connection and udpout peer is a client with its own
sequence numbers per component (gapless); telemetry goes to all, COMMAND_ACK,
PARAM_VALUE of a read or a list, and TIMESYNC answers to the asker only.  A
UDP client silent for 10 wall seconds is dropped; a new one is greeted with a
HEARTBEAT.  MAVLink 2, ardupilotmega dialect, vehicle system id ``--sysid``,
flight controller component 1; the vision system is component 197
(MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY) in the px4 and ardupilot
personalities, the flight controller itself in generic.  Messages for another
target_system are ignored.  Once listening it logs one "listening on" line per
link and writes ``--ready-file`` (JSON: personality, address, links).

Streams (sitl/streams.py; rates are SR_*_HZ parameters, defaults per
personality; SET_MESSAGE_INTERVAL and REQUEST_DATA_STREAM set them).  The
flight controller: HEARTBEAT, SYS_STATUS (sensor bits as MAVLink defines
them: vision healthy while it has a position, PREARM_CHECK healthy when
arming would pass; a simulated 4S battery; errors_comm = bad packets,
errors_count1..4 = malformed, bad CRC, unknown message, out of range / not
finite), EXTENDED_SYS_STATE (landed state), BATTERY_STATUS, SYSTEM_TIME,
TIMESYNC (its own requests), GPS_GLOBAL_ORIGIN, HOME_POSITION (once home is
set, at arming with an origin), GLOBAL_POSITION_INT (position + origin),
LOCAL_POSITION_NED (only with a position estimate), the FC's ODOMETRY (PX4:
child frame LOCAL_NED), VFR_HUD, ALTITUDE, HIGHRES_IMU (specific force FRD),
ATTITUDE_QUATERNION, ATTITUDE (roll pitch yaw rad, P Q R rad/s body FRD) —
the tick — and, px4 only, LINK_NODE_STATUS (id 8) and CURRENT_EVENT_SEQUENCE
(id 411), outside the dialect.  The vision system: its HEARTBEAT,
VISION_POSITION_ESTIMATE (NED x y z m, roll pitch yaw rad),
VISION_SPEED_ESTIMATE (NED m/s), ODOMETRY (frame_id LOCAL_NED, ardupilot
LOCAL_FRD; child BODY_FRD: position NED, q w-first, velocity body FRD, rates)
at 50 Hz, delayed by VIS_LATENCY_MS and dropped by VIS_DROP_PCT.  Timestamps
count simulated time since the last boot.  All sensor values may carry
Gaussian noise (NOISE_*; ``--noise paper``).  DEBUG_FLOAT_ARRAY "TRUTH" at
the ATTITUDE rate, just before it, from the flight controller: the model's
true X Y Z u v w φ θ ψ P Q R, for metrics only (sitl/truth.py).  In real time px4 sends
ATTITUDE on its estimator's 4 ms grid (8 / 12 / 16 ms at 100 Hz); lockstep
and fast ticks are exact.

In: COMMAND_LONG / COMMAND_INT, each answered by COMMAND_ACK (target ids of
the sender): ARM_DISARM (400), DO_SET_MODE (176), NAV_LAND (21),
SET_MESSAGE_INTERVAL (511; param2 µs, -1 off, 0 default), REQUEST_MESSAGE
(512; the message follows its ACK), REQUEST_AUTOPILOT_CAPABILITIES (520),
PREFLIGHT_REBOOT_SHUTDOWN (246; param1 1, disarmed: the flight controller
reboots, silent for 1 s, its clock, mode, origin, home, stream rates and
reboot-only parameters start again).  NaN in a parameter a command does not
use, or uses with a default, means "unset" (MAVLink; MAVSDK sends them).
Anything else: MAV_RESULT_UNSUPPORTED.  SET_MODE; PARAM_REQUEST_LIST /
PARAM_REQUEST_READ / PARAM_SET in the personality's encoding (sitl/params.py:
generic REAL32, ArduPilot C-cast with AP_Param types, PX4 INT32 byte-wise;
AUTOPILOT_VERSION says which); a set outside the range is answered with the
unchanged value and a STATUSTEXT, a refused request, not a bad packet.
TIMESYNC with tc1 = 0: answered with tc1 = simulated ns since boot, ts1 echoed.
SET_GPS_GLOBAL_ORIGIN: the first sets the EKF origin.  MANUAL_CONTROL: a
manual-control source (PX4's modes that need one).  Setpoints
(sitl/setpoints.py has the exact rules): SET_ACTUATOR_CONTROL_TARGET group 0
— the *direct* interface, controls[0..3] = pitch, roll, yaw, collective in
units of 1000 RPM around hover, |c| ≤ 5; SET_ATTITUDE_TARGET — the *attitude*
interface (quaternion within 1e-3 of unit, thrust 0..1) or, with
ATTITUDE_IGNORE and all body rates, the *rates* interface.  Setpoints are
flown only armed in an offboard mode.

Which answer each personality gives — results, STATUSTEXTs, arming and mode
rules, timing — is in its module, with the source of each rule:

  generic (sitl/personalities/generic.py) — MAV_AUTOPILOT_GENERIC, custom_mode
  1 OFFBOARD, 2 HOLD, 3 LAND, starting in HOLD; refusals DENIED with a
  STATUSTEXT naming the fix; always a position; every stream as configured.

  ardupilot (sitl/personalities/ardupilot.py) — ArduCopter 4.7.0-dev as
  measured: STABILIZE 0, ALT_HOLD 2, GUIDED 4, LOITER 5, RTL 6, LAND 9,
  GUIDED_NOGPS 20; streams only what is asked; refusals FAILED (arming,
  modes) or DENIED with "No ap_message for mavlink id (N)" (stream requests).

  px4 (sitl/personalities/px4.py) — PX4 v1.16.2 as measured: custom_mode =
  main << 16 | sub << 24, booting in AUTO.LOITER; refusals
  TEMPORARILY_REJECTED (arming, modes), FAILED (stream requests), DENIED
  (REQUEST_MESSAGE without a new sample); DO_SET_MODE acknowledged twice.

Modes name behaviours the supervisor flies (sitl/vehicle.py): OFFBOARD-like
modes fly the setpoints; hold modes level and hold the altitude of entry (no
horizontal hold, no RC); land modes descend at the land speed and disarm on
the ground after the stack's delay.  Setpoint loss in an offboard mode: the
personality's loss action after its timeout parameter.  Disarmed, the motors
stop and setpoints are ignored.  The ground is Z = 0.

Clocks (``--clock``): realtime; lockstep — the SITL stops after every tick
(an ATTITUDE, sent last among the tick's messages) until it receives an
*answer*, a valid SET_ATTITUDE_TARGET or SET_ACTUATOR_CONTROL_TARGET; the
clock starts with the first answer, afterwards each wait is bounded by
LOCKSTEP_WAIT_S wall seconds; without an ATTITUDE stream (ardupilot until
asked) the clock is held; fast — never waits.  Details: sitl/server.py.

Bad input — undecodable bytes, wrong CRC, unknown message ids, out-of-range or
non-finite fields — is dropped, counted (SYS_STATUS), logged in one line and
summarized by STATUSTEXT; it never changes the vehicle.

Who may command (sitl/authority.py; the SITL's own rule, the real stacks have
none).  The first system to arm or disarm, change mode, land, take off,
reboot or send a setpoint or MANUAL_CONTROL controls the vehicle; after that,
changes (those, every other non-read-only command, PARAM_SET of a vehicle
parameter, SET_GPS_GLOBAL_ORIGIN, SETUP_SIGNING, stream rates) are taken only
from it and from ``--allow-sysid`` systems: from anyone else a command is
answered DENIED, anything else dropped, and counted.  Reading (parameters,
REQUEST_MESSAGE, capabilities), TIMESYNC and PARAM_SET of a simulation
parameter (NOISE_*, WIND_*, VIS_*, LOCKSTEP_WAIT_S) stay open to every system;
a controller silent for 10 wall seconds loses control.

Signing (sitl/signing.py).  With ``--signing-key FILE`` every packet out is
MAVLink 2 signed and every packet in must be signed with that key (only
RADIO_STATUS and RADIO may come unsigned, as in ArduPilot); refusals are
counted as unsigned or bad signature.  SETUP_SIGNING sets a new key (all
zero: signing off) on every link at once.  The key is never logged.  The
summary line at exit counts packets in, bad packets and refusals by reason.
"""
