"""Reference trajectories against closed-form answers, finite differences and bad input."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from quadpilot.reference import (
    TRAJECTORY_HELP,
    FileTrajectory,
    HoldTrajectory,
    RampTrajectory,
    SpiralTrajectory,
    TrajectoryError,
    parse_trajectory,
    sample_positions_ned_m,
)
from quadpilot.reference.heading import HOLD_START, Heading
from quadpilot.reference.plan import TOUCHDOWN_PUSH_M, FlightPlan, Phase, Takeoff
from quadpilot.reference.shaping import (
    DEFAULT_YAW_RATE_RAD_S,
    POSITION_GAIN_1_S,
    YAW_GAIN_1_S,
    ReferenceLimits,
    ReferenceShaper,
    limits_for,
    sqrt_controller,
)

EXACT_TOL = 1e-12  # closed-form values computed the same way, up to rounding
FD_STEP_S = 1e-5  # central finite-difference step
FD_TOL = 1e-6  # |finite difference - analytic| allowed (truncation + rounding << this)
CONTINUITY_EPS_S = 1e-7  # "just before / just after" a joint
CONTINUITY_TOL = 1e-5  # velocity and acceleration change across a joint, per m/s or m/s²
JERK_JUMP_TOL = 1e-3  # m/s³ across a joint (a cubic ramp-in would jump by ~0.5 here)
HYPOTHESIS = settings(max_examples=150, derandomize=True, deadline=None)

START = (0.3, -0.2, -1.5)


def horizontal(v: np.ndarray) -> np.ndarray:
    return np.asarray(v)[:2]


# --- spiral ---------------------------------------------------------------------------------


@pytest.mark.parametrize("turns", ["cw", "ccw"])
@pytest.mark.parametrize("ramp_s", [0.0, 2.0])
def test_spiral_starts_exactly_at_the_start_point(turns, ramp_s):
    spiral = SpiralTrajectory(start_ned_m=START, turns=turns, ramp_s=ramp_s)
    np.testing.assert_array_equal(spiral.position_ned_m(0.0), START)
    np.testing.assert_array_equal(spiral.position_ned_m(-3.0), spiral.position_ned_m(0.0))


def test_spiral_velocity_and_acceleration_are_zero_and_continuous_at_zero():
    spiral = SpiralTrajectory(start_ned_m=START)
    for f in (spiral.velocity_ned_m_s, spiral.acceleration_ned_m_s2):
        np.testing.assert_array_equal(f(0.0), np.zeros(3))
        np.testing.assert_array_equal(f(-1.0), np.zeros(3))
        assert np.linalg.norm(f(CONTINUITY_EPS_S)) < CONTINUITY_TOL


def test_spiral_velocity_and_acceleration_are_continuous_at_the_end_of_the_ramp_in():
    spiral = SpiralTrajectory(start_ned_m=START, ramp_s=2.0)
    for f in (spiral.position_ned_m, spiral.velocity_ned_m_s, spiral.acceleration_ned_m_s2):
        before, after = f(2.0 - CONTINUITY_EPS_S), f(2.0 + CONTINUITY_EPS_S)
        assert np.linalg.norm(after - before) < CONTINUITY_TOL


@pytest.mark.parametrize("joint_s", [0.0, 2.0])
def test_spiral_jerk_is_continuous_at_both_ends_of_the_ramp_in(joint_s):
    spiral = SpiralTrajectory(ramp_s=2.0)

    def jerk(t):
        h = FD_STEP_S
        return (spiral.acceleration_ned_m_s2(t + h) - spiral.acceleration_ned_m_s2(t - h)) / (2 * h)

    before = jerk(max(joint_s - 2 * FD_STEP_S, FD_STEP_S))
    after = jerk(joint_s + 2 * FD_STEP_S)
    assert np.linalg.norm(after - before) < JERK_JUMP_TOL


def test_spiral_without_ramp_starts_at_full_speed():
    spiral = SpiralTrajectory(ramp_s=0.0)
    assert np.linalg.norm(horizontal(spiral.velocity_ned_m_s(0.0))) == pytest.approx(
        spiral.speed_m_s, abs=EXACT_TOL
    )


@pytest.mark.parametrize("radius_m, period_s", [(1.0, 20.0), (0.5, 7.0), (3.0, 40.0)])
def test_spiral_speed_and_descent_after_ramp_in(radius_m, period_s):
    spiral = SpiralTrajectory(
        start_ned_m=START, radius_m=radius_m, period_s=period_s, descent_m_s=0.07, ramp_s=1.5
    )
    expected_speed_m_s = 2 * math.pi * radius_m / period_s
    for t in np.linspace(1.5, 60.0, 37):
        velocity = spiral.velocity_ned_m_s(t)
        assert np.linalg.norm(horizontal(velocity)) == pytest.approx(
            expected_speed_m_s, abs=EXACT_TOL
        )
        assert velocity[2] == pytest.approx(0.07, abs=EXACT_TOL)
        # after the ramp-in the path time is t - ramp/2, so Z falls behind by descent * ramp/2
        assert spiral.position_ned_m(t)[2] == pytest.approx(
            START[2] + 0.07 * (t - 0.75), abs=EXACT_TOL
        )


def test_default_spiral_is_the_papers_slow_one():
    spiral = SpiralTrajectory()
    assert spiral.speed_m_s == pytest.approx(2 * math.pi * 1.0 / 20.0, abs=EXACT_TOL)
    assert spiral.descent_m_s > 0  # descending = +Z in NED


def test_spiral_horizontal_track_is_a_circle_of_the_radius_through_the_start():
    spiral = SpiralTrajectory(start_ned_m=START, radius_m=1.7)
    centre = np.array(START) - np.array([1.7, 0.0, 0.0])
    np.testing.assert_allclose(spiral.centre_ned_m, centre, atol=EXACT_TOL)
    for t in np.linspace(0.0, 50.0, 101):
        distance_m = np.linalg.norm(horizontal(spiral.position_ned_m(t) - centre))
        assert distance_m == pytest.approx(1.7, abs=EXACT_TOL)


def test_spiral_returns_to_the_same_horizontal_point_after_one_period():
    spiral = SpiralTrajectory(period_s=13.0, ramp_s=2.0)
    np.testing.assert_allclose(
        horizontal(spiral.position_ned_m(5.0 + 13.0)),
        horizontal(spiral.position_ned_m(5.0)),
        atol=1e-9,
    )


@pytest.mark.parametrize("turns, east_sign", [("cw", 1.0), ("ccw", -1.0)])
def test_spiral_turn_direction_seen_from_above(turns, east_sign):
    """From the start, centre to the south: clockwise from above first heads east."""
    velocity = SpiralTrajectory(turns=turns).velocity_ned_m_s(1.0)
    assert np.sign(velocity[1]) == east_sign
    assert abs(velocity[0]) < abs(velocity[1])


@HYPOTHESIS
@given(
    t_s=st.floats(2 * FD_STEP_S, 100.0),
    radius_m=st.floats(0.1, 5.0),
    period_s=st.floats(5.0, 60.0),
    descent_m_s=st.floats(-0.5, 0.5),
    ramp_s=st.floats(0.5, 10.0),
    turns=st.sampled_from(["cw", "ccw"]),
)
def test_spiral_derivatives_match_finite_differences(
    t_s, radius_m, period_s, descent_m_s, ramp_s, turns
):
    spiral = SpiralTrajectory(
        start_ned_m=START,
        radius_m=radius_m,
        period_s=period_s,
        descent_m_s=descent_m_s,
        ramp_s=ramp_s,
        turns=turns,
    )
    assert_derivatives_match(spiral, t_s)


def assert_derivatives_match(trajectory, t_s):
    """Central differences of position and velocity equal velocity and acceleration."""
    h = FD_STEP_S
    fd_velocity = (trajectory.position_ned_m(t_s + h) - trajectory.position_ned_m(t_s - h)) / (
        2 * h
    )
    fd_acceleration = (
        trajectory.velocity_ned_m_s(t_s + h) - trajectory.velocity_ned_m_s(t_s - h)
    ) / (2 * h)
    np.testing.assert_allclose(trajectory.velocity_ned_m_s(t_s), fd_velocity, rtol=0, atol=FD_TOL)
    np.testing.assert_allclose(
        trajectory.acceleration_ned_m_s2(t_s), fd_acceleration, rtol=0, atol=FD_TOL
    )


# --- ramp and hold --------------------------------------------------------------------------


def test_ramp_moves_at_constant_velocity_after_the_delay():
    ramp = RampTrajectory(start_ned_m=START, vx_m_s=0.1, vy_m_s=-0.2, vz_m_s=0.05, delay_s=1.0)
    v = np.array([0.1, -0.2, 0.05])
    np.testing.assert_array_equal(ramp.position_ned_m(0.5), START)
    np.testing.assert_array_equal(ramp.velocity_ned_m_s(0.5), np.zeros(3))
    for t in (1.0, 2.5, 30.0):
        np.testing.assert_allclose(ramp.position_ned_m(t), START + v * (t - 1.0), atol=EXACT_TOL)
        np.testing.assert_array_equal(ramp.velocity_ned_m_s(t), v)
        np.testing.assert_array_equal(ramp.acceleration_ned_m_s2(t), np.zeros(3))


@HYPOTHESIS
@given(
    t_s=st.floats(2 * FD_STEP_S, 100.0),
    velocity=st.tuples(*[st.floats(-2.0, 2.0)] * 3),
    delay_s=st.floats(0.0, 10.0),
)
def test_ramp_derivatives_match_finite_differences(t_s, velocity, delay_s):
    assume(abs(t_s - delay_s) > 2 * FD_STEP_S)  # the velocity steps at the delay
    ramp = RampTrajectory(start_ned_m=START, vx_m_s=velocity[0], vy_m_s=velocity[1],
                          vz_m_s=velocity[2], delay_s=delay_s)  # fmt: skip
    assert_derivatives_match(ramp, t_s)


def test_hold_stays_at_its_point():
    hold = HoldTrajectory(point_ned_m=START)
    for t in (-1.0, 0.0, 100.0):
        np.testing.assert_array_equal(hold.position_ned_m(t), START)
        np.testing.assert_array_equal(hold.velocity_ned_m_s(t), np.zeros(3))
        np.testing.assert_array_equal(hold.acceleration_ned_m_s2(t), np.zeros(3))


def test_non_finite_time_is_an_error():
    with pytest.raises(TrajectoryError, match="finite"):
        SpiralTrajectory().position_ned_m(float("nan"))


def test_sample_positions_has_one_row_per_time():
    spiral = SpiralTrajectory(start_ned_m=START)
    times = [0.0, 1.0, 7.5]
    positions = sample_positions_ned_m(spiral, times)
    assert positions.shape == (3, 3)
    for row, t in zip(positions, times, strict=True):
        np.testing.assert_array_equal(row, spiral.position_ned_m(t))


# --- file -----------------------------------------------------------------------------------


def write(tmp_path, text, name="track.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture
def track(tmp_path):
    path = write(tmp_path, "t,x,y,z\n0,0,0,-1\n2,1,-2,-1\n\n4,1,-2,-3\n")
    return parse_trajectory(f"file:{path}")


def test_file_interpolates_linearly(track):
    assert isinstance(track, FileTrajectory)
    np.testing.assert_allclose(track.position_ned_m(1.0), [0.5, -1.0, -1.0], atol=EXACT_TOL)
    np.testing.assert_allclose(track.position_ned_m(3.0), [1.0, -2.0, -2.0], atol=EXACT_TOL)
    np.testing.assert_allclose(track.position_ned_m(0.5), [0.25, -0.5, -1.0], atol=EXACT_TOL)


def test_file_velocity_is_the_segment_slope(track):
    np.testing.assert_allclose(track.velocity_ned_m_s(1.0), [0.5, -1.0, 0.0], atol=EXACT_TOL)
    np.testing.assert_allclose(track.velocity_ned_m_s(2.0), [0.0, 0.0, -1.0], atol=EXACT_TOL)
    np.testing.assert_array_equal(track.acceleration_ned_m_s2(1.0), np.zeros(3))


def test_file_holds_the_last_point_after_the_end(track):
    for t in (4.0, 10.0):
        np.testing.assert_array_equal(track.position_ned_m(t), [1.0, -2.0, -3.0])
        np.testing.assert_array_equal(track.velocity_ned_m_s(t), np.zeros(3))


def test_file_holds_the_first_point_before_its_first_time(tmp_path):
    path = write(tmp_path, "t,x,y,z\n1,5,5,5\n2,6,5,5\n")
    late = parse_trajectory(f"file:path={path}")
    np.testing.assert_array_equal(late.position_ned_m(0.5), [5.0, 5.0, 5.0])
    np.testing.assert_array_equal(late.velocity_ned_m_s(0.5), np.zeros(3))
    np.testing.assert_allclose(late.position_ned_m(1.5), [5.5, 5.0, 5.0], atol=EXACT_TOL)


@pytest.mark.parametrize(
    "text, row, field",
    [
        ("t,x,y\n0,0,0\n1,0,0\n", 1, None),  # wrong header
        ("t,x,y,z\n0,0,0,0\n1,0,0\n", 3, None),  # missing field
        ("t,x,y,z\n0,0,0,0\n1,0,abc,0\n", 3, "y"),  # not a number
        ("t,x,y,z\n0,0,0,0\n1,0,0,inf\n", 3, "z"),  # not finite
        ("t,x,y,z\n0,0,0,0\n1,nan,0,0\n", 3, "x"),  # not finite
        ("t,x,y,z\n0,0,0,0\n1,0,0,0\n1,1,0,0\n", 4, "t"),  # not strictly increasing
        ("t,x,y,z\n0,0,0,0\n2,0,0,0\n1,1,0,0\n", 4, "t"),  # decreasing
        ("t,x,y,z\n-1,0,0,0\n1,0,0,0\n", 2, "t"),  # negative time
    ],
)
def test_bad_file_rows_name_the_file_row_and_field(tmp_path, text, row, field):
    path = write(tmp_path, text)
    with pytest.raises(TrajectoryError) as info:
        parse_trajectory(f"file:{path}")
    message = str(info.value)
    assert "\n" not in message
    assert str(path) in message
    assert f"row {row}" in message
    if field:
        assert f"field '{field}'" in message


@pytest.mark.parametrize(
    "text, reason",
    [("", "empty"), ("t,x,y,z\n", "at least 2"), ("t,x,y,z\n0,0,0,0\n", "at least 2")],
)
def test_short_files_are_errors(tmp_path, text, reason):
    path = write(tmp_path, text)
    with pytest.raises(TrajectoryError, match=reason) as info:
        parse_trajectory(f"file:{path}")
    assert str(path) in str(info.value)


def test_missing_and_undecodable_files_are_errors(tmp_path):
    with pytest.raises(TrajectoryError, match="cannot read"):
        parse_trajectory(f"file:{tmp_path / 'absent.csv'}")
    binary = tmp_path / "binary.csv"
    binary.write_bytes(b"t,x,y,z\n\xff\xfe,0,0,0\n")
    with pytest.raises(TrajectoryError, match="cannot read"):
        parse_trajectory(f"file:{binary}")


# --- spec parser ----------------------------------------------------------------------------


def test_spec_parameters_reach_the_trajectory():
    spiral = parse_trajectory(
        "spiral:radius=1.5, period=30,descent=-0.02,turns=ccw,ramp=3", start_ned_m=START
    )
    assert spiral == SpiralTrajectory(
        start_ned_m=START, radius_m=1.5, period_s=30.0, descent_m_s=-0.02, turns="ccw", ramp_s=3.0
    )
    ramp = parse_trajectory("ramp:vx=0.1,vy=0,vz=0.2,delay=1", start_ned_m=START)
    assert ramp == RampTrajectory(start_ned_m=START, vx_m_s=0.1, vz_m_s=0.2, delay_s=1.0)


def test_bare_kinds_use_the_defaults_and_the_start_point():
    assert parse_trajectory("spiral", START) == SpiralTrajectory(start_ned_m=START)
    assert parse_trajectory("ramp", START) == RampTrajectory(start_ned_m=START)
    assert parse_trajectory("hold", START) == HoldTrajectory(point_ned_m=START)
    assert parse_trajectory("hold:z=-3", START) == HoldTrajectory(point_ned_m=(0.3, -0.2, -3.0))


@pytest.mark.parametrize(
    "spec, named",
    [
        ("", "kind"),
        ("circle", "'circle'"),  # unknown kind
        ("spiral:radus=1", "'radus'"),  # unknown parameter
        ("hold:w=1", "'w'"),  # unknown parameter
        ("spiral:radius", "'radius'"),  # no value
        ("spiral:radius=", "'radius='"),  # empty value
        ("spiral:radius=1,radius=2", "'radius'"),  # duplicate
        ("spiral:radius=one", "radius='one'"),  # not a number
        ("ramp:vx=nan", "vx='nan'"),  # not finite
        ("hold:x=inf", "x='inf'"),  # not finite
        ("spiral:radius=0", "radius=0.0"),  # out of range
        ("spiral:period=-20", "period=-20.0"),  # out of range
        ("spiral:ramp=-1", "ramp=-1.0"),  # out of range
        ("ramp:delay=-0.5", "delay=-0.5"),  # out of range
        ("spiral:turns=up", "turns='up'"),  # not a choice
        ("file:", "path"),  # no path
        ("file:path=", "path"),  # no path
        ("hold:yaw=north", "yaw='north'"),  # not a number or "path"
        ("spiral:yaw_rate=inf", "yaw_rate='inf'"),  # not finite
        ("spiral:yaw=path,yaw_rate=10", "yaw=path"),  # path and a rate
        ("hold:yaw=1,yaw=2", "'yaw'"),  # duplicate
    ],
)
def test_bad_specs_are_one_line_errors_naming_the_problem(spec, named):
    with pytest.raises(TrajectoryError) as info:
        parse_trajectory(spec)
    assert named in str(info.value)
    assert "\n" not in str(info.value)


def test_heading_parameters_reach_every_kind_but_file():
    assert parse_trajectory("hold:yaw=90").heading == Heading("fixed", math.pi / 2)
    assert parse_trajectory("ramp:yaw_rate=-30").heading == Heading("rate", None, -math.pi / 6)
    assert parse_trajectory("spiral:yaw=path").heading == Heading("path")
    assert parse_trajectory("spiral:yaw=45,yaw_rate=10").heading == Heading(
        "rate", math.pi / 4, math.radians(10.0)
    )
    assert parse_trajectory("spiral").heading == HOLD_START


def test_bad_start_point_is_an_error():
    with pytest.raises(TrajectoryError, match="start point"):
        parse_trajectory("spiral", start_ned_m=(0.0, float("nan"), 0.0))


def test_help_documents_every_kind_parameter_and_default():
    for kind in ("hold", "ramp", "spiral", "file"):
        assert kind in TRAJECTORY_HELP
    defaults = {"radius": "1.0", "period": "20.0", "descent": "0.05", "turns": "cw",
                "ramp": "2.0", "vx": "0.1", "delay": "0.0"}  # fmt: skip
    for name, default in defaults.items():
        assert any(
            line.split()[:1] == [name] and f"default {default}" in line
            for line in TRAJECTORY_HELP.splitlines()
        ), name


# --- headings ----------------------------------------------------------------------------


def test_a_held_fixed_or_turning_heading():
    hold = HoldTrajectory()
    assert HOLD_START.at(3.0, 0.7, hold) == (0.7, 0.0)
    assert Heading("fixed", 1.2).at(3.0, 0.7, hold) == (1.2, 0.0)
    assert Heading("rate", None, 0.5).at(2.0, 0.7, hold) == (1.7, 0.5)
    assert Heading("rate", -1.0, 0.5).at(2.0, 0.7, hold) == (0.0, 0.5)


def test_facing_along_the_path_is_the_velocity_direction_and_its_turn_rate():
    spiral = SpiralTrajectory(start_ned_m=START)
    path = Heading("path")
    for t in (0.5, 3.0, 7.7, 13.0):
        yaw, rate = path.at(t, 0.0, spiral)
        v = spiral.velocity_ned_m_s(t)
        assert yaw == pytest.approx(math.atan2(v[1], v[0]), abs=EXACT_TOL)
        ahead, behind = (
            path.at(t + FD_STEP_S, 0.0, spiral)[0],
            path.at(t - FD_STEP_S, 0.0, spiral)[0],
        )
        assert rate == pytest.approx(math.remainder(ahead - behind, 2 * math.pi) / (2 * FD_STEP_S),
                                     abs=FD_TOL)  # fmt: skip
    assert path.at(0.0, 0.3, spiral) is None  # at rest: no direction
    assert path.at(5.0, 0.3, HoldTrajectory()) is None


# --- the flight plan ---------------------------------------------------------------------


def test_a_take_off_climbs_smoothly_at_the_climb_rate_then_the_trajectory_starts_there():
    ground = np.array([0.3, -0.2, 0.0])
    spiral = SpiralTrajectory(start_ned_m=(0.3, -0.2, -1.5))
    takeoff = Takeoff(climb_rate_m_s=0.4)
    plan = FlightPlan(spiral, 0.2, ground, takeoff)
    assert plan.trajectory_start_s == pytest.approx(1.875 * 1.5 / 0.4, abs=EXACT_TOL)
    t = np.linspace(0.0, plan.trajectory_start_s, 2001)[:-1]
    targets = [plan.target(tk) for tk in t]
    z = np.array([tg.position_ned_m[2] for tg in targets])
    vz = np.array([tg.velocity_ned_m_s[2] for tg in targets])
    assert all(tg.phase == Phase.TAKEOFF and tg.yaw_rad == 0.2 for tg in targets)
    np.testing.assert_allclose([tg.position_ned_m[:2] for tg in targets], [ground[:2]] * len(t))
    assert z[0] == 0.0 and vz[0] == 0.0 and np.all(np.diff(z) < 0)  # up is -Z
    assert -vz.min() == pytest.approx(0.4, rel=1e-5)  # the rate, at the middle
    np.testing.assert_allclose(np.gradient(z, t), vz, atol=1e-4)
    start = plan.target(plan.trajectory_start_s)
    assert start.phase == Phase.TRAJECTORY
    np.testing.assert_allclose(start.position_ned_m, spiral.position_ned_m(0.0), atol=EXACT_TOL)
    np.testing.assert_allclose(start.velocity_ned_m_s, np.zeros(3), atol=EXACT_TOL)
    later = plan.target(plan.trajectory_start_s + 4.0)
    np.testing.assert_allclose(later.position_ned_m, spiral.position_ned_m(4.0), atol=EXACT_TOL)


def test_landing_descends_from_where_the_target_was_to_below_the_ground():
    ground = np.zeros(3)
    plan = FlightPlan(HoldTrajectory(point_ned_m=(1.0, 2.0, -1.0)), 0.0, ground,
                      Takeoff(descent_rate_m_s=0.25))  # fmt: skip
    land_at = plan.trajectory_start_s + 3.0
    plan.land(land_at)
    end = plan.landing_end_s
    assert end - land_at == pytest.approx(1.875 * (1.0 + TOUCHDOWN_PUSH_M) / 0.25)
    t = np.linspace(land_at, end, 500)
    vz = np.array([plan.target(tk).velocity_ned_m_s[2] for tk in t])
    assert vz.max() == pytest.approx(0.25, rel=1e-4) and vz.min() >= 0.0
    final = plan.target(end + 10.0)
    assert final.phase == Phase.LANDING
    np.testing.assert_allclose(final.position_ned_m, [1.0, 2.0, TOUCHDOWN_PUSH_M], atol=EXACT_TOL)
    assert plan.target(land_at - 0.01).phase == Phase.TRAJECTORY


def test_a_flight_started_in_the_air_has_no_take_off_and_cannot_land_itself():
    plan = FlightPlan(HoldTrajectory(point_ned_m=START), 0.0)
    assert plan.trajectory_start_s == 0.0 and not plan.can_land
    assert plan.target(0.0).phase == Phase.TRAJECTORY
    with pytest.raises(ValueError, match="no ground"):
        plan.land(1.0)


def test_facing_along_the_path_holds_the_last_heading_at_rest():
    ramp = RampTrajectory(start_ned_m=START, vx_m_s=0.0, vy_m_s=0.2, delay_s=1.0,
                          heading=Heading("path"))  # fmt: skip
    plan = FlightPlan(ramp, 0.4)
    assert plan.target(0.5).yaw_rad == 0.4  # before the ramp moves: the start heading
    assert plan.target(2.0).yaw_rad == pytest.approx(math.pi / 2)


@pytest.mark.parametrize("field", ["altitude_m", "climb_rate_m_s", "descent_rate_m_s"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan])
def test_bad_take_off_settings_are_errors(field, value):
    with pytest.raises(ValueError, match=field):
        Takeoff(**{field: value})


# --- the command shaper ------------------------------------------------------------------

LIMITS = ReferenceLimits(horizontal_speed_m_s=0.5, vertical_speed_m_s=0.3,
                         horizontal_accel_m_s2=1.0, vertical_accel_m_s2=0.8,
                         yaw_rate_rad_s=0.5, yaw_accel_rad_s2=0.5)  # fmt: skip
DT_S = 0.01
PASS_THROUGH_M = 1e-5  # the trapezoid rule's error on the spiral's motion, 2.3 µm, fed back


def _shape(target, t_s, start=(0.0, 0.0, 0.0), yaw=0.0, yaw0=0.0, limits=LIMITS):
    shaper = ReferenceShaper(limits, DT_S, start, yaw0)
    out = []
    for t in t_s:
        p = target.position_ned_m(t)
        out.append(shaper.shape(p, target.velocity_ned_m_s(t), target.acceleration_ned_m_s2(t),
                                yaw, 0.0))  # fmt: skip
    return np.array([o[0] for o in out]), np.array([o[1] for o in out])


def test_a_target_within_the_limits_is_followed_without_lag():
    spiral = SpiralTrajectory()  # 0.31 m/s, ≤ 0.47 m/s²: inside LIMITS
    t = np.arange(0.0, 30.0, DT_S)
    shaped, _ = _shape(spiral, t)
    target = sample_positions_ned_m(spiral, t)
    assert np.abs(shaped - target).max() < PASS_THROUGH_M


def test_a_ten_metre_step_is_flown_at_bounded_speed_and_acceleration_without_overshoot():
    t = np.arange(0.0, 40.0, DT_S)
    shaped, _ = _shape(HoldTrajectory(point_ned_m=(6.0, 8.0, 0.0)), t)
    distance = np.linalg.norm(shaped[:, :2], axis=1)
    speed = np.linalg.norm(np.diff(shaped[:, :2], axis=0), axis=1) / DT_S
    accel = np.linalg.norm(np.diff(shaped[:, :2], 2, axis=0), axis=1) / DT_S**2
    assert speed.max() <= LIMITS.horizontal_speed_m_s * (1 + 1e-9)
    assert accel.max() <= LIMITS.horizontal_accel_m_s2 * (1 + 1e-6)
    assert np.all(np.diff(distance) >= -1e-12) and distance.max() <= 10.0 + 1e-9
    np.testing.assert_allclose(shaped[-1, :2] / distance[-1], [0.6, 0.8], atol=1e-9)  # straight
    assert abs(distance[-1] - 10.0) < 1e-6


def test_a_climb_uses_the_vertical_limits():
    t = np.arange(0.0, 30.0, DT_S)
    shaped, _ = _shape(HoldTrajectory(point_ned_m=(0.0, 0.0, -5.0)), t)
    climb = -np.diff(shaped[:, 2]) / DT_S
    assert climb.max() == pytest.approx(LIMITS.vertical_speed_m_s, rel=1e-6)
    assert shaped[-1, 2] == pytest.approx(-5.0, abs=1e-6)


def test_a_heading_step_takes_the_short_way_round():
    t = np.arange(0.0, 15.0, DT_S)
    _, yaw = _shape(HoldTrajectory(), t, yaw=math.radians(-170.0), yaw0=math.radians(170.0))
    turned = np.degrees(yaw - yaw[0])
    assert turned.max() == pytest.approx(20.0, abs=1e-4) and turned.min() >= -1e-9
    assert np.abs(np.diff(yaw) / DT_S).max() <= LIMITS.yaw_rate_rad_s * (1 + 1e-9)


def test_the_sqrt_controller_is_linear_near_zero_and_a_braking_curve_beyond():
    k, a, dt = 2.0, 1.0, 0.01
    assert sqrt_controller(0.1, k, a, dt) == pytest.approx(0.2)
    assert sqrt_controller(-0.1, k, a, dt) == pytest.approx(-0.2)
    assert sqrt_controller(3.0, k, a, dt) == pytest.approx(math.sqrt(2 * a * (3.0 - a / 8)))
    edge = a / k**2  # continuous where the two meet
    assert sqrt_controller(edge * (1 + 1e-9), k, a, dt) == pytest.approx(k * edge, rel=1e-6)
    assert sqrt_controller(1e-4, 200.0, a, dt) == pytest.approx(1e-4 / dt)  # never past in dt


class _VectorShaper:
    """The module docstring's recursion for one group, written on numpy vectors (norms
    for the limits, ``np.remainder`` for the heading's differences on the circle)."""

    def __init__(self, start, speed_max, accel_max, k_p, circular=False):
        self.start, self.speed_max, self.accel_max = np.array(start, float), speed_max, accel_max
        self.k_p, self.k_v, self.circular, self.last = k_p, 4.0 * k_p, circular, None

    def wrapped(self, e):
        return np.remainder(e + math.pi, 2 * math.pi) - math.pi if self.circular else e

    def clip(self, v, limit):
        size = np.linalg.norm(v)
        return v * (limit / size) if size > limit else v

    def step(self, p, v, a):
        if self.last is None:
            self.delta, self.omega = self.wrapped(self.start - p), -v
        else:
            p0, v0, a0 = self.last
            self.delta = self.delta - self.wrapped(p - p0 - 0.5 * (v0 + v) * DT_S)
            self.omega = self.omega - (v - v0 - 0.5 * (a0 + a) * DT_S)
            size = np.linalg.norm(self.delta)
            closing = np.zeros_like(self.delta)
            if size > 0:
                closing = -self.delta / size * sqrt_controller(size, self.k_p, self.accel_max,
                                                               DT_S)  # fmt: skip
            v_des = self.clip(v + closing, self.speed_max)
            a_s = self.clip(a + self.k_v * (v_des - v - self.omega), self.accel_max)
            self.omega = self.omega + (a_s - a) * DT_S
            self.delta = self.delta + self.omega * DT_S
        self.last = (p, v, a)
        return p + self.delta

    def stopping_point(self):
        v = self.last[1] + self.omega
        ahead_s = max(1.0 / (2.0 * self.k_p), np.linalg.norm(v) / (2.0 * self.accel_max))
        return self.last[0] + self.delta + v * ahead_s


