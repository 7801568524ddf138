"""The summary of a campaign: pass fractions, worst cases with their commands, plots.

A case passes when it has metrics and each threshold's metric is at or below
its limit; its severity is the largest metric / limit ratio (infinite without
metrics), which ranks the worst cases.  Written to the output directory:
``summary.md``, ``error_vs_factors.png`` (the error metric against each
varied factor, lost flights as crosses along the top) and
``passfail_map.png`` (pass fraction over two factors).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from .cases import Case, shown_path, simulate_command
from .designs import Design
from .results import ERROR_COLUMN
from .spec import FACTORS, CampaignSpec

MAP_BINS = 6  # bins of a random numeric factor on the pass/fail map
LOST_MARK_Y = 0.97  # height of a lost flight's cross in the error plots, axes fraction
ERROR_PLOT = "error_vs_factors.png"
MAP_PLOT = "passfail_map.png"


def passes(row: dict, thresholds: dict[str, float]) -> bool:
    if row[ERROR_COLUMN] is not None:
        return False
    return all(row[m] is not None and row[m] <= limit for m, limit in thresholds.items())


def severity(row: dict, thresholds: dict[str, float]) -> float:
    if row[ERROR_COLUMN] is not None or any(row[m] is None for m in thresholds):
        return math.inf
    return max(row[m] / limit for m, limit in thresholds.items())


@dataclasses.dataclass(frozen=True)
class DesignSummary:
    design: Design
    cases: int
    passed: int
    no_metrics: int  # flights whose state went non-finite
    median_error: float | None  # of spec.error_metric over the cases with metrics
    worst: list[dict]  # rows, worst first

    @property
    def pass_fraction(self) -> float:
        return self.passed / self.cases if self.cases else math.nan


def summarize(
    spec: CampaignSpec, designs: list[Design], cases: list[Case], rows: dict[str, dict]
) -> list[DesignSummary]:
    out = []
    for design in designs:
        mine = [rows[c.key] for c in cases if c.design == design.name]
        errors = [r[spec.error_metric] for r in mine if r[spec.error_metric] is not None]
        ranked = sorted(mine, key=lambda r: severity(r, spec.thresholds), reverse=True)
        out.append(
            DesignSummary(
                design=design,
                cases=len(mine),
                passed=sum(passes(r, spec.thresholds) for r in mine),
                no_metrics=sum(r[ERROR_COLUMN] is not None for r in mine),
                median_error=float(np.median(errors)) if errors else None,
                worst=ranked[: spec.worst],
            )
        )
    return out


def write_summary(
    out_dir: Path,
    spec: CampaignSpec,
    designs: list[Design],
    cases: list[Case],
    rows: dict[str, dict],
    command: str,
) -> Path:
    """summary.md and its plots in ``out_dir``; ``command`` is what regenerates them."""
    out_dir = Path(out_dir)
    summaries = summarize(spec, designs, cases, rows)
    case_rows = [rows[c.key] for c in cases]
    plots = []
    if spec.varied:
        plot_errors(out_dir / ERROR_PLOT, spec, designs, case_rows)
        plots.append(("error against each varied factor", ERROR_PLOT))
    if spec.map_factors:
        plot_pass_map(out_dir / MAP_PLOT, spec, designs, case_rows)
        plots.append((f"pass fraction over {' × '.join(spec.map_factors)}", MAP_PLOT))
    path = out_dir / "summary.md"
    path.write_text(_markdown(spec, summaries, len(cases), command, plots, case_rows))
    return path


def _markdown(spec, summaries, n_cases, command, plots, rows) -> str:
    limits = ", ".join(f"`{m}` ≤ {v:g}" for m, v in spec.thresholds.items())
    settle = "after the transient" if spec.settle_s is None else f"from {spec.settle_s:g} s"
    lines = [
        f"# Campaign `{spec.name}`",
        "",
        f"{n_cases} closed-loop flights on the nonlinear model; regenerate with `{command}`.",
        "",
        f"A case passes when {limits} (steady window {settle}); a flight the autopilot's "
        "supervisor ended (loss of control) or whose state went non-finite has no metrics "
        "and fails (its reason is shown).",
        "",
        "| design | gain file | cases | pass | pass fraction | no metrics | "
        f"median `{spec.error_metric}` |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in summaries:
        median = "—" if s.median_error is None else f"{s.median_error:.4g}"
        lines.append(
            f"| {s.design.name} | `{shown_path(s.design.gains_path)}` | {s.cases} | {s.passed} | "
            f"{s.pass_fraction:.1%} | {s.no_metrics} | {median} |"
        )
    lines += ["", "## Factors", "", "| factor | values |", "|---|---|"]
    lines += [f"| {name} | {text} |" for name, text in _factor_texts(spec)]
    lines += _by_level(spec, summaries, rows)
    for s in summaries:
        if not s.worst:
            continue
        lines += ["", f"## Worst cases: {s.design.name}", ""]
        head = [*spec.varied, *spec.thresholds]
        lines += ["| " + " | ".join([*head, "reproduce alone"]) + " |"]
        lines += ["|" + "---|" * (len(head) + 1)]
        for row in s.worst:
            cells = [_cell(row[n]) for n in head]
            if row[ERROR_COLUMN] is not None:
                cells[-1] += f" ({row[ERROR_COLUMN]})"
            factors = {n: row[n] for n in FACTORS}
            cells.append(f"`{simulate_command(factors, s.design, spec)}`")
            lines.append("| " + " | ".join(cells) + " |")
    for title, name in plots:
        lines += ["", f"![{title}]({name})"]
    return "\n".join(lines) + "\n"


def _by_level(spec: CampaignSpec, summaries: list[DesignSummary], rows: list[dict]) -> list[str]:
    """Per level of each factor with levels (a grid, or random choices), per design: the
    cases that pass, those lost (no metrics) and the median error of the others."""
    names = [n for n in spec.varied if n in spec.grid or spec.random[n].kind == "choice"]
    if not names:
        return []
    designs = [s.design.name for s in summaries]
    lines = ["", "## By factor level", "",
             f"Per design: pass / cases, lost (no metrics), median `{spec.error_metric}` of "
             "the flights that kept their metrics.", "",
             "| factor | level | " + " | ".join(designs) + " |",
             "|---|---|" + "---|" * len(designs)]  # fmt: skip
    for name in names:
        levels = list(dict.fromkeys(r[name] for r in rows))
        for level in sorted(levels, key=lambda v: (str(type(v)), v)):
            cells = []
            for design in designs:
                mine = [r for r in rows if r["design"] == design and r[name] == level]
                cells.append(_level_cell(spec, mine))
            lines.append(f"| {name} | {_cell(level)} | " + " | ".join(cells) + " |")
    return lines


def _level_cell(spec: CampaignSpec, rows: list[dict]) -> str:
    if not rows:
        return "—"
    passed = sum(passes(r, spec.thresholds) for r in rows)
    lost = sum(r[ERROR_COLUMN] is not None for r in rows)
    errors = [r[spec.error_metric] for r in rows if r[spec.error_metric] is not None]
    median = f", median {np.median(errors):.3g}" if errors else ""
    return f"{passed}/{len(rows)}, {lost} lost{median}"


def _factor_texts(spec: CampaignSpec):
    for name in spec.grid:
        yield name, "grid: " + ", ".join(_cell(v) for v in spec.grid[name])
    for name, dist in spec.random.items():
        values = ", ".join(_cell(v) for v in dist.values)
        yield name, f"random {dist.kind} [{values}], {spec.draws} draws, seed {spec.seed}"
    for name, value in spec.fixed.items():
        yield name, f"{_cell(value)} (fixed)"


def _cell(value) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return str(value).lower()  # as the campaign file writes it
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def _axis(values: list) -> tuple[np.ndarray, list[str] | None]:
    """Plot positions of factor values; category labels for non-numbers."""
    if all(isinstance(v, int | float) for v in values):
        return np.asarray(values, float), None
    labels = sorted(set(values), key=str)
    return np.array([labels.index(v) for v in values], float), labels


def plot_errors(path: Path, spec: CampaignSpec, designs: list[Design], rows: list[dict]) -> None:
    import matplotlib.pyplot as plt

    names = spec.varied
    cols = min(3, len(names))
    n_rows = math.ceil(len(names) / cols)
    fig, axes = plt.subplots(n_rows, cols, figsize=(4.2 * cols, 3.4 * n_rows), squeeze=False)
    limit = spec.thresholds.get(spec.error_metric)
    for ax, name in zip(axes.flat, names):
        x_all, labels = _axis([r[name] for r in rows])
        for k, design in enumerate(designs):
            pick = [i for i, r in enumerate(rows) if r["design"] == design.name]
            y = np.array([_or_nan(rows[i][spec.error_metric]) for i in pick])
            x = x_all[pick]
            if labels is not None:  # categories: offset the designs side by side
                x = x + 0.12 * (k - (len(designs) - 1) / 2)
            line = ax.plot(x, y, "o", ms=3, alpha=0.5, label=design.name)[0]
            lost = np.isnan(y)  # no metrics: drawn as crosses along the top edge
            ax.plot(x[lost], np.full(lost.sum(), LOST_MARK_Y), "x", ms=4, alpha=0.6,
                    color=line.get_color(), transform=ax.get_xaxis_transform())  # fmt: skip
        if limit is not None:
            ax.axhline(limit, color="k", ls="--", lw=0.8)
        if labels is not None:
            ax.set_xticks(range(len(labels)), labels)
        ax.set_xlabel(name)
        ax.set_ylabel(spec.error_metric)
        if _spans_decades(rows, spec.error_metric):
            ax.set_yscale("log")
    for ax in list(axes.flat)[len(names) :]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"{spec.name}: {spec.error_metric} per case (dashed: threshold; "
                 "crosses along the top: lost, no metrics)")  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _or_nan(value: float | None) -> float:
    return math.nan if value is None else value


def _spans_decades(rows: list[dict], metric: str) -> bool:
    values = [r[metric] for r in rows if r[metric] is not None and r[metric] > 0]
    return bool(values) and max(values) > 10 * min(values)


def _cells(spec: CampaignSpec, name: str, values: list) -> tuple[np.ndarray, list[str]]:
    """Map cell index of each value and the cells' labels: grid levels, choices or bins."""
    if name in spec.grid:
        levels = list(spec.grid[name])
    elif spec.random[name].kind == "choice":
        levels = list(spec.random[name].values)
    else:
        low, high = spec.random[name].values
        edges = np.linspace(low, high, MAP_BINS + 1)
        index = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, MAP_BINS - 1)
        labels = [f"{a:.3g}–{b:.3g}" for a, b in zip(edges[:-1], edges[1:])]
        return index, labels
    levels += sorted(set(values) - set(levels), key=str)  # a direct design's fc_loop "none"
    return np.array([levels.index(v) for v in values]), [_cell(v) for v in levels]


