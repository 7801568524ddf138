"""The runtime estimator against filterpy's own KalmanFilter.update/predict on the model
turned to the heading, its fusion at a delayed horizon against the on-time filter, and
its rejection of bad measurements."""

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from scipy.stats import chi2

from quadpilot.estimate.kalman import (
    DEFAULT_GATE_PROBABILITY,
    MeasurementRejected,
    StateEstimator,
)
from quadpilot.model import state as S

TICKS = 60
SEED = 3
TOL = 1e-12
RTOL = 1e-12  # the open-loop run grows some states to 1e5: equal to rounding, not to 1e-12 absolute
DELAY_RTOL = 1e-9  # the delayed filter's P goes through the same steps in another grouping
VISION = ("X", "Y", "Z")
ODOMETRY = ("u", "v", "w")
ATTITUDE = ("P", "Q", "R")
DELAY_TICKS = 6


@pytest.fixture(scope="module", params=["direct-2int", "attitude-2int-heading"])
def gains(request, committed_gains):
    return committed_gains(request.param)


def _turned(gains, psi):
    """(F, B, Q) of the design model in the heading frame at ψ: T Φ Tᵀ, T Γ, T Q_d Tᵀ."""
    T = np.eye(len(gains.state_names))
    i, j = gains.state_names.index("X"), gains.state_names.index("Y")
    T[np.ix_([i, j], [i, j])] = [[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]]
    return T @ gains.model.Phi @ T.T, T @ gains.model.Gamma, T @ gains.kalman.Qd @ T.T


def _reference(gains, est):
    """A plain filterpy filter with the estimator's starting point."""
    kf = KalmanFilter(dim_x=len(gains.state_names), dim_z=len(gains.output_names), dim_u=4)
    kf.x, kf.P = est.kf.x.copy(), est.kf.P.copy()
    return kf


def _absolute(gains, names, x_dev, rng):
    """Measurements near the state, absolute, by name."""
    out = {}
    for name in names:
        i = gains.state_names.index(name)
        out[name] = float(x_dev[i] + gains.trim_x[S.STATE_NAMES.index(name)])
        out[name] += rng.normal(0.0, 1e-2)
    return out


def _filterpy_update(gains, kf, values, u_held):
    rows = [gains.output_names.index(k) for k in values]
    H, D, R = gains.model.C[rows], gains.model.D[rows], gains.kalman.Rd[np.ix_(rows, rows)]
    trim_y = np.array([gains.trim_x[S.STATE_NAMES.index(k)] for k in values])
    kf.update(np.array(list(values.values())) - trim_y - D @ u_held, R=R, H=H)


def test_split_update_equals_filterpy_on_mixed_rates_at_any_heading(gains):
    """Full sets, subsets, no measurement, and two updates in one tick, each tick's
    prediction at its own heading."""
    rng = np.random.default_rng(SEED)
    est = StateEstimator(gains, initial_std={"X": 0.01, "u": 0.1, "P": 0.02},
                         gate_probability=None)  # filterpy's update, ungated  # fmt: skip
    x16 = gains.trim_x.copy()
    x16[S.STATE_NAMES.index("X")] += 0.05
    est.reset(x16)
    kf = _reference(gains, est)
    heading = tuple(n for n in ("psi",) if n in gains.output_names)
    full = VISION + ODOMETRY + ATTITUDE + heading
    schedule = [full, full, ATTITUDE, (), ATTITUDE, VISION]
    u_held = np.zeros(4)
    for k in range(TICKS):
        sets = [schedule[k % len(schedule)]]
        if k % 7 == 3:
            sets.append(VISION)  # a second vision message in the same tick
        for names in sets:
            if names:
                values = _absolute(gains, names, kf.x, rng)
                est.update(values)
                _filterpy_update(gains, kf, values, u_held)
                np.testing.assert_allclose(est.x_dev, kf.x, rtol=RTOL, atol=TOL)
        u = gains.trim_u + rng.normal(0.0, 0.01, 4) * gains.servo.input_limits
        psi = rng.uniform(-math.pi, math.pi)
        est.predict(u, psi)
        u_held = u - gains.trim_u
        F, B, Q = _turned(gains, psi)
        kf.predict(u=u_held, B=B, F=F, Q=Q)
        np.testing.assert_allclose(est.x_dev, kf.x, rtol=RTOL, atol=TOL)
        if k % 2 == 0:  # on odd ticks the next update does the deferred covariance work
            est.catch_up()
            np.testing.assert_allclose(est.kf.P, kf.P, rtol=1e-9, atol=TOL)


