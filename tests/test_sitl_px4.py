"""The px4 personality behaves like PX4 v1.16.2 on the wire, row by row of the
measured table (shared/reference/real-stacks-on-the-wire.md), over real UDP on
127.0.0.1 with pymavlink.  Each test would fail against the personality at
aa49d5a (which booted in MANUAL, armed anywhere, answered every stream
request, sent REAL32 parameters and vision as the flight controller)."""

import statistics
import struct

import pytest
from pymavlink import mavutil

from quadpilot.model.airframe import load_airframe
from quadpilot.model.frames import quaternion_from_euler
from quadpilot.model.plant import Plant
from quadpilot.model.trim import hover_trim
from sitl.config import SitlConfig
from sitl.personalities import px4
from sitl.testing import fetch_params, fly_lockstep, from_fc, running_sitl, statustexts
from sitl.wire import mavlink as M

HOVER_Z_M = -1.0
FAST_WAIT = {"LOCKSTEP_WAIT_S": 0.001}  # the clock runs on without answers
POSITIONED = {"EKF2_EV_CTRL": 15}  # vision position fused
OFFBOARD = px4.custom_mode(px4.MAIN_OFFBOARD)
LOITER = px4.custom_mode(px4.MAIN_AUTO, px4.SUB_LOITER)
LAND = (px4.MAIN_AUTO, px4.SUB_LAND)
ARMING_DENIED = "Arming denied: Resolve system health failures first"
ORIGIN = (473_977_420, 85_455_940, 488_000)
ATTITUDE_GRID_MS = 4
RT_ATTITUDE_SAMPLES = 150


def _config(start="hover", clock="lockstep", **params):
    z = HOVER_Z_M if start == "hover" else 0.0
    return SitlConfig(connection="udpin:127.0.0.1:0", clock=clock, start=start,
                      personality="px4", start_ned_m=(0.0, 0.0, z), params=params)  # fmt: skip


def _att(thrust=0.36, roll=0.0):
    q = list(quaternion_from_euler(roll, 0.0, 0.0))
    return M.MAVLink_set_attitude_target_message(0, 1, 1, 3, q, 0, 0, 0, thrust)


def _set_mode(client, main, sub=0, seen=None):
    return client.command(M.MAV_CMD_DO_SET_MODE, 1, main, sub, seen=seen)


def _heartbeat(client, where=lambda m: True, timeout_s=5.0):
    client.send(
        M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0)
    )
    return client.wait("HEARTBEAT", timeout_s, where=lambda m: from_fc(m) and where(m))


def _arm_in_offboard(client, seen=None):
    """PX4's order: OFFBOARD (always allowed disarmed), a setpoint, then arm."""
    assert _set_mode(client, px4.MAIN_OFFBOARD).result == M.MAV_RESULT_ACCEPTED
    client.send(_att())
    return client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, seen=seen)


def _int32(value: float) -> int:
    return struct.unpack("<i", struct.pack("<f", value))[0]


def test_identity_boot_mode_and_first_heartbeat():
    with running_sitl(_config(start="ground")) as (_, client):
        first = client.wait("HEARTBEAT", where=from_fc)
        ack = client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        version = client.wait("AUTOPILOT_VERSION")
        fly_lockstep(client, lambda t: _att(thrust=0.0), 0.2)
        later = _heartbeat(client)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert version.flight_sw_version == 0x11002FF  # 1.16.2, official
    assert version.capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert (first.autopilot, first.custom_mode) == (M.MAV_AUTOPILOT_PX4, LOITER)
    assert mavutil.mode_string_v10(first) == "LOITER"
    assert first.system_status == M.MAV_STATE_UNINIT
    assert later.system_status == M.MAV_STATE_STANDBY
    assert later.base_mode == 29  # AUTO.LOITER, disarmed


def test_arming_in_hold_needs_a_global_position_and_says_so_in_two_chunks():
    with running_sitl(_config(start="ground")) as (_, client):
        seen = []
        ack = client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, seen=seen)
        forced = client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196)
        hb = _heartbeat(client)
    assert ack.result == forced.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    chunks = [m for m in seen if m.get_type() == "STATUSTEXT"]
    assert len(chunks) == 2 and chunks[0].id == chunks[1].id != 0
    assert statustexts(seen) == [ARMING_DENIED]
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


