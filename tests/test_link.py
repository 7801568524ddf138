"""The MAVLink link on its own: decoding with closed-form frame rotations and the
rejection rules, setpoint encoding checked by the SITL's own decoders, and a
fake vehicle on a real UDP socket (127.0.0.1) for identification, foreign ids,
truncated datagrams, timeouts and the .tlog."""

import math
import socket
import threading
import time

import numpy as np
import pytest
from fake_vehicle import ANY_STACK, FakeVehicle

from quadpilot.link.connection import NoHeartbeat, VehicleLink
from quadpilot.link.measurements import MeasurementDecoder, Rejected
from quadpilot.link.profiles import SITL
from quadpilot.link.setpoints import DIRECT_UNIT_RPM, BadSetpoint, Setpoint, encode
from quadpilot.link.wire import mavutil
from quadpilot.model.airframe import RPM_TO_RAD_S
from sitl.setpoints import from_actuator_control_target, from_attitude_target
from sitl.wire import codec
from sitl.wire import mavlink as M

FLOAT32_TOL = 1e-6
SHORT_TIMEOUT_S = 0.3
POLL_S = 1.0
SEED = 6


def _att(t_ms, roll=0.0, pitch=0.0, yaw=0.0):
    return M.MAVLink_attitude_message(t_ms, roll, pitch, yaw, 0.1, 0.2, 0.3)


def test_vision_speed_is_rotated_into_body_axes():
    dec = MeasurementDecoder("VISION_SPEED_ESTIMATE")
    dec.decode(_att(10, yaw=math.pi / 2))  # nose east
    m = dec.decode(M.MAVLink_vision_speed_estimate_message(10_000, 1.0, 0.0, 0.0, [0] * 9, 0))
    # Flying north with the nose east: the velocity points out of the left side (-v).
    assert (m.values["u"], m.values["v"], m.values["w"]) == pytest.approx((0, -1, 0), abs=1e-12)
    dec.decode(_att(20, roll=math.pi / 2))  # right wing down: body Y points down
    m = dec.decode(M.MAVLink_vision_speed_estimate_message(20_000, 0.0, 0.0, 1.0, [0] * 9, 0))
    assert (m.values["u"], m.values["v"], m.values["w"]) == pytest.approx((0, 1, 0), abs=1e-12)


def test_decoder_rejects_and_counts_bad_measurements():
    dec = MeasurementDecoder()
    a = dec.decode(_att(1000))
    assert a.kind == "attitude" and a.time_s == 1.0 and a.values["R"] == pytest.approx(0.3)
    with pytest.raises(TypeError):
        a.values["R"] = 0.0  # frozen
    cases = [
        (_att(1000), "duplicate"),
        (_att(990), "out_of_order"),
        (M.MAVLink_vision_position_estimate_message(0, 1, 2, 3, 0, 0, 0), "stale"),
        (M.MAVLink_vision_position_estimate_message(990_000, math.inf, 2, 3, 0, 0, 0),
         "non_finite"),
    ]  # fmt: skip
    for msg, reason in cases:
        with pytest.raises(Rejected) as exc:
            dec.decode(msg)
        assert exc.value.reason == reason
    odom = M.MAVLink_odometry_message(
        995_000, 1, 1, 0, 0, 0, [1, 0, 0, 0], 1, 2, 3, 0, 0, 0, [0] * 21, [0] * 21, 0, 0, 0
    )  # child frame 1 = LOCAL_NED, not body
    with pytest.raises(Rejected):
        dec.decode(odom)
    assert dict(dec.rejected) == {"duplicate": 1, "out_of_order": 1, "stale": 1,
                                  "non_finite": 1, "frame": 1}  # fmt: skip
    # Nothing rejected moved the clocks: the next good samples are accepted.
    assert dec.decode(_att(1010)).time_s == pytest.approx(1.01)
    p = dec.decode(M.MAVLink_vision_position_estimate_message(990_000, 1, 2, 3, 0, 0, 0))
    assert dict(p.values) == {"X": 1.0, "Y": 2.0, "Z": 3.0}