def test_a_delayed_horizon_is_the_on_time_filter_late_and_brought_to_now(gains):
    """Vision DELAY_TICKS late, fused at a horizon that far behind: the horizon's estimate
    and covariance are the on-time filter's of DELAY_TICKS ago, and the estimate now is
    that one carried forward through the inputs and headings since."""
    rng = np.random.default_rng(SEED)
    dt = gains.dt_s
    # ungated: the measurements' 1 cm noise is many of the gyro's σ
    on_time = StateEstimator(gains, gate_probability=None)
    late = StateEstimator(gains, fusion_delay_s=DELAY_TICKS * dt, gate_probability=None)
    for est in (on_time, late):
        est.reset(gains.trim_x)
    attitude = ATTITUDE + tuple(n for n in ("psi",) if n in gains.output_names)
    priors, covariances, steps, in_flight = [], [], [], []
    x_true = np.zeros(len(gains.state_names))
    for k in range(TICKS):
        t = 5.0 + k * dt  # any clock the measurements share
        on_time.catch_up()
        priors.append(on_time.x_dev.copy())
        covariances.append(on_time.kf.P.copy())
        vision = _absolute(gains, VISION + ODOMETRY, x_true, rng)
        gyro = _absolute(gains, attitude, x_true, rng)
        on_time.update(gyro)  # in the order the late filter's tick holds them
        on_time.update(vision)
        late.open_tick(t)
        late.update(gyro, t)
        in_flight.append((vision, t))
        if len(in_flight) > DELAY_TICKS:
            late.update(*in_flight.pop(0))
        late.fuse_due()
        if k >= DELAY_TICKS:
            horizon = k - DELAY_TICKS + 1  # the first tick the horizon has not fused
            late.catch_up()
            np.testing.assert_allclose(late.kf.x, priors[horizon], rtol=RTOL, atol=TOL)
            np.testing.assert_allclose(late.kf.P, covariances[horizon], rtol=DELAY_RTOL, atol=TOL)
            now = priors[horizon]
            for F, B, du in steps[horizon:]:
                now = F @ now + B @ du
            np.testing.assert_allclose(late.x_dev, now, rtol=RTOL, atol=TOL)
        u = gains.trim_u + rng.normal(0.0, 0.01, 4) * gains.servo.input_limits
        psi = rng.uniform(-math.pi, math.pi)
        for est in (on_time, late):
            est.predict(u, psi)
        F, B, _ = _turned(gains, psi)
        steps.append((F, B, u - gains.trim_u))
        x_true = F @ x_true + B @ (u - gains.trim_u)
    assert late.late == 0


def test_a_measurement_later_than_the_delay_is_fused_at_the_horizon_and_counted(gains):
    dt = gains.dt_s
    est = StateEstimator(gains, fusion_delay_s=2 * dt)
    est.reset(gains.trim_x)
    for k in range(5):
        est.open_tick(k * dt)
        est.fuse_due()
        est.predict(gains.trim_u, 0.0)
    est.open_tick(5 * dt)
    vision = _absolute(gains, VISION, np.zeros(len(gains.state_names)), np.random.default_rng(1))
    est.update(vision, 0.0)  # captured five ticks ago
    assert est.late == 1
    before = est.kf.x.copy()
    est.fuse_due()
    assert not np.array_equal(est.kf.x, before)  # it was fused, at the horizon


@pytest.mark.parametrize(
    "values, why",
    [
        ({"X": math.nan}, "non-finite"),
        ({"Y": math.inf, "Z": 0.0}, "non-finite"),
        ({"altitude": 1.0}, "no such"),
    ],  # fmt: skip
)
def test_bad_measurements_are_rejected_counted_and_change_nothing(gains, values, why):
    vision = _absolute(gains, VISION, np.zeros(len(gains.state_names)), np.random.default_rng(SEED))
    clean, faulted = StateEstimator(gains), StateEstimator(gains)
    for est in (clean, faulted):
        est.reset(gains.trim_x)
        est.update(vision)
    with pytest.raises(MeasurementRejected, match=why):
        faulted.update(values)
    assert (faulted.rejected, clean.rejected) == (1, 0)
    for est in (clean, faulted):
        est.predict(gains.trim_u, 0.0)
        est.catch_up()
    np.testing.assert_array_equal(faulted.x_dev, clean.x_dev)
    np.testing.assert_array_equal(faulted.kf.P, clean.kf.P)


def _hovering(gains, **kwargs):
    """An estimator at trim that has fused a few clean vision samples (its P settled)."""
    est = StateEstimator(gains, **kwargs)
    est.reset(gains.trim_x)
    for k in range(50):
        t_s = k * gains.dt_s
        est.open_tick(t_s)
        est.update({n: float(gains.trim_x[S.STATE_NAMES.index(n)]) for n in VISION}, t_s)
        est.fuse_due()
        est.predict(gains.trim_u, 0.0)
        est.catch_up()
    return est


