"""MAVLink FTP (FILE_TRANSFER_PROTOCOL) answered as PX4's mavlink_ftp.cpp answers it,
on a simulated vehicle that keeps no files.

PX4 advertises MAV_PROTOCOL_CAPABILITY_FTP, and clients use it: MAVProxy's param
module opens ``@PARAM/param.pck`` at connect time before it falls back to
PARAM_REQUEST_LIST; MAVSDK's and ground stations' FTP clients list and read files.
Unanswered, each waits out its retries; answered as PX4 answers a path that does
not exist, each moves on at once.  What a real PX4 would list or serve (its logs,
its parameter files) is not simulated, so every request gets PX4's reply for a
vehicle without files (MavlinkFTP::_process_request and the _work* handlers):

* open for reading, list, CRC32 of a path: NAK FileNotFound (PX4 maps a failed
  stat/open/opendir with ENOENT to kErrFileNotFound);
* create, open for writing, write-side operations (remove, rename, truncate,
  mkdir, rmdir): NAK FileProtected, PX4's answer for a path it does not let a
  client write (_validatePathIsWritable) — there is nowhere to write;
* read, burst read, write, terminate: NAK InvalidSession (no session is ever open);
* reset sessions: ACK; the no-op: ACK echoing its data; any other opcode: NAK
  UnknownCommand; a size beyond the 239-byte data field: NAK InvalidDataSize.

The reply carries the request's sequence number plus one, the request's opcode
in ``req_opcode`` and the error code as its one data byte, addressed to the
requester.  Every reply depends on the request alone, so a resent request gets
the same reply, as PX4's last-reply cache gives it.
"""

from __future__ import annotations

import struct

from sitl.wire import mavlink as M

HEADER = struct.Struct("<HBBBBBBI")  # seq, session, opcode, size, req_opcode, burst, pad, offset
MAX_DATA = 251 - HEADER.size  # 239: the payload after the header

ACK, NAK = 128, 129
# Opcodes (MAVLink FTP, PX4's kCmd*)
NONE, TERMINATE, RESET, LIST, OPEN_RO, READ, CREATE, WRITE, REMOVE = 0, 1, 2, 3, 4, 5, 6, 7, 8
MKDIR, RMDIR, OPEN_WO, TRUNCATE, RENAME, CRC32, BURST, LIST_WITH_TIME = (
    9, 10, 11, 12, 13, 14, 15, 16)  # fmt: skip
# Error codes (PX4's ErrorCode)
INVALID_DATA_SIZE, INVALID_SESSION, UNKNOWN_COMMAND, FILE_PROTECTED, FILE_NOT_FOUND = (
    3, 4, 7, 9, 10)  # fmt: skip

_ERROR = {
    **dict.fromkeys((OPEN_RO, LIST, LIST_WITH_TIME, CRC32), FILE_NOT_FOUND),
    **dict.fromkeys((CREATE, OPEN_WO, REMOVE, RENAME, TRUNCATE, MKDIR, RMDIR), FILE_PROTECTED),
    **dict.fromkeys((READ, BURST, WRITE, TERMINATE), INVALID_SESSION),
    **dict.fromkeys((NONE, RESET), None),
}


def px4_reply(msg, system_id: int, component_id: int):
    """PX4's FILE_TRANSFER_PROTOCOL reply to ``msg`` (None: not addressed to this
    component, as PX4 ignores it)."""
    if msg.target_system not in (0, system_id) or msg.target_component not in (0, component_id):
        return None
    payload = bytes(msg.payload)
    seq, session, opcode, size, _req, burst, pad, offset = HEADER.unpack_from(payload)
    error = INVALID_DATA_SIZE if size > MAX_DATA else _ERROR.get(opcode, UNKNOWN_COMMAND)
    if error is not None:
        data = bytes([error])
    else:  # the no-op leaves size and data as they came; a reset empties them
        data = payload[HEADER.size : HEADER.size + size] if opcode == NONE else b""
    header = HEADER.pack((seq + 1) % 65536, session, ACK if error is None else NAK, len(data),
                         opcode, burst, pad, offset)  # fmt: skip
    reply = (header + data).ljust(MAX_DATA + HEADER.size, b"\0")
    return M.MAVLink_file_transfer_protocol_message(
        0, msg.get_srcSystem(), msg.get_srcComponent(), list(reply)
    )
