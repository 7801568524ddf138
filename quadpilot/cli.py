"""`quadpilot` command line: one subcommand per job, each in quadpilot/commands/.

Each command module provides ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``; heavy imports happen inside ``run`` so ``--help`` is fast.
Errors a user can fix (bad flag values, files, unreachable vehicles) are
``quadpilot.errors.UserError``s, raised by the library or the command, and
printed as one line with exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from quadpilot.errors import UserError

COMMANDS: dict[str, str] = {
    "gains": "quadpilot.commands.gains",
    "simulate": "quadpilot.commands.simulate",
    "motions": "quadpilot.commands.motions",
    "sitl": "quadpilot.commands.sitl",
    "fly": "quadpilot.commands.fly",
    "preflight": "quadpilot.commands.preflight",
    "demo": "quadpilot.commands.demo",
    "report": "quadpilot.commands.report",
    "identify": "quadpilot.commands.identify",
    "campaign": "quadpilot.commands.campaign",
}


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: the usage is what --help is for."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """Every command's parser, or with ``only`` just that command's: the others' modules
    (the flight stack, filterpy, scipy) are then not imported, so ``quadpilot sitl`` and
    ``python -m sitl`` start in the time the SITL itself needs."""
    parser = _Parser(
        prog="quadpilot",
        description=(
            "MAVLink companion-computer autopilot for quadrotors: an LQ servo with "
            "double integrator and a Kalman filter (Bauer et al.), its offline gain "
            "design, and a built-in SITL vehicle."
        ),
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        if only is not None and name != only:
            continue
        module = importlib.import_module(module_name)
        p = sub.add_parser(name, help=module.HELP, description=module.__doc__)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    named = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(named if named in COMMANDS else None)
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except UserError as exc:
        print(f"quadpilot {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"quadpilot {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