@pytest.mark.parametrize("fusion_delay_ticks", [0, DELAY_TICKS])
def test_the_innovation_gate_refuses_a_2_m_vision_jump_and_fuses_a_1_cm_offset(
    gains, fusion_delay_ticks
):
    """Beyond the gate nothing is fused and the refusal counted; an offset the noise
    explains (one σ of the design's 1 cm) is fused as before."""
    dt = gains.dt_s
    trim = {name: float(gains.trim_x[S.STATE_NAMES.index(name)]) for name in VISION}
    jumped, nudged = dict(trim, X=trim["X"] + 2.0), dict(trim, X=trim["X"] + 0.01)
    results = {}
    for name, values in (("jumped", jumped), ("nudged", nudged)):
        est = _hovering(gains, fusion_delay_s=fusion_delay_ticks * dt)
        before = est.x_dev.copy()
        if fusion_delay_ticks == 0:
            if name == "jumped":
                with pytest.raises(MeasurementRejected, match="innovation gate: X, Y, Z"):
                    est.update(values)
            else:
                est.update(values)
        else:  # fused when the horizon reaches its tick, the gate decides there
            for k in range(fusion_delay_ticks + 1):
                est.open_tick(1.0 + k * dt)
                if k == 0:
                    est.update(values, 1.0)
                est.fuse_due()
                est.predict(gains.trim_u, 0.0)
                est.catch_up()
        results[name] = (est.gated, est.x_dev[gains.state_names.index("X")] - before[0])
    gated, moved_m = results["jumped"]
    assert gated == 1 and abs(moved_m) < 1e-9  # the 2 m were not fused
    gated, moved_m = results["nudged"]
    assert gated == 0 and moved_m > 1e-4  # the centimetre was


def test_no_gate_fuses_the_jump(gains):
    est = _hovering(gains, gate_probability=None)
    x0 = est.x_dev[gains.state_names.index("X")]
    trim_x = float(gains.trim_x[S.STATE_NAMES.index("X")])
    est.update({"X": trim_x + 2.0, "Y": 0.0, "Z": float(gains.trim_x[S.Z])})
    assert est.gated == 0 and est.x_dev[gains.state_names.index("X")] - x0 > 0.1


@pytest.mark.parametrize("scale, refused", [(1 - 1e-6, False), (1 + 1e-6, True)])
def test_the_gate_bounds_the_chi_square_of_the_gated_rows_innovation(gains, scale, refused):
    """Vision off by a vector whose yᵀ S⁻¹ y (S the rows' block of H P Hᵀ + R, solved by
    numpy) is a millionth inside, or outside, the χ² bound: fused, or refused."""
    est = _hovering(gains)
    est.catch_up()
    names = VISION + ODOMETRY
    rows = [gains.output_names.index(n) for n in names]
    H, R = gains.model.C[rows], gains.kalman.Rd[np.ix_(rows, rows)]
    cov = H @ est.kf.P @ H.T + R
    direction = np.random.default_rng(SEED).normal(size=len(names))
    bound = chi2.isf(DEFAULT_GATE_PROBABILITY, len(names))
    y = direction * math.sqrt(scale * bound / (direction @ np.linalg.solve(cov, direction)))
    trim_y = np.array([gains.trim_x[S.STATE_NAMES.index(n)] for n in names])
    values = dict(zip(names, (H @ est.x_dev + trim_y + y).tolist()))
    if refused:
        with pytest.raises(MeasurementRejected, match="innovation gate"):
            est.update(values)
    else:
        est.update(values)
    assert est.gated == int(refused)


def test_a_heading_measured_across_the_wrap_is_fused_the_short_way_round(committed_gains):
    """ψ estimated at 179°, measured at −179°: filterpy's update with the measurement
    moved by a turn (181°, 2° off, not 358°)."""
    gains = committed_gains("attitude-2int-heading")
    est = StateEstimator(gains, gate_probability=None)
    x16 = gains.trim_x.copy()
    x16[S.PSI] = math.radians(179.0)
    est.reset(x16)
    kf = _reference(gains, est)
    values = {"P": 0.0, "Q": 0.0, "R": 0.0, "psi": math.radians(-179.0)}
    est.update(values)
    _filterpy_update(gains, kf, {**values, "psi": math.radians(181.0)}, np.zeros(4))
    np.testing.assert_allclose(est.x_dev, kf.x, rtol=RTOL, atol=TOL)
    psi = gains.state_names.index("psi")
    assert math.radians(179.0) < est.x_dev[psi] + gains.trim_x[S.PSI] < math.radians(181.0)
