"""Model reduction to the paper's 11 states, and the structural checks behind it.

Bauer et al. remove the rotor states, then ψ, keeping only what is
controllable and observable, and never an unstable mode.  Two removals:

* **Rotor states — residualization in momentum coordinates.**  Our motors
  are first-order lags (τ_m = 5 ms on the Hummingbird), so the rotor speeds
  *do* feed the rigid body; deleting them (the paper's choice, where they had
  no effect) would cut the input path.  Plain singular perturbation (η̇ = 0)
  is exact at DC but drops the spin-up reaction torque -J_r Σ s_i η̇_i, which
  on this airframe equals the aerodynamic yaw torque already at 6 rad/s and
  makes a sampled yaw loop unstable.  So the slow coordinate is first changed
  to z = x_s + T η with T = -B_s B_η⁻¹, chosen so that u no longer enters ż
  directly: for R this is the yaw rate of body *plus* rotors,
  R + (J_r / I_zz) Σ s_i η_i, whose derivative is the aerodynamic torque only.
  Residualizing η in these coordinates keeps the spin-up effect as a
  feedthrough D from u to the measured rate R.  Allowed only if every rotor
  mode is stable.
* **ψ — deletion.**  At hover nothing else depends on ψ (its column of A and
  C is zero), so deleting it is exact; its mode is the zero pole ψ̇ = R.
  Allowed only if the deleted states do not drive the kept ones and their
  poles are not in the right half plane.

A removal that would drop an unstable mode raises ``ReductionError``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from control import StateSpace

from quadpilot.model import state as S

ROTOR_STATES = (S.ETA1, S.ETA2, S.ETA3, S.ETA4)
DECOUPLING_TOLERANCE = 1e-9  # relative size of a coupling treated as structurally zero
RANK_TOLERANCE = 1e-9  # relative singular value treated as zero in rank tests
UNSTABLE_TOLERANCE = 1e-9  # a pole with real part above this is unstable


class ReductionError(ValueError):
    """A reduction that would remove an unstable mode or change the kept dynamics."""


@dataclasses.dataclass(frozen=True)
class ReducedModel:
    """A linear model together with the names of the states it keeps."""

    sys: StateSpace
    state_indices: tuple[int, ...]  # indices into the 16-state vector

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(S.STATE_NAMES[i] for i in self.state_indices)

    @property
    def state_units(self) -> tuple[str, ...]:
        return tuple(S.STATE_UNITS[i] for i in self.state_indices)


def _name(k: int) -> str:
    """A state's name; past the 16 physical ones, the flight controller's (by index)."""
    return S.STATE_NAMES[k] if k < S.N_STATES else f"fc{k - S.N_STATES}"


def _split(n: int, removed: tuple[int, ...]) -> tuple[list[int], list[int]]:
    rem = sorted(removed)
    return [k for k in range(n) if k not in rem], rem


def residualize(model: ReducedModel, removed: tuple[int, ...]) -> ReducedModel:
    """Remove fast stable states: momentum coordinates, then η̇ = 0 (module docstring)."""
    A, B, C, D = (np.asarray(m) for m in (model.sys.A, model.sys.B, model.sys.C, model.sys.D))
    local = tuple(model.state_indices.index(k) for k in removed)
    keep, rem = _split(A.shape[0], local)
    Ass, Asr = A[np.ix_(keep, keep)], A[np.ix_(keep, rem)]
    Ars, Arr = A[np.ix_(rem, keep)], A[np.ix_(rem, rem)]
    Bs, Br = B[keep], B[rem]
    Cs, Cr = C[:, keep], C[:, rem]
    poles = np.linalg.eigvals(Arr)
    if np.any(poles.real > -UNSTABLE_TOLERANCE):
        raise ReductionError(
            f"cannot residualize {[_name(k) for k in removed]}: "
            f"their poles {np.round(poles, 6)} are not all stable"
        )
    # z = x_s + T x_r with B_s + T B_r = 0 (least squares if B_r is not square).
    T = -Bs @ np.linalg.pinv(Br)
    if np.abs(Bs + T @ Br).max() > DECOUPLING_TOLERANCE * max(np.abs(Bs).max(), 1.0):
        T = np.zeros_like(T)
    Azz = Ass + T @ Ars
    Azr = Asr + T @ Arr - Azz @ T
    Arz = Ars
    Arr_z = Arr - Ars @ T
    Cz, Crz = Cs, Cr - Cs @ T
    Bz = Bs + T @ Br
    solve = np.linalg.solve
    Ar = Azz - Azr @ solve(Arr_z, Arz)
    Bred = Bz - Azr @ solve(Arr_z, Br)
    Cred = Cz - Crz @ solve(Arr_z, Arz)
    Dred = D - Crz @ solve(Arr_z, Br)
    kept = tuple(model.state_indices[k] for k in keep)
    return ReducedModel(StateSpace(Ar, Bred, Cred, Dred), kept)


def delete(model: ReducedModel, removed: tuple[int, ...]) -> ReducedModel:
    """Delete states that drive nothing else (exact), refusing unstable ones."""
    A, B, C, D = (np.asarray(m) for m in (model.sys.A, model.sys.B, model.sys.C, model.sys.D))
    local = tuple(model.state_indices.index(k) for k in removed)
    keep, rem = _split(A.shape[0], local)
    names = [_name(k) for k in removed]
    scale = max(np.abs(A).max(), 1.0)
    coupling = max(np.abs(A[np.ix_(keep, rem)]).max(), np.abs(C[:, rem]).max())
    if coupling > DECOUPLING_TOLERANCE * scale:
        raise ReductionError(
            f"cannot delete {names}: the kept states or outputs depend on them "
            f"(coupling {coupling:.3g})"
        )
    poles = np.linalg.eigvals(A[np.ix_(rem, rem)])
    if np.any(poles.real > UNSTABLE_TOLERANCE):
        raise ReductionError(f"cannot delete {names}: they carry unstable poles {poles}")
    kept = tuple(model.state_indices[k] for k in keep)
    return ReducedModel(StateSpace(A[np.ix_(keep, keep)], B[keep], C[:, keep], D), kept)


def full_model(sys: StateSpace) -> ReducedModel:
    """Every state of a linearization: the 16 physical ones, then any flight-controller
    states (``quadpilot.model.plant``)."""
    return ReducedModel(sys, tuple(range(np.asarray(sys.A).shape[0])))


def fc_states(model: ReducedModel) -> tuple[int, ...]:
    """The flight controller's states among a model's (indices past the 16)."""
    return tuple(k for k in model.state_indices if k >= S.N_STATES)


def reduce_paper(sys16: StateSpace, *, keep_heading: bool = False) -> ReducedModel:
    """16 → 11 states (rotors residualized, ψ deleted), or 12 with ``keep_heading``.

    A flight controller's own states (targets, filters, integrators) are
    residualized with the rotors: the design model keeps the 16 physical
    states' meaning, and the loop's DC behaviour.
    """
    full = full_model(sys16)
    model = residualize(full, ROTOR_STATES + fc_states(full))
    if keep_heading:
        return model
    return delete(model, (S.PSI,))


def rank(M: np.ndarray, tol: float = RANK_TOLERANCE) -> int:
    s = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(s > tol * s[0])) if s.size and s[0] > 0 else 0


def distinct_poles(A: np.ndarray) -> list[complex]:
    """Eigenvalues of A with repeats (to a relative 1e-7) listed once."""
    seen: list[complex] = []
    for lam in np.linalg.eigvals(A):
        if not any(abs(lam - s) < 1e-7 * max(1.0, abs(s)) for s in seen):
            seen.append(complex(lam))
    return seen


def _uncontrollable_dimension(A: np.ndarray, B: np.ndarray, tol: float) -> int:
    """Σ over distinct eigenvalues λ of n - rank [λI - A, B] (PBH rank deficiency).

    Unlike the Krylov matrix [B AB … A^(n-1)B], whose columns span 10^30 when
    rotor poles sit at -200 1/s beside zero poles, this stays well conditioned.
    """
    n = A.shape[0]
    return sum(n - rank(np.hstack([lam * np.eye(n) - A, B]), tol) for lam in distinct_poles(A))


def controllability_rank(A: np.ndarray, B: np.ndarray, tol: float = RANK_TOLERANCE) -> int:
    """Dimension of the controllable subspace, from the PBH test per eigenvalue."""
    return A.shape[0] - _uncontrollable_dimension(A, B, tol)


def observability_rank(A: np.ndarray, C: np.ndarray, tol: float = RANK_TOLERANCE) -> int:
    """Dimension of the observable subspace (the dual of ``controllability_rank``)."""
    return controllability_rank(A.T, C.T, tol)


@dataclasses.dataclass(frozen=True)
class ModeReport:
    pole: complex
    controllable: bool
    observable: bool


def pbh_modes(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, tol: float = RANK_TOLERANCE
) -> list[ModeReport]:
    """Popov-Belevitch-Hautus test per distinct eigenvalue λ: rank [λI - A, B] = n, etc."""
    n = A.shape[0]
    out = []
    for lam in distinct_poles(A):
        M = lam * np.eye(n) - A
        ctrb = rank(np.hstack([M, B]), tol) == n
        obsv = rank(np.vstack([M, C]), tol) == n
        out.append(ModeReport(lam, ctrb, obsv))
    return out
