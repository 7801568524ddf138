"""Physics checks of the 16-state model against closed-form answers."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadpilot.model import state as S
from quadpilot.model.airframe import GRAVITY_M_S2, load_airframe
from quadpilot.model.dynamics import N_DISTURBANCES, PhysicsParams, state_derivative
from quadpilot.model.frames import (
    euler_from_quaternion,
    quaternion_from_euler,
    rotation_ned_frd,
    wrap_pi,
)
from quadpilot.model.plant import Plant
from quadpilot.model.trim import hover_trim

FREE_FALL_S = 2.0
FREE_FALL_RTOL = 1e-9  # RK4 integrates a constant acceleration exactly
DRAG_FALL_RTOL = 1e-6
MOMENTUM_RTOL = 1e-8
ORTHONORMAL_ATOL = 1e-12
TUMBLE_S = 60.0
TUMBLE_SAMPLE_S = 0.05
ROUND_TRIP_ATOL_RAD = 1e-9
QUATERNION_ATOL = 1e-12
GYRO_RTOL = 1e-9
FD_STEP = 1e-6  # relative step for central differences (body drag w|w| is only C1 at rest)
FD_RTOL = 1e-6

NO_DISTURBANCE = np.zeros(N_DISTURBANCES)
PLANT = Plant.from_airframe(load_airframe())


def with_physics(**changes) -> Plant:
    return dataclasses.replace(PLANT, physics=PLANT.physics._replace(**changes))


def rotors_stopped_command(plant: Plant) -> np.ndarray:
    """A collective below every hover speed: the motor commands saturate at the 0 rad/s minimum."""
    assert plant.airframe.rotor_speed_min_rad_s == 0.0
    return np.array([0.0, 0.0, 0.0, -2.0 * float(np.max(plant.direct.eta_base_rad_s))])


# ---------------------------------------------------------------- free fall


def fall(plant: Plant) -> tuple[np.ndarray, np.ndarray]:
    u = rotors_stopped_command(plant)
    assert np.all(plant.direct.motor_commands(u) == plant.airframe.rotor_speed_min_rad_s)
    x = S.zeros()  # rotors at rest, level, still
    t_s = np.linspace(0.0, FREE_FALL_S, 11)
    z = [x[S.Z]]
    for dt in np.diff(t_s):
        x = plant.advance("direct", x, u, float(dt))
        z.append(x[S.Z])
        assert np.all(x[S.ETA] == 0.0) and x[S.PHI] == x[S.THETA] == 0.0
    return t_s, np.array(z)


def test_free_fall_without_drag_is_half_g_t_squared():
    t_s, z = fall(with_physics(body_drag=np.zeros(3)))
    np.testing.assert_allclose(z, 0.5 * GRAVITY_M_S2 * t_s**2, rtol=FREE_FALL_RTOL, atol=1e-12)


def test_free_fall_with_body_drag_follows_the_log_cosh_law():
    """z = (v_t²/g) ln cosh(g t / v_t), terminal speed v_t = sqrt(m g / c_z)."""
    af = PLANT.airframe
    v_t = math.sqrt(af.mass_kg * GRAVITY_M_S2 / af.body_drag_coeff_n_s2_per_m2[2])
    t_s, z = fall(PLANT)
    expected = v_t**2 / GRAVITY_M_S2 * np.log(np.cosh(GRAVITY_M_S2 * t_s / v_t))
    np.testing.assert_allclose(z, expected, rtol=DRAG_FALL_RTOL, atol=1e-12)
    assert z[-1] < 0.5 * GRAVITY_M_S2 * FREE_FALL_S**2  # drag does slow the fall


# ---------------------------------------------------------------- free rotation


def free_rotation_plant(inertia: np.ndarray | None = None) -> Plant:
    """No aerodynamics: only gravity (through the CG) and the rigid body with spinning rotors."""
    changes = dict(k_thrust=0.0, k_torque=0.0, k_drag=0.0, k_inflow=0.0, k_flap=0.0)
    changes["body_drag"] = np.zeros(3)
    if inertia is not None:
        changes.update(inertia_kg_m2=inertia, inertia_inv=np.linalg.inv(inertia))
    plant = with_physics(**changes)
    assert plant.physics.rotor_inertia_kg_m2 > 0
    return plant


def angular_momentum_ned(p: PhysicsParams, x: np.ndarray) -> np.ndarray:
    """R (J ω + h_r e_z): body plus rotor angular momentum in earth axes."""
    h_rotor = p.rotor_inertia_kg_m2 * float(np.dot(p.rotor_spin, x[S.ETA]))
    h_body = p.inertia_kg_m2 @ x[S.RATE] + np.array([0.0, 0.0, h_rotor])
    return rotation_ned_frd(x[S.PHI], x[S.THETA], x[S.PSI]) @ h_body


def tumble(plant: Plant) -> np.ndarray:
    """A tumbling run with the rotors held at unequal constant speeds; returns samples."""
    x = S.zeros()
    x[S.ETA] = [400.0, 300.0, 500.0, 450.0]  # net rotor momentum along body z
    x[S.RATE] = [1.0, -0.7, 3.0]
    u = plant.direct.pilot_commands(x[S.ETA])  # command = current speed: no spin-up
    samples = [x]
    for _ in range(round(TUMBLE_S / TUMBLE_SAMPLE_S)):
        x = plant.advance("direct", x, u, TUMBLE_SAMPLE_S)
        samples.append(x)
    return np.array(samples)


# A full inertia tensor with products of inertia, so the test is not just the principal-axis case.
SKEWED_INERTIA = np.array([[3.65e-3, 2e-4, -1e-4], [2e-4, 3.68e-3, 3e-4], [-1e-4, 3e-4, 7.03e-3]])


@pytest.mark.parametrize("inertia", [None, SKEWED_INERTIA], ids=["shipped", "products"])
def test_angular_momentum_is_conserved_in_free_rotation(inertia):
    plant = free_rotation_plant(inertia)
    xs = tumble(plant)
    h = np.array([angular_momentum_ned(plant.physics, x) for x in xs])
    # It really tumbles: the attitude swings about all axes and ω moves in the body.
    assert min(np.ptp(xs[:, S.PHI]), np.ptp(xs[:, S.THETA])) > 0.5 and np.ptp(xs[:, S.PSI]) > 6.0
    assert min(np.ptp(xs[:, S.P]), np.ptp(xs[:, S.Q])) > 1.0
    np.testing.assert_array_equal(xs[:, S.ETA], xs[:1, S.ETA].repeat(len(xs), 0))
    err = np.linalg.norm(h - h[0], axis=1) / np.linalg.norm(h[0])
    assert err.max() < MOMENTUM_RTOL


def test_rotation_matrix_stays_orthonormal_over_a_long_tumble():
    xs = tumble(free_rotation_plant())
    for x in xs:
        r = rotation_ned_frd(x[S.PHI], x[S.THETA], x[S.PSI])
        np.testing.assert_allclose(r.T @ r, np.eye(3), rtol=0, atol=ORTHONORMAL_ATOL)
        assert math.isclose(np.linalg.det(r), 1.0, abs_tol=ORTHONORMAL_ATOL)


def rotation_from_quaternion(q: np.ndarray) -> np.ndarray:
    """Textbook rotation matrix of a w-first unit quaternion."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


