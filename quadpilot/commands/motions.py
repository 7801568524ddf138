"""Fly the paper's five basic motions open loop from trim (hover, ascend, descend, yaw,
straight horizontal flight) on the nonlinear model through the direct interface.

Writes one PNG per motion (position, body velocity and Euler angles against
time, like Fig. 2 of Bauer et al.) and motions.json with a summary per motion,
and prints the summary as a table.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from quadpilot.errors import UserError

HELP = "fly the five basic motions from trim; write one PNG per motion and motions.json"

DEFAULT_OUT_DIR = "out/motions"
# Kept in step with quadpilot.model.motions; repeated here so --help stays fast.
DEFAULT_DURATION_S = 20.0
DEFAULT_SPEED_M_S = 0.4
DEFAULT_DT_S = 1e-3
MAX_DURATION_S = 3600.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--airframe", metavar="FILE", help="airframe TOML file (default: the shipped Hummingbird)"
    )
    parser.add_argument(
        "--out",
        metavar="DIR",
        default=DEFAULT_OUT_DIR,
        help=f"output folder (default {DEFAULT_OUT_DIR})",
    )
    parser.add_argument(
        "--duration",
        metavar="S",
        default=str(DEFAULT_DURATION_S),
        help=f"simulated seconds per motion, at most {MAX_DURATION_S:g} "
        f"(default {DEFAULT_DURATION_S:g})",
    )
    parser.add_argument(
        "--speed",
        metavar="M_S",
        default=str(DEFAULT_SPEED_M_S),
        help=f"straight-flight speed in m/s (default {DEFAULT_SPEED_M_S:g})",
    )
    parser.add_argument(
        "--dt",
        metavar="S",
        default=str(DEFAULT_DT_S),
        help=f"physics step in seconds, at most 0.01 (default {DEFAULT_DT_S:g})",
    )


def _number(flag: str, text: str, low: float, high: float, *, low_inclusive: bool) -> float:
    """Parse a flag value; a bad one is a one-line UserError naming the flag and the value."""
    try:
        value = float(text)
    except ValueError:
        raise UserError(f"{flag} {text!r}: not a number") from None
    above_low = value >= low if low_inclusive else value > low
    if not (math.isfinite(value) and above_low and value <= high):
        bound = "[" if low_inclusive else "("
        raise UserError(f"{flag} {text!r}: must be in {bound}{low:g}, {high:g}]")
    return value


def run(args: argparse.Namespace) -> int:
    duration_s = _number("--duration", args.duration, 0.0, MAX_DURATION_S, low_inclusive=False)
    speed_m_s = _number("--speed", args.speed, 0.0, 100.0, low_inclusive=True)
    dt_s = _number("--dt", args.dt, 0.0, 0.01, low_inclusive=False)

    import json

    import numpy as np

    from quadpilot.model import motions
    from quadpilot.model.airframe import AirframeError, load_airframe
    from quadpilot.model.plant import Plant
    from quadpilot.model.trim import TrimError

    try:
        plant = Plant.from_airframe(load_airframe(args.airframe))
        runs = motions.basic_motions(plant, duration_s, speed_m_s, dt_s)
    except (AirframeError, TrimError) as exc:
        raise UserError(str(exc)) from None
    for name, series in runs.items():
        if not np.all(np.isfinite(series.x)):
            raise UserError(f"{name}: the open-loop run diverged; try a shorter --duration")

    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        summaries = {}
        for name, series in runs.items():
            summaries[name] = motions.summarize(series)
            _plot(series, summaries[name], out / f"{name}.png")
        report = {
            "airframe": plant.airframe.name,
            "airframe_hash": plant.airframe.content_hash(),
            "dt_s": dt_s,
            "speed_m_s": speed_m_s,
            "motions": summaries,
        }
        (out / "motions.json").write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
    except OSError as exc:
        raise UserError(f"--out {args.out!r}: cannot write: {exc.strerror}") from None

    _print_table(summaries)
    print(f"wrote {len(runs)} PNGs and motions.json to {out}")
    return 0


_COLUMNS = (
    ("motion", "motion", "{}"),
    ("climb_rate_m_s", "climb m/s", "{:.3f}"),
    ("yaw_rate_deg_s", "yaw deg/s", "{:.2f}"),
    ("speed_m_s", "speed m/s", "{:.3f}"),
    ("horizontal_drift_m", "drift m", "{:.2e}"),
    ("max_tilt_deg", "tilt deg", "{:.3f}"),
)


def _print_table(summaries: dict[str, dict]) -> None:
    rows = [[fmt.format(s[key]) for key, _, fmt in _COLUMNS] for s in summaries.values()]
    headers = [title for _, title, _ in _COLUMNS]
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]
    print("  ".join(h.rjust(w) for h, w in zip(headers, widths, strict=True)))
    for row in rows:
        print("  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)))


def _plot(series, summary: dict, path: Path) -> None:
    """Position, body velocity and Euler angles against time, one panel each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from quadpilot.model import state as S

    t = series.t_s
    panels = (
        ("position NED (m)", (S.X, S.Y, S.Z), 1.0),
        ("velocity FRD (m/s)", (S.U, S.V, S.W), 1.0),
        ("Euler angles (deg)", (S.PHI, S.THETA, S.PSI), 180.0 / np.pi),
    )
    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    for ax, (title, indices, scale) in zip(axes, panels, strict=True):
        for i in indices:
            values = series.x[:, i] * scale
            if i == S.PSI:
                values = np.unwrap(series.x[:, i]) * scale
            ax.plot(t, values, label=S.STATE_NAMES[i])
        ax.set_ylabel(title)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(
        f"{series.name}: climb {summary['climb_rate_m_s']:.3f} m/s, "
        f"yaw {summary['yaw_rate_deg_s']:.1f} deg/s, speed {summary['speed_m_s']:.3f} m/s"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
