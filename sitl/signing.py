"""MAVLink 2 signing on the vehicle's links: sign what goes out, refuse what is not ours.

With a key (``--signing-key``, quadpilot/link/signing.py reads the file),
every packet the vehicle sends is signed (link id 0, timestamps in 10 µs
since 2015-01-01 from the wall clock, +1 per packet, as pymavlink's mavutil
``setup_signing`` starts them) and every packet in must carry a valid
signature.  Unsigned packets are accepted only for RADIO_STATUS and RADIO,
the two messages ArduPilot's ``accept_unsigned_callback`` lets through
(libraries/GCS_MAVLink/GCS_Signing.cpp: a radio injects them and cannot
sign); everything else unsigned, including a HEARTBEAT from an unknown
sender, is refused and counted, because an unsigned heartbeat is exactly
what an attacker would send first.  (The sender still receives the
telemetry: signing authenticates, it does not hide.)

The MAVLink C library checks a signature before it records the stream's
timestamp; pymavlink (2.4.50) records it first, so one wrongly signed packet
with a far-future timestamp under another sender's ids would lock that
sender out.  ``SigningCodec`` checks the signature first, as the C library.
"""

from __future__ import annotations

import hashlib
import time

from quadpilot.link.signing import SigningKey
from sitl.wire import mavlink

ACCEPT_UNSIGNED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS, mavlink.MAVLINK_MSG_ID_RADIO})
_EPOCH_2015_S = 1420070400
_NEW_STREAM_SLACK = 6000 * 1000  # a new stream may start up to 60 s (10 µs units) behind us
SIGNATURE_BYTES = 6


def signing_timestamp(now_s: float | None = None) -> int:
    """MAVLink's signing clock: 10 µs units since 2015-01-01 GMT."""
    now_s = time.time() if now_s is None else now_s
    return int(max(now_s - _EPOCH_2015_S, 0.0) * 100_000)


def _accept_unsigned(mav, msg_id: int) -> bool:
    return msg_id in ACCEPT_UNSIGNED


class SigningCodec(mavlink.MAVLink):
    """pymavlink's codec with the C library's order: signature, then timestamp."""

    def check_signature(self, msgbuf, srcSystem: int, srcComponent: int) -> bool:
        h = hashlib.new("sha256")
        h.update(self.signing.secret_key)
        h.update(msgbuf[:-SIGNATURE_BYTES])
        if h.digest()[:SIGNATURE_BYTES] != msgbuf[-SIGNATURE_BYTES:]:
            return False
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        stream = (msgbuf[-13], srcSystem, srcComponent)
        last = self.signing.stream_timestamps.get(stream)
        if last is not None and timestamp <= last:
            return False  # a replay, or out of order
        if last is None and timestamp + _NEW_STREAM_SLACK < self.signing.timestamp:
            return False  # a new stream starting in the past: a recorded one replayed
        self.signing.stream_timestamps[stream] = timestamp
        self.signing.timestamp = max(self.signing.timestamp, timestamp)
        return True


def signing_codec(system_id: int, component_id: int, key: SigningKey) -> SigningCodec:
    """As ``sitl.wire.codec`` (never raises on bad bytes), signing with ``key``."""
    mav = SigningCodec(None, srcSystem=system_id, srcComponent=component_id)
    mav.robust_parsing = True
    mav.signing.secret_key = key.secret
    mav.signing.sign_outgoing = True
    mav.signing.link_id = 0
    mav.signing.timestamp = signing_timestamp()
    mav.signing.allow_unsigned_callback = _accept_unsigned
    return mav
