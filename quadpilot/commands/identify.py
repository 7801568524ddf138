"""Identify the flight controller's attitude loop from a flight log and write it as an
FC-loop file for `quadpilot gains --fc-loop FILE`.

LOG is quadpilot's flight log (flight.csv, `fly --log DIR`) or its .tlog, of an
attitude-interface flight with enough excitation: per axis, the fit of
quadpilot.design.identify — roll and pitch (angle and rate P, latency, and the
loop's ωn, ζ), yaw (rate P and feed-forward, K and T), thrust (filter, delay,
hover thrust) — with each parameter's standard deviation and the fit's
variance accounted for (VAF).  An axis fitted below VAF 60 % keeps the
airframe's emulated default in the file (and is named): fly with more
excitation on it.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

HELP = "fit the flight controller's attitude loop from a flight log; write an FC-loop file"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", metavar="LOG", help="flight.csv (quadpilot's log) or a .tlog")
    p.add_argument("--airframe", help="airframe TOML file (default: the shipped Hummingbird)")
    p.add_argument("--out", type=Path, default=None, metavar="FILE",
                   help="FC-loop file to write (default: fc-loop.toml beside LOG)")  # fmt: skip
    p.add_argument("--name", default="identified", help="the loop's name in the file")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object with every fit instead of the table")  # fmt: skip


def _from_csv(path: str):
    import numpy as np

    from quadpilot.design.identify import IdentificationError
    from quadpilot.flightlog import read_flight_log

    data = read_flight_log(path)
    if data.meta.get("interface") != "attitude":
        raise IdentificationError(
            f"{path}: a {data.meta.get('interface')} interface flight: identify needs the "
            "attitude interface's setpoints"
        )
    keep = (data.state == "tracking") & np.isfinite(data.columns["sp_roll"])
    c = {k: v[keep] for k, v in data.columns.items()}
    setpoints = {n: c[f"sp_{n}"] for n in ("roll", "pitch", "yaw_rate", "thrust")}
    meas = {n: c[f"meas_{n}"] for n in ("phi", "theta", "psi", "R", "u", "v", "w")}
    return c["t_s"], setpoints, meas


def _number(v: float) -> str:
    return "—" if not math.isfinite(v) else f"{v:.4g}"


def run(args) -> int:
    from quadpilot.design.identify import axis_data, fc_loop_from_fits, identify, kept_defaults
    from quadpilot.errors import UserError
    from quadpilot.model.airframe import load_airframe
    from quadpilot.model.fc_loop import fc_loop_toml
    from quadpilot.outputs import output_dir

    airframe = load_airframe(args.airframe)
    out = Path(args.out or Path(args.log).with_name("fc-loop.toml"))
    output_dir(out.parent, "--out")  # refused before the fit, not after it
    if str(args.log).endswith(".tlog"):
        from quadpilot.link.tlog import read_tlog

        t_s, setpoints, meas = read_tlog(args.log)
    else:
        t_s, setpoints, meas = _from_csv(args.log)
    fits = identify(axis_data(t_s, setpoints, meas), airframe)
    fc = fc_loop_from_fits(fits, airframe, args.name)
    poor = kept_defaults(fits)
    summary = [f"{f.axis}: VAF {100 * f.vaf:.1f} %, " + ", ".join(
        f"{n} {_number(v)} ± {_number(s)}" for n, v, s in zip(f.names, f.values, f.std))
        for f in fits.values()]  # fmt: skip
    comment = f"quadpilot identify {args.log} ({len(t_s)} ticks)\n" + "\n".join(summary)
    if poor:
        comment += f"\nkept the airframe's emulated default for: {', '.join(poor)}"
    try:
        out.write_text(fc_loop_toml(fc, comment=comment))
    except OSError as exc:
        raise UserError(f"--out {out}: cannot write: {exc.strerror}") from None
    if args.json:
        doc = {f.axis: {"vaf": f.vaf, **{n: {"value": v, "std": s if math.isfinite(s) else None}
                                         for n, v, s in zip(f.names, f.values, f.std)}}
               for f in fits.values()}  # fmt: skip
        json.dump({"fits": doc, "kept_defaults": list(poor), "fc_loop": str(out)}, sys.stdout)
        sys.stdout.write("\n")
        return 0
    for line in summary:
        print(line)
    for axis in poor:
        print(f"{axis}: not identified (VAF below 60 %): the file keeps the airframe's default")
    print(f"wrote {out}: design for it with `quadpilot gains --fc-loop {out} --out DIR`")
    return 0