@pytest.mark.parametrize("values", [(10.0, -20.0, 3.0, 50.0), (-104.7, 104.7, 0.0, -80.0)])
def test_direct_setpoint_round_trips_through_the_sitl_decoder(values):
    msg = encode(Setpoint("direct", values), (1, 1))
    back = from_actuator_control_target(_wire(msg))
    assert back.interface == "direct"
    np.testing.assert_allclose(back.values, values, rtol=FLOAT32_TOL, atol=FLOAT32_TOL)
    assert DIRECT_UNIT_RPM * RPM_TO_RAD_S == pytest.approx(104.71975512)


def test_attitude_setpoint_round_trips_through_the_sitl_decoder():
    values = (math.radians(3), math.radians(-4), 0.2, 0.35)
    msg = encode(Setpoint("attitude", values, heading_rad=1.0), (1, 1))
    back = from_attitude_target(_wire(msg))
    assert back.interface == "attitude" and back.yaw_rad is None
    np.testing.assert_allclose(back.values, values, atol=FLOAT32_TOL)


def test_non_finite_setpoint_is_never_encoded():
    with pytest.raises(BadSetpoint):
        Setpoint("attitude", (0.0, math.nan, 0.0, 0.3))
    with pytest.raises(BadSetpoint):
        Setpoint("rates", (0.0, 0.0, 0.0, 0.3))


def _wire(msg):
    """The message as the vehicle sees it: packed, then decoded (float32 fields)."""
    return codec(255, 0).decode(bytearray(msg.pack(codec(1, 191))))


