"""The flight loop's CSV log: one row per tick, read back for metrics and plots.

First line: ``# `` + a JSON object (interface, input names, trim input and
input limits, gain file), then a header row and one row per tick with the
time (s since the first tick), the reference, the estimate, the raw
measurements, the setpoint sent (absolute, interface units; empty if none),
the integrator states, the failsafe state and the tick's compute time (µs).

Metrics are ``quadpilot.metrics``', over the ticks flown in the ``tracking``
state (and, in a log with a ``phase`` column, on the trajectory).  The
flown state is the simulator's ground truth where the log has it
(``truth_X`` … ``truth_R`` columns: the SITL's state on a channel the
autopilot never reads) and the measurements (``meas_``, vision for the
position) otherwise; ``metrics_source`` says which.  A log without a
``ref_psi`` column measures the heading's drift from its first tracked value.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math

import numpy as np

from quadpilot.errors import UserError
from quadpilot.metrics import DEFAULT_SETTLE_S, TrackingMetrics, vehicle_metrics

TRACKING = "tracking"
TRAJECTORY = "trajectory"  # the flight plan's phase on the trajectory
MEASURED = ("X", "Y", "Z", "u", "v", "w", "phi", "theta", "psi", "P", "Q", "R")
TRUTH, VISION = "truth", "vision"  # what the flown state of the metrics is
TEXT_COLUMNS = ("state", "phase")


class FlightLogError(UserError, ValueError):
    """A log file that is not a quadpilot flight log."""


def columns_for(state_names, input_names, tracked_names) -> list[str]:
    return [
        "t_s", "ref_X", "ref_Y", "ref_Z",
        *(f"est_{n}" for n in state_names),
        *(f"meas_{n}" for n in MEASURED),
        *(f"sp_{n}" for n in input_names),
        *(f"e_I_{n}" for n in tracked_names),
        *(f"e_II_{n}" for n in tracked_names),
        "state", "tick_us",
    ]  # fmt: skip


@dataclasses.dataclass(frozen=True)
class FlightData:
    meta: dict
    columns: dict[str, np.ndarray]  # numeric columns (NaN where empty)
    state: np.ndarray  # (N,) str
    phase: np.ndarray | None = None  # (N,) str, in a log that has the column

    @classmethod
    def from_rows(cls, meta: dict, names: list[str], rows: list[list]) -> FlightData:
        cols, text = {}, {}
        for j, name in enumerate(names):
            if name in TEXT_COLUMNS:
                text[name] = np.array([r[j] for r in rows], dtype=str)
            else:
                cols[name] = np.array([_number(r[j]) for r in rows], float)
        return cls(meta, cols, text["state"], text.get("phase"))

    def series(self, prefix: str, names) -> np.ndarray:
        return np.column_stack([self.columns[f"{prefix}{n}"] for n in names])

    @property
    def measured(self) -> np.ndarray:
        """The ticks the metrics measure: tracked, and on the trajectory where the log says
        (not the take-off's climb nor the landing's descent)."""
        keep = self.state == TRACKING
        if self.phase is not None:
            keep &= self.phase == TRAJECTORY
        return keep

    @property
    def metrics_source(self) -> str:
        """TRUTH if the log has the simulator's state for every measured name on every
        tracked tick, else VISION."""
        tracked = self.state == TRACKING
        names = [f"truth_{n}" for n in MEASURED]
        if not all(name in self.columns for name in names):
            return VISION
        have = all(np.isfinite(self.columns[name][tracked]).all() for name in names)
        return TRUTH if have else VISION

    def metrics(self, settle_s: float = DEFAULT_SETTLE_S) -> TrackingMetrics:
        """Metrics over the tracked ticks, from ``metrics_source`` (module docstring)."""
        keep = self.measured
        if not keep.any():
            raise FlightLogError("no ticks in the tracking state: nothing to measure")
        flown = "truth_" if self.metrics_source == TRUTH else "meas_"
        t = self.columns["t_s"][keep]
        psi = self.columns[f"{flown}psi"][keep]
        psi_ref = self.columns["ref_psi"][keep] if "ref_psi" in self.columns else psi[0]
        u = self.series("sp_", self.meta["input_names"])[keep]
        return vehicle_metrics(
            t,
            self.series(flown, "XYZ")[keep],
            self.series("ref_", "XYZ")[keep],
            phi_rad=self.columns[f"{flown}phi"][keep],
            theta_rad=self.columns[f"{flown}theta"][keep],
            psi_rad=psi,
            psi_ref_rad=psi_ref,
            vel_frd_m_s=self.series(flown, "uvw")[keep],
            rate_frd_rad_s=self.series(flown, "PQR")[keep],
            input_dev=u - np.array(self.meta["trim_u"], float),
            input_limits=self.meta["input_limits"],
            settle_s=settle_s,
        )


def _number(text) -> float:
    if text == "" or text is None:
        return math.nan
    return float(text)


class FlightLogWriter:
    """Appends rows to a CSV file (opened by ``open`` or the first row, flushed on ``close``)."""

    def __init__(self, path: str, meta: dict, names: list[str]):
        self.path, self.meta, self.names = path, meta, names
        self._file = None
        self._csv = None

    def open(self) -> None:
        self._file = open(self.path, "w", newline="")  # noqa: SIM115 — closed in close()
        self._file.write("# " + json.dumps(self.meta) + "\n")
        self._csv = csv.writer(self._file)
        self._csv.writerow(self.names)

    def write(self, row: list) -> None:
        if self._file is None:
            self.open()
        # The csv module writes None as "" and a float (numpy's too) by its repr, the
        # shortest text that reads back to the same float: a lossless log.
        self._csv.writerow(row)

    def flush(self) -> None:
        if self._file is not None:
            self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def read_flight_log(path: str) -> FlightData:
    """A log written by ``FlightLogWriter``; ``FlightLogError`` naming what is wrong."""
    if str(path).endswith(".tlog"):
        raise FlightLogError(f"{path}: a MAVLink telemetry log; this reads the flight.csv "
                             "that fly --log and demo write beside it")  # fmt: skip
    try:
        with open(path, newline="", encoding="utf-8") as f:
            first = f.readline()
            if not first.startswith("# "):
                raise FlightLogError(f"{path}: first line is not '# {{json}}' metadata")
            meta = json.loads(first[2:])
            reader = csv.reader(f)
            names = next(reader)
            rows = [r for r in reader if r]
    except UnicodeDecodeError:
        raise FlightLogError(f"{path}: not text, so not a flight.csv (a .tlog renamed?)") from None
    except (OSError, StopIteration, json.JSONDecodeError, csv.Error) as exc:
        raise FlightLogError(f"{path}: cannot read flight log: {exc}") from None
    for key in ("input_names", "trim_u", "input_limits"):
        if key not in meta:
            raise FlightLogError(f"{path}: metadata lacks {key!r}")
    missing = {"t_s", "state", "meas_X", "ref_X"} - set(names)
    if missing:
        raise FlightLogError(f"{path}: missing columns {sorted(missing)}")
    bad = next((i for i, r in enumerate(rows) if len(r) != len(names)), None)
    if bad is not None:
        raise FlightLogError(f"{path}: row {bad + 1} has {len(rows[bad])} fields, "
                             f"expected {len(names)}")  # fmt: skip
    try:
        return FlightData.from_rows(meta, names, rows)
    except ValueError as exc:
        raise FlightLogError(f"{path}: {exc}") from None
