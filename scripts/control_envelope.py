"""Control outside the lab (issue 14), measured: any start heading, yaw manoeuvres,
large steps and corners with and without the reference shaper, one input saturated
for seconds, vision latency with and without compensation, the fixed steady window,
and a flight from the ground (take-off, trajectory, landing).  Writes envelope.md
to --out: every table the README's "outside the lab" results quote.

All flights are in one process on the nonlinear model (``simulate_closed_loop``),
noise-free unless a row says otherwise, from the committed gain files.

    python scripts/control_envelope.py [--out docs/figures]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

from quadpilot.autopilot.supervisor import DEFAULT_LIMITS, UNWATCHED_TRACK
from quadpilot.closedloop import FlightRecord, NoiseSettings, simulate_closed_loop
from quadpilot.gainfile import load_gains
from quadpilot.metrics import DEFAULT_SETTLE_S, TRANSIENT_THRESHOLD_M
from quadpilot.model.airframe import load_airframe
from quadpilot.reference.plan import Phase, Takeoff
from quadpilot.reference.shaping import DEFAULT_TILT_LIMIT_RAD, ReferenceLimits, limits_for

GAINS = Path(__file__).resolve().parent.parent / "gains"
README_DESIGNS = ("direct-2int", "direct-2int-paper", "attitude-2int")
HEADING_DESIGNS = ("direct-2int-heading", "attitude-2int-heading")
HEADINGS_DEG = (0.0, 30.0, 90.0, 180.0, -135.0)
SPIRAL_S = 30.0
YAW_SPECS = (("hold:yaw=90", 20.0), ("hold:yaw=180", 20.0), ("hold:yaw_rate=30", 20.0),
             ("spiral:yaw_rate=30", SPIRAL_S), ("spiral:yaw=path", SPIRAL_S))  # fmt: skip
STEP_SPECS = (("hold:x=0.1", 15.0), ("hold:x=1", 20.0), ("hold:x=10", 40.0),
              ("hold:z=-5", 35.0), ("corner", 30.0))  # fmt: skip
CORNER_CSV = "t,x,y,z\n0,0,0,0\n5,2,0,0\n10,2,2,0\n"  # 2 m north then 2 m east at 0.4 m/s
LATENCIES_MS = (0, 30, 60, 100)
LATENCY_DESIGNS = ("direct-2int", "attitude-2int", "direct-2int-paper")
NOISE_SEED = 0
UNSHAPED = ReferenceLimits(*([math.inf] * 6))
DIVERGED_M = 1.0  # a steady error this large: lost, shown as such
TRANSIENT_S = 4.0  # the paper's transient: the spiral's own start is over by then


def _mm(value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return "—"
    return "lost" if value >= DIVERGED_M else f"{value * 1e3:.2f}"


def _num(value: float | None, fmt: str = ".3g") -> str:
    return "—" if value is None or not math.isfinite(value) else format(value, fmt)


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def _yaw_error_deg(record: FlightRecord) -> np.ndarray:
    error = record.x[:, 15] - record.yaw_ref_rad
    return np.degrees(np.abs(np.remainder(error + np.pi, 2 * np.pi) - np.pi))


class Flights:
    """The committed designs, flown on demand; ``scratch`` holds the corner's CSV."""

    def __init__(self, scratch: Path):
        self.airframe = load_airframe()
        self.scratch = scratch
        self._gains = {}

    def gains(self, design: str):
        if design not in self._gains:
            path, airframe_hash = GAINS / f"{design}.json", self.airframe.content_hash()
            self._gains[design] = load_gains(path, airframe_hash=airframe_hash)
        return self._gains[design]

    def fly(self, design: str, spec: str = "spiral", duration_s: float = SPIRAL_S, **kw):
        if spec == "corner":
            path = self.scratch / "corner.csv"
            path.write_text(CORNER_CSV)
            spec = f"file:{path}"
        return simulate_closed_loop(self.gains(design), spec, duration_s=duration_s,
                                    airframe=self.airframe, **kw)  # fmt: skip


def heading_table(f: Flights) -> str:
    rows = []
    for design in README_DESIGNS + HEADING_DESIGNS:
        records = [f.fly(design, start_yaw_rad=math.radians(h)) for h in HEADINGS_DEG]
        rms = [r.metrics().steady_rms_error_m for r in records]
        spread = max(abs(x / rms[0] - 1.0) for x in rms)
        drift = max(r.metrics().max_yaw_error_deg for r in records)
        rows.append([f"`{design}`", *(_mm(x) for x in rms), f"{spread * 100:.1f} %",
                     _num(drift, ".2f")])  # fmt: skip
    header = ["design", *(f"{h:g}°" for h in HEADINGS_DEG), "largest change",
              "max yaw error (°)"]  # fmt: skip
    return _table(header, rows)