def test_arming_in_hold_with_vision_and_an_origin_is_accepted():
    with running_sitl(_config(start="ground", **POSITIONED)) as (_, client):
        client.send(M.MAVLink_set_gps_global_origin_message(1, *ORIGIN, 0))
        fly_lockstep(client, lambda t: _att(thrust=0.0), 0.3)  # vision reaches the FC
        ack = client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == M.MAV_RESULT_ACCEPTED


def test_posctl_needs_a_manual_control_source():
    with running_sitl(_config(start="ground", **POSITIONED)) as (_, client):
        assert _set_mode(client, px4.MAIN_POSCTL).result == M.MAV_RESULT_ACCEPTED  # disarmed
        fly_lockstep(client, lambda t: _att(thrust=0.0), 0.3)
        disarmed = _heartbeat(client)
        refused = client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        client.send(M.MAVLink_manual_control_message(1, 0, 0, 0, 0, 0))  # a joystick
        accepted = client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        hb = _heartbeat(client, lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert refused.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert accepted.result == M.MAV_RESULT_ACCEPTED
    assert (disarmed.base_mode, hb.base_mode) == (81, 209)  # manual input, stabilized


def test_offboard_disarmed_is_always_allowed_and_arming_needs_a_recent_setpoint():
    with running_sitl(_config(**FAST_WAIT)) as (_, client):
        mode = _set_mode(client, px4.MAIN_OFFBOARD)  # no setpoint ever: still accepted
        disarmed = _heartbeat(client)
        no_signal = client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        client.send(_att())  # one setpoint, within COM_OF_LOSS_T
        armed = client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        fly_lockstep(client, lambda t: _att(), 0.3)
        flying = _heartbeat(client)
    assert mode.result == M.MAV_RESULT_ACCEPTED
    assert (disarmed.custom_mode, disarmed.base_mode) == (OFFBOARD, 17)
    assert no_signal.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert armed.result == M.MAV_RESULT_ACCEPTED
    assert (flying.base_mode, flying.system_status) == (145, M.MAV_STATE_ACTIVE)


@pytest.mark.parametrize(
    ("last_setpoint_age_s", "result"),
    [(0.5, M.MAV_RESULT_ACCEPTED), (1.5, M.MAV_RESULT_TEMPORARILY_REJECTED)],
    ids=["within-COM_OF_LOSS_T", "stale"],
)
def test_armed_offboard_entry_needs_one_setpoint_within_com_of_loss_t(last_setpoint_age_s, result):
    """offboardCheck.cpp: one setpoint younger than COM_OF_LOSS_T is enough — no
    pre-stream of a second at 2 Hz (the rule of the personality at aa49d5a)."""
    with running_sitl(_config(**POSITIONED, **FAST_WAIT)) as (_, client):
        client.send(M.MAVLink_manual_control_message(1, 0, 0, 0, 0, 0))
        assert _set_mode(client, px4.MAIN_ALTCTL).result == M.MAV_RESULT_ACCEPTED
        assert client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
        msgs = fly_lockstep(client, lambda t: _att(), 0.01)  # one setpoint at t = 0
        t0_s = msgs[-1].time_boot_ms * 1e-3
        client.wait(
            "ATTITUDE", 10.0, where=lambda m: m.time_boot_ms * 1e-3 >= t0_s + last_setpoint_age_s
        )
        client.send(M.MAVLink_manual_control_message(1, 0, 0, 0, 0, 0))
        ack = _set_mode(client, px4.MAIN_OFFBOARD)
    assert ack.result == result


def test_do_set_mode_is_acknowledged_twice():
    with running_sitl(_config(start="ground")) as (_, client):
        seen = []
        first = _set_mode(client, px4.MAIN_OFFBOARD)
        second = client.wait("COMMAND_ACK", seen=seen)
        client.send(M.MAVLink_set_mode_message(1, 1, 99 << 16))  # a main mode PX4 does not know
        unknown = client.wait("COMMAND_ACK", where=lambda m: m.command != 0)
        hb = _heartbeat(client)
    assert (first.command, first.result) == (second.command, second.result)
    assert second.command == M.MAV_CMD_DO_SET_MODE
    assert unknown.result == M.MAV_RESULT_ACCEPTED and hb.custom_mode == OFFBOARD


def test_after_landing_it_returns_to_the_mode_asked_for_and_the_next_arm_is_refused():
    with running_sitl(_config(**POSITIONED, **FAST_WAIT)) as (_, client):
        assert _arm_in_offboard(client).result == M.MAV_RESULT_ACCEPTED
        fly_lockstep(client, lambda t: _att(), 0.5)
        seen = []
        assert _set_mode(client, *LAND, seen=seen).result == M.MAV_RESULT_ACCEPTED
        client.wait("STATUSTEXT", 30.0, seen=seen, where=lambda m: m.text == "Disarmed by landing")
        hb = _heartbeat(client, lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        again = []
        rearm = client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, seen=again)
    assert hb.custom_mode == OFFBOARD
    assert rearm.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert ARMING_DENIED in statustexts(again)
    # Navigator's gimbal commands to the other components while landing (measured).
    commands = [m.command for m in seen if m.get_type() == "COMMAND_LONG"]
    assert M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE in commands  # 1001
    assert M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW in commands  # 1000


def test_arming_without_take_off_disarms_after_com_disarm_prflt():
    with running_sitl(_config(start="ground", COM_DISARM_PRFLT=1.0, **FAST_WAIT)) as (_, c):
        assert _arm_in_offboard(c).result == M.MAV_RESULT_ACCEPTED
        msgs = fly_lockstep(c, lambda t: _att(thrust=0.0), 2.0)
    assert "Disarmed by auto preflight disarming" in statustexts(msgs)


def test_vision_stream_requests_fail_and_request_message_is_denied_without_a_new_sample():
    with running_sitl(_config(start="ground")) as (_, client):
        interval = {
            mid: client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 20_000).result
            for mid in (M.MAVLINK_MSG_ID_VISION_POSITION_ESTIMATE,
                        M.MAVLINK_MSG_ID_VISION_SPEED_ESTIMATE, M.MAVLINK_MSG_ID_ODOMETRY)
        }  # fmt: skip
        vision = client.command(
            M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_VISION_POSITION_ESTIMATE
        )
        fly_lockstep(client, lambda t: _att(thrust=0.0), 0.2)
        # Lockstep: the clock stopped at the ATTITUDE just sent; no newer sample exists.
        attitude = client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_ATTITUDE)
    assert interval[M.MAVLINK_MSG_ID_VISION_POSITION_ESTIMATE] == M.MAV_RESULT_FAILED
    assert interval[M.MAVLINK_MSG_ID_VISION_SPEED_ESTIMATE] == M.MAV_RESULT_FAILED
    assert interval[M.MAVLINK_MSG_ID_ODOMETRY] == M.MAV_RESULT_ACCEPTED  # the FC's own
    assert vision.result == attitude.result == M.MAV_RESULT_DENIED