def test_the_shaper_is_its_recursion_on_vectors_for_random_jumping_targets():
    """Random targets (positions and headings that jump, velocities and accelerations
    beyond the limits, every tick) against the recursion on numpy vectors: the
    horizontal pair limited as a vector, the heading the short way round."""
    rng = np.random.default_rng(11)
    start, yaw0 = np.array(START), 3.0
    lim = LIMITS
    shaper = ReferenceShaper(lim, DT_S, start, yaw0)
    groups = [
        (slice(0, 2), _VectorShaper(start[:2], lim.horizontal_speed_m_s,
                                    lim.horizontal_accel_m_s2, POSITION_GAIN_1_S)),
        (slice(2, 3), _VectorShaper(start[2:], lim.vertical_speed_m_s, lim.vertical_accel_m_s2,
                                    POSITION_GAIN_1_S)),
    ]  # fmt: skip
    heading = _VectorShaper([yaw0], lim.yaw_rate_rad_s, lim.yaw_accel_rad_s2, YAW_GAIN_1_S,
                            circular=True)  # fmt: skip
    p, yaw = start.copy(), yaw0
    for k in range(3000):
        jump = k % 97 == 0
        p = p + rng.normal(0.0, 2.0 if jump else 0.01, 3)
        yaw = math.remainder(yaw + rng.normal(0.0, 2.0 if jump else 0.01), 2 * math.pi)
        v, a, yaw_rate = rng.normal(0.0, 0.5, 3), rng.normal(0.0, 1.5, 3), rng.normal(0.0, 0.5)
        shaped, shaped_yaw = shaper.shape(p, v, a, yaw, yaw_rate)
        expected = np.concatenate([g.step(p[s], v[s], a[s]) for s, g in groups])
        np.testing.assert_allclose(shaped, expected, rtol=0, atol=1e-12)
        expected_yaw = heading.step(np.array([yaw]), np.array([yaw_rate]), np.zeros(1))[0]
        assert shaped_yaw == pytest.approx(expected_yaw, rel=0, abs=1e-12)
    stop = np.concatenate([g.stopping_point() for _, g in groups])
    np.testing.assert_allclose(shaper.stopping_point_ned_m(), stop, rtol=0, atol=1e-12)


