"""The paper's five basic motions flown open loop from trim (Bauer et al. Section 2, Fig. 2).

Hover, ascend, descend and yaw start at the exact hover trim of the direct
interface; ascend, descend and yaw hold a constant pilot-command offset (RPM at
this edge, rad/s inside).  Straight horizontal flight starts at its own trim.
Each motion returns a sampled time series; ``summarize`` reduces one to the
numbers a reader checks (steady climb rate, yaw rate, speed, drift, tilt).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from quadpilot.model import state as S
from quadpilot.model.airframe import RPM_TO_RAD_S
from quadpilot.model.frames import rotation_ned_frd
from quadpilot.model.inputs import PILOT_COMMAND_NAMES
from quadpilot.model.plant import DEFAULT_PHYSICS_DT_S, Interface, Plant
from quadpilot.model.trim import Trim, hover_trim, trim

MOTION_NAMES = ("hover", "ascend", "descend", "yaw", "straight")
DEFAULT_DURATION_S = 20.0
DEFAULT_SPEED_M_S = 0.4
DEFAULT_SAMPLE_DT_S = 0.01  # 100 Hz
CLIMB_COMMAND_RPM = 100.0  # collective offset for ascend (+) and descend (-)
YAW_COMMAND_RPM = 100.0  # yaw offset: positive turns clockwise seen from above
STEADY_FRACTION = 0.25  # the last quarter of a run counts as steady state

_COLLECTIVE = PILOT_COMMAND_NAMES.index("collective")
_YAW = PILOT_COMMAND_NAMES.index("yaw")


@dataclasses.dataclass(frozen=True)
class TimeSeries:
    """One simulated run: samples of the 16-state vector with the input held."""

    name: str
    interface: str
    t_s: np.ndarray  # (n,)
    x: np.ndarray  # (n, 16)
    u: np.ndarray  # (4,) the interface's input, held for the whole run

    def state(self, index: int) -> np.ndarray:
        return self.x[:, index]

    def velocity_ned_m_s(self) -> np.ndarray:
        """(n, 3) earth-frame velocity: the body velocity rotated by each sample's attitude."""
        x = self.x
        return np.array(
            [rotation_ned_frd(*x[k, S.EULER]) @ x[k, S.VEL] for k in range(len(self.t_s))]
        )


def simulate(
    plant: Plant,
    interface: Interface,
    x0: np.ndarray,
    u: np.ndarray,
    duration_s: float,
    *,
    dt_s: float = DEFAULT_PHYSICS_DT_S,
    sample_dt_s: float = DEFAULT_SAMPLE_DT_S,
    name: str = "run",
) -> TimeSeries:
    """Integrate with ``Plant.advance`` in chunks of one sample interval and record each sample.

    The sample interval is ``sample_dt_s`` rounded to a whole number of physics
    steps (at least one); the run is rounded up to a whole number of samples.
    """
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration must be finite and > 0, got {duration_s!r} s")
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"physics step must be finite and > 0, got {dt_s!r} s")
    steps_per_sample = max(1, round(sample_dt_s / dt_s))
    chunk_s = steps_per_sample * dt_s
    n_samples = math.ceil(duration_s / chunk_s - 1e-9)
    x = np.asarray(x0, float).copy()
    u = np.asarray(u, float).copy()
    xs = np.empty((n_samples + 1, S.N_STATES))
    xs[0] = x
    for k in range(n_samples):
        x = plant.advance(interface, x, u, chunk_s, dt_s)
        xs[k + 1] = x
    t_s = np.arange(n_samples + 1) * chunk_s
    return TimeSeries(name=name, interface=interface, t_s=t_s, x=xs, u=u)


def _from_hover(
    plant: Plant, name: str, offset: tuple[int, float], duration_s: float, dt_s: float
) -> TimeSeries:
    h = hover_trim(plant, "direct")
    u = h.u.copy()
    index, command_rpm = offset
    u[index] += command_rpm * RPM_TO_RAD_S
    return simulate(plant, "direct", h.x, u, duration_s, dt_s=dt_s, name=name)


def hover(
    plant: Plant, duration_s: float = DEFAULT_DURATION_S, dt_s: float = DEFAULT_PHYSICS_DT_S
) -> TimeSeries:
    """Hover: the exact hover trim held."""
    return _from_hover(plant, "hover", (_COLLECTIVE, 0.0), duration_s, dt_s)


