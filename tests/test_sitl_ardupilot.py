"""The ardupilot personality behaves like ArduCopter 4.7 on the wire, row by row of
the measured table (shared/reference/real-stacks-on-the-wire.md), over real UDP on
127.0.0.1 with pymavlink, in lockstep.  Each row's test would fail against the
personality at aa49d5a (which streamed everything unasked, accepted vision
stream requests, answered every SET_GPS_GLOBAL_ORIGIN, had 33 REAL32 parameters
without ATC_*, took VISO_TYPE at once and armed and disarmed instantly)."""

import math

import pytest
from pymavlink import mavutil

from quadpilot.link.truth import is_truth
from quadpilot.model.airframe import load_airframe
from quadpilot.model.frames import quaternion_from_euler
from quadpilot.model.plant import Plant
from quadpilot.model.trim import hover_trim
from sitl.config import SitlConfig
from sitl.personalities import ardupilot as ap
from sitl.testing import fetch_params, fly_lockstep, from_fc, running_sitl, set_rates, statustexts
from sitl.wire import mavlink as M

START_Z_M = -1.0
HOLD_Z_TOL_M = 0.02  # thrust 0.5 as a climb rate: height held over 4 s
CLIMB_RATE_TOL_M_S = 0.05  # settled climb rate vs (t - 0.5) * 2 * WPNAV_SPEED_*
LEVEL_TOL_RAD = math.radians(0.5)
TICK_S = 0.01
FAST_WAIT = {"LOCKSTEP_WAIT_S": 0.001}  # a silent client's clock runs on
# ArduPilot with vision as its position source (the facts file's setup).
AP_VISION = {"VISO_TYPE": 1, "EK3_SRC1_POSXY": 6, "EK3_SRC1_VELXY": 0, "EK3_SRC1_VELZ": 0}
STABILIZE, GUIDED, LAND, GUIDED_NOGPS = 0, 4, 9, 20
ORIGIN = (-353_632_610, 1_491_652_300, 584_000)
STREAMS = {M.MAVLINK_MSG_ID_ATTITUDE: 100.0, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0}


def _config(start="hover", z_m=START_Z_M, **params):
    return SitlConfig(
        connection="udpin:127.0.0.1:0", clock="lockstep", start=start, personality="ardupilot",
        start_ned_m=(0.0, 0.0, z_m if start == "hover" else 0.0), params=params,
    )  # fmt: skip


def _hover_thrust():
    return float(hover_trim(Plant.from_airframe(load_airframe()), "attitude").u[3])


def _att7(roll=0.0, pitch=0.0, yaw=0.0, thrust=0.5, mask=7):
    """SET_ATTITUDE_TARGET as ArduPilot wants it: type_mask 7, unit quaternion."""
    q = list(quaternion_from_euler(roll, pitch, yaw))
    return M.MAVLink_set_attitude_target_message(0, 1, 1, mask, q, 0, 0, 0, thrust)


def _last(msgs, kind):
    return [m for m in msgs if m.get_type() == kind][-1]


def _heartbeat(client, where=lambda m: True, timeout_s=5.0):
    client.send(
        M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0)
    )
    return client.wait("HEARTBEAT", timeout_s, where=lambda m: from_fc(m) and where(m))


def _origin(client):
    client.send(M.MAVLink_set_gps_global_origin_message(1, *ORIGIN, 0))


def _positioned(client, arm_in=STABILIZE):
    """Streams on, origin set, armed at once (a hover start must not fall), the first
    vision samples in: a position estimate."""
    assert all(a.result == M.MAV_RESULT_ACCEPTED for a in set_rates(client, STREAMS))
    _origin(client)
    client.wait("GPS_GLOBAL_ORIGIN")
    assert client.set_mode(arm_in).result == M.MAV_RESULT_ACCEPTED
    assert client.arm().result == M.MAV_RESULT_ACCEPTED
    return fly_lockstep(client, lambda t: _att7(thrust=0.5), 0.3)


# -- identity, streams, refusals ---------------------------------------------------


