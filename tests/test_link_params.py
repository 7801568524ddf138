"""Parameters as the stacks send them: PX4's byte-wise integers, ArduPilot's C cast.

The encodings are checked against closed forms (the bytes of the integer),
then over real UDP against a fake vehicle (``fake_vehicle``) that packs its
values with plain ``struct`` as PX4's ``param_union`` and ArduPilot's
``cast_to_float`` do.  At aa49d5a ``read_param`` returned ``float(param_value)``
for every type (EKF2_EV_CTRL = 3 read as 4.2e-45), had no ``set_param`` and
never asked the vehicle for its encoding.
"""

import logging
import struct

import pytest
from fake_vehicle import linked

from quadpilot.link import params
from quadpilot.link.connection import LinkError, ParamRefused
from quadpilot.link.wire import mavlink as M

OPEN_S = 5.0
BYTEWISE_CAPS = (
    M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
)
CCAST_CAPS = M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
INT32, INT16, INT8, UINT32, REAL32 = (M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_TYPE_INT16,
                                      M.MAV_PARAM_TYPE_INT8, M.MAV_PARAM_TYPE_UINT32,
                                      M.MAV_PARAM_TYPE_REAL32)  # fmt: skip


def _bits(value: float) -> bytes:
    return struct.pack("<f", value)


@pytest.mark.parametrize(
    ("raw", "ptype", "expected"),
    [
        (bytes([3, 0, 0, 0]), INT32, 3),
        (bytes([0xFE, 0xFF, 0, 0]), INT16, -2),  # the union's low two bytes
        (bytes([0xFF, 0xFF, 0xFF, 0xFF]), UINT32, 2**32 - 1),  # a NaN pattern, read exactly
        (bytes([0x9C, 0, 0, 0]), INT8, -100),
    ],
)
def test_bytewise_decode_is_the_integers_bytes(raw, ptype, expected):
    assert params.decode(raw, ptype, params.BYTEWISE) == expected


def test_encodings_round_trip_and_refuse_what_does_not_fit():
    for value, ptype in ((3, INT32), (-2, INT16), (-100, INT8), (70000, UINT32), (0.25, REAL32)):
        for enc in (params.BYTEWISE, params.C_CAST):
            field = params.encode(value, ptype, enc)
            assert params.decode(_bits(field), ptype, enc) == value
    # C cast: the integer is the float's value; byte-wise: 3 is the denormal 3·2⁻¹⁴⁹.
    assert params.encode(3, INT32, params.C_CAST) == 3.0
    assert params.encode(3, INT32, params.BYTEWISE) == pytest.approx(3 * 2.0**-149, rel=1e-12)
    for value, ptype in ((200, INT8), (1.5, INT32), (0x7F800001, INT32)):
        with pytest.raises(params.ParamEncodingError):
            params.encode(value, ptype, params.BYTEWISE)
    with pytest.raises(params.ParamEncodingError, match="PARAM_EXT"):
        params.decode(bytes(4), M.MAV_PARAM_TYPE_REAL64, params.BYTEWISE)


def test_encoding_from_capabilities_and_autopilot():
    assert params.encoding_from_capabilities(BYTEWISE_CAPS) == params.BYTEWISE  # PX4 sets both
    assert params.encoding_from_capabilities(CCAST_CAPS) == params.C_CAST
    assert params.encoding_from_capabilities(M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT) is None
    assert params.encoding_for_autopilot(M.MAV_AUTOPILOT_PX4).kind == params.BYTEWISE
    assert params.encoding_for_autopilot(M.MAV_AUTOPILOT_ARDUPILOTMEGA).kind == params.C_CAST


PX4_PARAMS = {"EKF2_EV_CTRL": (3, INT32), "MPC_THR_HOVER": (0.5, REAL32),
              "COM_OBL_RC_ACT": (-1, INT32)}  # fmt: skip
ARDUPILOT_PARAMS = {"GPS1_TYPE": (0, INT8), "LOG_BITMASK": (176126, INT32),
                    "MOT_THST_HOVER": (0.39, REAL32)}  # fmt: skip


