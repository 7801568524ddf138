"""What a worker does: a case's factors → one closed-loop flight → one table row.

``flight_arguments`` is the one place a factor becomes part of a flight; a new
factor is one line there and one in ``spec.FACTORS``.  ``WarmUp`` compiles the
numba kernels (or loads them from numba's cache) once per worker process,
before its first case, by flying every design for two ticks.
"""

from __future__ import annotations

import os
import sys
import time

from distributed import WorkerPlugin, get_worker
from numba.core.registry import CPUDispatcher

from quadpilot.closedloop import NoiseSettings, simulate_closed_loop
from quadpilot.gainfile import Gains
from quadpilot.metrics import MetricsError
from quadpilot.model import state as S
from quadpilot.model.airframe import Airframe
from quadpilot.reference.spec import parse_trajectory

from .cases import Case
from .results import ERROR_COLUMN, metric_values

WARMUP_TICKS = 2


def flight_arguments(factors: dict, gains: Gains, airframe: Airframe) -> dict:
    """``simulate_closed_loop``'s keywords (besides the gains) for one case's factors."""
    noise = None
    if factors["noise"] == "paper":
        noise = NoiseSettings.paper(gains, factors["seed"], factors["gust_scale"])
    return {
        "trajectory": factors["trajectory"],  # anchored at the start, as simulate does
        "duration_s": factors["duration_s"],
        "airframe": airframe.scaled(mass=factors["mass_scale"], inertia=factors["inertia_scale"]),
        "noise": noise,
    }


def run_case(
    case: Case, gains: Gains, airframe: Airframe, settle_s: float | None, metrics: tuple[str, ...]
) -> dict:
    """One flight's row: ids, factors, kept metrics, and the error if it diverged."""
    row = {"key": case.key, "design": case.design, "gains_sha256": case.gains_sha256}
    row.update(case.factors)
    record = simulate_closed_loop(gains, **flight_arguments(case.factors, gains, airframe))
    if not record.tracked_to_end:  # the autopilot's supervisor ended the flight: a failure
        ended = record.transitions[-1]
        return {
            **row,
            **metric_values(None, metrics),
            ERROR_COLUMN: f"t = {ended.t_s:.2f} s: {ended.reason}",
        }
    try:
        flown = record.metrics(settle_s=settle_s)
        error = None
    except MetricsError as exc:  # a state went non-finite: the vehicle is lost
        flown, error = None, str(exc)
    row.update(metric_values(flown, metrics))
    row[ERROR_COLUMN] = error
    return row


def run_batch(
    cases: list[Case],
    designs: dict[str, Gains],
    airframe: Airframe,
    settle_s: float | None,
    metrics: tuple[str, ...],
) -> list[dict]:
    """A Dask task: the cases one after another on this worker; counts them on its WarmUp."""
    rows = [run_case(c, designs[c.design], airframe, settle_s, metrics) for c in cases]
    get_worker().plugins[WarmUp.name].cases += len(rows)
    return rows


def compiled_kernels() -> int:
    """Signatures compiled or loaded from the cache by numba in this process, all kernels."""

    seen: set[int] = set()
    total = 0
    for name, module in list(sys.modules.items()):
        if not name.startswith("quadpilot") or module is None:
            continue
        for value in vars(module).values():
            if isinstance(value, CPUDispatcher) and id(value) not in seen:
                seen.add(id(value))
                total += len(value.signatures)
    return total


class WarmUp(WorkerPlugin):
    """Per worker: fly each design with and without noise for two ticks, then count cases."""

    name = "quadpilot-campaign-warmup"

    def __init__(self, designs: dict[str, Gains], airframe: Airframe):
        self.designs = designs
        self.airframe = airframe
        self.cases = 0
        self.warmup_s = None
        self.kernels_after_warmup = None

    def setup(self, worker) -> None:
        start = time.perf_counter()
        for gains in self.designs.values():
            for noise in (None, NoiseSettings.paper(gains)):
                simulate_closed_loop(
                    gains,
                    parse_trajectory("hold", gains.trim_x[S.POS]),
                    duration_s=WARMUP_TICKS * gains.dt_s,
                    airframe=self.airframe,
                    noise=noise,
                )
        self.warmup_s = time.perf_counter() - start
        self.kernels_after_warmup = compiled_kernels()


def worker_report(dask_worker) -> dict:
    """What one worker did (run with Client.run): pid, warm-up, kernels, cases."""
    plugin = dask_worker.plugins[WarmUp.name]
    return {
        "pid": os.getpid(),
        "warmup_s": plugin.warmup_s,
        "kernels_after_warmup": plugin.kernels_after_warmup,
        "kernels_now": compiled_kernels(),
        "cases": plugin.cases,
    }