def test_identity_modes_and_refused_modes():
    with running_sitl(_config(start="ground")) as (_, client):
        hb = client.wait("HEARTBEAT", where=from_fc)
        names = {}
        for number in (2, 4, 5, 6, 9, 20, 0):
            assert client.set_mode(number).result == M.MAV_RESULT_ACCEPTED  # disarmed
            names[number] = mavutil.mode_string_v10(
                _heartbeat(client, lambda m, n=number: m.custom_mode == n)
            )
        seen = []
        auto = client.command(M.MAV_CMD_DO_SET_MODE, 1, 3, seen=seen)
        bogus = client.command(M.MAV_CMD_DO_SET_MODE, 1, 99, seen=seen)
    assert (hb.autopilot, hb.type, hb.custom_mode) == (M.MAV_AUTOPILOT_ARDUPILOTMEGA, 2, 0)
    assert hb.base_mode == 81  # disarmed STABILIZE
    assert names == {2: "ALT_HOLD", 4: "GUIDED", 5: "LOITER", 6: "RTL", 9: "LAND",
                     20: "GUIDED_NOGPS", 0: "STABILIZE"}  # fmt: skip
    assert auto.result == bogus.result == M.MAV_RESULT_FAILED
    assert "No such mode 99" in statustexts(seen)


def test_only_what_is_asked_is_streamed():
    with running_sitl(_config(start="ground")) as (_, client):
        quiet = client.receive(1.0) + client.receive(0.5)
        set_rates(client, {M.MAVLINK_MSG_ID_ATTITUDE: 100.0})
        msgs = fly_lockstep(client, lambda t: _att7(thrust=0.0), 1.0)
    # the simulator's ground truth (sitl/truth.py) is no stream of the stack's
    fc_kinds = {m.get_type() for m in quiet + msgs if from_fc(m) and not is_truth(m)}
    assert fc_kinds <= {"HEARTBEAT", "ATTITUDE", "TIMESYNC", "COMMAND_ACK", "STATUSTEXT"}
    assert "ATTITUDE" in fc_kinds and "ATTITUDE" not in {m.get_type() for m in quiet}


def test_vision_stream_requests_are_denied_with_no_ap_message():
    with running_sitl(_config(start="ground")) as (_, client):
        seen, interval, request = [], {}, {}
        for mid in (M.MAVLINK_MSG_ID_VISION_POSITION_ESTIMATE,
                    M.MAVLINK_MSG_ID_VISION_SPEED_ESTIMATE, M.MAVLINK_MSG_ID_ODOMETRY):  # fmt: skip
            interval[mid] = client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 20_000,
                                           seen=seen).result  # fmt: skip
            request[mid] = client.command(M.MAV_CMD_REQUEST_MESSAGE, mid).result
    assert set(interval.values()) == {M.MAV_RESULT_DENIED}
    assert set(request.values()) == {M.MAV_RESULT_FAILED}
    texts = statustexts(seen)
    assert [f"No ap_message for mavlink id ({mid})" for mid in interval] == texts


def test_vision_comes_from_its_own_component_with_its_heartbeat():
    with running_sitl(_config(**FAST_WAIT)) as (_, client):
        set_rates(client, STREAMS)
        msgs = fly_lockstep(client, lambda t: _att7(), 1.0)
    sources = {(m.get_type(), m.get_srcComponent()) for m in msgs}
    assert {("VISION_POSITION_ESTIMATE", 197), ("ODOMETRY", 197), ("HEARTBEAT", 197)} <= sources
    assert ("VISION_POSITION_ESTIMATE", 1) not in sources
    odometry = _last(msgs, "ODOMETRY")
    assert (odometry.frame_id, odometry.child_frame_id) == (M.MAV_FRAME_LOCAL_FRD,
                                                           M.MAV_FRAME_BODY_FRD)  # fmt: skip


