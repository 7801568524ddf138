"""The SITL speaks like a vehicle to many clients (issue 16 item 2) and on the links
pymavlink users type (item 3): answers to the asker only, gapless sequence numbers
per client, NaN in unused command parameters, the messages ground stations and SDKs
read, health bits that mean what they say, a battery, chunked STATUSTEXT, silent
clients pruned, TCP and UDP links and a machine-readable readiness file."""

import json
import math
import os
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil

from sitl import transport
from sitl.client import SitlClient
from sitl.config import SitlConfig
from sitl.testing import fly_lockstep, from_fc, running_sitl, set_rates, statustexts
from sitl.wire import mavlink as M

WAIT_S = 5.0
OFFBOARD = 1
ORIGIN = (473_977_420, 85_455_940, 488_000)


def _config(clock="lockstep", **kw):
    return SitlConfig(connection="udpin:127.0.0.1:0", clock=clock, **kw)


def _level(t_s):
    return M.MAVLink_set_attitude_target_message(0, 1, 1, 3, [1.0, 0, 0, 0], 0, 0, 0, 0.0)


def test_command_ack_goes_to_the_sender_only_with_its_ids():
    with running_sitl(_config(clock="realtime")) as (server, client):
        other = SitlClient(server.address)
        other.open()
        try:
            other.wait("HEARTBEAT")
            ack = client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HEARTBEAT)
            seen = other.receive(0.5) + other.receive(0.3)
        finally:
            other.close()
    assert (ack.target_system, ack.target_component) == (255, 0)
    assert not [m for m in seen if m.get_type() == "COMMAND_ACK"]


def test_every_client_sees_gapless_sequence_numbers():
    with running_sitl(_config(clock="realtime")) as (server, client):
        other = SitlClient(server.address)
        other.open()
        try:
            for _ in range(5):  # answers to ``client`` only, in between
                client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_SYS_STATUS)
                client.send(M.MAVLink_param_request_read_message(1, 1, b"SP_TIMEOUT_S", -1))
                client.wait("PARAM_VALUE")
            seqs = {name: [] for name in ("client", "other")}
            deadline = time.monotonic() + 1.0
            while time.monotonic() < deadline:
                for name, c in (("client", client), ("other", other)):
                    seqs[name] += [m.get_seq() for m in c.receive(0.01) if from_fc(m)]
        finally:
            other.close()
    for name, got in seqs.items():
        assert len(got) > 50, name
        gaps = [(b - a) % 256 for a, b in zip(got, got[1:])]
        assert set(gaps) == {1}, name


def test_nan_in_unused_command_parameters_is_accepted_as_mavsdk_sends_them():
    nan = math.nan
    with running_sitl(_config()) as (server, client):
        arm = (M.MAV_CMD_COMPONENT_ARM_DISARM, 1, nan, nan, nan, nan, nan, nan)
        client.send(M.MAVLink_command_long_message(1, 1, arm[0], 0, *arm[1:]))
        arm_ack = client.wait("COMMAND_ACK")
        mode = (M.MAV_CMD_DO_SET_MODE, 1, OFFBOARD, nan, nan, nan, nan, nan)
        client.send(M.MAVLink_command_long_message(1, 1, mode[0], 0, *mode[1:]))
        mode_ack = client.wait("COMMAND_ACK")
        bad = server.bad.total
    assert arm_ack.result == mode_ack.result == M.MAV_RESULT_ACCEPTED and bad == 0


def test_ground_station_messages_origin_home_and_landed_state():
    with running_sitl(_config(start="hover", start_ned_m=(1.0, 2.0, -3.0))) as (_, client):
        set_rates(client, {M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
                           M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
                           M.MAVLINK_MSG_ID_HOME_POSITION: 2.0,
                           M.MAVLINK_MSG_ID_BATTERY_STATUS: 2.0})  # fmt: skip
        before = fly_lockstep(client, _level, 0.0)
        client.send(M.MAVLink_set_gps_global_origin_message(1, *ORIGIN, 0))
        client.arm()
        client.set_mode(OFFBOARD)
        hover = M.MAVLink_set_attitude_target_message(0, 1, 1, 3, [1, 0, 0, 0], 0, 0, 0, 0.3432)
        msgs = fly_lockstep(client, lambda t: hover, 1.0)
    kinds = {m.get_type() for m in msgs}
    assert {"ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT", "HOME_POSITION"} <= kinds
    assert "GLOBAL_POSITION_INT" not in {m.get_type() for m in before}  # no origin yet
    gpos = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"][-1]
    assert gpos.lat > ORIGIN[0] and gpos.lon > ORIGIN[1]  # 1 m north, 2 m east
    assert gpos.alt == pytest.approx(ORIGIN[2] + 3000, abs=200)  # 3 m up, less what it sank
    assert abs(gpos.relative_alt) < 200  # home is where it armed
    state = [m for m in msgs if m.get_type() == "EXTENDED_SYS_STATE"][-1]
    assert state.landed_state == M.MAV_LANDED_STATE_IN_AIR
    battery = [m for m in msgs if m.get_type() == "BATTERY_STATUS"][-1]
    assert 14.0 < sum(v for v in battery.voltages[:4]) / 1e3 < 17.0
    assert battery.voltages[4] == 65535 and battery.current_battery > 100  # armed: > 1 A