class _FakeVehicle:
    """A bare UDP socket playing a vehicle (and strangers) for the link under test."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(POLL_S)
        self.peer = None
        self.port = self.sock.getsockname()[1]

    def wait_peer(self):
        data, self.peer = self.sock.recvfrom(65535)
        return data

    def send(self, msg, sysid=1, compid=1):
        self.sock.sendto(msg.pack(codec(sysid, compid)), self.peer)

    def close(self):
        self.sock.close()


def _heartbeat():
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, 0, 0, 2, M.MAV_STATE_STANDBY, 3)


@pytest.mark.parametrize("busy_poll", [False, True])
def test_link_identifies_the_vehicle_and_counts_strangers_and_garbage(tmp_path, busy_poll):
    fake = _FakeVehicle()
    tlog = tmp_path / "flight.tlog"
    link = VehicleLink(f"udpout:127.0.0.1:{fake.port}", SITL, tlog_path=str(tlog),
                       busy_poll=busy_poll)  # fmt: skip
    try:
        opener = threading.Thread(target=link.open, kwargs={"heartbeat_timeout_s": 5.0})
        opener.start()
        hb = codec(255, 0).decode(bytearray(fake.wait_peer()))
        assert hb.get_type() == "HEARTBEAT" and hb.type == M.MAV_TYPE_ONBOARD_CONTROLLER
        fake.send(_heartbeat(), sysid=7)  # a stranger's heartbeat does not identify
        fake.send(_heartbeat())
        opener.join(5.0)
        assert link.status is not None and link.status.custom_mode == 2
        assert link.stats.foreign == 1
        good = M.MAVLink_attitude_message(5, 0.1, 0, 0, 0, 0, 0)
        packet = good.pack(codec(1, 1))
        fake.sock.sendto(packet[: len(packet) // 2], fake.peer)  # truncated datagram
        fake.send(good)  # must survive the truncated one before it
        fake.send(good, sysid=1, compid=9)  # another component of the vehicle: foreign
        got = []
        for _ in range(10):
            got += link.poll(POLL_S)
            if len(got) >= 2:
                break
        # The identifying heartbeat is kept for the caller; one good ATTITUDE got through.
        assert [m.get_type() for m in got] == ["HEARTBEAT", "ATTITUDE"]
        assert got[1].roll == pytest.approx(0.1)
        assert link.stats.garbage == 1
        assert link.poll(POLL_S) == []  # only the stranger waits: the wait ends empty
        assert link.stats.foreign == 2
    finally:
        link.close()
        fake.close()
    # The .tlog holds what went both ways, readable by pymavlink (mavlogdump's reader).
    reader = mavutil.mavlink_connection(str(tlog))
    kinds = []
    while (m := reader.recv_msg()) is not None:
        kinds.append((m.get_type(), m.get_srcComponent()))
    reader.close()
    assert ("HEARTBEAT", 1) in kinds and ("ATTITUDE", 1) in kinds  # in, from the vehicle
    assert ("HEARTBEAT", M.MAV_COMP_ID_ONBOARD_COMPUTER) in kinds  # out, ours


def test_no_heartbeat_is_a_clear_error_naming_the_url():
    fake = _FakeVehicle()  # bound but silent
    url = f"udpout:127.0.0.1:{fake.port}"
    try:
        with pytest.raises(NoHeartbeat, match=url):
            VehicleLink(url, SITL).open(heartbeat_timeout_s=SHORT_TIMEOUT_S)
    finally:
        fake.close()


SILENT_S = 0.3


def test_a_silent_vehicle_is_noticed_by_its_heartbeat_age():
    """aa49d5a kept the last heartbeat forever: a SIGKILLed SITL went unnoticed for 600 s."""
    with FakeVehicle() as fake:
        link = VehicleLink(fake.url, ANY_STACK)
        link.open(heartbeat_timeout_s=5.0)
        try:
            assert link.heartbeat_age_s < 5.0
            fake.heartbeats = False
            while link.poll(0.2):  # read what was already on its way
                pass
            silent_since = time.monotonic()
            link.poll(SILENT_S)
            assert link.heartbeat_age_s >= time.monotonic() - silent_since
            assert link.status is not None  # the last state is still known, but old
            fake.heartbeats = True
            deadline = time.monotonic() + 5.0
            while link.heartbeat_age_s >= SILENT_S and time.monotonic() < deadline:
                link.poll(0.05)
            assert link.heartbeat_age_s < SILENT_S  # back
        finally:
            link.close()


def test_tlog_timestamps_come_from_the_supplied_clock(tmp_path):
    """Issue 16: in lockstep the tlog must read in vehicle time; aa49d5a used time.time()."""
    vehicle_epoch_s = [1_700_000_000.0]

    def vehicle_clock():
        vehicle_epoch_s[0] += 0.01
        return vehicle_epoch_s[0]

    tlog = tmp_path / "flight.tlog"
    with FakeVehicle() as fake:
        link = VehicleLink(fake.url, ANY_STACK, tlog_path=str(tlog), tlog_clock=vehicle_clock)
        link.open(heartbeat_timeout_s=5.0)
        link.close()
    reader = mavutil.mavlink_connection(str(tlog))
    stamps = []
    while (m := reader.recv_msg()) is not None:
        stamps.append(m._timestamp)
    reader.close()
    assert len(stamps) >= 2
    assert stamps == pytest.approx([1_700_000_000.0 + 0.01 * (i + 1) for i in range(len(stamps))],
                                   abs=1e-5)  # fmt: skip


def test_the_origin_is_read_back_when_the_set_is_not_answered():
    """ArduPilot answers SET_GPS_GLOBAL_ORIGIN with GPS_GLOBAL_ORIGIN only the first time
    after boot, never if GPS set the origin (this fake: never); REQUEST_MESSAGE 49 returns
    the current one.  aa49d5a waited for the set's answer: "no GPS_GLOBAL_ORIGIN within 3 s"."""
    origin = M.MAVLink_gps_global_origin_message(-353632610, 1491652300, 584000, 0)

    def ardupilot_origin(fake, cmd):
        if cmd.command == M.MAV_CMD_REQUEST_MESSAGE and int(cmd.param1) == 49:
            fake.ack(cmd)
            fake.send(origin)
            return True
        return False

    with FakeVehicle(autopilot=M.MAV_AUTOPILOT_ARDUPILOTMEGA, on_command=ardupilot_origin) as fake:
        link = VehicleLink(fake.url, ANY_STACK)
        link.open(heartbeat_timeout_s=5.0)
        try:
            link.set_origin()
            link.set_origin()  # the second time only the read-back answers
            sets = [m for m in fake.received if m.get_type() == "SET_GPS_GLOBAL_ORIGIN"]
            assert len(sets) == 2
        finally:
            link.close()
