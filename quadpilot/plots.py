"""The plots of a flight log: the tracking error beside the tilt and the inputs, and
the 3-D track, each titled with the design, the interface and the trajectory.

The error is drawn over the ticks the metrics measure (``FlightData.measured``:
tracked, on the trajectory), from the metrics' source (the SITL's truth or
vision); the take-off and the landing, and every state but tracking, are
shaded apart and their error left out: a landing's descent below the last
reference point is no tracking error.  Tilt and inputs are drawn throughout.
"""

from __future__ import annotations

import os

from quadpilot.outputs import output_dir

ERROR_FLOOR_CM = 1e-3  # the log axis' bottom: a zero error is drawn there


def flight_title(data) -> str:
    """Design, interface and trajectory of a flight log ("?" where an older log lacks one)."""
    meta = data.meta
    return (f"{meta.get('design') or '?'} · {meta.get('interface', '?')} interface · "
            f"trajectory {meta.get('trajectory') or '?'}")  # fmt: skip


def apart_labels(data):
    """Per tick, why its error is not drawn ("" where it is): its state if not tracking,
    else its phase."""
    import numpy as np

    labels = np.where(data.state == "tracking", data.phase if data.phase is not None else "",
                      data.state).astype(object)  # fmt: skip
    labels[data.measured] = ""
    return labels


def flight_figures(data) -> dict:
    """File name -> matplotlib Figure: tracking_error.png (error, tilt and inputs over
    time) and track_3d.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from quadpilot.flightlog import TRUTH
    from quadpilot.metrics import TRANSIENT_THRESHOLD_M, tilt_from_euler_rad

    title = flight_title(data)
    source = data.metrics_source
    flown = "truth_" if source == TRUTH else "meas_"
    t = data.columns["t_s"]
    p = data.series(flown, "XYZ")
    ref = data.series("ref_", "XYZ")
    est = data.series("est_", "XYZ")
    measured = data.measured
    error_cm = np.where(measured, np.linalg.norm(p - ref, axis=1) * 100, np.nan)
    est_error_cm = np.where(measured, np.linalg.norm(est - ref, axis=1) * 100, np.nan)

    fig, (ax_e, ax_t, ax_u) = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    fig.suptitle(title)
    ax_e.semilogy(t, np.maximum(error_cm, ERROR_FLOOR_CM), label=f"|{source} − reference|")
    ax_e.semilogy(t, np.maximum(est_error_cm, ERROR_FLOOR_CM), alpha=0.6,
                  label="|estimate − reference|")  # fmt: skip
    ax_e.axhline(TRANSIENT_THRESHOLD_M * 100, color="k", ls="--", lw=0.8, label="1 cm")
    labels = apart_labels(data)
    for label in sorted(set(labels) - {""}):
        for ax in (ax_e, ax_t, ax_u):
            ax.fill_between(t, 0, 1, where=labels == label, alpha=0.15,
                            transform=ax.get_xaxis_transform(),
                            label=f"{label} (not measured)" if ax is ax_e else None)  # fmt: skip
    top_cm = np.nanmax(error_cm) if measured.any() else 1.0
    ax_e.set(ylabel="position error (cm)", ylim=(ERROR_FLOOR_CM, max(1e2, top_cm)),
             title="tracking error, on the trajectory")  # fmt: skip
    ax_e.legend(loc="upper right", fontsize=8)

    tilt_deg = np.degrees(tilt_from_euler_rad(data.columns[f"{flown}phi"],
                                              data.columns[f"{flown}theta"]))  # fmt: skip
    ax_t.plot(t, tilt_deg, lw=1)
    ax_t.set(ylabel="tilt (deg)", title="tilt of body Z from the vertical")

    names = data.meta["input_names"]
    units = data.meta.get("input_units") or ["?"] * len(names)
    u = data.series("sp_", names) - np.array(data.meta["trim_u"], float)
    for j, (name, unit) in enumerate(zip(names, units)):
        ax_u.plot(t, u[:, j], lw=1, label=f"{name} ({unit})")
    ax_u.set(xlabel="time (s)", ylabel="input − trim", title="inputs sent, from the trim")
    ax_u.legend(loc="upper right", fontsize=8)
    for ax in (ax_e, ax_t, ax_u):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    figures = {"tracking_error.png": fig}

    fig = plt.figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="3d")
    # NED → plotted as east, north, up.
    ax.plot(ref[:, 1], ref[:, 0], -ref[:, 2], "k--", lw=1, label="reference")
    ax.plot(p[:, 1], p[:, 0], -p[:, 2], lw=1.2, label=f"flown ({source})")
    ax.set(xlabel="east (m)", ylabel="north (m)", zlabel="up (m)")
    ax.legend()
    fig.suptitle(title)
    fig.tight_layout()
    figures["track_3d.png"] = fig
    return figures


def write_plots(data, out_dir: str) -> list[str]:
    """The ``flight_figures`` of a FlightData as PNGs in ``out_dir``; their paths."""
    import matplotlib.pyplot as plt

    output_dir(out_dir, "plot directory")
    paths = []
    for name, fig in flight_figures(data).items():
        paths.append(os.path.join(out_dir, name))
        fig.savefig(paths[-1], dpi=120)
        plt.close(fig)
    return paths