def test_the_origin_is_answered_once_only_by_the_request_that_sets_it():
    with running_sitl(_config(start="ground")) as (_, client):
        seen = []
        _origin(client)
        first = client.wait("GPS_GLOBAL_ORIGIN", seen=seen)
        client.send(M.MAVLink_set_gps_global_origin_message(1, 1, 2, 3, 0))  # another origin
        later = client.receive(0.5) + client.receive(0.5)
        ack = client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
        current = client.wait("GPS_GLOBAL_ORIGIN")
    assert (first.latitude, first.longitude, first.altitude) == ORIGIN
    assert "EKF3 IMU0 origin set" in statustexts(seen)
    assert not [m for m in later if m.get_type() == "GPS_GLOBAL_ORIGIN"]
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert (current.latitude, current.longitude, current.altitude) == ORIGIN


def test_parameters_are_many_typed_c_cast_with_atc_gains_and_sitl_defaults():
    with running_sitl(_config(start="ground", VISO_TYPE=1)) as (_, client):
        params = fetch_params(client)
        client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        version = client.wait("AUTOPILOT_VERSION")
    assert len(params) > 150
    values = {name: pv.param_value for name, pv in params.items()}
    assert values["ATC_ANG_YAW_P"] == pytest.approx(4.5)
    assert values["ATC_INPUT_TC"] == pytest.approx(0.15)
    assert values["ATC_RAT_YAW_P"] == pytest.approx(0.3)
    assert values["ATC_RAT_RLL_P"] == pytest.approx(0.135)
    assert values["MOT_THST_HOVER"] == pytest.approx(0.39)
    assert (params["VISO_TYPE"].param_type, values["VISO_TYPE"]) == (M.MAV_PARAM_TYPE_INT8, 1.0)
    assert params["GUID_OPTIONS"].param_type == M.MAV_PARAM_TYPE_INT32
    assert params["LAND_SPEED"].param_type == M.MAV_PARAM_TYPE_INT16
    assert params["GUID_TIMEOUT"].param_type == M.MAV_PARAM_TYPE_REAL32
    assert version.capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert version.flight_sw_version & 0xFF == M.FIRMWARE_VERSION_TYPE_DEV


def test_viso_type_takes_effect_only_after_a_reboot():
    vision_but_viso_0 = {**AP_VISION, "VISO_TYPE": 0}
    with running_sitl(_config(**vision_but_viso_0, **FAST_WAIT)) as (server, client):
        set_rates(client, STREAMS)
        for name in ("VISO_TYPE", "GPS1_TYPE"):
            client.send(M.MAVLink_param_set_message(1, 1, name.encode(), 1 - (name == "GPS1_TYPE"),
                                                    M.MAV_PARAM_TYPE_INT8))  # fmt: skip
            client.wait("PARAM_VALUE", where=lambda m, n=name: m.param_id == n)
        _origin(client)
        before = fly_lockstep(client, lambda t: _att7(), 0.5)
        effective = (server.params["VISO_TYPE"], server.params["GPS1_TYPE"])
        assert client.command(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1).result == 0
        client.wait("HEARTBEAT", 10.0, where=from_fc)
        set_rates(client, STREAMS)  # intervals do not survive a reboot
        _origin(client)
        after = fly_lockstep(client, lambda t: _att7(), 1.5)  # booted 1 s ago (silent)
    assert effective == (0, 1)  # stored 1 and 0, in effect at the next boot
    assert not [m for m in before if m.get_type() == "LOCAL_POSITION_NED"]
    assert [m for m in after if m.get_type() == "LOCAL_POSITION_NED"]
    assert (server.params["VISO_TYPE"], server.params["GPS1_TYPE"]) == (1, 0)


# -- arming, heartbeat, timing --------------------------------------------------------