def test_request_message_attitude_is_accepted_once_a_new_sample_exists():
    with running_sitl(_config(start="ground", clock="realtime")) as (_, client):
        client.wait("ATTITUDE")
        ack = client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_ATTITUDE)
    assert ack.result == M.MAV_RESULT_ACCEPTED


def test_integer_parameters_are_sent_bytewise_and_need_their_type_to_be_set():
    with running_sitl(_config(start="ground")) as (server, client):
        params = fetch_params(client)
        three = struct.unpack("<f", struct.pack("<i", 3))[0]
        client.send(M.MAVLink_param_set_message(1, 1, b"EKF2_EV_CTRL", three, 6))
        pv = client.wait("PARAM_VALUE", where=lambda m: m.param_id == "EKF2_EV_CTRL")
        # REAL32 for an INT32 parameter: PX4 ignores it, without an answer.
        client.send(M.MAVLink_param_set_message(1, 1, b"EKF2_EV_CTRL", 7.0, 9))
        client.send(M.MAVLink_param_request_read_message(1, 1, b"COM_OBL_RC_ACT", -1))
        seen = []
        client.wait("PARAM_VALUE", seen=seen, where=lambda m: m.param_id == "COM_OBL_RC_ACT")
        stored = server.params["EKF2_EV_CTRL"]
    ev = params["EKF2_EV_CTRL"]
    assert (ev.param_type, _int32(ev.param_value)) == (M.MAV_PARAM_TYPE_INT32, 0)
    assert params["MPC_THR_HOVER"].param_type == M.MAV_PARAM_TYPE_REAL32
    assert params["MPC_THR_HOVER"].param_value == pytest.approx(0.5)
    assert params["COM_OF_LOSS_T"].param_value == pytest.approx(1.0)
    assert _int32(pv.param_value) == 3 and pv.param_value == pytest.approx(4.2e-45, rel=0.01)
    assert stored == 3 and not any(m.get_type() == "PARAM_VALUE" for m in seen)


