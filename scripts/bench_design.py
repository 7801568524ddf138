"""Benchmark `quadpilot gains` as a user runs it: a fresh process, wall time.

Three cases, each the median (min, max) of --repeats runs in a fresh temporary
output folder: with reports into an empty folder (every design and report
written), again into the same folder (nothing changed: what a user sees after
editing nothing), and --no-report.  Each ``--source DIR`` (repeatable) times
a checkout (e.g. a worktree of an older commit) with this interpreter, the
sources' runs interleaved, for a before/after table in one run; the
machine's load average is recorded.

    python scripts/bench_design.py [--source DIR] [--repeats 3] [--out out/bench_design.json]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchjson import write_report

ROOT = Path(__file__).resolve().parent.parent
GOAL_S = 2.0  # issue 18: the whole command, with reports


def run_once(source: Path, out: Path, extra: list[str]) -> float:
    env = {**os.environ, "PYTHONPATH": str(source)}
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "quadpilot", "gains", "--out", str(out), *extra],
        cwd=source, env=env, check=True, stdout=subprocess.DEVNULL,
    )  # fmt: skip
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", type=Path, action="append", default=[],
                        help="checkout to time, repeatable (default: this one)")  # fmt: skip
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default="out/bench_design.json")
    args = parser.parse_args(argv)
    sources = [s.resolve() for s in args.source] or [ROOT]
    for source in sources:  # compile numba kernels, warm the disk cache
        with tempfile.TemporaryDirectory() as tmp:
            run_once(source, Path(tmp), ["--no-report"])
    names = ("reports, empty folder", "reports, unchanged folder", "--no-report")
    cases = {source: {name: [] for name in names} for source in sources}
    for _ in range(args.repeats):
        for source in sources:  # interleaved: every source meets the same load
            times = cases[source]
            with tempfile.TemporaryDirectory() as tmp:
                times[names[0]].append(run_once(source, Path(tmp), []))
                times[names[1]].append(run_once(source, Path(tmp), []))
            with tempfile.TemporaryDirectory() as tmp:
                times[names[2]].append(run_once(source, Path(tmp), ["--no-report"]))
    load = os.getloadavg()
    print(f"quadpilot gains (load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}, "
          f"{os.cpu_count()} cores; goal {GOAL_S:g} s)")  # fmt: skip
    report = {}
    for source, by_case in cases.items():
        print(f"  {source}")
        rows = report[str(source)] = {}
        for name, times in by_case.items():
            med = statistics.median(times)
            rows[name] = {"median_s": med, "min_s": min(times), "max_s": max(times)}
            print(f"    {name:28s} {med:6.2f} s  (min {min(times):.2f}, max {max(times):.2f})")
    write_report(args.out, {"repeats": args.repeats, "goal_s": GOAL_S, "sources": report})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
