"""quadpilot.link.decode gives pymavlink's own message for every message of the dialect,
and leaves every other datagram to pymavlink's parser."""

import random

import pytest

from quadpilot.link.decode import decode_packet
from quadpilot.link.signing import SigningKey
from quadpilot.link.wire import mavlink as M


def _codec():
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.robust_parsing = True
    return mav


class _Payload(M.MAVLink_message):
    """Random payload bytes of a message id, framed by pymavlink."""

    def __init__(self, cls, payload: bytes):
        super().__init__(cls.id, cls.msgname)
        self._raw, self._extra = payload, cls.crc_extra

    def pack(self, mav, force_mavlink1=False):
        return self._pack(mav, self._extra, self._raw, force_mavlink1)


def _same(ours, theirs):
    assert type(ours) is type(theirs)
    assert ours.get_fieldnames() == theirs.get_fieldnames()
    for name in theirs.get_fieldnames():
        assert repr(getattr(ours, name)) == repr(getattr(theirs, name)), name  # NaN-safe
    for attr in ("_msgbuf", "_payload", "_crc", "_signed", "_link_id"):
        assert getattr(ours, attr) == getattr(theirs, attr), attr
    assert vars(ours.get_header()) == vars(theirs.get_header())


def test_every_message_of_the_dialect_decodes_as_pymavlink_decodes_it():
    rng = random.Random(7)
    sender = _codec()
    for _, cls in sorted(M.mavlink_map.items()):
        for trial in range(3):
            size = cls.unpacker.size
            payload = bytes(rng.getrandbits(8) for _ in range(size))
            if trial == 2:  # trailing zeros cut on the wire
                payload = payload[: size // 2] + bytes(size - size // 2)
            sender.seq = rng.randrange(256)
            data = _Payload(cls, payload).pack(sender)
            ours, theirs = _codec(), _codec()
            msg = decode_packet(ours, data)
            assert msg is not None, cls.msgname
            _same(msg, theirs.parse_buffer(data)[0])
            assert ours.total_packets_received == theirs.total_packets_received == 1
            assert ours.total_bytes_received == theirs.total_bytes_received == len(data)


def _signed_codec():
    mav = _codec()
    mav.signing.secret_key = SigningKey(bytes(32), "test").secret
    mav.signing.sign_outgoing = True
    return mav


ATTITUDE = M.MAVLink_attitude_message(5, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    "data, receiver",
    [
        (ATTITUDE.pack(_codec()) * 2, _codec),  # two packets
        (ATTITUDE.pack(_codec())[:-1], _codec),  # truncated
        (ATTITUDE.pack(_codec())[:-2] + b"\0\0", _codec),  # bad CRC
        (b"\x01" + ATTITUDE.pack(_codec()), _codec),  # garbage first
        (ATTITUDE.pack(_codec(), force_mavlink1=True), _codec),  # MAVLink 1
        (ATTITUDE.pack(_signed_codec()), _signed_codec),  # signed
        (ATTITUDE.pack(_codec()), _signed_codec),  # unsigned, signing on: refused
        (_Payload(type("X", (), {"id": 60000, "msgname": "X", "crc_extra": 0}), b"\1")
         .pack(_codec()), _codec),  # outside the dialect
    ],
)  # fmt: skip
def test_anything_but_one_plain_packet_is_left_to_pymavlink(data, receiver):
    assert decode_packet(receiver(), data) is None
