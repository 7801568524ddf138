"""Reproduce Bauer et al. Fig. 3 and Fig. 4 on the nonlinear model, plus beyond-the-paper runs.

Flies the default spiral with 0, 1 and 2 servo integrators for three designs,
noise-free: the paper's own (direct interface, 11-state model, ``direct-paper``),
ours on the direct interface (rotor speeds kept) and on the attitude interface;
then both direct double integrators with the paper's noise (seed 0), and ours
on vehicles with mass and inertia scaled x0.8 / x1.2 (gains from the nominal
airframe).  Writes fig3_spiral.png, fig4_tracking_error.png and results.md to
--out.

    python scripts/reproduce_paper.py [--out docs/figures] [--duration 40]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from quadpilot.autopilot.supervisor import UNWATCHED_TRACK  # noqa: E402
from quadpilot.closedloop import FlightRecord, NoiseSettings, simulate_closed_loop  # noqa: E402
from quadpilot.design.pipeline import design_gains  # noqa: E402
from quadpilot.metrics import DEFAULT_SETTLE_S, TRANSIENT_THRESHOLD_M, format_table  # noqa: E402
from quadpilot.model import state as S  # noqa: E402
from quadpilot.model.airframe import load_airframe  # noqa: E402
from quadpilot.reference.spec import parse_trajectory  # noqa: E402

# design -> (interface, design model; None: the interface's default)
DESIGNS = {"direct-paper": ("direct", "reduced"), "direct": ("direct", None),
           "attitude": ("attitude", None)}  # fmt: skip
INTEGRATORS = (0, 1, 2)
LATE_WINDOW_START_S = 10.0  # "max error after 10 s" column
MODEL_ERROR_SCALES = (0.8, 1.2)  # mass and inertia factors of the flown vehicle
NOISE_SEED = 0
FIGURE_DPI = 90
ERROR_AXIS_FLOOR_M = 1e-4  # Fig. 4's lower y limit; the first samples start near 0
TRAJECTORY = "spiral"


def fly(gains, airframe, duration_s, noise=None) -> FlightRecord:
    trajectory = parse_trajectory(TRAJECTORY, start_ned_m=gains.trim_x[S.POS])
    return simulate_closed_loop(
        gains, trajectory, duration_s=duration_s, airframe=airframe, noise=noise,
        limits=UNWATCHED_TRACK,
    )  # fmt: skip


def late_errors_m(record: FlightRecord) -> tuple[float, float]:
    """(max, rms) of |p - p_ref| from LATE_WINDOW_START_S on; NaN if the run is shorter."""
    error = record.position_error_m[record.t_s >= LATE_WINDOW_START_S]
    if not error.size:
        return math.nan, math.nan
    return float(np.max(error)), float(np.sqrt(np.mean(error**2)))


def plot_spiral(record: FlightRecord, title: str, path: Path) -> None:
    """Fig. 3: reference and flown path in 3-D; height is -Z (NED) so up is up."""
    fig = plt.figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    ref, pos = record.p_ref_ned_m, record.x[:, S.POS]
    ax.plot(ref[:, 0], ref[:, 1], -ref[:, 2], "k--", lw=1.0, label="reference")
    ax.plot(pos[:, 0], pos[:, 1], -pos[:, 2], "C0", lw=1.2, label="flown")
    ax.set_xlabel("North X (m)")
    ax.set_ylabel("East Y (m)")
    ax.set_zlabel("height -Z (m)")
    ax.set_title(title)
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=FIGURE_DPI)
    plt.close(fig)


def plot_errors(records: dict[str, dict[int, FlightRecord]], path: Path) -> None:
    """Fig. 4: |p - p_ref| against time on a log axis, one panel per design."""
    fig, axes = plt.subplots(1, len(records), figsize=(5.5 * len(records), 4), sharey=True)
    for ax, (design, by_n) in zip(np.atleast_1d(axes), records.items()):
        for n, record in by_n.items():
            ax.semilogy(record.t_s, record.position_error_m, lw=1.0, label=f"{n} integrator(s)")
        ax.set_ylim(bottom=ERROR_AXIS_FLOOR_M)
        ax.axhline(TRANSIENT_THRESHOLD_M, color="k", ls=":", lw=1.0, label="1 cm")
        ax.set_title(f"{design}, spiral")
        ax.set_xlabel("time (s)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="lower left", fontsize=8)
    np.atleast_1d(axes)[0].set_ylabel("|p - p_ref| (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=FIGURE_DPI)
    plt.close(fig)


def _cell(value, digits: int) -> str:
    return "—" if value is None or not math.isfinite(value) else f"{value:.{digits}g}"


def markdown_table(rows: dict[str, FlightRecord]) -> str:
    header = (
        "| run | transient_s | steady_max_error_m | steady_rms_error_m | steady_samples | "
        f"max / rms error after {LATE_WINDOW_START_S:g} s (m) | max tilt (deg) | "
        "max speed (m/s) | max yaw drift (deg) | any input saturated | rotor clipped |"
    )
    lines = [header, "|" + "---|" * 11]
    for name, record in rows.items():
        m = record.metrics()
        late_max, late_rms = late_errors_m(record)
        lines.append(
            f"| {name} | {_cell(m.transient_s, 4)} | {_cell(m.steady_max_error_m, 3)} | "
            f"{_cell(m.steady_rms_error_m, 3)} | {m.steady_samples} | "
            f"{_cell(late_max, 3)} / {_cell(late_rms, 3)} | "
            f"{_cell(m.max_tilt_deg, 3)} | {_cell(m.max_speed_m_s, 3)} | "
            f"{_cell(m.max_yaw_error_deg, 3)} | {_cell(m.saturated_fraction, 3)} | "
            f"{_cell(m.rotor_clipped_fraction, 3)} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/figures"), help="output folder")
    parser.add_argument("--duration", type=float, default=40.0, help="simulated seconds per run")
    args = parser.parse_args(argv)
    if not (math.isfinite(args.duration) and args.duration > 0):
        parser.error(f"--duration {args.duration}: must be a positive number of seconds")
    args.out.mkdir(parents=True, exist_ok=True)

    airframe = load_airframe()
    gains = {
        (name, n): design_gains(airframe, interface=itf, n_integrators=n, model=model)
        for name, (itf, model) in DESIGNS.items()
        for n in INTEGRATORS
    }
    paper = {
        name: {n: fly(gains[name, n], airframe, args.duration) for n in INTEGRATORS}
        for name in DESIGNS
    }
    rows = {f"{name} {n}-int": paper[name][n] for name in DESIGNS for n in INTEGRATORS}
    for name in ("direct-paper", "direct"):
        g = gains[name, 2]
        rows[f"{name} 2-int, paper noise (seed 0)"] = fly(
            g, airframe, args.duration, NoiseSettings.paper(g, NOISE_SEED)
        )
    g2 = gains["direct", 2]
    for scale in MODEL_ERROR_SCALES:
        vehicle = airframe.scaled(mass=scale, inertia=scale)
        rows[f"direct 2-int, mass & inertia x{scale:g}"] = fly(g2, vehicle, args.duration)

    plot_spiral(
        paper["direct"][2],
        "Spiral, direct interface, double integrator (ours)",
        args.out / "fig3_spiral.png",
    )
    plot_errors(paper, args.out / "fig4_tracking_error.png")

    command = (
        "python scripts/reproduce_paper.py"
        + (f" --out {args.out}" if args.out != Path("docs/figures") else "")
        + f" --duration {args.duration:g}"
    )
    table = markdown_table(rows)
    text = (
        "# Reproduction of Bauer et al., Fig. 3 and Fig. 4\n\n"
        f"Regenerate with `{command}` (from the repository root, project venv).\n\n"
        f"Nonlinear model ({airframe.name}), 1 ms physics, controller and Kalman filter at "
        f"{g2.loop_rate_hz:g} Hz, filter started with the paper's initial error, "
        f"{args.duration:g} s of the default `{TRAJECTORY}` reference. Gains are designed "
        "from the nominal airframe in every row; the model-error rows fly a vehicle whose "
        "mass and inertia are both scaled. transient_s is the time after which the error "
        f"stays below {TRANSIENT_THRESHOLD_M * 100:g} cm (— if it never does); the steady "
        f"columns are over a fixed window from {DEFAULT_SETTLE_S:g} s to the end, "
        "steady_samples long, whatever the error does (the whole flight is below 1 cm after "
        "the transient only if transient_s is given); the yaw drift is from the held start "
        'heading (no design here tracks ψ); "rotor clipped" is the fraction of ticks with '
        "a rotor speed command at the airframe's limit.\n\n"
        f"{table}\n\n"
        "![Fig. 3](fig3_spiral.png)\n\n![Fig. 4](fig4_tracking_error.png)\n"
    )
    (args.out / "results.md").write_text(text)
    print(format_table({name: r.metrics() for name, r in rows.items()}))
    print()
    print(table)
    print(f"\nwrote {args.out / 'fig3_spiral.png'}, {args.out / 'fig4_tracking_error.png'}, "
          f"{args.out / 'results.md'}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
