"""A simulated battery, so SYS_STATUS and BATTERY_STATUS carry numbers that mean something.

A 4S LiPo of CAPACITY_MAH drained by a current that grows with the thrust
(IDLE_A disarmed, plus FULL_THRUST_A times the normalized thrust armed); the
open-circuit voltage falls linearly from full to empty charge and sags by
INTERNAL_OHM under load.  A model chosen to be plausible, not any stack's
estimator; the stacks only report what their power monitor measures.
"""

from __future__ import annotations

CELLS = 4
CAPACITY_MAH = 5000.0
CELL_FULL_V, CELL_EMPTY_V = 4.2, 3.5
IDLE_A = 0.5
FULL_THRUST_A = 40.0
INTERNAL_OHM = 0.02


class Battery:
    """State of charge and the electrical readings (mutable runtime state)."""

    def __init__(self):
        self.consumed_mah = 0.0
        self.current_a = IDLE_A

    def update(self, dt_s: float, armed: bool, thrust: float) -> None:
        self.current_a = IDLE_A + (FULL_THRUST_A * max(thrust, 0.0) if armed else 0.0)
        self.consumed_mah += self.current_a * dt_s / 3.6

    @property
    def remaining(self) -> float:
        """Charge left, 0..1."""
        return max(0.0, 1.0 - self.consumed_mah / CAPACITY_MAH)

    @property
    def voltage_v(self) -> float:
        open_circuit = CELLS * (CELL_EMPTY_V + (CELL_FULL_V - CELL_EMPTY_V) * self.remaining)
        return open_circuit - INTERNAL_OHM * self.current_a
