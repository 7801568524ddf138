"""The flight controller's attitude loop as a value: its structure and gains, built-ins, files.

On the attitude interface the flight controller is part of the plant: the
setpoint quadpilot sends is flown by the stack's own angle and rate
controllers, and those decide how the vehicle answers.  An ``FcLoop`` says
which structure the stack's controller has and with which numbers, so the
design (linearization), the SITL and ``quadpilot identify`` all speak about
the same thing.  Three structures:

* ``emulated`` — a proportional angle loop and a proportional rate loop
  (rate P in 1/s, i.e. angular acceleration per rate error, times the body
  inertia), the SITL's historic loop and the shape ``identify`` fits.  Its
  gains here are ``angle_p`` k_a and rate P ω_r; on the rigid body alone
  each axis is the second-order loop ωn² = k_a ω_r, 2ζωn = ω_r.  Built from
  the airframe's ``[attitude_loop]`` bandwidths ω_a, ω_r by
  k_a = ω_a (ω_r − ω_a) / ω_r (dominant pole at ω_a).  Yaw flies
  SET_ATTITUDE_TARGET's body_yaw_rate; a quaternion yaw (yaw rate ignored) is
  tracked with the yaw angle P.
* ``ardupilot`` — ArduCopter's AC_AttitudeControl (libraries/AC_AttitudeControl/
  AC_AttitudeControl.cpp: ``input_quaternion``, ``input_shaping_angle``,
  ``attitude_controller_run_quat``, ``update_ang_vel_target_from_att_error``)
  and AC_AttitudeControl_Multi (``rate_controller_run_dt``, the AC_PID rate
  loops).  The quaternion's attitude is the *desired* attitude; a *target*
  attitude moves towards it through a sqrt controller of time constant
  ATC_INPUT_TC whose angular velocity is limited in acceleration by
  ATC_ACCEL_*_MAX (input shaping); the angle controller is a sqrt controller
  with ATC_ANG_*_P on target − measured (acceleration limit ATC_ACCEL_*_MAX / 2
  within AC_ATTITUDE_ACCEL_*_CONTROLLER_MIN/MAX), plus the target's angular
  velocity as feed-forward; each rate loop is AC_PID: target filter FLTT, error
  filter FLTE, P, I (IMAX), D on the error with filter FLTD, FF on the target.
  Outputs are AP_MotorsMatrix's normalized roll/pitch/yaw (motor factors scaled
  to ±0.5, ``normalise_rpy_factors``).  Thrust with GUID_OPTIONS 8:
  ``set_throttle_out(thrust, true, PILOT_THR_FILT)`` (mode_guided.cpp
  ``angle_control_run``): angle boost 1 / cos(tilt)
  (AC_AttitudeControl_Multi ``get_throttle_boosted``) and the motors' throttle
  filter at PILOT_THR_FILT (default 0 Hz: off).  Defaults: AC_AttitudeControl.h
  and AC_AttitudeControl_Multi.h (ATC_ANG_*_P 4.5, ATC_INPUT_TC 0.15,
  ATC_ACCEL_R/P_MAX 1100 °/s², ATC_ACCEL_Y_MAX 270 °/s², ATC_RAT_RLL/PIT P 0.135
  I 0.135 D 0.0036 IMAX 0.5 FLTT 20 FLTE 0 FLTD 20 Hz, ATC_RAT_YAW P 0.18 I 0.018
  D 0 FLTT 20 FLTE 2.5 Hz), ANGLE_MAX 30°, SCHED_LOOP_RATE 400 Hz.  The
  companion's yaw: type_mask 7, the quaternion's yaw led by r / ATC_ANG_YAW_P
  (quadpilot.link.adapter).
* ``px4`` — PX4's mc_att_control AttitudeControl.cpp (``update``: the
  quaternion error times MC_ROLL_P / MC_PITCH_P / MC_YAW_P, plus the yaw
  feed-forward ``q⁻¹ e_z · yawspeed_setpoint`` from SET_ATTITUDE_TARGET's
  body_yaw_rate) and the rate controller of mc_rate_control
  (src/lib/rate_control/rate_control.cpp: P on the rate error, I with
  MC_*R_INT_LIM, D on the measured angular acceleration filtered at
  IMU_DGYRO_CUTOFF, FF; the yaw torque low-passed at MC_YAW_TQ_CUTOFF).
  Outputs are normalized torques through the control allocator's pseudo-
  inverse, roll/pitch columns scaled to RMS √2 and yaw to a maximum of 1
  (ControlAllocationPseudoInverse ``updateControlAllocationMatrixScale``).
  Thrust is normalized thrust, no boost.  Defaults: mc_att_control_params
  (MC_ROLL_P 6.5, MC_PITCH_P 6.5, MC_YAW_P 2.8), mc_rate_control_params
  (MC_ROLLRATE/PITCHRATE P 0.15 I 0.2 D 0.003, MC_YAWRATE P 0.2 I 0.1 D 0,
  integrator limits 0.3, MC_YAW_TQ_CUTOFF 2 Hz), IMU_DGYRO_CUTOFF 30 Hz.

Every stack's controller is written in continuous time (its filters as
first-order lags at their cutoffs, its per-loop acceleration limit as a fast
rate-limited tracking at the loop rate) and on Euler-angle errors turned into
body rates, exact at hover; ``delay_s`` is the setpoint's latency inside the
flight controller (the SITL and ``FlightController`` apply it; the linear
analyses add it as an input delay).  Gains of the stacks are in their own
normalized units; ``quadpilot.model.fc_kernel`` turns them into torques with
the airframe's geometry.

Files are TOML (``load_fc_loop`` / ``fc_loop_toml``): degrees and Hz where a
person writes them, every key checked, unknown keys an error.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

from quadpilot.errors import UserError
from quadpilot.model.airframe import Airframe

STRUCTURES = ("emulated", "ardupilot", "px4")
AXES = ("roll", "pitch", "yaw")
BUILTINS = ("emulated", "ardupilot", "px4")
# How quadpilot sends its yaw-rate command to each stack (quadpilot.link.profiles):
# "rate" body_yaw_rate flown as a rate, "lead" the quaternion's yaw ahead of the
# heading by r / yaw angle P (yaw rate ignored), "feedforward" the heading in the
# quaternion and r as body_yaw_rate.
COMPANION_YAW = {"emulated": "rate", "ardupilot": "lead", "px4": "feedforward"}
YAW_LEAD_MAX_RAD = 0.5  # the companion's clip on the yaw lead (quadpilot.link.adapter)
MAX_DELAY_S = 0.2


class FcLoopError(UserError, ValueError):
    """An FC-loop file or name that cannot describe a flight controller."""


@dataclasses.dataclass(frozen=True)
class RatePid:
    """One axis of the rate controller, in the stack's units (see the module docstring).

    A filter at 0 Hz is absent.  ``d`` acts on the (filtered) rate error for
    ArduPilot and on the measured rate for PX4; its filter must be set when
    ``d`` is not zero.
    """

    p: float
    i: float = 0.0
    d: float = 0.0
    ff: float = 0.0
    imax: float = math.inf
    target_filter_hz: float = 0.0
    error_filter_hz: float = 0.0
    d_filter_hz: float = 0.0
    output_filter_hz: float = 0.0

    def scaled(self, factor: float) -> RatePid:
        """The same loop with its gains (not its filters) times ``factor``."""
        return dataclasses.replace(
            self, p=self.p * factor, i=self.i * factor, d=self.d * factor, ff=self.ff * factor
        )


@dataclasses.dataclass(frozen=True)
class FcLoop:
    """A flight controller's attitude loop: structure, gains, limits and latency (SI)."""

    name: str
    structure: str
    source: str
    angle_p_1_s: tuple[float, float, float]
    rate: tuple[RatePid, RatePid, RatePid]
    max_tilt_rad: float
    input_tc_s: float = 0.0  # ArduPilot ATC_INPUT_TC; 0: the setpoint is the target
    accel_max_rad_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)  # 0: unlimited
    rate_max_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)  # 0: unlimited
    loop_rate_hz: float = 400.0  # the stack's attitude loop, for its acceleration limits
    thrust_filter_hz: float = 0.0
    angle_boost: bool = False
    delay_s: float = 0.0

    def __post_init__(self):
        _check(self)

    @property
    def angle_gain_1_s(self) -> float:
        """The yaw angle P (1/s): the stack turns at k (ψ_target − ψ), so a yaw lead
        divides by it (ArduPilot ATC_ANG_YAW_P; the emulated loop's angle gain)."""
        return self.angle_p_1_s[2]

    @property
    def companion_yaw(self) -> str:
        return COMPANION_YAW[self.structure]

    def scaled(self, *, angle: float = 1.0, rate: float = 1.0, yaw: float = 1.0) -> FcLoop:
        """Bandwidths scaled: roll/pitch angle P by ``angle``, roll/pitch rate gains by
        ``rate``, the yaw rate gains by ``yaw`` (the yaw angle P follows ``angle``)."""
        p = tuple(k * angle for k in self.angle_p_1_s)
        r = (self.rate[0].scaled(rate), self.rate[1].scaled(rate), self.rate[2].scaled(yaw))
        tag = ",".join(f"{k}x{v:g}" for k, v in (("angle", angle), ("rate", rate), ("yaw", yaw))
                       if v != 1.0)  # fmt: skip
        name = f"{self.name}[{tag}]" if tag else self.name
        return dataclasses.replace(self, name=name, angle_p_1_s=p, rate=r)

    def without_integrators(self) -> FcLoop:
        """The same loop with its rate integrators off: what a design model can
        residualize (an integrator has no fast equilibrium), keeping the loop's shape
        above its integrators' corner."""
        rate = tuple(dataclasses.replace(p, i=0.0) for p in self.rate)
        return dataclasses.replace(self, rate=rate)

    def with_delay(self, delay_s: float) -> FcLoop:
        return dataclasses.replace(self, name=f"{self.name}+{delay_s * 1e3:g}ms", delay_s=delay_s)


