"""The ArduPilot and PX4 personalities speak and behave like those autopilots,
over real UDP on 127.0.0.1 in lockstep: identity, custom modes as pymavlink
decodes them, parameter names and defaults, ArduPilot's climb-rate thrust,
guided timeout, setpoint forms and position rules, PX4's OFFBOARD pre-stream
and setpoint-loss actions."""

import argparse
import math

import pytest
from pymavlink import mavutil

from quadpilot.cli import UserError, build_parser
from quadpilot.commands import sitl as sitl_command
from quadpilot.model.airframe import load_airframe
from quadpilot.model.frames import quaternion_from_euler
from quadpilot.model.plant import Plant
from quadpilot.model.trim import hover_trim
from sitl.config import SitlConfig
from sitl.personalities import PERSONALITIES, px4
from sitl.personalities import ardupilot as ap
from sitl.testing import fly_lockstep, running_sitl
from sitl.wire import mavlink as M

START_Z_M = -1.0
HOLD_Z_TOL_M = 0.02  # thrust 0.5 as a climb rate: height held over 4 s
CLIMB_RATE_TOL_M_S = 0.05  # settled climb rate vs (t - 0.5) * 2 * WPNAV_SPEED_*
LEVEL_TOL_RAD = math.radians(0.5)
TICK_S = 0.01  # SR_ATT_HZ 100
FAST_WAIT = {"LOCKSTEP_WAIT_S": 0.001}  # a silent client's clock runs on
# ArduPilot with vision as its position source (the facts file's setup).
AP_VISION = {"VISO_TYPE": 1, "EK3_SRC1_POSXY": 6, "EK3_SRC1_VELXY": 0, "EK3_SRC1_VELZ": 0}
GUIDED, GUIDED_NOGPS = 4, 20
PX4_OFFBOARD = px4.custom_mode(px4.MAIN_OFFBOARD)


def _config(personality, start="hover", z_m=START_Z_M, **params):
    return SitlConfig(
        connection="udpin:127.0.0.1:0", clock="lockstep", start=start, personality=personality,
        start_ned_m=(0.0, 0.0, z_m if start == "hover" else 0.0), params=params,
    )  # fmt: skip


def _hover_thrust():
    return float(hover_trim(Plant.from_airframe(load_airframe()), "attitude").u[3])


def _att7(roll=0.0, pitch=0.0, yaw=0.0, thrust=0.5, mask=7):
    """SET_ATTITUDE_TARGET as ArduPilot wants it: type_mask 7, unit quaternion."""
    q = list(quaternion_from_euler(roll, pitch, yaw))
    return M.MAVLink_set_attitude_target_message(0, 1, 1, mask, q, 0, 0, 0, thrust)


def _params(client):
    client.send(M.MAVLink_param_request_list_message(1, 1))
    values = {}
    first = client.wait("PARAM_VALUE")
    values[first.param_id] = first.param_value
    while len(values) < first.param_count:
        msg = client.wait("PARAM_VALUE")
        values[msg.param_id] = msg.param_value
    return values


def _heartbeat_where(client, pred, timeout_s=5.0):
    client.send(
        M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0)
    )
    return client.wait("HEARTBEAT", timeout_s, where=pred)


def _last(msgs, kind):
    return [m for m in msgs if m.get_type() == kind][-1]


def _texts(msgs):
    return [m.text for m in msgs if m.get_type() == "STATUSTEXT"]


def _command(client, seen, command, *params):
    """COMMAND_LONG and its ACK; what came before the ACK (a STATUSTEXT) goes to ``seen``."""
    p = [float(v) for v in params] + [0.0] * (7 - len(params))
    client.send(M.MAVLink_command_long_message(1, 1, command, 0, *p))
    return client.wait("COMMAND_ACK", seen=seen, where=lambda m: m.command == command)


def _origin(client):
    client.send(M.MAVLink_set_gps_global_origin_message(1, 473_977_420, 85_455_940, 488_000, 0))


# -- ArduPilot -----------------------------------------------------------------------