def yaw_table(f: Flights) -> str:
    rows = []
    for design in HEADING_DESIGNS:
        yaw_input = f.gains(design).input_row["yaw" if "direct" in design else "yaw_rate"]
        for spec, duration_s in YAW_SPECS:
            r = f.fly(design, spec, duration_s)
            m = r.metrics()
            late = r.position_error_m[r.t_s >= TRANSIENT_S]
            rows.append([f"`{design}`", f"`{spec}`", _mm(r.position_error_m.max()),
                         _mm(late.max()), _num(_yaw_error_deg(r)[-1], ".2f"),
                         _num(m.input_saturated_fraction[yaw_input], ".2f"),
                         "yes" if r.tracked_to_end else "no"])  # fmt: skip
    header = ["design", "trajectory", "max position error (mm)",
              f"max after {TRANSIENT_S:g} s (mm)", "yaw error at the end (°)",
              "yaw input saturated", "tracked to the end"]  # fmt: skip
    return _table(header, rows)


def step_table(f: Flights) -> str:
    rows = []
    for design in ("direct-2int", "attitude-2int"):
        for spec, duration_s in STEP_SPECS:
            cells = [f"`{design}`", "corner (file)" if spec == "corner" else f"`{spec}`"]
            for limits in (None, UNSHAPED):
                # unshaped, the step itself is the tracking error: the off-track failsafe
                # would land at once, and the column is about the control law
                watch = DEFAULT_LIMITS if limits is None else UNWATCHED_TRACK
                r = f.fly(design, spec, duration_s, reference_limits=limits, limits=watch)
                m = r.metrics()
                final = r.position_error_m[-1] if r.tracked_to_end else math.inf
                cells += [_num(m.max_tilt_deg, ".1f"), _num(m.transient_s, ".1f"), _mm(final)]
            rows.append(cells)
    header = ["design", "target", "tilt (°)", "settled < 1 cm after (s)", "final error (mm)",
              "unshaped: tilt (°)", "settled (s)", "final error (mm)"]  # fmt: skip
    return _table(header, rows)


def antiwindup_table(f: Flights) -> str:
    """The yaw reference turns at three times the design's yaw-rate input limit, so the
    yaw input stays pinned (tests/test_envelope.py flies the same case)."""
    design = "attitude-2int-heading"
    g = f.gains(design)
    turn_rad_s = 3.0 * float(g.servo.input_limits[g.input_row["yaw_rate"]])
    limits = dataclasses.replace(limits_for(g), yaw_rate_rad_s=turn_rad_s,
                                 yaw_accel_rad_s2=3.0 * turn_rad_s)  # fmt: skip
    spec = f"spiral:yaw_rate={math.degrees(turn_rad_s):g}"
    r = f.fly(design, spec, reference_limits=limits)
    m = r.metrics()
    sat = ", ".join(f"{n} {x:.2f}" for n, x in zip(g.input_names, m.input_saturated_fraction))
    rows = [[f"`{design}`", f"`{spec}`, yaw shaped at {math.degrees(turn_rad_s):g}°/s", sat,
             _mm(m.steady_max_error_m), _mm(m.steady_rms_error_m)]]  # fmt: skip
    header = ["design", "flight", "saturated fraction per input", "steady max (mm)",
              "steady rms (mm)"]  # fmt: skip
    return _table(header, rows)


def latency_table(f: Flights) -> str:
    rows = []
    cases = [(d, None) for d in LATENCY_DESIGNS] + [("direct-2int", "paper")]
    for design, noise_name in cases:
        noise = NoiseSettings.paper(f.gains(design), NOISE_SEED) if noise_name else None
        cells = [f"`{design}`" + (f", paper noise (seed {NOISE_SEED})" if noise else "")]
        for ms in LATENCIES_MS:
            for compensated in (True, False) if ms else (True,):
                r = f.fly(design, noise=noise, vision_latency_s=ms * 1e-3,
                          latency_compensation=compensated)  # fmt: skip
                rms = r.metrics().steady_rms_error_m if r.tracked_to_end else math.inf
                cells.append(_mm(rms))
        rows.append(cells)
    header = ["design", "0 ms"]
    for ms in LATENCIES_MS[1:]:
        header += [f"{ms} ms", f"{ms} ms, not compensated"]
    return _table(header, rows)


def window_table(f: Flights) -> str:
    rows = []
    for design in README_DESIGNS:
        r = f.fly(design)
        m = r.metrics()
        old = r.position_error_m[r.t_s >= m.transient_s].max()  # after the last 1 cm crossing
        rows.append([f"`{design}`", _num(m.transient_s, ".2f"), _mm(old),
                     _mm(m.steady_max_error_m), str(m.steady_samples),
                     _num(m.max_yaw_error_deg, ".2f"), _num(m.rotor_clipped_fraction, ".3f"),
                     _num(m.saturated_fraction, ".3f")])  # fmt: skip
    header = ["design (default spiral)", "transient (s)",
              "max after the last 1 cm crossing (mm)",
              f"steady max from {DEFAULT_SETTLE_S:g} s (mm)", "steady samples",
              "max yaw drift (°)", "rotor clipped", "any input saturated"]  # fmt: skip
    return _table(header, rows)


