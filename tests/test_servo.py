"""The runtime servo law against its formula, in the heading frame:
u = u_trim - K_x T(ψ)ᵀ(x̂ - I_rᵀr) - K_I T(ψ)ᵀe_I - K_II T(ψ)ᵀe_II, clipped at the design
limits; an integrator holds only when the input it drives is clipped and its step
would push further."""

import math

import numpy as np
import pytest

from quadpilot.control.servo import ServoLaw
from quadpilot.model import state as S

TICKS = 300
SEED = 5
EXACT = dict(rtol=1e-12, atol=1e-12)
# which input each tracked state's integrators drive, by the design's own physics
DRIVES = {
    "direct": {"X": "pitch", "Y": "roll", "Z": "collective", "psi": "yaw"},
    "attitude": {"X": "pitch", "Y": "roll", "Z": "thrust", "psi": "yaw_rate"},
}


@pytest.fixture(scope="module", params=["direct-2int", "direct-0int", "attitude-2int-heading"])
def gains(request, committed_gains):
    return committed_gains(request.param)


def _rotation(psi, gains, names):
    """T(ψ) on the named vector: the X, Y pair turned by ψ, everything else unchanged."""
    T = np.eye(len(names))
    if "X" in names:
        i, j = names.index("X"), names.index("Y")
        c, s = math.cos(psi), math.sin(psi)
        T[np.ix_([i, j], [i, j])] = [[c, -s], [s, c]]
    return T


def _hover_reference(gains):
    return np.array([gains.trim_x[S.STATE_NAMES.index(n)] for n in gains.tracked_names])


def test_each_integrator_drives_the_input_the_physics_says(gains):
    servo = ServoLaw(gains)
    expected = [gains.input_row[DRIVES[gains.interface][n]] for n in gains.tracked_names]
    if gains.n_integrators >= 1:
        assert list(servo.drives[0]) == expected
    if gains.n_integrators == 2:
        assert list(servo.drives[1]) == expected


def test_command_follows_the_formula_through_saturation_at_any_heading(gains):
    rng = np.random.default_rng(SEED)
    servo = ServoLaw(gains)
    names, tracked = gains.state_names, gains.tracked_names
    rows = [names.index(n) for n in tracked]
    trim_r = _hover_reference(gains)
    Kx, lim = gains.servo.Kx, gains.servo.input_limits
    KI = gains.servo.KI if gains.servo.KI.size else np.zeros((4, len(tracked)))
    KII = gains.servo.KII if gains.servo.KII.size else np.zeros((4, len(tracked)))
    drives = [gains.input_row[DRIVES[gains.interface][n]] for n in tracked]
    e_i, e_ii = np.zeros(len(tracked)), np.zeros(len(tracked))  # earth axes
    held = 0
    for k in range(TICKS):
        psi = rng.uniform(-math.pi, math.pi)
        x = rng.normal(0.0, 1e-3 if k % 3 else 1.0, len(names))  # every third tick saturates
        r = trim_r + rng.normal(0.0, 1e-2, len(tracked))
        z = x.copy()
        z[rows] -= r - trim_r
        if "psi" in tracked:
            z[names.index("psi")] = math.remainder(z[names.index("psi")], 2 * math.pi)
        T, Tr = _rotation(psi, gains, names), _rotation(psi, gains, tracked)
        z_h, e_i_h, e_ii_h = T.T @ z, Tr.T @ e_i, Tr.T @ e_ii
        du = -Kx @ z_h - KI @ e_i_h - KII @ e_ii_h
        clipped = np.clip(du, -lim, lim)
        u = servo.command(x, r, psi)
        np.testing.assert_allclose(u, gains.trim_u + clipped, **EXACT)
        assert servo.saturated == bool((clipped != du).any())
        side = np.sign(du - clipped)
        step_ii, step_i = gains.dt_s * e_i_h, -gains.dt_s * z_h[rows]
        for j, d in enumerate(drives):  # hold a step that pushes its clipped input further
            if -KII[d, j] * step_ii[j] * side[d] > 0:
                step_ii[j], held = 0.0, held + 1
            if -KI[d, j] * step_i[j] * side[d] > 0:
                step_i[j], held = 0.0, held + 1
        e_ii, e_i = Tr @ (e_ii_h + step_ii), Tr @ (e_i_h + step_i)
        np.testing.assert_allclose(servo.e_i, e_i, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(servo.e_ii, e_ii, rtol=1e-12, atol=1e-15)
    assert held > 0 or gains.n_integrators == 0


def test_a_heading_flies_as_north_does(gains):
    """The same error in the heading frame gives the same input at any heading."""
    rng = np.random.default_rng(SEED)
    names = gains.state_names
    x_north = rng.normal(0.0, 1e-3, len(names))
    r = _hover_reference(gains)
    u_north = ServoLaw(gains).command(x_north, r, 0.0)
    for psi in (0.5, math.pi / 2, math.pi, -2.4):
        x = _rotation(psi, gains, names) @ x_north  # the world error turned with the vehicle
        np.testing.assert_allclose(ServoLaw(gains).command(x, r, psi), u_north, **EXACT)


def test_a_clipped_input_holds_only_its_own_integrators(committed_gains):
    gains = committed_gains("attitude-2int-heading")
    servo = ServoLaw(gains)
    x = np.zeros(len(gains.state_names))
    r = _hover_reference(gains)
    r[:3] += [0.002, -0.001, 0.001]  # a small position error on every axis
    r[3] += 1.0  # and a heading error that pins the yaw-rate input
    yaw = gains.input_row["yaw_rate"]
    u = servo.command(x, r, 0.3)
    assert servo.clipped[yaw] and servo.clipped.sum() == 1
    assert abs(u[yaw] - gains.trim_u[yaw]) == pytest.approx(gains.servo.input_limits[yaw])
    psi = gains.tracked_names.index("psi")
    assert servo.e_i[psi] == 0.0  # winding further into the limit: held
    assert np.all(servo.e_i[:3] != 0.0)  # position keeps integrating
    # The same heading error with the input pinned at its other limit by a yaw rate:
    # the step now unwinds, so it is taken.
    side = np.sign(u[yaw] - gains.trim_u[yaw])
    for rate in (50.0, -50.0):
        x[gains.state_row["R"]] = rate
        u = servo.command(x, r, 0.3)
        if np.sign(u[yaw] - gains.trim_u[yaw]) == -side:
            break
    assert servo.clipped[yaw] and servo.e_i[psi] != 0.0


def test_a_nan_state_holds_the_integrators(gains):
    servo = ServoLaw(gains)
    hover_r = _hover_reference(gains)
    servo.command(np.full(len(gains.state_names), 1e-4), hover_r, 0.2)  # integrators move
    before = servo.e_i.copy(), servo.e_ii.copy()
    x = np.zeros(len(gains.state_names))
    x[0] = np.nan
    u = servo.command(x, hover_r, 0.2)
    assert servo.saturated and not np.isfinite(u).all()
    np.testing.assert_array_equal(servo.e_i, before[0])
    np.testing.assert_array_equal(servo.e_ii, before[1])
