"""The plots of a flight log: tracking error over time and the 3-D track."""

from __future__ import annotations

import os

from quadpilot.outputs import output_dir


def write_plots(data, out_dir: str) -> list[str]:
    """tracking_error.png and track_3d.png of a FlightData; their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from quadpilot.metrics import TRANSIENT_THRESHOLD_M

    output_dir(out_dir, "plot directory")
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
