"""SITL flights over real UDP on 127.0.0.1, in lockstep: the vehicle tilts and
moves the right way, holds altitude at hover thrust, and meets its failsafes."""

import math

import pytest

from quadpilot.model.frames import quaternion_from_euler
from sitl.config import SitlConfig
from sitl.testing import fly_lockstep, running_sitl
from sitl.wire import mavlink as M

START_Z_M = -1.0
TILT_RAD = math.radians(5.0)
TILT_TOL_RAD = math.radians(0.5)  # attitude reached after 1 s of a P loop at 6.5 1/s
MIN_DRIFT_M = 0.2  # g tan 5° over 1 s moves 0.43 m
HOVER_ALT_TOL_M = 0.05
HOVER_S = 10.0
OFFBOARD, HOLD, LAND = 1, 2, 3
FAST_WAIT = {"LOCKSTEP_WAIT_S": 0.001}


def _config(**params):
    return SitlConfig(
        connection="udpin:127.0.0.1:0", clock="lockstep", start="hover",
        start_ned_m=(0.0, 0.0, START_Z_M), params=params,
    )  # fmt: skip


def _hover_thrust(client):
    client.send(M.MAVLink_param_request_read_message(1, 1, b"HOVER_THRUST", -1))
    return client.wait("PARAM_VALUE", where=lambda m: m.param_id == "HOVER_THRUST").param_value


def _arm_offboard(client):
    client.wait("HEARTBEAT")
    assert client.arm().result == M.MAV_RESULT_ACCEPTED
    assert client.set_mode(OFFBOARD).result == M.MAV_RESULT_ACCEPTED


def _attitude_sp(client, roll, pitch, thrust):
    return client.attitude_target(quaternion_from_euler(roll, pitch, 0.0), thrust)


def _last(msgs, kind):
    return [m for m in msgs if m.get_type() == kind][-1]


@pytest.mark.parametrize(
    ("roll", "pitch", "axis", "sign"),
    [(TILT_RAD, 0.0, "y", +1), (0.0, TILT_RAD, "x", -1)],
    ids=["roll-right-moves-east", "nose-up-moves-south"],
)
def test_tilt_moves_the_right_way(roll, pitch, axis, sign):
    with running_sitl(_config()) as (_, client):
        hover = _hover_thrust(client)
        _arm_offboard(client)
        msgs = fly_lockstep(client, lambda t: _attitude_sp(client, roll, pitch, hover), 1.5)
    att = _last(msgs, "ATTITUDE")
    assert att.roll == pytest.approx(roll, abs=TILT_TOL_RAD)
    assert att.pitch == pytest.approx(pitch, abs=TILT_TOL_RAD)
    pos = _last(msgs, "LOCAL_POSITION_NED")
    assert sign * getattr(pos, axis) > MIN_DRIFT_M
    assert sign * getattr(pos, "v" + axis) > 0
    other = "x" if axis == "y" else "y"
    assert abs(getattr(pos, other)) < 0.1 * abs(getattr(pos, axis))


def test_hover_thrust_holds_altitude():
    with running_sitl(_config()) as (_, client):
        hover = _hover_thrust(client)
        _arm_offboard(client)
        msgs = fly_lockstep(client, lambda t: _attitude_sp(client, 0.0, 0.0, hover), HOVER_S)
    zs = [m.z for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    assert len(zs) >= 10 * HOVER_S * 0.9
    assert max(abs(z - START_Z_M) for z in zs) < HOVER_ALT_TOL_M


def test_direct_collective_climbs_and_pitch_tilts_nose_up():
    def direct(c):
        return M.MAVLink_set_actuator_control_target_message(0, 0, 1, 1, c)

    with running_sitl(_config()) as (_, client):
        _arm_offboard(client)
        msgs = fly_lockstep(client, lambda t: direct([0, 0, 0, 0.2, 0, 0, 0, 0]), 1.0)
        climb = _last(msgs, "LOCAL_POSITION_NED")
        msgs = fly_lockstep(client, lambda t: direct([0.01, 0, 0, 0, 0, 0, 0, 0]), 1.3)
    assert climb.z < START_Z_M - 0.1 and climb.vz < 0
    assert _last(msgs, "ATTITUDE").pitch > math.radians(1.0)


def test_setpoint_loss_holds_then_lands_and_disarms():
    stop_s = 1.0
    with running_sitl(_config(FS_LAND_DELAY_S=1.0, **FAST_WAIT)) as (server, client):
        hover = _hover_thrust(client)
        _arm_offboard(client)
        fly_lockstep(client, lambda t: _attitude_sp(client, 0.0, 0.0, hover), stop_s)
        seen = []
        landed = client.wait("STATUSTEXT", 20.0, seen=seen, where=lambda m: "landed" in m.text)
        final_z = server.vehicle.x[2]
    texts = [m.text for m in seen if m.get_type() == "STATUSTEXT"]
    assert any("setpoint timeout" in t and "HOLD" in t for t in texts)
    assert any("failsafe hold" in t and "LAND" in t for t in texts)
    modes = [(m.custom_mode, m.system_status) for m in seen if m.get_type() == "HEARTBEAT"]
    assert (HOLD, M.MAV_STATE_CRITICAL) in modes
    assert (LAND, M.MAV_STATE_CRITICAL) in modes
    assert "disarmed" in landed.text and final_z == 0.0
    # The timeout fires between SP_TIMEOUT_S and one tick after it.
    t_hold = next(
        i for i, m in enumerate(seen) if m.get_type() == "STATUSTEXT" and "timeout" in m.text
    )
    t_fs = [m.time_boot_ms for m in seen[:t_hold] if m.get_type() == "ATTITUDE"][-1] * 1e-3
    assert stop_s + 0.5 - 0.011 <= t_fs <= stop_s + 0.5 + 0.011


def test_disarmed_vehicle_ignores_setpoints_and_falls():
    with running_sitl(_config()) as (server, client):
        client.wait("HEARTBEAT")
        msgs = fly_lockstep(client, lambda t: _attitude_sp(client, 0.0, 0.0, 1.0), 0.3)
    pos = _last(msgs, "LOCAL_POSITION_NED")
    assert pos.vz > 2.0  # falling: g * 0.3 s = 2.9 m/s, full thrust ignored
    assert server.vehicle.x[3:7].max() < 1.0  # rotors stopped (rad/s)
