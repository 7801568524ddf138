"""The steady-state estimator against filterpy's own predict_steadystate and
update_steadystate: with the gain file's kf_K at north, and at any fixed heading with
the stationary gain of the model turned there (solved anew from the Riccati equation);
a partial tick counted, a fusion delay refused, and a closed-loop flight with it."""

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from scipy.linalg import solve_discrete_are

from quadpilot.autopilot import Autopilot
from quadpilot.cli import main
from quadpilot.closedloop import simulate_closed_loop
from quadpilot.estimate.steady import SteadyStateEstimator
from quadpilot.model import state as S

TICKS = 80
SEED = 5
RTOL, ATOL = 1e-10, 1e-12
GAIN_RTOL = 1e-6  # the design's Riccati solution against one solved at the heading
STEADY_MAX_ERROR_M = 0.01


@pytest.fixture(scope="module", params=["direct-2int", "attitude-2int", "direct-2int-heading"])
def gains(request, committed_gains):
    return committed_gains(request.param)


def _turn(gains, psi):
    """T: the heading rotation on the state's X, Y pair."""
    T = np.eye(len(gains.state_names))
    i, j = gains.state_row["X"], gains.state_row["Y"]
    T[np.ix_([i, j], [i, j])] = [[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]]
    return T


def _measured(gains, x_dev, rng):
    """Every output near the state, absolute, by name."""
    out = {}
    for name in gains.output_names:
        i = gains.state_row[name]
        out[name] = float(x_dev[i] + gains.trim_x[S.STATE_NAMES.index(name)] + rng.normal(0, 1e-2))
    return out


def _fly_both(gains, psi, K):
    """Our estimator at heading ψ against filterpy's steady-state calls with gain K on the
    model turned to ψ, equal after every call."""
    rng = np.random.default_rng(SEED)
    T = _turn(gains, psi)
    kf = KalmanFilter(dim_x=len(gains.state_names), dim_z=len(gains.output_names), dim_u=4)
    kf.F, kf.B, kf.H, kf.K = T @ gains.model.Phi @ T.T, T @ gains.model.Gamma, gains.model.C, K
    est = SteadyStateEstimator(gains)
    x16 = gains.trim_x.copy()
    x16[S.PSI] = psi
    x16[S.STATE_NAMES.index("X")] += 0.05
    est.reset(x16)
    kf.x = est.kf.x.copy()
    trim_y = np.array([gains.trim_x[S.STATE_NAMES.index(n)] for n in gains.output_names])
    u_held = np.zeros(4)
    for _ in range(TICKS):
        values = _measured(gains, kf.x, rng)
        est.update(values)
        est.fuse_due()
        kf.update_steadystate(np.array(list(values.values())) - trim_y - gains.model.D @ u_held)
        np.testing.assert_allclose(est.x_dev, kf.x, rtol=RTOL, atol=ATOL)
        u = gains.trim_u + rng.normal(0.0, 0.01, 4) * gains.servo.input_limits
        u_held = u - gains.trim_u
        est.predict(u, psi)
        kf.predict_steadystate(u=u_held)
        np.testing.assert_allclose(est.x_dev, kf.x, rtol=RTOL, atol=ATOL)
    assert est.partial == 0


def test_equals_filterpy_steady_state_calls_with_the_gain_files_kf_k(gains):
    _fly_both(gains, 0.0, gains.kalman.K)


@pytest.mark.parametrize("psi_deg", [30.0, 90.0, -135.0])
def test_at_a_heading_equals_the_stationary_filter_of_the_turned_model(gains, psi_deg):
    psi = math.radians(psi_deg)
    T = _turn(gains, psi)
    F, Q = T @ gains.model.Phi @ T.T, T @ gains.kalman.Qd @ T.T
    H, R = gains.model.C, gains.kalman.Rd
    P = solve_discrete_are(F.T, H.T, Q, R)
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    z_xy = [gains.output_row["X"], gains.output_row["Y"]]
    Tz = np.eye(len(gains.output_names))
    Tz[np.ix_(z_xy, z_xy)] = [[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]]
    turned_K = T @ gains.kalman.K @ Tz.T  # the gain the estimator fuses with at ψ
    np.testing.assert_allclose(turned_K, K, rtol=GAIN_RTOL, atol=1e-9)
    _fly_both(gains, psi, turned_K)


def test_a_tick_without_every_output_is_fused_with_those_columns_and_counted(gains):
    est = SteadyStateEstimator(gains)
    est.reset(gains.trim_x)
    values = {"X": gains.trim_of("X") + 0.1, "Y": gains.trim_of("Y"), "Z": gains.trim_of("Z")}
    est.update(values)
    est.fuse_due()
    cols = [gains.output_row[n] for n in values]
    np.testing.assert_allclose(est.x_dev, gains.kalman.K[:, cols] @ [0.1, 0.0, 0.0], atol=ATOL)
    assert est.partial == 1


def test_a_fusion_delay_is_refused(committed_gains, capsys):
    with pytest.raises(ValueError, match="full filter"):
        Autopilot(committed_gains("direct-2int"), "hold", fusion_delay_s=0.03, estimator="steady")
    with pytest.raises(ValueError, match="estimator"):
        Autopilot(committed_gains("direct-2int"), "hold", estimator="stationary")
    assert main(["simulate", "--filter", "steady", "--vision-latency-ms", "30"]) == 2
    err = capsys.readouterr().err
    assert "--filter full" in err and len(err.strip().splitlines()) == 1


def test_the_spiral_flies_with_the_steady_state_filter(committed_gains, airframe):
    record = simulate_closed_loop(committed_gains("direct-2int"), "spiral", duration_s=10.0,
                                  airframe=airframe, estimator="steady")  # fmt: skip
    assert record.tracked_to_end
    assert record.metrics().steady_max_error_m < STEADY_MAX_ERROR_M
