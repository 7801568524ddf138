"""The linear noise budget: its covariance is the recursion's, and it predicts the flights."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from quadpilot.closedloop import NoiseSettings, simulate_closed_loop
from quadpilot.design.noise_budget import (
    POSITION_NAMES,
    closed_loop,
    gust_budget_by_channel,
    gust_covariance,
    noise_budget,
)
from quadpilot.design.pipeline import design_gains
from quadpilot.reference.spec import parse_trajectory

MONTE_CARLO_STEPS = 60_000  # 600 s at 100 Hz
MONTE_CARLO_REL = 0.06  # twice the spread (±3 %) seen over seeds 0-2 for these designs
NONLINEAR_REL = 0.3  # the nonlinear, sometimes saturated flight vs the linear floor


@pytest.fixture(scope="module", params=[(2, "direct"), (1, "direct"), (2, "attitude")])
def gains(request, airframe):
    n, interface = request.param
    return design_gains(airframe, interface=interface, n_integrators=n)


def psd_sqrt(M: np.ndarray) -> np.ndarray:
    """L with L Lᵀ = M for a positive semi-definite M (Q_d is singular: gusts enter 6 of n)."""
    lam, V = np.linalg.eigh(M)
    return V * np.sqrt(np.clip(lam, 0.0, None))


def test_budget_is_the_covariance_of_the_tick_recursion(gains):
    """Run z ← A z + B_w w + B_v v with the gusts' Q_d (not the filter's, which may hold
    loop transfer recovery) and the gain file's R_d, compare the rms."""
    A, Bw, Bv = closed_loop(gains)
    rng = np.random.default_rng(0)
    Lw, Lv = psd_sqrt(gust_covariance(gains)), psd_sqrt(gains.kalman.Rd)
    rows = [gains.state_names.index(n) for n in POSITION_NAMES]
    z = np.zeros(A.shape[0])
    sq = 0.0
    burn_in = MONTE_CARLO_STEPS // 10
    for k in range(MONTE_CARLO_STEPS):
        w = Lw @ rng.standard_normal(Lw.shape[0])
        v = Lv @ rng.standard_normal(Lv.shape[0])
        z = A @ z + Bw @ w + Bv @ v
        if k >= burn_in:
            sq += float(z[rows] @ z[rows])
    mc_rms = np.sqrt(sq / (MONTE_CARLO_STEPS - burn_in))
    assert mc_rms == pytest.approx(noise_budget(gains).total_m, rel=MONTE_CARLO_REL)


def test_budget_splits_by_source(gains):
    b = noise_budget(gains)
    # independent sources add in variance
    assert b.total_m == pytest.approx(np.hypot(b.gusts_m, b.sensors_m), rel=1e-6)
    # feeding back the true state cannot do worse against the same gusts
    assert b.gusts_perfect_state_m < b.gusts_m
    assert b.spectral_radius < 1.0


def test_gust_channels_add_up_to_the_gust_budget(gains):
    b = noise_budget(gains)
    for perfect, total in ((False, b.gusts_m), (True, b.gusts_perfect_state_m)):
        ch = gust_budget_by_channel(gains, perfect_state=perfect)
        assert set(ch) == {"u", "v", "w", "P", "Q", "R"}
        assert np.sqrt(sum(v["rms_m"] ** 2 for v in ch.values())) == pytest.approx(total, rel=1e-6)
    # the paper's gusts on u and v dominate the horizontal error
    assert ch["u"]["X_m"] > 10 * ch["Q"]["X_m"]


def test_budget_predicts_the_noisy_nonlinear_flight(airframe):
    g = design_gains(airframe)
    spiral = parse_trajectory("spiral")
    rms = [
        simulate_closed_loop(
            g, spiral, duration_s=40.0, airframe=airframe, noise=NoiseSettings.paper(g, seed)
        ).metrics(settle_s=5.0).steady_rms_error_m
        for seed in (0, 1)
    ]  # fmt: skip
    assert np.mean(rms) == pytest.approx(noise_budget(g).total_m, rel=NONLINEAR_REL)


def test_unstable_loop_has_no_budget(airframe):
    g = design_gains(airframe)
    flipped = dataclasses.replace(g.servo, Kx=-g.servo.Kx)
    with pytest.raises(ValueError, match="unstable"):
        noise_budget(dataclasses.replace(g, servo=flipped))