def plot_pass_map(path: Path, spec: CampaignSpec, designs: list[Design], rows: list[dict]) -> None:
    import matplotlib.pyplot as plt

    fx, fy = spec.map_factors
    ix, x_labels = _cells(spec, fx, [r[fx] for r in rows])
    iy, y_labels = _cells(spec, fy, [r[fy] for r in rows])
    ok = np.array([passes(r, spec.thresholds) for r in rows])
    fig, axes = plt.subplots(
        1, len(designs), figsize=(len(designs) * (0.7 * len(x_labels) + 1.2) + 2.0,
                                  0.5 * len(y_labels) + 1.8),
        squeeze=False, sharey=True,
    )  # fmt: skip
    for ax, design in zip(axes.flat, designs):
        mine = np.array([r["design"] == design.name for r in rows])
        total = np.zeros((len(y_labels), len(x_labels)))
        good = np.zeros_like(total)
        np.add.at(total, (iy[mine], ix[mine]), 1)
        np.add.at(good, (iy[mine], ix[mine]), ok[mine])
        with np.errstate(invalid="ignore"):
            fraction = good / total
        image = ax.imshow(fraction, origin="lower", cmap="RdYlGn", vmin=0, vmax=1, aspect="auto")
        for (j, i), value in np.ndenumerate(fraction):
            if np.isfinite(value):
                ax.text(i, j, f"{value:.0%}", ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(x_labels)), x_labels, rotation=45, fontsize=7)
        ax.set_yticks(range(len(y_labels)), y_labels, fontsize=7)
        ax.set_xlabel(fx)
        ax.set_title(design.name)
    axes.flat[0].set_ylabel(fy)
    fig.colorbar(image, ax=list(axes.flat), label="pass fraction")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
