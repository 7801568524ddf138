"""Tracking metrics on synthetic signals with closed-form answers, and their input checks."""

import dataclasses
import json
import math

import numpy as np
import pytest

from quadpilot.metrics import (
    DEFAULT_SETTLE_S,
    TRANSIENT_THRESHOLD_M,
    MetricsError,
    TrackingMetrics,
    format_table,
    position_error_m,
    tilt_from_euler_rad,
    tracking_metrics,
    transient_time_s,
    vehicle_metrics,
)

EXACT_TOL = 1e-12  # sums of a few exactly representable terms
TRANSIENT_TOL_S = 1e-6  # linear interpolation of exp at dt = 1 ms errs by ~dt²/(8 tau) = 1e-7 s
RMS_TOL_M = 1e-12  # discrete mean of sin² over whole periods is exactly 1/2
SEED = 20240607

ISSUE_KEYS = {
    "transient_s",
    "steady_max_error_m",
    "steady_rms_error_m",
    "max_tilt_deg",
    "max_speed_m_s",
    "max_rate_deg_s",
    "max_input",
    "saturated_fraction",
}
STEADY_LIMIT_KEYS = {"steady_max_tilt_deg", "steady_max_speed_m_s"}
HONEST_KEYS = {  # issue 14, item 5
    "steady_window_s",
    "steady_samples",
    "max_yaw_error_deg",
    "input_saturated_fraction",
    "rotor_clipped_fraction",
}


