"""Design reports beside the gain files: ``<design>.md``, ``-poles.png``, ``-steps.png``.

``write_report`` writes one design's: the analysis (quadpilot.design.analysis),
its Markdown (report_markdown) and figures (report_plots).  ``write_reports``
writes several, one design per worker process — the analysis and matplotlib
are the slow part of ``quadpilot gains``.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
from pathlib import Path

from quadpilot.gainfile import Gains
from quadpilot.model.airframe import Airframe


def report_paths(name: str, out_dir: str | Path) -> tuple[Path, Path, Path]:
    """(Markdown, pole map, step plot) of design ``name`` in ``out_dir``."""
    out_dir = Path(out_dir)
    return out_dir / f"{name}.md", out_dir / f"{name}-poles.png", out_dir / f"{name}-steps.png"


def write_report(gains: Gains, airframe: Airframe, out_dir: str | Path) -> tuple[Path, ...]:
    """Write <design>.md, <design>-poles.png and <design>-steps.png into out_dir."""
    import matplotlib

    matplotlib.use("Agg")
    from quadpilot.design.analysis import analyse
    from quadpilot.design.report_markdown import markdown
    from quadpilot.design.report_plots import plot_poles, plot_steps

    a = analyse(gains, airframe)
    md, poles, steps = report_paths(a.name, out_dir)
    md.write_text(markdown(a))
    plot_poles(a, poles)
    plot_steps(a, steps)
    return md, poles, steps


def write_reports(
    designs: list[Gains], airframe: Airframe, out_dir: str | Path, jobs: int | None = None
) -> list[Path]:
    """Every design's report, in up to ``jobs`` worker processes (default: one per
    CPU); the paths written, in the order of ``designs``."""
    jobs = jobs or os.cpu_count() or 1
    if jobs == 1 or len(designs) <= 1:
        return [p for g in designs for p in write_report(g, airframe, out_dir)]
    context = multiprocessing.get_context("fork" if os.name == "posix" else "spawn")
    with concurrent.futures.ProcessPoolExecutor(min(jobs, len(designs)), context) as pool:
        done = pool.map(write_report, designs, [airframe] * len(designs),
                        [out_dir] * len(designs))  # fmt: skip
        return [p for paths in done for p in paths]