def test_vision_comes_from_its_own_component_and_the_fc_streams_its_own_odometry():
    with running_sitl(_config(**POSITIONED, **FAST_WAIT)) as (_, client):
        msgs = fly_lockstep(client, lambda t: _att(thrust=0.3432), 1.0)
    by_source = {(m.get_type(), m.get_srcComponent()) for m in msgs}
    assert ("VISION_POSITION_ESTIMATE", 197) in by_source
    assert ("HEARTBEAT", 197) in by_source  # forwarded with the vision data
    assert ("VISION_POSITION_ESTIMATE", 1) not in by_source
    fc_odometry = [m for m in msgs if m.get_type() == "ODOMETRY" and from_fc(m)]
    assert fc_odometry and all(m.child_frame_id == M.MAV_FRAME_LOCAL_NED for m in fc_odometry)
    vision_odometry = [m for m in msgs if m.get_type() == "ODOMETRY" and not from_fc(m)]
    assert vision_odometry[0].child_frame_id == M.MAV_FRAME_BODY_FRD


def _rate_hz(msgs, kind, stamp):
    t = [getattr(m, stamp) for m in msgs if m.get_type() == kind and from_fc(m)]
    return (len(t) - 1) / ((t[-1] - t[0]) * (1e-3 if stamp == "time_boot_ms" else 1e-6))


def test_onboard_streams_include_messages_outside_the_dialect():
    with running_sitl(_config(**POSITIONED, **FAST_WAIT)) as (_, client):
        msgs = fly_lockstep(client, lambda t: _att(thrust=0.3432), 4.0)
    assert _rate_hz(msgs, "ATTITUDE_QUATERNION", "time_boot_ms") == pytest.approx(50, rel=0.05)
    kinds = [m.get_type() for m in msgs if from_fc(m)]
    for kind, per_s in (("TIMESYNC", 10), ("ALTITUDE", 10), ("VFR_HUD", 10),
                        ("EXTENDED_SYS_STATE", 5), ("SYS_STATUS", 5)):  # fmt: skip
        assert abs(kinds.count(kind) - 4 * per_s) <= 2, kind
    # LINK_NODE_STATUS and CURRENT_EVENT_SEQUENCE (every 3 s): no ids of this dialect.
    unknown = {m.get_type() for m in msgs if m.get_type().startswith("UNKNOWN")}
    assert unknown == {"UNKNOWN_8", "UNKNOWN_411"}


def test_attitude_in_real_time_is_on_the_4_ms_grid_with_a_12_ms_median():
    with running_sitl(_config(start="ground", clock="realtime")) as (_, client):
        stamps = []
        while len(stamps) < RT_ATTITUDE_SAMPLES:
            stamps.append(client.wait("ATTITUDE").time_boot_ms)
    intervals = [b - a for a, b in zip(stamps, stamps[1:])]
    assert all(t % ATTITUDE_GRID_MS == 0 for t in stamps)
    assert set(intervals) <= {8, 12, 16} and {8, 12} <= set(intervals)
    assert statistics.median(intervals) == 12


def test_reboot_restarts_the_clock_and_the_boot_mode():
    with running_sitl(_config(start="ground", **FAST_WAIT)) as (server, client):
        assert _set_mode(client, px4.MAIN_OFFBOARD).result == M.MAV_RESULT_ACCEPTED
        before = fly_lockstep(client, lambda t: _att(thrust=0.0), 1.5)[-1].time_boot_ms
        ack = client.command(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1)
        after = client.wait("ATTITUDE", 10.0, where=from_fc)
        hb = _heartbeat(client)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert before >= 1500 and after.time_boot_ms < before
    assert hb.custom_mode == LOITER