def test_arming_needs_vision_and_a_position_in_guided_and_reports_prearm():
    with running_sitl(_config(start="ground", **AP_VISION, SR_VPOS_HZ=0, SR_ODOM_HZ=0,
                              SR_VSPD_HZ=0, **FAST_WAIT)) as (_, client):  # fmt: skip
        set_rates(client, STREAMS)
        client.set_mode(GUIDED)  # disarmed: not checked
        seen = []
        refused = client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, seen=seen)
        msgs = fly_lockstep(client, lambda t: _att7(thrust=0.0), 31.0)  # PreArm every 30 s
    assert refused.result == M.MAV_RESULT_FAILED
    assert statustexts(seen) == ["Arm: VisOdom: not healthy", "Arm: Need Position Estimate"]
    assert "PreArm: VisOdom: not healthy" in statustexts(msgs)


def test_arming_messages_spool_up_and_system_status_on_the_ground():
    thrust = _hover_thrust() * 1.3
    config = _config(start="ground", GUID_OPTIONS=8, **AP_VISION, **FAST_WAIT)
    with running_sitl(config) as (_, client):
        set_rates(client, STREAMS)
        _origin(client)
        fly_lockstep(client, lambda t: _att7(thrust=0.0), 0.2)  # vision reaches the FC
        client.set_mode(GUIDED_NOGPS)
        seen = []
        arm = client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, seen=seen)
        again = client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        ground = _heartbeat(client)
        msgs = fly_lockstep(client, lambda t: _att7(thrust=thrust), 4.0)
        flying = _heartbeat(client)
    assert arm.result == again.result == M.MAV_RESULT_ACCEPTED  # arming while armed too
    assert "Arming motors" in statustexts(seen)
    assert ground.system_status == M.MAV_STATE_STANDBY and ground.base_mode == 209
    armed_ms = next(m.time_boot_ms for m in msgs if m.get_type() == "ATTITUDE")
    lift_off_ms = next(m.time_boot_ms for m in msgs if m.get_type() == "LOCAL_POSITION_NED"
                       and m.vz < -0.05)  # fmt: skip
    assert 2.9 <= (lift_off_ms - armed_ms) * 1e-3 <= 3.3  # MOT_SPOOL_TIME 0.5 s + land detector
    assert flying.system_status == M.MAV_STATE_ACTIVE and flying.base_mode == 209


def test_land_disarms_two_seconds_after_touchdown_and_shows_89():
    with running_sitl(_config(**AP_VISION, **FAST_WAIT)) as (_, client):
        _positioned(client)
        assert client.set_mode(GUIDED).result == M.MAV_RESULT_ACCEPTED  # armed: has a position
        fly_lockstep(client, lambda t: _att7(), 0.3)
        assert client.set_mode(LAND).result == M.MAV_RESULT_ACCEPTED
        landing = _heartbeat(client)
        seen = []
        client.wait("STATUSTEXT", 30.0, seen=seen, where=lambda m: m.text == "Disarming motors")
        after = _heartbeat(client)
    assert landing.base_mode == 217  # armed, position controller on
    positions = [m for m in seen if m.get_type() == "LOCAL_POSITION_NED"]
    touchdown_ms = next(m.time_boot_ms for m in positions if m.z > -0.01)
    disarm_ms = [m.time_boot_ms for m in seen if m.get_type() == "ATTITUDE"][-1]
    assert 1.9 <= (disarm_ms - touchdown_ms) * 1e-3 <= 2.2
    assert (after.base_mode, after.custom_mode) == (89, LAND)


def test_disarms_on_the_ground_after_disarm_delay():
    with running_sitl(_config(start="ground", DISARM_DELAY=2, **FAST_WAIT)) as (_, client):
        set_rates(client, STREAMS)
        assert client.arm().result == M.MAV_RESULT_ACCEPTED  # STABILIZE
        msgs = fly_lockstep(client, lambda t: _att7(thrust=0.0), 2.5)
        hb = _heartbeat(client)
    assert "Disarming motors" in statustexts(msgs)
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


