"""Regenerate every gain file from the airframe: trim → linearize → reduce →
LQ servo (0, 1, 2 integrators) → Kalman filter → gains/<design>.json,
each with its design report <design>.md (+ PNGs) beside it.

With --check nothing is written: each committed file is compared with what
the current code produces and any difference beyond the tolerance is named.
"""

from __future__ import annotations

import argparse
from pathlib import Path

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
    p.add_argument("--loop-rate", type=float, default=None, metavar="HZ",
                   help="controller loop rate in Hz (default: 100)")  # fmt: skip
    p.add_argument("--out", type=Path, default=DEFAULT_DIR, metavar="DIR",
                   help="directory for the gain files (default: gains/)")  # fmt: skip
    p.add_argument("--check", action="store_true",
                   help="compare the files in --out with fresh designs; exit 1 naming "
                        "each file that differs (rtol 1e-6)")  # fmt: skip
    p.add_argument("--no-report", action="store_true",
                   help="write only the gain files, not the Markdown/PNG reports")  # fmt: skip


def run(args) -> int:
    import numpy as np

    from quadpilot.design.pipeline import DEFAULT_LOOP_RATE_HZ, design_gains, design_name
    from quadpilot.design.report import write_report
    from quadpilot.designs import design_specs
    from quadpilot.errors import UserError
    from quadpilot.gainfile import GainFileError, differences, load_gains, save_gains
    from quadpilot.model.airframe import load_airframe

    rate = DEFAULT_LOOP_RATE_HZ if args.loop_rate is None else args.loop_rate
    if not (rate > 0 and np.isfinite(rate)):
        raise UserError(f"--loop-rate must be a positive number of Hz, got {args.loop_rate}")
    airframe = load_airframe(args.airframe)
    if not args.check:
        args.out.mkdir(parents=True, exist_ok=True)
    failures = 0
    specs = design_specs(args.interface, args.integrators, args.heading, args.model)
    for itf, n, heading, model in specs:
        name = design_name(itf, n, heading, model)
        path = args.out / f"{name}.json"
        gains = design_gains(
            airframe, interface=itf, n_integrators=n, heading=heading, loop_rate_hz=rate,
            model=model,
        )  # fmt: skip
        if not args.check:
            save_gains(gains, path)
            print(f"wrote {path}")
            if not args.no_report:
                for written in write_report(gains, airframe, args.out):
                    print(f"wrote {written}")
            continue
        try:
            old = load_gains(path, airframe_hash=airframe.content_hash())
        except GainFileError as exc:
            print(f"DIFFERS {path}: {exc}")
            failures += 1
            continue
        bad = differences(old, gains, rtol=CHECK_RTOL, atol=CHECK_ATOL)
        if bad:
            print(f"DIFFERS {path}: {', '.join(bad)} changed; run `quadpilot gains`")
            failures += 1
        else:
            print(f"ok      {path}")
    return 1 if failures else 0