def test_ardupilot_identity_modes_and_parameter_defaults():
    with running_sitl(_config("ardupilot", start="ground")) as (_, client):
        hb = client.wait("HEARTBEAT")
        assert (hb.autopilot, hb.type) == (M.MAV_AUTOPILOT_ARDUPILOTMEGA, M.MAV_TYPE_QUADROTOR)
        assert mavutil.mode_string_v10(hb) == "STABILIZE"
        params = _params(client)
        for number, name in [(2, "ALT_HOLD"), (4, "GUIDED"), (5, "LOITER"), (6, "RTL"),
                             (9, "LAND"), (20, "GUIDED_NOGPS"), (0, "STABILIZE")]:  # fmt: skip
            assert client.set_mode(number).result == M.MAV_RESULT_ACCEPTED
            hb = _heartbeat_where(client, lambda m, n=number: m.custom_mode == n)
            assert mavutil.mode_string_v10(hb) == name
        assert client.set_mode(3).result == M.MAV_RESULT_DENIED  # AUTO: not emulated
    expected = {
        "GUID_OPTIONS": 0, "GUID_TIMEOUT": 3, "WPNAV_SPEED_UP": 250, "WPNAV_SPEED_DN": 150,
        "VISO_TYPE": 0, "EK3_SRC1_POSXY": 3, "EK3_SRC1_POSZ": 1, "EK3_SRC1_VELXY": 3,
        "EK3_SRC1_VELZ": 3, "EK3_SRC1_YAW": 1, "GPS1_TYPE": 1, "LAND_SPEED": 50,
    }  # fmt: skip
    assert {k: params[k] for k in expected} == expected
    assert params["MOT_THST_HOVER"] == pytest.approx(_hover_thrust(), abs=1e-6)
    assert "SP_TIMEOUT_S" not in params and "HOVER_THRUST" not in params


def test_ardupilot_climb_rate_mapping():
    params = {"GUID_OPTIONS": 0, "WPNAV_SPEED_UP": 250.0, "WPNAV_SPEED_DN": 150.0}
    assert ap.climb_rate_m_s(params, 0.5) == 0.0
    assert ap.climb_rate_m_s(params, 1.0) == pytest.approx(2.5)
    assert ap.climb_rate_m_s(params, 0.0) == pytest.approx(-1.5)
    assert ap.climb_rate_m_s(params, 0.6) == pytest.approx(0.5)
    assert ap.climb_rate_m_s({**params, "GUID_OPTIONS": 8}, 0.6) is None
    assert ap.climb_rate_m_s({**params, "GUID_OPTIONS": 7}, 0.6) == pytest.approx(0.5)


def _fly_guided_nogps(thrust, seconds, z_m=START_Z_M, **params):
    with running_sitl(_config("ardupilot", z_m=z_m, **AP_VISION, **params)) as (_, client):
        _origin(client)
        client.wait("GPS_GLOBAL_ORIGIN")
        assert client.arm().result == M.MAV_RESULT_ACCEPTED
        assert client.set_mode(GUIDED_NOGPS).result == M.MAV_RESULT_ACCEPTED
        return fly_lockstep(client, lambda t: _att7(thrust=thrust), seconds)


