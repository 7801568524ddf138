"""What a worker does: a case's factors → one closed-loop flight → one table row.

``flight_arguments`` is the one place a factor becomes part of a flight; a new
factor is one line there and one in ``spec.FACTORS``.  ``WarmUp`` compiles the
numba kernels (or loads them from numba's cache) once per worker process,
before its first case, by flying every design for two ticks along each path
that calls a kernel with its own argument types.
"""

from __future__ import annotations

import itertools
import math
import os
import sys
import time

from distributed import WorkerPlugin, get_worker
from numba.core.registry import CPUDispatcher

from quadpilot.closedloop import STARTS, NoiseSettings, simulate_closed_loop
from quadpilot.gainfile import Gains
from quadpilot.metrics import MetricsError
from quadpilot.model import state as S
from quadpilot.model.airframe import Airframe
from quadpilot.model.fc_loop import builtin
from quadpilot.reference.plan import Takeoff
from quadpilot.reference.spec import parse_trajectory

from .cases import Case
from .results import ERROR_COLUMN, metric_values
from .spec import NO_FC_LOOP

WARMUP_TICKS = 2


def flight_arguments(factors: dict, gains: Gains, airframe: Airframe) -> dict:
    """``simulate_closed_loop``'s keywords (besides the gains) for one case's factors,
    built as ``quadpilot simulate`` builds them from its options."""
    noise = None
    if factors["noise"] == "paper":
        noise = NoiseSettings.paper(gains, factors["seed"], factors["gust_scale"])
    vehicle = airframe.scaled(mass=factors["mass_scale"], inertia=factors["inertia_scale"])
    fc_loop = None if factors["fc_loop"] == NO_FC_LOOP else builtin(factors["fc_loop"], vehicle)
    return {
        "trajectory": factors["trajectory"],  # anchored at the start, as simulate does
        "duration_s": factors["duration_s"],
        "airframe": vehicle,
        "noise": noise,
        "start": factors["start"],
        "start_yaw_rad": math.radians(factors["start_heading_deg"]),
        "takeoff": Takeoff(altitude_m=factors["takeoff_alt_m"]),
        "vision_latency_s": factors["vision_latency_ms"] * 1e-3,
        "latency_compensation": factors["latency_compensation"],
        "fc_loop": fc_loop,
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
    if error is None and case.factors["start"] == "ground" and not record.landed:
        error = f"no touchdown within {math.ceil(record.t_s[-1])} s of flight"  # as simulate says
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
    """Per worker: fly each design for two ticks along each kernel path, then count cases."""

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
            # Each path that types a kernel call its own way: the noise's gusts, the
            # ground's contact, the trim flown while the first vision is late.
            for noise, start_at, latency_s in itertools.product(
                (None, NoiseSettings.paper(gains)), STARTS, (0.0, gains.dt_s)
            ):
                simulate_closed_loop(
                    gains,
                    parse_trajectory("hold", gains.trim_x[S.POS]),
                    duration_s=WARMUP_TICKS * gains.dt_s,
                    airframe=self.airframe,
                    noise=noise,
                    start=start_at,
                    vision_latency_s=latency_s,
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
