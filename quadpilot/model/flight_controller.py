"""The flight controller of one simulated flight: its loop's states and its latency.

``Plant`` is a value; a flight needs what lives between its calls — the FC
loop's own states (targets, filters, integrators) and the setpoints still on
their way through the controller (``FcLoop.delay_s``).  ``FlightController``
holds them and advances the 16 physical states with them, so a simulation
keeps the state vector it always had.  A setpoint sent at t is flown from
t + delay on (the one before it until then); a new attitude flight — the
first setpoint, or one after direct-interface control — relaxes the loop
onto the vehicle first, as the stacks do on arming.
"""

from __future__ import annotations

import collections

import numpy as np

from quadpilot.model.plant import DEFAULT_PHYSICS_DT_S, Interface, Plant, whole_steps
from quadpilot.model.state import N_STATES


class FlightController:
    """Mutable runtime state of the plant's FC loop during one simulation."""

    def __init__(self, plant: Plant):
        self.plant = plant
        self.state = np.zeros(plant.n_fc_states)
        self.setpoint: np.ndarray | None = None  # the one being flown
        self._pending: collections.deque[tuple[int, np.ndarray]] = collections.deque()
        self._step = 0  # physics steps flown through the FC since the reset
        self._engaged = False

    def reset(self) -> None:
        """Forget the loop's states and the setpoints in flight (motors stopped, landed)."""
        self._engaged = False
        self._pending.clear()
        self.setpoint = None

    def full_state(self, x16: np.ndarray) -> np.ndarray:
        return np.concatenate([np.asarray(x16, float), self.state])

    def advance(
        self,
        x16: np.ndarray,
        interface: Interface,
        u: np.ndarray,
        duration_s: float,
        dt_s: float = DEFAULT_PHYSICS_DT_S,
        disturbance: np.ndarray | None = None,
    ) -> np.ndarray:
        """The 16 states after ``duration_s`` with the design input u sent now."""
        if interface == "direct":
            self.reset()
            return self.plant.advance("direct", x16, u, duration_s, dt_s, disturbance)
        sp = self.plant.setpoint(interface, x16, u)
        return self.advance_setpoint(x16, sp, duration_s, dt_s, disturbance)

    def advance_setpoint(
        self,
        x16: np.ndarray,
        setpoint: np.ndarray,
        duration_s: float,
        dt_s: float = DEFAULT_PHYSICS_DT_S,
        disturbance: np.ndarray | None = None,
    ) -> np.ndarray:
        """The 16 states after ``duration_s`` with the FC setpoint (``fc_kernel.SP_*``)
        received now."""
        n_steps = whole_steps(duration_s, dt_s)
        setpoint = np.array(setpoint, float)
        if not self._engaged:
            self.state = self.plant.fc_reset(x16, setpoint)
            self.setpoint = setpoint
            self._step = 0
            self._engaged = True
        self._pending.append((self._step + round(self.plant.fc_loop.delay_s / dt_s), setpoint))
        x = self.full_state(x16)
        while n_steps:
            while self._pending and self._pending[0][0] <= self._step:
                self.setpoint = self._pending.popleft()[1]
            chunk = n_steps
            if self._pending:
                chunk = min(chunk, self._pending[0][0] - self._step)
            x = self.plant.advance_setpoint(x, self.setpoint, chunk * dt_s, dt_s, disturbance)
            self._step += chunk
            n_steps -= chunk
        self.state = x[N_STATES:]
        return x[:N_STATES]

    def xdot(self, x16: np.ndarray, disturbance: np.ndarray | None = None) -> np.ndarray:
        """The 16 physical states' derivative with the setpoint being flown."""
        return self.plant.xdot_setpoint(self.full_state(x16), self.setpoint, disturbance)[:N_STATES]
