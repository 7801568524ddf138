"""The nonlinear quadrotor model, written once: ``xdot = state_derivative(x, eta_cmd, d, params)``.

Bauer et al. Section 2: 6-DOF rigid body in NED/FRD, four rotors whose thrust
and torque are quadratic in rotor speed, rotor gyroscopic torques and
oblique-inflow effects.  The terms, per rotor i at hub position r_i with hub
air velocity v_h = v + ω × r_i (body axes):

* thrust along -z:  T_i = k_T η_i² + k_z η_i v_h,z  (axial inflow: climbing,
  v_h,z < 0, unloads the rotor; this also damps w and, through ω × r, P and Q);
* in-plane rotor (H-force) drag:  F_xy = -k_d η_i v_h,xy  (oblique inflow);
* blade-flapping moment:  k_flap η_i (-v_h,y, v_h,x, 0);
* reaction torque about z:  -s_i k_Q η_i²  (s_i = +1 spins clockwise seen
  from above, i.e. about body +z);
* rotor angular momentum h_r = J_r Σ s_i η_i e_z in the rigid-body equation
  J ω̇ = τ - ω × (J ω + h_r) - ḣ_r  (gyroscopic and spin-up torques).

Two-bladed rotors have an in-plane inertia that changes twice per turn; the
model has no blade-azimuth state (nor has the paper's 16-state model), so it
uses the azimuth average: that part is inside the body inertia, and J_r is the
polar inertia that carries h_r.  Motors are first-order lags of time constant
τ_m towards the commanded speed, which saturates at the rotor limits.

The right-hand side and the fixed-step RK4 integrator are compiled with numba:
an idiomatic small-array numpy version costs tens of µs per call, which would
cap the SITL far below the 50× real-time floor at 1 kHz physics.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from quadpilot.model import state as S
from quadpilot.model.airframe import GRAVITY_M_S2, Airframe
from quadpilot.model.frames import euler_rates, rotation_ned_frd

N_DISTURBANCES = 6  # body accelerations on u v w (m/s²) and P Q R (rad/s²)


class PhysicsParams(NamedTuple):
    """The airframe packed for the compiled kernel (SI units, FRD axes)."""

    mass_kg: float
    gravity_m_s2: float
    inertia_kg_m2: np.ndarray  # 3×3
    inertia_inv: np.ndarray  # 3×3
    rotor_pos_m: np.ndarray  # 4×3
    rotor_spin: np.ndarray  # 4, +1 clockwise from above
    k_thrust: float
    k_torque: float
    k_drag: float
    k_inflow: float
    k_flap: float
    rotor_inertia_kg_m2: float
    motor_tau_s: float
    rotor_speed_min_rad_s: float
    rotor_speed_max_rad_s: float
    body_drag: np.ndarray  # 3, N s²/m²


def physics_params(airframe: Airframe) -> PhysicsParams:
    """Pack an airframe into the kernel's parameter tuple."""
    inertia = airframe.inertia
    return PhysicsParams(
        mass_kg=airframe.mass_kg,
        gravity_m_s2=GRAVITY_M_S2,
        inertia_kg_m2=inertia,
        inertia_inv=np.linalg.inv(inertia),
        rotor_pos_m=np.ascontiguousarray(airframe.rotor_positions_m),
        rotor_spin=airframe.rotor_spin,
        k_thrust=airframe.thrust_coeff_n_per_rad2_s2,
        k_torque=airframe.torque_coeff_nm_per_rad2_s2,
        k_drag=airframe.rotor_drag_coeff_kg_per_rad,
        k_inflow=airframe.rotor_inflow_coeff_kg_per_rad,
        k_flap=airframe.rotor_flap_coeff_kg_m_per_rad,
        rotor_inertia_kg_m2=airframe.rotor_inertia_kg_m2,
        motor_tau_s=airframe.motor_time_constant_s,
        rotor_speed_min_rad_s=airframe.rotor_speed_min_rad_s,
        rotor_speed_max_rad_s=airframe.rotor_speed_max_rad_s,
        body_drag=np.array(airframe.body_drag_coeff_n_s2_per_m2),
    )