def ascend(
    plant: Plant,
    duration_s: float = DEFAULT_DURATION_S,
    dt_s: float = DEFAULT_PHYSICS_DT_S,
    command_rpm: float = CLIMB_COMMAND_RPM,
) -> TimeSeries:
    """Ascend: hover trim plus a constant collective (RPM) on all four motors."""
    return _from_hover(plant, "ascend", (_COLLECTIVE, abs(command_rpm)), duration_s, dt_s)


def descend(
    plant: Plant,
    duration_s: float = DEFAULT_DURATION_S,
    dt_s: float = DEFAULT_PHYSICS_DT_S,
    command_rpm: float = CLIMB_COMMAND_RPM,
) -> TimeSeries:
    """Descend: hover trim minus a constant collective (RPM)."""
    return _from_hover(plant, "descend", (_COLLECTIVE, -abs(command_rpm)), duration_s, dt_s)


def yaw(
    plant: Plant,
    duration_s: float = DEFAULT_DURATION_S,
    dt_s: float = DEFAULT_PHYSICS_DT_S,
    command_rpm: float = YAW_COMMAND_RPM,
) -> TimeSeries:
    """Yaw: hover trim plus a constant yaw command (RPM; positive is clockwise from above)."""
    return _from_hover(plant, "yaw", (_YAW, command_rpm), duration_s, dt_s)


def straight_flight(
    plant: Plant,
    duration_s: float = DEFAULT_DURATION_S,
    dt_s: float = DEFAULT_PHYSICS_DT_S,
    speed_m_s: float = DEFAULT_SPEED_M_S,
) -> TimeSeries:
    """Straight horizontal flight north at ``speed_m_s`` from its trim (raises TrimError)."""
    t: Trim = trim(plant, "direct", speed_m_s=speed_m_s)
    return simulate(plant, "direct", t.x, t.u, duration_s, dt_s=dt_s, name="straight")


def basic_motions(
    plant: Plant,
    duration_s: float = DEFAULT_DURATION_S,
    speed_m_s: float = DEFAULT_SPEED_M_S,
    dt_s: float = DEFAULT_PHYSICS_DT_S,
) -> dict[str, TimeSeries]:
    """All five motions, keyed by ``MOTION_NAMES``."""
    return {
        "hover": hover(plant, duration_s, dt_s),
        "ascend": ascend(plant, duration_s, dt_s),
        "descend": descend(plant, duration_s, dt_s),
        "yaw": yaw(plant, duration_s, dt_s),
        "straight": straight_flight(plant, duration_s, dt_s, speed_m_s),
    }


def _steady_start(n_samples: int) -> int:
    """First sample of the steady window (the last ``STEADY_FRACTION``, at least 2 samples)."""
    return min(int(n_samples * (1.0 - STEADY_FRACTION)), n_samples - 2)


def _steady_slope(t_s: np.ndarray, values: np.ndarray) -> float:
    """Least-squares slope over the steady window."""
    start = _steady_start(len(t_s))
    return float(np.polyfit(t_s[start:], values[start:], 1)[0])


def summarize(series: TimeSeries) -> dict[str, float | str]:
    """The numbers that say whether a motion did what it should (SI units, degrees for angles).

    Drift is the largest horizontal distance from the ideal track: the start
    point moving at the start velocity (the trim speed, or rest).
    """
    t, x = series.t_s, series.x
    vel_ned = series.velocity_ned_m_s()
    track = x[0, S.POS] + np.outer(t, vel_ned[0])
    start = _steady_start(len(t))
    tilt = np.arccos(np.clip(np.cos(x[:, S.PHI]) * np.cos(x[:, S.THETA]), -1.0, 1.0))
    return {
        "motion": series.name,
        "interface": series.interface,
        "duration_s": float(t[-1]),
        "climb_rate_m_s": -_steady_slope(t, x[:, S.Z]),
        "yaw_rate_deg_s": math.degrees(_steady_slope(t, np.unwrap(x[:, S.PSI]))),
        "speed_m_s": float(np.mean(np.hypot(vel_ned[start:, 0], vel_ned[start:, 1]))),
        "altitude_change_m": float(x[0, S.Z] - x[-1, S.Z]),
        "horizontal_drift_m": float(np.max(np.hypot(*(x[:, :2] - track[:, :2]).T))),
        "max_tilt_deg": math.degrees(float(np.max(tilt))),
        "final_roll_deg": math.degrees(float(x[-1, S.PHI])),
        "final_pitch_deg": math.degrees(float(x[-1, S.THETA])),
    }
