"""Bringing a vehicle from "connected" to "flying our setpoints", the profile's way.

``start_vehicle`` runs the procedure a vehicle profile (``link.profiles``)
prescribes, in this order: the flight controller's ATTITUDE stream at the
loop rate (it ticks the loop), its own velocity estimate (LOCAL_POSITION_NED,
which the vision-loss level hold brakes on: ``autopilot.level_hold``) and off
the streams the loop does not use — never VISION_* or ODOMETRY: the flight
controller does not produce them, the vision system streams them itself —,
the thrust factor from the vehicle's
hover parameter and, for a stack that flies the quaternion's yaw, its yaw
angle gain, ArduPilot's EKF origin and the wait for LOCAL_POSITION_NED, then
arming and the setpoint mode in the profile's order, with PX4's pre-stream
of level hover setpoints before OFFBOARD.  Last it sends one level hover
setpoint: a vehicle whose clock waits for our first setpoint (SITL lockstep)
starts it, and its next ATTITUDE is tick 0.  It returns the
``SetpointAdapter`` the flight's setpoints go through.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time

from quadpilot.autopilot.level_hold import VEHICLE_VELOCITY_HZ
from quadpilot.errors import UserError
from quadpilot.gainfile import Gains
from quadpilot.link.adapter import SetpointAdapter
from quadpilot.link.connection import CommandRefused, VehicleLink
from quadpilot.link.profiles import thrust_scale
from quadpilot.link.setpoints import encode

log = logging.getLogger("quadpilot.link.startup")
YAW_GAIN_TIMEOUT_S = 1.0  # a vehicle without the parameter does not answer
MODE_ATTEMPTS = 3  # the setpoint mode asked for at most this often
PRESTREAM_RATE_FRACTION = 0.9  # of the loop rate's ticks a pre-stream must answer
# The least vision rate the flight is planned for unless configured: ArduPilot asks
# about 30 Hz of external navigation (4 Hz at least); the filter predicts between samples.
VISION_MIN_HZ = 25.0


class StartupError(UserError):
    """The vehicle did not get through start-up; the message names the step."""


@dataclasses.dataclass(frozen=True)
class StartupConfig:
    """Start-up choices; each default lives here."""

    velocity_source: str = "ODOMETRY"
    vision_rate_hz: float | None = None  # what the vision system streams (None: VISION_MIN_HZ)
    position_timeout_s: float = 30.0  # wall seconds for the vehicle's position estimate
    prestream_timeout_s: float = 5.0  # wall seconds the pre-stream may take beyond its length
    # The controller's yaw angle gain where the vehicle has no parameter for it
    # (the SITL: the airframe's emulated attitude loop, ``model.inputs.fc_yaw_gain``).
    yaw_gain_1_s: float | None = None


def needed_streams(dt_s: float, config: StartupConfig) -> dict[str, float]:
    """Message name -> rate (Hz) the loop needs: ATTITUDE from the flight controller ticks
    it; vision and velocity from the vision system feed the filter."""
    loop_hz = 1.0 / dt_s
    vision_hz = config.vision_rate_hz or min(VISION_MIN_HZ, loop_hz)
    return {"ATTITUDE": loop_hz, "VISION_POSITION_ESTIMATE": vision_hz,
            config.velocity_source: vision_hz}  # fmt: skip


def attitude_request_hz(profile, dt_s: float) -> float:
    """The ATTITUDE rate to ask for: the loop's, or the profile's faster one where the
    stack's stream is coarser than asked (the loop still ticks once per period)."""
    return max(1.0 / dt_s, profile.attitude_rate_hz)


