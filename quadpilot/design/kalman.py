"""Kalman filter design on the reduced model (Bauer et al. eq. 4).

ẋ = A x + B u + G x_n,  y = C x + D u + y_n, with state noise entering
u v w P Q R (G is n×6) and white measurement noise.  Units and meaning of
the noise numbers (the paper's "maximum errors"):

* measurement: ``measurement_std`` is the per-sample standard deviation of
  each sensor (vision 1 cm, velocity 0.1 m/s, gyro 0.05 °/s), so the discrete
  covariance is R_d = diag(σ²) and the continuous spectral density V = R_d·dt;
* state noise: ``process_std`` is the square root of the spectral density W
  of the gust accelerations on u v w (m/s per √s) and P Q R (rad/s per √s).

The discrete filter for the loop rate uses the exact process-noise
covariance (Van Loan).  Gains are stored in *filter* form (K_f: x̂⁺ = x̂⁻ +
K_f (y - ŷ⁻), what filterpy's ``KalmanFilter.update`` applies) and, for
comparison with python-control's ``dlqe``, in *predictor* form L = Φ K_f.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from control import lqe
from scipy.linalg import expm, solve_discrete_are

from quadpilot.design.lqservo import zoh
from quadpilot.model import state as S


@dataclasses.dataclass(frozen=True)
class NoiseModel:
    """The paper's sensor errors and gust magnitudes, by state name."""

    measurement_std: dict[str, float] = dataclasses.field(
        default_factory=lambda: {
            "X": 0.01, "Y": 0.01, "Z": 0.01,
            "u": 0.1, "v": 0.1, "w": 0.1,
            "P": math.radians(0.05), "Q": math.radians(0.05), "R": math.radians(0.05),
            "phi": math.radians(0.5), "theta": math.radians(0.5), "psi": math.radians(0.5),
        }
    )  # fmt: skip
    process_std: dict[str, float] = dataclasses.field(
        default_factory=lambda: {
            "u": 0.1, "v": 0.1, "w": 0.02,
            "P": math.radians(5.0), "Q": math.radians(5.0), "R": math.radians(2.0),
        }
    )  # fmt: skip
    # Loop transfer recovery at the plant input: a *fictitious* white noise on each
    # input (spectral-density std, input units per √s) added to the filter's process
    # noise only, Q_c = G W Gᵀ + q² B Bᵀ.  Not flown: the simulated gusts and sensor
    # errors stay ``process_std`` / ``measurement_std``.  0 (default): the plain filter.
    input_recovery_std: float = 0.0


def noise_input_matrix(states: tuple[int, ...]) -> np.ndarray:
    """G (n×6): gusts enter u v w P Q R."""
    G = np.zeros((len(states), len(S.DISTURBANCE_STATES)))
    for col, k in enumerate(S.DISTURBANCE_STATES):
        G[states.index(k), col] = 1.0
    return G


def van_loan(A: np.ndarray, Qc: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(Φ, Q_d) with Q_d = ∫₀^dt e^{Aτ} Qc e^{Aᵀτ} dτ, exactly."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = Qc
    M[n:, n:] = A.T
    E = expm(M * dt_s)
    Phi = E[n:, n:].T
    Qd = Phi @ E[:n, n:]
    return Phi, 0.5 * (Qd + Qd.T)


@dataclasses.dataclass(frozen=True)
class KalmanDesign:
    """Continuous and discrete filter for one reduced model and noise model."""

    G: np.ndarray
    W: np.ndarray  # continuous process spectral density (6×6)
    V: np.ndarray  # continuous measurement spectral density
    L_continuous: np.ndarray
    P_continuous: np.ndarray
    poles_continuous: np.ndarray
    dt_s: float
    Phi: np.ndarray
    Gamma: np.ndarray
    Qd: np.ndarray
    Rd: np.ndarray
    P_prior: np.ndarray  # steady a-priori covariance (discrete Riccati solution)
    P_posterior: np.ndarray
    K_filter: np.ndarray
    L_predictor: np.ndarray
    poles_discrete: np.ndarray  # eig(Φ - L C), z-plane


def process_noise_density(B: np.ndarray, G: np.ndarray, W: np.ndarray,
                          input_recovery_std: float) -> np.ndarray:  # fmt: skip
    """The continuous process-noise density the filter is designed for: the gusts
    G W Gᵀ plus, for loop transfer recovery, q² B Bᵀ."""
    return G @ W @ G.T + input_recovery_std**2 * (B @ B.T)


def kalman_design(
    A: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    states: tuple[int, ...],
    output_names: tuple[str, ...],
    noise: NoiseModel,
    dt_s: float,
) -> KalmanDesign:
    """Design the continuous filter (``lqe``) and its discrete twin at ``dt_s``."""
    G = noise_input_matrix(states)
    W = np.diag([noise.process_std[S.STATE_NAMES[k]] ** 2 for k in S.DISTURBANCE_STATES])
    Rd = np.diag([noise.measurement_std[name] ** 2 for name in output_names])
    V = Rd * dt_s
    Qc = process_noise_density(B, G, W, noise.input_recovery_std)
    Lc, Pc, Ec = lqe(A, np.eye(A.shape[0]), C, Qc, V)
    Phi, Gamma = zoh(A, B, dt_s)
    _, Qd = van_loan(A, Qc, dt_s)
    P = solve_discrete_are(Phi.T, C.T, Qd, Rd)
    P = 0.5 * (P + P.T)
    Kf = P @ C.T @ np.linalg.inv(C @ P @ C.T + Rd)
    Ppost = (np.eye(A.shape[0]) - Kf @ C) @ P
    Lp = Phi @ Kf
    return KalmanDesign(
        G=G, W=W, V=V, L_continuous=np.asarray(Lc), P_continuous=np.asarray(Pc),
        poles_continuous=np.asarray(Ec), dt_s=dt_s, Phi=Phi, Gamma=Gamma, Qd=Qd, Rd=Rd,
        P_prior=P, P_posterior=0.5 * (Ppost + Ppost.T), K_filter=Kf, L_predictor=Lp,
        poles_discrete=np.linalg.eigvals(Phi - Lp @ C),
    )  # fmt: skip
