"""The I/O-free control step (``Autopilot``) and its failsafe decision (``supervisor``)."""

from quadpilot.autopilot.autopilot import Autopilot, Decision, Request, VehicleReport
from quadpilot.autopilot.supervisor import FlightState, SupervisorLimits, Transition

__all__ = [
    "Autopilot",
    "Decision",
    "FlightState",
    "Request",
    "SupervisorLimits",
    "Transition",
    "VehicleReport",
]
