"""MAVLink FTP on the px4 personality: PX4's replies for a vehicle without files
(sitl/ftp.py), over the SITL's real UDP link."""

import pytest

from sitl import ftp
from sitl.client import CLIENT_SYSTEM_ID, ClientTimeout
from sitl.wire import mavlink as M

CLIENT_COMPONENT = 0  # sitl.client's encoder


def _request(opcode: int, seq: int, data: bytes = b"", session: int = 0, size=None,
             target_component: int = 1):  # fmt: skip
    size = len(data) if size is None else size
    payload = (ftp.HEADER.pack(seq, session, opcode, size, 0, 0, 0, 0) + data).ljust(251, b"\0")
    return M.MAVLink_file_transfer_protocol_message(0, 1, target_component, list(payload))


def _ask(client, request, timeout_s: float = 5.0):
    """The FILE_TRANSFER_PROTOCOL reply: (seq, session, opcode, size, req_opcode, data)."""
    client.send(request)
    reply = client.wait("FILE_TRANSFER_PROTOCOL", timeout_s)
    assert (reply.target_system, reply.target_component) == (CLIENT_SYSTEM_ID, CLIENT_COMPONENT)
    assert reply.get_srcSystem() == 1 and reply.get_srcComponent() == 1
    payload = bytes(reply.payload)
    seq, session, opcode, size, req_opcode, _b, _p, _o = ftp.HEADER.unpack_from(payload)
    return seq, session, opcode, size, req_opcode, payload[ftp.HEADER.size :][:size]


@pytest.mark.parametrize(
    "opcode, data, error",
    [
        (ftp.OPEN_RO, b"@PARAM/param.pck", ftp.FILE_NOT_FOUND),  # MAVProxy's param fetch
        (ftp.LIST, b"/", ftp.FILE_NOT_FOUND),
        (ftp.LIST_WITH_TIME, b"/fs/microsd/log", ftp.FILE_NOT_FOUND),
        (ftp.CRC32, b"/etc/extras/component_general.json.xz", ftp.FILE_NOT_FOUND),
        (ftp.CREATE, b"/fs/microsd/x.txt", ftp.FILE_PROTECTED),
        (ftp.REMOVE, b"/fs/microsd/x.txt", ftp.FILE_PROTECTED),
        (ftp.READ, b"", ftp.INVALID_SESSION),
        (ftp.BURST, b"", ftp.INVALID_SESSION),
        (ftp.TERMINATE, b"", ftp.INVALID_SESSION),
        (99, b"", ftp.UNKNOWN_COMMAND),
    ],
)
def test_each_request_is_refused_with_px4s_error_code(realtime_sitl, opcode, data, error):
    with realtime_sitl("px4") as (_server, client, _url):
        seq, _session, kind, size, req_opcode, body = _ask(client, _request(opcode, 41, data))
    assert (seq, kind, size, req_opcode, body) == (42, ftp.NAK, 1, opcode, bytes([error]))


def test_reset_and_the_no_op_are_acknowledged_and_a_resend_gets_the_same_reply(realtime_sitl):
    with realtime_sitl("px4") as (_server, client, _url):
        assert _ask(client, _request(ftp.RESET, 7)) == (8, 0, ftp.ACK, 0, ftp.RESET, b"")
        assert _ask(client, _request(ftp.NONE, 65535, b"ab")) == (0, 0, ftp.ACK, 2, ftp.NONE, b"ab")
        first = _ask(client, _request(ftp.OPEN_RO, 9, b"/missing", session=3))
        assert first == _ask(client, _request(ftp.OPEN_RO, 9, b"/missing", session=3))
        assert first[1] == 3  # the session field comes back as it went


def test_a_size_beyond_the_data_field_is_invalid(realtime_sitl):
    with realtime_sitl("px4") as (_server, client, _url):
        reply = _ask(client, _request(ftp.OPEN_RO, 1, b"/x", size=ftp.MAX_DATA + 1))
    assert reply[2:] == (ftp.NAK, 1, ftp.OPEN_RO, bytes([ftp.INVALID_DATA_SIZE]))


def test_a_request_for_another_component_or_a_stack_without_ftp_is_not_answered(realtime_sitl):
    with realtime_sitl("px4") as (_server, client, _url):
        client.send(_request(ftp.OPEN_RO, 1, b"/x", target_component=100))
        with pytest.raises(ClientTimeout):
            client.wait("FILE_TRANSFER_PROTOCOL", 1.0)
    with realtime_sitl("generic") as (_server, client, _url):
        client.send(_request(ftp.OPEN_RO, 1, b"/x"))
        with pytest.raises(ClientTimeout):
            client.wait("FILE_TRANSFER_PROTOCOL", 1.0)
