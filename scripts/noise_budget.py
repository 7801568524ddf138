"""The linear noise budget of gain files: rms position error under the paper's noise.

For each design, the stationary rms |p - p_ref| of the linear closed loop
(plant, Kalman filter, servo at the loop rate) against the noise model in
its gain file, split by source (quadpilot.design.noise_budget).  It shows
what a design can reach at best under ``--noise paper`` before any
nonlinear run, and where the error comes from.  Prints a table and writes
out/noise_budget.json.

    python scripts/noise_budget.py [FILE ...]   (default: gains/*.json)
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from benchjson import write_report

from quadpilot.design.noise_budget import gust_budget_by_channel, noise_budget
from quadpilot.gainfile import GainFileError, load_gains

CM_PER_M = 100.0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("files", nargs="*", type=Path, help="gain files (default: gains/*.json)")
    p.add_argument("--channels", action="store_true",
                   help="also split the gust part by gust channel (u v w P Q R)")  # fmt: skip
    args = p.parse_args()
    files = args.files or sorted(Path("gains").glob("*.json"))
    rows = {}
    for path in files:  # all first, so a bad file stops the run before any table
        try:
            gains = load_gains(path)
            rows[path.stem] = dataclasses.asdict(noise_budget(gains))
            if args.channels:
                rows[path.stem]["gust_channels"] = gust_budget_by_channel(gains)
        except GainFileError as exc:
            p.error(str(exc))
        except ValueError as exc:  # a loop with no steady state
            p.error(f"{path}: {exc}")
    print("rms position error (cm), linear closed loop, the gain file's noise model")
    print(f"  {'design':24s} {'total':>6s} {'gusts':>6s} {'sensors':>8s} "
          f"{'gusts, true state':>18s}")  # fmt: skip
    for name, row in rows.items():
        cm = {k: v * CM_PER_M for k, v in row.items() if k.endswith("_m")}
        print(f"  {name:24s} {cm['total_m']:6.2f} {cm['gusts_m']:6.2f} "
              f"{cm['sensors_m']:8.2f} {cm['gusts_perfect_state_m']:18.2f}")  # fmt: skip
    if args.channels:
        print("\ngust part by channel, rms cm (kalman filter in the loop)")
        print(f"  {'design':24s} " + " ".join(f"{c:>6s}" for c in ("u", "v", "w", "P", "Q", "R")))
        for name, row in rows.items():
            ch = row["gust_channels"]
            print(f"  {name:24s} " + " ".join(f"{ch[c]['rms_m'] * CM_PER_M:6.2f}" for c in ch))
    write_report("out/noise_budget.json", {"budget_m": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
