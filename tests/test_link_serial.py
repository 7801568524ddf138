"""The link over a serial port: a pseudo-terminal pair, the fake vehicle on the master end.

``--connect /dev/ttyX,BAUD`` goes through pymavlink's serial connection,
which needs pyserial; at aa49d5a pyserial was not a dependency, so a serial
URL failed with "No module named 'serial'".
"""

import pytest
from fake_vehicle import ANY_STACK, FakeVehicle

from quadpilot.link.connection import LinkError, VehicleLink
from quadpilot.link.wire import mavlink as M

OPEN_S = 5.0
BAUD = 921600
INT32 = M.MAV_PARAM_TYPE_INT32
BYTEWISE_CAPS = M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE


def test_heartbeats_a_command_and_a_parameter_over_a_pty():
    px4 = {"autopilot": M.MAV_AUTOPILOT_PX4, "capabilities": BYTEWISE_CAPS}
    with FakeVehicle(
        transport="pty", baud=BAUD, params={"EKF2_EV_CTRL": (3, INT32)}, **px4
    ) as fake:
        assert fake.url.startswith("/dev/") and fake.url.endswith(f",{BAUD}")
        link = VehicleLink(fake.url, ANY_STACK)
        link.open(heartbeat_timeout_s=OPEN_S)
        try:
            assert link.autopilot == M.MAV_AUTOPILOT_PX4 and link.heartbeat_age_s < OPEN_S
            assert link.local_address is None  # not a socket
            assert link.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
            assert link.read_param("EKF2_EV_CTRL") == 3
            heard = {m.get_type() for m in fake.received}
            assert {"HEARTBEAT", "COMMAND_LONG", "PARAM_REQUEST_READ"} <= heard
        finally:
            link.close()


def test_a_missing_serial_device_is_a_clear_error():
    with pytest.raises(LinkError, match="/dev/ttyQP_MISSING"):
        VehicleLink("/dev/ttyQP_MISSING,57600", ANY_STACK).open(heartbeat_timeout_s=0.1)