def _check(fc: FcLoop) -> None:
    def bad(field: str, value, why: str):
        raise FcLoopError(f"FC loop {fc.name!r}: {field} = {value!r}: {why}")

    if fc.structure not in STRUCTURES:
        bad("structure", fc.structure, f"expected one of {', '.join(STRUCTURES)}")
    if len(fc.angle_p_1_s) != 3 or len(fc.rate) != 3:
        bad("angle_p / rate", (fc.angle_p_1_s, fc.rate), "need roll, pitch and yaw")
    for axis, k in zip(AXES, fc.angle_p_1_s):
        if not (math.isfinite(k) and k >= 0):
            bad(f"angle.p ({axis})", k, "must be a finite number >= 0")
    for axis, pid in zip(AXES, fc.rate):
        for key in ("p", "i", "d", "ff", "target_filter_hz", "error_filter_hz", "d_filter_hz",
                    "output_filter_hz"):  # fmt: skip
            v = getattr(pid, key)
            if not (math.isfinite(v) and v >= 0):
                bad(f"rate.{axis}.{key}", v, "must be a finite number >= 0")
        if not pid.imax > 0:
            bad(f"rate.{axis}.imax", pid.imax, "must be > 0")
        if pid.p <= 0:
            bad(f"rate.{axis}.p", pid.p, "must be > 0")
        if pid.d > 0 and pid.d_filter_hz <= 0:
            bad(f"rate.{axis}.d_filter_hz", pid.d_filter_hz, "a D term needs its filter > 0 Hz")
    if not (0 < fc.max_tilt_rad <= math.pi / 2):
        bad("max_tilt", math.degrees(fc.max_tilt_rad), "must be in (0, 90] degrees")
    for field, values in (("accel_max", fc.accel_max_rad_s2), ("rate_max", fc.rate_max_rad_s)):
        if len(values) != 3 or not all(math.isfinite(v) and v >= 0 for v in values):
            bad(field, values, "need three finite numbers >= 0 (0: unlimited)")
    for field in ("input_tc_s", "thrust_filter_hz"):
        v = getattr(fc, field)
        if not (math.isfinite(v) and v >= 0):
            bad(field, v, "must be a finite number >= 0")
    if not (math.isfinite(fc.loop_rate_hz) and fc.loop_rate_hz >= 50):
        bad("loop_rate_hz", fc.loop_rate_hz, "must be at least 50 Hz")
    if not (math.isfinite(fc.delay_s) and 0 <= fc.delay_s <= MAX_DELAY_S):
        bad("delay", fc.delay_s * 1e3, f"must be in [0, {MAX_DELAY_S * 1e3:g}] ms")
    if fc.structure == "emulated" and any(p.d or p.target_filter_hz for p in fc.rate):
        bad("rate", "d / target_filter_hz", "the emulated loop has neither")


