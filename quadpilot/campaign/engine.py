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
import math
import os
from pathlib import Path

from distributed import Client, LocalCluster, as_completed
from tqdm import tqdm

from quadpilot.model.airframe import load_airframe

from .cases import Case, generate_cases
from .designs import Design, resolve_designs
from .results import ResultStore, table_schema
from .runner import WarmUp, run_batch, worker_report
from .spec import CampaignSpec

BATCHES_PER_WORKER = 4  # enough for load balancing and little work lost on a kill
MAX_BATCH_CASES = 64  # a batch of 30 s flights is then tens of seconds, not minutes
CONNECT_TIMEOUT_S = 10.0
WORKER_WAIT_S = 30.0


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
    airframe = load_airframe(spec.airframe_path)
    designs = resolve_designs(spec, airframe, out_dir / "designs")
    cases = generate_cases(spec, designs, airframe.content_hash())
    done = {row["key"] for row in store.rows()}
    todo = [c for c in cases if c.key not in done]
    workers: dict[str, dict] = {}
    if todo:
        gains = {d.name: d.gains for d in designs}
        with _client(scheduler, n_workers) as client:
            slots = sum(client.nthreads().values())
            size = batch_size or auto_batch_size(len(todo), slots)
            client.register_plugin(WarmUp(gains, airframe))
            try:
                gains_f, airframe_f = client.scatter([gains, airframe], broadcast=True, hash=False)
                futures = [
                    client.submit(
                        run_batch,
                        todo[i : i + size],
                        gains_f,
                        airframe_f,
                        spec.settle_s,
                        spec.metrics,
                        pure=False,
                    )  # fmt: skip
                    for i in range(0, len(todo), size)
                ]
                with tqdm(
                    total=len(todo), unit="case", desc=spec.name, disable=not progress
                ) as bar:
                    for _, rows in as_completed(futures, with_results=True):
                        store.write_part(rows)
                        bar.update(len(rows))
                workers = client.run(worker_report)
            finally:
                client.unregister_worker_plugin(WarmUp.name)
    table_path = store.consolidate([c.key for c in cases])
    keys = {c.key for c in cases}
    rows = {r["key"]: r for r in store.rows() if r["key"] in keys}
    return CampaignRun(cases, designs, rows, len(todo), table_path, workers)


@contextlib.contextmanager
def _client(scheduler: str | None, n_workers: int | None):
    """A client of ``scheduler``, or of a LocalCluster of ``n_workers`` processes."""
    if scheduler is None:
        n = n_workers or os.cpu_count() or 1
        with (
            LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None
            ) as cluster,
            Client(cluster) as client,
        ):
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