angles = st.tuples(
    st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1)
)  # away from gimbal lock (theta = ±90°) where the Euler angles are not unique


@settings(derandomize=True, max_examples=300, deadline=None)
@given(euler=angles)
def test_quaternion_euler_round_trip(euler):
    q = quaternion_from_euler(*euler)
    assert math.isclose(np.linalg.norm(q), 1.0, abs_tol=QUATERNION_ATOL)
    back = euler_from_quaternion(q)
    diff = [wrap_pi(a - b) for a, b in zip(back, euler, strict=True)]
    np.testing.assert_allclose(diff, 0.0, atol=ROUND_TRIP_ATOL_RAD)
    np.testing.assert_allclose(
        rotation_from_quaternion(q), rotation_ned_frd(*euler), atol=QUATERNION_ATOL
    )


def test_euler_convention_is_z_y_x_ned_frd():
    """Nose-down pitch points the body x axis at the ground (+Z NED); yaw 90° points it east."""
    pitch_down = rotation_ned_frd(0.0, -math.radians(30), 0.0) @ np.array([1.0, 0.0, 0.0])
    assert pitch_down[2] > 0
    east = rotation_ned_frd(0.0, 0.0, math.pi / 2) @ np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(east, [0.0, 1.0, 0.0], atol=1e-15)
    right_down = rotation_ned_frd(math.radians(30), 0.0, 0.0) @ np.array([0.0, 1.0, 0.0])
    assert right_down[2] > 0  # positive roll drops the right side