def test_limits_come_from_the_design(committed_gains):
    direct, attitude = committed_gains("direct-2int"), committed_gains("attitude-2int")
    g = 9.80665
    d = limits_for(direct)
    assert d.horizontal_accel_m_s2 == pytest.approx(0.5 * g * math.tan(math.radians(25.0)),
                                                    rel=1e-3)  # fmt: skip
    assert d.horizontal_speed_m_s == 0.5 and d.vertical_speed_m_s == 0.3
    a = limits_for(attitude, tilt_limit_rad=math.radians(30.0))
    row, lim = attitude.input_row, attitude.servo.input_limits
    tilt = min(math.radians(30.0), lim[row["roll"]], lim[row["pitch"]])  # its setpoint limit
    assert a.horizontal_accel_m_s2 == pytest.approx(0.5 * g * math.tan(tilt), rel=1e-3)
    assert a.yaw_rate_rad_s == pytest.approx(
        min(DEFAULT_YAW_RATE_RAD_S, 0.5 * lim[row["yaw_rate"]])
    )
    thrust = attitude.input_row["thrust"]
    share = attitude.servo.input_limits[thrust] / attitude.trim_u[thrust]
    assert a.vertical_accel_m_s2 == pytest.approx(0.5 * g * share, rel=1e-3)
    with pytest.raises(ValueError, match="tilt limit"):
        limits_for(direct, tilt_limit_rad=math.radians(95.0))
