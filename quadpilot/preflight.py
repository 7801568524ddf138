"""Preflight: is this vehicle set up to fly our gain file?  Checks on the ground, not in the air.

Each check is one row of pass / fail / skip with, for a failure, the fix —
the parameter and the value to set.  In order:

* identity — the HEARTBEAT autopilot picks the profile; a different
  ``--vehicle`` is a failure; the gain file's interface must be one it takes;
* thrust — ArduPilot reads thrust as a climb rate unless GUID_OPTIONS bit 3;
* timeout — the vehicle's setpoint-loss timeout must be at least our own
  attitude timeout (its failsafe must not fire while we still ride out a
  hiccup) and ``TICKS_INSIDE`` loop ticks (our normal gap is one tick), and at
  most ``TIMEOUT_MAX_S`` (a silent companion must be caught soon);
* hover — the hover-thrust parameter exists, lies in ``HOVER_RANGE`` and within
  ``HOVER_RATIO`` of the model's (our thrust is scaled onto it, link.profiles);
* vision settings — ArduPilot VISO_TYPE / EK3_SRC1_*, PX4 EKF2_EV_CTRL bits;
* position — ArduPilot: origin sent, LOCAL_POSITION_NED arrives;
* streams — over ``window_s`` of the vehicle's clock: each stream the loop
  needs at ``RATE_FRACTION`` of its rate, timestamps increasing and recent
  (``link.measurements`` rules), vision angles within ``AGREE_DEG`` of
  ATTITUDE (median).  A window of 0 skips them (a lockstep SITL's clock only
  runs on setpoints, which a disarmed vehicle in the air cannot take).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from quadpilot.autopilot.supervisor import DEFAULT_LIMITS, SupervisorLimits
from quadpilot.link.connection import LinkError, VehicleLink
from quadpilot.link.measurements import MeasurementDecoder, Rejected
from quadpilot.link.profiles import VehicleProfile, profile_for_autopilot
from quadpilot.link.startup import StartupConfig, attitude_request_hz, needed_streams
from quadpilot.model.frames import wrap_pi

DEFAULT_WINDOW_S = 2.0  # seconds of the vehicle's clock to sample the streams
TICKS_INSIDE = 10
TIMEOUT_MAX_S = 5.0
HOVER_RANGE = (0.1, 0.8)
HOVER_RATIO = (0.95, 1.05)  # an 8 % hover error was a 3 cm height bias on real ArduPilot
RATE_FRACTION = 0.8
AGREE_DEG = 3.0
GUID_OPTION_THRUST = 8
EV_CTRL_POSITION = 1 | 2  # EKF2_EV_CTRL bits 0 (horizontal) and 1 (vertical position)
_EXTNAV, _BARO, _NONE = 6, 1, 0
# ArduPilot vision settings: parameter -> (allowed values, value to set).
ARDUPILOT_VISION = {
    "VISO_TYPE": ((1, 2, 3), 1),
    "EK3_SRC1_POSXY": ((_EXTNAV,), _EXTNAV),
    "EK3_SRC1_POSZ": ((_BARO, _EXTNAV), _BARO),
    "EK3_SRC1_VELXY": ((_NONE, _EXTNAV), _NONE),
    "EK3_SRC1_VELZ": ((_NONE, _EXTNAV), _NONE),
    "GPS1_TYPE": ((0,), 0),  # no GPS indoors: the EKF takes its position from vision
}
# ArduPilot reads these at boot only: a new value acts after a reboot.
ARDUPILOT_REBOOT_ONLY = ("VISO_TYPE", "GPS1_TYPE")


@dataclasses.dataclass(frozen=True)
class PreflightTimeouts:
    """How long, in wall seconds, the checks wait for what the vehicle should send."""

    position_s: float = 3.0  # LOCAL_POSITION_NED after the origin
    stream_extra_s: float = 3.0  # beyond the sampling window


@dataclasses.dataclass(frozen=True)
class Check:
    name: str
    passed: bool | None  # None: skipped
    detail: str
    fix: str = ""

    @property
    def status(self) -> str:
        return {True: "PASS", False: "FAIL", None: "SKIP"}[self.passed]


def all_passed(checks: list[Check]) -> bool:
    return all(c.passed is not False for c in checks)


def format_table(checks: list[Check]) -> str:
    width = max(len(c.name) for c in checks)
    lines = []
    for c in checks:
        line = f"{c.status}  {c.name:<{width}}  {c.detail}"
        lines.append(line + (f"  -> fix: {c.fix}" if c.fix else ""))
    return "\n".join(lines)


def run_preflight(
    link: VehicleLink,
    gains,
    *,
    vehicle=None,
    limits: SupervisorLimits = DEFAULT_LIMITS,
    startup: StartupConfig | None = None,
    window_s: float = DEFAULT_WINDOW_S,
    timeouts: PreflightTimeouts | None = None,
) -> list[Check]:
    """Every check against an open link (its profile is not trusted: the heartbeat decides)."""
    startup = startup or StartupConfig()
    timeouts = timeouts or PreflightTimeouts()
    profile = profile_for_autopilot(link.autopilot)
    checks = [_identity(link.autopilot, profile, vehicle, gains.interface)]
    if not checks[0].passed:  # the other checks would test the wrong rules
        return checks
    params = _Params(link)
    if profile.name == "ardupilot":
        checks.append(_thrust_semantics(params))
    checks.append(_timeout(profile, params, limits, gains.dt_s))
    if profile.hover_param is not None:
        checks.append(_hover(profile, params, float(gains.trim_u[gains.input_row["thrust"]])))
    checks += _vision_settings(profile, params)
    if profile.needs_origin:
        checks.append(_position(link, timeouts.position_s))
    checks += _streams(link, gains.dt_s, startup, window_s, timeouts.stream_extra_s)
    return checks


class _Params:
    """Parameter reads, each once."""

    def __init__(self, link: VehicleLink):
        self.link, self._values = link, {}

    def __getitem__(self, name: str) -> float | None:
        if name not in self._values:
            self._values[name] = self.link.read_param(name)
        return self._values[name]


def _identity(autopilot, profile, vehicle, interface) -> Check:
    if profile is None:
        return Check("autopilot", False, f"HEARTBEAT autopilot {autopilot}: no profile for it",
                     "connect to an ArduPilot, PX4 or quadpilot SITL vehicle")  # fmt: skip
    if vehicle is not None and vehicle != profile.name:
        return Check("autopilot", False, f"vehicle is {profile.name} (autopilot {autopilot}), "
                     f"--vehicle {vehicle}", f"--vehicle {profile.name}")  # fmt: skip
    if not profile.supports(interface):
        return Check("autopilot", False, f"{profile.name} does not take {interface} setpoints",
                     f"a gain file for {' or '.join(profile.interfaces)}")  # fmt: skip
    return Check("autopilot", True, f"{profile.name} (autopilot {autopilot}), {interface}")


def _missing(name: str) -> Check:
    return Check(name, False, "parameter not answered", f"check the firmware has {name}")


def _thrust_semantics(params: _Params) -> Check:
    value = params["GUID_OPTIONS"]
    if value is None:
        return _missing("GUID_OPTIONS")
    if int(value) & GUID_OPTION_THRUST:
        return Check("GUID_OPTIONS", True, f"{int(value)}: bit 3 set, thrust is thrust")
    return Check("GUID_OPTIONS", False, f"{int(value)}: bit 3 clear, thrust read as climb rate",
                 f"set GUID_OPTIONS {int(value) | GUID_OPTION_THRUST}")  # fmt: skip


def _timeout(
    profile: VehicleProfile, params: _Params, limits: SupervisorLimits, dt_s: float
) -> Check:
    name = profile.timeout_param
    value = params[name]
    if value is None:
        return _missing(name)
    low = max(limits.attitude_timeout_s, TICKS_INSIDE * dt_s)
    detail = f"{value:g} s; ours {limits.attitude_timeout_s:g} s, need {low:g}..{TIMEOUT_MAX_S:g}"
    if low <= value <= TIMEOUT_MAX_S:
        return Check(name, True, detail)
    return Check(name, False, detail, f"set {name} {max(profile.timeout_default_s, low):g}")


def _hover(profile: VehicleProfile, params: _Params, model_hover: float) -> Check:
    name = profile.hover_param
    value = params[name]
    if value is None:
        return _missing(name)
    ratio = value / model_hover
    detail = f"{value:.3f}; model {model_hover:.3f} (x{ratio:.2f})"
    lo, hi = HOVER_RANGE
    if lo <= value <= hi and HOVER_RATIO[0] <= ratio <= HOVER_RATIO[1]:
        return Check(name, True, detail)
    band = f"{HOVER_RATIO[0]:g}..{HOVER_RATIO[1]:g}"
    return Check(name, False, detail, f"set {name} to the measured hover thrust "
                 f"({model_hover:.3f} is the model's; within {band} of it), or fix the "
                 "airframe file")  # fmt: skip


def _vision_settings(profile: VehicleProfile, params: _Params) -> list[Check]:
    if profile.name == "ardupilot":
        out = []
        for name, (allowed, fix) in ARDUPILOT_VISION.items():
            value = params[name]
            if value is None:
                out.append(_missing(name))
            elif int(value) in allowed:
                boot = " (read at boot: reboot if you just set it)" if (
                    name in ARDUPILOT_REBOOT_ONLY) else ""  # fmt: skip
                out.append(Check(name, True, f"{int(value)}{boot}"))
            else:
                want = " or ".join(str(v) for v in allowed)
                out.append(Check(name, False, f"{int(value)}, need {want}", f"set {name} {fix}"))
        return out
    if profile.name == "px4":
        value = params["EKF2_EV_CTRL"]
        if value is None:
            return [_missing("EKF2_EV_CTRL")]
        bits = int(value)
        if bits & EV_CTRL_POSITION == EV_CTRL_POSITION:
            return [Check("EKF2_EV_CTRL", True, f"{bits}: vision position fused")]
        return [Check("EKF2_EV_CTRL", False, f"{bits}: bits 0/1 (vision position) not both set",
                      f"set EKF2_EV_CTRL {bits | EV_CTRL_POSITION}")]  # fmt: skip
    return []


def _position(link: VehicleLink, timeout_s: float) -> Check:
    try:
        link.set_origin()
        link.wait_for("LOCAL_POSITION_NED", timeout_s, request=True)
    except LinkError as exc:
        boot = " or ".join(ARDUPILOT_REBOOT_ONLY)
        return Check("position", False, str(exc), "see the vision settings above; the vision "
                     f"system must be sending; after setting {boot}, reboot the flight "
                     "controller")  # fmt: skip
    return Check("position", True, "origin set, LOCAL_POSITION_NED arrives")


def _streams(
    link: VehicleLink, dt_s: float, config: StartupConfig, window_s: float, extra_s: float
) -> list[Check]:
    needed = needed_streams(dt_s, config)
    if window_s <= 0:
        return [Check(f"{name} stream", None, "window 0: not sampled") for name in needed] + [
            Check("vision vs attitude", None, "window 0: not sampled")
        ]
    # vision streams on its own
    link.set_message_rate("ATTITUDE", attitude_request_hz(link.profile, dt_s))
    decoder = MeasurementDecoder(config.velocity_source)
    times = {name: [] for name in needed}
    rejected = {name: 0 for name in needed}
    diffs, attitude = [], None
    first_s = last_s = None
    deadline = time.monotonic() + window_s + extra_s
    while time.monotonic() < deadline and (first_s is None or last_s - first_s < window_s):
        for msg in link.poll(0.1):
            kind = msg.get_type()
            if kind not in needed:
                continue
            try:
                m = decoder.decode(msg)
            except Rejected:
                rejected[kind] += 1
                continue
            times[kind].append(m.time_s)
            if kind == "ATTITUDE":
                attitude = msg
                first_s = m.time_s if first_s is None else first_s
                last_s = m.time_s
            elif kind == "VISION_POSITION_ESTIMATE" and attitude is not None:
                diffs.append([wrap_pi(getattr(msg, a) - getattr(attitude, a))
                              for a in ("roll", "pitch", "yaw")])  # fmt: skip
        link.keepalive()
    span_s = (last_s - first_s) if first_s is not None else 0.0
    checks = [_stream_check(n, r, times[n], rejected[n], span_s, link.vision_ignored_from)
              for n, r in needed.items()]  # fmt: skip
    checks.append(_agreement(diffs))
    return checks


def _stream_check(name, rate_hz, times, rejected, span_s, ignored_vision) -> Check:
    label = f"{name} stream"
    got_hz = len(times) / span_s if span_s > 0 else 0.0
    detail = f"{got_hz:.0f} Hz (need {rate_hz:g}), {rejected} bad timestamps"
    from_vision = name != "ATTITUDE"
    if rejected:
        return Check(label, False, detail, "timestamps must increase and vision must be "
                     "recent: check the sender's clock and latency")  # fmt: skip
    if not times and from_vision and ignored_vision is not None:
        ids = f"{ignored_vision[0]},{ignored_vision[1]}"
        return Check(label, False, f"no samples from the vision source; vision came from {ids}",
                     f"pass --vision-id {ids}")  # fmt: skip
    if not times:
        where = "the vision system must send it" if from_vision else (
            "a lockstep SITL holds its clock until the first setpoint: use "
            "--preflight-window 0")  # fmt: skip
        return Check(label, False, "no samples", f"stream {name} at {rate_hz:g} Hz ({where})")
    if got_hz < RATE_FRACTION * rate_hz:
        who = ("from the vision system: its own setting, the FC does not produce it"
               if from_vision else "SET_MESSAGE_INTERVAL was asked; check the link")  # fmt: skip
        return Check(label, False, detail, f"stream {name} at {rate_hz:g} Hz or more ({who})")
    return Check(label, True, detail)


def _agreement(diffs) -> Check:
    if not diffs:
        return Check("vision vs attitude", False, "no vision samples to compare",
                     "send VISION_POSITION_ESTIMATE with angles")  # fmt: skip
    med_deg = np.degrees(np.median(np.abs(np.array(diffs)), axis=0))
    detail = "median |vision - ATTITUDE| roll {:.1f} pitch {:.1f} yaw {:.1f} deg".format(*med_deg)
    if np.all(med_deg <= AGREE_DEG) and all(math.isfinite(v) for v in med_deg):
        return Check("vision vs attitude", True, detail)
    return Check("vision vs attitude", False, detail, "align the vision frame with NED; yaw "
                 "from vision: ArduPilot EK3_SRC1_YAW 6, PX4 EKF2_EV_CTRL bit 3")  # fmt: skip