# ---------------------------------------------------------------- gyroscopic torque


def gyro_state() -> np.ndarray:
    x = S.zeros()
    x[S.ETA] = [500.0, 500.0, 300.0, 300.0]  # CCW pair faster: net rotor momentum
    x[S.P] = 1.0
    return x


def pitch_acceleration(plant: Plant, x: np.ndarray) -> float:
    return state_derivative(x, x[S.ETA], NO_DISTURBANCE, plant.physics)[S.Q]


def test_gyroscopic_torque_is_minus_omega_cross_rotor_momentum():
    """Rolling at P with rotor momentum h along body z gives Q̇ = P h / J_y (from -ω × h e_z)."""
    plant = free_rotation_plant()
    p, x = plant.physics, gyro_state()
    h_rotor = p.rotor_inertia_kg_m2 * float(np.dot(p.rotor_spin, x[S.ETA]))
    expected = x[S.P] * h_rotor / p.inertia_kg_m2[1, 1]
    assert expected != 0.0
    assert math.isclose(pitch_acceleration(plant, x), expected, rel_tol=GYRO_RTOL)


@pytest.mark.parametrize("aero", [False, True], ids=["rotor-only", "shipped"])
def test_gyroscopic_torque_changes_sign_with_rotor_spin(aero):
    base = PLANT if aero else free_rotation_plant()
    flipped = dataclasses.replace(
        base, physics=base.physics._replace(rotor_spin=-base.physics.rotor_spin)
    )
    x = gyro_state()
    q_dot, q_dot_flipped = pitch_acceleration(base, x), pitch_acceleration(flipped, x)
    if not aero:
        assert q_dot != 0.0
        assert math.isclose(q_dot_flipped, -q_dot, rel_tol=GYRO_RTOL)
    # With aerodynamics the spin-independent part cancels in the difference.
    p = base.physics
    h_rotor = p.rotor_inertia_kg_m2 * float(np.dot(p.rotor_spin, x[S.ETA]))
    expected = 2.0 * x[S.P] * h_rotor / p.inertia_kg_m2[1, 1]
    assert math.isclose(q_dot - q_dot_flipped, expected, rel_tol=GYRO_RTOL)


# ---------------------------------------------------------------- Jacobian at hover


HOVER = hover_trim(PLANT)


def fd_state(index_out: int, direction: np.ndarray) -> float:
    """Central difference of xdot[index_out] along a state direction, at hover."""
    scale = max(1.0, float(np.max(np.abs(HOVER.x[direction != 0]))))
    h = FD_STEP * scale
    plus = PLANT.xdot("direct", HOVER.x + h * direction, HOVER.u)
    minus = PLANT.xdot("direct", HOVER.x - h * direction, HOVER.u)
    return (plus[index_out] - minus[index_out]) / (2 * h)


def fd_input(index_out: int, direction: np.ndarray) -> float:
    h = FD_STEP * float(np.max(HOVER.eta_rad_s))
    plus = PLANT.xdot("direct", HOVER.x, HOVER.u + h * direction)
    minus = PLANT.xdot("direct", HOVER.x, HOVER.u - h * direction)
    return (plus[index_out] - minus[index_out]) / (2 * h)


