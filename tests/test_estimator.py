"""The runtime estimator against filterpy's own KalmanFilter.update/predict, and
its rejection of bad measurements."""

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from quadpilot.estimate.kalman import MeasurementRejected, StateEstimator
from quadpilot.model import state as S

TICKS = 60
SEED = 3
TOL = 1e-12
RTOL = 1e-12  # the open-loop run grows some states to 1e5: equal to rounding, not to 1e-12 absolute
VISION = ("X", "Y", "Z")
ODOMETRY = ("u", "v", "w")
ATTITUDE = ("P", "Q", "R")


@pytest.fixture(scope="module", params=["direct-2int", "attitude-2int-heading"])
def gains(request, committed_gains):
    return committed_gains(request.param)


def _reference(gains, est):
    """A plain filterpy filter with the estimator's model and starting point."""
    kf = KalmanFilter(dim_x=len(gains.state_names), dim_z=len(gains.output_names), dim_u=4)
    kf.F, kf.B, kf.Q = gains.model.Phi.copy(), gains.model.Gamma.copy(), gains.kalman.Qd.copy()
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


def test_split_update_equals_filterpy_update_on_mixed_rates(gains):
    """Full sets, subsets, no measurement, and two updates in one tick; a set that
    repeats the last tick's uses the update ``predict`` prepared, others build theirs."""
    rng = np.random.default_rng(SEED)
    est = StateEstimator(gains, initial_std={"X": 0.01, "u": 0.1, "P": 0.02})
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
        est.predict(u)
        u_held = u - gains.trim_u
        kf.predict(u=u_held)
        np.testing.assert_allclose(est.x_dev, kf.x, rtol=RTOL, atol=TOL)
        if k % 2 == 0:  # on odd ticks the next update does the deferred covariance work
            est.catch_up()
            np.testing.assert_allclose(est.kf.P, kf.P, rtol=1e-9, atol=TOL)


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
        est.predict(gains.trim_u)
        est.catch_up()
    np.testing.assert_array_equal(faulted.x_dev, clean.x_dev)
    np.testing.assert_array_equal(faulted.kf.P, clean.kf.P)