# ------------------------------------------------------------------ built-ins


def emulated(airframe: Airframe) -> FcLoop:
    """The airframe's emulated loop: its ``[attitude_loop]`` bandwidths, no latency."""
    wa, wr = airframe.angle_bandwidth_rad_s, airframe.rate_bandwidth_rad_s
    k = wa * (wr - wa) / wr
    return FcLoop(
        name="emulated",
        structure="emulated",
        source=f"airframe {airframe.name} [attitude_loop]: angle {wa:g}, rate {wr:g}, "
        f"yaw rate {airframe.yaw_rate_bandwidth_rad_s:g} rad/s",
        angle_p_1_s=(k, k, k),
        rate=(RatePid(wr), RatePid(wr), RatePid(airframe.yaw_rate_bandwidth_rad_s)),
        max_tilt_rad=airframe.max_tilt_rad,
    )


_CDEG = math.radians(0.01)


def ardupilot() -> FcLoop:
    """ArduCopter 4.7's defaults (module docstring; AC_AttitudeControl*.h)."""
    rp = RatePid(p=0.135, i=0.135, d=0.0036, imax=0.5, target_filter_hz=20.0, d_filter_hz=20.0)
    yaw = RatePid(p=0.18, i=0.018, imax=0.5, target_filter_hz=20.0, error_filter_hz=2.5)
    return FcLoop(
        name="ardupilot",
        structure="ardupilot",
        source="ArduCopter defaults: AC_AttitudeControl.h, AC_AttitudeControl_Multi.h, "
        "ANGLE_MAX 3000 cdeg, SCHED_LOOP_RATE 400, PILOT_THR_FILT 0",
        angle_p_1_s=(4.5, 4.5, 4.5),
        rate=(rp, rp, yaw),
        max_tilt_rad=math.radians(30.0),
        input_tc_s=0.15,
        accel_max_rad_s2=(110000 * _CDEG, 110000 * _CDEG, 27000 * _CDEG),
        loop_rate_hz=400.0,
        angle_boost=True,
        # A setpoint waits for the next 400 Hz attitude cycle: at most one period.
        delay_s=1.0 / 400.0,
    )