def test_ardupilot_thrust_half_holds_height_although_hover_is_lower():
    assert _hover_thrust() < 0.4
    msgs = _fly_guided_nogps(0.5, 4.0)
    zs = [m.z for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    assert len(zs) >= 35
    assert max(abs(z - START_Z_M) for z in zs) < HOLD_Z_TOL_M


@pytest.mark.parametrize(("thrust", "climb_m_s"), [(0.6, 0.5), (0.3, -0.6), (1.0, 2.5)])
def test_ardupilot_thrust_is_a_bounded_climb_rate(thrust, climb_m_s):
    msgs = _fly_guided_nogps(thrust, 3.0, z_m=-5.0)
    pos = _last(msgs, "LOCAL_POSITION_NED")
    assert -pos.vz == pytest.approx(climb_m_s, abs=CLIMB_RATE_TOL_M_S)
    vzs = [m.vz for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    assert max(abs(vz) for vz in vzs) <= abs(climb_m_s) + CLIMB_RATE_TOL_M_S


def test_ardupilot_guid_options_8_makes_thrust_raw():
    hover = _hover_thrust()
    held = _fly_guided_nogps(hover, 3.0, GUID_OPTIONS=8)
    assert abs(_last(held, "LOCAL_POSITION_NED").z - START_Z_M) < HOLD_Z_TOL_M
    climbing = _fly_guided_nogps(0.5, 1.5, GUID_OPTIONS=8)
    # 0.5 > hover as raw thrust accelerates upwards, past any climb-rate limit.
    assert -_last(climbing, "LOCAL_POSITION_NED").vz > 2.5 + CLIMB_RATE_TOL_M_S


def test_ardupilot_guid_timeout_levels_and_holds_climb_rate_zero_in_mode():
    stop_s, timeout_s = 1.0, 0.5
    config = _config("ardupilot", **AP_VISION, GUID_TIMEOUT=timeout_s, **FAST_WAIT)
    with running_sitl(config) as (_, client):
        _origin(client)
        client.arm()
        client.set_mode(GUIDED_NOGPS)
        fly_lockstep(client, lambda t: _att7(roll=math.radians(5), thrust=0.6), stop_s)
        seen = []
        text = client.wait("STATUSTEXT", 10.0, seen=seen, where=lambda m: "GUID_TIMEOUT" in m.text)
        t_fire_s = _last(seen, "ATTITUDE").time_boot_ms * 1e-3
        client.wait(
            "ATTITUDE", 10.0, seen=seen, where=lambda m: m.time_boot_ms > (stop_s + 3.0) * 1e3
        )
        hb = _heartbeat_where(client, lambda m: True)
    assert "level, climb 0" in text.text
    # The last setpoint answered the tick before stop_s.
    assert stop_s + timeout_s - 2 * TICK_S <= t_fire_s <= stop_s + timeout_s + TICK_S
    assert abs(_last(seen, "ATTITUDE").roll) < LEVEL_TOL_RAD
    assert abs(_last(seen, "LOCAL_POSITION_NED").vz) < CLIMB_RATE_TOL_M_S
    assert hb.custom_mode == GUIDED_NOGPS and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


@pytest.mark.parametrize(
    ("mask", "words"), [(3, "only some body rates"), (7 | 64, "thrust ignored")]
)
def test_ardupilot_other_setpoint_forms_fall_back_to_level(mask, words):
    with running_sitl(_config("ardupilot", **AP_VISION)) as (_, client):
        _origin(client)
        client.arm()
        client.set_mode(GUIDED_NOGPS)
        msgs = fly_lockstep(client, lambda t: _att7(roll=math.radians(5), mask=mask), 1.5)
    assert any(words in t for t in _texts(msgs))
    assert abs(_last(msgs, "ATTITUDE").roll) < LEVEL_TOL_RAD
    assert abs(_last(msgs, "LOCAL_POSITION_NED").vz) < CLIMB_RATE_TOL_M_S


def test_ardupilot_needs_vision_settings_and_origin_for_a_position():
    request_lpos = (M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
    with running_sitl(_config("ardupilot", start="ground")) as (_, client):
        client.wait("HEARTBEAT")
        client.set_mode(GUIDED)  # disarmed: mode checks are skipped
        seen = []
        arm = (M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert _command(client, seen, *arm).result == M.MAV_RESULT_DENIED
        assert client.command(*request_lpos).result == M.MAV_RESULT_DENIED
        for name in ("EK3_SRC1_POSXY", "VISO_TYPE", "EK3_SRC1_VELXY", "EK3_SRC1_VELZ"):
            value = AP_VISION[name]
            client.send(M.MAVLink_param_set_message(1, 1, name.encode(), value, 9))
            client.wait("PARAM_VALUE", seen=seen, where=lambda m, n=name: m.param_id == n)
        assert _command(client, seen, *arm).result == M.MAV_RESULT_DENIED  # still no origin
        _origin(client)
        client.wait("GPS_GLOBAL_ORIGIN", seen=seen)
        assert client.arm().result == M.MAV_RESULT_ACCEPTED
        assert client.command(*request_lpos).result == M.MAV_RESULT_ACCEPTED
        client.wait("LOCAL_POSITION_NED", seen=seen)
        msgs = fly_lockstep(client, lambda t: _att7(thrust=0.0), 0.5)
    texts = _texts(seen)
    assert "PreArm: no GPS (SITL): set EK3_SRC1_POSXY 6" in texts
    assert texts.index("no vision fusion: VISO_TYPE 0, set 1") < texts.index(
        "EK3_SRC1_VELXY 3 (no GPS): set 0 or 6"
    )
    assert "PreArm: no EKF origin: SET_GPS_GLOBAL_ORIGIN" in texts
    assert "position estimate ok" in texts
    assert sum(m.get_type() == "LOCAL_POSITION_NED" for m in msgs) >= 4


def test_ardupilot_without_position_sends_no_local_position():
    with running_sitl(_config("ardupilot", start="ground")) as (_, client):
        client.wait("HEARTBEAT")
        client.set_mode(GUIDED_NOGPS)
        assert client.arm().result == M.MAV_RESULT_ACCEPTED  # GUIDED_NOGPS needs no position
        msgs = fly_lockstep(client, lambda t: _att7(thrust=0.0), 1.0)
    kinds = {m.get_type() for m in msgs}
    assert "VISION_POSITION_ESTIMATE" in kinds and "LOCAL_POSITION_NED" not in kinds


# -- PX4 -------------------------------------------------------------------------------

PX4_MODES = [  # (main, sub, pymavlink's name)
    (px4.MAIN_ALTCTL, 0, "ALTCTL"), (px4.MAIN_POSCTL, 0, "POSCTL"),
    (px4.MAIN_AUTO, px4.SUB_LOITER, "LOITER"), (px4.MAIN_AUTO, px4.SUB_RTL, "RTL"),
    (px4.MAIN_AUTO, px4.SUB_LAND, "LAND"), (px4.MAIN_MANUAL, 0, "MANUAL"),
]  # fmt: skip


def test_px4_identity_custom_mode_encoding_and_parameter_defaults():
    with running_sitl(_config("px4", start="ground")) as (_, client):
        hb = client.wait("HEARTBEAT")
        assert (hb.autopilot, hb.type) == (M.MAV_AUTOPILOT_PX4, M.MAV_TYPE_QUADROTOR)
        assert mavutil.mode_string_v10(hb) == "MANUAL"
        assert hb.custom_mode == 1 << 16
        for main, sub, name in PX4_MODES:
            # DO_SET_MODE as MAVSDK sends it: param2 main mode, param3 sub mode.
            ack = client.command(M.MAV_CMD_DO_SET_MODE, 1, main, sub)
            assert ack.result == M.MAV_RESULT_ACCEPTED
            want = (main << 16) | (sub << 24)
            hb = _heartbeat_where(client, lambda m, w=want: m.custom_mode == w)
            assert mavutil.mode_string_v10(hb) == name
        # SET_MODE carries the whole custom_mode; an unknown one is refused, not a crash.
        client.send(M.MAVLink_set_mode_message(1, 1, px4.custom_mode(px4.MAIN_POSCTL)))
        assert client.wait("COMMAND_ACK").result == M.MAV_RESULT_ACCEPTED
        client.send(M.MAVLink_set_mode_message(1, 1, 99 << 16))
        assert client.wait("COMMAND_ACK").result == M.MAV_RESULT_DENIED
        assert client.command(M.MAV_CMD_DO_SET_MODE, 1, 1, 0.5).result == M.MAV_RESULT_DENIED
        params = _params(client)
    expected = {"COM_OF_LOSS_T": 1, "COM_OBL_RC_ACT": 0, "EKF2_EV_CTRL": 15, "EKF2_EV_DELAY": 0}
    assert {k: params[k] for k in expected} == expected
    assert params["MPC_THR_HOVER"] == pytest.approx(_hover_thrust(), abs=1e-6)


def _stream(client, rate_hz, seconds, setpoint, seen=None):
    """Send ``setpoint`` at ``rate_hz`` of simulated time for ``seconds``; the
    SITL's clock runs on between setpoints (LOCKSTEP_WAIT_S is short)."""
    client.send(setpoint)
    att = client.wait("ATTITUDE", seen=seen)
    t0_s = next_s = att.time_boot_ms * 1e-3
    next_s += 1.0 / rate_hz
    while True:
        att = client.wait("ATTITUDE", seen=seen)
        t_s = att.time_boot_ms * 1e-3
        if t_s - t0_s >= seconds:
            return t_s
        if t_s >= next_s - 1e-9:
            client.send(setpoint)
            next_s += 1.0 / rate_hz


@pytest.mark.parametrize(
    ("rate_hz", "seconds", "result"),
    [
        (None, 0.0, M.MAV_RESULT_DENIED),  # no setpoint ever
        (20.0, 0.5, M.MAV_RESULT_DENIED),  # too short
        (1.0, 3.0, M.MAV_RESULT_DENIED),  # too slow
        (5.0, 1.5, M.MAV_RESULT_ACCEPTED),
    ],
    ids=["none", "short", "slow", "prestreamed"],
)
def test_px4_offboard_needs_a_prestream(rate_hz, seconds, result):
    hover = _hover_thrust()
    with running_sitl(_config("px4", **FAST_WAIT)) as (_, client):
        client.wait("HEARTBEAT")
        assert client.arm().result == M.MAV_RESULT_ACCEPTED
        if rate_hz is not None:
            _stream(client, rate_hz, seconds, _att7(thrust=hover, mask=3))
        seen = []
        ack = _command(client, seen, M.MAV_CMD_DO_SET_MODE, 1, px4.MAIN_OFFBOARD)
        hb = _heartbeat_where(client, lambda m: True)
    assert ack.result == result
    refusals = [t for t in _texts(seen) if t.startswith("OFFBOARD: need >2 Hz")]
    assert len(refusals) == (result == M.MAV_RESULT_DENIED)
    assert (hb.custom_mode == PX4_OFFBOARD) == (result == M.MAV_RESULT_ACCEPTED)
    if result == M.MAV_RESULT_DENIED:
        assert mavutil.mode_string_v10(hb) == "MANUAL"


@pytest.mark.parametrize(
    ("action", "mode_name", "armed"),
    [(0, "POSCTL", True), (4, "LAND", False), (7, "MANUAL", False)],
    ids=["position", "land", "disarm"],
)
def test_px4_setpoint_loss_takes_the_loss_action(action, mode_name, armed):
    hover = _hover_thrust()
    config = _config("px4", COM_OBL_RC_ACT=action, **FAST_WAIT)
    with running_sitl(config) as (server, client):
        client.wait("HEARTBEAT")
        client.arm()
        stop_s = _stream(client, 20.0, 1.2, _att7(thrust=hover, mask=3))
        assert client.command(M.MAV_CMD_DO_SET_MODE, 1, px4.MAIN_OFFBOARD).result == 0
        last_sp_s = _stream(client, 20.0, 0.5, _att7(thrust=hover, mask=3))
        seen = []
        fired = client.wait("STATUSTEXT", 10.0, seen=seen, where=lambda m: "timeout" in m.text)
        t_fire_s = [m.time_boot_ms for m in seen if m.get_type() == "ATTITUDE"][-1] * 1e-3
        if action == 4:
            client.wait("STATUSTEXT", 20.0, seen=seen, where=lambda m: "landed" in m.text)
        hb = _heartbeat_where(client, lambda m: True)
    assert stop_s > 1.2
    # The last setpoint went out at or just before last_sp_s (one period at 20 Hz).
    assert last_sp_s - 0.05 + 1.0 - TICK_S <= t_fire_s <= last_sp_s + 1.0 + TICK_S
    assert mavutil.mode_string_v10(hb) == mode_name
    assert bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) == armed
    if action == 0:
        assert hb.system_status == M.MAV_STATE_CRITICAL and "failsafe POSCTL" in fired.text


def test_px4_without_ev_horizontal_position_sends_no_local_position():
    with running_sitl(_config("px4", start="ground", EKF2_EV_CTRL=14)) as (_, client):
        client.wait("HEARTBEAT")
        msgs = fly_lockstep(client, lambda t: _att7(thrust=0.0), 0.5)
    kinds = {m.get_type() for m in msgs}
    assert "ODOMETRY" in kinds and "LOCAL_POSITION_NED" not in kinds


# -- CLI -------------------------------------------------------------------------------


def test_cli_personalities_and_their_timeout_parameter():
    assert sitl_command.PERSONALITY_NAMES == tuple(PERSONALITIES)
    parser = build_parser()
    for name, param in [("generic", "SP_TIMEOUT_S"), ("ardupilot", "GUID_TIMEOUT"),
                        ("px4", "COM_OF_LOSS_T")]:  # fmt: skip
        args = parser.parse_args(["sitl", "--personality", name, "--setpoint-timeout-s", "2"])
        assert sitl_command.build_config(args).params == {param: 2.0}
    args = parser.parse_args(["sitl", "--personality", "px4", "--land-delay-s", "2"])
    with pytest.raises(UserError, match="no FS_LAND_DELAY_S"):
        sitl_command.build_config(args)
    assert isinstance(args, argparse.Namespace)
