"""LQ servo with 0, 1 or 2 integrators of the tracking error (Bauer et al. eq. 2-3).

Augmented plant, for tracked outputs y_r = I_r x (positions, optionally ψ)::

    ẋ    = A x + B u
    ė_I  = r - I_r x          (1 and 2 integrators)
    ė_II = e_I                (2 integrators)

and u = -K x̄ = -K_x x - K_I e_I - K_II e_II minimises
J = ½ ∫ (x̄ᵀ Q x̄ + uᵀ R u) dt.  With no integrator the paper's "state
transformed LQ" law u = -K_x (x - I_rᵀ r) is used.  A ramp reference needs
two integrators (internal model principle): the loop then has zero
steady-state error to it; one integrator leaves a constant lag.

Weights follow Bryson's inverse-square rule from the paper's limits; the
integrator and position weights are the tuned knobs (e_II largest, e_I two
orders of magnitude smaller, positions small).  The discrete design runs at
the loop rate on the zero-order-hold plant with forward-Euler integrators —
the same recursion the runtime servo executes.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from control import dlqr, lqr
from scipy.linalg import expm

from quadpilot.model import state as S
from quadpilot.model.airframe import RPM_TO_RAD_S


@dataclasses.dataclass(frozen=True)
class ServoWeights:
    """Bryson limits (the paper's) and the tuned weights on positions and integrators."""

    velocity_limit_m_s: float = 0.5
    rate_limit_rad_s: float = math.radians(2.0)
    yaw_rate_limit_rad_s: float = math.radians(2.0)
    angle_limit_rad: float = math.radians(5.0)
    position_weight: float = 1.0
    e_i_weight: float = 1.0
    e_ii_weight: float = 100.0
    input_limits: tuple[float, ...] = (1000.0 * RPM_TO_RAD_S,) * 4
    heading_weight: float = 1.0  # on ψ where the design keeps it
    heading_integrator_scale: float = 1.0  # e_I and e_II weights of ψ, × this
    rotor_speed_limit_rad_s: float = 1000.0 * RPM_TO_RAD_S  # on η where the design keeps rotors
    # Bryson input weight from input_limits × this scale; the runtime still saturates at
    # input_limits.  Below 1 the inputs cost more than the saturation limit alone says.
    input_weight_scale: float = 1.0

    def state_weight(self, state_index: int) -> float:
        if state_index in (S.X, S.Y, S.Z):
            return self.position_weight
        if state_index in (S.U, S.V, S.W):
            return self.velocity_limit_m_s**-2
        if state_index in (S.P, S.Q):
            return self.rate_limit_rad_s**-2
        if state_index == S.R:
            return self.yaw_rate_limit_rad_s**-2
        if state_index in (S.PHI, S.THETA):
            return self.angle_limit_rad**-2
        if state_index == S.PSI:
            return self.heading_weight
        if state_index in (S.ETA1, S.ETA2, S.ETA3, S.ETA4):
            return self.rotor_speed_limit_rad_s**-2
        raise ValueError(f"no servo weight for state {S.STATE_NAMES[state_index]}")


def selection(tracked: tuple[int, ...], states: tuple[int, ...]) -> np.ndarray:
    """I_r: picks the tracked states out of the model's state vector."""
    Ir = np.zeros((len(tracked), len(states)))
    for row, k in enumerate(tracked):
        Ir[row, states.index(k)] = 1.0
    return Ir


def augment(
    A: np.ndarray, B: np.ndarray, Ir: np.ndarray, n_integrators: int
) -> tuple[np.ndarray, np.ndarray]:
    """(Ā, B̄) of eq. 2 for 0, 1 or 2 integrators."""
    if n_integrators not in (0, 1, 2):
        raise ValueError(f"integrators must be 0, 1 or 2, got {n_integrators!r}")
    n, m = B.shape
    p = Ir.shape[0]
    na = n + p * n_integrators
    Abar = np.zeros((na, na))
    Abar[:n, :n] = A
    if n_integrators >= 1:
        Abar[n : n + p, :n] = -Ir
    if n_integrators == 2:
        Abar[n + p :, n : n + p] = np.eye(p)
    Bbar = np.zeros((na, m))
    Bbar[:n] = B
    return Abar, Bbar


def weights(w: ServoWeights, states: tuple[int, ...], tracked: tuple[int, ...], n_integrators: int):
    """(Q, R) for the augmented state [x, e_I, e_II]."""
    q = [w.state_weight(k) for k in states]
    scale = [w.heading_integrator_scale if k == S.PSI else 1.0 for k in tracked]
    q += [w.e_i_weight * f for f in scale] * (n_integrators >= 1)
    q += [w.e_ii_weight * f for f in scale] * (n_integrators == 2)
    R = np.diag((w.input_weight_scale * np.asarray(w.input_limits, float)) ** -2)
    return np.diag(q), R


def zoh(A: np.ndarray, B: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization (Φ, Γ)."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * dt_s)
    return E[:n, :n], E[:n, n:]


def augment_discrete(
    Phi: np.ndarray, Gamma: np.ndarray, Ir: np.ndarray, n_integrators: int, dt_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Discrete augmented plant with forward-Euler integrators (the runtime recursion).

    e_I[k+1] = e_I[k] + dt (r[k] - I_r x[k]);  e_II[k+1] = e_II[k] + dt e_I[k].
    """
    Abar, Bbar = augment(Phi, Gamma, Ir, n_integrators)
    n = Phi.shape[0]
    Ad = np.eye(Abar.shape[0]) + dt_s * Abar
    Ad[:n, :n] = Phi
    return Ad, Bbar


@dataclasses.dataclass(frozen=True)
class ServoDesign:
    """A servo gain K = [K_x, K_I, K_II] with its Riccati solution and poles."""

    n_integrators: int
    tracked: tuple[int, ...]
    K: np.ndarray
    S: np.ndarray  # Riccati solution
    poles: np.ndarray  # closed-loop poles (continuous: s-plane, discrete: z-plane)
    Q: np.ndarray
    R: np.ndarray
    dt_s: float | None  # None for the continuous design

    def split(self, n_states: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K_x, K_I, K_II); missing integrator parts are zero-width."""
        p = len(self.tracked)
        Kx = self.K[:, :n_states]
        KI = self.K[:, n_states : n_states + p] if self.n_integrators >= 1 else self.K[:, :0]
        KII = self.K[:, n_states + p :] if self.n_integrators == 2 else self.K[:, :0]
        return Kx, KI, KII


def lq_servo(
    A: np.ndarray,
    B: np.ndarray,
    states: tuple[int, ...],
    tracked: tuple[int, ...],
    n_integrators: int,
    w: ServoWeights,
    *,
    dt_s: float | None = None,
) -> ServoDesign:
    """Continuous (dt_s None) or discrete LQ servo for the given reduced model."""
    Ir = selection(tracked, states)
    Q, R = weights(w, states, tracked, n_integrators)
    if dt_s is None:
        Abar, Bbar = augment(A, B, Ir, n_integrators)
        K, Sric, poles = lqr(Abar, Bbar, Q, R)
    else:
        Phi, Gamma = zoh(A, B, dt_s)
        Abar, Bbar = augment_discrete(Phi, Gamma, Ir, n_integrators, dt_s)
        K, Sric, poles = dlqr(Abar, Bbar, Q * dt_s, R * dt_s)
    return ServoDesign(
        n_integrators, tuple(tracked), np.asarray(K), np.asarray(Sric), np.asarray(poles),
        Q, R, dt_s,
    )  # fmt: skip
