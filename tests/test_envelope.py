"""Control that holds outside the lab, on the nonlinear model in one process: any start
heading, yaw steps and ramps, large position steps and corners through the reference
shaper, one input saturated for seconds, late vision fused at its capture time, the
fixed steady window, and take-off and landing as part of the flight."""

import dataclasses
import math

import numpy as np
import pytest

from quadpilot.closedloop import NoiseSettings, simulate_closed_loop
from quadpilot.reference.plan import Phase, Takeoff
from quadpilot.reference.shaping import DEFAULT_TILT_LIMIT_RAD, limits_for

SPIRAL_S = 20.0
HEADINGS_DEG = (30.0, 90.0, 180.0, -135.0)
README_DESIGNS = ("direct-2int", "direct-2int-paper", "attitude-2int")
HEADING_DESIGNS = ("direct-2int-heading", "attitude-2int-heading")
SAME_WITHIN = 0.10  # steady rms at any heading vs north
DRIFT_MAX_DEG = 5.0  # a design that does not track ψ only holds it
MANOEUVRE_ERROR_M = 0.05
YAW_SETTLED_DEG = 1.0
SETTLED_M = 0.01
TILT_LIMIT_DEG = math.degrees(DEFAULT_TILT_LIMIT_RAD)
SATURATED_FOR = 0.75  # of the flight (over 20 s of 30): the anti-windup flight's pinned yaw
LATENCY_FACTOR = 1.5  # steady rms with 60 ms of compensated latency vs none
UNCOMPENSATED_WORSE = 3.0
DEFAULT_SPIRAL_STEADY_MAX_M = 0.002  # the real steady maximum, ≈ 1.8 mm
RATE_TOL_M_S = 0.02


@pytest.fixture(scope="module")
def fly(airframe, committed_gains):
    def run(design, trajectory="spiral", duration_s=SPIRAL_S, **kw):
        gains = committed_gains(design)
        return simulate_closed_loop(gains, trajectory, duration_s=duration_s, airframe=airframe,
                                    **kw)  # fmt: skip

    return run


@pytest.fixture(scope="module")
def north(fly):
    return {design: fly(design) for design in README_DESIGNS + HEADING_DESIGNS}


def _yaw_error_deg(record) -> np.ndarray:
    error = record.x[:, 15] - record.yaw_ref_rad
    return np.degrees(np.abs(np.remainder(error + np.pi, 2 * np.pi) - np.pi))


# -- heading ---------------------------------------------------------------------------


@pytest.mark.parametrize("design", README_DESIGNS + HEADING_DESIGNS)
@pytest.mark.parametrize("heading_deg", HEADINGS_DEG)
def test_any_start_heading_flies_the_spiral_as_north(fly, north, design, heading_deg):
    record = fly(design, start_yaw_rad=math.radians(heading_deg))
    m, m0 = record.metrics(), north[design].metrics()
    assert record.tracked_to_end
    assert m.steady_rms_error_m == pytest.approx(m0.steady_rms_error_m, rel=SAME_WITHIN)
    assert m.steady_max_error_m < SETTLED_M
    assert m.max_yaw_error_deg < DRIFT_MAX_DEG


@pytest.mark.parametrize(
    "spec, duration_s",
    [("hold:yaw=90", 15.0), ("hold:yaw=180", 15.0), ("hold:yaw_rate=30", 15.0),
     ("spiral:yaw_rate=30", SPIRAL_S), ("spiral:yaw=path", SPIRAL_S)],
)  # fmt: skip
def test_a_heading_design_turns_without_losing_its_position(fly, spec, duration_s):
    record = fly("direct-2int-heading", spec, duration_s)
    assert record.tracked_to_end
    assert record.position_error_m.max() <= MANOEUVRE_ERROR_M
    if "yaw=" in spec:  # a step (or the path's heading): reached
        assert _yaw_error_deg(record)[-1] < YAW_SETTLED_DEG
    else:  # a 30°/s ramp: followed, after the shaper's start
        assert _yaw_error_deg(record)[record.t_s > 2.0].max() < YAW_SETTLED_DEG


def test_the_attitude_heading_design_turns_at_its_yaw_rate_limit(fly):
    record = fly("attitude-2int-heading", "hold:yaw=90", 25.0)
    assert record.tracked_to_end
    assert record.position_error_m.max() <= MANOEUVRE_ERROR_M
    assert _yaw_error_deg(record)[-1] < YAW_SETTLED_DEG


# -- safe references ---------------------------------------------------------------------


@pytest.mark.parametrize("design", ["direct-2int", "attitude-2int"])
@pytest.mark.parametrize(
    "spec, duration_s",
    [("hold:x=0.1", 15.0), ("hold:x=1", 20.0), ("hold:x=10", 40.0), ("hold:z=-5", 35.0),
     ("corner", 30.0)],
)  # fmt: skip
def test_steps_and_corners_fly_within_the_tilt_limit_and_arrive(fly, tmp_path, design, spec,
                                                                 duration_s):  # fmt: skip
    if spec == "corner":  # 2 m north, then 2 m east, at 0.4 m/s: the velocity turns at once
        path = tmp_path / "corner.csv"
        path.write_text("t,x,y,z\n0,0,0,0\n5,2,0,0\n10,2,2,0\n")
        spec = f"file:{path}"
    record = fly(design, spec, duration_s)
    m = record.metrics()
    assert record.tracked_to_end
    assert m.max_tilt_deg <= TILT_LIMIT_DEG
    assert m.transient_s is not None  # settled within 1 cm, and stayed
    assert record.position_error_m[-1] < SETTLED_M