def run_with_error(error_m: np.ndarray, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(p, p_ref) whose distance is error_m, along one axis, on a moving reference."""
    n = len(error_m)
    p_ref = np.column_stack([np.linspace(0, 1, n), np.linspace(2, -1, n), np.full(n, -1.5)])
    p = p_ref.copy()
    p[:, axis] += error_m
    return p, p_ref


def test_position_error_is_the_euclidean_distance():
    p = np.array([[3.0, 4.0, 0.0], [1.0, 2.0, 2.0]])
    np.testing.assert_allclose(position_error_m(p, np.zeros((2, 3))), [5.0, 3.0], atol=EXACT_TOL)


@pytest.mark.parametrize("t0_s", [0.0, 123.4])
@pytest.mark.parametrize("e0_m, tau_s", [(0.1, 1.0), (0.05, 0.5), (0.3, 2.0)])
def test_exponential_decay_transient_is_where_it_crosses_one_centimetre(t0_s, e0_m, tau_s):
    t = t0_s + np.arange(0.0, 15.0, 1e-3)
    p, p_ref = run_with_error(e0_m * np.exp(-(t - t0_s) / tau_s), axis=2)
    metrics = tracking_metrics(t, p, p_ref)
    expected_s = tau_s * math.log(e0_m / TRANSIENT_THRESHOLD_M)
    assert metrics.transient_s == pytest.approx(expected_s, abs=TRANSIENT_TOL_S)
    # the steady window starts a fixed 5 s in, not at the crossing: its largest error is
    # the error there, not "just below 1 cm" by construction
    assert metrics.steady_window_s == DEFAULT_SETTLE_S
    assert metrics.steady_max_error_m == pytest.approx(
        e0_m * math.exp(-DEFAULT_SETTLE_S / tau_s), rel=1e-9
    )
    assert metrics.steady_samples == np.count_nonzero(t - t0_s >= DEFAULT_SETTLE_S)


def test_threshold_is_a_parameter():
    t = np.arange(0.0, 10.0, 1e-3)
    p, p_ref = run_with_error(0.1 * np.exp(-t))
    metrics = tracking_metrics(t, p, p_ref, threshold_m=0.05)
    assert metrics.transient_s == pytest.approx(math.log(2.0), abs=TRANSIENT_TOL_S)


def test_error_that_never_gets_below_one_centimetre_has_no_transient_but_a_steady_window():
    t = np.arange(0.0, 10.0, 0.01)
    error = 0.13 + 0.01 * np.sin(t)
    p, p_ref = run_with_error(error)
    metrics = tracking_metrics(t, p, p_ref, speed_m_s=np.ones(len(t)))
    assert metrics.transient_s is None
    steady = error[t >= DEFAULT_SETTLE_S]
    assert metrics.steady_samples == len(steady) == 500
    assert metrics.steady_max_error_m == pytest.approx(steady.max(), abs=EXACT_TOL)
    assert metrics.steady_rms_error_m == pytest.approx(np.sqrt(np.mean(steady**2)), rel=1e-12)
    assert metrics.steady_max_speed_m_s == 1.0
    assert metrics.max_speed_m_s == 1.0


def test_error_above_the_threshold_at_the_last_sample_has_no_transient():
    t = np.arange(0.0, 5.0, 0.01)
    error = np.full(len(t), 0.001)
    error[-1] = TRANSIENT_THRESHOLD_M  # "below" is strict: exactly 1 cm is not below
    assert transient_time_s(t, error) is None


def test_error_always_below_gives_zero_transient_and_settle_zero_the_whole_run():
    t = np.arange(0.0, 1.0, 0.01)
    error = np.full(len(t), 0.004)
    error[0] = 0.009
    metrics = tracking_metrics(t, *run_with_error(error), settle_s=0.0)
    assert metrics.transient_s == 0.0
    assert metrics.steady_max_error_m == pytest.approx(0.009, abs=EXACT_TOL)
    assert metrics.steady_samples == len(t)


def test_transient_is_the_last_crossing_not_the_first():
    t = np.arange(0.0, 10.0, 0.5)
    error = np.full(len(t), 0.002)
    error[:3] = 0.05  # above until t = 1.0
    error[9] = 0.03  # back above at t = 4.5, then 0.002 from t = 5.0
    assert transient_time_s(t, error) == pytest.approx(
        4.5 + 0.5 * (0.03 - 0.01) / (0.03 - 0.002), abs=EXACT_TOL
    )


def test_steady_rms_and_max_of_a_known_sine():
    """|e| = b |sin(2π t / T)| sampled 40 times a period over whole periods: rms = b/√2."""
    amplitude_m, period_s, samples_per_period = 0.008, 2.0, 40
    t = np.arange(5 * samples_per_period) * (period_s / samples_per_period)
    p, p_ref = run_with_error(amplitude_m * np.sin(2 * np.pi * t / period_s), axis=1)
    metrics = tracking_metrics(t, p, p_ref, settle_s=0.0)
    assert metrics.transient_s == 0.0
    assert metrics.steady_rms_error_m == pytest.approx(amplitude_m / math.sqrt(2), abs=RMS_TOL_M)
    assert metrics.steady_max_error_m == pytest.approx(amplitude_m, abs=EXACT_TOL)


def test_settle_time_sets_the_steady_window():
    t = np.arange(0.0, 10.0, 0.01)
    error = np.where(t < 3.0, 0.5, 0.003)
    error[-100:] = 0.02  # above 1 cm at the end: no transient, but a settle time still works
    speed = np.where(t < 3.0, 2.0, 0.2)
    metrics = tracking_metrics(t, *run_with_error(error), speed_m_s=speed, settle_s=3.0)
    assert metrics.transient_s is None
    assert metrics.steady_max_error_m == pytest.approx(0.02, abs=EXACT_TOL)
    steady = error[t >= 3.0]
    assert metrics.steady_rms_error_m == pytest.approx(np.sqrt(np.mean(steady**2)), rel=1e-12)
    assert metrics.max_speed_m_s == 2.0
    assert metrics.steady_max_speed_m_s == 0.2


def test_settle_time_after_the_end_leaves_no_steady_part():
    t = np.arange(0.0, 1.0, 0.01)
    metrics = tracking_metrics(t, *run_with_error(np.zeros(len(t))), settle_s=2.0)
    assert metrics.steady_max_error_m is None and metrics.steady_rms_error_m is None
    assert (metrics.steady_window_s, metrics.steady_samples) == (2.0, 0)


def test_the_window_starts_at_the_settle_time_however_the_error_moves():
    """Noise crossing 1 cm late in the run does not shrink the window to a few samples."""
    t = np.arange(0.0, 20.0, 0.01)
    rng = np.random.default_rng(SEED)
    error = np.abs(rng.normal(0.0, 0.006, len(t)))  # crosses 1 cm now and then
    error[-3] = 0.012  # the last crossing, three samples before the end
    metrics = tracking_metrics(t, *run_with_error(error))
    assert metrics.transient_s is not None and metrics.transient_s > 19.9
    assert metrics.steady_samples == 1500  # 5 s to 20 s, not the last two samples
    assert metrics.steady_max_error_m == pytest.approx(error[500:].max(), abs=EXACT_TOL)


def test_yaw_error_is_taken_on_the_circle_over_the_whole_run():
    t = np.arange(0.0, 1.0, 0.01)
    yaw_error = np.full(len(t), math.radians(1.0))
    yaw_error[10] = math.radians(359.0) - 4 * math.pi  # 1° the other way, two turns off
    yaw_error[20] = math.radians(-190.0)  # 170° the short way
    metrics = tracking_metrics(t, *run_with_error(np.zeros(len(t))), yaw_error_rad=yaw_error)
    assert metrics.max_yaw_error_deg == pytest.approx(170.0, abs=1e-9)


def test_vehicle_metrics_measure_the_heading_against_its_reference():
    n = 100
    psi = np.linspace(0.0, math.radians(30.0), n)
    metrics = vehicle_metrics(
        np.arange(n) * 0.01, np.zeros((n, 3)), np.zeros((n, 3)), phi_rad=np.zeros(n),
        theta_rad=np.zeros(n), psi_rad=psi, psi_ref_rad=math.radians(10.0),
        vel_frd_m_s=np.zeros((n, 3)), rate_frd_rad_s=np.zeros((n, 3)),
        input_dev=np.zeros((n, 4)), input_limits=np.ones(4),
        rotor_clipped=np.arange(n) % 4 == 0,
    )  # fmt: skip
    assert metrics.max_yaw_error_deg == pytest.approx(20.0, abs=1e-9)
    assert metrics.rotor_clipped_fraction == 0.25


def test_limits_over_the_whole_run_and_after_the_transient():
    t = np.arange(0.0, 10.0, 0.01)
    error = np.where(t < 4.0, 0.05, 0.001)
    tilt = np.where(t < 4.0, math.radians(12.0), math.radians(3.0))
    tilt[-1] = math.radians(4.0)
    rates = np.zeros((len(t), 3))
    rates[10] = [math.radians(3.0), math.radians(4.0), 0.0]  # |rate| = 5 deg/s
    velocity = np.zeros((len(t), 3))
    velocity[20] = [0.6, 0.0, 0.8]  # |v| = 1 m/s during the transient
    velocity[500] = [0.0, 0.3, 0.0]
    metrics = tracking_metrics(
        t, *run_with_error(error), tilt_rad=tilt, speed_m_s=velocity, rate_rad_s=rates
    )
    assert metrics.max_tilt_deg == pytest.approx(12.0, abs=EXACT_TOL)
    assert metrics.steady_max_tilt_deg == pytest.approx(4.0, abs=EXACT_TOL)
    assert metrics.max_rate_deg_s == pytest.approx(5.0, abs=1e-9)
    assert metrics.max_speed_m_s == pytest.approx(1.0, abs=EXACT_TOL)
    assert metrics.steady_max_speed_m_s == pytest.approx(0.3, abs=EXACT_TOL)


def test_saturated_fraction_counts_samples_with_any_input_at_or_beyond_its_limit():
    rng = np.random.default_rng(SEED)
    n = 1000
    lower, upper = np.array([-1.0, -1.0, -2.0, 0.0]), np.array([1.0, 1.0, 2.0, 1.0])
    inputs = rng.uniform(lower * 0.9, upper * 0.9, size=(n, 4)) + np.array([0, 0, 0, 0.05])
    at_upper = rng.choice(n, 137, replace=False)
    beyond_lower = rng.choice(n, 50, replace=False)
    inputs[at_upper, 2] = 2.0
    inputs[beyond_lower, 3] = -0.1  # below the thrust floor of 0
    inputs[n - 1, 0] = 1.0 - 1e-6  # close to a limit but not at it: not saturated
    expected = len(set(at_upper) | set(beyond_lower)) / n
    metrics = tracking_metrics(
        np.arange(n) * 0.01,
        *run_with_error(np.zeros(n)),
        inputs=inputs,
        input_min=lower,
        input_max=upper,
    )
    assert metrics.saturated_fraction == expected
    assert metrics.input_saturated_fraction == (0.0, 0.0, 137 / n, 50 / n)
    assert metrics.max_input == tuple(np.max(np.abs(inputs), axis=0))


def test_limit_reached_through_a_unit_conversion_counts_as_saturated():
    rpm_to_rad_s = 2 * math.pi / 60
    limit = 1000 * rpm_to_rad_s
    inputs = np.array([[1000.0, 0, 0, 0], [10.0, 0, 0, 0]]) * rpm_to_rad_s
    inputs[0, 0] = np.nextafter(inputs[0, 0], 0.0)  # one rounding step inside
    metrics = tracking_metrics(
        [0.0, 0.01],
        *run_with_error(np.zeros(2)),
        inputs=inputs,
        input_min=[-limit] * 4,
        input_max=[limit] * 4,
    )
    assert metrics.saturated_fraction == 0.5


def test_missing_optional_inputs_give_none():
    t = np.arange(0.0, 1.0, 0.01)
    metrics = tracking_metrics(t, *run_with_error(np.zeros(len(t))), inputs=np.ones((len(t), 4)))
    assert metrics.max_tilt_deg is None and metrics.steady_max_tilt_deg is None
    assert metrics.max_speed_m_s is None and metrics.max_rate_deg_s is None
    assert metrics.saturated_fraction is None  # inputs without limits
    assert metrics.input_saturated_fraction is None
    assert metrics.max_yaw_error_deg is None and metrics.rotor_clipped_fraction is None
    assert metrics.max_input == (1.0, 1.0, 1.0, 1.0)


def test_tilt_from_euler_angles():
    assert tilt_from_euler_rad(0.1, 0.0) == pytest.approx(0.1, abs=EXACT_TOL)
    assert tilt_from_euler_rad(0.0, -0.2) == pytest.approx(0.2, abs=EXACT_TOL)
    phi, theta = 0.3, 0.4
    assert math.cos(tilt_from_euler_rad(phi, theta)) == pytest.approx(
        math.cos(phi) * math.cos(theta), abs=EXACT_TOL
    )


def test_to_dict_is_json_ready_unrounded_and_has_the_issue_keys():
    t = np.arange(0.0, 10.0, 1e-3)
    p, p_ref = run_with_error(0.1 * np.exp(-t) + 0.0001)
    metrics = tracking_metrics(t, p, p_ref, inputs=np.zeros((len(t), 4)))
    as_dict = metrics.to_dict()
    assert set(as_dict) == ISSUE_KEYS | STEADY_LIMIT_KEYS | HONEST_KEYS
    assert {f.name for f in dataclasses.fields(TrackingMetrics)} == set(as_dict)
    decoded = json.loads(json.dumps(as_dict))
    assert decoded["max_tilt_deg"] is None
    assert decoded["max_input"] == [0.0, 0.0, 0.0, 0.0]
    assert decoded["transient_s"] == metrics.transient_s
    assert decoded["steady_max_error_m"] == metrics.steady_max_error_m


def test_table_shows_every_metric_every_run_and_millimetre_differences():
    t = np.arange(0.0, 10.0, 0.01)
    good = tracking_metrics(t, *run_with_error(np.full(len(t), 0.0083)))
    worse = tracking_metrics(t, *run_with_error(np.full(len(t), 0.0093)))
    never = tracking_metrics(t, *run_with_error(np.full(len(t), 0.13)), settle_s=20.0)
    table = format_table({"2int": good, "2int-noise": worse, "0int": never})
    lines = table.splitlines()
    assert lines[0].split() == ["metric", "2int", "2int-noise", "0int"]
    assert len(lines) == 2 + len(dataclasses.fields(TrackingMetrics))
    row = next(line.split() for line in lines if line.startswith("steady_max_error_m"))
    assert row == ["steady_max_error_m", "0.0083", "0.0093", "-"]  # "-": an empty window
    row = next(line.split() for line in lines if line.startswith("steady_samples"))
    assert row == ["steady_samples", "500", "500", "0"]


def test_table_names_the_units_of_max_input_when_given():
    t = np.arange(0.0, 10.0, 0.01)
    m = tracking_metrics(t, *run_with_error(np.full(len(t), 0.0083)))
    units = ["rad", "rad", "rad/s", "1"]
    row = next(line for line in format_table({"a": m}, units).splitlines()
               if line.startswith("max_input"))  # fmt: skip
    assert row.startswith("max_input (rad rad rad/s 1)")
    plain = next(line for line in format_table({"a": m}).splitlines()
                 if line.startswith("max_input"))  # fmt: skip
    assert plain.split()[0] == "max_input" and "(" not in plain


@pytest.mark.parametrize(
    "change, named",
    [
        (dict(t_s=np.zeros((5, 1))), "t_s"),
        (dict(t_s=[0.0, 1.0, 1.0, 2.0, 3.0]), "increasing"),
        (dict(t_s=[0.0, 1.0, float("nan"), 2.0, 3.0]), "t_s"),
        (dict(t_s=[]), "t_s"),
        (dict(p_ned_m=np.zeros((5, 2))), "p_ned_m"),
        (dict(p_ref_ned_m=np.zeros((4, 3))), "p_ref_ned_m"),
        (dict(p_ned_m=np.full((5, 3), np.inf)), "p_ned_m"),
        (dict(tilt_rad=np.zeros(4)), "tilt_rad"),
        (dict(rate_rad_s=np.zeros((5, 3, 1))), "rate_rad_s"),
        (dict(speed_m_s=["a"] * 5), "speed_m_s"),
        (dict(inputs=np.zeros((4, 4))), "inputs"),
        (dict(inputs=np.zeros((5, 4)), input_min=[-1] * 4), "input_max"),
        (dict(input_min=[-1] * 4, input_max=[1] * 4), "without inputs"),
        (dict(inputs=np.zeros((5, 4)), input_min=[1] * 4, input_max=[1] * 4), "below"),
        (dict(inputs=np.zeros((5, 4)), input_min=[-1] * 3, input_max=[1] * 3), "input_min"),
        (dict(settle_s=-1.0), "settle_s"),
        (dict(settle_s=math.nan), "settle_s"),
        (dict(yaw_error_rad=np.zeros(4)), "yaw_error_rad"),
        (dict(rotor_clipped=np.zeros(4)), "rotor_clipped"),
        (dict(threshold_m=0.0), "threshold_m"),
    ],
)
def test_bad_inputs_are_one_line_errors_naming_the_argument(change, named):
    arguments = dict(t_s=np.arange(5.0), p_ned_m=np.zeros((5, 3)), p_ref_ned_m=np.zeros((5, 3)))
    arguments.update(change)
    t_s, p, p_ref = (arguments.pop(k) for k in ("t_s", "p_ned_m", "p_ref_ned_m"))
    with pytest.raises(MetricsError) as info:
        tracking_metrics(t_s, p, p_ref, **arguments)
    assert named in str(info.value)
    assert "\n" not in str(info.value)
