"""MAVLink 2 signing keys: the 32-byte secret, read from a file, never printed.

MAVLink 2 signs each packet with the first 48 bits of
SHA-256(secret key + header + payload + CRC + link id + timestamp); the key
is 32 bytes (mavlink-devguide ``guide/message_signing.md``).  A key file
holds those 32 bytes in one of two forms:

* exactly 32 bytes of binary, e.g. ``head -c 32 /dev/urandom > key``;
* 64 hexadecimal digits (one line, surrounding whitespace ignored), e.g.
  ``python -c "import secrets; print(secrets.token_hex(32))" > key``.

Anything else is a one-line ``SigningKeyError`` that names the file and its
size, never its content.  ``SigningKey`` keeps the bytes out of ``repr`` so
the key cannot reach a log by accident.
"""

from __future__ import annotations

import dataclasses
import hashlib
import string
import struct

from quadpilot.errors import UserError

KEY_BYTES = 32
MAX_FILE_BYTES = 4 * KEY_BYTES  # hex with generous whitespace
INVALID_SIGNATURE = "Invalid signature"  # pymavlink's BAD_DATA reason for a refused packet
_MAVLINK2_MARKER = 0xFD
_SIGNED_FLAG = 0x01  # MAVLINK_IFLAG_SIGNED in the incompatibility flags
SIGNATURE_BYTES = 6
NEW_STREAM_SLACK = 6000 * 1000  # a new stream may start up to 60 s (10 µs units) behind us


class SigningKeyError(UserError):
    """A key file that cannot be read or is not a 32-byte key."""


@dataclasses.dataclass(frozen=True)
class SigningKey:
    secret: bytes = dataclasses.field(repr=False)
    origin: str = "key"  # where it came from, for people (a path), never the bytes

    def __post_init__(self):
        if len(self.secret) != KEY_BYTES:
            raise SigningKeyError(f"{self.origin}: a signing key is {KEY_BYTES} bytes, "
                                  f"got {len(self.secret)}")  # fmt: skip


def load_signing_key(path: str) -> SigningKey:
    """The key in file ``path`` (32 raw bytes or 64 hex digits)."""
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise SigningKeyError(f"signing key {path}: {exc.strerror}") from None
    if len(data) > MAX_FILE_BYTES:
        raise SigningKeyError(f"signing key {path}: more than {MAX_FILE_BYTES} bytes, not a key")
    if len(data) == KEY_BYTES:
        return SigningKey(data, path)
    text = data.strip()
    if len(text) == 2 * KEY_BYTES and all(chr(c) in string.hexdigits for c in text):
        return SigningKey(bytes.fromhex(text.decode("ascii")), path)
    raise SigningKeyError(f"signing key {path}: {len(data)} bytes; expected {KEY_BYTES} bytes "
                          f"of binary or {2 * KEY_BYTES} hex digits")  # fmt: skip


def refusal_kind(packet: bytes) -> str:
    """Why signing refused a packet (the bytes of pymavlink's "Invalid signature"
    BAD_DATA): "bad_signature" if it carries a signature (another key, or a replayed
    timestamp), "unsigned" if it carries none."""
    signed = len(packet) > 2 and packet[0] == _MAVLINK2_MARKER and packet[2] & _SIGNED_FLAG
    return "bad_signature" if signed else "unsigned"


def check_signature(signing, packet, src_system: int, src_component: int) -> bool:
    """Is a signed packet ours and new?  ``signing`` is a pymavlink ``MAVLinkSigning``.

    pymavlink's ``MAVLink.check_signature`` in the MAVLink C library's order
    (``mavlink_signature_check``): the signature first, then the stream's
    timestamp, recorded only for a packet that passed.  pymavlink (2.4.50)
    records the timestamp before comparing signatures, so one wrongly signed
    packet with a far-future timestamp under a sender's ids would lock that
    sender out.  Install it on a codec with ``mav.check_signature =
    functools.partial(check_signature, mav.signing)``.
    """
    digest = hashlib.sha256(signing.secret_key + bytes(packet[:-SIGNATURE_BYTES])).digest()
    if digest[:SIGNATURE_BYTES] != bytes(packet[-SIGNATURE_BYTES:]):
        return False
    low, high = struct.unpack("<IH", bytes(packet[-12:-6]))
    timestamp = low + (high << 32)
    stream = (packet[-13], src_system, src_component)  # (link id, system, component)
    last = signing.stream_timestamps.get(stream)
    if last is not None and timestamp <= last:
        return False  # replayed or out of order
    if last is None and timestamp + NEW_STREAM_SLACK < signing.timestamp:
        return False  # a new stream starting in the past: a recording replayed
    signing.stream_timestamps[stream] = timestamp
    signing.timestamp = max(signing.timestamp, timestamp)
    return True