def test_px4_integers_read_byte_wise_learnt_from_autopilot_version():
    """aa49d5a: EKF2_EV_CTRL came back as 4.2e-45, so preflight always failed it."""
    with linked(capabilities=BYTEWISE_CAPS, params=PX4_PARAMS) as (fake, link):
        value = link.read_param("EKF2_EV_CTRL")
        assert value == 3 and isinstance(value, int)
        assert link.read_param("COM_OBL_RC_ACT") == -1
        hover = link.read_param("MPC_THR_HOVER")
        assert isinstance(hover, float) and hover == pytest.approx(0.5)
        assert link.param_encoding.kind == params.BYTEWISE
        assert "AUTOPILOT_VERSION" in link.param_encoding.source
        assert link.read_param("NO_SUCH_PARAM", timeout_s=0.3) is None


def test_px4_set_param_is_sent_byte_wise_and_waits_for_the_echo():
    """aa49d5a had no set_param; a PARAM_SET of 15.0 as a float would set PX4's INT32 to
    the integer with the bits of 15.0 (1097859072)."""
    with linked(capabilities=BYTEWISE_CAPS, params=PX4_PARAMS) as (fake, link):
        fake.drop_param_sets = 1  # the first PARAM_SET is lost: resent after 0.5 s
        echo = link.set_param("EKF2_EV_CTRL", 15)
        assert echo.value == 15 and echo.param_type == INT32
        assert fake.params["EKF2_EV_CTRL"] == (15, INT32)
        sets = [m for m in fake.received if m.get_type() == "PARAM_SET"]
        assert len(sets) == 2 and all(m.param_type == INT32 for m in sets)
        assert _bits(sets[-1].param_value) == struct.pack("<i", 15)


def test_ardupilot_integers_c_cast_and_set():
    """aa49d5a returned floats (176126.0) and could not set GPS1_TYPE at all."""
    with linked(
        autopilot=M.MAV_AUTOPILOT_ARDUPILOTMEGA,
        capabilities=CCAST_CAPS,
        params=ARDUPILOT_PARAMS,
        encoding="c_cast",
    ) as (fake, link):
        bitmask = link.read_param("LOG_BITMASK")
        assert bitmask == 176126 and isinstance(bitmask, int)
        echo = link.set_param("GPS1_TYPE", 14)
        assert (echo.value, echo.param_type) == (14, INT8)
        assert fake.params["GPS1_TYPE"] == (14, INT8)
        sent = [m for m in fake.received if m.get_type() == "PARAM_SET"][-1]
        assert sent.param_value == 14.0


@pytest.mark.parametrize(
    ("autopilot", "kind"),
    [(M.MAV_AUTOPILOT_PX4, params.BYTEWISE), (M.MAV_AUTOPILOT_ARDUPILOTMEGA, params.C_CAST)],
)
def test_encoding_falls_back_to_the_autopilot_type_and_says_so(caplog, autopilot, kind):
    """A vehicle that denies AUTOPILOT_VERSION is taken by its heartbeat's autopilot."""
    encoding = "bytewise" if kind == params.BYTEWISE else "c_cast"
    with linked(autopilot=autopilot, params={"X_INT": (7, INT32)}, encoding=encoding) as (
        fake,
        link,
    ):
        with caplog.at_level(logging.INFO, logger="quadpilot.link"):
            assert link.read_param("X_INT") == 7
        assert link.param_encoding.kind == kind
        assert "autopilot type" in link.param_encoding.source
        assert any("autopilot type" in r.getMessage() for r in caplog.records)


def test_a_refused_or_unanswered_set_is_an_error():
    with linked(capabilities=BYTEWISE_CAPS, params=PX4_PARAMS, read_only={"EKF2_EV_CTRL"}) as (
        fake,
        link,
    ):
        with pytest.raises(ParamRefused, match="kept 3"):
            link.set_param("EKF2_EV_CTRL", 15)
        with pytest.raises(LinkError, match="no such parameter"):
            link.set_param("NO_SUCH_PARAM", 1, timeout_s=0.3)
        with pytest.raises(LinkError, match="out of range"):
            link.set_param("EKF2_EV_CTRL", 2**40)
