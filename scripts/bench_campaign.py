"""Benchmark robustness campaigns: cases per second on a LocalCluster of 1 and 2
workers, the overhead per case against the same flights in one plain loop in
this process, the speed-up at 2 workers, and how many flights of --duration
seconds fit in one core-hour.

The cases are random mass/inertia scales and noise seeds under the paper's
noise on the default direct design.  The clusters are the campaign's own
(``engine.local_cluster``).  Each repeat runs the plain loop, then
1 worker, then 2, so all three meet the same machine load; the best of the
repeats counts.  Campaign times are from the first submitted batch to the last
row (the cluster's start-up and the workers' numba warm-up are reported
apart); the rows must equal the plain loop's.  Overhead per case is
(workers × fly time − loop time) / loop time: at 1 worker it is what Dask,
batching and shipping rows cost; at 2 it also holds the two workers'
contention for the machine's cores.  The load average before and
after goes in the JSON, since this machine is shared.

    python scripts/bench_campaign.py [--cases 40] [--duration 30] [--repeats 2]
                                     [--out out/bench_campaign.json]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from benchjson import write_report
from distributed import Client

from quadpilot.campaign.cases import generate_cases
from quadpilot.campaign.designs import resolve_designs
from quadpilot.campaign.engine import Fleet, local_cluster
from quadpilot.campaign.runner import WarmUp, run_case
from quadpilot.campaign.spec import load_spec
from quadpilot.model.airframe import load_airframe

ROOT = Path(__file__).resolve().parents[1]
WORKER_COUNTS = (1, 2)
SPEC = """
[campaign]
name = "bench"
settle_s = {settle}
draws = {cases}
seed = 1

[designs.ours]
gains = "{gains}"

[factors]
mass_scale = {{ uniform = [0.8, 1.2] }}
inertia_scale = {{ uniform = [0.8, 1.2] }}
noise = "paper"
seed = {{ integers = [0, 9999] }}
duration_s = {duration}

[thresholds]
steady_rms_error_m = 0.02
"""


def plain_loop(cases, designs, airframe, spec) -> tuple[float, list[dict]]:
    gains = {d.name: d.gains for d in designs}
    start = time.perf_counter()
    rows = [run_case(c, gains[c.design], airframe, spec.settle_s, spec.metrics) for c in cases]
    return time.perf_counter() - start, rows


def on_cluster(n_workers, cases, designs, airframe, spec) -> dict:
    start = time.perf_counter()
    with local_cluster(n_workers) as cluster, Client(cluster) as client:
        up = time.perf_counter()
        with Fleet(client, designs, airframe) as fleet:
            warm = time.perf_counter()
            rows: list[dict] = []
            fleet.fly(cases, spec, batch_size=None, on_rows=rows.extend)
            flown = time.perf_counter()
    return {
        "cluster_start_s": up - start,
        "warmup_s": warm - up,
        "fly_s": flown - warm,
        "rows": rows,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", type=int, default=40)
    parser.add_argument("--duration", type=float, default=30.0, help="flight length, s")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--out", default="out/bench_campaign.json")
    args = parser.parse_args()
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        spec_path = Path(tmp) / "bench.toml"
        spec_path.write_text(
            SPEC.format(
                settle=min(10.0, args.duration / 2),
                cases=args.cases,
                duration=args.duration,
                gains=ROOT / "gains" / "direct-2int.json",
            )  # fmt: skip
        )
        spec = load_spec(spec_path)
        airframe = load_airframe()
        designs = resolve_designs(spec, airframe, Path(tmp))
    cases = generate_cases(spec, designs, airframe.content_hash())
    WarmUp({d.name: d.gains for d in designs}, airframe).setup(worker=None)
    best: dict[str, dict] = {}
    for _ in range(args.repeats):
        loop_s, loop_rows = plain_loop(cases, designs, airframe, spec)
        if "loop" not in best or loop_s < best["loop"]["fly_s"]:
            best["loop"] = {"fly_s": loop_s}
        expected = {r["key"]: r for r in loop_rows}
        for n in WORKER_COUNTS:
            run = on_cluster(n, cases, designs, airframe, spec)
            if {r["key"]: r for r in run.pop("rows")} != expected:
                print(f"{n} worker(s): rows differ from the plain loop's", file=sys.stderr)
                return 1
            if f"{n}w" not in best or run["fly_s"] < best[f"{n}w"]["fly_s"]:
                best[f"{n}w"] = run
    loop_s = best["loop"]["fly_s"]
    per_case_s = loop_s / len(cases)
    report = {
        "cases": len(cases),
        "flight_s": args.duration,
        "repeats": args.repeats,
        "cpu_count": os.cpu_count(),
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        "plain_loop": {"s": loop_s, "s_per_case": per_case_s, "cases_per_s": 1 / per_case_s},
        "flights_per_core_hour": 3600.0 / per_case_s,
    }
    rows = [("plain loop", loop_s, len(cases) / loop_s, None, None, None)]
    for n in WORKER_COUNTS:
        run = best[f"{n}w"]
        overhead = (run["fly_s"] * n - loop_s) / loop_s  # per case, per worker-second
        report[f"workers_{n}"] = {
            **run,
            "cases_per_s": len(cases) / run["fly_s"],
            "overhead_per_case": overhead,
            "speedup_vs_loop": loop_s / run["fly_s"],
        }
        rows.append((f"{n} worker(s)", run["fly_s"], len(cases) / run["fly_s"], overhead,
                     run["cluster_start_s"], run["warmup_s"]))  # fmt: skip
    report["speedup_2_vs_1_workers"] = best["1w"]["fly_s"] / best["2w"]["fly_s"]
    print(f"{len(cases)} cases of a {args.duration:g} s flight; load average "
          f"{load_before[0]:.2f} before, {report['load_average_after'][0]:.2f} after")  # fmt: skip
    print(f"{'':14}{'fly s':>8}{'cases/s':>9}{'overhead':>10}{'start s':>9}{'warm-up s':>11}")
    for name, s, rate, overhead, up, warm in rows:
        cells = [f"{s:8.2f}", f"{rate:9.2f}"]
        cells += ["" if overhead is None else f"{overhead:10.1%}"]
        cells += ["" if up is None else f"{up:9.2f}", "" if warm is None else f"{warm:11.2f}"]
        print(f"{name:14}" + "".join(cells))
    print(f"speed-up 2 vs 1 workers: {report['speedup_2_vs_1_workers']:.2f}x; "
          f"{report['flights_per_core_hour']:.0f} flights of {args.duration:g} s "
          "per core-hour")  # fmt: skip
    write_report(args.out, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
