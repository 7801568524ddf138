"""The one way benchmark scripts write their JSON (imported by scripts/bench_*.py)."""

from __future__ import annotations

import json
import platform
import sys
from pathlib import Path


def write_report(path: str | Path, report: dict) -> None:
    """Write ``report`` plus the machine it ran on as JSON, and say where."""
    path = Path(path)
    doc = {"machine": {"python": sys.version.split()[0], "platform": platform.platform()}}
    doc.update(report)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {path}")
