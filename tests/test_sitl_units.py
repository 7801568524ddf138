"""SITL parts without a network: setpoint checks, parameters, connection
strings, gust scaling, ground contact and the command line."""

import argparse
import math

import numpy as np
import pytest

from quadpilot.cli import UserError, build_parser
from quadpilot.commands import sitl as sitl_command
from quadpilot.model import state as S
from quadpilot.model.airframe import RPM_TO_RAD_S, load_airframe
from quadpilot.model.plant import Plant
from sitl.params import ParamError, ParamStore
from sitl.personalities.generic import GENERIC
from sitl.sensors import WIND_PRESETS, Sensors
from sitl.setpoints import BadSetpoint, from_actuator_control_target, from_attitude_target
from sitl.transport import ConnectionStringError, parse_connection
from sitl.vehicle import Vehicle
from sitl.wire import mavlink as M

GUST_STD_REL_TOL = 0.05  # 4000 seeded draws: sample std within 5 %
N_GUST_DRAWS = 4000
ANGLE_TOL_RAD = 1e-6


def _att(q=(1.0, 0, 0, 0), thrust=0.5, mask=3, rates=(0.0, 0.0, 0.0)):
    return M.MAVLink_set_attitude_target_message(0, 1, 1, mask, list(q), *rates, thrust)


def _act(controls, group=0):
    return M.MAVLink_set_actuator_control_target_message(0, group, 1, 1, list(controls))


def test_attitude_setpoint_decodes_roll_pitch_and_yaw_rate():
    roll, pitch = 0.1, -0.2
    q = (math.cos(roll / 2), math.sin(roll / 2), 0, 0)
    sp = from_attitude_target(_att(q, 0.4, rates=(0, 0, 0.3)))
    assert sp.interface == "attitude" and sp.yaw_rad is None
    assert sp.values == pytest.approx((roll, 0.0, 0.3, 0.4), abs=ANGLE_TOL_RAD)
    q = (math.cos(pitch / 2), 0, math.sin(pitch / 2), 0)
    sp = from_attitude_target(_att(q, 0.4, mask=7))
    assert sp.values[1] == pytest.approx(pitch, abs=ANGLE_TOL_RAD)
    assert sp.yaw_rad == pytest.approx(0.0, abs=ANGLE_TOL_RAD)


def test_rates_setpoint_by_type_mask():
    sp = from_attitude_target(_att(mask=128, thrust=0.3, rates=(0.1, -0.2, 0.3)))
    assert sp.interface == "rates"
    assert sp.values == pytest.approx((0.1, -0.2, 0.3, 0.3))


def test_direct_setpoint_scaling_is_1000_rpm_per_unit():
    sp = from_actuator_control_target(_act([0.5, -1, 0, 2, 0, 0, 0, 0]))
    assert sp.interface == "direct"
    assert sp.values == pytest.approx(np.array([0.5, -1, 0, 2]) * 1000 * RPM_TO_RAD_S)


@pytest.mark.parametrize(
    ("msg", "words"),
    [
        (_att(q=(math.nan, 0, 0, 0)), "q = nan"),
        (_att(q=(2.0, 0, 0, 0)), "|q| = 2"),
        (_att(q=(0.99, 0, 0, 0)), "|q|"),
        (_att(thrust=1.01), "thrust = 1.01"),
        (_att(thrust=-0.1), "thrust = -0.1"),
        (_att(thrust=math.inf), "thrust = inf"),
        (_att(mask=128 | 1), "ignores attitude and rates"),
        (_att(mask=8), "unknown bits"),
        (_att(mask=128, rates=(0, 50.0, 0)), "body rate 50"),
        (_act([math.nan, 0, 0, 0, 0, 0, 0, 0]), "not finite"),
        (_act([0, 0, 0, 6, 0, 0, 0, 0]), "controls[3] = 6"),
        (_act([0, 0, 0, 0, 0.5, 0, 0, 0]), "controls[4]"),
        (_act([0] * 8, group=1), "group_mlx = 1"),
    ],
)
def test_bad_setpoints_are_refused_with_the_field_named(msg, words):
    decode = (
        from_attitude_target
        if msg.get_type() == "SET_ATTITUDE_TARGET"
        else from_actuator_control_target
    )
    with pytest.raises(BadSetpoint) as info:
        decode(msg)
    assert words in str(info.value)


def test_param_store_checks_name_range_and_finiteness():
    store = ParamStore(GENERIC.params, {"HOVER_THRUST": 0.3})
    assert store["SP_TIMEOUT_S"] == 0.5 and len(store) == len(GENERIC.params)
    assert store.set("SP_TIMEOUT_S", 2) == 2.0
    for name, value, words in [
        ("SP_TIMEOUT_S", 0.0, "outside"),
        ("SP_TIMEOUT_S", math.nan, "finite"),
        ("NOPE", 1.0, "unknown"),
    ]:
        with pytest.raises(ParamError, match=words):
            store.set(name, value)
    assert store["SP_TIMEOUT_S"] == 2.0
    with pytest.raises(ParamError, match="HOVER_THRUST"):
        ParamStore(GENERIC.params)  # the airframe must supply hover thrust
    with pytest.raises(ParamError, match="index"):
        store.name_at(len(store))


