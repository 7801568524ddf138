"""File: time-stamped positions from a CSV, linearly interpolated.

The file is the user's, so it is checked row by row at load time:

    t,x,y,z          header, exactly these names (t in s, x y z in m NED)
    0.0,0,0,-1       at least 2 data rows; t >= 0 and strictly increasing;
    ...              every value a finite number; blank lines are skipped

Between rows i and i+1 the position is interpolated linearly and the velocity
is that segment's finite difference (p[i+1] − p[i]) / (t[i+1] − t[i]);
the acceleration is 0 (a piecewise-linear path has no other). Before the
first row the first point is held, after the last the last point is held
(velocity 0). At a row's own time the segment starting there applies.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from quadpilot.reference.base import Trajectory, TrajectoryError, clamp_time_s, finite_number
from quadpilot.reference.heading import HOLD_START, Heading

HEADER = ("t", "x", "y", "z")
MIN_ROWS = 2


@dataclass(frozen=True, eq=False)
class FileTrajectory(Trajectory):
    """Piecewise-linear positions; build it with ``load_file_trajectory(path)``."""

    kind = "file"
    times_s: np.ndarray  # (N,), strictly increasing, >= 0
    positions_ned_m: np.ndarray  # (N, 3)
    source: str = field(default="<array>")
    heading: Heading = field(default=HOLD_START)

    def _segment(self, t_s: float) -> tuple[float, int]:
        """(t, i) with t clamped to >= 0 and i the row the segment at t starts from."""
        t = clamp_time_s(t_s)
        return t, int(np.searchsorted(self.times_s, t, side="right")) - 1

    def position_ned_m(self, t_s: float) -> np.ndarray:
        t, i = self._segment(t_s)
        if i < 0:
            return self.positions_ned_m[0].copy()
        if i >= len(self.times_s) - 1:
            return self.positions_ned_m[-1].copy()
        t0, t1 = self.times_s[i], self.times_s[i + 1]
        p0, p1 = self.positions_ned_m[i], self.positions_ned_m[i + 1]
        return p0 + (p1 - p0) * ((t - t0) / (t1 - t0))

    def velocity_ned_m_s(self, t_s: float) -> np.ndarray:
        _, i = self._segment(t_s)
        if i < 0 or i >= len(self.times_s) - 1:
            return np.zeros(3)
        dt = self.times_s[i + 1] - self.times_s[i]
        return (self.positions_ned_m[i + 1] - self.positions_ned_m[i]) / dt

    def acceleration_ned_m_s2(self, t_s: float) -> np.ndarray:
        clamp_time_s(t_s)
        return np.zeros(3)


def load_file_trajectory(path: str | Path) -> FileTrajectory:
    """Read and check a ``t,x,y,z`` CSV; any problem is a one-line TrajectoryError."""
    where = f"trajectory file '{path}'"
    try:
        with open(path, newline="", encoding="utf-8") as stream:
            rows = [(n, row) for n, row in _numbered_rows(stream) if row]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise TrajectoryError(f"{where}: cannot read: {exc}") from None
    if not rows:
        raise TrajectoryError(f"{where}: empty, expected header '{','.join(HEADER)}'")
    (header_line, header), data = rows[0], rows[1:]
    if tuple(name.strip() for name in header) != HEADER:
        raise TrajectoryError(
            f"{where}: row {header_line}: header is '{','.join(header)}', "
            f"expected '{','.join(HEADER)}'"
        )
    if len(data) < MIN_ROWS:
        raise TrajectoryError(f"{where}: needs at least {MIN_ROWS} data rows, found {len(data)}")
    values = np.empty((len(data), len(HEADER)))
    for k, (line, row) in enumerate(data):
        if len(row) != len(HEADER):
            raise TrajectoryError(f"{where}: row {line}: {len(row)} fields, expected {len(HEADER)}")
        for j, (name, text) in enumerate(zip(HEADER, row, strict=True)):
            values[k, j] = finite_number(f"{where}: row {line}, field '{name}'", text)
        t = values[k, 0]
        if t < 0:
            raise TrajectoryError(f"{where}: row {line}, field 't': negative time {t:g}")
        if k > 0 and t <= values[k - 1, 0]:
            raise TrajectoryError(
                f"{where}: row {line}, field 't': {t:g} is not after the previous row's "
                f"{values[k - 1, 0]:g} (times must strictly increase)"
            )
    times, positions = values[:, 0].copy(), values[:, 1:].copy()
    times.flags.writeable = positions.flags.writeable = False
    return FileTrajectory(times_s=times, positions_ned_m=positions, source=str(path))


def _numbered_rows(stream):
    """(line number, fields) for every CSV row, numbered as an editor shows them."""
    reader = csv.reader(stream)
    for row in reader:
        yield reader.line_num, row
