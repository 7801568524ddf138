"""Who may command the vehicle: the controlling system, and the systems allowed by name.

The SITL's own rule (the real stacks take commands from anyone on the link;
ArduPilot only limits RC override and MANUAL_CONTROL to SYSID_MYGCS, and
MAVLink 2 signing is their only real guard): once a system has *claimed*
control, messages that change the vehicle are taken only from it and from
``allowed`` system ids (``--allow-sysid``); from anyone else they are
refused and counted (the server answers a refused command DENIED and drops
a refused setpoint or PARAM_SET without an answer).

* Claiming (the first system to send one becomes the controller): arm or
  disarm, a mode change (SET_MODE, DO_SET_MODE), land, take-off, reboot, a
  setpoint (SET_ATTITUDE_TARGET, SET_ACTUATOR_CONTROL_TARGET) or
  MANUAL_CONTROL — what a companion or pilot does to fly.  A ground station
  that only configures the vehicle first (parameters, origin, stream rates)
  does not claim it, so the companion that flies still can.
* Controlled (from the controller and the allowed only, once claimed): the
  claiming messages, every COMMAND_LONG/INT that is not read-only,
  PARAM_SET of a vehicle parameter, SET_GPS_GLOBAL_ORIGIN, SETUP_SIGNING and stream-rate
  requests (SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM): the SITL's rates are
  shared by every link, so another system's request would change the
  controller's streams (a real stack keeps rates per link).
* Open to every system: reading (PARAM_REQUEST_LIST/READ, REQUEST_MESSAGE,
  REQUEST_AUTOPILOT_CAPABILITIES), TIMESYNC, HEARTBEAT, and PARAM_SET of a
  simulation parameter (noise, wind, vision drop and latency: the world,
  not the vehicle; tests inject faults through them).

A controller silent for ``CONTROLLER_SILENT_S`` wall seconds loses control,
so a ground station can take over a vehicle whose companion died.  Without
signing a system id is only a claim: this stops a second ground station or a
careless script, and a spoofer only with signing (sitl/signing.py), where
only correctly signed messages get here.
"""

from __future__ import annotations

import time

from sitl.personality import SIM_PARAMS
from sitl.wire import mavlink as M

CONTROLLER_SILENT_S = 10.0  # as long as the transport keeps a silent client
_CLAIMING_COMMANDS = frozenset({
    M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_NAV_LAND,
    M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
})  # fmt: skip
_READ_ONLY_COMMANDS = frozenset({
    M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
})  # fmt: skip
_CLAIMING_MESSAGES = frozenset({
    "SET_MODE", "SET_ATTITUDE_TARGET", "SET_ACTUATOR_CONTROL_TARGET", "MANUAL_CONTROL",
})  # fmt: skip
_CONTROLLED_MESSAGES = frozenset({"SET_GPS_GLOBAL_ORIGIN", "REQUEST_DATA_STREAM",
                                  "SETUP_SIGNING"})  # fmt: skip
_SIM_PARAM_NAMES = frozenset(spec.name for spec in SIM_PARAMS)

OPEN, CONTROLLED, CLAIMING = "open", "controlled", "claiming"


def classify(kind: str, msg, param_name: str | None = None) -> str:
    """OPEN, CONTROLLED or CLAIMING for a decoded message (``param_name``: a PARAM_SET's)."""
    if kind in ("COMMAND_LONG", "COMMAND_INT"):
        if msg.command in _CLAIMING_COMMANDS:
            return CLAIMING
        return OPEN if msg.command in _READ_ONLY_COMMANDS else CONTROLLED
    if kind in _CLAIMING_MESSAGES:
        return CLAIMING
    if kind == "PARAM_SET":
        return OPEN if param_name in _SIM_PARAM_NAMES else CONTROLLED
    return CONTROLLED if kind in _CONTROLLED_MESSAGES else OPEN


class CommandAuthority:
    """The controlling system (the first to claim) and the always-allowed ones."""

    def __init__(self, allowed: tuple[int, ...] = (), clock=time.monotonic):
        self.allowed = frozenset(allowed)
        self.controller: int | None = None
        self._clock = clock
        self._controller_heard_s = 0.0

    def heard(self, system_id: int) -> None:
        """Any message from a system (keeps its control alive)."""
        if system_id == self.controller:
            self._controller_heard_s = self._clock()

    def permits(self, system_id: int, verdict: str) -> bool:
        """May ``system_id`` send a message classified ``verdict``?  A CLAIMING message
        from anyone while nobody is in control makes its sender the controller."""
        if verdict == OPEN or system_id in self.allowed or system_id == self.controller:
            return True
        if self.controller is not None and (
            self._clock() - self._controller_heard_s > CONTROLLER_SILENT_S
        ):
            self.controller = None  # silent too long: control is free again
        if self.controller is None:
            if verdict == CLAIMING:
                self.controller = system_id
                self._controller_heard_s = self._clock()
            return True
        return False
