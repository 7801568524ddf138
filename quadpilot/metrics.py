"""Tracking metrics, computed one way for the simulation, a SITL flight and a log report.

From sampled time t (s, from the start of the trajectory), flown position p
and reference p_ref (m, NED):

- position error e_k = |p_k − p_ref,k| (``position_error_m``);
- ``transient_s``: the time, from the first sample, after which e stays below
  ``threshold_m`` (1 cm, the paper's claim) until the end, interpolated
  linearly between the last sample at or above the threshold and the next;
  0.0 if every sample is below it, None if the last one is not;
- the steady window: the samples at or after ``settle_s`` (default 5 s, a
  fixed settling time, the same for every run) from the first sample;
  ``steady_window_s`` is that start and ``steady_samples`` its length, so a
  short window shows; None-valued metrics if it is empty;
- ``steady_max_error_m``, ``steady_rms_error_m`` = max e and √(mean e²) over
  the steady window's samples;
- ``max_tilt_deg``, ``max_speed_m_s``, ``max_rate_deg_s`` over the whole run,
  and ``steady_max_tilt_deg``, ``steady_max_speed_m_s`` over the steady window
  (the paper's limits hold "after the transient"). Speed and rate may be given
  as magnitudes (N,) or vectors (N, k), reduced by the Euclidean norm per row;
  tilt is the angle of body Z from the vertical, see ``tilt_from_euler_rad``;
- ``max_yaw_error_deg``: max |ψ − ψ_ref| over the whole run, the difference
  taken on the circle (for a design that does not track ψ, ψ_ref is the held
  start heading, so this is the heading's drift);
- ``max_input``: per input channel, max |u| over the whole run, in the
  interface's units (one value per channel, since e.g. the attitude
  interface mixes rad, rad/s and normalised thrust);
- ``saturated_fraction``: fraction of samples with any input at or beyond its
  limit (within ``SATURATION_RTOL``, so a value clipped to the limit and
  converted counts), and ``input_saturated_fraction`` the same per input;
- ``rotor_clipped_fraction``: fraction of samples with a rotor speed command
  at the airframe's limit (given as a boolean per sample).

A metric whose input was not given is None.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from quadpilot.errors import UserError

TRANSIENT_THRESHOLD_M = 0.01  # the paper's "< 1 cm after the transient"
DEFAULT_SETTLE_S = 5.0  # the steady window's start: after the paper's ≈ 4 s transient
SATURATION_RTOL = 1e-9  # relative closeness to a limit that counts as "at" it


class MetricsError(UserError, ValueError):
    """Inputs to the metrics with the wrong shape or non-finite values."""


@dataclass(frozen=True)
class TrackingMetrics:
    """The reproduction issue's metric keys; see the module docstring for each definition."""

    transient_s: float | None
    steady_window_s: float
    steady_samples: int
    steady_max_error_m: float | None
    steady_rms_error_m: float | None
    max_tilt_deg: float | None
    max_speed_m_s: float | None
    max_rate_deg_s: float | None
    max_yaw_error_deg: float | None
    max_input: tuple[float, ...] | None
    saturated_fraction: float | None
    input_saturated_fraction: tuple[float, ...] | None
    rotor_clipped_fraction: float | None
    steady_max_tilt_deg: float | None
    steady_max_speed_m_s: float | None

    def to_dict(self) -> dict[str, float | list[float] | None]:
        """JSON-ready: None stays None (null), tuples become lists, floats unrounded."""
        return {
            k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()
        }


def position_error_m(p_ned_m: np.ndarray, p_ref_ned_m: np.ndarray) -> np.ndarray:
    """|p − p_ref| per sample (N,), in m."""
    return np.linalg.norm(np.asarray(p_ned_m) - np.asarray(p_ref_ned_m), axis=-1)


def tilt_from_euler_rad(phi_rad: np.ndarray, theta_rad: np.ndarray) -> np.ndarray:
    """Angle between body Z and the vertical, arccos(cos φ cos θ), for Z-Y-X Euler angles."""
    cos_tilt = np.cos(np.asarray(phi_rad)) * np.cos(np.asarray(theta_rad))
    return np.arccos(np.clip(cos_tilt, -1.0, 1.0))


def transient_time_s(
    t_s: np.ndarray, error_m: np.ndarray, threshold_m: float = TRANSIENT_THRESHOLD_M
) -> float | None:
    """Time from t_s[0] after which error_m stays below threshold_m; None if it never does."""
    return _transient(np.asarray(t_s, dtype=float), np.asarray(error_m), threshold_m)


