"""Benchmark the in-process closed loop: simulated seconds per wall second of
``simulate_closed_loop`` (spiral, 2 integrators, direct and attitude, with and
without the paper's noise, and the direct design with 100 ms of vision latency
fused at its capture time), and where one run's time goes.

The split comes from one cProfile run per case (cumulative time of the
estimator's update, fuse_due, predict and catch_up, ServoLaw.command, the
reference (plan target and shaping), Plant.advance, measure and the rest);
profiling slows Python calls, so the split is a share of the profiled run and
the speed column is from unprofiled runs (best of --repeats).  The machine's
load average is recorded with the results.

    python scripts/bench_closedloop.py [--out out/bench_closedloop.json] [--repeats 3]
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
import time

from benchjson import write_report

from quadpilot.closedloop import NoiseSettings, simulate_closed_loop
from quadpilot.design.pipeline import design_gains
from quadpilot.model import state as S
from quadpilot.model.airframe import load_airframe
from quadpilot.reference.spec import parse_trajectory

SIM_SECONDS = 20.0
WARMUP_SIM_SECONDS = 0.5  # compiles / loads the numba kernels before timing
NOISE_SEED = 0
LATENCY_S = 0.1
# Split categories: (source file suffix, function name) of the calls whose cumulative time counts.
PARTS = {
    "estimator": tuple(
        ("quadpilot/estimate/kalman.py", name)
        for name in ("update", "fuse_due", "predict", "catch_up")
    ),
    "servo": (("quadpilot/control/servo.py", "command"),),
    "reference": (
        ("quadpilot/reference/plan.py", "target"),
        ("quadpilot/reference/shaping.py", "shape"),
    ),
    "plant.advance": (("quadpilot/model/plant.py", "advance"),),
    "measure": (("quadpilot/closedloop.py", "measure"),),
}


def profile_split(run) -> dict[str, float]:
    """Seconds per PARTS category (and 'other') of one profiled run()."""
    profiler = cProfile.Profile()
    profiler.runcall(run)
    stats = pstats.Stats(profiler).stats
    total = sum(tt for (_, _, tt, _, _) in stats.values())  # (cc, nc, tt, ct, callers)
    split = {}
    for part, keys in PARTS.items():
        split[part] = sum(
            ct
            for (path, _, func), (_, _, _, ct, _) in stats.items()
            if any(path.endswith(suffix) and func == name for suffix, name in keys)
        )
    split["other"] = total - sum(split.values())
    split["total"] = total
    return split


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/bench_closedloop.json", help="JSON output file")
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats {args.repeats}: must be >= 1")

    airframe = load_airframe()
    cases = {}
    for interface in ("direct", "attitude"):
        gains = design_gains(airframe, interface=interface, n_integrators=2)
        trajectory = parse_trajectory("spiral", start_ned_m=gains.trim_x[S.POS])
        for noise_name in ("none", "paper"):
            noise = NoiseSettings.paper(gains, NOISE_SEED) if noise_name == "paper" else None
            cases[f"{interface} 2-int, noise {noise_name}"] = (gains, trajectory, noise, 0.0)
        if interface == "direct":
            name = f"direct 2-int, vision {LATENCY_S * 1e3:g} ms late"
            cases[name] = (gains, trajectory, None, LATENCY_S)

    results = {}
    load_before = os.getloadavg()
    for name, (gains, trajectory, noise, latency_s) in cases.items():

        def run(duration_s=SIM_SECONDS, gains=gains, trajectory=trajectory, noise=noise,
                latency_s=latency_s):  # fmt: skip
            simulate_closed_loop(gains, trajectory, duration_s=duration_s, airframe=airframe,
                                 noise=noise, vision_latency_s=latency_s)  # fmt: skip

        run(WARMUP_SIM_SECONDS)
        walls = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            run()
            walls.append(time.perf_counter() - t0)
        split = profile_split(run)
        results[name] = {
            "wall_s": min(walls),
            "sim_s_per_wall_s": SIM_SECONDS / min(walls),
            "profiled_split_s": split,
            "profiled_split_fraction": {
                k: v / split["total"] for k, v in split.items() if k != "total"
            },
        }

    parts = [*PARTS, "other"]
    width = max(len(n) for n in results)
    head = f"{'case'.ljust(width)}  {'wall s':>7}  {'sim s/wall s':>12}"
    print(head + "".join(f"  {p:>{max(len(p), 6)}}" for p in parts))
    for name, r in results.items():
        row = f"{name.ljust(width)}  {r['wall_s']:7.3f}  {r['sim_s_per_wall_s']:12.1f}"
        fractions = r["profiled_split_fraction"]
        print(row + "".join(f"  {fractions[p]:>{max(len(p), 6)}.1%}" for p in parts))
    load = {"before": load_before, "after": os.getloadavg()}
    print(f"\n{SIM_SECONDS:g} simulated s per run; split columns are shares of a cProfile run; "
          f"load average (1, 5, 15 min) {load['before'][0]:.2f} before, "
          f"{load['after'][0]:.2f} after")  # fmt: skip

    report = {
        "sim_seconds": SIM_SECONDS,
        "load_average": load,
        "repeats_best_of": args.repeats,
        "cases": results,
    }
    write_report(args.out, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
