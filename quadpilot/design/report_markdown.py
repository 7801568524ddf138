"""A design report's Markdown: provenance, weights, poles, structure, steps, margins.

``markdown(analysis)`` renders a ``quadpilot.design.analysis.DesignAnalysis``;
nothing here computes a design quantity.  Nothing depends on the clock, so a
report changes only when its design does.
"""

from __future__ import annotations

import math

import numpy as np

from quadpilot.design.analysis import REFERENCE_PATHS, DesignAnalysis, input_scales
from quadpilot.design.floors import (
    DELAY_MARGIN_MIN_S,
    GAIN_MARGIN_MIN,
    PHASE_MARGIN_MIN_DEG,
    held_to_floors,
    margin_failures,
)
from quadpilot.design.pipeline import model_of
from quadpilot.design.reduce import RANK_TOLERANCE, UNSTABLE_TOLERANCE, ModeReport
from quadpilot.gainfile import Gains
from quadpilot.model.airframe import RPM_TO_RAD_S

POLE_DIGITS = 4  # significant digits of poles in the tables
EFFORT_NOISE = 1e-6  # peak inputs below this fraction of the largest one print as 0
HEADING_TEXT = {
    True: "yes (psi kept as a state)",
    False: "no (the paper's design, psi dropped)",
}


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
        if w.get("heading_integrator_scale", 1.0) != 1.0:
            tuned.append(["e_I[psi], e_II[psi]", "× of the integrator weights",
                          _num(w["heading_integrator_scale"])])  # fmt: skip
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
    ("open_loop_full", "Open loop, full model"),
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
        f"- full model: controllable rank {a.ctrb_full}/{a.n_full}, "
        f"observable rank {a.obsv_full}/{a.n_full}",
        f"- reduced model: controllable rank {a.ctrb_reduced}/{a.n_reduced}, "
        f"observable rank {a.obsv_reduced}/{a.n_reduced}",
        "",
        "### PBH per mode, full model",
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
        f"The largest input is {_num(worst, 3)} × its saturation limit "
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
        f"- flight-controller loop: {_fc_text(g)}",
        f"- Kalman filter input recovery (LTR, not flown): "
        f"{_num(g.provenance.noise.get('input_recovery_std', 0.0))} input units/√s",
        f"- states: {' '.join(g.state_names)}; tracked: {' '.join(g.tracked_names)}",
        f"- library versions: {versions}",
        "",
    ]
    lines += _weight_section(g) + _pole_section(a) + _structure_section(a) + _step_section(a)
    lines += _margin_section(a)
    return "\n".join(lines)


def _fc_text(g: Gains) -> str:
    fc = g.provenance.fc_loop
    if not fc:
        return "none (direct interface)"
    return f"{fc['name']} ({fc['structure']} structure; the design model residualizes its states)"


def _deg(v) -> str:
    return "∞" if v is None else f"{_num(v, 3)}°"


def _times(v) -> str:
    return "∞" if v is None else f"{_num(v, 3)}×"


def _ms(v) -> str:
    return "∞" if v is None else f"{_num(v * 1e3, 3)} ms"


def _range(r) -> str:
    low, high = r
    return f"[{_num(low or 0.0, 3)}, {'∞' if high is None else _num(high, 3)}]"


def _margin_section(a: DesignAnalysis) -> list[str]:
    m = a.gains.provenance.margins
    if not m:
        return []
    rows = [
        [c["name"], _times(c["gain_margin"]),
         "any" if not c["gain_reduction"] else _times(c["gain_reduction"]),
         _deg(c["phase_margin_deg"]),
         "—" if c["crossover_rad_s"] is None else _num(c["crossover_rad_s"], 3),
         _ms(c["delay_margin_s"]), _num(c["disk_margin"], 3), _range(c["disk_gain_range"]),
         _deg(c["disk_phase_margin_deg"])]
        for c in m["channels"]
    ]  # fmt: skip
    lines = [
        "## Stability margins at the plant input",
        "",
        f"The loop broken where the vehicle takes the input, on the full model "
        f"(rotor speeds and the flight controller's loop states in; FC loop "
        f"{m['fc_loop']}, latency {_ms(m['fc_delay_s'])}), the controller the runtime's "
        "stationary Kalman filter and servo at the loop rate "
        "(quadpilot.design.margins). Closed loop "
        + ("stable." if m["closed_loop_stable"] else "**unstable**."),
        "",
        "One channel at a time, the others closed (gain margin: the factor the channel's "
        "gain may grow by; reduction: the factor it may shrink to; delay margin: phase "
        "margin / crossover; disk margin: balanced, skew 0):",
        "",
        *_table(
            [
                "input",
                "gain margin",
                "gain reduction",
                "phase margin",
                "crossover (rad/s)",
                "delay margin",
                "disk α",
                "disk gain range",
                "disk phase",
            ],
            rows,
        ),  # fmt: skip
        "",
        f"All channels at once: disk margin α = {_num(m['disk_margin'], 3)}, gains "
        f"{_range(m['disk_gain_range'])} and phases ±{_deg(m['disk_phase_margin_deg'])} in "
        f"every channel simultaneously; the same extra delay on every input destabilizes "
        f"the sampled loop at {_ms(m['uniform_delay_margin_s'])}.",
        "",
    ]
    failures = margin_failures(m)
    if held_to_floors(a.name):
        floors = (
            f"phase margin ≥ {PHASE_MARGIN_MIN_DEG:g}°, gain margin ≥ {GAIN_MARGIN_MIN:g}×, "
            f"delay margin ≥ {DELAY_MARGIN_MIN_S * 1e3:g} ms"
        )
        verdict = "met" if not failures else "**not met**: " + "; ".join(failures)
        lines += [f"Floors (quadpilot.design.floors: {floors}): {verdict}.", ""]
    else:
        lines += ["Not held to the floors (a reproduction or a comparison design).", ""]
    if a.family:
        unstable = [n for n, r in a.family if r >= 1.0]
        lines += [
            "### Flight-controller family",
            "",
            "Spectral radius of the sampled closed loop with each loop of the family "
            "(below 1: stable):",
            "",
            *_table(["FC loop", "spectral radius", "stable"],
                    [[n, _num(r, 5), "yes" if r < 1.0 else "**no**"] for n, r in a.family]),
            "",
            f"{len(a.family) - len(unstable)} of {len(a.family)} loops stable"
            + (f"; unstable with {', '.join(unstable)}." if unstable else "."),
            "",
        ]  # fmt: skip
    return lines