def _transient(t: np.ndarray, error: np.ndarray, threshold_m: float) -> float | None:
    above = np.flatnonzero(error >= threshold_m)
    if above.size == 0:
        return 0.0
    k = int(above[-1])
    if k == len(t) - 1:
        return None
    e0, e1 = float(error[k]), float(error[k + 1])
    crossing_s = t[k] + (t[k + 1] - t[k]) * (e0 - threshold_m) / (e0 - e1)
    return float(crossing_s - t[0])


def tracking_metrics(
    t_s,
    p_ned_m,
    p_ref_ned_m,
    *,
    tilt_rad=None,
    speed_m_s=None,
    rate_rad_s=None,
    yaw_error_rad=None,
    inputs=None,
    input_min=None,
    input_max=None,
    rotor_clipped=None,
    settle_s: float = DEFAULT_SETTLE_S,
    threshold_m: float = TRANSIENT_THRESHOLD_M,
) -> TrackingMetrics:
    """All tracking metrics of one run (N samples); see the module docstring.

    ``yaw_error_rad`` (N,) is ψ − ψ_ref (any multiple of 2π); ``inputs`` is
    (N, m) in the interface's units; ``input_min``/``input_max`` (m,) are its
    limits (±inf for a channel without one) and are needed for the saturated
    fractions; ``rotor_clipped`` (N,) is True where a rotor command was clipped.
    """
    t = _array("t_s", t_s, ndim=1)
    n = len(t)
    if n < 1:
        raise MetricsError("metrics: t_s is empty")
    if n > 1 and not np.all(np.diff(t) > 0):
        raise MetricsError("metrics: t_s must be strictly increasing")
    error = position_error_m(
        _array("p_ned_m", p_ned_m, shape=(n, 3)), _array("p_ref_ned_m", p_ref_ned_m, shape=(n, 3))
    )
    if not (math.isfinite(threshold_m) and threshold_m > 0):
        raise MetricsError(f"metrics: threshold_m={threshold_m!r} must be a finite number > 0")
    if not (settle_s is not None and math.isfinite(settle_s) and settle_s >= 0):
        raise MetricsError(f"metrics: settle_s={settle_s!r} must be a finite number >= 0")
    steady = t - t[0] >= settle_s
    tilt = _magnitude("tilt_rad", tilt_rad, n)
    speed = _magnitude("speed_m_s", speed_m_s, n)
    rate = _magnitude("rate_rad_s", rate_rad_s, n)
    yaw = _magnitude("yaw_error_rad", yaw_error_rad, n)
    if yaw is not None:
        yaw = np.abs(np.remainder(yaw + np.pi, 2.0 * np.pi) - np.pi)
    u = None if inputs is None else _array("inputs", inputs, ndim=2, rows=n)
    by_input = _saturated_by_input(u, input_min, input_max)
    clipped = None if rotor_clipped is None else _array("rotor_clipped", rotor_clipped, shape=(n,))
    return TrackingMetrics(
        transient_s=_transient(t, error, threshold_m),
        steady_window_s=float(settle_s),
        steady_samples=int(np.count_nonzero(steady)),
        steady_max_error_m=_max(error, steady),
        steady_rms_error_m=(float(np.sqrt(np.mean(error[steady] ** 2))) if steady.any() else None),
        max_tilt_deg=_degrees(_max(tilt)),
        max_speed_m_s=_max(speed),
        max_rate_deg_s=_degrees(_max(rate)),
        max_yaw_error_deg=_degrees(_max(yaw)),
        max_input=None if u is None else tuple(float(x) for x in np.max(np.abs(u), axis=0)),
        saturated_fraction=None if by_input is None else float(np.mean(by_input.any(axis=1))),
        input_saturated_fraction=None
        if by_input is None
        else tuple(float(f) for f in np.mean(by_input, axis=0)),
        rotor_clipped_fraction=None if clipped is None else float(np.mean(clipped != 0)),
        steady_max_tilt_deg=_degrees(_max(tilt, steady)),
        steady_max_speed_m_s=_max(speed, steady),
    )


def vehicle_metrics(
    t_s,
    pos_ned_m,
    ref_ned_m,
    *,
    phi_rad,
    theta_rad,
    psi_rad,
    psi_ref_rad,
    vel_frd_m_s,
    rate_frd_rad_s,
    input_dev,
    input_limits,
    rotor_clipped=None,
    settle_s: float = DEFAULT_SETTLE_S,
) -> TrackingMetrics:
    """``tracking_metrics`` from vehicle signals: the one place that maps states to metrics.

    ``input_dev`` (N, m) is the input relative to trim and ``input_limits`` (m,)
    its symmetric design limits; speed and rate are the vectors' magnitudes;
    ``psi_ref_rad`` is the heading reference, a scalar or (N,).
    """
    limits = np.asarray(input_limits, dtype=float)
    psi = np.asarray(psi_rad, dtype=float)
    return tracking_metrics(
        t_s,
        pos_ned_m,
        ref_ned_m,
        tilt_rad=tilt_from_euler_rad(phi_rad, theta_rad),
        speed_m_s=vel_frd_m_s,
        rate_rad_s=rate_frd_rad_s,
        yaw_error_rad=psi - np.broadcast_to(np.asarray(psi_ref_rad, float), psi.shape),
        inputs=input_dev,
        input_min=-limits,
        input_max=limits,
        rotor_clipped=rotor_clipped,
        settle_s=settle_s,
    )