def test_hover_thrust_is_learned_in_flight_as_mot_hover_learn_2_does():
    hover = _hover_thrust()
    learned = {}
    for learn in (2, 0):
        config = _config(GUID_OPTIONS=8, MOT_HOVER_LEARN=learn, **FAST_WAIT)
        with running_sitl(config) as (server, client):
            set_rates(client, STREAMS)
            client.set_mode(GUIDED_NOGPS)
            client.arm()
            fly_lockstep(client, lambda t: _att7(thrust=hover), 20.0)
            learned[learn] = server.params["MOT_THST_HOVER"]
    # 20 s at AP_MOTORS_THST_HOVER_TC 10 s: 1 - e^-2 = 86 % of the way to the true hover.
    assert learned[2] == pytest.approx(hover + (0.39 - hover) * math.exp(-2), abs=0.005)
    assert learned[0] == pytest.approx(0.39)


def test_vision_lost_dead_reckons_then_the_ekf_failsafe_lands():
    with running_sitl(_config(z_m=-3.0, **AP_VISION, **FAST_WAIT)) as (server, client):
        msgs = _positioned(client)
        assert client.set_mode(GUIDED).result == M.MAV_RESULT_ACCEPTED
        lost_ms = fly_lockstep(client, lambda t: _att7(), 0.5)[-1].time_boot_ms
        server.params.set("VIS_DROP_PCT", 100.0)
        after = fly_lockstep(client, lambda t: _att7(), 10.5)  # about 9.5 s without vision
        hb = _heartbeat(client)
    texts = statustexts(msgs)
    assert "EKF3 IMU0 is using external nav data" in texts
    variance_ms = next(m.time_boot_ms for i, m in enumerate(after) if m.get_type() == "ATTITUDE"
                       and any(n.get_type() == "STATUSTEXT" and n.text == "EKF variance"
                               for n in after[i + 1 : i + 8]))  # fmt: skip
    assert 8.0 <= (variance_ms - lost_ms) * 1e-3 <= 8.6  # dead reckoning, then the failsafe
    assert "EKF3 IMU0 stopped aiding" in statustexts(after)
    dead_reckoned = [m for m in after if m.get_type() == "LOCAL_POSITION_NED"]
    assert dead_reckoned[-1].time_boot_ms >= variance_ms - 200
    assert (hb.custom_mode, hb.system_status) == (LAND, M.MAV_STATE_CRITICAL)


# -- guided setpoints (the facts file's rules) ----------------------------------------


def test_climb_rate_mapping():
    params = {"GUID_OPTIONS": 0, "WPNAV_SPEED_UP": 250.0, "WPNAV_SPEED_DN": 150.0}
    assert ap.climb_rate_m_s(params, 0.5) == 0.0
    assert ap.climb_rate_m_s(params, 1.0) == pytest.approx(2.5)
    assert ap.climb_rate_m_s(params, 0.0) == pytest.approx(-1.5)
    assert ap.climb_rate_m_s({**params, "GUID_OPTIONS": 8}, 0.6) is None
    assert ap.climb_rate_m_s({**params, "GUID_OPTIONS": 7}, 0.6) == pytest.approx(0.5)


def _fly_guided_nogps(thrust, seconds, z_m=START_Z_M, **params):
    """Armed at once in GUIDED_NOGPS (in the air: no spool-up), the airframe's hover as
    MOT_THST_HOVER: the vehicle's own climb-rate loop has no integrator, unlike
    ArduPilot's position controller, so a hover error would show as a rate error."""
    hover = {"MOT_THST_HOVER": _hover_thrust(), "MOT_HOVER_LEARN": 0}
    with running_sitl(_config(z_m=z_m, **AP_VISION, **hover, **params)) as (_, client):
        _positioned(client, arm_in=GUIDED_NOGPS)
        return fly_lockstep(client, lambda t: _att7(thrust=thrust), seconds)