def unit(size: int, *indices: int) -> np.ndarray:
    e = np.zeros(size)
    e[list(indices)] = 1.0
    return e


def hover_jacobian_cases():
    p = PLANT.physics
    eta = float(HOVER.eta_rad_s[0])
    m = p.mass_kg
    pos = p.rotor_pos_m
    jx, jy, jz = np.diag(p.inertia_kg_m2)
    collective_rotors = unit(S.N_STATES, S.ETA1, S.ETA2, S.ETA3, S.ETA4)
    pitch_rotors = np.zeros(S.N_STATES)
    pitch_rotors[S.ETA] = np.sign(pos[:, 0])  # front up, back down
    collective_cmd, yaw_cmd = unit(4, 3), unit(4, 2)
    roll_damping = -eta * (p.k_inflow * np.sum(pos[:, 1] ** 2) + p.k_drag * np.sum(pos[:, 2] ** 2))
    roll_damping += p.k_flap * eta * np.sum(pos[:, 2])
    return {
        # Rotor thrust −k_T η² on w, all four rotors together.
        "dw_dot/d(eta, collective)": (
            fd_state,
            S.W,
            collective_rotors,
            -2 * p.k_thrust * eta * 4 / m,
        ),
        # Axial inflow unloads the rotors as the vehicle sinks (body drag is quadratic: 0 at rest).
        "dw_dot/dw": (fd_state, S.W, unit(S.N_STATES, S.W), -4 * p.k_inflow * eta / m),
        # In-plane rotor drag.
        "du_dot/du": (fd_state, S.U, unit(S.N_STATES, S.U), -4 * p.k_drag * eta / m),
        # Gravity tilts with the body.
        "du_dot/dtheta": (fd_state, S.U, unit(S.N_STATES, S.THETA), -p.gravity_m_s2),
        "dv_dot/dphi": (fd_state, S.V, unit(S.N_STATES, S.PHI), p.gravity_m_s2),
        # Differential thrust front/back about the CG.
        "dQ_dot/d(eta, pitch)": (
            fd_state,
            S.Q,
            pitch_rotors,
            2 * p.k_thrust * eta * np.sum(np.abs(pos[:, 0])) / jy,
        ),
        "dP_dot/dP": (fd_state, S.P, unit(S.N_STATES, S.P), roll_damping / jx),
        # Motors: first-order lag to the command.
        "deta1_dot/d collective": (fd_input, S.ETA1, collective_cmd, 1 / p.motor_tau_s),
        # Spin-up reaction: -ḣ_r, with ḣ_r = J_r Σ s_i η̇_i and the yaw command -s_i on each motor.
        "dR_dot/d yaw": (fd_input, S.R, yaw_cmd, 4 * p.rotor_inertia_kg_m2 / (p.motor_tau_s * jz)),
        "dX_dot/du": (fd_state, S.X, unit(S.N_STATES, S.U), 1.0),
        "dpsi_dot/dR": (fd_state, S.PSI, unit(S.N_STATES, S.R), 1.0),
    }


@pytest.mark.parametrize("case", list(hover_jacobian_cases()))
def test_hover_jacobian_matches_the_analytic_terms(case):
    fd, index_out, direction, expected = hover_jacobian_cases()[case]
    assert expected != 0.0
    assert math.isclose(fd(index_out, direction), expected, rel_tol=FD_RTOL)


def test_disturbance_adds_to_the_body_accelerations():
    d = np.arange(1.0, 7.0)
    base = PLANT.xdot("direct", HOVER.x, HOVER.u)
    pushed = PLANT.xdot("direct", HOVER.x, HOVER.u, disturbance=d)
    np.testing.assert_allclose(
        pushed[list(S.DISTURBANCE_STATES)] - base[list(S.DISTURBANCE_STATES)], d
    )
