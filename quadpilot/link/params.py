"""Parameter values on the wire: the two encodings of PARAM_VALUE / PARAM_SET.

Both messages carry every parameter in one float32 field, ``param_value``,
with its real type in ``param_type`` (MAV_PARAM_TYPE).  Stacks put an integer
there in one of two ways, and say which in AUTOPILOT_VERSION.capabilities:

* byte-wise (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, PX4): the
  integer's bytes, little-endian, in the float's four bytes — INT32 3 is the
  bit pattern 0x00000003, which read as a float is 4.2e-45.  This is the
  encoding the MAVLink parameter protocol specifies (mavlink-devguide
  ``services/parameter.md``; PX4 ``mavlink_parameters.cpp`` copies the
  ``param_union``).
* C cast (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST, ArduPilot): the
  integer converted to the nearest float, ``(float)value`` (ArduPilot
  ``GCS_Param.cpp`` sends ``vp->cast_to_float(type)``).

A stack that says neither is taken by its autopilot type
(``encoding_for_autopilot``).  Decoding reads the four raw bytes of the
field, not pymavlink's float: a float32 NaN pattern would come back with its
quiet bit set, changing the integer.  The same holds on the way out, so a
32-bit integer whose bytes are a signalling NaN cannot be sent byte-wise by
pymavlink (``ParamEncodingError``); no parameter of either stack has such a
value.
"""

from __future__ import annotations

import dataclasses
import math
import struct

from quadpilot.link.wire import mavlink as M

BYTEWISE, C_CAST = "bytewise", "c_cast"
# MAV_PARAM_TYPE -> (struct format of the value in the field's 4 bytes, is integer)
_FORMATS = {
    M.MAV_PARAM_TYPE_UINT8: "<B",
    M.MAV_PARAM_TYPE_INT8: "<b",
    M.MAV_PARAM_TYPE_UINT16: "<H",
    M.MAV_PARAM_TYPE_INT16: "<h",
    M.MAV_PARAM_TYPE_UINT32: "<I",
    M.MAV_PARAM_TYPE_INT32: "<i",
    M.MAV_PARAM_TYPE_REAL32: "<f",
}
_AUTOPILOT_ENCODING = {
    M.MAV_AUTOPILOT_PX4: BYTEWISE,
    M.MAV_AUTOPILOT_ARDUPILOTMEGA: C_CAST,
}


class ParamEncodingError(ValueError):
    """A value that cannot be decoded or encoded in the field (type, range)."""


@dataclasses.dataclass(frozen=True)
class ParamEncoding:
    """How a vehicle packs integers into ``param_value``, and how we know."""

    kind: str  # BYTEWISE | C_CAST
    source: str  # for people: "AUTOPILOT_VERSION capabilities", "autopilot type PX4", ...


@dataclasses.dataclass(frozen=True)
class ParamValue:
    """One parameter as the vehicle reported it: int for integer types, float for REAL32."""

    name: str
    value: int | float
    param_type: int  # MAV_PARAM_TYPE


def encoding_from_capabilities(capabilities: int) -> str | None:
    """The encoding AUTOPILOT_VERSION.capabilities declares (None: neither bit set)."""
    if capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE:
        return BYTEWISE
    if capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST:
        return C_CAST
    return None


def encoding_for_autopilot(autopilot: int | None) -> ParamEncoding:
    """The encoding of a stack that did not declare one: PX4 byte-wise, ArduPilot C cast,
    anything else byte-wise as the parameter protocol specifies."""
    kind = _AUTOPILOT_ENCODING.get(autopilot, BYTEWISE)
    name = M.enums["MAV_AUTOPILOT"][autopilot].name if autopilot in M.enums["MAV_AUTOPILOT"] \
        else f"MAV_AUTOPILOT {autopilot}"  # fmt: skip
    why = "" if autopilot in _AUTOPILOT_ENCODING else ", the parameter protocol's default"
    return ParamEncoding(kind, f"autopilot type {name}{why}")


def type_name(param_type: int) -> str:
    entry = M.enums["MAV_PARAM_TYPE"].get(param_type)
    return entry.name.removeprefix("MAV_PARAM_TYPE_") if entry else f"type {param_type}"


def _format(param_type: int) -> str:
    fmt = _FORMATS.get(param_type)
    if fmt is None:
        raise ParamEncodingError(f"MAV_PARAM_TYPE {type_name(param_type)} does not fit "
                                 "PARAM_VALUE's 4 bytes (PARAM_EXT carries it)")  # fmt: skip
    return fmt


def decode(field: bytes, param_type: int, encoding: str) -> int | float:
    """The value in ``field`` (the 4 raw bytes of ``param_value``, little-endian)."""
    fmt = _format(param_type)
    (as_float,) = struct.unpack("<f", field)
    if param_type == M.MAV_PARAM_TYPE_REAL32:
        return float(as_float)
    if encoding == C_CAST:
        if not math.isfinite(as_float):
            raise ParamEncodingError(f"{type_name(param_type)} sent as {as_float}")
        return int(round(as_float))
    size = struct.calcsize(fmt)
    (value,) = struct.unpack(fmt, field[:size])
    return int(value)


def encode(value: float, param_type: int, encoding: str) -> float:
    """The float to put in PARAM_SET.param_value for ``value`` of ``param_type``."""
    fmt = _format(param_type)
    if param_type == M.MAV_PARAM_TYPE_REAL32:
        return float(value)
    if not float(value).is_integer():
        raise ParamEncodingError(f"{value!r} is not an integer ({type_name(param_type)})")
    integer = int(value)
    try:
        raw = struct.pack(fmt, integer)
    except struct.error:
        raise ParamEncodingError(f"{integer} out of range for {type_name(param_type)}") from None
    if encoding == C_CAST:
        return float(integer)
    (as_float,) = struct.unpack("<f", raw.ljust(4, b"\0"))
    if struct.pack("<f", as_float) != raw.ljust(4, b"\0"):
        raise ParamEncodingError(f"{integer} ({type_name(param_type)}) is a float32 NaN pattern "
                                 "that pymavlink cannot send byte-wise")  # fmt: skip
    return as_float


def raw_value_field(msg) -> bytes:
    """The 4 bytes of PARAM_VALUE.param_value as sent (offset 0 of the payload).

    MAVLink 2 trims trailing zero bytes of a payload, so a short payload is
    padded back with zeros.
    """
    buf = bytes(msg.get_msgbuf())
    header_len = M.HEADER_LEN_V2 if buf[0] == M.PROTOCOL_MARKER_V2 else M.HEADER_LEN_V1
    payload_len = buf[1]
    return buf[header_len : header_len + min(payload_len, 4)].ljust(4, b"\0")
