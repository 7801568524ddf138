"""Fly a trajectory on a MAVLink vehicle: the companion-computer job as one call.

``fly`` connects (a pymavlink connection string), waits for the vehicle's
heartbeat, runs the preflight checks (``quadpilot.preflight``) and refuses
to arm if one fails unless ``force``, then runs ``FlightLoop`` — start-up
the vehicle profile's way, the autopilot step at the gain file's rate — for
``duration_s`` of trajectory time (after the take-off, for a flight from the
ground), lands and waits for the disarm, also when the flight is interrupted
(Ctrl-C) or start-up fails after arming.  It returns a
``FlightResult``; what the user can fix is raised as a ``UserError``
subclass naming the URL, the check or the step.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping

from quadpilot.autopilot import Autopilot, SupervisorLimits
from quadpilot.autopilot.supervisor import DEFAULT_LIMITS
from quadpilot.errors import UserError
from quadpilot.gainfile import Gains
from quadpilot.link.connection import VehicleLink
from quadpilot.link.profiles import PROFILES, VehicleProfile
from quadpilot.link.signing import SigningKey
from quadpilot.loop import FlightLoop, FlightResult, LoopConfig
from quadpilot.outputs import output_dir
from quadpilot.preflight import Check, all_passed, run_preflight
from quadpilot.reference.base import Trajectory, depth_below_start_m
from quadpilot.reference.plan import Takeoff
from quadpilot.reference.shaping import ReferenceLimits
from quadpilot.reference.spec import parse_trajectory

GROUND_CLEARANCE_M = 0.3  # a flight from the ground keeps its trajectory this high at least


class PreflightFailed(UserError):
    """A preflight check failed and the flight was not forced: nothing was armed."""

    def __init__(self, checks: list[Check]):
        failed = ", ".join(c.name for c in checks if c.passed is False)
        super().__init__(f"preflight failed ({failed}): not arming; fix the vehicle or force it")
        self.checks = checks


def profile_named(vehicle: str | VehicleProfile) -> VehicleProfile:
    """A vehicle profile by name ("sitl", "ardupilot", "px4"), or the profile itself."""
    if isinstance(vehicle, VehicleProfile):
        return vehicle
    if vehicle not in PROFILES:
        raise UserError(f"vehicle {vehicle!r}: unknown (one of: {', '.join(PROFILES)})")
    return PROFILES[vehicle]


def _check_clearance(spec: str, trajectory: Trajectory, duration_s: float, takeoff: Takeoff):
    """A trajectory anchored at the take-off altitude must stay clear of the ground."""
    need_m = depth_below_start_m(trajectory, duration_s) + GROUND_CLEARANCE_M
    if takeoff.altitude_m < need_m:
        raise UserError(f"trajectory {spec!r} descends below its start within {duration_s:g} s: "
                        f"from the ground take off to {need_m:.2f} m at least (--takeoff-alt; "
                        f"{GROUND_CLEARANCE_M:g} m clearance)")  # fmt: skip


def fly(
    url: str,
    gains: Gains,
    trajectory: Trajectory | str,
    *,
    duration_s: float,
    vehicle: str | VehicleProfile = "sitl",
    log_dir: str | None = None,
    limits: SupervisorLimits = DEFAULT_LIMITS,
    config: LoopConfig | None = None,
    initial_offset: Mapping[str, float] | None = None,
    takeoff: Takeoff | None = None,
    reference_limits: ReferenceLimits | None = None,
    fusion_delay_s: float = 0.0,
    vehicle_id: tuple[int, int] = (1, 1),
    vision_id: tuple[int, int] | None = None,
    preflight_window_s: float | None = None,
    on_preflight: Callable[[list[Check]], None] | None = None,
    force: bool = False,
    busy_poll: bool = False,
    on_tick: Callable[[FlightLoop], None] | None = None,
    signing_key: SigningKey | None = None,
    estimator: str = "full",
) -> FlightResult:
    """Connect, preflight, fly ``trajectory`` for ``duration_s`` of its time, land.

    ``takeoff`` None: the vehicle is already in the air (e.g. a SITL started
    at hover) and its land mode lands it; else it takes off as ``takeoff``
    says and lands by our descent.  ``reference_limits`` and
    ``fusion_delay_s`` are the autopilot's (``Autopilot``).
    ``preflight_window_s`` None skips the preflight (the demo's own SITL);
    ``on_preflight`` receives the checks (e.g. to print their table).  With
    ``log_dir``, DIR/flight.tlog holds every MAVLink packet and DIR/flight.csv
    one row per tick.  With ``signing_key`` the link is MAVLink 2 signed.
    ``estimator``: the ``Autopilot``'s ("full" or "steady").
    """
    profile = profile_named(vehicle)
    config = config or LoopConfig()
    if isinstance(trajectory, str):
        parsed = parse_trajectory(trajectory, start_ned_m=(0.0, 0.0, 0.0))  # a bad spec fails here
        if takeoff is not None:
            _check_clearance(trajectory, parsed, duration_s, takeoff)
    tlog = csv_path = None
    if log_dir:
        output_dir(log_dir, "log directory")
        tlog, csv_path = os.path.join(log_dir, "flight.tlog"), os.path.join(log_dir, "flight.csv")
    # Built (and its kernels compiled) before the vehicle is contacted: nothing slow
    # may come between our commands and their acknowledgements.
    autopilot = Autopilot(gains, trajectory, limits=limits, initial_offset=initial_offset,
                          takeoff=takeoff, reference_limits=reference_limits,
                          fusion_delay_s=fusion_delay_s, estimator=estimator)  # fmt: skip
    link = VehicleLink(url, profile, vehicle_id=vehicle_id, vision_id=vision_id, tlog_path=tlog,
                       busy_poll=busy_poll, signing_key=signing_key)  # fmt: skip
    loop = None
    try:
        link.open()
        if preflight_window_s is not None:
            checks = run_preflight(link, gains, vehicle=profile.name, limits=limits,
                                   startup=config.startup, window_s=preflight_window_s)  # fmt: skip
            if on_preflight is not None:
                on_preflight(checks)
            if not all_passed(checks) and not force:
                raise PreflightFailed(checks)
        name = trajectory if isinstance(trajectory, str) else trajectory.kind
        loop = FlightLoop(link, autopilot, config, csv_path=csv_path, on_tick=on_tick,
                          trajectory_name=name)  # fmt: skip
        try:
            loop.start()
            loop.run_trajectory(duration_s)
        finally:  # also on Ctrl-C or a start-up error after arming: land and disarm
            loop.finish()
        return loop.result()
    finally:
        if loop is not None:
            loop.close()
        link.close()
