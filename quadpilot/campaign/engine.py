"""Run a campaign on Dask: an embedded LocalCluster by default, or an existing scheduler.

The client (this process) loads or designs the gains, lists the cases, skips
those already in the table (``--resume``), ships the gains and airframe to
every worker once, registers the ``WarmUp`` plugin (numba compiles once per
worker), submits the cases in batches and writes each finished batch as it
arrives, with a progress bar and ETA.  Workers need only quadpilot installed:
every input a case needs travels with it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
import signal
import threading
from collections.abc import Callable
from pathlib import Path

import dask
from distributed import Client, LocalCluster, as_completed
from tqdm import tqdm

from quadpilot.model.airframe import Airframe, AirframeError, load_airframe

from .cases import Case, generate_cases
from .designs import Design, resolve_designs
from .results import ResultStore, table_schema
from .runner import WarmUp, run_batch, worker_report
from .spec import CampaignSpec, SpecError

BATCHES_PER_WORKER = 4  # enough for load balancing and little work lost on a kill
MAX_BATCH_CASES = 64  # a batch of 30 s flights is then tens of seconds, not minutes
CONNECT_TIMEOUT_S = 10.0
WORKER_WAIT_S = 30.0
WORKER_CONFIG = {"distributed.worker.profile.enabled": False}


class CampaignError(RuntimeError):
    """A campaign that cannot start or go on (output directory, scheduler); one line."""


@dataclasses.dataclass(frozen=True)
class CampaignRun:
    cases: list[Case]  # every case of the spec, in order
    designs: list[Design]
    rows: dict[str, dict]  # key -> row, for every case of the spec
    flown: int  # cases flown by this run
    table_path: Path
    workers: dict[str, dict]  # worker address -> runner.worker_report (empty if none flew)


def auto_batch_size(n_cases: int, n_workers: int) -> int:
    return max(1, min(MAX_BATCH_CASES, math.ceil(n_cases / (BATCHES_PER_WORKER * n_workers))))


def run_campaign(
    spec: CampaignSpec,
    *,
    out_dir: Path,
    scheduler: str | None = None,
    n_workers: int | None = None,
    resume: bool = False,
    fmt: str = "parquet",
    batch_size: int | None = None,
    progress: bool = True,
) -> CampaignRun:
    """Fly every case of ``spec`` not yet in ``out_dir``'s table; see the module docstring."""
    out_dir = Path(out_dir)
    store = ResultStore(out_dir, fmt, table_schema(spec.metrics))
    other = store.other_format()
    if other:
        raise CampaignError(f"{out_dir} holds {other} results: pass --format {other}")
    if store.has_results() and not resume:
        raise CampaignError(
            f"{out_dir} already holds results: pass --resume to finish them, or another --out"
        )
    try:
        airframe = load_airframe(spec.airframe_path)
    except AirframeError as exc:
        raise SpecError(f"campaign spec {spec.path}: [campaign] airframe: {exc}") from None
    designs = resolve_designs(spec, airframe, out_dir / "designs")
    cases = generate_cases(spec, designs, airframe.content_hash())
    done = {row["key"] for row in store.rows()}
    todo = [c for c in cases if c.key not in done]
    workers: dict[str, dict] = {}
    if todo:
        with _client(scheduler, n_workers) as client, Fleet(client, designs, airframe) as fleet:
            with tqdm(total=len(todo), unit="case", desc=spec.name, disable=not progress) as bar:

                def save(rows: list[dict]) -> None:
                    store.write_part(rows)
                    bar.update(len(rows))

                fleet.fly(todo, spec, batch_size=batch_size, on_rows=save)
            workers = fleet.reports()
    table_path = store.consolidate([c.key for c in cases])
    keys = {c.key for c in cases}
    rows = {r["key"]: r for r in store.rows() if r["key"] in keys}
    return CampaignRun(cases, designs, rows, len(todo), table_path, workers)


class Fleet:
    """A client's workers, warmed up and holding a campaign's gains and airframe.

    A context manager: entering registers ``WarmUp`` (each worker compiles the
    kernels once) and ships the gains and airframe to every worker once;
    leaving unregisters the plugin, so a shared cluster is left as it was.
    """

    def __init__(self, client: Client, designs: list[Design], airframe: Airframe):
        self.client = client
        self._gains = {d.name: d.gains for d in designs}
        self._airframe = airframe

    def __enter__(self) -> Fleet:
        self._shipped = self.client.scatter(
            [self._gains, self._airframe], broadcast=True, hash=False
        )
        self.client.register_plugin(WarmUp(self._gains, self._airframe))
        return self

    def __exit__(self, *exc) -> None:
        self.client.unregister_worker_plugin(WarmUp.name)

    def fly(
        self,
        cases: list[Case],
        spec: CampaignSpec,
        *,
        batch_size: int | None,
        on_rows: Callable[[list[dict]], None],
    ) -> None:
        """Fly ``cases`` in batches; ``on_rows`` gets each batch's rows as it finishes."""
        slots = sum(self.client.nthreads().values())
        size = batch_size or auto_batch_size(len(cases), slots)
        gains_f, airframe_f = self._shipped
        futures = [
            self.client.submit(
                run_batch,
                cases[i : i + size],
                gains_f,
                airframe_f,
                spec.settle_s,
                spec.metrics,
                pure=False,
            )  # fmt: skip
            for i in range(0, len(cases), size)
        ]
        for _, rows in as_completed(futures, with_results=True):
            on_rows(rows)

    def reports(self) -> dict[str, dict]:
        """Per worker address: runner.worker_report (warm-up, kernels, cases flown)."""
        return self.client.run(worker_report)


@contextlib.contextmanager
def _sigint_ignored():
    """Processes started inside inherit SIGINT ignored (as a shell's background jobs do)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def local_cluster(n_workers: int | None) -> LocalCluster:
    """The embedded cluster: ``n_workers`` single-threaded worker processes (default: one
    per core), with Dask's statistical profiler off in them — it samples the flying
    thread's stack every 10 ms under the GIL, about a tenth of a flight's time."""
    n = n_workers or os.cpu_count() or 1
    with _sigint_ignored(), dask.config.set(WORKER_CONFIG):  # the nannies pass it on
        return LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
            silence_logs=logging.CRITICAL,  # a case's error reaches the client anyway
        )  # fmt: skip


@contextlib.contextmanager
def _client(scheduler: str | None, n_workers: int | None):
    """A client of ``scheduler``, or of a LocalCluster of ``n_workers`` processes."""
    if scheduler is None:
        cluster = local_cluster(n_workers)
        with cluster, Client(cluster) as client:
            yield client
        return
    try:
        client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:
        raise CampaignError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
    with client:
        try:
            client.wait_for_workers(1, timeout=WORKER_WAIT_S)
        except TimeoutError:
            raise CampaignError(
                f"no Dask worker joined the scheduler at {scheduler} in {WORKER_WAIT_S:g} s"
            ) from None
        yield client