def px4() -> FcLoop:
    """PX4 v1.16's multicopter defaults (module docstring; mc_*_control_params)."""
    rp = RatePid(p=0.15, i=0.2, d=0.003, imax=0.3, d_filter_hz=30.0)
    yaw = RatePid(p=0.2, i=0.1, imax=0.3, output_filter_hz=2.0)
    return FcLoop(
        name="px4",
        structure="px4",
        source="PX4 defaults: mc_att_control_params, mc_rate_control_params, "
        "IMU_DGYRO_CUTOFF 30 Hz; no tilt limit in OFFBOARD attitude",
        angle_p_1_s=(6.5, 6.5, 2.8),
        rate=(rp, rp, yaw),
        max_tilt_rad=math.pi / 2,
        rate_max_rad_s=(math.radians(220.0), math.radians(220.0), math.radians(200.0)),
        loop_rate_hz=250.0,
        # The attitude setpoint is picked up on PX4's 4 ms (250 Hz) attitude grid
        # (ATTITUDE measured on a 4 ms grid, reference/real-stacks-on-the-wire.md).
        delay_s=0.004,
    )


def builtin(name: str, airframe: Airframe) -> FcLoop:
    if name == "emulated":
        return emulated(airframe)
    if name == "ardupilot":
        return ardupilot()
    if name == "px4":
        return px4()
    raise FcLoopError(f"no built-in FC loop {name!r}: expected one of {', '.join(BUILTINS)}")


