"""Run the real-time tier again and again while another process keeps one core busy.

The real-time tests (start-up races, lost ACKs, timing jitter) must pass run
after run on a loaded machine, not once on a quiet one.  This starts a
busy-loop process pinned to the last core, runs ``pytest`` on the given test
files --runs times in a row (stopping at the first failing run), and prints
each run's outcome, wall time and load average; the busy process is stopped
at the end whatever happens.  Writes out/soak_realtime.json.

    python scripts/soak_realtime.py [--runs 10] [--load-cores 1]
                                    [TEST ...]   (default: tests/test_realtime_flights.py)
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

from benchjson import write_report

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_TESTS = ("tests/test_realtime_flights.py",)
_BUSY = "import os, sys; os.sched_setaffinity(0, {int(sys.argv[1])})\nwhile True: pass"


def busy_processes(cores: int) -> list[subprocess.Popen]:
    """One spinning process per core, pinned to the last ``cores`` cores."""
    last = os.cpu_count() - 1
    return [subprocess.Popen([sys.executable, "-c", _BUSY, str(last - k)]) for k in range(cores)]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("tests", nargs="*", default=list(DEFAULT_TESTS))
    parser.add_argument("--runs", type=int, default=10, help="runs in a row (default: 10)")
    parser.add_argument("--load-cores", type=int, default=1,
                        help="cores kept busy meanwhile (default: 1)")  # fmt: skip
    args = parser.parse_args()
    if args.runs < 1:
        parser.error("--runs must be at least 1")
    if not 0 <= args.load_cores < os.cpu_count():
        parser.error(f"--load-cores must be in 0..{os.cpu_count() - 1}")
    busy = busy_processes(args.load_cores)
    runs = []
    try:
        for k in range(args.runs):
            start = time.monotonic()
            done = subprocess.run(
                [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *args.tests],
                cwd=ROOT, capture_output=True, text=True,
            )  # fmt: skip
            run = {"run": k + 1, "exit": done.returncode, "wall_s": time.monotonic() - start,
                   "load_1min": os.getloadavg()[0],
                   "summary": (done.stdout.strip().splitlines() or [""])[-1]}  # fmt: skip
            runs.append(run)
            print(f"run {run['run']}: exit {run['exit']} in {run['wall_s']:.0f} s, "
                  f"load {run['load_1min']:.1f}: {run['summary']}", flush=True)  # fmt: skip
            if done.returncode != 0:
                print(done.stdout[-4000:], file=sys.stderr)
                break
    finally:
        for proc in busy:
            proc.kill()
            proc.wait()
    passed = sum(r["exit"] == 0 for r in runs)
    print(f"{passed} of {args.runs} runs passed in a row with {args.load_cores} core(s) busy")
    write_report("out/soak_realtime.json", {"tests": args.tests, "load_cores": args.load_cores,
                                            "runs": runs, "passed_in_a_row": passed})  # fmt: skip
    return 0 if passed == args.runs else 1


if __name__ == "__main__":
    sys.exit(main())
