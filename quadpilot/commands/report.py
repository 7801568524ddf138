"""Turn a flight log (flight.csv from ``quadpilot fly --log`` or ``demo``) into the
tracking-error plot, the 3-D track and the metrics table of the reproduction.
"""

from __future__ import annotations

import os

from quadpilot.commands.common import add_settle_argument, print_metrics

HELP = "plots and tracking metrics of a flight log (flight.csv)"


def add_arguments(p) -> None:
    p.add_argument("log", metavar="LOG", help="flight.csv written by fly --log or demo")
    p.add_argument("--out", metavar="DIR", help="where the PNGs go (default: next to LOG)")
    p.add_argument("--json", action="store_true", help="print one JSON object of metrics")
    add_settle_argument(p)


def run(args) -> int:
    from quadpilot.flightlog import read_flight_log
    from quadpilot.outputs import output_dir
    from quadpilot.plots import write_plots

    data = read_flight_log(args.log)
    metrics = data.metrics(settle_s=args.settle)
    out = output_dir(args.out or os.path.dirname(os.path.abspath(args.log)), "--out")
    paths = write_plots(data, out)
    name = f"{data.meta.get('interface', '?')} {data.meta.get('n_integrators', '?')}-int"
    print_metrics(name, metrics, args.json, input_units=data.meta.get("input_units"))
    if not args.json:
        for path in paths:
            print(f"wrote {path}")
    return 0
