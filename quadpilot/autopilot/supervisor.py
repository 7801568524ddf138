"""THE failsafe decision: which flight state follows from what the autopilot sees.

A pure function of one step's health figures and the current state, so every
transition is testable without a vehicle (``tests/test_autopilot.py``).  The
autopilot applies what it returns; the flight loop carries out the requests
that go with a state (land, stop sending).  States:

* STARTING — no estimate yet: waiting for the first vision position and velocity;
* TRACKING — the servo flies the trajectory;
* VISION_HOLD — vision silent for ``vision_timeout_s``: level at the learned hover
  thrust, braking the vehicle's own vertical speed (``level_hold``), for ``hold_s``,
  then LANDING;
* LANDING — the vehicle's own land mode was asked for; DONE once it disarms;
* ATTITUDE_LOST — no ATTITUDE for ``attitude_timeout_s`` of wall time: we stop
  sending, so the flight controller's own setpoint-loss failsafe acts.  If the
  stream comes back within ``resume_s`` (vehicle time) and a heartbeat sent
  since the loss began still shows the setpoint mode, we track again from a
  restarted estimate (a failsafe that took over ends the flight), later we
  land; DONE once the vehicle disarms, or when its heartbeat has been silent
  for ``heartbeat_timeout_s`` (it is lost);
* DONE — nothing more to do (landed, lost, disarmed or taken over by someone else).

Loss of control while flying — tilt beyond ``max_tilt_rad``, a body rate
beyond ``max_rate_rad_s``, a lift or tilt input (not yaw) saturated without a
break for ``max_saturated_s``, the estimate farther than ``max_track_error_m``
from the reference the servo follows without a break for ``max_off_track_s``
(a loop that diverges slowly, within every other limit) — lands; so does an
estimate outside the box.  A vehicle
that someone else disarms, or moves out of the setpoint mode, is theirs: we
stop (DONE) and do not fight them.
"""

from __future__ import annotations

import dataclasses
import enum
import math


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
    max_tilt_rad: float = math.radians(60.0)  # measured; the servo's own limit is far below
    # measured body rate, any axis: the default design peaks near 420 °/s under the
    # paper's noise with 100 ms of compensated vision latency and still tracks
    max_rate_rad_s: float = math.radians(600.0)
    max_saturated_s: float = 2.0  # a lift or tilt input at its limit every tick this long
    # the estimate's distance from the shaped reference: ten times the worst steady error
    # of the committed designs outside the lab, far above what a shaped step leaves
    max_track_error_m: float = 1.0
    max_off_track_s: float = 1.0  # ... beyond max_track_error_m every tick this long
    resume_s: float = 2.0  # an ATTITUDE stream back within this (vehicle time) resumes
    heartbeat_timeout_s: float = 5.0  # wall seconds without the vehicle's heartbeat: lost


DEFAULT_LIMITS = SupervisorLimits()
# For experiments on the control law itself (the paper's figures, unshaped steps),
# where the error is the result to show rather than a failure to end the flight on.
UNWATCHED_TRACK = dataclasses.replace(DEFAULT_LIMITS, max_off_track_s=math.inf)


@dataclasses.dataclass(frozen=True)
class Health:
    """What one step shows the supervisor."""

    t_s: float  # flight time of the step
    in_state_s: float  # how long the current state has lasted (flight time)
    vision_age_s: float  # flight time since the last vision position was fused
    offset_m: float  # the estimate's largest offset from the start on any axis (NaN: no estimate)
    attitude_age_s: float  # wall seconds since the last ATTITUDE (0 on a tick)
    armed: bool  # what the vehicle's latest heartbeat says
    tilt_rad: float = 0.0  # measured: the angle of body z from the vertical
    rate_rad_s: float = 0.0  # measured: the largest body rate magnitude on any axis
    saturated_s: float = 0.0  # how long a lift or tilt input has been at its limit every tick
    off_track_s: float = 0.0  # how long the estimate has been beyond max_track_error_m
    in_setpoint_mode: bool = True  # the heartbeat shows the mode that flies our setpoints
    heartbeat_age_s: float = 0.0  # wall seconds since the vehicle's last heartbeat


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
    if h.heartbeat_age_s > limits.heartbeat_timeout_s:
        return S.DONE, (f"no heartbeat for {h.heartbeat_age_s:.1f} s "
                        f"(> {limits.heartbeat_timeout_s:g} s): vehicle lost")  # fmt: skip
    if state == S.LANDING:
        return (S.DONE, "landed: vehicle disarmed") if not h.armed else None
    if state == S.ATTITUDE_LOST:
        return _attitude_lost(h, limits)
    if h.attitude_age_s > limits.attitude_timeout_s:
        return S.ATTITUDE_LOST, (f"no ATTITUDE for {h.attitude_age_s:.2f} s "
                                 f"(> {limits.attitude_timeout_s:g} s): setpoints stopped, "
                                 "the vehicle's failsafe acts")  # fmt: skip
    if not h.armed:
        return S.DONE, f"vehicle disarmed while {state} (not by us)"
    if not h.in_setpoint_mode:
        return S.DONE, (f"vehicle left the setpoint mode while {state}: its own failsafe "
                        "or its pilot flies it now")  # fmt: skip
    lost = _loss_of_control(h, limits)
    if lost:
        return S.LANDING, f"loss of control: {lost}: landing"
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


def _attitude_lost(h: Health, limits: SupervisorLimits) -> tuple[FlightState, str] | None:
    S = FlightState
    if not h.armed:
        return S.DONE, "vehicle disarmed by its own failsafe"
    if h.attitude_age_s > limits.attitude_timeout_s:
        return None
    if h.in_state_s <= limits.resume_s and not h.heartbeat_age_s < h.in_state_s:
        return None  # its mode is known only from a heartbeat sent since the loss began
    if not h.in_setpoint_mode:
        return S.DONE, "ATTITUDE back, but the vehicle's failsafe left the setpoint mode"
    if h.in_state_s <= limits.resume_s:
        return S.TRACKING, f"ATTITUDE back after {h.in_state_s:.2f} s: estimate restarted"
    return S.LANDING, (f"ATTITUDE back after {h.in_state_s:.2f} s "
                       f"(> {limits.resume_s:g} s): landing")  # fmt: skip


def _loss_of_control(h: Health, limits: SupervisorLimits) -> str | None:
    if not h.tilt_rad <= limits.max_tilt_rad:  # NaN too
        return f"tilt {math.degrees(h.tilt_rad):.0f}° > {math.degrees(limits.max_tilt_rad):g}°"
    if not h.rate_rad_s <= limits.max_rate_rad_s:
        return (f"body rate {math.degrees(h.rate_rad_s):.0f} °/s > "
                f"{math.degrees(limits.max_rate_rad_s):g} °/s")  # fmt: skip
    if h.saturated_s > limits.max_saturated_s:
        return f"inputs saturated for {h.saturated_s:.1f} s (> {limits.max_saturated_s:g} s)"
    if h.off_track_s > limits.max_off_track_s:
        return (f"off track by more than {limits.max_track_error_m:g} m for "
                f"{h.off_track_s:.1f} s (> {limits.max_off_track_s:g} s)")  # fmt: skip
    return None