def start_vehicle(link: VehicleLink, gains: Gains, config: StartupConfig) -> SetpointAdapter:
    """The profile's start-up procedure on an open link; the flight's setpoint adapter."""
    profile = link.profile
    adapter = SetpointAdapter(profile, gains.interface, gains.input_row)
    for name in profile.unused_streams:
        link.set_message_rate(name, 0.0, optional=True)
    link.set_message_rate("ATTITUDE", attitude_request_hz(profile, gains.dt_s))
    link.set_message_rate("LOCAL_POSITION_NED", VEHICLE_VELOCITY_HZ, optional=True)
    adapter.thrust_scale = _thrust_scale(link, gains)
    if profile.yaw_from_quaternion and gains.interface != "direct":
        gain = link.read_param(profile.yaw_gain_param, YAW_GAIN_TIMEOUT_S)
        adapter.yaw_gain_1_s = gain or config.yaw_gain_1_s
        if not adapter.yaw_gain_1_s:
            raise StartupError(f"{profile.name}: no {profile.yaw_gain_param} from the vehicle "
                               "and no yaw gain configured")  # fmt: skip
    if profile.needs_origin:
        link.set_origin()
        link.wait_for("LOCAL_POSITION_NED", config.position_timeout_s, request=True)
    if profile.arm_before_mode:
        link.arm()
    _enter_setpoint_mode(link, gains, adapter, config)
    if not profile.arm_before_mode:
        link.arm()
    link.send(encode(adapter.setpoint(gains.trim_u, 0.0), link.target(), 0))
    return adapter


def _enter_setpoint_mode(link, gains, adapter, config: StartupConfig) -> None:
    """The setpoint mode, after the pre-stream a stack demands (PX4); a refusal is
    retried after more of the pre-stream, and the last one names the stack's reason."""
    profile = link.profile
    for attempt in range(1, MODE_ATTEMPTS + 1):
        if profile.prestream_s > 0:
            _prestream(link, gains, adapter, profile.prestream_s, config.prestream_timeout_s)
        texts_before = len(link.statustexts)
        try:
            link.enter_setpoint_mode()
            return
        except CommandRefused as exc:
            said = "; ".join(link.statustexts[texts_before:]) or "no STATUSTEXT"
            if attempt == MODE_ATTEMPTS:
                raise StartupError(f"{exc} {attempt} times (the vehicle said: {said})") from None
            log.warning("%s (the vehicle said: %s): trying again", exc, said)


def _thrust_scale(link: VehicleLink, gains: Gains) -> float:
    """Our hover thrust -> the vehicle's, from its hover parameter (see link.profiles)."""
    param = link.profile.hover_param
    if param is None or gains.interface == "direct":
        return 1.0
    hover = link.read_param(param)
    if hover is None or not 0.0 < hover < 1.0:
        raise StartupError(f"vehicle hover thrust {param} = {hover}: need a value in (0, 1)")
    return thrust_scale(hover, float(gains.trim_u[gains.input_row["thrust"]]))


def _prestream(link, gains, adapter, duration_s: float, extra_s: float) -> None:
    """Answer each fresh ATTITUDE with a level hover setpoint for ``duration_s`` of
    vehicle time and at least that many ticks at the loop rate.

    Fresh: read after the pre-stream began and stamped later than any ATTITUDE
    read before, so what queued in the socket meanwhile cannot pass for the
    stream PX4 wants.  One setpoint first starts a vehicle whose clock waits
    for it (SITL lockstep); the ATTITUDE that ends the pre-stream stays
    unanswered, so such a vehicle waits while the mode is asked for.
    """
    began = time.monotonic()
    deadline = began + duration_s + extra_s
    ticks_needed = math.ceil(duration_s / gains.dt_s * PRESTREAM_RATE_FRACTION)
    first_s, last_s, answered = None, -math.inf, 0
    link.send(encode(adapter.setpoint(gains.trim_u, 0.0), link.target(), 0))
    while time.monotonic() < deadline:
        for msg in link.poll(gains.dt_s * 5):
            if msg.get_type() != "ATTITUDE":
                continue
            t_s = msg.time_boot_ms * 1e-3
            stale = link.received_s(msg) < began or t_s <= last_s
            last_s = max(last_s, t_s)
            if stale:
                continue
            first_s = t_s if first_s is None else first_s
            if t_s - first_s >= duration_s and answered >= ticks_needed:
                return
            sp = adapter.setpoint(gains.trim_u, msg.yaw)
            link.send(encode(sp, link.target(), int(t_s * 1e6)))
            answered += 1
        link.keepalive()
    raise StartupError(f"pre-stream: {duration_s:g} s of fresh ATTITUDE at the loop rate "
                       f"({answered} of {ticks_needed} answered) did not come within "
                       f"{duration_s + extra_s:g} wall s")  # fmt: skip
