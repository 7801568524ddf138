"""Vision only from the vision system, never the flight controller's own estimate.

At aa49d5a the vision id defaulted to the vehicle's: the FC's ODOMETRY (its
LOCAL_NED estimate) was taken as vision and rejected ≈ 100 times a second as
"bad timestamps", while vision from the motion-capture component (1, 197),
which real stacks forward, was dropped as foreign without a word.
"""

import logging
import math
import time

import pytest
from fake_vehicle import ANY_STACK, FakeVehicle, poll_until

from quadpilot.link.connection import LinkError, VehicleLink
from quadpilot.link.wire import mavlink as M

OPEN_S = 5.0
VIO, OTHER = (1, M.MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY), (1, 198)
BURST = 50


def _vision(t_us):
    return M.MAVLink_vision_position_estimate_message(t_us, 1.0, 2.0, -3.0, 0, 0, 0)


def _fc_odometry(t_us):
    return M.MAVLink_odometry_message(t_us, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_NED,
                                      0, 0, 0, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0,
                                      [0] * 21, [0] * 21, 0, 0, 0)  # fmt: skip


def _types(msgs, exclude=("HEARTBEAT",)):
    return [(m.get_type(), m.get_srcComponent()) for m in msgs if m.get_type() not in exclude]


def test_default_source_is_the_vision_component_not_the_fc():
    with FakeVehicle() as fake:
        link = VehicleLink(fake.url, ANY_STACK)
        link.open(heartbeat_timeout_s=OPEN_S)
        try:
            fake.send(_fc_odometry(1000))  # the FC's estimate
            fake.send(M.MAVLink_local_position_ned_message(1, 0, 0, -1, 0, 0, 0))
            fake.send(_vision(2000), src=VIO)
            fake.send(_vision(3000), src=OTHER)  # a second vision sender: not mixed in
            got = poll_until(link, lambda: link.stats.vision_other_source >= 1)
            assert _types(got) == [("LOCAL_POSITION_NED", 1), ("VISION_POSITION_ESTIMATE", 197)]
            assert link.vision_id == VIO
            assert link.stats.vision_from_fc == 1 and link.stats.vision_other_source == 1
        finally:
            link.close()


def test_vision_from_an_unconfigured_id_is_counted_and_named_once_a_second(caplog):
    with FakeVehicle() as fake:
        link = VehicleLink(fake.url, ANY_STACK, vision_id=VIO)
        link.open(heartbeat_timeout_s=OPEN_S)
        try:
            with caplog.at_level(logging.WARNING, logger="quadpilot.link"):
                started = time.monotonic()
                for i in range(BURST):
                    fake.send(_vision(1000 + i), src=OTHER)
                got = poll_until(link, lambda: link.stats.vision_other_source >= BURST)
                elapsed_s = time.monotonic() - started
            assert not [m for m in got if m.get_type() == "VISION_POSITION_ESTIMATE"]
            assert link.stats.vision_other_source == BURST
            named = [r for r in caplog.records if "--vision-id 1,198" in r.getMessage()]
            assert 1 <= len(named) <= 1 + math.ceil(elapsed_s)  # one line a second at most
        finally:
            link.close()


def test_the_fc_cannot_be_configured_as_the_vision_source():
    """A one-line LinkError from open(), before any socket: ``--vision-id 1,1`` is a mistake."""
    link = VehicleLink("udpout:127.0.0.1:9", ANY_STACK, vision_id=(1, 1))
    with pytest.raises(LinkError, match="197"):
        link.open(heartbeat_timeout_s=0.1)
    assert link._conn is None
