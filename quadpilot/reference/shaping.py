"""Command shaping between the flight plan and the servo: a reference the design can follow.

The servo is a linear design at hover.  Asked to jump — a hold point moved
10 m, a 5 m climb, a corner, a yaw step — it demands inputs far past its
limits and, flown through saturation, tilts over or diverges.  So what it
is asked to follow is first shaped into a move the design can fly: a rate-
and acceleration-limited second-order prefilter with the target's velocity
and acceleration fed forward, as ArduPilot's position controller shapes its
targets (``shape_pos_vel_accel`` and ``sqrt_controller`` in
libraries/AP_Math/control.cpp).  The shaped reference is the target plus an
offset δ (and its rate ω); per tick of dt, for the target (p_t, v_t, a_t):

    v_des = v_t + sqrt_controller(−δ),                 |v_des| ≤ v_max
    a_s   = a_t + k_v (v_des − (v_t + ω)),             |a_s|   ≤ a_max
    ω    += (a_s − a_t) dt,   δ += ω dt,   p_s = p_t + δ

with sqrt_controller(e) = k_p e near zero and √(2 a_max (|e| − a_max /
2 k_p²)) along e farther out, the braking curve that stops without
overshoot; k_v = 4 k_p makes the linear part critically damped.  What the
target does that its own velocity and acceleration do not explain — a jump
of the hold point, the velocity step at a corner — is moved into the offset
(δ −= Δp_t − ½ (v_t + v_t⁻) dt, ω −= Δv_t − ½ (a_t + a_t⁻) dt), so the shaped
reference stays continuous and closes the gap within the limits.  The
horizontal pair is one vector (limits on its length, so a diagonal move is
no faster than a straight one); the vertical axis and the heading
(differences on the circle) are shaped on their own.  The shaper starts at
rest where the vehicle is; a target that starts there too and stays within
the limits passes through untouched (δ = ω = 0, up to the trapezoid rule's
error on its motion).

``limits_for`` takes the limits from the design: the horizontal acceleration
from the tilt limit (default 25°, or the attitude interface's roll/pitch
setpoint limit when smaller), the vertical one from the thrust input's
range about hover, each times ``AUTHORITY_MARGIN`` so the servo keeps
authority to correct its errors; speeds from the design's Bryson velocity
limit (vertically at most ``MAX_VERTICAL_SPEED_M_S``); the yaw rate
``DEFAULT_YAW_RATE_RAD_S``, or on the attitude interface the margin's share
of its yaw-rate input limit when smaller.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from quadpilot.gainfile import Gains
from quadpilot.model import state as S
from quadpilot.model.airframe import GRAVITY_M_S2

DEFAULT_TILT_LIMIT_RAD = math.radians(25.0)
# The direct design keeping the rotor speeds loses its attitude loop climbing at
# 0.45 m/s (a 5 m climb at 0.5 m/s diverges, at 0.4 m/s flies): the rotors' inflow
# at that climb rate is far from the hover the design was linearized at.
MAX_VERTICAL_SPEED_M_S = 0.3
DEFAULT_YAW_RATE_RAD_S = math.radians(45.0)
DEFAULT_YAW_ACCEL_RAD_S2 = math.radians(45.0)
AUTHORITY_MARGIN = 0.5  # the share of an input's range the reference may use
POSITION_GAIN_1_S = 1.0  # k_p; the velocity gain is 4 k_p (critically damped)
YAW_GAIN_1_S = 2.0


@dataclasses.dataclass(frozen=True)
class ReferenceLimits:
    """Bounds on the shaped reference (SI); each default lives in ``limits_for``."""

    horizontal_speed_m_s: float
    vertical_speed_m_s: float
    horizontal_accel_m_s2: float
    vertical_accel_m_s2: float
    yaw_rate_rad_s: float
    yaw_accel_rad_s2: float

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (value > 0):  # inf is allowed: no limit
                raise ValueError(f"reference limit {f.name} = {value!r}: must be > 0")


def limits_for(
    gains: Gains,
    *,
    tilt_limit_rad: float = DEFAULT_TILT_LIMIT_RAD,
    horizontal_speed_m_s: float | None = None,
    vertical_speed_m_s: float | None = None,
) -> ReferenceLimits:
    """The limits a design can follow (see the module docstring)."""
    if not 0 < tilt_limit_rad < math.pi / 2:
        raise ValueError(f"tilt limit {math.degrees(tilt_limit_rad):g}°: must be in (0, 90)")
    limits = gains.servo.input_limits
    tilt, yaw_rate = tilt_limit_rad, DEFAULT_YAW_RATE_RAD_S
    if gains.interface == "attitude":
        row = gains.input_row
        tilt = min(tilt, limits[row["roll"]], limits[row["pitch"]])
        yaw_rate = min(yaw_rate, AUTHORITY_MARGIN * limits[row["yaw_rate"]])
        # thrust is proportional to the normalized setpoint
        vertical = limits[row["thrust"]] / gains.trim_u[row["thrust"]]
    else:
        # collective: every rotor ± the limit about its hover speed, thrust ∝ speed²
        ratio = gains.servo.input_limits[gains.input_row["collective"]] / float(
            np.mean(gains.trim_x[S.ETA])
        )
        vertical = min((1.0 + ratio) ** 2 - 1.0, 1.0 - (1.0 - ratio) ** 2)
    speed = gains.provenance.weights["velocity_limit_m_s"]
    return ReferenceLimits(
        horizontal_speed_m_s=speed if horizontal_speed_m_s is None else horizontal_speed_m_s,
        vertical_speed_m_s=(
            min(speed, MAX_VERTICAL_SPEED_M_S) if vertical_speed_m_s is None else vertical_speed_m_s
        ),  # fmt: skip
        horizontal_accel_m_s2=AUTHORITY_MARGIN * GRAVITY_M_S2 * math.tan(tilt),
        vertical_accel_m_s2=AUTHORITY_MARGIN * GRAVITY_M_S2 * vertical,
        yaw_rate_rad_s=yaw_rate,
        yaw_accel_rad_s2=DEFAULT_YAW_ACCEL_RAD_S2,
    )


def sqrt_controller(error: float, gain_1_s: float, brake_accel: float, dt_s: float) -> float:
    """ArduPilot's sqrt_controller: the velocity that closes ``error`` — linear near
    zero, along the braking curve √(2 a e) farther out, never past the target in dt."""
    linear_m = brake_accel / gain_1_s**2
    size = abs(error)
    if size > linear_m:
        speed = math.sqrt(2.0 * brake_accel * (size - 0.5 * linear_m))
    else:
        speed = gain_1_s * size
    return math.copysign(min(speed, size / dt_s), error)


def _clip_norm(v: complex | float, limit: float) -> complex | float:
    size = abs(v)
    return v * (limit / size) if size > limit else v


class _Axis:
    """One shaped group: the shaped value as the target plus an offset (δ, ω) that only
    the limits make non-zero.  The vertical and the heading are a float each; the
    horizontal pair is one complex number, north + i·east, so that ``abs`` is its
    length and the same arithmetic limits it as a vector."""

    def __init__(self, start, speed_max, accel_max, gain_1_s, dt_s, circular=False):
        self.start = start
        self.speed_max, self.accel_max = speed_max, accel_max
        self.k_p, self.k_v, self.dt_s = gain_1_s, 4.0 * gain_1_s, dt_s
        self.circular = circular
        self.offset = self.offset_rate = None  # δ, ω: shaped − target, in position and rate
        self._last = None  # the last target (p, v, a)

    def _wrapped(self, e):
        return (e + math.pi) % (2.0 * math.pi) - math.pi if self.circular else e

    def step(self, p_t, v_t, a_t):
        """The shaped value at this tick's target (the first call: where it started)."""
        dt = self.dt_s
        if self._last is None:  # at rest where the vehicle is
            self.offset, self.offset_rate = self._wrapped(self.start - p_t), -v_t
        else:
            # What the target did that its own derivatives do not explain (a jump of the
            # hold point, a corner's velocity step) becomes offset, so the shaped value
            # stays continuous; smooth motion passes through untouched.
            p0, v0, a0 = self._last
            self.offset = self.offset - self._wrapped(p_t - p0 - 0.5 * (v0 + v_t) * dt)
            self.offset_rate = self.offset_rate - (v_t - v0 - 0.5 * (a0 + a_t) * dt)
            size = abs(self.offset)
            closing = 0.0
            if size > 0.0:
                closing = -self.offset * (
                    sqrt_controller(size, self.k_p, self.accel_max, dt) / size
                )
            v_des = _clip_norm(v_t + closing, self.speed_max)
            a_s = _clip_norm(a_t + self.k_v * (v_des - v_t - self.offset_rate), self.accel_max)
            self.offset_rate = self.offset_rate + (a_s - a_t) * dt
            self.offset = self.offset + self.offset_rate * dt
        self._last = (p_t, v_t, a_t)
        return p_t + self.offset

    def stopping_point(self):
        """A target ahead of the shaped value that it reaches without turning back: |v|/ω
        along v in the critically damped linear range (ω = 2 k_p; closer, its response
        overshoots), or the braking distance |v|²/2a if that is farther."""
        p_t, v_t, _ = self._last
        v = v_t + self.offset_rate
        ahead_s = max(1.0 / (2.0 * self.k_p), abs(v) / (2.0 * self.accel_max))
        return p_t + self.offset + v * ahead_s


