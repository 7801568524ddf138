"""The one way benchmark scripts write their JSON (imported by scripts/bench_*.py).

Every report records the machine and its load: the 1, 5 and 15 minute load
averages when the report is written (the 5- and 15-minute figures cover a
run of a few minutes) against the number of cores, so a ratio measured on a
busy machine says so.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path


def machine() -> dict:
    return {"python": sys.version.split()[0], "platform": platform.platform(),
            "cpus": os.cpu_count(), "loadavg_1_5_15_min": list(os.getloadavg())}  # fmt: skip


def write_report(path: str | Path, report: dict) -> None:
    """Write ``report`` plus the machine it ran on and its load as JSON, and say where."""
    path = Path(path)
    doc = {"machine": machine()}
    doc.update(report)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {path}")


def repeat_s(repeats: int, fn) -> dict:
    """Wall times of ``repeats`` runs of fn(): median, min and max (s).  The median is
    the figure to quote; min and max show how much the machine's load moved it."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return {"median": statistics.median(times), "min": min(times), "max": max(times)}
