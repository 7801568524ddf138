"""The flight controller's attitude loop as a parameter: files, built-ins, the stacks'
structures against closed forms, latency, and the plant and SITL flying through it."""

import dataclasses
import math

import numpy as np
import pytest

from quadpilot.model import state as S
from quadpilot.model.airframe import GRAVITY_M_S2, load_airframe
from quadpilot.model.fc_kernel import (
    MODE_ATTITUDE_YAW_RATE,
    SETPOINT_SIZE,
    SP_MODE,
    SP_ROLL,
    SP_THRUST,
    fc_dynamics,
    torque_per_unit_nm,
)
from quadpilot.model.fc_loop import (
    BUILTINS,
    FcLoopError,
    ardupilot,
    builtin,
    emulated,
    fc_loop_from_dict,
    fc_loop_toml,
    load_fc_loop,
    px4,
    resolve_fc_loop,
)
from quadpilot.model.flight_controller import FlightController
from quadpilot.model.plant import Plant
from quadpilot.model.trim import hover_trim

DT_S = 1e-3
EQUILIBRIUM_ATOL = 1e-9  # |xdot| at a trim with the FC at equilibrium
SMALL_STEP_RAD = math.radians(0.5)  # inside every loop's linear region
YAW_RATE_CMD_RAD_S = 0.1  # lead r / ATC_ANG_YAW_P = 0.022 rad: sqrt controllers stay linear
DC_RTOL = 0.02
SHAPING_T63_TOL_S = 0.03  # the vehicle follows ArduPilot's shaped target within this
BOOST_ACCEL_TOL = 1e-9


@pytest.fixture(scope="module")
def airframe():
    return load_airframe()


def aero_free(plant: Plant) -> Plant:
    """The rigid body with the motor lag only: the loops' own shapes show cleanly."""
    physics = plant.physics._replace(k_drag=0.0, k_inflow=0.0, k_flap=0.0, body_drag=np.zeros(3))
    return dataclasses.replace(plant, physics=physics)


@pytest.mark.parametrize("name", BUILTINS)
def test_builtin_round_trips_through_its_file(tmp_path, airframe, name):
    fc = builtin(name, airframe)
    path = tmp_path / f"{name}.toml"
    path.write_text(fc_loop_toml(fc, comment="written by a test"))
    assert load_fc_loop(path) == fc
    assert resolve_fc_loop(str(path), airframe) == fc
    assert resolve_fc_loop(name, airframe) == fc


def test_no_name_is_the_airframes_emulated_loop(airframe):
    fc = resolve_fc_loop(None, airframe)
    wa, wr = airframe.angle_bandwidth_rad_s, airframe.rate_bandwidth_rad_s
    assert fc.angle_p_1_s[0] == pytest.approx(wa * (wr - wa) / wr)
    assert fc.rate[0].p == wr and fc.rate[2].p == airframe.yaw_rate_bandwidth_rad_s
    assert Plant.from_airframe(airframe).fc_loop == fc


def _doc(airframe):
    import tomllib

    return tomllib.loads(fc_loop_toml(ardupilot()))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d.update(colour="red"), "unknown key(s) ['colour']"),
        (lambda d: d["rate"]["roll"].update(kd=1.0), "unknown key(s) ['kd'] in [rate.roll]"),
        (lambda d: d.pop("max_tilt_deg"), "missing key 'max_tilt_deg'"),
        (lambda d: d["rate"].pop("yaw"), "missing table [rate.yaw]"),
        (lambda d: d["rate"]["pitch"].update(p=-0.1), "rate.pitch.p"),
        (lambda d: d["rate"]["roll"].update(d_filter_hz=0.0), "a D term needs its filter"),
        (lambda d: d.update(structure="betaflight"), "structure = 'betaflight'"),
        (lambda d: d.update(delay_ms=500.0), "delay = 500.0"),
        (lambda d: d["angle"].update(p=[4.5, 4.5]), "angle.p"),
        (lambda d: d.update(angle_boost="yes"), "angle_boost = 'yes'"),
    ],
)
def test_bad_fc_loop_files_name_the_field(airframe, change, message):
    doc = _doc(airframe)
    change(doc)
    with pytest.raises(FcLoopError) as err:
        fc_loop_from_dict(doc, "x.toml")
    assert message in str(err.value)


def test_unknown_name_or_missing_file_is_refused(tmp_path, airframe):
    with pytest.raises(FcLoopError, match="neither a built-in"):
        resolve_fc_loop("betaflight", airframe)
    with pytest.raises(FcLoopError, match="cannot read"):
        resolve_fc_loop(str(tmp_path / "none.toml"), airframe)
    (tmp_path / "bad.toml").write_text("structure = [")
    with pytest.raises(FcLoopError, match="not valid TOML"):
        load_fc_loop(tmp_path / "bad.toml")