class ReferenceShaper:
    """Runtime state of the shaped reference: position (NED) and heading, started at rest
    where the vehicle is."""

    def __init__(self, limits: ReferenceLimits, dt_s: float, position_ned_m, yaw_rad: float):
        north, east, down = map(float, position_ned_m)
        lim = limits
        self._horizontal = _Axis(complex(north, east), lim.horizontal_speed_m_s,
                                 lim.horizontal_accel_m_s2, POSITION_GAIN_1_S, dt_s)  # fmt: skip
        self._vertical = _Axis(down, lim.vertical_speed_m_s, lim.vertical_accel_m_s2,
                               POSITION_GAIN_1_S, dt_s)  # fmt: skip
        self._heading = _Axis(float(yaw_rad), lim.yaw_rate_rad_s, lim.yaw_accel_rad_s2,
                              YAW_GAIN_1_S, dt_s, circular=True)  # fmt: skip

    def shape(self, position_ned_m, velocity_ned_m_s, acceleration_ned_m_s2, yaw_rad,
              yaw_rate_rad_s) -> tuple[np.ndarray, float]:  # fmt: skip
        """The shaped (position, heading) for this tick's target."""
        (pn, pe, pd), (vn, ve, vd), (an, ae, ad) = (
            map(float, x) for x in (position_ned_m, velocity_ned_m_s, acceleration_ned_m_s2)
        )  # fmt: skip
        horizontal = self._horizontal.step(complex(pn, pe), complex(vn, ve), complex(an, ae))
        down = self._vertical.step(pd, vd, ad)
        heading = self._heading.step(float(yaw_rad), float(yaw_rate_rad_s), 0.0)
        return np.array((horizontal.real, horizontal.imag, down)), heading

    def stopping_point_ned_m(self) -> np.ndarray:
        """Where the shaped position comes to rest braking at its limits (after a shape)."""
        horizontal = self._horizontal.stopping_point()
        return np.array((horizontal.real, horizontal.imag, self._vertical.stopping_point()))
