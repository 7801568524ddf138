"""The two input maps: the paper's direct pilot-command transformation and the
emulated flight controller's attitude loop."""

import copy
import dataclasses
import math
import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadpilot.model import state as S
from quadpilot.model.airframe import (
    RPM_TO_RAD_S,
    airframe_from_dict,
    default_airframe_path,
    load_airframe,
)
from quadpilot.model.dynamics import state_derivative
from quadpilot.model.inputs import PILOT_COMMAND_NAMES, force_torque_map
from quadpilot.model.plant import Plant
from quadpilot.model.trim import hover_trim

PILOT_LIMIT_RPM = 700.0  # four commands at once stay inside the rotor limits (hover ± 2800 RPM)
ROUND_TRIP_ATOL_RAD_S = 1e-9
PILOT_STEP_RAD_S = 100.0 * RPM_TO_RAD_S
# Angular-acceleration cross-talk of one pilot command into the other axes, as a
# fraction of the commanded axis.  x frame: every spin pair has one rotor up and
# one down, so the quadratic terms cancel.  '+' frame: roll and pitch move one
# spin pair only, whose reaction torque grows by k_Q 2 delta^2 (second order).
CROSS_TALK_MAX = {"x": 1e-9, "+": 1e-2}
ROLL_STEP_RAD = math.radians(2.0)
STEP_SAMPLE_DT_S = 1e-3
STEP_DURATION_S = 0.5
# Aero-free plant: only the 5 ms motor lag separates the loop from its ideal cascade.
IDEAL_RESPONSE_ATOL = 0.015  # of the step
IDEAL_T63_RTOL = 0.03
# Shipped plant: the rotors' inflow roll damping (unknown to the emulated flight
# controller) slows the loop; lateral drift then adds a small restoring torque.
SHIPPED_T63_RTOL = 0.10
# The cascade's second pole (rate bandwidth - angle bandwidth) sits only ~3.6x
# above the first, so the 63% time is ~1.4/angle_bandwidth rather than 1/angle_bandwidth.
T63_VS_ONE_OVER_BANDWIDTH_MAX = 1.6


def plant_for(frame: str) -> Plant:
    data = copy.deepcopy(tomllib.loads(default_airframe_path().read_text()))
    data["geometry"]["frame"] = frame
    return Plant.from_airframe(airframe_from_dict(data))


PLANTS = {frame: plant_for(frame) for frame in ("x", "+")}

pilot_commands = st.lists(
    st.floats(-PILOT_LIMIT_RPM, PILOT_LIMIT_RPM, allow_nan=False), min_size=4, max_size=4
).map(lambda rpm: np.array(rpm) * RPM_TO_RAD_S)


@pytest.mark.parametrize("frame", PLANTS)
@settings(derandomize=True, max_examples=200, deadline=None)
@given(u=pilot_commands)
def test_direct_map_recovers_pilot_commands(frame, u):
    direct = PLANTS[frame].direct
    recovered = direct.pilot_commands(direct.motor_commands(u))
    np.testing.assert_allclose(recovered, u, rtol=0, atol=ROUND_TRIP_ATOL_RAD_S)


@pytest.mark.parametrize("frame", PLANTS)
@settings(derandomize=True, max_examples=200, deadline=None)
@given(eta=st.lists(st.floats(0.0, 800.0, allow_nan=False), min_size=4, max_size=4).map(np.array))
def test_direct_map_recovers_motor_speeds(frame, eta):
    direct = PLANTS[frame].direct
    recovered = direct.motor_commands(direct.pilot_commands(eta))
    np.testing.assert_allclose(recovered, eta, rtol=0, atol=ROUND_TRIP_ATOL_RAD_S)


@pytest.mark.parametrize("frame", PLANTS)
def test_direct_map_saturates_at_the_rotor_limits(frame):
    direct = PLANTS[frame].direct
    af = PLANTS[frame].airframe
    eta = direct.motor_commands(np.array([0.0, 0.0, 0.0, 1e4]))
    np.testing.assert_array_equal(eta, af.rotor_speed_max_rad_s)
    eta = direct.motor_commands(np.array([0.0, 0.0, 0.0, -1e4]))
    np.testing.assert_array_equal(eta, af.rotor_speed_min_rad_s)


def test_x_frame_mix_is_orthogonal():
    """Each pilot command moves all four motors by the same amount (x frame): MᵀM = 4 I."""
    mix = PLANTS["x"].direct.mix
    np.testing.assert_array_equal(mix.T @ mix, 4.0 * np.eye(4))


