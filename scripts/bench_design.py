"""Benchmark the design pipeline: wall time to regenerate each of the 8 designs that
``quadpilot gains`` writes (direct/attitude x 0/1/2 integrators, plus 2-int heading).

Median of --repeats runs per design (after one warm-up design so imports and
numba compilation are not counted), and the total of the medians; "design" is
``design_gains`` alone, "+ write" adds ``save_gains`` to a temporary folder.

    python scripts/bench_design.py [--out out/bench_design.json] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from benchjson import write_report

from quadpilot.design.pipeline import design_gains, design_name
from quadpilot.designs import design_specs
from quadpilot.gainfile import save_gains
from quadpilot.model.airframe import load_airframe


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/bench_design.json", help="JSON output file")
    parser.add_argument("--repeats", type=int, default=3, help="median of this many runs")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats {args.repeats}: must be >= 1")

    airframe = load_airframe()
    # The same design list `quadpilot gains` (all defaults) regenerates.
    todo = design_specs()
    design_gains(airframe)  # warm-up
    seconds: dict[str, float] = {}
    with_write: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for interface, n, heading, model in todo:
            name = design_name(interface, n, heading, model)
            times, write_times = [], []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                gains = design_gains(
                    airframe, interface=interface, n_integrators=n, heading=heading, model=model
                )
                t1 = time.perf_counter()
                save_gains(gains, Path(tmp) / f"{name}.json")
                times.append(t1 - t0)
                write_times.append(time.perf_counter() - t0)
            seconds[name] = statistics.median(times)
            with_write[name] = statistics.median(write_times)
    total = sum(seconds.values())
    total_write = sum(with_write.values())

    width = max(len(name) for name in seconds)
    print(f"{'design'.ljust(width)}  {'design ms':>10}  {'+ write ms':>10}")
    for name, s in seconds.items():
        print(f"{name.ljust(width)}  {s * 1e3:10.1f}  {with_write[name] * 1e3:10.1f}")
    print(f"{'total'.ljust(width)}  {total * 1e3:10.1f}  {total_write * 1e3:10.1f}")

    report = {
        "repeats_median_of": args.repeats,
        "design_seconds": seconds,
        "total_seconds": total,
        "design_and_write_seconds": with_write,
        "total_design_and_write_seconds": total_write,
    }
    write_report(args.out, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
