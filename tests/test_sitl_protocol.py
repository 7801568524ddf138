"""The SITL talks like a vehicle: commands and ACKs, parameters, message
intervals, timesync, several clients, and pymavlink's own mavutil client."""

import os
import time

import pytest

from sitl.client import SitlClient
from sitl.config import SitlConfig
from sitl.personalities.generic import GENERIC
from sitl.testing import fly_lockstep, running_sitl
from sitl.wire import mavlink as M

INTERVAL_TOL = 0.10  # relative error of the mean message interval
WAIT_S = 5.0
OFFBOARD = 1


def _config(clock="lockstep", **kw):
    return SitlConfig(connection="udpin:127.0.0.1:0", clock=clock, **kw)


def _level(t_s):
    """Zero thrust, level: the clock advances while the vehicle sits on the ground."""
    return M.MAVLink_set_attitude_target_message(0, 1, 1, 3, [1.0, 0, 0, 0], 0, 0, 0, 0.0)


def test_unsupported_command_is_nacked_and_arm_reflected_in_heartbeat():
    with running_sitl(_config()) as (_, client):
        hb = client.wait("HEARTBEAT")
        assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == GENERIC.autopilot
        assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        ack = client.command(M.MAV_CMD_DO_SET_SERVO, 1, 1500)
        assert ack.result == M.MAV_RESULT_UNSUPPORTED
        assert client.set_mode(99).result == M.MAV_RESULT_DENIED
        assert client.arm().result == M.MAV_RESULT_ACCEPTED
        client.send(
            M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0)
        )
        hb = client.wait("HEARTBEAT", where=lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb.system_status == M.MAV_STATE_ACTIVE
        # Disarm on the ground is allowed.
        ack = client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        assert ack.result == M.MAV_RESULT_ACCEPTED


def test_disarm_in_flight_needs_force():
    with running_sitl(_config(start="hover", start_ned_m=(0, 0, -1))) as (_, client):
        client.wait("HEARTBEAT")
        client.arm()
        assert client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_DENIED
        ack = client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
        assert ack.result == M.MAV_RESULT_ACCEPTED


def test_autopilot_version_on_request_message():
    with running_sitl(_config()) as (_, client):
        ack = client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        ver = client.wait("AUTOPILOT_VERSION")
        assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        ack = client.command(M.MAV_CMD_REQUEST_MESSAGE, 12345)
        assert ack.result == M.MAV_RESULT_DENIED


def test_params_list_read_set():
    with running_sitl(_config()) as (server, client):
        client.send(M.MAVLink_param_request_list_message(1, 1))
        got = {}
        while len(got) < len(GENERIC.params):
            pv = client.wait("PARAM_VALUE")
            got[pv.param_id] = pv
        assert set(got) == {p.name for p in GENERIC.params}
        assert all(pv.param_count == len(GENERIC.params) for pv in got.values())
        assert sorted(pv.param_index for pv in got.values()) == list(range(len(GENERIC.params)))
        assert got["SP_TIMEOUT_S"].param_value == pytest.approx(0.5)

        client.send(M.MAVLink_param_request_read_message(1, 1, b"", 0))
        assert client.wait("PARAM_VALUE").param_id == GENERIC.params[0].name

        client.send(M.MAVLink_param_set_message(1, 1, b"SP_TIMEOUT_S", 1.25, 9))
        pv = client.wait("PARAM_VALUE", where=lambda m: m.param_id == "SP_TIMEOUT_S")
        assert pv.param_value == pytest.approx(1.25) and server.params["SP_TIMEOUT_S"] == 1.25

        # Out of range: refused, answered with the unchanged value; a refused request,
        # not a bad packet (issue 16).
        client.send(M.MAVLink_param_set_message(1, 1, b"SP_TIMEOUT_S", 1e6, 9))
        seen = []
        pv = client.wait("PARAM_VALUE", seen=seen, where=lambda m: m.param_id == "SP_TIMEOUT_S")
        assert pv.param_value == pytest.approx(1.25)
        texts = [m.text for m in seen if m.get_type() == "STATUSTEXT"]
        assert any("SP_TIMEOUT_S" in t and "outside" in t for t in texts)
        assert server.refused_param_sets == 1 and server.bad.total == 0


def test_timesync_answers_with_simulated_time():
    with running_sitl(_config()) as (_, client):
        client.send(M.MAVLink_timesync_message(0, 123456789))
        ts = client.wait("TIMESYNC")
        assert ts.ts1 == 123456789
        fly_lockstep(client, _level, 0.5)
        client.send(M.MAVLink_timesync_message(0, 42))
        ts = client.wait("TIMESYNC", where=lambda m: m.ts1 == 42)
        assert 0.5e9 <= ts.tc1 <= 0.52e9


def test_message_intervals_are_honoured():
    lpos_us, imu_us, sim_s = 40_000, 12_500, 2.0
    with running_sitl(_config(params={"SR_ODOM_HZ": 0.0})) as (_, client):
        for msg_id, interval in (
            (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, lpos_us),
            (M.MAVLINK_MSG_ID_HIGHRES_IMU, imu_us),
        ):
            ack = client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval)
            assert ack.result == M.MAV_RESULT_ACCEPTED
        # ODOMETRY is the vision system's stream (off by its own knob): not the FC's to set
        ack = client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ODOMETRY, -1)
        assert ack.result == M.MAV_RESULT_DENIED
        ack = client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1)
        assert ack.result == M.MAV_RESULT_DENIED  # ATTITUDE is the lockstep tick
        msgs = fly_lockstep(client, _level, sim_s)

    def mean_interval_us(kind, stamp):
        t = [getattr(m, stamp) for m in msgs if m.get_type() == kind]
        return (t[-1] - t[0]) / (len(t) - 1)

    assert mean_interval_us("LOCAL_POSITION_NED", "time_boot_ms") * 1e3 == pytest.approx(
        lpos_us, rel=INTERVAL_TOL
    )
    assert mean_interval_us("HIGHRES_IMU", "time_usec") == pytest.approx(imu_us, rel=INTERVAL_TOL)
    assert mean_interval_us("ATTITUDE", "time_boot_ms") * 1e3 == pytest.approx(
        1e4, rel=INTERVAL_TOL
    )
    assert not [m for m in msgs if m.get_type() == "ODOMETRY"]


