"""Benchmark `quadpilot gains` as a user runs it: a fresh process, wall time.

Three cases, each the median (min, max) of --repeats runs in a fresh temporary
output folder: with reports into an empty folder (every design and report
written), again into the same folder (nothing changed: what a user sees after
editing nothing), and --no-report.  ``--source DIR`` times another checkout
(e.g. a snapshot of an older commit) with this interpreter, for a before/after
table in one run; the machine's load average is recorded.

    python scripts/bench_gains.py [--source DIR] [--repeats 3] [--out out/bench_gains.json]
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
    parser.add_argument("--source", type=Path, default=ROOT, help="checkout to time")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default="out/bench_gains.json")
    args = parser.parse_args(argv)
    source = args.source.resolve()
    with tempfile.TemporaryDirectory() as tmp:  # compile numba kernels, warm the disk cache
        run_once(source, Path(tmp), ["--no-report"])
    cases = {"reports, empty folder": [], "reports, unchanged folder": [], "--no-report": []}
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            cases["reports, empty folder"].append(run_once(source, Path(tmp), []))
            cases["reports, unchanged folder"].append(run_once(source, Path(tmp), []))
        with tempfile.TemporaryDirectory() as tmp:
            cases["--no-report"].append(run_once(source, Path(tmp), ["--no-report"]))
    load = os.getloadavg()
    print(f"quadpilot gains from {source} (load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f})")
    rows = {}
    for name, times in cases.items():
        med = statistics.median(times)
        rows[name] = {"median_s": med, "min_s": min(times), "max_s": max(times)}
        print(f"  {name:28s} {med:6.2f} s  (min {min(times):.2f}, max {max(times):.2f})")
    write_report(args.out, {"source": str(source), "repeats": args.repeats, "cases": rows,
                            "load_average": load})  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