@pytest.mark.parametrize(
    ("action", "rc", "mode_name", "armed"),
    [(0, True, "POSCTL", True), (0, False, "OFFBOARD", False), (4, False, "OFFBOARD", False),
     (7, False, "OFFBOARD", False)],
    ids=["position-with-rc", "position-without-rc", "land", "disarm"],
)  # fmt: skip
def test_setpoint_loss_takes_the_loss_action(action, rc, mode_name, armed):
    """COM_OBL_RC_ACT; POSCTL needs a manual-control source, without one PX4 lands
    (measured); once disarmed PX4 shows the mode asked for last, OFFBOARD."""
    params = {"COM_RC_LOSS_T": 35.0} if rc else {}  # one MANUAL_CONTROL stays fresh
    config = _config(COM_OBL_RC_ACT=action, COM_DISARM_LAND=0.0, **POSITIONED, **params)
    with running_sitl(config) as (server, client):
        if rc:
            client.send(M.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0))
        assert _arm_in_offboard(client).result == M.MAV_RESULT_ACCEPTED
        msgs = fly_lockstep(client, lambda t: _att(thrust=0.3432), 0.5)  # every tick answered
        last_sp_s = msgs[-1].time_boot_ms * 1e-3
        server.params.set("LOCKSTEP_WAIT_S", 0.001)  # then the clock runs on unanswered
        seen = []
        fired = client.wait("STATUSTEXT", 10.0, seen=seen, where=lambda m: "timeout" in m.text)
        t_fire_s = [m.time_boot_ms for m in seen if m.get_type() == "ATTITUDE"][-1] * 1e-3
        if not armed and action != 7:
            client.wait("STATUSTEXT", 20.0, where=lambda m: m.text == "Disarmed by landing")
        hb = _heartbeat(client, lambda m: bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) == armed
                        and (m.custom_mode != OFFBOARD) == armed)  # fmt: skip
    assert last_sp_s + 1.0 - 0.02 <= t_fire_s <= last_sp_s + 1.0 + 0.02  # COM_OF_LOSS_T
    assert mavutil.mode_string_v10(hb) == mode_name
    assert bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) == armed
    if rc:
        assert hb.system_status == M.MAV_STATE_CRITICAL and "failsafe POSCTL" in fired.text


def test_vision_lost_in_flight_is_a_failsafe_that_descends_and_disarms():
    hover = _airframe_hover()
    with running_sitl(_config(**POSITIONED)) as (server, client):
        assert _arm_in_offboard(client).result == M.MAV_RESULT_ACCEPTED
        fly_lockstep(client, lambda t: _att(thrust=hover), 0.5)
        server.params.set("VIS_DROP_PCT", 100.0)
        msgs = fly_lockstep(client, lambda t: _att(thrust=hover), 2.0)  # 1.5 s without vision
        descending = _heartbeat(client)
        server.params.set("LOCKSTEP_WAIT_S", 0.001)
        client.wait("STATUSTEXT", 20.0, where=lambda m: m.text == "Disarmed by landing")
    assert "Failsafe activated" in statustexts(msgs)
    assert descending.custom_mode == px4.custom_mode(*LAND)
    assert descending.system_status == M.MAV_STATE_CRITICAL


def test_hover_thrust_parameter_stays_while_the_estimator_learns_the_real_hover():
    hover = _airframe_hover()
    with running_sitl(_config(**POSITIONED, **FAST_WAIT)) as (server, client):
        assert _arm_in_offboard(client).result == M.MAV_RESULT_ACCEPTED
        fly_lockstep(client, lambda t: _att(thrust=hover), 8.0)
        learned, param = server.vehicle.hover_thrust, server.params["MPC_THR_HOVER"]
    assert param == 0.5  # MPC_THR_HOVER's default, not the airframe's hover
    assert abs(learned - hover) < 0.01 < abs(0.5 - hover)


def _airframe_hover():
    return float(hover_trim(Plant.from_airframe(load_airframe()), "attitude").u[3])
