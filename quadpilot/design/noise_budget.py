"""Where the tracking error under noise comes from: the linear noise budget of a design.

The closed loop at the loop rate — the design's discrete plant (Φ, Γ), the
Kalman filter (update, then command, then predict, as the flight loop ticks)
and the servo with its integrators — is a linear system driven by white
process noise (Q_d: gusts) and measurement noise (R_d).  Its stationary
covariance (a discrete Lyapunov equation) gives the rms position error a
design can reach against the noise model in its gain file, without a
simulation, and splits it by source:

* ``total_m``: gusts and sensor noise, with the Kalman filter;
* ``gusts_m`` / ``sensors_m``: each source alone;
* ``gusts_perfect_state_m``: gusts with the true state fed back — what the
  servo weights alone allow; the rest of ``gusts_m`` is estimation lag;
* ``gust_budget_by_channel``: the gust part per gust channel (u v w P Q R).

Linear and unsaturated, so it is a floor for the nonlinear runs of
``quadpilot simulate --noise paper``, not a replacement (the feedthrough D
is neglected).  Position errors are 3-D magnitudes: √(σ_X² + σ_Y² + σ_Z²).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.linalg import solve_discrete_lyapunov

from quadpilot.design.kalman import van_loan
from quadpilot.design.lqservo import selection
from quadpilot.gainfile import Gains
from quadpilot.model import state as S

POSITION_NAMES = ("X", "Y", "Z")


@dataclasses.dataclass(frozen=True)
class NoiseBudget:
    total_m: float
    gusts_m: float
    sensors_m: float
    gusts_perfect_state_m: float
    spectral_radius: float  # of the closed loop with the filter; < 1: stable


def closed_loop(gains: Gains, perfect_state: bool = False):
    """(A, B_w, B_v) of one tick, z ← A z + B_w w + B_v v, for z = [x, x̂⁻, e_I, e_II]
    (the integrators the design has), gusts w and sensor noise v."""
    Phi, Gam, C = gains.model.Phi, gains.model.Gamma, gains.model.C
    Kx, K = gains.servo.Kx, gains.kalman.K
    n, m = Gam.shape
    p = len(gains.tracked_names)
    ny = C.shape[0]
    k = gains.n_integrators
    K_e = np.hstack([gains.servo.KI, gains.servo.KII][:k]) if k else np.zeros((m, 0))
    Ir = selection(tuple(S.STATE_NAMES.index(t) for t in gains.tracked_names), gains.state_indices)
    eye = np.eye(n)
    # x̂⁺ = Mx x + Mh x̂⁻ + Mv v
    if perfect_state:
        Mx, Mh, Mv = eye, np.zeros((n, n)), np.zeros((n, ny))
    else:
        Mx, Mh, Mv = K @ C, eye - K @ C, K
    N = 2 * n + k * p
    x, xh, e_i, e = slice(0, n), slice(n, 2 * n), slice(2 * n, 2 * n + p), slice(2 * n, N)
    A, Bw, Bv = np.zeros((N, N)), np.zeros((N, n)), np.zeros((N, ny))
    # u = -Kx x̂⁺ - K_e e = Ux x + Uh x̂⁻ + Uv v - K_e e
    Ux, Uh, Uv = -Kx @ Mx, -Kx @ Mh, -Kx @ Mv
    # x ← Φ x + Γ u + w
    A[x, x], A[x, xh], A[x, e], Bv[x] = Phi + Gam @ Ux, Gam @ Uh, -Gam @ K_e, Gam @ Uv
    # x̂⁻ ← Φ x̂⁺ + Γ u
    A[xh, x], A[xh, xh] = Phi @ Mx + Gam @ Ux, Phi @ Mh + Gam @ Uh
    A[xh, e], Bv[xh] = -Gam @ K_e, Phi @ Mv + Gam @ Uv
    Bw[x] = eye
    if k == 0:
        return A, Bw, Bv
    # e_I ← e_I - dt I_r x̂⁺ (r = 0); e_II ← e_II + dt e_I
    A[e, e] = np.eye(k * p)
    if k == 2:
        A[2 * n + p :, e_i] = gains.dt_s * np.eye(p)
    A[e_i, x] = -gains.dt_s * Ir @ Mx
    A[e_i, xh] = -gains.dt_s * Ir @ Mh
    Bv[e_i] = -gains.dt_s * Ir @ Mv
    return A, Bw, Bv


def _position_variances(gains: Gains, A, drive) -> np.ndarray:
    """Stationary variances of X Y Z (m²) of z ← A z + noise with covariance ``drive``."""
    P = solve_discrete_lyapunov(A, drive)
    rows = [gains.state_names.index(n) for n in POSITION_NAMES]
    return np.clip(np.diag(P[np.ix_(rows, rows)]), 0.0, None)


def _position_rms_m(gains: Gains, A, drive) -> float:
    return float(np.sqrt(_position_variances(gains, A, drive).sum()))


def _stable_loop(gains: Gains, perfect_state: bool = False):
    """``closed_loop`` and its spectral radius, or ValueError if it has no steady state."""
    A, Bw, Bv = closed_loop(gains, perfect_state)
    radius = float(max(abs(np.linalg.eigvals(A))))
    if radius >= 1.0:
        raise ValueError(f"closed loop unstable (spectral radius {radius:.4f}): no budget")
    return A, Bw, Bv, radius


def gust_covariance(gains: Gains, channel: str | None = None) -> np.ndarray:
    """Q_d of the gusts (G W Gᵀ, Van Loan), of all channels or of one (u v w P Q R).

    Not the filter's ``kf_Qd``: that may also hold the fictitious input noise of
    loop transfer recovery, which is not flown.
    """
    G, W = gains.kalman.G, np.array(gains.kalman.W, float)
    if channel is not None:
        keep = [S.STATE_NAMES[k] == channel for k in S.DISTURBANCE_STATES]
        W = np.diag(np.where(keep, np.diag(W), 0.0))
    return van_loan(gains.model.A, G @ W @ G.T, gains.dt_s)[1]


def noise_budget(gains: Gains) -> NoiseBudget:
    """The stationary rms position error of ``gains`` against its own noise model."""
    Qd, Rd = gust_covariance(gains), gains.kalman.Rd
    A, Bw, Bv, radius = _stable_loop(gains)
    gusts, sensors = Bw @ Qd @ Bw.T, Bv @ Rd @ Bv.T
    Ap, Bwp, _ = closed_loop(gains, perfect_state=True)
    return NoiseBudget(
        total_m=_position_rms_m(gains, A, gusts + sensors),
        gusts_m=_position_rms_m(gains, A, gusts),
        sensors_m=_position_rms_m(gains, A, sensors),
        gusts_perfect_state_m=_position_rms_m(gains, Ap, Bwp @ Qd @ Bwp.T),
        spectral_radius=radius,
    )


def gust_budget_by_channel(
    gains: Gains, perfect_state: bool = False
) -> dict[str, dict[str, float]]:
    """The gust part of the budget split by gust channel (u v w P Q R) and position axis.

    The channels are independent, so their stationary variances add up to
    ``gusts_m``² (or ``gusts_perfect_state_m``² with ``perfect_state``).  Per
    channel: the 3-D rms and the X / Y / Z rms, in m.
    """
    A, Bw, _, _ = _stable_loop(gains, perfect_state)
    out = {}
    for k in S.DISTURBANCE_STATES:
        name = S.STATE_NAMES[k]
        var = _position_variances(gains, A, Bw @ gust_covariance(gains, name) @ Bw.T)
        out[name] = {
            "rms_m": float(np.sqrt(var.sum())),
            **{f"{ax}_m": float(np.sqrt(v)) for ax, v in zip(POSITION_NAMES, var)},
        }
    return out