def test_thrust_half_holds_height_although_hover_is_lower():
    assert _hover_thrust() < 0.4
    msgs = _fly_guided_nogps(0.5, 4.0)
    zs = [m.z for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    assert len(zs) >= 35
    assert max(abs(z - START_Z_M) for z in zs) < HOLD_Z_TOL_M


@pytest.mark.parametrize(("thrust", "climb_m_s"), [(0.6, 0.5), (0.3, -0.6), (1.0, 2.5)])
def test_thrust_is_a_bounded_climb_rate(thrust, climb_m_s):
    msgs = _fly_guided_nogps(thrust, 3.0, z_m=-5.0)
    assert -_last(msgs, "LOCAL_POSITION_NED").vz == pytest.approx(climb_m_s, abs=CLIMB_RATE_TOL_M_S)


def test_guid_timeout_levels_and_holds_climb_rate_zero_in_mode():
    stop_s, timeout_s = 1.0, 0.5
    config = _config(**AP_VISION, GUID_TIMEOUT=timeout_s, **FAST_WAIT)
    with running_sitl(config) as (_, client):
        _positioned(client, arm_in=GUIDED_NOGPS)
        fly_lockstep(client, lambda t: _att7(roll=math.radians(5), thrust=0.6), stop_s)
        seen = []
        client.wait("STATUSTEXT", 10.0, seen=seen, where=lambda m: "GUID_TIMEOUT" in m.text)
        client.wait("ATTITUDE", 10.0, seen=seen,
                    where=lambda m: m.time_boot_ms > (stop_s + 3.0) * 1e3)  # fmt: skip
        hb = _heartbeat(client)
    assert abs(_last(seen, "ATTITUDE").roll) < LEVEL_TOL_RAD
    assert abs(_last(seen, "LOCAL_POSITION_NED").vz) < CLIMB_RATE_TOL_M_S
    assert hb.custom_mode == GUIDED_NOGPS and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


def test_armed_mode_change_to_guided_needs_a_position_which_needs_the_origin():
    with running_sitl(_config(**AP_VISION, **FAST_WAIT)) as (_, client):
        set_rates(client, STREAMS)
        assert client.arm().result == M.MAV_RESULT_ACCEPTED  # STABILIZE needs no position
        fly_lockstep(client, lambda t: _att7(), 0.2)  # vision healthy, no origin yet
        seen = []
        refused = client.command(M.MAV_CMD_DO_SET_MODE, 1, GUIDED, seen=seen)
        _origin(client)
        fly_lockstep(client, lambda t: _att7(), 0.1)
        accepted = client.set_mode(GUIDED)
    assert refused.result == M.MAV_RESULT_FAILED
    assert "Mode change to GUIDED failed: requires position" in statustexts(seen)
    assert accepted.result == M.MAV_RESULT_ACCEPTED


def test_guided_takeoff_climbs_to_param7_holds_and_is_refused_where_copter_refuses(
    realtime_sitl,
):
    """MAV_CMD_NAV_TAKEOFF (Mode::do_user_takeoff): FAILED disarmed and in the air; armed
    on the ground in GUIDED it climbs param7 metres and holds with no attitude target."""
    from conftest import ARDUPILOT_VISION

    takeoff_m, bound_s = 2.0, 30.0
    with realtime_sitl("ardupilot", on_ground=True, **ARDUPILOT_VISION) as (_, client, _url):
        set_rates(client, {M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0})
        client.send(M.MAVLink_set_gps_global_origin_message(1, *ORIGIN, 0))
        takeoff = (M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, takeoff_m)
        assert client.command(*takeoff).result == M.MAV_RESULT_FAILED  # disarmed
        assert client.set_mode(GUIDED).result == M.MAV_RESULT_ACCEPTED
        client.wait("LOCAL_POSITION_NED", bound_s)  # the EKF has the vision position
        assert client.arm().result == M.MAV_RESULT_ACCEPTED
        assert client.command(*takeoff).result == M.MAV_RESULT_ACCEPTED
        client.wait("LOCAL_POSITION_NED", bound_s, where=lambda m: m.z < -takeoff_m + 0.1)
        held = [client.wait("LOCAL_POSITION_NED", bound_s) for _ in range(30)]  # 3 s
        assert client.command(*takeoff).result == M.MAV_RESULT_FAILED  # not landed
    assert all(abs(m.z + takeoff_m) < 0.15 for m in held)
    assert all(abs(m.vz) < 0.3 for m in held[10:])