@pytest.mark.parametrize(
    "text",
    ["udpin:10.0.0.1:14560", "tcp:10.0.0.1:5760", "udpin:127.0.0.1:x", "udpout:127.0.0.1:0"],
)
def test_connection_strings_outside_loopback_or_malformed_are_refused(text):
    with pytest.raises(ConnectionStringError):
        parse_connection(text)
    ep = parse_connection("udpin:localhost:0")
    assert (ep.kind, ep.host, ep.port) == ("udpin", "127.0.0.1", 0)


def test_gust_increments_have_the_paper_intensity_whatever_the_step():
    params = ParamStore(GENERIC.params, {"HOVER_THRUST": 0.3, **WIND_PRESETS["paper"]})
    for step_s in (0.01, 0.002):
        sensors = Sensors(params, seed=3)
        draws = np.array([sensors.gust_accel(step_s) for _ in range(N_GUST_DRAWS)])
        increment_per_sqrt_s = draws.std(axis=0) * math.sqrt(step_s)
        expected = [0.1, 0.1, 0.02, math.radians(5), math.radians(5), math.radians(2)]
        assert increment_per_sqrt_s == pytest.approx(expected, rel=GUST_STD_REL_TOL)


def test_ground_contact_stops_a_falling_vehicle_upright():
    plant = Plant.from_airframe(load_airframe())
    params = ParamStore(GENERIC.params, {"HOVER_THRUST": 0.3})
    x0 = S.zeros()
    x0[S.Z], x0[S.PHI] = -0.05, 0.2
    vehicle = Vehicle(plant, GENERIC, params, x0)
    for _ in range(50):
        vehicle.advance(0.0, 0.01, 1e-3, None)
    assert vehicle.on_ground
    assert vehicle.x[S.Z] == 0.0 and vehicle.x[S.PHI] == 0.0
    assert np.all(vehicle.x[S.VEL] == 0.0)
    assert vehicle.specific_force_frd() == pytest.approx([0, 0, -9.80665])


def test_help_explains_every_option():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    sitl = sub.choices["sitl"]
    for action in sitl._actions:
        if action.dest != "help":
            assert action.help and len(action.help) > 10, action.dest
    text = sitl.format_help()
    for flag in ["--connect", "--clock", "--physics-dt-ms", "--start-ned", "--duration", "--seed",
                 "--noise", "--rate", "--setpoint-timeout-s", "--lockstep-wait-s"]:  # fmt: skip
        assert flag in text


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--rate", "ATTITUDE"], "NAME=NUMBER"),
        (["--rate", "BOGUS=5"], "unknown stream"),
        (["--start-ned", "1,2"], "start position"),
        (["--start", "hover", "--start-ned", "0,0,1"], "Z < 0"),
        (["--connect", "udpin:192.168.1.2:14560"], "loopback"),
        (["--physics-dt-ms", "50"], "physics dt"),
        (["--param", "X=nan"], "NAME=NUMBER"),
    ],
)
def test_bad_options_are_user_errors(argv, words):
    args = build_parser().parse_args(["sitl", *argv])
    with pytest.raises(UserError, match=words):
        sitl_command.build_config(args)


@pytest.mark.parametrize("signed", [False, True])
def test_the_sitls_packing_is_pymavlinks_byte_for_byte(signed):
    """sitl.wire.pack cuts trailing zeros itself; the frames must not change (ids, seq,
    CRC, the signature and the signing clock)."""
    from quadpilot.link.signing import SigningKey
    from sitl.signing import signing_codec
    from sitl.wire import RawMessage, codec, pack

    def make():
        key = SigningKey(bytes(range(32)), "test")
        return signing_codec(1, 1, key) if signed else codec(1, 1)

    msgs = [
        M.MAVLink_debug_float_array_message(12_345, b"TRUTH", 1, [0.5] * 12 + [0.0] * 46),
        M.MAVLink_debug_float_array_message(0, b"", 0, [0.0] * 58),  # payload all zeros
        M.MAVLink_vision_position_estimate_message(7, 1.0, 2.0, 3.0, 0, 0, 0, [0.0] * 21, 0),
        M.MAVLink_attitude_message(10, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0),
        M.MAVLink_heartbeat_message(2, 0, 0, 0, 0, 3),
        RawMessage(411, "CURRENT_EVENT_SEQUENCE", bytes([0, 0, 1]), 106),
    ]
    ours, theirs = make(), make()
    for seq, msg in enumerate(msgs):
        ours.seq = theirs.seq = seq
        if signed:
            ours.signing.timestamp = theirs.signing.timestamp = 1000 + seq
        assert pack(msg, ours) == msg.pack(theirs), msg.get_type()
        assert ours.signing.timestamp == theirs.signing.timestamp
        assert "_pack" not in vars(msg)  # the message's own framing is back
