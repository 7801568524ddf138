"""A design report's figures: the pole map and the linear closed-loop steps (PNG).

Rendered with matplotlib's Agg backend from a ``DesignAnalysis``; the command
draws them in worker processes (``quadpilot.design.report``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from quadpilot.design.analysis import DesignAnalysis
from quadpilot.design.report_markdown import POLE_SETS

FIGURE_DPI = 80
ZOOM_HALF_WIDTH_RAD_S = 12.0


def plot_poles(a: DesignAnalysis, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    markers = ("x", "+", "o", "s")
    for ax, zoom in zip(axes, (False, True)):
        for (key, title), mk in zip(POLE_SETS, markers):
            z = np.asarray(a.gains.provenance.poles[key], complex)
            ax.plot(z.real, z.imag, ls="none", marker=mk, mfc="none", label=title)
        if zoom:
            ax.set_xlim(-ZOOM_HALF_WIDTH_RAD_S, 0.3 * ZOOM_HALF_WIDTH_RAD_S)
            ax.set_ylim(-ZOOM_HALF_WIDTH_RAD_S, ZOOM_HALF_WIDTH_RAD_S)
            ax.set_title("near the origin")
        else:
            ax.set_xscale("symlog", linthresh=1.0)
            ax.set_title("all poles (symlog real axis)")
        lo, hi = ax.get_xlim()
        ax.axvspan(0.0, hi, color="red", alpha=0.12, label="unstable (Re > 0)")
        ax.set_xlim(lo, hi)
        ax.axvline(0.0, color="k", lw=0.6)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xlabel("Re (1/s)")
        ax.set_ylabel("Im (rad/s)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper left")
    fig.suptitle(f"{a.name}: s-plane")
    fig.tight_layout()
    fig.savefig(path, dpi=FIGURE_DPI, metadata={"Software": None})
    plt.close(fig)


def plot_steps(a: DesignAnalysis, path: Path) -> None:
    import matplotlib.pyplot as plt

    g = a.gains
    runtime = [s for s in a.steps if s.path == "runtime"]
    eq2 = {s.name: s for s in a.steps if s.path == "eq. 2"}
    fig, axes = plt.subplots(2, len(runtime), figsize=(3.2 * len(runtime), 5), sharex="col")
    for col, s in enumerate(runtime):
        top, bottom = axes[0, col], axes[1, col]
        for j, name in enumerate(g.tracked_names):
            top.plot(s.t_s, s.tracked[:, j] / s.size, label=name)
        if s.name in eq2:
            other = eq2[s.name]
            j = g.tracked_names.index(s.name)
            top.plot(other.t_s, other.tracked[:, j] / other.size, "k--", lw=1, label="eq. 2 path")
        for j, name in enumerate(g.input_names):
            bottom.plot(s.t_s, s.input_fraction[:, j], label=name)
        top.set_title(f"step in {s.name}")
        bottom.set_xlabel("t (s)")
        top.grid(alpha=0.3)
        bottom.grid(alpha=0.3)
    axes[0, 0].set_ylabel("tracked output / step")
    axes[1, 0].set_ylabel("input / saturation limit")
    axes[0, 0].legend(fontsize=7)
    axes[1, 0].legend(fontsize=7)
    fig.suptitle(f"{a.name}: linear closed-loop steps (continuous servo, runtime reference path)")
    fig.tight_layout()
    fig.savefig(path, dpi=FIGURE_DPI, metadata={"Software": None})
    plt.close(fig)