def resolve_fc_loop(spec: str | None, airframe: Airframe) -> FcLoop:
    """A built-in by name, or a file's loop; None is the airframe's emulated loop."""
    if spec is None:
        return emulated(airframe)
    if spec in BUILTINS:
        return builtin(spec, airframe)
    path = Path(spec)
    if path.suffix != ".toml" and not path.exists():
        raise FcLoopError(
            f"FC loop {spec!r}: neither a built-in ({', '.join(BUILTINS)}) nor a .toml file"
        )
    return load_fc_loop(path)


# ------------------------------------------------------------------ files

_PID_KEYS = {
    "p": 1.0, "i": 1.0, "d": 1.0, "ff": 1.0, "imax": 1.0, "target_filter_hz": 1.0,
    "error_filter_hz": 1.0, "d_filter_hz": 1.0, "output_filter_hz": 1.0,
}  # fmt: skip
_TOP_KEYS = {"name", "structure", "source", "max_tilt_deg", "input_tc_s", "loop_rate_hz",
             "thrust_filter_hz", "angle_boost", "delay_ms", "angle", "rate"}  # fmt: skip
_ANGLE_KEYS = {"p", "accel_max_deg_s2", "rate_max_deg_s"}


def _number(path, key: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise FcLoopError(f"{path}: {key} = {value!r}: expected a number")
    return float(value)


def _triple(path, key: str, value) -> tuple[float, float, float]:
    if not (isinstance(value, list) and len(value) == 3):
        raise FcLoopError(f"{path}: {key} = {value!r}: expected [roll, pitch, yaw]")
    return tuple(_number(path, key, v) for v in value)


def _unknown(path, where: str, keys, allowed) -> None:
    extra = sorted(set(keys) - set(allowed))
    if extra:
        raise FcLoopError(f"{path}: unknown key(s) {extra} in {where}")


def fc_loop_from_dict(doc: dict, path: str = "FC loop") -> FcLoop:
    """Validate a parsed FC-loop file (see ``fc_loop_toml`` for the layout)."""
    _unknown(path, "the top level", doc, _TOP_KEYS)
    for key in ("name", "structure", "max_tilt_deg", "angle", "rate"):
        if key not in doc:
            raise FcLoopError(f"{path}: missing key {key!r}")
    angle = doc["angle"]
    if not isinstance(angle, dict):
        raise FcLoopError(f"{path}: [angle] must be a table")
    _unknown(path, "[angle]", angle, _ANGLE_KEYS)
    if "p" not in angle:
        raise FcLoopError(f"{path}: missing key 'angle.p'")
    rate = doc["rate"]
    if not isinstance(rate, dict):
        raise FcLoopError(f"{path}: [rate] must be a table")
    _unknown(path, "[rate]", rate, AXES)
    pids = []
    for axis in AXES:
        table = rate.get(axis)
        if not isinstance(table, dict):
            raise FcLoopError(f"{path}: missing table [rate.{axis}]")
        _unknown(path, f"[rate.{axis}]", table, _PID_KEYS)
        if "p" not in table:
            raise FcLoopError(f"{path}: missing key 'rate.{axis}.p'")
        pids.append(RatePid(**{k: _number(path, f"rate.{axis}.{k}", v) for k, v in table.items()}))
    boost = doc.get("angle_boost", False)
    if not isinstance(boost, bool):
        raise FcLoopError(f"{path}: angle_boost = {boost!r}: expected true or false")
    for key in ("name", "structure", "source"):
        if key in doc and not isinstance(doc[key], str):
            raise FcLoopError(f"{path}: {key} = {doc[key]!r}: expected a string")
    deg = math.radians
    try:
        return FcLoop(
            name=doc["name"],
            structure=doc["structure"],
            source=doc.get("source", str(path)),
            angle_p_1_s=_triple(path, "angle.p", angle["p"]),
            rate=tuple(pids),
            max_tilt_rad=deg(_number(path, "max_tilt_deg", doc["max_tilt_deg"])),
            input_tc_s=_number(path, "input_tc_s", doc.get("input_tc_s", 0.0)),
            accel_max_rad_s2=tuple(
                deg(v)
                for v in _triple(
                    path, "angle.accel_max_deg_s2", angle.get("accel_max_deg_s2", [0, 0, 0])
                )
            ),  # fmt: skip
            rate_max_rad_s=tuple(
                deg(v)
                for v in _triple(
                    path, "angle.rate_max_deg_s", angle.get("rate_max_deg_s", [0, 0, 0])
                )
            ),  # fmt: skip
            loop_rate_hz=_number(path, "loop_rate_hz", doc.get("loop_rate_hz", 400.0)),
            thrust_filter_hz=_number(path, "thrust_filter_hz", doc.get("thrust_filter_hz", 0.0)),
            angle_boost=boost,
            delay_s=_number(path, "delay_ms", doc.get("delay_ms", 0.0)) * 1e-3,
        )
    except FcLoopError as exc:
        raise FcLoopError(f"{path}: {exc}") from None


def load_fc_loop(path: str | Path) -> FcLoop:
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text())
    except OSError as exc:
        raise FcLoopError(f"FC-loop file {path}: cannot read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise FcLoopError(f"FC-loop file {path}: not valid TOML: {exc}") from None
    return fc_loop_from_dict(doc, str(path))


def _toml_number(v: float) -> str:
    return "inf" if v == math.inf else repr(float(v))


def fc_loop_toml(fc: FcLoop, comment: str = "") -> str:
    """The FC loop as a file ``load_fc_loop`` reads back to the same value."""
    deg = math.degrees
    lines = [f"# {line}" for line in comment.splitlines()] if comment else []
    lines += [
        "name = " + _quote(fc.name),
        f'structure = "{fc.structure}"',
        "source = " + _quote(fc.source),
        f"max_tilt_deg = {_toml_number(deg(fc.max_tilt_rad))}",
        f"input_tc_s = {_toml_number(fc.input_tc_s)}",
        f"loop_rate_hz = {_toml_number(fc.loop_rate_hz)}",
        f"thrust_filter_hz = {_toml_number(fc.thrust_filter_hz)}",
        f"angle_boost = {'true' if fc.angle_boost else 'false'}",
        f"delay_ms = {_toml_number(fc.delay_s * 1e3)}",
        "",
        "[angle]",
        "p = [" + ", ".join(_toml_number(v) for v in fc.angle_p_1_s) + "]",
        "accel_max_deg_s2 = [" + ", ".join(_toml_number(deg(v)) for v in fc.accel_max_rad_s2) + "]",
        "rate_max_deg_s = [" + ", ".join(_toml_number(deg(v)) for v in fc.rate_max_rad_s) + "]",
    ]
    for axis, pid in zip(AXES, fc.rate):
        lines += ["", f"[rate.{axis}]"]
        lines += [f"{k} = {_toml_number(getattr(pid, k))}" for k in _PID_KEYS]
    return "\n".join(lines) + "\n"


def _quote(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'