def test_stack_output_normalization_closed_forms(airframe):
    """Symmetric x quad, lever L/√2 per motor: ArduPilot's factors are ±0.5 of a motor's
    maximum thrust on every axis; PX4's roll/pitch ±1/√2, yaw ±1."""
    motor_max = airframe.max_thrust_n / 4
    lever = airframe.arm_length_m / math.sqrt(2)
    drag_arm = airframe.torque_coeff_nm_per_rad2_s2 / airframe.thrust_coeff_n_per_rad2_s2
    ap = torque_per_unit_nm(airframe, "ardupilot")
    np.testing.assert_allclose(ap, [2 * motor_max * lever] * 2 + [2 * motor_max * drag_arm])
    p4 = torque_per_unit_nm(airframe, "px4")
    rp = 4 * motor_max * lever / math.sqrt(2)
    np.testing.assert_allclose(p4, [rp, rp, 4 * motor_max * drag_arm])


@pytest.mark.parametrize("name", BUILTINS)
def test_hover_trim_is_an_equilibrium_of_the_loop_too(airframe, name):
    plant = Plant.from_airframe(airframe, builtin(name, airframe))
    tr = hover_trim(plant, "attitude")
    xs = plant.with_fc_state(tr.x, "attitude", tr.u)
    assert xs.size == S.N_STATES + plant.n_fc_states
    assert np.abs(plant.xdot("attitude", xs, tr.u)).max() < EQUILIBRIUM_ATOL
    assert tr.u[3] == pytest.approx(airframe.weight_n / airframe.max_thrust_n)


def _fly(plant, u, duration_s, hover_s=0.0):
    """Fly u from hover trim (after ``hover_s`` at the trim input), samples at 1 ms."""
    tr = hover_trim(plant, "attitude")
    fc = FlightController(plant)
    x, xs = tr.x.copy(), []
    for k in range(round((hover_s + duration_s) / DT_S)):
        x = fc.advance(x, "attitude", tr.u if k * DT_S < hover_s else u, DT_S, DT_S)
        xs.append(x)
    return np.arange(1, len(xs) + 1) * DT_S, np.array(xs)


def _t63(t, y):
    k = int(np.argmax(y >= 1 - math.exp(-1)))
    assert k > 0
    return float(np.interp(1 - math.exp(-1), y[k - 1 : k + 1], t[k - 1 : k + 1]))


def test_ardupilot_roll_follows_its_input_shaping_time_constant(airframe):
    """ATC_INPUT_TC shapes the target as a first-order lag (sqrt controller, linear region)
    and the feed-forward makes the vehicle follow the target: 63 % at ≈ ATC_INPUT_TC."""
    fc = ardupilot()
    plant = aero_free(Plant.from_airframe(airframe, fc))
    u = hover_trim(plant, "attitude").u.copy()
    u[0] = SMALL_STEP_RAD
    t, xs = _fly(plant, u, 1.5)
    roll = xs[:, S.PHI] / SMALL_STEP_RAD
    assert fc.input_tc_s < _t63(t, roll) < fc.input_tc_s + SHAPING_T63_TOL_S
    assert roll[-1] == pytest.approx(1.0, abs=DC_RTOL)


def test_ardupilot_yaw_lead_flies_r_over_p_tc(airframe):
    """quadpilot leads the quaternion's yaw by r / ATC_ANG_YAW_P; the shaped target
    moves at its error / ATC_INPUT_TC, so the vehicle turns at r / (P · TC), not r —
    the mismatch measured against real ArduPilot (reference, 'yaw lead')."""
    fc = ardupilot()
    plant = aero_free(Plant.from_airframe(airframe, fc))  # no yaw damping to hold off
    u = hover_trim(plant, "attitude").u.copy()
    u[2] = YAW_RATE_CMD_RAD_S
    _, xs = _fly(plant, u, 8.0)
    want = YAW_RATE_CMD_RAD_S / (fc.angle_p_1_s[2] * fc.input_tc_s)
    assert xs[-1, S.R] == pytest.approx(want, rel=DC_RTOL)


@pytest.mark.parametrize("name", ["emulated", "px4"])
def test_yaw_rate_command_is_flown_as_a_rate(airframe, name):
    """Emulated: body_yaw_rate flown; PX4: the heading in the quaternion and the rate
    as feed-forward, so the vehicle turns at the command."""
    plant = aero_free(Plant.from_airframe(airframe, builtin(name, airframe)))
    u = hover_trim(plant, "attitude").u.copy()
    u[2] = YAW_RATE_CMD_RAD_S
    _, xs = _fly(plant, u, 8.0)
    assert xs[-1, S.R] == pytest.approx(YAW_RATE_CMD_RAD_S, rel=DC_RTOL)


