"""One MAVLink packet in a UDP datagram, decoded to pymavlink's own message, faster.

pymavlink's ``parse_buffer`` runs its byte-stream state machine and a generic
decode that works out each message's field order, arrays and strings anew:
10–17 µs a message here, with four or five messages a tick on both ends of a
lockstep flight.  A UDP datagram holds whole packets, and nearly always one,
so ``decode_packet`` takes that case — exactly one unsigned MAVLink 2 packet
of a message in the dialect with a good CRC — with each message type's layout
worked out once, and builds the message through its pymavlink class with the
attributes pymavlink's decode sets.  Anything else (several packets, MAVLink
1, signing, a bad CRC, an unknown id, garbage) is left to pymavlink's parser
(None), which makes its own messages and errors.
"""

from __future__ import annotations

from quadpilot.link.wire import mavlink as M

_HEADER_LEN = 10  # MAVLink 2
_FRAMING_LEN = _HEADER_LEN + 2  # header and CRC, unsigned
_layouts: dict[int, tuple | None] = {}


def _layout(msg_id: int) -> tuple | None:
    """(class, struct, payload size, fields) of a message id, None outside the dialect.
    ``fields``: per constructor argument, (index into the unpacked tuple, array
    length or 0 for a scalar, is text), as pymavlink's decode reads them."""
    cls = M.mavlink_map.get(msg_id)
    if cls is None:
        return None
    zeros = cls.unpacker.unpack(bytes(cls.unpacker.size))
    fields = []
    for order in cls.orders:
        start = sum(cls.lengths[:order])
        text = isinstance(zeros[start], bytes)
        length = cls.lengths[order]
        fields.append((start, 0 if length == 1 or text else length, text))
    return cls, cls.unpacker, cls.unpacker.size, tuple(fields)


def decode_packet(mav: M.MAVLink, data: bytes):
    """The message of a datagram that is one unsigned MAVLink 2 packet with a good CRC,
    as ``mav.parse_buffer(data)[0]`` makes it (its counters too); None for anything
    else: pymavlink's parser decides those."""
    n = len(data)
    # data[2]: incompat_flags (0: unsigned); a signing codec refuses unsigned packets.
    if n < _FRAMING_LEN or data[0] != M.PROTOCOL_MARKER_V2 or data[2] != 0 or (
            n != data[1] + _FRAMING_LEN) or mav.signing.secret_key is not None or (
            mav.callback is not None):  # fmt: skip
        return None
    msg_id = data[7] | data[8] << 8 | data[9] << 16
    layout = _layouts[msg_id] if msg_id in _layouts else _layouts.setdefault(
        msg_id, _layout(msg_id))  # fmt: skip
    if layout is None:
        return None
    cls, unpacker, size, fields = layout
    buf = bytearray(data)
    crc = data[-2] | data[-1] << 8
    if M.x25crc(buf[1:-2] + bytes((cls.crc_extra,))).crc != crc:
        return None
    payload = buf[_HEADER_LEN:-2]
    if len(payload) < size:
        payload += bytes(size - len(payload))  # MAVLink 2 cut trailing zeros
    values = unpacker.unpack(payload[:size])
    args = []
    for start, length, text in fields:
        if length:
            args.append(list(values[start : start + length]))
        elif text:
            args.append(values[start].rstrip(b"\x00"))
        else:
            args.append(values[start])
    try:
        msg = cls(*args)
    except Exception:  # pymavlink's decode makes such a packet bad data: let it
        return None
    msg._signed = False
    msg._msgbuf = buf
    msg._payload = buf[6:-2]
    msg._crc = crc
    msg._header = M.MAVLink_header(msg_id, 0, data[3], data[1], data[4], data[5], data[6])
    mav.total_bytes_received += n
    mav.total_packets_received += 1
    return msg