def ground_table(f: Flights) -> str:
    takeoff = Takeoff(altitude_m=2.0)
    r = f.fly("direct-2int", "spiral", 20.0, start="ground", takeoff=takeoff)
    vz = r.velocity_ned_m_s[:, 2]
    rows = []
    for phase in Phase:
        on = r.phase == phase
        t = r.t_s[on]
        to_shaped = np.linalg.norm(r.x[on, :3] - r.p_shaped_ned_m[on], axis=1)
        rows.append([str(phase), f"{t[0]:.2f} – {t[-1] + r.dt_s:.2f}",
                     _num(max(0.0, -vz[on].min()), ".3f"), _num(max(0.0, vz[on].max()), ".3f"),
                     _mm(r.position_error_m[on].max()), _mm(to_shaped.max())])  # fmt: skip
    m = r.metrics()
    table = _table(["phase", "flight time (s)", "max climb (m/s)", "max descent (m/s)",
                    "max error to the target (mm)", "to the shaped reference (mm)"],
                   rows)  # fmt: skip
    return (f"{table}\n\nOn the trajectory: steady rms {_mm(m.steady_rms_error_m)} mm, "
            f"touched down: {'yes' if r.landed else 'no'}.")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/figures"), help="output folder")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    scratch = tempfile.TemporaryDirectory()
    f = Flights(Path(scratch.name))
    tilt = math.degrees(DEFAULT_TILT_LIMIT_RAD)
    command = "python scripts/control_envelope.py" + (
        f" --out {args.out}" if args.out != Path("docs/figures") else ""
    )
    sections = [
        (
            "Start heading",
            f"Default spiral, {SPIRAL_S:g} s, steady rms (mm, window from "
            f"{DEFAULT_SETTLE_S:g} s) by start heading; the largest change against north; the "
            "largest yaw error (the drift from the held start heading for a design that does "
            "not track ψ).",
            heading_table,
        ),
        (
            "Yaw manoeuvres",
            "Heading designs; position error over the whole flight, yaw "
            "error at its end (a 30°/s ramp on the attitude design is shaped to its 5°/s and "
            "lags), fraction of samples with the yaw input at its limit.",
            yaw_table,
        ),
        (
            "Steps and corners",
            f"Shaped (default limits: tilt {tilt:g}°, the design's "
            '0.5 m/s, 0.3 m/s vertically) and unshaped (every limit infinite); "settled" is '
            'the time after which the error stays below 1 cm (— never); "lost": diverged, '
            "the supervisor landed it.",
            step_table,
        ),
        (
            "One input saturated for seconds",
            "The yaw reference turns three times faster than "
            "the attitude interface's 10°/s yaw-rate limit for the whole spiral; per-channel "
            "anti-windup holds only the heading integrators.",
            antiwindup_table,
        ),
        (
            "Vision latency",
            f"Default spiral, {SPIRAL_S:g} s, steady rms (mm); vision "
            "position and velocity late by the latency, stamped with their capture time; "
            "compensated: fused at a horizon the latency behind now, the estimate brought to "
            "now through the inputs; not compensated: fused on arrival.  Over MAVLink, "
            "against the lockstep SITL delaying its vision by VIS_LATENCY_MS with the "
            "messages' own stamps and measured from its TRUTH message, the default design "
            "gives the same figures (tests/test_latency_sitl.py).",
            latency_table,
        ),
        (
            "The steady window",
            "Default spiral: the old window (from the last 1 cm crossing) "
            f"against the fixed {DEFAULT_SETTLE_S:g} s one, with its length and the new "
            "metrics.",
            window_table,
        ),
        (
            "From the ground",
            "`direct-2int`, `--start ground --takeoff-alt 2`, the default spiral for "
            "20 s, then the descent and touchdown.  The descent starts where the moving "
            "reference can stop without turning back, so the landing's target is ahead of "
            "the vehicle at first; the touchdown target is 5 cm below the ground.",
            ground_table,
        ),
    ]
    parts = [
        "# Control outside the lab\n",
        f"Regenerate with `{command}` (from the repository root, project venv).  In one "
        "process on the nonlinear model, noise-free unless a row says otherwise, the "
        "committed gain files, 1 ms physics, 100 Hz control, the filter started off by the "
        f"paper's initial error; errors are against the plan's target; the transient "
        f"threshold is {TRANSIENT_THRESHOLD_M * 100:g} cm.\n",
    ]
    for title, text, build in sections:
        table = build(f)
        print(f"## {title}\n{table}\n", flush=True)
        parts.append(f"## {title}\n\n{text}\n\n{table}\n")
    scratch.cleanup()
    (args.out / "envelope.md").write_text("\n".join(parts))
    print(f"wrote {args.out / 'envelope.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