def test_two_clients_both_get_telemetry():
    with running_sitl(_config(clock="fast", start="ground")) as (server, client):
        other = SitlClient(server.address)
        other.open()
        try:
            assert other.wait("ATTITUDE").get_type() == "ATTITUDE"
            assert client.wait("ATTITUDE").get_type() == "ATTITUDE"
            assert other.wait("VISION_POSITION_ESTIMATE").z == pytest.approx(0.0)
        finally:
            other.close()


def test_pymavlink_mavutil_client_sees_heartbeat_attitude_and_arms():
    assert os.environ.get("MAVLINK20") == "1"  # set by sitl.wire before mavutil loads
    from pymavlink import mavutil

    with running_sitl(_config(clock="realtime", start="ground")) as (server, _):
        conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{server.address[1]}", source_system=250
        )
        try:
            conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = conn.wait_heartbeat(timeout=WAIT_S)
            assert hb is not None and hb.get_srcSystem() == 1
            assert conn.recv_match(type="ATTITUDE", blocking=True, timeout=WAIT_S) is not None
            conn.arducopter_arm()
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=WAIT_S)
            assert ack.command == M.MAV_CMD_COMPONENT_ARM_DISARM and ack.result == 0
            deadline = time.monotonic() + WAIT_S
            while not conn.motors_armed() and time.monotonic() < deadline:
                conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
            assert conn.motors_armed()
        finally:
            conn.close()
