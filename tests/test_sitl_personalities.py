"""What every personality shares: a parameter table that holds together, default
links where the stack's SITL listens, stream defaults as the stack has them, and
the CLI's personality options.  Stack-specific rows: tests/test_sitl_px4.py and
tests/test_sitl_ardupilot.py."""

import argparse
import struct

import pytest

from quadpilot.cli import UserError, build_parser
from quadpilot.commands import sitl as sitl_command
from sitl.params import INT32, REAL32, ParamError, ParamStore, decode_value, encode_value
from sitl.personalities import PERSONALITIES
from sitl.streams import BY_NAME


@pytest.mark.parametrize("name", sorted(PERSONALITIES))
def test_each_personality_has_a_consistent_table(name):
    p = PERSONALITIES[name]
    names = [s.name for s in p.params]
    assert len(names) == len(set(names)) and all(len(n) <= 16 for n in names)
    for stream in p.stream_rates:
        assert BY_NAME[stream].rate_param in names
    for param in (p.hover_param, p.land_speed_param, p.setpoint_timeout_param):
        assert param in names
    assert p.mode_by_name(p.initial_mode) is not None
    assert {m.behaviour for m in p.modes} == {"offboard", "hold", "land"}


def test_default_links_are_where_each_stacks_sitl_listens():
    px4 = PERSONALITIES["px4"].endpoints
    assert [(e.kind, e.bind_port, e.port) for e in px4] == [
        ("udpout", 14580, 14540), ("udpout", 18570, 14550)]  # fmt: skip
    ap = PERSONALITIES["ardupilot"].endpoints
    assert [(e.kind, e.port) for e in ap] == [("tcpin", 5760)]


def test_stream_defaults_px4_onboard_and_ardupilot_only_what_is_asked():
    px4, ap = PERSONALITIES["px4"].stream_rates, PERSONALITIES["ardupilot"].stream_rates
    assert (px4["ATTITUDE"], px4["ATTITUDE_QUATERNION"], px4["TIMESYNC"]) == (100, 50, 10)
    fc_on = {n for n, hz in ap.items() if hz > 0 and BY_NAME[n].source == "fc"}
    assert fc_on == {"HEARTBEAT", "TIMESYNC"}


def test_wire_encodings_of_an_integer_parameter():
    store = ParamStore(PERSONALITIES["px4"].params)
    spec = store.spec("EKF2_EV_CTRL")
    value, kind = encode_value(spec, 3.0, "bytewise")
    assert kind == INT32 and struct.pack("<f", value) == struct.pack("<i", 3)
    assert decode_value(spec, value, INT32, "bytewise") == 3.0
    with pytest.raises(ParamError, match="type"):
        decode_value(spec, 3.0, REAL32, "bytewise")
    assert encode_value(spec, 3.0, "c_cast") == (3.0, INT32)
    assert decode_value(spec, 2.6, INT32, "c_cast") == 3.0
    assert encode_value(spec, 3.0, "float") == (3.0, REAL32)


def test_reboot_only_parameters_keep_their_boot_value_until_reboot():
    store = ParamStore(PERSONALITIES["ardupilot"].params)
    store.set("VISO_TYPE", 1)
    store.set("GUID_OPTIONS", 8)
    assert (store.stored("VISO_TYPE"), store["VISO_TYPE"], store["GUID_OPTIONS"]) == (1, 0, 8)
    assert store.pending_reboot() == ["VISO_TYPE"]
    store.reboot()
    assert store["VISO_TYPE"] == 1 and store.pending_reboot() == []


def test_cli_personalities_and_their_timeout_parameter():
    assert sitl_command.PERSONALITY_NAMES == tuple(PERSONALITIES)
    parser = build_parser()
    for name, param in [("generic", "SP_TIMEOUT_S"), ("ardupilot", "GUID_TIMEOUT"),
                        ("px4", "COM_OF_LOSS_T")]:  # fmt: skip
        args = parser.parse_args(["sitl", "--personality", name, "--setpoint-timeout-s", "2"])
        assert sitl_command.build_config(args).params == {param: 2.0}
    args = parser.parse_args(["sitl", "--personality", "px4", "--land-delay-s", "2"])
    with pytest.raises(UserError, match="no FS_LAND_DELAY_S"):
        sitl_command.build_config(args)
    assert isinstance(args, argparse.Namespace)


def test_cli_rates_name_the_personalitys_streams():
    parser = build_parser()
    args = parser.parse_args(["sitl", "--personality", "px4", "--rate", "ATTITUDE_QUATERNION=20"])
    assert sitl_command.build_config(args).params == {"SR_ATTQ_HZ": 20.0}
    args = parser.parse_args(["sitl", "--rate", "ALTITUDE=5"])  # generic has no ALTITUDE
    with pytest.raises(UserError, match="unknown stream"):
        sitl_command.build_config(args)