def _saturated_by_input(u: np.ndarray | None, input_min, input_max) -> np.ndarray | None:
    """(N, m) True where an input is at or beyond its limit; None without limits."""
    if (input_min is None) != (input_max is None):
        raise MetricsError("metrics: give both input_min and input_max, or neither")
    if input_min is None:
        return None
    if u is None:
        raise MetricsError("metrics: input limits given without inputs")
    m = u.shape[1]
    lower = _array("input_min", input_min, shape=(m,), allow_inf=True)
    upper = _array("input_max", input_max, shape=(m,), allow_inf=True)
    if not np.all(lower < upper):
        raise MetricsError("metrics: input_min must be below input_max for every channel")
    tolerance = SATURATION_RTOL * np.maximum(np.abs(lower), np.abs(upper))
    tolerance = np.where(np.isfinite(tolerance), tolerance, 0.0)
    return (u <= lower + tolerance) | (u >= upper - tolerance)


def _max(values: np.ndarray | None, window: np.ndarray | None = None) -> float | None:
    if values is None:
        return None
    selected = values if window is None else values[window]
    return float(np.max(selected)) if selected.size else None


def _degrees(value_rad: float | None) -> float | None:
    return None if value_rad is None else math.degrees(value_rad)


def _magnitude(name: str, values, n: int) -> np.ndarray | None:
    """(N,) magnitudes: |x| of a (N,) array or the row norms of a (N, k) one."""
    if values is None:
        return None
    a = _array(name, values, rows=n)
    if a.ndim == 1:
        return np.abs(a)
    if a.ndim == 2:
        return np.linalg.norm(a, axis=1)
    raise MetricsError(f"metrics: {name} has shape {a.shape}, expected ({n},) or ({n}, k)")


def _array(name, values, *, ndim=None, shape=None, rows=None, allow_inf=False) -> np.ndarray:
    try:
        a = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise MetricsError(f"metrics: {name} is not an array of numbers") from None
    if shape is not None and a.shape != shape:
        raise MetricsError(f"metrics: {name} has shape {a.shape}, expected {shape}")
    if ndim is not None and a.ndim != ndim:
        raise MetricsError(f"metrics: {name} has shape {a.shape}, expected {ndim} dimension(s)")
    if rows is not None and (a.ndim == 0 or a.shape[0] != rows):
        raise MetricsError(f"metrics: {name} has shape {a.shape}, expected {rows} rows")
    bad = np.isnan(a) if allow_inf else ~np.isfinite(a)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        raise MetricsError(f"metrics: {name} is not finite at index {index}")
    return a


def format_table(
    metrics_by_name: dict[str, TrackingMetrics], input_units: Sequence[str] | None = None
) -> str:
    """Plain-text table: one row per metric, one column per run (e.g. "0int", "1int", "2int");
    with ``input_units`` the max_input row names the unit of each of its values."""
    names = list(metrics_by_name)
    rows = [["metric", *names]]
    for f in dataclasses.fields(TrackingMetrics):
        label = f.name
        if f.name == "max_input" and input_units:
            label = f"{f.name} ({' '.join(input_units)})"
        rows.append([label, *(_cell(getattr(metrics_by_name[n], f.name)) for n in names)])
    widths = [max(len(row[j]) for row in rows) for j in range(len(names) + 1)]
    lines = [_table_row(row, widths) for row in rows]
    lines.insert(1, _table_row(["-" * w for w in widths], widths))
    return "\n".join(lines)


def _table_row(cells: list[str], widths: list[int]) -> str:
    """Metric names left-aligned, values right-aligned."""
    first, *rest = cells
    values = (c.rjust(w) for c, w in zip(rest, widths[1:], strict=True))
    return "  ".join([first.ljust(widths[0]), *values]).rstrip()


def _cell(value: float | tuple[float, ...] | None) -> str:
    if value is None:
        return "-"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, tuple):
        return " ".join(f"{v:.4g}" for v in value)
    return f"{value:.4g}"
