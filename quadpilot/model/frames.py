"""Frame conventions in one place: earth NED, body FRD, Z-Y-X Euler angles.

``rotation_ned_frd(phi, theta, psi)`` maps a body (FRD) vector into earth (NED)
axes.  Quaternions are w-first, as MAVLink sends them.  The functions are
compiled with numba so the dynamics can call them; they are plain callables
from Python too.
"""

import math

import numpy as np
from numba import njit


@njit(cache=True)
def rotation_ned_frd(phi: float, theta: float, psi: float) -> np.ndarray:
    """Rotation matrix R with v_ned = R @ v_frd (Z-Y-X Euler angles, rad)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    r = np.empty((3, 3))
    r[0, 0] = ct * cp
    r[0, 1] = sf * st * cp - cf * sp
    r[0, 2] = cf * st * cp + sf * sp
    r[1, 0] = ct * sp
    r[1, 1] = sf * st * sp + cf * cp
    r[1, 2] = cf * st * sp - sf * cp
    r[2, 0] = -st
    r[2, 1] = sf * ct
    r[2, 2] = cf * ct
    return r


@njit(cache=True)
def euler_rates(phi: float, theta: float, p: float, q: float, r: float) -> np.ndarray:
    """(phi_dot, theta_dot, psi_dot) from body rates; singular at theta = ±90°."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, tt = math.cos(theta), math.tan(theta)
    out = np.empty(3)
    out[0] = p + (sf * q + cf * r) * tt
    out[1] = cf * q - sf * r
    out[2] = (sf * q + cf * r) / ct
    return out


@njit(cache=True)
def quaternion_from_euler(phi: float, theta: float, psi: float) -> np.ndarray:
    """Unit quaternion [w, x, y, z] for the FRD-to-NED rotation."""
    c1, s1 = math.cos(psi / 2), math.sin(psi / 2)
    c2, s2 = math.cos(theta / 2), math.sin(theta / 2)
    c3, s3 = math.cos(phi / 2), math.sin(phi / 2)
    q = np.empty(4)
    q[0] = c1 * c2 * c3 + s1 * s2 * s3
    q[1] = c1 * c2 * s3 - s1 * s2 * c3
    q[2] = c1 * s2 * c3 + s1 * c2 * s3
    q[3] = s1 * c2 * c3 - c1 * s2 * s3
    return q


@njit(cache=True)
def euler_from_quaternion(q: np.ndarray) -> np.ndarray:
    """(phi, theta, psi) in rad from a quaternion [w, x, y, z] (normalised here)."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    w, x, y, z = q[0] / n, q[1] / n, q[2] / n, q[3] / n
    out = np.empty(3)
    out[0] = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    out[1] = math.asin(min(1.0, max(-1.0, 2.0 * (w * y - z * x))))
    out[2] = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return out


def warm_up() -> None:
    """Compile (or load from numba's cache) these kernels now, for callers from Python.

    The link converts setpoints and velocities with them and the SITL its
    telemetry and setpoints: compiled at their first packet, they would stall
    it for seconds on a fresh install.
    """
    rotation_ned_frd(0.0, 0.0, 0.0)
    euler_rates(0.0, 0.0, 0.0, 0.0, 0.0)
    euler_from_quaternion(quaternion_from_euler(0.0, 0.0, 0.0))


def wrap_pi(angle_rad: float) -> float:
    """Angle wrapped into [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def heading_rotation(psi_rad: float) -> np.ndarray:
    """2×2 R with (north, east) = R @ (forward, right) of the heading frame: the NED
    horizontal axes turned by ψ about down, where the hover linearization (ψ = 0) holds."""
    c, s = math.cos(psi_rad), math.sin(psi_rad)
    return np.array([[c, -s], [s, c]])
