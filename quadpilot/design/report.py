"""Design report per gain file: why a design is sound, for a person to read.

``write_report(gains, airframe, out_dir)`` writes ``<design>.md`` with
``<design>-poles.png`` and ``<design>-steps.png`` beside the gain file:
provenance, the weight table (Bryson limits in human units and the diagonal
Q, R), pole maps, controllability/observability of the 16-state and reduced
models (PBH rank and per-mode table) and linear closed-loop step responses.

The step responses use the *continuous* servo on the reduced model with the
runtime law's reference path, u = -K_x (x - I_rᵀ r) - K_I e_I - K_II e_II
(see quadpilot.control.servo), so they show what the design intends before
sampling and saturation.  The 16-state model is re-linearized from the
airframe, since the gain file keeps only the reduced one.  Nothing in the
report depends on the clock, so regenerating it only changes it when the
design changes.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from quadpilot.design.linearize import linearize
from quadpilot.design.lqservo import ServoWeights, augment, lq_servo, selection, zoh
from quadpilot.design.pipeline import design_name, model_of
from quadpilot.design.reduce import (
    RANK_TOLERANCE,
    UNSTABLE_TOLERANCE,
    ModeReport,
    controllability_rank,
    observability_rank,
    pbh_modes,
)
from quadpilot.gainfile import Gains
from quadpilot.model import state as S
from quadpilot.model.airframe import RPM_TO_RAD_S, Airframe
from quadpilot.model.plant import Plant
from quadpilot.model.trim import trim

POSITION_STEP_M = 1.0
HEADING_STEP_RAD = math.radians(10.0)
RISE_LIMITS = (0.1, 0.9)  # rise time from 10 % to 90 % of the step
SETTLING_BAND = 0.02  # settled once within ±2 % of the step for good
STEP_SAMPLES = 2000
# Horizon: this many time constants of the slowest closed-loop pole, clipped.
HORIZON_TIME_CONSTANTS = 12.0
HORIZON_LIMITS_S = (10.0, 120.0)
POLE_DIGITS = 4  # significant digits of poles in the tables
FIGURE_DPI = 80
ZOOM_HALF_WIDTH_RAD_S = 12.0
EFFORT_NOISE = 1e-6  # peak inputs below this fraction of the largest one print as 0
HEADING_TEXT = {
    True: "yes (psi kept as a state)",
    False: "no (the paper's design, psi dropped)",
}  # the right-hand pole plot shows |Re|, |Im| below this


@dataclasses.dataclass(frozen=True)
class StepResponse:
    """Closed-loop response to a step in one tracked reference."""

    name: str  # the stepped tracked state
    path: str  # key of REFERENCE_PATHS
    size: float  # SI (m or rad)
    t_s: np.ndarray
    tracked: np.ndarray  # (samples, tracked) deviations, SI
    input_fraction: np.ndarray  # (samples, inputs) input / Bryson limit
    rise_time_s: float
    settling_time_s: float  # inf if not settled within the horizon
    overshoot_pct: float
    peak_inputs: np.ndarray  # max |input| per input, human units


@dataclasses.dataclass(frozen=True)
class DesignAnalysis:
    """Everything the report shows, computed once."""

    gains: Gains
    n_full: int
    ctrb_full: int
    obsv_full: int
    modes_full: list[ModeReport]
    n_reduced: int
    ctrb_reduced: int
    obsv_reduced: int
    modes_reduced: list[ModeReport]
    steps: list[StepResponse]

    @property
    def name(self) -> str:
        g = self.gains
        return design_name(g.interface, g.n_integrators, g.heading, model_of(g))


def input_scales(gains: Gains) -> list[tuple[float, str]]:
    """(factor, unit) turning each SI input into human units (RPM, °, °/s)."""
    if gains.interface == "direct":
        return [(1.0 / RPM_TO_RAD_S, "RPM")] * len(gains.input_names)
    return [_human_unit(u) for u in gains.input_units]


def _human_unit(unit: str) -> tuple[float, str]:
    return {
        "rad": (math.degrees(1.0), "°"),
        "rad/s": (math.degrees(1.0), "°/s"),
        "1": (1.0, "normalized"),
    }.get(unit, (1.0, unit))


def _step_metrics(t_s: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """(rise, settling, overshoot %) of a response y normalised to a unit step."""
    lo, hi = (np.argmax(y >= level) if np.any(y >= level) else None for level in RISE_LIMITS)
    rise = math.inf if lo is None or hi is None else float(t_s[hi] - t_s[lo])
    outside = np.flatnonzero(np.abs(y - 1.0) > SETTLING_BAND)
    if outside.size == 0:
        settle = 0.0
    elif outside[-1] == y.size - 1:
        settle = math.inf
    else:
        settle = float(t_s[outside[-1] + 1])
    return rise, settle, max(0.0, float(y.max() - 1.0) * 100.0)


REFERENCE_PATHS = {
    "runtime": "u = -K_x (x - I_rᵀ r) - K_I e_I - K_II e_II (quadpilot.control.servo)",
    "eq. 2": "u = -K_x x - K_I e_I - K_II e_II, r enters only through ė_I = r - I_r x",
}


def step_responses(gains: Gains) -> list[StepResponse]:
    """Linear closed-loop steps of each tracked reference (continuous servo).

    Every design gets the runtime law's reference path; designs with
    integrators also get the paper's eq. 2 path, which has no proportional
    kick from r and so shows what the shift adds.
    """
    A, B = gains.model.A, gains.model.B
    states = gains.state_indices
    tracked = tuple(S.STATE_NAMES.index(n) for n in gains.tracked_names)
    w = ServoWeights(
        **{
            **gains.provenance.weights,
            "input_limits": tuple(gains.provenance.weights["input_limits"]),
        }
    )
    K = lq_servo(A, B, states, tracked, gains.n_integrators, w).K
    n, p = A.shape[0], len(tracked)
    Ir = selection(tracked, states)
    Abar, Bbar = augment(A, B, Ir, gains.n_integrators)
    Acl = Abar - Bbar @ K
    slowest = np.min(np.abs(np.linalg.eigvals(Acl).real))
    horizon = float(np.clip(HORIZON_TIME_CONSTANTS / slowest, *HORIZON_LIMITS_S))
    t_s = np.linspace(0.0, horizon, STEP_SAMPLES + 1)
    integrator_rows = np.zeros((Abar.shape[0], p))
    integrator_rows[n : n + p] = np.eye(p) if gains.n_integrators >= 1 else 0.0
    kick = K[:, :n] @ Ir.T  # the runtime shift: u gets +K_x I_rᵀ r
    paths = ("runtime", "eq. 2") if gains.n_integrators >= 1 else ("runtime",)
    limits = np.asarray(gains.provenance.weights["input_limits"], float)
    scales = np.array([f for f, _ in input_scales(gains)])
    out = []
    for path in paths:
        Dr = kick if path == "runtime" else np.zeros_like(kick)
        Phi, Gamma = zoh(Acl, Bbar @ Dr + integrator_rows, t_s[1])
        for j, k in enumerate(tracked):
            size = HEADING_STEP_RAD if k == S.PSI else POSITION_STEP_M
            r = np.zeros(p)
            r[j] = size
            xbar = np.zeros(Abar.shape[0])
            xs = np.empty((t_s.size, Abar.shape[0]))
            for i in range(t_s.size):
                xs[i] = xbar
                xbar = Phi @ xbar + Gamma @ r
            u = -xs @ K.T + Dr @ r
            y = xs[:, :n] @ Ir.T
            rise, settle, overshoot = _step_metrics(t_s, y[:, j] / size)
            out.append(
                StepResponse(
                    S.STATE_NAMES[k], path, size, t_s, y, u / limits, rise, settle,
                    overshoot, np.abs(u).max(axis=0) * scales,
                )
            )  # fmt: skip
    return out


def full_model(gains: Gains, airframe: Airframe):
    """The 16-state linear model the design started from (same trim and outputs)."""
    plant = Plant.from_airframe(airframe)
    outputs = tuple(S.STATE_NAMES.index(n) for n in gains.output_names)
    return linearize(plant, trim(plant, gains.interface), output_states=outputs)


def analyse(gains: Gains, airframe: Airframe) -> DesignAnalysis:
    if airframe.content_hash() != gains.airframe_hash:
        raise ValueError(
            f"report: gains were made for airframe {gains.provenance.airframe_name!r} "
            f"(sha256 {gains.airframe_hash[:12]}…), not {airframe.name!r}"
        )
    sys16 = full_model(gains, airframe)
    A16, B16, C16 = (np.asarray(m) for m in (sys16.A, sys16.B, sys16.C))
    A, B, C = gains.model.A, gains.model.B, gains.model.C
    return DesignAnalysis(
        gains,
        A16.shape[0], controllability_rank(A16, B16), observability_rank(A16, C16),
        pbh_modes(A16, B16, C16),
        A.shape[0], controllability_rank(A, B), observability_rank(A, C),
        pbh_modes(A, B, C),
        step_responses(gains),
    )  # fmt: skip


# ---------------------------------------------------------------- Markdown


def _num(v: float, digits: int = POLE_DIGITS) -> str:
    if not math.isfinite(v):
        return "not settled" if v > 0 else "—"
    s = f"{v:.{digits}g}"
    return "0" if s in ("0", "-0") else s


def _pole(z: complex, scale: float) -> str:
    re = 0.0 if abs(z.real) < 1e-12 * scale else z.real
    im = abs(z.imag) if abs(z.imag) >= 1e-12 * scale else 0.0
    return _num(re) + (f" ± {_num(im)}j" if im else "")


def _pole_rows(poles) -> list[tuple[str, str, str]]:
    """(pole, ω_n, ζ) per real pole or conjugate pair, slowest first."""
    z = np.asarray(poles, complex)
    scale = max(1.0, float(np.abs(z).max()))
    z = z[z.imag >= -1e-12 * scale]  # one of each conjugate pair
    rows = []
    for p in sorted(z, key=lambda q: (-q.real, abs(q.imag))):
        wn = abs(p)
        zeta = -p.real / wn if wn > 1e-12 * scale else math.nan
        rows.append((_pole(p, scale), _num(wn), _num(zeta, 3) if math.isfinite(zeta) else "—"))
    return rows


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(r) + " |" for r in rows]


MODEL_TEXT = {
    "reduced": "the paper's 11 states (rotor speeds residualized)",
    "rotors": "rotor speeds kept (their 5 ms lag in the design)",
}


def _weight_section(g: Gains) -> list[str]:
    w = g.provenance.weights
    deg = math.degrees
    limits = [
        ["u v w", f"{_num(w['velocity_limit_m_s'])} m/s", _num(w["velocity_limit_m_s"] ** -2)],
        ["P Q", f"{_num(deg(w['rate_limit_rad_s']))} °/s", _num(w["rate_limit_rad_s"] ** -2)],
        ["R", f"{_num(deg(w['yaw_rate_limit_rad_s']))} °/s", _num(w["yaw_rate_limit_rad_s"] ** -2)],
        ["phi theta", f"{_num(deg(w['angle_limit_rad']))} °", _num(w["angle_limit_rad"] ** -2)],
    ]  # fmt: skip
    if model_of(g) == "rotors":
        rpm = w["rotor_speed_limit_rad_s"] / RPM_TO_RAD_S
        limits.append(["eta1..4", f"{_num(rpm)} RPM", _num(w["rotor_speed_limit_rad_s"] ** -2)])
    scale = w.get("input_weight_scale", 1.0)
    for (f, unit), name, lim in zip(input_scales(g), g.input_names, w["input_limits"]):
        text = f"±{_num(lim * f)} {unit}"
        if scale != 1.0:  # weighted as a tighter limit than the saturation
            text += f" (weighted as ±{_num(scale * lim * f)} {unit})"
        limits.append([f"input {name}", text, _num((scale * lim) ** -2)])
    tuned = [["X Y Z", "position", _num(w["position_weight"])]]
    if g.heading:
        tuned.append(["psi", "heading", _num(w["heading_weight"])])
    if g.n_integrators >= 1:
        tuned.append(["e_I", "∫ tracking error", _num(w["e_i_weight"])])
    if g.n_integrators == 2:
        tuned.append(["e_II", "∫∫ tracking error", _num(w["e_ii_weight"])])
    aug = list(zip(g.state_names, g.state_units))
    for kind, n_int in (("e_I", 1), ("e_II", 2)):
        if g.n_integrators >= n_int:
            aug += [(f"{kind}[{t}]", "") for t in g.tracked_names]
    q = np.diag(g.servo.Q)
    r = np.diag(g.servo.R)
    return [
        "## Weights",
        "",
        "Bryson's rule, weight = 1 / limit² (SI units):",
        "",
        *_table(["applies to", "limit", "weight"], limits),
        "",
        "Tuned weights:",
        "",
        *_table(["applies to", "meaning", "weight"], tuned),
        "",
        "Resulting diagonal Q (augmented state) and R:",
        "",
        *_table(["state", "Q"], [[n, _num(v)] for (n, _), v in zip(aug, q)]),
        "",
        *_table(["input", "R"], [[n, _num(v)] for n, v in zip(g.input_names, r)]),
        "",
    ]


POLE_SETS = (
    ("open_loop_full", "Open loop, 16-state model"),
    ("open_loop_reduced", "Open loop, reduced model"),
    ("servo_continuous", "Closed loop, continuous LQ servo"),
    ("observer_continuous", "Kalman observer, continuous"),
)


def _pole_section(a: DesignAnalysis) -> list[str]:
    g = a.gains
    lines = ["## Poles", "", f"![pole map]({a.name}-poles.png)", ""]
    unstable = [z for z in g.provenance.poles["open_loop_full"] if z.real > UNSTABLE_TOLERANCE]
    if unstable:
        lines.append(
            "Unstable open-loop poles (Re > "
            f"{UNSTABLE_TOLERANCE:g}): {', '.join(r[0] for r in _pole_rows(unstable))}."
        )
    else:
        lines.append(f"No open-loop pole has Re > {UNSTABLE_TOLERANCE:g}.")
    cl_max = max(z.real for z in g.provenance.poles["servo_continuous"])
    cl_fast = max(abs(z) for z in g.provenance.poles["servo_continuous"])
    lines += [
        f"Slowest closed-loop servo pole: Re = {_num(cl_max)} 1/s; fastest |s| = "
        f"{_num(cl_fast)} rad/s (the loop's Nyquist frequency is "
        f"{_num(math.pi * g.loop_rate_hz)} rad/s, so the discrete design, not this one, "
        "sets the fast poles the runtime gets).",
        "",
    ]
    for key, title in POLE_SETS:
        lines += [f"### {title}", ""]
        lines += _table(
            ["pole (1/s)", "ω_n (rad/s)", "ζ"],
            [list(r) for r in _pole_rows(g.provenance.poles[key])],
        )
        lines.append("")
    return lines


def _pbh_table(modes: list[ModeReport]) -> list[str]:
    scale = max(1.0, max(abs(m.pole) for m in modes))
    rows = [
        m for m in sorted(modes, key=lambda m: (-m.pole.real, abs(m.pole.imag)))
        if m.pole.imag >= -1e-12 * scale
    ]  # fmt: skip
    yes = {True: "yes", False: "**no**"}
    return _table(
        ["pole (1/s)", "controllable", "observable"],
        [[_pole(m.pole, scale), yes[m.controllable], yes[m.observable]] for m in rows],
    )


def _structure_section(a: DesignAnalysis) -> list[str]:
    return [
        "## Controllability and observability",
        "",
        f"PBH rank tests, singular values below {RANK_TOLERANCE:g} × the largest count as zero.",
        "",
        f"- 16-state model: controllable rank {a.ctrb_full}/{a.n_full}, "
        f"observable rank {a.obsv_full}/{a.n_full}",
        f"- reduced model: controllable rank {a.ctrb_reduced}/{a.n_reduced}, "
        f"observable rank {a.obsv_reduced}/{a.n_reduced}",
        "",
        "### PBH per mode, 16-state model",
        "",
        *_pbh_table(a.modes_full),
        "",
        "### PBH per mode, reduced model",
        "",
        *_pbh_table(a.modes_reduced),
        "",
    ]


def _step_section(a: DesignAnalysis) -> list[str]:
    g = a.gains
    scales = input_scales(g)
    header = ["step", "reference path", "rise 10–90 % (s)", "settling ±2 % (s)", "overshoot (%)"]
    header += [f"peak {n} ({u})" for n, (_, u) in zip(g.input_names, scales)]
    rows = []
    for s in a.steps:
        size = f"{_num(math.degrees(s.size))}°" if s.name == "psi" else f"{_num(s.size)} m"
        # Cross-axis efforts of 1e-12 are rounding noise: shown as 0.
        peaks = np.where(s.peak_inputs < EFFORT_NOISE * s.peak_inputs.max(), 0.0, s.peak_inputs)
        rows.append(
            [f"{s.name} +{size}", s.path, _num(s.rise_time_s, 3), _num(s.settling_time_s, 3),
             _num(s.overshoot_pct, 3)]
            + [_num(v, 3) for v in peaks]
        )  # fmt: skip
    limits = g.provenance.weights["input_limits"]
    worst = max(float(np.max(np.abs(s.input_fraction))) for s in a.steps)
    return [
        "## Linear closed-loop steps",
        "",
        "Reduced model with the continuous servo; no sampling, no saturation. "
        "Z is down (NED). Reference paths:",
        "",
        *[f"- {k}: {v}" for k, v in REFERENCE_PATHS.items() if any(s.path == k for s in a.steps)],
        "",
        f"The largest input is {_num(worst, 3)} × its Bryson limit "
        f"({', '.join(_num(v * f, 3) + ' ' + u for v, (f, u) in zip(limits, scales))}); "
        "above 1 the runtime saturates and these linear responses no longer apply.",
        "",
        f"![step responses]({a.name}-steps.png)",
        "",
        *_table(header, rows),
        "",
    ]


def markdown(a: DesignAnalysis) -> str:
    g = a.gains
    versions = ", ".join(f"{k} {v}" for k, v in g.provenance.versions.items())
    lines = [
        f"# Design report: {a.name}",
        "",
        f"Generated by `quadpilot gains` next to `{a.name}.json`.",
        "",
        f"- airframe: {g.provenance.airframe_name} (sha256 {g.airframe_hash[:12]})",
        f"- interface: {g.interface}",
        f"- integrators: {g.n_integrators}",
        f"- heading held: {HEADING_TEXT[g.heading]}",
        f"- loop rate: {_num(g.loop_rate_hz)} Hz",
        f"- design model: {MODEL_TEXT[model_of(g)]}",
        f"- Kalman filter input recovery (LTR, not flown): "
        f"{_num(g.provenance.noise.get('input_recovery_std', 0.0))} input units/√s",
        f"- states: {' '.join(g.state_names)}; tracked: {' '.join(g.tracked_names)}",
        f"- library versions: {versions}",
        "",
    ]
    lines += _weight_section(g) + _pole_section(a) + _structure_section(a) + _step_section(a)
    return "\n".join(lines)


# ---------------------------------------------------------------- figures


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
    axes[1, 0].set_ylabel("input / Bryson limit")
    axes[0, 0].legend(fontsize=7)
    axes[1, 0].legend(fontsize=7)
    fig.suptitle(f"{a.name}: linear closed-loop steps (continuous servo, runtime reference path)")
    fig.tight_layout()
    fig.savefig(path, dpi=FIGURE_DPI, metadata={"Software": None})
    plt.close(fig)


def write_report(gains: Gains, airframe: Airframe, out_dir: str | Path) -> tuple[Path, ...]:
    """Write <design>.md, <design>-poles.png and <design>-steps.png into out_dir."""
    import matplotlib

    matplotlib.use("Agg")
    out_dir = Path(out_dir)
    a = analyse(gains, airframe)
    md = out_dir / f"{a.name}.md"
    poles, steps = out_dir / f"{a.name}-poles.png", out_dir / f"{a.name}-steps.png"
    md.write_text(markdown(a))
    plot_poles(a, poles)
    plot_steps(a, steps)
    return md, poles, steps
