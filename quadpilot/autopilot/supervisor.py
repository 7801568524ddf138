"""THE failsafe decision: which flight state follows from what the autopilot sees.

A pure function of one step's health figures and the current state, so every
transition is testable without a vehicle (``tests/test_autopilot.py``).  The
autopilot applies what it returns; the flight loop carries out the requests
that go with a state (land, stop sending).  States:

* STARTING — no estimate yet: waiting for the first vision position and velocity;
* TRACKING — the servo flies the trajectory;
* VISION_HOLD — vision silent for ``vision_timeout_s``: level at hover for
  ``hold_s``, then LANDING;
* LANDING — the vehicle's own land mode was asked for; DONE once it disarms;
* ATTITUDE_LOST — no ATTITUDE for ``attitude_timeout_s`` of wall time: we stop
  sending, so the flight controller's own setpoint-loss failsafe acts; DONE
  once it disarms;
* DONE — nothing more to do (landed, or disarmed by someone else).
"""

from __future__ import annotations

import dataclasses
import enum


class FlightState(enum.StrEnum):
    STARTING = "starting"
    TRACKING = "tracking"
    VISION_HOLD = "vision_hold"
    LANDING = "landing"
    ATTITUDE_LOST = "attitude_lost"
    DONE = "done"


FLYING = frozenset({FlightState.TRACKING, FlightState.VISION_HOLD})


@dataclasses.dataclass(frozen=True)
class SupervisorLimits:
    """Failsafe limits; each default lives here."""

    vision_timeout_s: float = 0.5
    hold_s: float = 1.0
    attitude_timeout_s: float = 0.5  # wall seconds
    box_half_m: float = 20.0  # the estimate's farthest offset from the start, any axis


DEFAULT_LIMITS = SupervisorLimits()


@dataclasses.dataclass(frozen=True)
class Health:
    """What one step shows the supervisor."""

    t_s: float  # flight time of the step
    in_state_s: float  # how long the current state has lasted (flight time)
    vision_age_s: float  # flight time since the last vision position was fused
    offset_m: float  # the estimate's largest offset from the start on any axis (NaN: no estimate)
    attitude_age_s: float  # wall seconds since the last ATTITUDE (0 on a tick)
    armed: bool  # what the vehicle's latest heartbeat says


@dataclasses.dataclass(frozen=True)
class Transition:
    t_s: float
    old: FlightState
    new: FlightState
    reason: str


def supervise(
    state: FlightState, health: Health, limits: SupervisorLimits
) -> tuple[FlightState, str] | None:
    """The next state and why, or None to stay.  STARTING is left by the autopilot
    itself, when its estimate starts."""
    S, h = FlightState, health
    if state in (S.STARTING, S.DONE):
        return None
    if state == S.LANDING:
        return (S.DONE, "landed: vehicle disarmed") if not h.armed else None
    if state == S.ATTITUDE_LOST:
        return (S.DONE, "vehicle disarmed by its own failsafe") if not h.armed else None
    if h.attitude_age_s > limits.attitude_timeout_s:
        return S.ATTITUDE_LOST, (f"no ATTITUDE for {h.attitude_age_s:.2f} s "
                                 f"(> {limits.attitude_timeout_s:g} s): setpoints stopped, "
                                 "the vehicle's failsafe acts")  # fmt: skip
    if not h.armed:
        return S.DONE, f"vehicle disarmed while {state} (not by us)"
    if state == S.TRACKING:
        if not h.offset_m <= limits.box_half_m:  # a NaN estimate lands too
            return S.LANDING, (f"estimate {h.offset_m:.2f} m from the start, outside the "
                               f"±{limits.box_half_m:g} m box: landing")  # fmt: skip
        if h.vision_age_s > limits.vision_timeout_s:
            return S.VISION_HOLD, (f"no vision for {h.vision_age_s:.2f} s "
                                   f"(> {limits.vision_timeout_s:g} s): level hold at hover "
                                   "thrust")  # fmt: skip
    elif h.in_state_s >= limits.hold_s:  # VISION_HOLD
        return S.LANDING, f"level hold {limits.hold_s:g} s without vision: landing"
    return None
