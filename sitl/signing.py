"""MAVLink 2 signing on the vehicle's links: sign what goes out, refuse what is not ours.

With a key (``--signing-key``, quadpilot/link/signing.py reads the file),
every packet the vehicle sends is signed (link id 0, timestamps in 10 µs
since 2015-01-01 from the wall clock, +1 per packet, as pymavlink's mavutil
``setup_signing`` starts them) and every packet in must carry a valid
signature, checked in the MAVLink C library's order
(quadpilot.link.signing.check_signature).  Unsigned packets are accepted
only for RADIO_STATUS and RADIO, the two messages ArduPilot's
``accept_unsigned_callback`` lets through (libraries/GCS_MAVLink/
GCS_Signing.cpp: a radio injects them and cannot sign); everything else
unsigned, including a HEARTBEAT from an unknown sender, is refused and
counted, because an unsigned heartbeat is what an attacker would send
first.  (The sender still receives the telemetry: signing authenticates, it
does not hide.)

SETUP_SIGNING (MAVLink's key provisioning) is taken as ArduPilot takes it
(GCS_Signing.cpp ``handle_setup_signing``): the new key and initial
timestamp at once on every link; an all-zero key with timestamp 0 turns
signing off.  With signing on it can only come signed with the current key;
the command-source policy (sitl/authority.py) limits it to the controlling
system either way.
"""

from __future__ import annotations

import functools
import time

from quadpilot.link.signing import SigningKey, check_signature
from sitl.wire import codec, mavlink

ACCEPT_UNSIGNED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS, mavlink.MAVLINK_MSG_ID_RADIO})
_EPOCH_2015_S = 1420070400


def signing_timestamp(now_s: float | None = None) -> int:
    """MAVLink's signing clock: 10 µs units since 2015-01-01 GMT."""
    now_s = time.time() if now_s is None else now_s
    return int(max(now_s - _EPOCH_2015_S, 0.0) * 100_000)


def _accept_unsigned(mav, msg_id: int) -> bool:
    return msg_id in ACCEPT_UNSIGNED


def signing_codec(system_id: int, component_id: int, key: SigningKey) -> mavlink.MAVLink:
    """As ``sitl.wire.codec`` (never raises on bad bytes), signing with ``key``."""
    mav = codec(system_id, component_id)
    use_key(mav, key)
    return mav


def use_key(mav: mavlink.MAVLink, key: SigningKey | None, timestamp: int = 0) -> None:
    """Sign and check with ``key`` from now on (None: neither), the signing clock at
    ``timestamp`` or the wall clock, whichever is later; streams seen stay known, so
    their old packets stay refused."""
    if key is None:
        mav.signing.secret_key = None
        mav.signing.sign_outgoing = False
        mav.signing.allow_unsigned_callback = None
        return
    mav.signing.secret_key = key.secret
    mav.signing.sign_outgoing = True
    mav.signing.link_id = 0
    mav.signing.timestamp = max(mav.signing.timestamp, timestamp, signing_timestamp())
    mav.signing.allow_unsigned_callback = _accept_unsigned
    mav.check_signature = functools.partial(check_signature, mav.signing)
