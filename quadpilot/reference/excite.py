"""Excite: hover at the start point with a seeded multisine on the attitude setpoints.

The log ``quadpilot identify`` fits needs every axis of the flight
controller's loop moved across its band.  This trajectory is a hold at the
start point (the position loop stays closed, so the vehicle stays put) that
also carries ``offsets(t_s)``: what the autopilot adds to the servo's
attitude-interface command on every tick of the trajectory phase (roll and
pitch angle in rad, yaw rate in rad/s, thrust as a fraction of the hover
thrust), before it clips the sum to the design's input limits.

Why a multisine and not a chirp: a chirp visits each frequency once, so a gust
at that moment spoils that band, and chirps flown on several axes at once are
correlated unless staggered (a longer flight).  A multisine holds the whole
band (``BAND_HZ``) all the time, with a flat spectrum: every axis is excited at
once and each window of the log is as informative as any other.  The axes
share one harmonic grid of ``BASE_HZ`` and take every ``len(AXES)``-th
harmonic each, so their signals are orthogonal over every 1/BASE_HZ and the
fit of one axis is not confused by the excitation of another.  Phases are
drawn from ``seed``; each axis is scaled so its peak over the flight is its
amplitude, and clipped there (a hard bound), and faded in and out with a
raised cosine over ``FADE_S``.  After ``duration`` the offsets are zero: the
vehicle holds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from quadpilot.gainfile import Gains
from quadpilot.reference.base import TrajectoryError, check_params, param
from quadpilot.reference.hold import HoldTrajectory

AXES = ("roll", "pitch", "yaw", "thrust")
INPUTS = {"roll": "roll", "pitch": "pitch", "yaw": "yaw_rate", "thrust": "thrust"}
BASE_HZ = 0.1
BAND_HZ = (0.2, 6.0)
FADE_S = 2.0
PEAK_SAMPLE_HZ = 200.0  # the grid the peak is found on (the clip bounds it between)
MAX_ANGLE_DEG = 10.0
MAX_YAW_RATE_DEG_S = 60.0
MAX_THRUST_FRACTION = 0.2
MAX_DURATION_S = 600.0
# The share of an input's limit the excitation may take: the servo keeps the rest.
LIMIT_SHARE = 0.5


def _at_most(limit: float, unit: str):
    def check(value: object) -> str | None:
        if not value > 0:  # type: ignore[operator]
            return "must be > 0"
        return None if value <= limit else f"must be at most {limit:g}{unit}"  # type: ignore[operator]

    return check


def _duration(value: object) -> str | None:
    if not value >= 2 * FADE_S:  # type: ignore[operator]
        return f"must be at least {2 * FADE_S:g} s (the fade in and out)"
    return None if value <= MAX_DURATION_S else f"must be at most {MAX_DURATION_S:g} s"  # type: ignore[operator]


def parse_axes(text: str) -> tuple[str, ...]:
    """``roll+pitch`` or ``roll,pitch`` (the spec parser joins the comma form) as axes."""
    names = tuple(n.strip() for n in text.replace("+", ",").split(",") if n.strip())
    for name in names:
        if name not in AXES:
            raise TrajectoryError(f"excite: axes: unknown axis {name!r} "
                                  f"(expected some of {', '.join(AXES)})")  # fmt: skip
    if not names or len(set(names)) != len(names):
        raise TrajectoryError(f"excite: axes={text!r}: name each axis once")
    return names


@dataclass(frozen=True)
class ExciteTrajectory(HoldTrajectory):
    """A hold at the start point whose ``offsets`` excite the attitude setpoints."""

    kind = "excite"
    axes: str = param("roll,pitch,yaw,thrust", name="axes", unit="",
                      help="the axes to excite, some of roll,pitch,yaw,thrust")  # fmt: skip
    amplitude_deg: float = param(3.0, name="amplitude", unit="deg",
                                 help=f"roll and pitch angle peak, at most {MAX_ANGLE_DEG:g}",
                                 check=_at_most(MAX_ANGLE_DEG, " deg"))  # fmt: skip
    yaw_amplitude_deg_s: float = param(
        20.0, name="yaw_amplitude", unit="deg/s",
        help=f"yaw rate peak, at most {MAX_YAW_RATE_DEG_S:g}",
        check=_at_most(MAX_YAW_RATE_DEG_S, " deg/s"))  # fmt: skip
    thrust_amplitude: float = param(
        0.05, name="thrust_amplitude", unit="of hover",
        help=f"thrust peak, at most {MAX_THRUST_FRACTION:g}",
        check=_at_most(MAX_THRUST_FRACTION, ""))  # fmt: skip
    duration_s: float = param(30.0, name="duration", unit="s",
                              help=f"excitation time, fades of {FADE_S:g} s included",
                              check=_duration)  # fmt: skip
    seed: float = param(0.0, name="seed", unit="", help="the phases' seed (an integer >= 0)")
    _signal: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        check_params(self)
        if not (self.seed >= 0 and self.seed == int(self.seed)):
            raise TrajectoryError(f"excite: seed={self.seed!r} must be an integer >= 0")
        object.__setattr__(self, "axes", ",".join(parse_axes(self.axes)))
        object.__setattr__(self, "_signal", self._components())

    @property
    def peaks(self) -> dict[str, float]:
        """Each excited input's peak offset (rad, rad/s, fraction of hover thrust)."""
        peak = {"roll": math.radians(self.amplitude_deg),
                "pitch": math.radians(self.amplitude_deg),
                "yaw_rate": math.radians(self.yaw_amplitude_deg_s),
                "thrust": self.thrust_amplitude}  # fmt: skip
        return {INPUTS[a]: peak[INPUTS[a]] for a in self.axes.split(",")}

    def _components(self) -> dict[str, tuple[np.ndarray, np.ndarray, float]]:
        """Per input: its frequencies (Hz), phases (rad) and the scale to its peak."""
        harmonics = np.arange(round(BAND_HZ[0] / BASE_HZ), round(BAND_HZ[1] / BASE_HZ) + 1)
        rng = np.random.default_rng(int(self.seed))
        t = np.arange(0.0, self.duration_s, 1.0 / PEAK_SAMPLE_HZ)
        out = {}
        for k, axis in enumerate(AXES):  # every axis drawn, so each keeps its phases
            freqs = BASE_HZ * harmonics[k :: len(AXES)]
            phases = rng.uniform(0.0, 2 * math.pi, freqs.size)
            if INPUTS[axis] not in self.peaks:
                continue
            raw = np.sin(2 * math.pi * freqs[:, None] * t + phases[:, None]).sum(axis=0)
            out[INPUTS[axis]] = (freqs, phases, self.peaks[INPUTS[axis]] / np.abs(raw).max())
        return out

    def fade(self, t_s: float) -> float:
        """0 → 1 over the first FADE_S, 1 → 0 over the last, 0 outside (raised cosine)."""
        t = min(t_s, self.duration_s - t_s)
        if t <= 0.0:
            return 0.0
        return 1.0 if t >= FADE_S else 0.5 - 0.5 * math.cos(math.pi * t / FADE_S)

    def offsets(self, t_s: float) -> dict[str, float]:
        """The excitation at trajectory time ``t_s``, by input name (module docstring);
        each within ± its peak."""
        gain = self.fade(float(t_s))
        if gain == 0.0:
            return dict.fromkeys(self._signal, 0.0)
        out = {}
        for name, (freqs, phases, scale) in self._signal.items():
            raw = float(np.sin(2 * math.pi * freqs * t_s + phases).sum()) * scale
            peak = self.peaks[name]
            out[name] = gain * min(max(raw, -peak), peak)
        return out

    def check_design(self, gains: Gains) -> None:
        """Refuse a design it cannot excite safely: the direct interface (the
        excitation is on attitude setpoints), or a peak above ``LIMIT_SHARE`` of the
        design's input limit (the servo keeps the rest to hold the position)."""
        if gains.interface != "attitude":
            raise TrajectoryError(
                f"excite: flies the attitude interface's setpoints; this design is "
                f"{gains.interface} (use --interface attitude)"
            )
        hover = gains.trim_u[gains.input_row["thrust"]]
        for name, peak in self.peaks.items():
            limit = gains.servo.input_limits[gains.input_row[name]]
            scale = hover if name == "thrust" else 1.0
            if peak * scale > LIMIT_SHARE * limit:
                shown = {"thrust": (limit / hover, "of hover"), "yaw_rate": (math.degrees(limit),
                         "deg/s")}.get(name, (math.degrees(limit), "deg"))  # fmt: skip
                raise TrajectoryError(
                    f"excite: the {name} peak must be at most {LIMIT_SHARE:g} of the design's "
                    f"{name} limit {shown[0]:.3g} {shown[1]}: lower its amplitude")  # fmt: skip

    def input_offsets(self, t_s: float, gains: Gains) -> np.ndarray:
        """``offsets`` at ``t_s`` as the design's input vector (thrust times its hover)."""
        du = np.zeros(len(gains.input_names))
        for name, value in self.offsets(t_s).items():
            row = gains.input_row[name]
            du[row] = value * (gains.trim_u[row] if name == "thrust" else 1.0)
        return du
