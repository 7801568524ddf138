"""Turn a flight log (flight.csv from ``quadpilot fly --log`` or ``demo``) into the
tracking-error plot, the 3-D track and the metrics table of the reproduction.
"""

from __future__ import annotations

import json
import os
import sys

from quadpilot.commands.simulate import add_settle_argument

HELP = "plots and tracking metrics of a flight log (flight.csv)"


def add_arguments(p) -> None:
    p.add_argument("log", metavar="LOG", help="flight.csv written by fly --log or demo")
    p.add_argument("--out", metavar="DIR", help="where the PNGs go (default: next to LOG)")
    p.add_argument("--json", action="store_true", help="print one JSON object of metrics")
    add_settle_argument(p)


def write_plots(data, out_dir: str) -> list[str]:
    """tracking_error.png and track_3d.png of a FlightData; their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from quadpilot.metrics import TRANSIENT_THRESHOLD_M

    os.makedirs(out_dir, exist_ok=True)
    t = data.columns["t_s"]
    p = data.series("meas_", "XYZ")
    ref = data.series("ref_", "XYZ")
    est = data.series("est_", "XYZ")
    error_cm = np.linalg.norm(p - ref, axis=1) * 100
    paths = []

    fig, ax = plt.subplots(figsize=(8, 4))
    ax.semilogy(t, np.maximum(error_cm, 1e-3), label="|measured − reference|")
    ax.semilogy(t, np.maximum(np.linalg.norm(est - ref, axis=1) * 100, 1e-3), alpha=0.6,
                label="|estimate − reference|")  # fmt: skip
    ax.axhline(TRANSIENT_THRESHOLD_M * 100, color="k", ls="--", lw=0.8, label="1 cm")
    for state in sorted(set(data.state) - {"tracking"}):
        mask = data.state == state
        ax.fill_between(t, 1e-3, 1e3, where=mask, alpha=0.15, label=state)
    ax.set(xlabel="time (s)", ylabel="position error (cm)", ylim=(1e-3, max(1e2, error_cm.max())))
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    paths.append(os.path.join(out_dir, "tracking_error.png"))
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig = plt.figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="3d")
    # NED → plotted as east, north, up.
    ax.plot(ref[:, 1], ref[:, 0], -ref[:, 2], "k--", lw=1, label="reference")
    ax.plot(p[:, 1], p[:, 0], -p[:, 2], lw=1.2, label="flown (vision)")
    ax.set(xlabel="east (m)", ylabel="north (m)", zlabel="up (m)")
    ax.legend()
    paths.append(os.path.join(out_dir, "track_3d.png"))
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    return paths


def run(args) -> int:
    from quadpilot.cli import UserError
    from quadpilot.flightlog import FlightLogError, read_flight_log
    from quadpilot.metrics import MetricsError, format_table

    try:
        data = read_flight_log(args.log)
        metrics = data.metrics(settle_s=args.settle)
    except (FlightLogError, MetricsError) as exc:
        raise UserError(str(exc)) from None
    paths = write_plots(data, args.out or os.path.dirname(os.path.abspath(args.log)))
    if args.json:
        json.dump(metrics.to_dict(), sys.stdout)
        sys.stdout.write("\n")
    else:
        name = f"{data.meta.get('interface', '?')} {data.meta.get('n_integrators', '?')}-int"
        print(format_table({name: metrics}))
        for path in paths:
            print(f"wrote {path}")
    return 0
