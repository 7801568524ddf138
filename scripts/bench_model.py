"""Benchmark the model: one dynamics evaluation, one RK4 step, and the real-time factor
of ``Plant.advance`` at 1 kHz physics for several chunk sizes (direct and attitude).

Floor: at least 50x real time at 1 kHz physics on one core.  What
limits small chunks is the Python -> numba call (argument unboxing, the
PhysicsParams tuple, array allocation), not the compiled step itself; the
"compiled loop" rows show the step's own cost.  Everything is measured in the
same run so the ratios compare like with like.

    python scripts/bench_model.py [--out out/bench_model.json] [--repeats 5]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from benchjson import write_report
from numba import njit

from quadpilot.model.airframe import load_airframe
from quadpilot.model.dynamics import N_DISTURBANCES, rk4_step, state_derivative
from quadpilot.model.plant import DEFAULT_PHYSICS_DT_S, Plant, _advance_motor
from quadpilot.model.trim import hover_trim

FLOOR_REAL_TIME_FACTOR = 50.0
CHUNK_STEPS = (1, 4, 10, 1000)
SIM_SECONDS = 2.0  # simulated time per real-time-factor measurement
CALLS = 20_000  # calls per per-call measurement


@njit(cache=True)
def _derivative_loop(x, eta_cmd, disturbance, p, n):
    """n evaluations inside compiled code (the sum keeps the work from being optimized away)."""
    acc = 0.0
    for _ in range(n):
        acc += state_derivative(x, eta_cmd, disturbance, p)[9]
    return acc


@njit(cache=True)
def _rk4_loop(x, eta_cmd, disturbance, p, dt_s, n):
    for _ in range(n):
        x = rk4_step(x, eta_cmd, disturbance, p, dt_s)
    return x


def best_of(repeats: int, fn) -> float:
    """Smallest wall time of ``repeats`` runs of fn() (s)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def per_call_us(repeats: int, fn, n: int) -> float:
    def loop():
        for _ in range(n):
            fn()

    return best_of(repeats, loop) / n * 1e6


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/bench_model.json", help="JSON output file")
    parser.add_argument("--repeats", type=int, default=5, help="best of this many runs")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats {args.repeats}: must be >= 1")

    plant = Plant.from_airframe(load_airframe())
    dt = DEFAULT_PHYSICS_DT_S
    trims = {iface: hover_trim(plant, iface) for iface in ("direct", "attitude")}
    x = trims["direct"].x
    eta_cmd = plant.direct.motor_commands(trims["direct"].u)
    d = np.zeros(N_DISTURBANCES)
    p = plant.physics

    # Warm up: compile (or load from cache) every kernel before timing.
    state_derivative(x, eta_cmd, d, p)
    rk4_step(x, eta_cmd, d, p, dt)
    _derivative_loop(x, eta_cmd, d, p, 1)
    _rk4_loop(x, eta_cmd, d, p, dt, 1)
    for iface, t in trims.items():
        plant.advance(iface, t.x, t.u, dt)

    r = args.repeats
    rows: list[tuple[str, float, str]] = []
    deriv_py = per_call_us(r, lambda: state_derivative(x, eta_cmd, d, p), CALLS)
    deriv_jit = best_of(r, lambda: _derivative_loop(x, eta_cmd, d, p, CALLS)) / CALLS * 1e6
    rk4_py = per_call_us(r, lambda: rk4_step(x, eta_cmd, d, p, dt), CALLS)
    rk4_jit = best_of(r, lambda: _rk4_loop(x, eta_cmd, d, p, dt, CALLS)) / CALLS * 1e6
    u_direct = trims["direct"].u
    kernel_py = per_call_us(r, lambda: _advance_motor(x, eta_cmd, d, p, dt, 1), CALLS)
    advance_py = per_call_us(r, lambda: plant.advance("direct", x, u_direct, dt, dt), CALLS)
    rows += [
        ("dynamics evaluation, called from Python", deriv_py, "us"),
        ("dynamics evaluation, inside a compiled loop", deriv_jit, "us"),
        ("RK4 step, called from Python", rk4_py, "us"),
        ("RK4 step, inside a compiled loop", rk4_jit, "us"),
        ("advance kernel (1 step), called from Python", kernel_py, "us"),
        ("Plant.advance direct (1 step), per call", advance_py, "us"),
    ]

    n_total = round(SIM_SECONDS / dt)
    rtf: dict[str, dict[str, float]] = {}
    for iface, t in trims.items():
        rtf[iface] = {}
        for chunk in CHUNK_STEPS:
            calls = max(1, n_total // chunk)

            def fly(iface=iface, t=t, chunk=chunk, calls=calls):
                xs = t.x
                for _ in range(calls):
                    xs = plant.advance(iface, xs, t.u, chunk * dt, dt)

            wall = best_of(r, fly)
            factor = calls * chunk * dt / wall
            rtf[iface][str(chunk)] = factor
            rows.append((f"real-time factor, {iface}, chunks of {chunk} steps", factor, "x"))

    width = max(len(name) for name, _, _ in rows)
    print(f"{'measurement'.ljust(width)}  {'value':>10}  unit  floor {FLOOR_REAL_TIME_FACTOR:g}x")
    for name, value, unit in rows:
        verdict = ""
        if unit == "x":
            verdict = "meets" if value >= FLOOR_REAL_TIME_FACTOR else "BELOW"
        print(f"{name.ljust(width)}  {value:10.2f}  {unit:4}  {verdict}")
    overhead_us = rk4_py - rk4_jit
    wrapper_us = advance_py - kernel_py
    print(
        f"\nPer 1-step Plant.advance call ({advance_py:.2f} us): compiled RK4 step "
        f"{rk4_jit:.2f} us, Python->numba call overhead {kernel_py - rk4_jit:.2f} us, "
        f"Plant.advance's Python wrapper {wrapper_us:.2f} us.\n"
        f"RK4 step = {rk4_jit / deriv_jit:.2f} dynamics evaluations in compiled code; "
        f"called from Python it costs {rk4_py / rk4_jit:.1f}x the compiled step."
    )

    meets = {
        iface: [int(c) for c, v in by_chunk.items() if v >= FLOOR_REAL_TIME_FACTOR]
        for iface, by_chunk in rtf.items()
    }
    report = {
        "physics_dt_s": dt,
        "sim_seconds_per_measurement": SIM_SECONDS,
        "repeats_best_of": r,
        "dynamics_eval_python_us": deriv_py,
        "dynamics_eval_compiled_us": deriv_jit,
        "rk4_step_python_us": rk4_py,
        "rk4_step_compiled_us": rk4_jit,
        "call_overhead_us": overhead_us,
        "advance_kernel_1_step_python_us": kernel_py,
        "plant_advance_1_step_us": advance_py,
        "plant_advance_wrapper_us": wrapper_us,
        "real_time_factor": rtf,
        "floor_real_time_factor": FLOOR_REAL_TIME_FACTOR,
        "chunk_sizes_meeting_floor": meets,
    }
    write_report(args.out, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