@pytest.mark.parametrize("frame", PLANTS)
@pytest.mark.parametrize(
    ("command", "rate_index", "torque_row"),
    [("roll", S.P, 1), ("pitch", S.Q, 2), ("yaw", S.R, 3)],
)
def test_pilot_command_turns_the_right_way(frame, command, rate_index, torque_row):
    """Positive roll/pitch/yaw commands give positive FRD angular acceleration and little else."""
    plant = PLANTS[frame]
    h = hover_trim(plant)
    u = np.zeros(4)
    u[PILOT_COMMAND_NAMES.index(command)] = PILOT_STEP_RAD_S
    x = h.x.copy()
    x[S.ETA] = plant.direct.motor_commands(u)  # motors settled at the command
    wrench = force_torque_map(plant.airframe) @ x[S.ETA] ** 2
    assert wrench[torque_row] > 0
    acc = state_derivative(x, x[S.ETA], np.zeros(6), plant.physics)[S.RATE]
    assert acc[rate_index - S.P] > 0
    others = [k for k in range(3) if k != rate_index - S.P]
    assert np.all(np.abs(acc[others]) < CROSS_TALK_MAX[frame] * abs(acc[rate_index - S.P]))


def test_collective_adds_thrust_only():
    plant = PLANTS["x"]
    u = np.array([0.0, 0.0, 0.0, PILOT_STEP_RAD_S])
    wrench = force_torque_map(plant.airframe) @ plant.direct.motor_commands(u) ** 2
    assert wrench[0] > plant.airframe.weight_n
    np.testing.assert_allclose(wrench[1:], 0.0, atol=1e-12)


def cascade_roll_response(t_s: np.ndarray, angle_bw: float, rate_bw: float) -> np.ndarray:
    """Unit-step roll of the ideal angle→rate→torque cascade: poles at ω_a and ω_r − ω_a."""
    p1, p2 = angle_bw, rate_bw - angle_bw
    return 1.0 - (p2 * np.exp(-p1 * t_s) - p1 * np.exp(-p2 * t_s)) / (p2 - p1)


def time_to_63(t_s: np.ndarray, response: np.ndarray) -> float:
    level = 1.0 - math.exp(-1.0)
    k = int(np.argmax(response >= level))
    assert k > 0, "response never reached 63%"
    return float(np.interp(level, response[k - 1 : k + 1], t_s[k - 1 : k + 1]))


def roll_step(plant: Plant) -> tuple[np.ndarray, np.ndarray]:
    """Roll response (fraction of the step) of the attitude interface from hover trim."""
    h = hover_trim(plant, "attitude")
    u = h.u.copy()
    u[0] = ROLL_STEP_RAD
    n = round(STEP_DURATION_S / STEP_SAMPLE_DT_S)
    x = h.x.copy()
    roll = np.empty(n + 1)
    roll[0] = x[S.PHI]
    for k in range(n):
        x = plant.advance("attitude", x, u, STEP_SAMPLE_DT_S)
        roll[k + 1] = x[S.PHI]
    return np.arange(n + 1) * STEP_SAMPLE_DT_S, roll / ROLL_STEP_RAD


def test_attitude_loop_without_aerodynamics_is_the_ideal_cascade():
    shipped = Plant.from_airframe(load_airframe())
    physics = shipped.physics._replace(k_drag=0.0, k_inflow=0.0, k_flap=0.0, body_drag=np.zeros(3))
    plant = dataclasses.replace(shipped, physics=physics)
    af = plant.airframe
    t, roll = roll_step(plant)
    ideal = cascade_roll_response(t, af.angle_bandwidth_rad_s, af.rate_bandwidth_rad_s)
    assert np.max(np.abs(roll - ideal)) < IDEAL_RESPONSE_ATOL
    assert math.isclose(time_to_63(t, roll), time_to_63(t, ideal), rel_tol=IDEAL_T63_RTOL)


def test_attitude_loop_tracks_roll_step_at_the_airframe_bandwidth():
    plant = Plant.from_airframe(load_airframe())
    af = plant.airframe
    t, roll = roll_step(plant)
    t63 = time_to_63(t, roll)
    ideal = time_to_63(
        t, cascade_roll_response(t, af.angle_bandwidth_rad_s, af.rate_bandwidth_rad_s)
    )
    assert math.isclose(t63, ideal, rel_tol=SHIPPED_T63_RTOL)
    assert (
        1.0 / af.angle_bandwidth_rad_s
        < t63
        < T63_VS_ONE_OVER_BANDWIDTH_MAX / af.angle_bandwidth_rad_s
    )


def test_attitude_loop_bandwidth_comes_from_the_airframe():
    """Doubling both bandwidths in the airframe halves the roll response time."""
    base = Plant.from_airframe(load_airframe())
    af = base.airframe
    fast_af = dataclasses.replace(
        af,
        angle_bandwidth_rad_s=2 * af.angle_bandwidth_rad_s,
        rate_bandwidth_rad_s=2 * af.rate_bandwidth_rad_s,
    )
    physics = base.physics._replace(k_drag=0.0, k_inflow=0.0, k_flap=0.0, body_drag=np.zeros(3))
    slow = dataclasses.replace(base, physics=physics)
    fast = dataclasses.replace(Plant.from_airframe(fast_af), physics=physics)
    ratio = time_to_63(*roll_step(slow)) / time_to_63(*roll_step(fast))
    assert math.isclose(ratio, 2.0, rel_tol=2 * IDEAL_T63_RTOL)
