"""Regenerate every gain file from the airframe: trim → linearize → reduce →
LQ servo (0, 1, 2 integrators) → Kalman filter → margins → gains/<design>.json,
each with its design report <design>.md (+ PNGs) beside it.

A design whose gain file already carries the digest of everything that makes
it (quadpilot.design.digest) and whose report is there is left as it is;
the others are designed, written, and their reports drawn in parallel.

With --check nothing is written: each shipped file (or each in --out) is
compared with what the current code produces and any difference beyond the
tolerance is named, and a design below the margin floors
(quadpilot.design.floors) fails.  --list names the shipped designs, which
``--gains NAME`` flies.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from quadpilot.commands.common import at_most
from quadpilot.design.names import DEFAULT_LOOP_RATE_HZ, MAX_LOOP_RATE_HZ

HELP = "regenerate (or --check) the gain files in gains/ from an airframe file"
DEFAULT_DIR = Path("gains")
CHECK_RTOL = 1e-6  # relative difference allowed per matrix by --check
CHECK_ATOL = 1e-9


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--airframe", help="airframe TOML file (default: the shipped Hummingbird)")
    p.add_argument("--interface", choices=("direct", "attitude", "all"), default="all",
                   help="setpoint interface to design for (default: all)")  # fmt: skip
    p.add_argument("--integrators", choices=("0", "1", "2", "all"), default="all",
                   help="number of servo integrators (default: all)")  # fmt: skip
    p.add_argument("--heading", choices=("no", "yes", "all"), default="all",
                   help="also keep psi as a state and hold heading (default: all; "
                        "heading designs are made with 2 integrators only)")  # fmt: skip
    p.add_argument("--model", choices=("default", "paper", "all"), default="all",
                   help="design model: the interface's default (direct keeps the rotor "
                        "speeds, 15 states; attitude is the paper's 11) or, for direct, "
                        "also the paper's 11-state model as <design>-paper (default: all; "
                        "paper designs are made without heading)")  # fmt: skip
    p.add_argument("--fc-loop", metavar="NAME|FILE",
                   help="design the attitude designs for this flight controller's loop: "
                        "emulated (the airframe's), ardupilot, px4, or an FC-loop file "
                        "such as `quadpilot identify` writes (default: emulated; only the "
                        "attitude designs are made then)")  # fmt: skip
    p.add_argument("--loop-rate", type=at_most(MAX_LOOP_RATE_HZ, "Hz"),
                   default=DEFAULT_LOOP_RATE_HZ, metavar="HZ",
                   help=f"controller loop rate in Hz (default: {DEFAULT_LOOP_RATE_HZ:g}; at "
                        f"most {MAX_LOOP_RATE_HZ:g})")  # fmt: skip
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="directory of the gain files (default: gains/ in the current "
                        "directory; with --check, the files shipped with the package)")  # fmt: skip
    p.add_argument("--check", action="store_true",
                   help="compare the gain files with fresh designs and check the margin "
                        "floors; exit 1 naming each file that differs (rtol 1e-6) or "
                        "falls short")  # fmt: skip
    p.add_argument("--list", action="store_true",
                   help="name the designs shipped with the package (for --gains NAME) "
                        "and where they are, then exit")  # fmt: skip
    p.add_argument("--no-report", action="store_true",
                   help="write only the gain files, not the Markdown/PNG reports")  # fmt: skip


def _specs(args) -> list[tuple[str, int, bool, str, str]]:
    """(interface, integrators, heading, model, tuning) of every design asked for."""
    from quadpilot.design.names import COMPARISON_DESIGNS
    from quadpilot.designs import design_specs

    specs = [(*s, "default") for s in design_specs(args.interface, args.integrators,
                                                     args.heading, args.model)]  # fmt: skip
    for itf, n, heading, model, tuning in COMPARISON_DESIGNS:
        if (args.interface in ("all", itf) and args.integrators in ("all", str(n))
                and args.heading in ("all", "yes" if heading else "no")
                and args.model in ("all", "default")):  # fmt: skip
            specs.append((itf, n, heading, model, tuning))
    if args.fc_loop is not None:
        specs = [s for s in specs if s[0] == "attitude"]
    return specs


def _unchanged(path: Path, digest: str, report: bool) -> bool:
    """The gain file carries this digest and (if asked) its report is there."""
    from quadpilot.design.report import report_paths

    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return False
    if not isinstance(doc, dict) or doc.get("design", {}).get("digest") != digest:
        return False
    return not report or all(p.exists() for p in report_paths(path.stem, path.parent))


def run(args) -> int:
    import dataclasses

    from quadpilot.design.digest import code_digest, design_digest
    from quadpilot.design.names import design_name
    from quadpilot.designs import SHIPPED_GAINS_DIR, shipped_designs
    from quadpilot.model.airframe import load_airframe
    from quadpilot.model.fc_loop import fc_loop_toml, resolve_fc_loop
    from quadpilot.outputs import output_dir

    if args.list:
        print(f"designs shipped in {SHIPPED_GAINS_DIR}:")
        for name in shipped_designs():
            print(f"  {name}")
        return 0
    if args.out is None:
        args.out = SHIPPED_GAINS_DIR if args.check else DEFAULT_DIR
    rate = args.loop_rate
    airframe = load_airframe(args.airframe)
    fc_loop = resolve_fc_loop(args.fc_loop, airframe)
    fc_text = fc_loop_toml(fc_loop)
    if not args.check:
        output_dir(args.out, "--out")
    code = code_digest()
    failures = 0
    written = []
    for itf, n, heading, model, tuning in _specs(args):
        name = design_name(itf, n, heading, model, tuning)
        path = args.out / f"{name}.json"
        options = dict(interface=itf, n_integrators=n, heading=heading, model=model,
                       tuning=tuning, loop_rate_hz=rate)  # fmt: skip
        digest = design_digest(airframe.content_hash(), options,
                               fc_text if itf == "attitude" else "", code)  # fmt: skip
        if not args.check and _unchanged(path, digest, not args.no_report):
            print(f"unchanged {path}")
            continue
        from quadpilot.design.pipeline import design_gains
        from quadpilot.gainfile import save_gains

        gains = design_gains(airframe, fc_loop=fc_loop if itf == "attitude" else None,
                             **options)  # fmt: skip
        if args.check:
            failures += _check(path, gains, airframe)
            continue
        gains = dataclasses.replace(
            gains, provenance=dataclasses.replace(gains.provenance, digest=digest)
        )
        save_gains(gains, path)
        print(f"wrote {path}")
        written.append(gains)
    if written and not args.no_report:
        from quadpilot.design.report import write_reports

        for p in write_reports(written, airframe, args.out):
            print(f"wrote {p}")
    return 1 if failures else 0


def _check(path: Path, gains, airframe) -> int:
    """1 (and why) if the committed file differs from ``gains`` or misses a floor."""
    from quadpilot.design.floors import held_to_floors, margin_failures
    from quadpilot.gainfile import GainFileError, differences, load_gains

    try:
        old = load_gains(path, airframe_hash=airframe.content_hash())
    except GainFileError as exc:
        print(f"DIFFERS {path}: {exc}")
        return 1
    bad = differences(old, gains, rtol=CHECK_RTOL, atol=CHECK_ATOL)
    if bad:
        print(f"DIFFERS {path}: {', '.join(bad)} changed; run `quadpilot gains`")
        return 1
    short = margin_failures(gains.provenance.margins) if held_to_floors(path.stem) else []
    if gains.interface == "attitude" and held_to_floors(path.stem):
        from quadpilot.design.analysis import family_stability

        short += [f"unstable with the {n} FC loop" for n, r in family_stability(gains, airframe)
                  if r >= 1.0]  # fmt: skip
    if short:
        print(f"BELOW   {path}: {'; '.join(short)}")
        return 1
    print(f"ok      {path}")
    return 0
