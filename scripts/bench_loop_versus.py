"""The flight loop against an older checkout: each checkout's own ``bench_loop.py`` run
in turn, OLD, NEW, OLD, NEW, ..., so both meet the same machine load.

Each run is that checkout's benchmark with this interpreter (PYTHONPATH = the
checkout), so each measures its own loop against its own bare pymavlink echo
in one process pair; the figures compared are the ones both versions define
alike: the tick's compute with one BLAS thread (median, p99 µs) and, per rate
and wait, the latency the loop adds over the echo at the median (ms) and the
ratio of their p99s.  Medians over the runs, with min and max.  The older
benchmark leaves missed ticks out of its percentiles (the newer counts each
as one full period), so the p99 ratio is compared with the misses printed.

Prints a table and writes out/bench_loop_versus.json with the machine's load.
Usage:
    python scripts/bench_loop_versus.py OLD_CHECKOUT [--runs 3] [--ticks 2500]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

from benchjson import machine, write_report

ROOT = Path(__file__).resolve().parents[1]
RATE_HZ = "250"  # the sustained-rate part of each run: one rate only


def run_once(checkout: Path, ticks: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    done = subprocess.run(
        [sys.executable, "scripts/bench_loop.py", "--ticks", str(ticks), "--rates", RATE_HZ],
        cwd=checkout, env=env, capture_output=True, text=True,
    )  # fmt: skip
    if done.returncode != 0:
        raise SystemExit(f"bench_loop in {checkout} exited {done.returncode}: {done.stderr}")
    doc = json.loads((checkout / "out" / "bench_loop.json").read_text())
    compute = next(c for c in doc["compute"] if c["threads"] == 1)
    out = {"compute_median_us": compute["median_us"], "compute_p99_us": compute["p99_us"],
           "load_1min": os.getloadavg()[0]}  # fmt: skip
    for r in doc["latency"]:
        key = f"{r['rate_hz']:g}Hz-{r['wait']}"
        out[key] = {
            "added_median_ms": r["added_median_ms"], "p99_ratio": r["p99_ratio"],
            "loop_missed": r["loop"]["missed"], "echo_missed": r["echo"].get("missed"),
        }  # fmt: skip
    return out


def _spread(values: list[float]) -> dict:
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def summarize(runs: list[dict]) -> dict:
    out = {k: _spread([r[k] for r in runs]) for k in ("compute_median_us", "compute_p99_us")}
    for key in [k for k in runs[0] if "Hz-" in k]:
        out[key] = {f: _spread([r[key][f] for r in runs]) for f in ("added_median_ms", "p99_ratio")}
        out[key]["loop_missed"] = [r[key]["loop_missed"] for r in runs]
        out[key]["echo_missed"] = [r[key]["echo_missed"] for r in runs]
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("old", type=Path, help="the older checkout (e.g. a git worktree)")
    parser.add_argument("--runs", type=int, default=3, help="runs per checkout (default: 3)")
    parser.add_argument("--ticks", type=int, default=2500, help="ticks per latency run")
    args = parser.parse_args()
    if not (args.old / "scripts" / "bench_loop.py").is_file():
        parser.error(f"{args.old}: no scripts/bench_loop.py (not a quadpilot checkout)")
    if args.runs < 1 or args.ticks < 1:
        parser.error("--runs and --ticks must be positive")
    sources = {"old": args.old.resolve(), "new": ROOT}
    runs: dict[str, list[dict]] = {name: [] for name in sources}
    load_before = machine()["loadavg_1_5_15_min"]
    for _ in range(args.runs):
        for name, checkout in sources.items():
            runs[name].append(run_once(checkout, args.ticks))
            print(f"{name} run {len(runs[name])}: {json.dumps(runs[name][-1])}", flush=True)
    summary = {name: summarize(r) for name, r in runs.items()}
    print(f"{'figure':32s} {'old median (min..max)':>26s} {'new median (min..max)':>26s}")
    for key in summary["new"]:
        figures = summary["new"][key] if "Hz-" in key else {"": summary["new"][key]}
        for field in figures:
            if field.endswith("missed"):
                continue
            o = summary["old"][key][field] if field else summary["old"][key]
            n = figures[field]
            label = f"{key} {field}".strip()
            print(f"{label:32s} {o['median']:10.3f} ({o['min']:.3f}..{o['max']:.3f})"
                  f" {n['median']:10.3f} ({n['min']:.3f}..{n['max']:.3f})")  # fmt: skip
    write_report("out/bench_loop_versus.json", {
        "old": str(sources["old"]), "load_before": load_before, "runs": runs,
        "summary": summary,
    })  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