def test_sys_status_health_bits_mean_what_they_say():
    pre = M.MAV_SYS_STATUS_PREARM_CHECK
    with running_sitl(_config(start="ground", personality="ardupilot",
                              params={"VISO_TYPE": 1, "SR_VPOS_HZ": 0, "SR_ODOM_HZ": 0,
                                      "SR_VSPD_HZ": 0})) as (_, client):  # fmt: skip
        set_rates(client, {M.MAVLINK_MSG_ID_ATTITUDE: 100.0, M.MAVLINK_MSG_ID_SYS_STATUS: 10.0})
        msgs = fly_lockstep(client, _level, 0.3)
        client.send(M.MAVLink_param_set_message(1, 1, b"SR_VPOS_HZ", 50.0, 9))
        msgs_vision = fly_lockstep(client, _level, 0.8)
    no_vision = [m for m in msgs if m.get_type() == "SYS_STATUS"][-1]
    vision = [m for m in msgs_vision if m.get_type() == "SYS_STATUS"][-1]
    vpos = M.MAV_SYS_STATUS_SENSOR_VISION_POSITION
    assert no_vision.onboard_control_sensors_present & vpos
    assert not no_vision.onboard_control_sensors_health & (vpos | pre)  # VisOdom: not healthy
    assert vision.onboard_control_sensors_health & pre  # STABILIZE arms with vision
    assert not vision.onboard_control_sensors_enabled & M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    assert no_vision.voltage_battery != 65535 and 0 <= no_vision.battery_remaining <= 100


@pytest.mark.parametrize("personality, fence_healthy", [
    ("generic", True), ("ardupilot", True), ("px4", False)])  # fmt: skip
def test_no_fence_is_no_fence_breach_where_the_stack_says_so(personality, fence_healthy):
    """ArduPilot sets GEOFENCE healthy unless the fence failed (a clear bit reads as a
    breach in a GCS); PX4's SYS_STATUS has no geofence bit at all."""
    fence = M.MAV_SYS_STATUS_GEOFENCE
    with running_sitl(_config(start="ground", personality=personality)) as (_, client):
        set_rates(client, {M.MAVLINK_MSG_ID_ATTITUDE: 100.0, M.MAVLINK_MSG_ID_SYS_STATUS: 10.0})
        msgs = fly_lockstep(client, _level, 0.5)
    status = [m for m in msgs if m.get_type() == "SYS_STATUS"][-1]
    assert not status.onboard_control_sensors_present & fence
    assert not status.onboard_control_sensors_enabled & fence
    assert bool(status.onboard_control_sensors_health & fence) == fence_healthy


def test_long_statustext_is_chunked_and_the_force_value_is_not_printed():
    with running_sitl(_config(start="hover", start_ned_m=(0, 0, -1))) as (server, client):
        client.arm()
        seen = []
        refused = client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, seen=seen)
        server._statustext("info", "x" * 120)
        chunks = client.receive(0.5)
    assert refused.result == M.MAV_RESULT_DENIED
    assert statustexts(seen) and not any("21196" in t for t in statustexts(seen))
    parts = [m for m in chunks if m.get_type() == "STATUSTEXT"]
    assert [len(m.text) for m in parts] == [50, 50, 20]
    assert len({m.id for m in parts}) == 1 and parts[0].id != 0
    assert [m.chunk_seq for m in parts] == [0, 1, 2]
    assert statustexts(parts) == ["x" * 120]


def test_silent_clients_are_pruned(monkeypatch):
    monkeypatch.setattr(transport, "CLIENT_SILENT_S", 0.3)
    with running_sitl(_config(clock="realtime")) as (server, client):
        other = SitlClient(server.address)
        other.open()
        other.wait("HEARTBEAT")
        count = len(server.transport.clients)
        other.close()
        deadline = time.monotonic() + 3.0
        while len(server.transport.clients) >= count and time.monotonic() < deadline:
            client.send(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))  # the one still talking
            time.sleep(0.1)
        left = len(server.transport.clients)
    assert count == 2 and left == 1


def test_tcp_link_serves_pymavlinks_tcp_client():
    config = SitlConfig(connection="tcpin:127.0.0.1:0", clock="realtime", personality="ardupilot")
    with running_sitl(config) as (server, _):
        conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{server.address[1]}", source_system=250)
        try:
            hb = conn.wait_heartbeat(timeout=WAIT_S)
            conn.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, 20_000,
                                       0, 0, 0, 0, 0)  # fmt: skip
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=WAIT_S)
            att = conn.recv_match(type="ATTITUDE", blocking=True, timeout=WAIT_S)
        finally:
            conn.close()
    assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert ack.result == M.MAV_RESULT_ACCEPTED and att is not None


def test_udpout_link_sends_to_a_listening_client_first():
    listener = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=250)
    port = listener.port.getsockname()[1]
    try:
        config = SitlConfig(connection=f"udpout:127.0.0.1:{port}", clock="realtime",
                            personality="px4")  # fmt: skip
        with running_sitl(config):
            hb = listener.recv_match(type="HEARTBEAT", blocking=True, timeout=WAIT_S)
    finally:
        listener.close()
    assert hb is not None and hb.autopilot == M.MAV_AUTOPILOT_PX4


def test_sitl_command_writes_its_ready_file(tmp_path):
    ready = tmp_path / "ready.json"
    cmd = [sys.executable, "-m", "sitl", "--connect", "tcp:127.0.0.1:0", "--connect",
           "udp:127.0.0.1:0", "--ready-file", str(ready), "--duration", "30",
           "--personality", "ardupilot", "--log-level", "warning"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60.0
        while not ready.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        record = json.loads(ready.read_text())
        conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{record['address'][1]}")
        try:
            hb = conn.wait_heartbeat(timeout=WAIT_S)
        finally:
            conn.close()
    finally:
        proc.terminate()
        proc.wait(10)
    assert record["personality"] == "ardupilot"
    assert [link["kind"] for link in record["links"]] == ["tcpin", "udpin"]
    assert hb is not None
    assert not os.path.exists(f"{ready}.tmp")
