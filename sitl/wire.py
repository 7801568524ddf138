"""The MAVLink 2 dialect the SITL speaks, imported in one place.

``MAVLINK20=1`` is set before anything imports pymavlink's mavutil, so a
client in the same process (tests, the benchmark) speaks MAVLink 2 too.  The
dialect is ardupilotmega (a superset of common), read through the v2.0
generated module.  Real stacks also send messages outside it (PX4: id 8
LINK_NODE_STATUS and id 411 CURRENT_EVENT_SEQUENCE); ``RawMessage`` frames
those from their payload and CRC extra, so a client with this dialect sees
them as UNKNOWN_<id>, as it would from the real stack.
"""

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402


def codec(system_id: int, component_id: int) -> mavlink.MAVLink:
    """An encoder/decoder that never raises on bad bytes (bad data becomes a message)."""
    mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    mav.robust_parsing = True
    return mav


def _frame_stripped(self, mav, crc_extra: int, payload: bytes, force_mavlink1: bool = False):
    """pymavlink's framing of a payload whose trailing zeros are already cut (MAVLink 2)."""
    if not force_mavlink1:
        payload = payload.rstrip(b"\0") or payload[:1]
    return mavlink.MAVLink_message._pack(self, mav, crc_extra, payload, force_mavlink1)


def pack(msg, mav: mavlink.MAVLink) -> bytes:
    """``msg.pack(mav)`` byte for byte, faster: MAVLink 2 cuts a payload's trailing zeros,
    which pymavlink does one byte per Python loop (184 bytes of TRUTH's unused array);
    here ``bytes.rstrip`` cuts them before pymavlink frames, checksums and signs."""
    msg._pack = _frame_stripped.__get__(msg)  # shadows the class's framing for this call
    try:
        return msg.pack(mav)
    finally:
        del msg._pack


class RawMessage(mavlink.MAVLink_message):
    """A message outside the dialect: id, name, packed payload and CRC extra."""

    def __init__(self, msg_id: int, name: str, payload: bytes, crc_extra: int):
        super().__init__(msg_id, name)
        self._raw_payload = payload
        self._crc_extra = crc_extra

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self._crc_extra, self._raw_payload, force_mavlink1=force_mavlink1)


__all__ = ["RawMessage", "codec", "mavlink", "pack"]
