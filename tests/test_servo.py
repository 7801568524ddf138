"""The runtime servo law against its formula: u = u_trim - K_x (x̂ - I_rᵀr) - K_I e_I
- K_II e_II, saturated at the design limits, integrators held while saturated."""

import numpy as np
import pytest

from quadpilot.control.servo import ServoLaw
from quadpilot.model import state as S

TICKS = 200
SEED = 5


@pytest.fixture(scope="module", params=["direct-2int", "direct-0int", "attitude-2int-heading"])
def gains(request, committed_gains):
    return committed_gains(request.param)


def test_command_follows_the_formula_through_saturation(gains):
    rng = np.random.default_rng(SEED)
    servo = ServoLaw(gains)
    names, tracked = gains.state_names, gains.tracked_names
    rows = [names.index(n) for n in tracked]
    trim_r = np.array([gains.trim_x[S.STATE_NAMES.index(n)] for n in tracked])
    Kx, lim = gains.servo.Kx, gains.servo.input_limits
    KI = gains.servo.KI if gains.servo.KI.size else np.zeros((4, len(tracked)))
    KII = gains.servo.KII if gains.servo.KII.size else np.zeros((4, len(tracked)))
    e_i, e_ii = np.zeros(len(tracked)), np.zeros(len(tracked))
    saturated_ticks = 0
    for k in range(TICKS):
        x = rng.normal(0.0, 1e-3 if k % 3 else 1.0, len(names))  # every third tick saturates
        r = trim_r + rng.normal(0.0, 1e-2, len(tracked))
        x_t = x.copy()
        x_t[rows] -= r - trim_r
        du = -Kx @ x_t - KI @ e_i - KII @ e_ii
        clipped = np.clip(du, -lim, lim)
        u = servo.command(x, r)
        np.testing.assert_allclose(u, gains.trim_u + clipped, rtol=1e-12, atol=1e-12)
        assert servo.saturated == bool((clipped != du).any())
        if servo.saturated:
            saturated_ticks += 1
        else:
            e_ii = e_ii + gains.dt_s * e_i
            e_i = e_i - gains.dt_s * x_t[rows]
        np.testing.assert_allclose(servo.e_i, e_i, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(servo.e_ii, e_ii, rtol=1e-12, atol=1e-15)
    assert 0 < saturated_ticks < TICKS


def test_a_nan_state_holds_the_integrators(gains):
    servo = ServoLaw(gains)
    hover_r = np.array([gains.trim_x[S.STATE_NAMES.index(n)] for n in gains.tracked_names])
    servo.command(np.full(len(gains.state_names), 1e-4), hover_r)  # integrators move off 0
    before = servo.e_i.copy(), servo.e_ii.copy()
    x = np.zeros(len(gains.state_names))
    x[0] = np.nan
    u = servo.command(x, hover_r)
    assert servo.saturated and not np.isfinite(u).all()
    np.testing.assert_array_equal(servo.e_i, before[0])
    np.testing.assert_array_equal(servo.e_ii, before[1])
