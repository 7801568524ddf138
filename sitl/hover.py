"""The hover thrust a stack's own controllers use, and how it learns it in flight.

The vehicle's own loops (hold, land, climb-rate thrust) feed forward
``Vehicle.hover_thrust``.  Where it comes from:

* ``param`` (generic): the hover parameter as set;
* ``learn`` (ArduPilot, AP_MotorsMulticopter::update_throttle_hover and
  Copter::update_throttle_hover): with MOT_HOVER_LEARN 1 or 2, while armed,
  airborne, climbing or sinking slower than 0.6 m/s and tilted less than 5°,
  MOT_THST_HOVER follows the motors' thrust through a first-order filter of
  time constant THST_HOVER_TC_S (10 s); with 2 the parameter keeps the learned
  value (ArduPilot saves it), with 1 it is used but the parameter does not
  change; 0 uses the parameter as set.  It starts at the SITL default 0.39.
* ``estimate`` (PX4's hover thrust estimator, MPC_USE_HTE 1): the same filter
  with HTE_TC_S, starting at MPC_THR_HOVER (0.5), which it never changes.

The filter runs on the thrust the vehicle actually commands (the companion's
setpoint in OFFBOARD/GUIDED, its own loops otherwise), so in steady level
flight it converges on the airframe's true hover thrust.
"""

from __future__ import annotations

import math

from quadpilot.model import state as S

THST_HOVER_TC_S = 10.0  # AP_MOTORS_THST_HOVER_TC
HTE_TC_S = 2.0  # PX4's estimator converges in seconds; a first-order stand-in
STEADY_CLIMB_M_S = 0.6  # Copter::update_throttle_hover: |vz| < 60 cm/s
LEVEL_RAD = math.radians(5.0)  # ... and roll, pitch within 5°


class HoverLearner:
    """Updates ``vehicle.hover_thrust`` (and ArduPilot's parameter) from the flown thrust."""

    def __init__(self, kind: str, param: str, learn_param: str | None = None):
        self.kind = kind  # param | learn | estimate
        self.param = param
        self.learn_param = learn_param

    def reset(self, vehicle, params) -> None:
        vehicle.hover_thrust = params[self.param]

    def update(self, vehicle, params, thrust: float, dt_s: float) -> None:
        if self.kind == "param" or (self.kind == "learn" and params[self.learn_param] == 0):
            vehicle.hover_thrust = params[self.param]
            return
        x = vehicle.x
        steady = (
            vehicle.armed
            and not vehicle.on_ground
            and abs(vehicle.velocity_ned()[2]) < STEADY_CLIMB_M_S
            and abs(x[S.PHI]) < LEVEL_RAD
            and abs(x[S.THETA]) < LEVEL_RAD
            and thrust > 0.0
        )
        if not steady:
            return
        tc_s = THST_HOVER_TC_S if self.kind == "learn" else HTE_TC_S
        hover = vehicle.hover_thrust + dt_s / (dt_s + tc_s) * (thrust - vehicle.hover_thrust)
        vehicle.hover_thrust = hover
        if self.kind == "learn" and params[self.learn_param] == 2:
            params.learn(self.param, hover)
            vehicle.hover_thrust = params[self.param]
