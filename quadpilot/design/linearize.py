"""Numerical linearization at a trim, like Matlab's ``linmod``.

Central differences of ``Plant.xdot`` through the chosen interface give
(A, B); the outputs are the paper's measured states y = [X Y Z, u v w, P Q R]
(or any tuple of state indices), so C selects states and D = 0.  Each
perturbation is relative to the size of the variable it perturbs.
"""

from __future__ import annotations

import numpy as np
from control import StateSpace

from quadpilot.model import state as S
from quadpilot.model.plant import Interface, Plant
from quadpilot.model.trim import Trim

DEFAULT_STEP = 1e-6  # relative central-difference step


def jacobians(
    plant: Plant,
    interface: Interface,
    x0: np.ndarray,
    u0: np.ndarray,
    *,
    step: float = DEFAULT_STEP,
) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) = (∂f/∂x, ∂f/∂u) at (x0, u0) by central differences."""
    x0 = np.asarray(x0, float)
    u0 = np.asarray(u0, float)

    def column(vec: np.ndarray, k: int, f_of) -> np.ndarray:
        h = step * max(1.0, abs(vec[k]))
        plus, minus = vec.copy(), vec.copy()
        plus[k] += h
        minus[k] -= h
        return (f_of(plus) - f_of(minus)) / (2.0 * h)

    A = np.column_stack(
        [column(x0, k, lambda x: plant.xdot(interface, x, u0)) for k in range(x0.size)]
    )
    B = np.column_stack(
        [column(u0, k, lambda u: plant.xdot(interface, x0, u)) for k in range(u0.size)]
    )
    return A, B


def output_matrix(output_states: tuple[int, ...], n_states: int = S.N_STATES) -> np.ndarray:
    """C that selects the given states."""
    C = np.zeros((len(output_states), n_states))
    for row, k in enumerate(output_states):
        C[row, k] = 1.0
    return C


def linearize(
    plant: Plant,
    trim: Trim,
    *,
    output_states: tuple[int, ...] = S.OUTPUT_STATES,
    step: float = DEFAULT_STEP,
) -> StateSpace:
    """The linear model at a trim, through the trim's interface: 16 states, and the
    flight controller's after them on the attitude interface."""
    x0 = plant.with_fc_state(trim.x, trim.interface, trim.u)
    A, B = jacobians(plant, trim.interface, x0, trim.u, step=step)
    C = output_matrix(output_states, x0.size)
    return StateSpace(A, B, C, np.zeros((C.shape[0], B.shape[1])))