def test_a_tighter_tilt_limit_is_kept(fly, committed_gains):
    gains = committed_gains("direct-2int")
    limits = limits_for(gains, tilt_limit_rad=math.radians(10.0))
    record = fly("direct-2int", "hold:x=3", 25.0, reference_limits=limits)
    assert record.metrics().max_tilt_deg <= 10.0
    assert record.position_error_m[-1] < SETTLED_M


# -- anti-windup -------------------------------------------------------------------------


def test_a_pinned_yaw_input_leaves_position_tracking_alone(fly, committed_gains):
    """The yaw reference turns at three times the attitude design's yaw-rate input limit
    for the whole spiral: the yaw input stays at its limit while the double integrator
    keeps the position under 1 cm (one integrator alone: 4.5 cm)."""
    gains = committed_gains("attitude-2int-heading")
    yaw = gains.input_row["yaw_rate"]
    turn_rad_s = 3.0 * float(gains.servo.input_limits[yaw])
    limits = dataclasses.replace(limits_for(gains), yaw_rate_rad_s=turn_rad_s,
                                 yaw_accel_rad_s2=3.0 * turn_rad_s)  # fmt: skip
    spec = f"spiral:yaw_rate={math.degrees(turn_rad_s):g}"
    record = fly("attitude-2int-heading", spec, reference_limits=limits)
    m = record.metrics()
    assert m.input_saturated_fraction[yaw] >= SATURATED_FOR
    others = [f for i, f in enumerate(m.input_saturated_fraction) if i != yaw]
    assert max(others) < 0.01
    assert m.steady_max_error_m < SETTLED_M


# -- late vision -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def latency(fly):
    runs = {(0, True): fly("direct-2int")}
    for ms in (30, 60, 100):
        for compensated in (True, False):
            runs[ms, compensated] = fly("direct-2int", vision_latency_s=ms * 1e-3,
                                        latency_compensation=compensated)  # fmt: skip
    return runs


def test_compensated_latency_keeps_the_steady_error(latency):
    zero = latency[0, True].metrics().steady_rms_error_m
    for ms in (30, 60, 100):
        record = latency[ms, True]
        assert record.tracked_to_end
        assert record.metrics().steady_rms_error_m <= LATENCY_FACTOR * zero


def test_uncompensated_latency_degrades_then_diverges(latency):
    compensated = latency[30, True].metrics().steady_rms_error_m
    assert latency[30, False].metrics().steady_rms_error_m > UNCOMPENSATED_WORSE * compensated
    assert not latency[100, False].tracked_to_end  # the supervisor lands it


@pytest.mark.parametrize("design", ["attitude-2int", "direct-2int-paper", "attitude-2int-heading"])
def test_compensation_keeps_the_11_state_designs_at_100_ms(fly, north, design):
    record = fly(design, vision_latency_s=0.1)
    rms = record.metrics().steady_rms_error_m
    assert rms <= LATENCY_FACTOR * north[design].metrics().steady_rms_error_m


def test_compensation_under_the_papers_noise(fly, committed_gains):
    gains = committed_gains("direct-2int")
    noise = NoiseSettings.paper(gains, 0)
    zero = fly("direct-2int", duration_s=30.0, noise=noise).metrics().steady_rms_error_m
    late = fly("direct-2int", duration_s=30.0, noise=noise, vision_latency_s=0.06)
    assert late.metrics().steady_rms_error_m <= LATENCY_FACTOR * zero


# -- honest metrics ----------------------------------------------------------------------


def test_the_default_spiral_reports_its_real_steady_maximum(fly):
    m = fly("direct-2int", duration_s=30.0).metrics()
    assert m.steady_window_s == 5.0 and m.steady_samples == 2500
    assert m.steady_max_error_m < DEFAULT_SPIRAL_STEADY_MAX_M  # not "just under 1 cm"
    assert m.rotor_clipped_fraction == 0.0 and m.max_yaw_error_deg < DRIFT_MAX_DEG


# -- take-off and landing ----------------------------------------------------------------


@pytest.mark.parametrize("spec", ["hold", "ramp:vx=0.1", "spiral", "file"])
def test_a_flight_from_the_ground_takes_off_flies_from_there_and_lands(fly, tmp_path, spec):
    takeoff = Takeoff(altitude_m=2.0)
    if spec == "file":  # absolute positions, starting above the ground point
        path = tmp_path / "square.csv"
        path.write_text("t,x,y,z\n0,0,0,-2\n4,1,0,-2\n8,1,1,-2\n12,1,1,-2\n")
        spec = f"file:{path}"
    record = fly("direct-2int", spec, 15.0, start="ground", takeoff=takeoff)
    assert record.tracked_to_end and record.landed
    vz = record.velocity_ned_m_s[:, 2]
    up, on, down = (record.phase == p for p in (Phase.TAKEOFF, Phase.TRAJECTORY, Phase.LANDING))
    assert record.x[0, 2] == 0.0  # on the ground
    assert -vz[up].min() <= takeoff.climb_rate_m_s + RATE_TOL_M_S
    assert vz[down].max() <= takeoff.descent_rate_m_s + RATE_TOL_M_S
    first = np.flatnonzero(on)[0]
    np.testing.assert_allclose(record.p_ref_ned_m[first], [0.0, 0.0, -2.0], atol=1e-12)
    assert record.position_error_m[on][-1] < SETTLED_M  # flown to the trajectory's end
    assert record.x[-1, 2] == 0.0  # on the ground again