@pytest.mark.parametrize("name", BUILTINS)
def test_latency_shifts_the_response_by_the_delay(airframe, name):
    delay_s, hover_s = 0.007, 0.05
    fc = builtin(name, airframe)
    plants = [Plant.from_airframe(airframe, fc.with_delay(d)) for d in (0.0, delay_s)]
    u = hover_trim(plants[0], "attitude").u.copy()
    u[1] = SMALL_STEP_RAD
    _, now = _fly(plants[0], u, 0.3, hover_s)
    _, late = _fly(plants[1], u, 0.3, hover_s)
    k, start = round(delay_s / DT_S), round(hover_s / DT_S)
    np.testing.assert_allclose(late[k:, S.THETA], now[:-k, S.THETA], rtol=0, atol=1e-12)
    assert np.all(late[: start + k, S.THETA] == late[0, S.THETA])


def test_flight_controller_without_latency_is_the_plant(airframe):
    plant = Plant.from_airframe(airframe)
    tr = hover_trim(plant, "attitude")
    u = tr.u + np.array([0.02, -0.01, 0.05, 0.01])
    fc = FlightController(plant)
    a = fc.advance(tr.x, "attitude", u, 0.01, DT_S)
    b = plant.advance("attitude", tr.x, u, 0.01, DT_S)
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(("name", "boosted"), [("ardupilot", True), ("px4", False)])
def test_angle_boost_holds_the_vertical_thrust(airframe, name, boosted):
    """Held at 20° of roll with hover thrust: ArduPilot's angle boost keeps the vertical
    force at the weight; PX4 (normalized thrust) loses g (1 − cos 20°)."""
    plant = Plant.from_airframe(airframe, builtin(name, airframe))
    tilt = math.radians(20.0)
    x = hover_trim(plant, "attitude").x.copy()
    sp = np.zeros(SETPOINT_SIZE)
    sp[SP_ROLL], sp[SP_THRUST] = tilt, airframe.weight_n / airframe.max_thrust_n
    sp[SP_MODE] = MODE_ATTITUDE_YAW_RATE
    x[S.PHI] = tilt
    s = plant.fc_equilibrium(x, sp)
    _, eta = fc_dynamics(x, s, sp, plant.fc)
    x[S.ETA] = eta
    thrust_n = airframe.thrust_coeff_n_per_rad2_s2 * np.sum(eta**2)
    vertical_accel = thrust_n * math.cos(tilt) / airframe.mass_kg - GRAVITY_M_S2
    want = 0.0 if boosted else -GRAVITY_M_S2 * (1 - math.cos(tilt))
    assert vertical_accel == pytest.approx(want, abs=1e-6)


def test_stack_loops_refuse_a_physics_step_longer_than_their_period(airframe):
    plant = Plant.from_airframe(airframe, ardupilot())
    tr = hover_trim(plant, "attitude")
    xs = plant.with_fc_state(tr.x, "attitude", tr.u)
    with pytest.raises(ValueError, match="longer than the ardupilot loop's period"):
        plant.advance("attitude", xs, tr.u, 0.01, 0.005)


def test_scaled_loop_scales_gains_not_filters(airframe):
    fc = px4().scaled(angle=0.5, rate=1.5, yaw=0.5)
    assert fc.angle_p_1_s == (3.25, 3.25, 1.4)
    assert fc.rate[0].p == pytest.approx(0.225) and fc.rate[0].d == pytest.approx(0.0045)
    assert fc.rate[0].d_filter_hz == 30.0 and fc.rate[2].p == pytest.approx(0.1)
    assert "angle" in fc.name and "rate" in fc.name
    assert emulated(airframe).scaled() == emulated(airframe)


@pytest.mark.parametrize(
    ("personality", "fc_loop", "flown"),
    [("generic", None, "emulated"), ("ardupilot", None, "ardupilot"), ("px4", None, "px4"),
     ("generic", "px4", "px4"), ("ardupilot", "emulated", "emulated")],
)  # fmt: skip
def test_sitl_flies_the_personalitys_loop_unless_told(personality, fc_loop, flown):
    from sitl.config import SitlConfig
    from sitl.server import SitlServer

    server = SitlServer(SitlConfig(connection="udpin:127.0.0.1:0", personality=personality,
                                   fc_loop=fc_loop))  # fmt: skip
    assert server.plant.fc_loop.name == flown


def test_sitl_fc_loop_option_errors_are_one_line(tmp_path):
    import argparse

    from quadpilot.cli import UserError
    from quadpilot.commands import sitl as sitl_command
    from sitl.config import ConfigError, SitlConfig

    parser = argparse.ArgumentParser()
    sitl_command.add_arguments(parser)
    with pytest.raises(UserError, match="neither a built-in"):
        sitl_command.build_config(parser.parse_args(["--fc-loop", "betaflight"]))
    path = tmp_path / "loop.toml"
    path.write_text(fc_loop_toml(px4()))
    assert sitl_command.build_config(parser.parse_args(["--fc-loop", str(path)])).fc_loop == str(
        path
    )
    with pytest.raises(ConfigError, match="runs at 400 Hz, so at most 2.5 ms"):
        SitlConfig(personality="ardupilot", physics_dt_s=0.005)