@njit(cache=True)
def state_derivative(
    x: np.ndarray, eta_cmd: np.ndarray, disturbance: np.ndarray, p: PhysicsParams
) -> np.ndarray:
    """The 16-state derivative (see the module docstring for every term)."""
    xdot = np.empty(S.N_STATES)
    u, v, w = x[S.U], x[S.V], x[S.W]
    pr, qr, rr = x[S.P], x[S.Q], x[S.R]
    phi, theta, psi = x[S.PHI], x[S.THETA], x[S.PSI]

    # Motors: first-order lag to the saturated command.
    eta_dot = np.empty(4)
    for i in range(4):
        c = min(max(eta_cmd[i], p.rotor_speed_min_rad_s), p.rotor_speed_max_rad_s)
        eta_dot[i] = (c - x[S.ETA1 + i]) / p.motor_tau_s
        xdot[S.ETA1 + i] = eta_dot[i]

    force = np.zeros(3)
    torque = np.zeros(3)
    h_rotor_z = 0.0
    h_rotor_dot_z = 0.0
    for i in range(4):
        eta = x[S.ETA1 + i]
        rx, ry, rz = p.rotor_pos_m[i, 0], p.rotor_pos_m[i, 1], p.rotor_pos_m[i, 2]
        # Hub air velocity v + ω × r.
        vhx = u + qr * rz - rr * ry
        vhy = v + rr * rx - pr * rz
        vhz = w + pr * ry - qr * rx
        thrust = max(p.k_thrust * eta * eta + p.k_inflow * eta * vhz, 0.0)
        fx = -p.k_drag * eta * vhx
        fy = -p.k_drag * eta * vhy
        fz = -thrust
        force[0] += fx
        force[1] += fy
        force[2] += fz
        torque[0] += ry * fz - rz * fy - p.k_flap * eta * vhy
        torque[1] += rz * fx - rx * fz + p.k_flap * eta * vhx
        torque[2] += rx * fy - ry * fx - p.rotor_spin[i] * p.k_torque * eta * eta
        h_rotor_z += p.rotor_inertia_kg_m2 * p.rotor_spin[i] * eta
        h_rotor_dot_z += p.rotor_inertia_kg_m2 * p.rotor_spin[i] * eta_dot[i]

    # Parasitic body drag, quadratic per axis.
    force[0] -= p.body_drag[0] * u * abs(u)
    force[1] -= p.body_drag[1] * v * abs(v)
    force[2] -= p.body_drag[2] * w * abs(w)

    # Gravity in body axes.
    mg = p.mass_kg * p.gravity_m_s2
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    force[0] += -mg * st
    force[1] += mg * sf * ct
    force[2] += mg * cf * ct

    # Translation in body axes: v̇ = F/m - ω × v.
    xdot[S.U] = force[0] / p.mass_kg - (qr * w - rr * v) + disturbance[0]
    xdot[S.V] = force[1] / p.mass_kg - (rr * u - pr * w) + disturbance[1]
    xdot[S.W] = force[2] / p.mass_kg - (pr * v - qr * u) + disturbance[2]

    # Rotation: J ω̇ = τ - ω × (J ω + h_r) - ḣ_r.
    J = p.inertia_kg_m2
    hx = J[0, 0] * pr + J[0, 1] * qr + J[0, 2] * rr
    hy = J[1, 0] * pr + J[1, 1] * qr + J[1, 2] * rr
    hz = J[2, 0] * pr + J[2, 1] * qr + J[2, 2] * rr + h_rotor_z
    m0 = torque[0] - (qr * hz - rr * hy)
    m1 = torque[1] - (rr * hx - pr * hz)
    m2 = torque[2] - (pr * hy - qr * hx) - h_rotor_dot_z
    Ji = p.inertia_inv
    xdot[S.P] = Ji[0, 0] * m0 + Ji[0, 1] * m1 + Ji[0, 2] * m2 + disturbance[3]
    xdot[S.Q] = Ji[1, 0] * m0 + Ji[1, 1] * m1 + Ji[1, 2] * m2 + disturbance[4]
    xdot[S.R] = Ji[2, 0] * m0 + Ji[2, 1] * m1 + Ji[2, 2] * m2 + disturbance[5]

    # Kinematics.
    rot = rotation_ned_frd(phi, theta, psi)
    for k in range(3):
        xdot[S.X + k] = rot[k, 0] * u + rot[k, 1] * v + rot[k, 2] * w
    angle_dot = euler_rates(phi, theta, pr, qr, rr)
    xdot[S.PHI] = angle_dot[0]
    xdot[S.THETA] = angle_dot[1]
    xdot[S.PSI] = angle_dot[2]
    return xdot


@njit(cache=True)
def rk4_step(
    x: np.ndarray, eta_cmd: np.ndarray, disturbance: np.ndarray, p: PhysicsParams, dt_s: float
) -> np.ndarray:
    """One classical Runge-Kutta step with the command held over the step."""
    k1 = state_derivative(x, eta_cmd, disturbance, p)
    k2 = state_derivative(x + 0.5 * dt_s * k1, eta_cmd, disturbance, p)
    k3 = state_derivative(x + 0.5 * dt_s * k2, eta_cmd, disturbance, p)
    k4 = state_derivative(x + dt_s * k3, eta_cmd, disturbance, p)
    return x + (dt_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
