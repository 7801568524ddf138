"""The messages the vehicle streams: which component sends them, their rate parameter.

Each stream has a rate parameter SR_<...>_HZ (0: off), in every personality
that has the stream; its default is the personality's (``stream_rates``), so
a stack that streams only what is asked (ArduPilot) starts with them at 0.
SET_MESSAGE_INTERVAL on a flight-controller stream sets the same parameter.
(Real stacks keep rates per link; the SITL keeps one rate per stream.)

Sources: ``fc`` streams come from the flight controller (component 1);
``vision`` streams from the vision system — its own component where the
personality has one (``Personality.vision_component``), otherwise sent as the
flight controller — and they are the ones delayed (VIS_LATENCY_MS) and
dropped (VIS_DROP_PCT).  ``attitude`` streams carry the attitude estimate:
they follow the personality's real-time timing grid and PX4's fresh-sample
rule for REQUEST_MESSAGE.  The emission order is this table's: ATTITUDE last,
so in lockstep it closes each tick.
"""

from __future__ import annotations

import dataclasses

from sitl.params import ParamSpec
from sitl.wire import mavlink as M

RATE_MAX_HZ = 1000.0
MSG_ID_LINK_NODE_STATUS = 8  # outside the ardupilotmega dialect (PX4 development.xml)
MSG_ID_CURRENT_EVENT_SEQUENCE = 411  # outside the ardupilotmega dialect (PX4 common.xml)


@dataclasses.dataclass(frozen=True)
class Stream:
    name: str  # the stream's name (the MAVLink message, or FC_ODOMETRY / VISION_HEARTBEAT)
    msg_id: int
    rate_param: str
    source: str = "fc"  # fc | vision
    sample: bool = False  # a vision sample: delayed and dropped
    attitude: bool = False  # the attitude estimate: timing grid, fresh-sample rule


STREAMS: tuple[Stream, ...] = (
    Stream("HEARTBEAT", M.MAVLINK_MSG_ID_HEARTBEAT, "SR_HB_HZ"),
    Stream("VISION_HEARTBEAT", M.MAVLINK_MSG_ID_HEARTBEAT, "SR_VHB_HZ", source="vision"),
    Stream("SYS_STATUS", M.MAVLINK_MSG_ID_SYS_STATUS, "SR_SYS_HZ"),
    Stream("EXTENDED_SYS_STATE", M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, "SR_ESTATE_HZ"),
    Stream("BATTERY_STATUS", M.MAVLINK_MSG_ID_BATTERY_STATUS, "SR_BATT_HZ"),
    Stream("SYSTEM_TIME", M.MAVLINK_MSG_ID_SYSTEM_TIME, "SR_STIME_HZ"),
    Stream("TIMESYNC", M.MAVLINK_MSG_ID_TIMESYNC, "SR_TSYNC_HZ"),
    Stream("LINK_NODE_STATUS", MSG_ID_LINK_NODE_STATUS, "SR_LINK_HZ"),
    Stream("CURRENT_EVENT_SEQUENCE", MSG_ID_CURRENT_EVENT_SEQUENCE, "SR_EVSEQ_HZ"),
    Stream("GPS_GLOBAL_ORIGIN", M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, "SR_ORIGIN_HZ"),
    Stream("HOME_POSITION", M.MAVLINK_MSG_ID_HOME_POSITION, "SR_HOME_HZ"),
    Stream("GLOBAL_POSITION_INT", M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, "SR_GPOS_HZ"),
    Stream("LOCAL_POSITION_NED", M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, "SR_LPOS_HZ"),
    Stream("FC_ODOMETRY", M.MAVLINK_MSG_ID_ODOMETRY, "SR_FODOM_HZ"),
    Stream("VFR_HUD", M.MAVLINK_MSG_ID_VFR_HUD, "SR_HUD_HZ"),
    Stream("ALTITUDE", M.MAVLINK_MSG_ID_ALTITUDE, "SR_ALT_HZ"),
    Stream("HIGHRES_IMU", M.MAVLINK_MSG_ID_HIGHRES_IMU, "SR_IMU_HZ"),
    Stream("VISION_POSITION_ESTIMATE", M.MAVLINK_MSG_ID_VISION_POSITION_ESTIMATE, "SR_VPOS_HZ",
           source="vision", sample=True),
    Stream("VISION_SPEED_ESTIMATE", M.MAVLINK_MSG_ID_VISION_SPEED_ESTIMATE, "SR_VSPD_HZ",
           source="vision", sample=True),
    Stream("ODOMETRY", M.MAVLINK_MSG_ID_ODOMETRY, "SR_ODOM_HZ", source="vision", sample=True),
    Stream("ATTITUDE_QUATERNION", M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, "SR_ATTQ_HZ",
           attitude=True),
    Stream("ATTITUDE", M.MAVLINK_MSG_ID_ATTITUDE, "SR_ATT_HZ", attitude=True),  # last: the tick
)  # fmt: skip
BY_NAME = {s.name: s for s in STREAMS}


def stream_params(rates: dict[str, float]) -> tuple[ParamSpec, ...]:
    """The SR_* rate parameters of the streams a personality has, with its default rates."""
    out = []
    for stream in STREAMS:
        if stream.name not in rates:
            continue
        who = "the vision system's" if stream.source == "vision" else "the"
        low = 0.1 if "HEARTBEAT" in stream.name else 0.0
        out.append(ParamSpec(stream.rate_param, rates[stream.name], low, RATE_MAX_HZ,
                             f"{who} {stream.name} rate, Hz (0 off)"))  # fmt: skip
    return tuple(out)
